//! Lockstep reproduces the simulator bit for bit: the same scenario run by
//! `pkm_sim::run::Prepared::run` and by the real-time runner in lockstep — over loopback UDP
//! against the plant server, and in-process — gives the same `Metrics`, compared as library
//! values (every field: when `Metrics` grows, the comparison grows with it).
//!
//! The controller sees the measurements, its commands and its estimates; the plant server
//! sees the true state. Together they hold every field of the simulator's metrics:
//! `pkm_traj::recorder::combine` takes the true-state errors from the plant, the rest from
//! the controller.
//!
//! Nothing here depends on timing: lockstep has no deadlines.

use std::time::Duration;

use pkm_model::AnyRobot;
use pkm_plant::{PlantServer, ServerConfig, Session, SessionOptions, SetupRecord, SimPlant};
use pkm_rt::RobotInterface;
use pkm_rt::{RobotError, RunOutcome, RunStatus, StopCause, UdpClient, UdpClientConfig};
use pkm_sim::run::{load_robot, Prepared};
use pkm_traj::metrics::Metrics;
use pkm_traj::recorder::combine;

const LABEL: &str = "Adaptive TSM";

/// paper-s1 for `duration` s, with a steady window inside the run so that both windows are
/// compared.
fn prepared(duration: f64) -> Prepared<4> {
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = duration;
    sc.metrics.steady_window = Some([duration / 2.0, duration]);
    match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::new(*r, &sc, base.as_deref()).unwrap(),
        _ => unreachable!("paper-s1 is Veloce"),
    }
}

/// The session of `pkm rt --lockstep`, with its default options (the library's, not a copy).
fn run_lockstep<R: RobotInterface<4>>(p: &Prepared<4>, robot: R) -> RunOutcome<4> {
    let opts = SessionOptions {
        lockstep: true,
        watch_signals: false,
        ..SessionOptions::default()
    };
    let session = Session::new(p, LABEL, &p.scenario.controllers[LABEL], opts).unwrap();
    let out = session.run(robot, SetupRecord::default()).unwrap().outcome;
    assert_eq!(out.status, RunStatus::Completed, "{:?}", out.status);
    out
}

fn server_config(lockstep_timeout_ms: u64) -> ServerConfig {
    ServerConfig {
        bind: "127.0.0.1:0".into(),
        lockstep: true,
        once: true,
        command_timeout_ns: lockstep_timeout_ms * 1_000_000,
        ..ServerConfig::default()
    }
}

#[test]
fn lockstep_over_udp_reproduces_the_simulator_bit_for_bit() {
    let p = prepared(2.0);
    let sim = p.run(LABEL, &p.scenario.controllers[LABEL], None, &|_| {}).unwrap();
    assert!(sim.status.is_completed());

    let mut server = PlantServer::bind(&p, server_config(10_000)).unwrap();
    let addr = server.local_addr().to_string();
    let (out, summary) = std::thread::scope(|s| {
        let plant = s.spawn(move || server.run(&mut |_| {}));
        let client = UdpClient::<4>::connect(&addr, UdpClientConfig::lockstep(10_000_000_000)).unwrap();
        let out = run_lockstep(&p, client);
        (out, plant.join().unwrap())
    });

    let ctrl = out.metrics.clone().expect("recorded");
    let steady = out.steady_metrics.clone().expect("a steady window");
    assert!(
        ctrl.rmse_c_true_mm.is_nan(),
        "the controller does not see the true state"
    );
    assert_eq!(summary.session_reports.len(), 1, "{summary:?}");
    let session = &summary.session_reports[0];
    assert_eq!(session.end, "stopped by the controller");
    let plant = session.metrics.as_ref().expect("the plant recorded");
    let plant_steady = session.steady_metrics.as_ref().expect("a steady window");
    let sim_metrics = sim.metrics.as_ref().expect("the simulator recorded");

    // every field, from the two views of the run
    assert_eq!(combine(&ctrl, plant), *sim_metrics);
    assert_eq!(*plant, *sim_metrics, "the plant saw every tracking error");
    let sim_steady = sim.steady.as_ref().unwrap();
    assert_eq!(combine(&steady, plant_steady), *sim_steady);
    assert_eq!(*plant_steady, *sim_steady);
    // the estimates, seen by the controller only
    assert_eq!(out.estimates, sim.estimates);
    // and they are not trivially equal: the run tracked and adapted
    assert_eq!(sim_metrics.samples, 2_000);
    assert_eq!(sim_steady.samples, 1_000);
    assert!(sim_metrics.rmse_q_deg > 0.0 && sim_metrics.rmse_q_deg < 0.2);
    let est = sim.estimates.as_ref().expect("adaptive TSM has estimates");
    assert!(est.adapted[0] && est.final_value[0] > 0.0, "{est:?}");

    // one exchange per cycle, nothing lost, nothing stale
    let link = out.link.unwrap();
    assert_eq!(link.late_replies, 0);
    assert_eq!(link.rejected.total(), 0);
    assert_eq!(link.stale_commands, 0);
    assert_eq!(out.telemetry.missing_measurements, 0);
    assert_eq!(summary.rejected.total(), 0);
    // the plant applied the run's commands and the safe stop's (0.05 s), each one period
    let hold = 500;
    assert_eq!(summary.applied, 20_000 + hold);
    assert_eq!(session.ticks, 20_000 + hold);
    assert_eq!(session.applied, 20_000 + hold);
}

