//! The real-time cycle allocates nothing: `Runner::cycle` against the in-process plant and
//! against the UDP client (the plant server runs in another thread, whose allocations are not
//! counted), with the metrics recorder on; and the safe-stop path — the cycle that finds a
//! stop cause, then the safe-torque hold and the session's end — allocates nothing either
//! (the report is built after it). With telemetry frames on (a ring the reader never empties,
//! so that both the push and the drop-and-count paths run), the cycle allocates nothing
//! either; with online tuning on (gain changes taken from their ring at a cycle boundary,
//! ramped over many cycles, acknowledged), the cycle allocates nothing either.
//!
//! `pkm_testkit::CountingAllocator` counts this thread's allocations while
//! `pkm_testkit::allocations` runs a closure. Everything measured runs in one `#[test]`, in
//! lockstep (no timing involved).

use std::hint::black_box;

use pkm_model::AnyRobot;
use pkm_plant::{PlantServer, ServerConfig, SimPlant};
use pkm_rt::{
    frame_ring, Clock, Limits, NoSleepClock, RobotInterface, RunStatus, Runner, RunnerConfig, SafeTorque, StopCause,
    StopEvent, Supervisor, UdpClient, UdpClientConfig,
};
use pkm_sim::run::{load_robot, Prepared};
use pkm_testkit::allocations;
use pkm_traj::recorder::{RecorderConfig, TrackingRecorder};

#[global_allocator]
static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;

const LABEL: &str = "Adaptive TSM";

fn prepared() -> Prepared<4> {
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = 1.0;
    match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::new(*r, &sc, base.as_deref()).unwrap(),
        _ => unreachable!(),
    }
}

fn supervisor(p: &Prepared<4>, torque_max: f64) -> Supervisor<4> {
    let limits = Limits::around_reference(
        (0..p.table.steps).map(|k| p.table.sample(k).q),
        0.3,
        57.6,
        torque_max,
        1.27e6,
        0.2,
    )
    .unwrap();
    Supervisor::new(limits, SafeTorque::Damping { gain: 2.0 }, 1e-4).unwrap()
}

/// Starts a runner with the recorder, runs 100 cycles to warm up, then counts the
/// allocations of the next 3000 cycles (300 of them record steps, with the forward model).
/// `lockstep: false` runs the real-time path (deadlines, lateness, overrun bookkeeping) on a
/// clock that never sleeps.
fn count_cycles<R: RobotInterface<4>>(p: &Prepared<4>, robot: R, lockstep: bool, what: &str) {
    count_cycles_with(p, robot, lockstep, false, what)
}

/// [`count_cycles`], with telemetry frames into a ring of 1000 that nobody reads when
/// `frames`: the first 1000 frames are kept, the other 2100 dropped and counted.
fn count_cycles_with<R: RobotInterface<4>>(p: &Prepared<4>, robot: R, lockstep: bool, frames: bool, what: &str) {
    let config = &p.scenario.controllers[LABEL];
    let mut ctrl = pkm_control::build(config, &p.robot, 1e-4).unwrap();
    let mut cfg = RunnerConfig::new(10_000, p.table.steps as u64);
    cfg.lockstep = lockstep;
    cfg.overrun.grace_cycles = 0;
    let rec = TrackingRecorder::new(
        RecorderConfig::for_run((0.0, 1.0), Some((0.5, 1.0)), 10, 10_000, Some(config.adapted())),
        p.table.sample(0).x,
    );
    let mut runner = Runner::new(
        cfg,
        ctrl.as_mut(),
        robot,
        NoSleepClock,
        p.table.as_ref(),
        supervisor(p, 127.0),
    )
    .unwrap()
    .with_tracking(&p.robot, rec);
    let (sink, source) = frame_ring::<4>(1_000);
    if frames {
        runner = runner.with_frames(sink);
    }
    let n = warm_then_count(&mut runner, what);
    assert_eq!(runner.cycle_index(), 3_100);
    assert_eq!(n, 0, "{what}: {n} allocations in 3000 cycles");
    if frames {
        assert_eq!(source.len(), 1_000, "{what}: the ring holds its capacity");
        assert_eq!(
            source.dropped(),
            2_100,
            "{what}: the frames that did not fit are counted"
        );
    }
    // the end of the session: safe-torque hold, then STOP
    let n = allocations(|| {
        black_box(runner.safe_stop(&RunStatus::Completed));
    });
    assert_eq!(n, 0, "{what}: the safe stop allocated {n} times");
}

