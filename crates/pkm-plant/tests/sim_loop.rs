//! The loop against the in-process simulated Veloce: it tracks, the supervisor stops it with
//! the right cause (lockstep: deterministic), and in real time it keeps its schedule (that
//! one needs a quiet machine and runs with `scripts/rt-timing.sh`).

use pkm_model::AnyRobot;
use pkm_plant::SimPlant;
use pkm_rt::{
    report, wait, Limits, MonotonicClock, NoSleepClock, OverrunAction, RunStatus, Runner, RunnerConfig, SafeTorque,
    Supervisor,
};
use pkm_sim::run::{load_robot, Prepared};

fn prepared(duration: f64) -> Prepared<4> {
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = duration;
    match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::new(*r, &sc, base.as_deref()).unwrap(),
        _ => unreachable!(),
    }
}

fn limits(p: &Prepared<4>) -> Limits<4> {
    let q0 = p.table.sample(0).q;
    Limits {
        q_min: q0.add_scalar(-1.0),
        q_max: q0.add_scalar(1.0),
        qd_max: 57.6,
        torque_max: 127.0,
        torque_rate_max: 2.54e5,
        tracking_max: 0.2,
    }
}

fn lockstep(cycles: u64) -> RunnerConfig {
    let mut cfg = RunnerConfig::new(10_000, cycles);
    cfg.lockstep = true;
    cfg
}

#[test]
fn tracks_the_reference_in_lockstep() {
    let p = prepared(1.0);
    let mut ctrl = pkm_control::build(&p.scenario.controllers["TSM"], &p.robot, 1e-4).unwrap();
    let cfg = lockstep(p.table.steps as u64);
    let sup = Supervisor::new(limits(&p), SafeTorque::Damping { gain: 2.0 }, 1e-4).unwrap();
    let mut r = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p).unwrap(),
        NoSleepClock,
        p.table.as_ref(),
        sup,
    )
    .unwrap();
    let out = r.run().unwrap();
    assert_eq!(out.status, RunStatus::Completed);
    assert_eq!(out.cycles_run, 10_000);
    let tr = report::tracking(&p.robot, &out.records, 10_000, cfg.record_every, out.torque_tv)
        .expect("1000 recorded samples");
    assert_eq!(tr.samples, 1_000);
    // `pkm simulate paper-s1 --controller tsm --duration 1`: RMSE_q 0.0076 deg, RMSE_c 0.028 mm
    assert!((tr.rmse_q_deg - 0.00756).abs() < 5e-5, "{tr:?}");
    assert!((tr.rmse_c_mm - 0.02818).abs() < 5e-4, "{tr:?}");
    assert_eq!(out.telemetry.compute.count(), 10_000 - cfg.overrun.grace_cycles);
    assert_eq!(out.telemetry.missing_measurements, 0);
}

#[test]
fn a_limit_violation_stops_safely_with_its_cause() {
    let p = prepared(0.5);
    let mut ctrl = pkm_control::build(&p.scenario.controllers["TSM"], &p.robot, 1e-4).unwrap();
    let cfg = lockstep(p.table.steps as u64);
    // the arms need more than 0.2 N·m against gravity
    let mut l = limits(&p);
    l.torque_max = 0.2;
    let sup = Supervisor::new(l, SafeTorque::Damping { gain: 2.0 }, 1e-4).unwrap();
    let mut r = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p).unwrap(),
        NoSleepClock,
        p.table.as_ref(),
        sup,
    )
    .unwrap();
    let out = r.run().unwrap();
    match &out.status {
        RunStatus::Stopped(e) => {
            assert_eq!(e.cause.kind(), "torque-limit");
            assert_eq!(e.cycle, 0, "the very first command");
            assert!(
                e.cause.describe(1e-4).contains("limit ±0.200"),
                "{}",
                e.cause.describe(1e-4)
            );
        }
        s => panic!("{s:?}"),
    }
    // tracking error limit: a tiny window trips on the first nonzero error
    let mut ctrl = pkm_control::build(
        &pkm_control::ControllerConfig::default_for("pd").unwrap(),
        &p.robot,
        1e-4,
    )
    .unwrap();
    let mut l = limits(&p);
    l.tracking_max = 1e-6;
    let sup = Supervisor::new(l, SafeTorque::Zero, 1e-4).unwrap();
    let mut r = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p).unwrap(),
        NoSleepClock,
        p.table.as_ref(),
        sup,
    )
    .unwrap();
    let out = r.run().unwrap();
    match out.status {
        RunStatus::Stopped(e) => {
            assert_eq!(e.cause.kind(), "tracking-error");
            assert!(e.cycle > 0 && e.cycle < 1_000, "{}", e.cycle);
        }
        s => panic!("{s:?}"),
    }
}

/// Real time, 0.5 s at 10 kHz with the wait mode `--wait auto` would choose: the wall clock
/// follows the schedule and the timing statistics are filled.
#[test]
#[ignore = "needs a quiet machine: scripts/rt-timing.sh"]
fn real_time_run_keeps_its_schedule() {
    let p = prepared(0.5);
    let mut ctrl = pkm_control::build(&p.scenario.controllers["TSM"], &p.robot, 1e-4).unwrap();
    let mut cfg = RunnerConfig::new(10_000, p.table.steps as u64);
    cfg.overrun.action = OverrunAction::Continue;
    cfg.overrun.grace_cycles = 500;
    let choice = wait::choose(
        wait::WaitRequest::Auto,
        Some(wait::calibrate(100_000, 100_000_000)),
        100_000,
        false,
    );
    cfg.wait = choice.mode;
    let sup = Supervisor::new(limits(&p), SafeTorque::Zero, 1e-4).unwrap();
    let mut r = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p).unwrap(),
        MonotonicClock,
        p.table.as_ref(),
        sup,
    )
    .unwrap();
    let out = r.run().unwrap();
    assert_eq!(out.status, RunStatus::Completed);
    // the wall clock followed the schedule: 5000 periods of 100 µs
    assert!(out.elapsed_s > 0.4999 && out.elapsed_s < 0.52, "{}", out.elapsed_s);
    let t = &out.telemetry;
    assert_eq!(out.cycles_run + t.skipped_cycles, 5_000);
    assert!(t.misses <= 5, "{} misses ({})", t.misses, choice.reason);
    let per = t.period.summary();
    assert!((per.p50_us - 100.0).abs() < 10.0, "{per:?}");
    let lat = t.lateness.summary();
    assert_eq!(lat.count, 4_500 - t.skipped_cycles.min(4_500));
    assert!(lat.p99_us < 50.0, "{lat:?} ({})", choice.reason);
}
