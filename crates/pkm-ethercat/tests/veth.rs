//! The EtherCAT robot interface against the virtual drives over a veth pair, the drives in
//! their own network namespace (needs root and `ip`: skipped with a printed reason
//! otherwise). Deterministic: the virtual drives advance the plant one period per
//! process-data frame; the timeouts are generous and nothing depends on the wall clock.

use std::time::Duration;

use pkm_ethercat::master::BusError;
use pkm_ethercat::{DcMode, EthercatRobot, OpenError};
use pkm_model::Vector;
use pkm_rt::{BusFault, Command, RobotError, RobotInterface};

mod common;
use common::{hw, skip_reason, Rig, PERIOD, RATE, SERIAL};

/// A PD law toward the first measurement, a few N·m.
fn torque(q0: &Vector<4>, m: &pkm_rt::Measurement<4>) -> Vector<4> {
    let mut t = Vector::<4>::zeros();
    for i in 0..4 {
        t[i] = -40.0 * (m.state.q[i] - q0[i]) - 1.0 * m.state.qd[i];
    }
    t
}

/// Runs up to `cycles` cycles; the error that stopped it, if any, and the measurements.
fn run(robot: &mut EthercatRobot<4>, cycles: u64) -> (Option<RobotError>, Vec<(Vector<4>, pkm_rt::Measurement<4>)>) {
    let first = robot.start(Duration::from_secs(20)).expect("enable");
    let q0 = first.state.q;
    let mut m = first;
    let mut log = Vec::new();
    for k in 0..cycles {
        let t = torque(&q0, &m);
        let cmd = Command {
            cycle: k,
            torque: t,
            ack_tick: m.tick,
            safe: false,
        };
        if let Err(e) = robot.write(&cmd) {
            let _ = robot.stop(&cmd);
            return (Some(e), log);
        }
        // a lost frame (within the budget) gives no fresh measurement
        let Some(next) = robot.read(k + 1).unwrap() else {
            continue;
        };
        assert!(next.tick > m.tick);
        log.push((t, next));
        m = next;
    }
    let stop = Command {
        cycle: cycles,
        torque: Vector::<4>::zeros(),
        ack_tick: m.tick,
        safe: true,
    };
    robot.stop(&stop).expect("quick stop, then disable");
    (None, log)
}

#[test]
fn drives_reach_op_in_cst_and_a_run_matches_the_simulated_robot() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rig = Rig::new("ok", &[]);
    let hw = hw();
    assert_eq!(hw.dc, DcMode::Sync0, "the example's default");
    let mut robot = EthercatRobot::<4>::open(&rig.iface, &hw, PERIOD).expect("bus to OP");
    assert!(robot.describe().ends_with(", SYNC0)"), "{}", robot.describe());
    let (err, log) = run(&mut robot, 200);
    assert!(err.is_none(), "{err:?}");
    assert_eq!(log.len(), 200);
    // every drive ends with SYNC0 active at the loop's period, read back from the drive, and
    // the exchanges carried the system time (the reference's, distributed by FRMW)
    assert_eq!(robot.sync0().unwrap(), [(true, 1_000_000); 4]);
    let info = robot.cycle_info().expect("the DC exchange's cycle information");
    // (the virtual clocks advance one period per frame: 200 cycles at least 200 ms)
    assert!(info.dc_system_time >= 200_000_000, "{info:?}");

    // the same torques, as the drives quantise them, on the simulated robot: the first frame
    // with every drive enabled applies zero torque, then command k is applied at step k + 1
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.control_rate = RATE;
    sc.metrics.record_rate = sc.metrics.record_rate.min(RATE);
    sc.duration = 0.5;
    let robot_desc = match pkm_sim::run::load_robot(&sc, base.as_deref()).unwrap() {
        pkm_model::AnyRobot::Four(r) => *r,
        _ => panic!("paper-s1 is a 4-joint robot"),
    };
    let prepared = pkm_sim::run::Prepared::<4>::new(robot_desc, &sc, base.as_deref()).unwrap();
    let mut sim = pkm_plant::SimPlant::new(&prepared).unwrap();
    sim.start(Duration::from_secs(1)).unwrap();
    let quantised = |t: &Vector<4>| {
        let mut o = Vector::<4>::zeros();
        for i in 0..4 {
            let a = &hw.axes[i];
            o[i] = a.permille_to_torque(a.torque_to_permille(t[i]));
        }
        o
    };
    let step = |sim: &mut pkm_plant::SimPlant<4>, k: u64, t: Vector<4>| {
        sim.write(&Command {
            cycle: k,
            torque: t,
            ack_tick: k,
            safe: false,
        })
        .unwrap();
        sim.read(k + 1).unwrap().unwrap()
    };
    let mut m = step(&mut sim, 0, Vector::<4>::zeros());
    let mut moved = 0.0f64;
    let mut nonzero = 0;
    for (k, (t, got)) in log.iter().enumerate() {
        for i in 0..4 {
            let a = &hw.axes[i];
            let count = std::f64::consts::TAU / a.counts_per_rev as f64;
            let dq = (got.state.q[i] - m.state.q[i]).abs();
            let dqd = (got.state.qd[i] - m.state.qd[i]).abs();
            assert!(
                dq <= 0.5 * count + 1e-9,
                "cycle {k} joint {i}: q {} vs {}",
                got.state.q[i],
                m.state.q[i]
            );
            assert!(
                dqd <= 0.5 * count + 1e-9,
                "cycle {k} joint {i}: qd {} vs {}",
                got.state.qd[i],
                m.state.qd[i]
            );
            moved = moved.max((got.state.q[i] - log[0].1.state.q[i]).abs());
        }
        if quantised(t).norm() > 0.0 {
            nonzero += 1;
        }
        m = step(&mut sim, k as u64 + 1, quantised(t));
    }
    // the run did something: torques were applied and the joints moved by many counts
    assert!(nonzero > 10, "{nonzero} cycles with torque");
    assert!(moved > 20.0 * std::f64::consts::TAU / 20000.0, "moved {moved} rad");
}

