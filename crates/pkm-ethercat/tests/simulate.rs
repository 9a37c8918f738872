//! A 10 s paper-s1 Adaptive TSM run over EtherCAT, against the virtual drives on a veth pair
//! (needs root: skipped with a printed reason otherwise), gives the tracking of `pkm
//! simulate` with the same sensor model: the simulated robot's encoder is the hardware
//! file's (20000 counts per revolution) in both, and `pkm simulate` gets one more sample of
//! delay (`actuators.delay_samples` 2 instead of 1), the fieldbus's: the torque computed from
//! the inputs of frame k reaches the drives in frame k + 1.
//!
//! What still differs, and why the match is close but not exact: the drives take the target
//! torque in per mille of the rated torque (0x6071, 0.127 N·m for 127 N·m), and report the
//! velocity in whole counts per second (0x606C, 3.1e-4 rad/s). Everything else (the reference,
//! the plant, its integrator, the encoder, the controller) is the same code on the same
//! numbers.
//!
//! Lockstep: the virtual drives advance the plant one period per process-data frame and the
//! loop waits for each answer, so the run is deterministic and does not depend on the
//! machine's timing (10 kHz real time is measured by `scripts/ethercat-timing.sh`).

use std::time::Instant;

use pkm_ethercat::EthercatRobot;
use pkm_model::AnyRobot;
use pkm_plant::session::select_controller;
use pkm_plant::{Session, SessionOptions, SetupRecord};
use pkm_sim::run::{load_robot, Prepared};
use pkm_traj::metrics::Metrics;

mod common;
use common::{hw, skip_reason, Rig, SERIAL};

const RATE: f64 = 10_000.0;
/// The loop's period at [`RATE`] (SYNC0's cycle).
const PERIOD: std::time::Duration = std::time::Duration::from_micros(100);
const DURATION: f64 = 10.0;
const LABEL: &str = "Adaptive TSM";

fn prepared(counts_per_rev: f64, delay_samples: usize) -> Prepared<4> {
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.control_rate = RATE;
    sc.duration = DURATION;
    sc.sensors.counts_per_rev = counts_per_rev;
    sc.actuators.delay_samples = delay_samples;
    match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::new(*r, &sc, base.as_deref()).unwrap(),
        _ => panic!("paper-s1 is a 4-joint robot"),
    }
}

fn words(m: &Metrics) -> String {
    format!(
        "RMSE_c {:.5} mm, RMSE_r {:.5} deg, RMSE_q {:.6} deg, max_c {:.4} mm, max_q {:.5} deg, E_tau {:.3} N·m, max_tau {:.3} N·m",
        m.rmse_c_mm, m.rmse_r_deg, m.rmse_q_deg, m.max_c_mm, m.max_q_deg, m.e_tau, m.max_tau
    )
}

/// |a − b| / |b|.
fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn a_10_s_adaptive_tsm_run_over_ethercat_matches_pkm_simulate() {
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // the drives' own limit at their rated torque: the supervisor's (the scenario's 127 N·m)
    // is the one that matters here, as in the simulator
    let mut hw = hw();
    for a in &mut hw.axes {
        a.torque_limit = a.rated_torque;
    }
    let counts = f64::from(hw.axes[0].counts_per_rev) * hw.axes[0].gear_ratio;
    assert!(hw
        .axes
        .iter()
        .all(|a| f64::from(a.counts_per_rev) * a.gear_ratio == counts));
    let rig = Rig::new(
        "sim",
        &[
            "--rate",
            &RATE.to_string(),
            "--duration",
            &DURATION.to_string(),
            "--counts-per-rev",
            &counts.to_string(),
        ],
    );

    // over EtherCAT, as `pkm rt --lockstep` runs it
    let p = prepared(counts, 1);
    let (label, config) = select_controller(&p.scenario, LABEL).unwrap();
    let opts = SessionOptions {
        lockstep: true,
        connect_timeout_s: 20.0,
        watch_signals: false,
        ..SessionOptions::default()
    };
    let session = Session::new(&p, &label, &config, opts).unwrap();
    let robot = EthercatRobot::<4>::open(&rig.iface, &hw, PERIOD).expect("bus to OP");
    // distributed clocks (the example's default): SYNC0 at 100 µs on every drive
    assert_eq!(robot.sync0().unwrap(), [(true, 100_000); 4]);
    let t0 = Instant::now();
    let run = session.run(robot, SetupRecord::default()).expect("the run");
    let wall = t0.elapsed();
    assert!(run.stop_words().is_none(), "{:?}", run.stop_words());
    let ecat = run.outcome.metrics.clone().expect("metrics");

    // `pkm simulate`, the same sensors, one more sample of delay
    let q = prepared(counts, 2);
    let sim = q.run(&label, &config, None, &|_| {}).unwrap();
    assert!(sim.status.is_completed(), "{:?}", sim.status);
    let sim = sim.metrics.expect("metrics");
    eprintln!(
        "{} cycles over EtherCAT in {:.1} s\n  EtherCAT: {}\n  simulate: {}",
        run.outcome.cycles_run,
        wall.as_secs_f64(),
        words(&ecat),
        words(&sim)
    );
    assert_eq!(ecat.samples, sim.samples, "the same recorded samples");
    // measured: the tracking errors within 0.1 %, E_tau within 0.03 % (docs/ethercat.md);
    // asserted with a margin of ten
    for (what, a, b) in [
        ("RMSE_c", ecat.rmse_c_mm, sim.rmse_c_mm),
        ("RMSE_r", ecat.rmse_r_deg, sim.rmse_r_deg),
        ("RMSE_q", ecat.rmse_q_deg, sim.rmse_q_deg),
        ("max_c", ecat.max_c_mm, sim.max_c_mm),
        ("max_q", ecat.max_q_deg, sim.max_q_deg),
        ("E_tau", ecat.e_tau, sim.e_tau),
    ] {
        assert!(
            rel(a, b) <= 0.01,
            "{what}: EtherCAT {a} vs simulate {b} ({:.3} %)",
            100.0 * rel(a, b)
        );
    }
    // the largest torque: within two steps of the drives' torque resolution
    let step = hw.axes[0].rated_torque / 1000.0;
    assert!(
        (ecat.max_tau - sim.max_tau).abs() <= 2.0 * step,
        "max_tau: EtherCAT {} vs simulate {}",
        ecat.max_tau,
        sim.max_tau
    );
    // for scale (printed, not asserted): at 10 kHz one sample of delay moves these metrics by
    // about as much as the torque resolution does
    let r = prepared(counts, 1).run(&label, &config, None, &|_| {}).unwrap();
    let one = r.metrics.expect("metrics");
    eprintln!("  simulate, delay 1: {}", words(&one));
}