#[test]
fn lockstep_in_process_reproduces_the_simulator() {
    let p = prepared(1.0);
    let sim = p.run(LABEL, &p.scenario.controllers[LABEL], None, &|_| {}).unwrap();
    let out = run_lockstep(&p, SimPlant::new(&p).unwrap());
    let ctrl = out.metrics.unwrap();
    let sim_metrics = sim.metrics.expect("the simulator recorded");
    let truth = Metrics {
        rmse_c_true_mm: sim_metrics.rmse_c_true_mm,
        rmse_r_true_deg: sim_metrics.rmse_r_true_deg,
        ..Metrics::default()
    };
    assert_eq!(combine(&ctrl, &truth), sim_metrics);
    assert_eq!(out.estimates, sim.estimates);
    assert_eq!(out.records.len(), 1_000);
    // the records hold what the metrics were computed from
    let r = &out.records[500];
    assert_eq!(r.cycle, 5_000);
    assert!(r.theta.is_some());
}

#[test]
fn a_lost_answer_stops_a_lockstep_run_at_once_with_the_cause() {
    let p = prepared(1.0);
    // the 1000th reply (the START's answer is the first) is dropped: cycle 998's
    let cfg = ServerConfig {
        drop_every: 1_000,
        ..server_config(10_000)
    };
    let mut server = PlantServer::bind(&p, cfg).unwrap();
    let addr = server.local_addr().to_string();
    let (out, summary) = std::thread::scope(|s| {
        let plant = s.spawn(move || server.run(&mut |_| {}));
        let opts = SessionOptions {
            lockstep: true,
            watch_signals: false,
            connect_timeout_s: 1.0,
            ..SessionOptions::default()
        };
        let session = Session::new(&p, LABEL, &p.scenario.controllers[LABEL], opts).unwrap();
        let client = session.udp_plant(&addr).unwrap();
        let out = session.run(client, SetupRecord::default()).unwrap().outcome;
        (out, plant.join().unwrap())
    });
    match out.status {
        RunStatus::Stopped(e) => {
            assert_eq!(e.cycle, 998);
            assert_eq!(
                e.cause,
                StopCause::Link(RobotError::NoReply {
                    seq: 999,
                    waited_ms: 1000
                })
            );
            assert!(e
                .cause
                .describe(1e-4)
                .contains("no answer to command 999 within 1000 ms"));
        }
        s => panic!("{s:?}"),
    }
    assert_eq!(out.cycles_run, 999);
    assert_eq!(summary.dropped, 1);
    // a dead link gets no safe-torque hold, only the STOP
    assert_eq!(summary.stops, 1);
    assert_eq!(summary.applied, 999);
}

#[test]
fn a_silent_controller_ends_a_lockstep_session() {
    let p = prepared(1.0);
    let mut server = PlantServer::bind(&p, server_config(100)).unwrap();
    let addr = server.local_addr().to_string();
    let summary = std::thread::scope(|s| {
        let plant = s.spawn(move || server.run(&mut |_| {}));
        let mut client = UdpClient::<4>::connect(&addr, UdpClientConfig::lockstep(1_000_000_000)).unwrap();
        let m0 = client.start(Duration::from_secs(5)).unwrap();
        assert_eq!(m0.tick, 0);
        // then nothing: the session ends after the command timeout, wherever the plant is
        plant.join().unwrap()
    });
    assert_eq!(summary.brake_events, 1);
    assert_eq!(summary.ticks, 0, "lockstep: no command, no time");
    assert_eq!(summary.session_reports[0].end, "command timeout");
}