fn fault_case(tag: &str, fault: &str, dc: DcMode) -> RobotError {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rig = Rig::new(tag, &["--fault", fault]);
    let mut hw = hw();
    hw.dc = dc;
    let mut robot = EthercatRobot::<4>::open(&rig.iface, &hw, PERIOD).expect("bus to OP");
    let (err, log) = run(&mut robot, 150);
    let err = err.unwrap_or_else(|| panic!("{fault}: the run did not stop"));
    // the fault is due at plant step 50: the run stops there, not before
    assert!(
        (48..=52).contains(&log.len()),
        "{fault}: stopped after {} cycles",
        log.len()
    );
    err
}

#[test]
fn a_drive_fault_stops_the_run_with_its_code_in_words() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    let e = fault_case("flt", "drive:50:2:0x7300", DcMode::Sync0);
    assert_eq!(
        e,
        RobotError::Bus {
            axis: Some("q3"),
            fault: BusFault::DriveFault {
                code: 0x7300,
                words: "sensor (encoder) fault"
            }
        }
    );
    assert_eq!(
        e.to_string(),
        "q3: drive fault, error code 0x7300 (sensor (encoder) fault)"
    );
}

#[test]
fn a_subdevice_dropping_to_safe_op_stops_the_run() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    let e = fault_case("sop", "safeop:50:1", DcMode::Sync0);
    assert_eq!(
        e,
        RobotError::Bus {
            axis: Some("q2"),
            fault: BusFault::LeftOp {
                state: "SAFE-OP",
                al_code: 0x001B
            }
        }
    );
}

#[test]
fn a_wrong_working_counter_stops_the_run() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    // without distributed clocks: the exchange without the system time
    let e = fault_case("wkc", "wkc:50:0", DcMode::Off);
    assert_eq!(
        e,
        RobotError::Bus {
            axis: None,
            fault: BusFault::WorkingCounter { got: 9, expected: 12 }
        }
    );
}

#[test]
fn the_link_going_down_mid_run_stops_it_as_lost_frames() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    let e = fault_case("lnk", "linkdown:50", DcMode::Sync0);
    assert_eq!(
        e,
        RobotError::Bus {
            axis: None,
            fault: BusFault::FramesLost { lost: 3, budget: 2 }
        }
    );
}

#[test]
fn a_hardware_file_naming_a_missing_subdevice_is_refused_before_enabling() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rig = Rig::new("mis", &["--drives", "3"]);
    let e = match EthercatRobot::<4>::open(&rig.iface, &hw(), PERIOD) {
        Err(BusError::Hw(e)) => e.to_string(),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("a 4-axis file against 3 drives was accepted"),
    };
    assert!(
        e.contains("veloce-example.toml:52: invalid value for `axis[3].position`: 3"),
        "{e}"
    );
    assert!(e.contains("3 found"), "{e}");
}

