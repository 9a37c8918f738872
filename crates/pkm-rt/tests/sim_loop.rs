//! The loop against the in-process simulated Veloce: it tracks, reports its timing, and the
//! supervisor stops it with the right cause.

use pkm_model::AnyRobot;
use pkm_rt::{
    report, Limits, MonotonicClock, NoSleepClock, RunStatus, Runner, RunnerConfig, SafeTorque, SimPlant, Supervisor,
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

#[test]
fn tracks_the_reference_flat_out() {
    let p = prepared(1.0);
    let mut ctrl = pkm_control::build(&p.scenario.controllers["TSM"], &p.robot, 1e-4).unwrap();
    let cfg = RunnerConfig::new(10_000, p.table.steps as u64);
    let sup = Supervisor::new(limits(&p), SafeTorque::Damping { gain: 2.0 }, 1e-4);
    let mut r = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p),
        NoSleepClock,
        p.table.as_ref(),
        sup,
    );
    let out = r.run().unwrap();
    assert_eq!(out.status, RunStatus::Completed);
    assert_eq!(out.cycles_run, 10_000);
    let tr = report::tracking(&p.robot, &out.records, 10_000, cfg.record_every, out.torque_tv);
    assert_eq!(tr.samples, 1_000);
    assert!(tr.rmse_q_deg < 0.05, "{tr:?}");
    assert!(tr.rmse_c_mm < 0.2, "{tr:?}");
    assert!(out.telemetry.compute.count() > 0);
}

#[test]
fn real_time_run_reports_timing() {
    let p = prepared(0.3);
    let mut ctrl = pkm_control::build(&p.scenario.controllers["TSM"], &p.robot, 1e-4).unwrap();
    let mut cfg = RunnerConfig::new(10_000, p.table.steps as u64);
    cfg.overrun.action = pkm_rt::OverrunAction::Continue;
    cfg.overrun.grace_cycles = 100;
    let sup = Supervisor::new(limits(&p), SafeTorque::Zero, 1e-4);
    let mut r = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p),
        MonotonicClock,
        p.table.as_ref(),
        sup,
    );
    let out = r.run().unwrap();
    assert_eq!(out.status, RunStatus::Completed);
    // the wall clock followed the schedule: 3000 periods of 100 µs
    assert!(out.elapsed_s > 0.299 && out.elapsed_s < 0.5, "{}", out.elapsed_s);
    let lat = out.telemetry.lateness.summary();
    assert!(lat.count > 2_000 && lat.p50_us > 0.0, "{lat:?}");
    let per = out.telemetry.period.summary();
    assert!(per.p50_us > 90.0 && per.p50_us < 200.0, "{per:?}");
    assert_eq!(out.cycles_run + out.telemetry.skipped_cycles, 3_000);
}

#[test]
fn a_limit_violation_stops_safely_with_its_cause() {
    let p = prepared(0.5);
    let mut ctrl = pkm_control::build(&p.scenario.controllers["TSM"], &p.robot, 1e-4).unwrap();
    let cfg = RunnerConfig::new(10_000, p.table.steps as u64);
    // the arms need more than 0.2 N·m against gravity
    let mut l = limits(&p);
    l.torque_max = 0.2;
    let sup = Supervisor::new(l, SafeTorque::Damping { gain: 2.0 }, 1e-4);
    let mut r = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p),
        NoSleepClock,
        p.table.as_ref(),
        sup,
    );
    let out = r.run().unwrap();
    match &out.status {
        RunStatus::Stopped(e) => {
            assert_eq!(e.cause.kind(), "torque-limit");
            assert!(
                e.cause.describe(1e-4).contains("limit ±0.200"),
                "{}",
                e.cause.describe(1e-4)
            );
        }
        s => panic!("{s:?}"),
    }
    // tracking error limit: a tiny window trips during the start-up transient or on noise
    let mut ctrl = pkm_control::build(
        &pkm_control::ControllerConfig::default_for("pd").unwrap(),
        &p.robot,
        1e-4,
    )
    .unwrap();
    let mut l = limits(&p);
    l.tracking_max = 1e-6;
    let sup = Supervisor::new(l, SafeTorque::Zero, 1e-4);
    let mut r = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p),
        NoSleepClock,
        p.table.as_ref(),
        sup,
    );
    match r.run().unwrap().status {
        RunStatus::Stopped(e) => assert_eq!(e.cause.kind(), "tracking-error"),
        s => panic!("{s:?}"),
    }
}