/// 3000 counted cycles of a tunable controller with gain changes due inside them: one ramped
/// over 1000 cycles (from cycle 150), one at once (cycle 1200), one of a gain ramping already
/// (cycle 600); each taken, ramped and acknowledged without allocating.
fn count_tuned_cycles(p: &Prepared<4>, lockstep: bool, what: &str) {
    use pkm_model::Vector;
    use pkm_rt::tuning::{tuning_ring, GainChange};
    let config = &p.scenario.controllers[LABEL];
    let mut ctrl = pkm_control::build_tunable(config, &p.robot, 1e-4).unwrap();
    let mut cfg = RunnerConfig::new(10_000, p.table.steps as u64);
    cfg.lockstep = lockstep;
    cfg.overrun.grace_cycles = 0;
    let (mut tx, rx) = tuning_ring::<4>(8);
    let change = |seq, index, v: f64, ramp_cycles, not_before| GainChange {
        seq,
        index,
        value: Vector::<4>::repeat(v),
        ramp_cycles,
        not_before,
    };
    tx.push(change(1, 0, 1100.0, 1_000, 150)).unwrap();
    tx.push(change(2, 0, 1200.0, 1_000, 600)).unwrap();
    tx.push(change(3, 1, 40.0, 1, 1_200)).unwrap();
    {
        let mut runner = Runner::new_tunable(
            cfg,
            ctrl.as_mut(),
            SimPlant::new(p).unwrap(),
            NoSleepClock,
            p.table.as_ref(),
            supervisor(p, 127.0),
            rx,
        )
        .unwrap();
        let n = warm_then_count(&mut runner, what);
        assert_eq!(n, 0, "{what}: {n} allocations in 3000 cycles");
    }
    let acks: Vec<(u64, u64)> = std::iter::from_fn(|| tx.applied()).map(|a| (a.seq, a.cycle)).collect();
    assert_eq!(acks, vec![(1, 150), (2, 600), (3, 1_200)], "{what}");
    // the ramp of gain 0 restarted at 600 from where it was, and ended at 1599
    assert_eq!(*ctrl.gain_mut(0).unwrap(), Vector::<4>::repeat(1200.0), "{what}");
    assert_eq!(*ctrl.gain_mut(1).unwrap(), Vector::<4>::repeat(40.0), "{what}");
}

#[test]
fn real_time_cycles_and_the_safe_stop_allocate_nothing() {
    // the counter counts: a Vec allocates
    assert!(allocations(|| drop(black_box(vec![1u8; 16]))) > 0);
    let p = prepared();

    // in-process plant, lockstep and real time
    count_cycles(&p, SimPlant::new(&p).unwrap(), true, "in-process plant, lockstep");
    count_cycles(&p, SimPlant::new(&p).unwrap(), false, "in-process plant, real time");
    count_cycles_with(
        &p,
        SimPlant::new(&p).unwrap(),
        true,
        true,
        "in-process plant, lockstep, frames",
    );
    count_cycles_with(
        &p,
        SimPlant::new(&p).unwrap(),
        false,
        true,
        "in-process plant, real time, frames",
    );

    count_tuned_cycles(&p, true, "in-process plant, lockstep, tuning");
    count_tuned_cycles(&p, false, "in-process plant, real time, tuning");

    // UDP client against the plant server in another thread
    let cfg = ServerConfig {
        bind: "127.0.0.1:0".into(),
        lockstep: true,
        once: true,
        command_timeout_ns: 30_000_000_000,
        ..ServerConfig::default()
    };
    let mut server = PlantServer::bind(&p, cfg).unwrap();
    let addr = server.local_addr().to_string();
    std::thread::scope(|s| {
        let plant = s.spawn(move || server.run(&mut |_| {}));
        let client = UdpClient::<4>::connect(&addr, UdpClientConfig::lockstep(30_000_000_000)).unwrap();
        count_cycles(&p, client, true, "UDP client");
        let summary = plant.join().unwrap();
        assert_eq!(summary.rejected.total(), 0);
        assert_eq!(summary.stops, 1);
        assert_eq!(summary.applied, 3_100 + 500, "the cycles and the safe-stop hold");
    });

    // the stop path: a torque limit the first command exceeds
    let mut ctrl = pkm_control::build(&p.scenario.controllers[LABEL], &p.robot, 1e-4).unwrap();
    let mut cfg = RunnerConfig::new(10_000, p.table.steps as u64);
    cfg.lockstep = true;
    let mut runner = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(&p).unwrap(),
        NoSleepClock,
        p.table.as_ref(),
        supervisor(&p, 0.2),
    )
    .unwrap();
    runner.start().unwrap();
    let mut cause = None;
    let mut torque = None;
    let n = allocations(|| {
        cause = runner.cycle();
        if let Some(c) = cause {
            let status = RunStatus::Stopped(StopEvent {
                cause: c,
                cycle: 0,
                t: 0.0,
                wall_s: 0.0,
            });
            torque = Some(runner.safe_stop(&status));
        }
    });
    assert!(matches!(cause, Some(StopCause::TorqueLimit { .. })), "{cause:?}");
    assert!(torque.is_some());
    assert_eq!(
        n, 0,
        "the stop path allocated {n} times before the safe torque was sent"
    );
    // the words come afterwards, when reporting
    assert!(cause.unwrap().describe(1e-4).contains("torque limit"));
}

/// Starts `runner`, runs 100 cycles to warm it up, then counts the allocations of 3000 more
/// (none of which may stop the run).
fn warm_then_count<R: RobotInterface<4>, C: Clock>(runner: &mut Runner<'_, 4, R, C>, what: &str) -> usize {
    runner.start().unwrap();
    for _ in 0..100 {
        assert_eq!(runner.cycle(), None);
    }
    let mut stops = 0;
    let n = allocations(|| {
        for _ in 0..3_000 {
            if black_box(runner.cycle()).is_some() {
                stops += 1;
            }
        }
    });
    assert_eq!(stops, 0, "{what}: the run stopped");
    n
}