/// `open_robot` as `pkm rt` calls it against drives started with `extra`, the example file
/// with `bus.dc` set to `dc`: its error (exit 1 for `Failed`, 2 for `Input`).
fn refused(tag: &str, extra: &[&str], dc: &str) -> OpenError {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rig = Rig::new(tag, extra);
    let text = std::fs::read_to_string(common::example()).unwrap();
    let text = text.replace("watchdog_ms = 100", &format!("watchdog_ms = 100\ndc = \"{dc}\""));
    let path = std::env::temp_dir().join(format!("pkm-dc-{tag}-{}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    let r = pkm_ethercat::open_robot::<4>(&format!("ethercat://{}", rig.iface), Some(&path), PERIOD);
    let _ = std::fs::remove_file(&path);
    match r {
        Err(e) => e,
        Ok(_) => panic!("{extra:?} with bus.dc = {dc}: the bus reached OP"),
    }
}

#[test]
fn drives_configured_for_another_period_refuse_safe_op_with_the_cause_named() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    // the drives' period 2 ms, the loop's 1 ms: SYNC0's cycle is refused at SAFE-OP
    match refused("per", &["--period-ns", "2000000"], "sync0") {
        OpenError::Failed(m) => assert!(
            m.ends_with(": q1: refused SAFE-OP: AL status code 0x0036 (invalid SYNC0 cycle time (not the drive's))"),
            "{m}"
        ),
        OpenError::Input(m) => panic!("{m}"),
    }
    // drives that need SYNC0 on a bus without it
    match refused("req", &["--dc", "required"], "off") {
        OpenError::Failed(m) => assert!(
            m.ends_with(
                ": q1: refused SAFE-OP: AL status code 0x0030 (invalid DC SYNC configuration (the drive needs SYNC0))"
            ),
            "{m}"
        ),
        OpenError::Input(m) => panic!("{m}"),
    }
}

#[test]
fn drives_without_a_distributed_clock_are_refused_with_the_files_line() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    match refused("ndc", &["--dc", "none"], "sync0") {
        OpenError::Failed(m) => {
            assert!(m.contains(".toml:13: invalid value for `bus.dc`: \"sync0\""), "{m}");
            assert!(m.contains("axis q1 is on SubDevice 0"), "{m}");
            assert!(m.contains("no distributed clock"), "{m}");
        }
        OpenError::Input(m) => panic!("{m}"),
    }
}

/// The sync-manager watchdog of the dead-master test (ms).
const WATCHDOG_MS: u32 = 100;

/// The master of [`a_dead_master_leaves_the_drives_without_power`], in a child process (this
/// test binary again, with `PKM_DEAD_MASTER_IFACE` set; without it, it does nothing): the
/// drives enabled, torque applied, `dead-master-child: running` printed after 100 cycles, then cycles until it
/// is killed.
#[test]
#[ignore = "the master process of a_dead_master_leaves_the_drives_without_power"]
fn dead_master_child() {
    let Ok(iface) = std::env::var("PKM_DEAD_MASTER_IFACE") else {
        return;
    };
    let mut hw = hw();
    hw.watchdog_ms = WATCHDOG_MS;
    let mut robot = EthercatRobot::<4>::open(&iface, &hw, PERIOD).expect("bus to OP");
    let mut m = robot.start(Duration::from_secs(20)).expect("enable");
    let q0 = m.state.q;
    for k in 0u64.. {
        let t = torque(&q0, &m).add_scalar(1.0);
        let cmd = Command {
            cycle: k,
            torque: t,
            ack_tick: m.tick,
            safe: false,
        };
        robot.write(&cmd).expect("exchange");
        if let Some(next) = robot.read(k + 1).unwrap() {
            m = next;
        }
        if k == 100 {
            println!("dead-master-child: running");
        }
    }
}

#[test]
fn a_dead_master_leaves_the_drives_without_power() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rig = Rig::new("dog", &["--duration", "60"]);
    let mut master = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "dead_master_child",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env("PKM_DEAD_MASTER_IFACE", &rig.iface)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("the master process");
    let out = std::io::BufReader::new(master.stdout.take().unwrap());
    let running = std::io::BufRead::lines(out)
        .map_while(Result::ok)
        .any(|l| l.contains("dead-master-child: running"));
    assert!(running, "the master did not run: {:?}", master.wait());
    // the master dies mid-run, the drives enabled and under torque
    master.kill().unwrap();
    master.wait().unwrap();
    let line = rig
        .wait_for_line("watchdog expired", Duration::from_secs(30))
        .expect("the drives' watchdog did not expire");
    assert!(
        line.contains("(watchdog 100.0 ms): SAFE-OP (AL status code 0x001b), switch on disabled, torque 0"),
        "{line}"
    );
    let quiet: f64 = line
        .split("expired after ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    // it expires once the watchdog time has passed without process data, not before; the
    // check runs every 2 ms between frames (the bound is loose for a busy machine)
    assert!(
        (f64::from(WATCHDOG_MS)..f64::from(WATCHDOG_MS) + 2000.0).contains(&quiet),
        "{line}"
    );
    eprintln!("{line}");
    // every drive, not only the first
    for k in 0..4 {
        let l = rig
            .wait_for_line(
                &format!("SubDevice {k}: sync-manager watchdog expired"),
                Duration::from_secs(5),
            )
            .unwrap_or_else(|| panic!("SubDevice {k}: {:?}", rig.log.lock().unwrap()));
        assert!(l.contains("switch on disabled, torque 0"), "{l}");
    }
}
