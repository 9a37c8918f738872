//! The session's unit tests: refused options named by their variant, lockstep runs.

use super::*;
use pkm_rt::{OverrunAction, SafeTorque};

fn prepared() -> Prepared<4> {
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = 0.01;
    let robot = match pkm_sim::run::load_robot(&sc, base.as_deref()).unwrap() {
        pkm_model::AnyRobot::Four(r) => *r,
        _ => unreachable!(),
    };
    Prepared::new(robot, &sc, base.as_deref()).unwrap()
}

fn refused(p: &Prepared<4>, opts: SessionOptions) -> SessionError {
    let (label, cfg) = select_controller(&p.scenario, "tsm").unwrap();
    match Session::new(p, &label, &cfg, opts) {
        Err(e) => e,
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn every_refused_option_is_named_by_its_variant_not_by_text() {
    let p = prepared();
    let d = SessionOptions::default;
    let cases: Vec<(SessionOptions, SessionOption)> = vec![
        (SessionOptions { grace_s: -1.0, ..d() }, SessionOption::Grace),
        (
            SessionOptions {
                stop_hold_s: f64::INFINITY,
                ..d()
            },
            SessionOption::StopHold,
        ),
        (
            SessionOptions {
                connect_timeout_s: 0.0,
                ..d()
            },
            SessionOption::ConnectTimeout,
        ),
        (
            SessionOptions {
                reply_wait_s: Some(-1.0),
                ..d()
            },
            SessionOption::ReplyWait,
        ),
        (
            SessionOptions {
                watchdog_periods: 0,
                ..d()
            },
            SessionOption::Watchdog,
        ),
        (
            SessionOptions {
                overrun: OverrunAction::Stop { consecutive: 0 },
                ..d()
            },
            SessionOption::Overrun,
        ),
        (
            SessionOptions {
                position_margin: -0.1,
                ..d()
            },
            SessionOption::PositionMargin,
        ),
        // a margin that turns the window inside out: refused by the window's own check
        (
            SessionOptions {
                position_margin: -2.0,
                ..d()
            },
            SessionOption::PositionMargin,
        ),
        (
            SessionOptions {
                velocity_limit: Some(0.0),
                ..d()
            },
            SessionOption::VelocityLimit,
        ),
        (
            SessionOptions {
                torque_limit: Some(-1.0),
                ..d()
            },
            SessionOption::TorqueLimit,
        ),
        (
            SessionOptions {
                torque_rate_limit: Some(0.0),
                ..d()
            },
            SessionOption::TorqueRateLimit,
        ),
        (
            SessionOptions {
                tracking_limit: Some(-0.1),
                ..d()
            },
            SessionOption::TrackingLimit,
        ),
        (
            SessionOptions {
                safe_torque: SafeTorque::Damping { gain: -2.0 },
                ..d()
            },
            SessionOption::SafeTorque,
        ),
        (
            SessionOptions {
                wait: Some(WaitMode::Spin { margin_ns: 0 }),
                ..d()
            },
            SessionOption::Wait,
        ),
    ];
    for (opts, want) in cases {
        match refused(&p, opts.clone()) {
            SessionError::Invalid { option, .. } => assert_eq!(option, want, "{opts:?}"),
            e => panic!("{opts:?}: {e}"),
        }
    }
}

#[test]
fn errors_are_worded_with_the_callers_names() {
    let p = prepared();
    let e = refused(
        &p,
        SessionOptions {
            grace_s: -1.0,
            ..SessionOptions::default()
        },
    );
    assert_eq!(e.to_string(), "grace_s = -1: allowed a finite duration ≥ 0 s");
    assert_eq!(
        e.describe_with(|_| "--grace".into()),
        "--grace = -1: allowed a finite duration ≥ 0 s"
    );
    let e = refused(
        &p,
        SessionOptions {
            torque_limit: Some(-1.0),
            ..SessionOptions::default()
        },
    );
    assert!(
        e.describe_with(|_| "--torque-limit".into())
            .starts_with("--torque-limit: torque_max = -1"),
        "{e}"
    );
}

#[test]
fn the_defaults_make_a_session_that_runs_in_lockstep_as_the_simulator() {
    let p = prepared();
    let (label, cfg) = select_controller(&p.scenario, "Adaptive TSM").unwrap();
    let s = Session::new(
        &p,
        &label,
        &cfg,
        SessionOptions {
            lockstep: true,
            watch_signals: false,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(s.rate_hz(), 10_000);
    assert_eq!(s.runner_config().watchdog_periods, 100);
    assert_eq!(s.runner_config().overrun.grace_cycles, 2000);
    let plant = s.sim_plant().unwrap();
    let run = s.run(plant, SetupRecord::default()).unwrap();
    assert!(run.stop_words().is_none(), "{:?}", run.stop_words());
    assert_eq!(run.report.controller, "Adaptive TSM");
    assert_eq!(run.report.cycles_run, 100);
    let sim = p.run(&label, &cfg, None, &|_| {}).unwrap();
    let (a, b) = (run.outcome.metrics.unwrap(), sim.metrics.unwrap());
    assert_eq!(a.rmse_q_deg.to_bits(), b.rmse_q_deg.to_bits());
    assert_eq!(a.e_tau.to_bits(), b.e_tau.to_bits());
}

#[test]
fn a_name_that_is_neither_label_nor_law_lists_what_the_scenario_has() {
    let p = prepared();
    let e = select_controller(&p.scenario, "nope").unwrap_err();
    assert!(
        e.contains("not in scenario paper-s1") && e.contains("adaptive-tsm"),
        "{e}"
    );
    assert_eq!(select_controller(&p.scenario, "pd").unwrap().1.law(), "pd");
}
