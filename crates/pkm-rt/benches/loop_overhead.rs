//! The real-time loop's own cost per cycle (criterion).
//!
//! `Runner::cycle` against a [`NullRobot`] (a constant measurement, new tick every read) on a
//! clock that never sleeps, so that one iteration is one full cycle minus the wait: scheduler,
//! clock reads, measurement bookkeeping, watchdog, supervisor checks, the reference copy,
//! histograms, the tracking record and the overrun check.
//!
//! * `controller_step/tsm`: the controller alone, as the loop calls it;
//! * `cycle/null_controller`: the loop with a controller that writes zeros (the overhead);
//! * `cycle/tsm`: the loop with the controller; minus `controller_step/tsm`, the overhead
//!   again (the bound: ≤ 1 µs);
//! * `cycle/tsm_frames`: `cycle/tsm` with telemetry frames on, into a ring that a reader thread
//!   empties every millisecond; minus `cycle/tsm`, the cost of the frames per cycle.
//!
//! Run briefly with
//! `cargo bench -p pkm-rt --bench loop_overhead -- --warm-up-time 1 --measurement-time 3`.
#![allow(missing_docs)] // `criterion_group!` generates an undocumented `pub fn`

use std::sync::atomic::{AtomicBool, Ordering};

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use pkm_control::{build, ControlError, Controller, ControllerConfig, JointState, Reference, Snapshot};
use pkm_model::{Robot, RobotDescription, Theta, Vector};
use pkm_rt::{
    frame_ring, ConstantReference, Limits, NoSleepClock, NullRobot, OverrunAction, Runner, RunnerConfig, SafeTorque,
    Supervisor,
};

const RATE: u32 = 10_000;

struct Zero;

impl Controller<4> for Zero {
    fn law(&self) -> &'static str {
        "zero"
    }
    #[inline]
    fn step(
        &mut self,
        _t: f64,
        _m: &JointState<4>,
        _r: &Reference<4>,
        torque: &mut Vector<4>,
    ) -> Result<(), ControlError> {
        *torque = Vector::<4>::zeros();
        Ok(())
    }
    fn reset(&mut self) {}
    fn snapshot(&self) -> Snapshot<4> {
        Snapshot {
            law: "zero",
            steps: 0,
            integral: Vector::<4>::zeros(),
            theta: Theta::zeros(),
            x_guess: None,
            warm_start: None,
        }
    }
    fn restore(&mut self, _s: &Snapshot<4>) -> Result<(), ControlError> {
        Ok(())
    }
}

struct Setup {
    robot: Robot<4>,
    measured: JointState<4>,
    reference: ConstantReference<4>,
    limits: Limits<4>,
}

fn setup() -> Setup {
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let xd = Vector::<4>::new(0.2, -0.1, 0.05, 1.0);
    let xdd = Vector::<4>::new(3.0, 2.0, -1.0, 5.0);
    let (kin, qd, qdd) = robot.inverse_models(&x, &xd, &xdd).unwrap();
    let reference = ConstantReference(Reference {
        q: kin.q,
        qd,
        qdd,
        x,
        yd: Some(robot.regressor(&kin, &qd, &qdd)),
    });
    let measured = JointState {
        q: kin.q + Vector::<4>::new(2e-3, -1e-3, 1.5e-3, -2.5e-3),
        qd: qd + Vector::<4>::new(0.02, -0.03, 0.01, 0.04),
    };
    let limits = Limits {
        q_min: kin.q.add_scalar(-1.0),
        q_max: kin.q.add_scalar(1.0),
        qd_max: 100.0,
        torque_max: 127.0,
        torque_rate_max: 1e12,
        tracking_max: 1.0,
    };
    Setup {
        robot,
        measured,
        reference,
        limits,
    }
}

fn config() -> RunnerConfig {
    let mut cfg = RunnerConfig::new(RATE, 1 << 40);
    cfg.overrun.action = OverrunAction::Continue;
    cfg.overrun.grace_cycles = 0;
    cfg.watchdog_periods = u32::MAX;
    cfg
}

fn bench(c: &mut Criterion) {
    let s = setup();
    let mut g = c.benchmark_group("loop");

    let tsm = ControllerConfig::default_for("tsm").unwrap();
    let mut ctrl = build(&tsm, &s.robot, 1.0 / RATE as f64).unwrap();
    let mut tau = Vector::<4>::zeros();
    let r = s.reference.0;
    g.bench_function("controller_step/tsm", |b| {
        b.iter(|| {
            ctrl.step(0.0, black_box(&s.measured), black_box(&r), &mut tau).unwrap();
            black_box(&tau);
        })
    });

    let mut zero = Zero;
    let sup = Supervisor::new(s.limits, SafeTorque::Zero, 1.0 / RATE as f64).unwrap();
    let mut runner = Runner::new(
        config(),
        &mut zero,
        NullRobot::new(s.measured),
        NoSleepClock,
        &s.reference,
        sup.clone(),
    )
    .unwrap();
    runner.start().unwrap();
    g.bench_function("cycle/null_controller", |b| {
        b.iter(|| {
            assert!(runner.cycle().is_none());
        })
    });

    let mut ctrl = build(&tsm, &s.robot, 1.0 / RATE as f64).unwrap();
    let mut runner = Runner::new(
        config(),
        ctrl.as_mut(),
        NullRobot::new(s.measured),
        NoSleepClock,
        &s.reference,
        sup.clone(),
    )
    .unwrap();
    runner.start().unwrap();
    g.bench_function("cycle/tsm", |b| {
        b.iter(|| {
            assert!(runner.cycle().is_none());
        })
    });
    drop(runner);

    let mut ctrl = build(&tsm, &s.robot, 1.0 / RATE as f64).unwrap();
    let (sink, mut source) = frame_ring::<4>(1 << 15);
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            let mut last = 0;
            while !done.load(Ordering::Relaxed) {
                while let Some(f) = source.pop() {
                    last = f.cycle;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            black_box(last);
        });
        let mut runner = Runner::new(
            config(),
            ctrl.as_mut(),
            NullRobot::new(s.measured),
            NoSleepClock,
            &s.reference,
            sup,
        )
        .unwrap()
        .with_frames(sink);
        runner.start().unwrap();
        g.bench_function("cycle/tsm_frames", |b| {
            b.iter(|| {
                assert!(runner.cycle().is_none());
            })
        });
        done.store(true, Ordering::Relaxed);
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
