//! One Veloce control step per law (criterion).
//!
//! The reference moves (the check pose of docs/paper.md's test vectors with non-zero `Ẋ_d`, `Ẍ_d`), and the measured
//! state alternates between two states 1e-5 rad apart on every iteration, so that the laws that
//! evaluate the model at the measured state do real warm-started Newton work on the forward
//! model, as in a 10 kHz loop. Every law goes through the factory and the `Controller` trait
//! object, as a runner uses it.
//!
//! Run briefly with
//! `cargo bench -p pkm-control --bench controllers -- --warm-up-time 1 --measurement-time 2`.
#![allow(missing_docs)] // `criterion_group!` generates an undocumented `pub fn`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use pkm_control::{build, Controller, ControllerConfig, JointState, Reference};
use pkm_model::{Robot, RobotDescription, Vector};

const TS: f64 = 1e-4;

struct Inputs {
    robot: Robot<4>,
    measured: [JointState<4>; 2],
    reference: Reference<4>,
    reference_yd: Reference<4>,
}

fn inputs() -> Inputs {
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let xd = Vector::<4>::new(0.2, -0.1, 0.05, 1.0);
    let xdd = Vector::<4>::new(3.0, 2.0, -1.0, 5.0);
    let (kin, qd, qdd) = robot.inverse_models(&x, &xd, &xdd).unwrap();
    let reference = Reference {
        q: kin.q,
        qd,
        qdd,
        x,
        yd: None,
    };
    let reference_yd = Reference {
        yd: Some(robot.regressor(&kin, &qd, &qdd)),
        ..reference
    };
    let dq = Vector::<4>::new(2e-3, -1e-3, 1.5e-3, -2.5e-3);
    let dqd = Vector::<4>::new(0.02, -0.03, 0.01, 0.04);
    let a = JointState {
        q: kin.q + dq,
        qd: qd + dqd,
    };
    let b = JointState {
        q: a.q + Vector::<4>::repeat(1e-5),
        qd: a.qd,
    };
    Inputs {
        robot,
        measured: [a, b],
        reference,
        reference_yd,
    }
}

fn bench_step(c: &mut Criterion, id: &str, law: &str, use_yd: bool) {
    let inp = inputs();
    let cfg = ControllerConfig::default_for(law).unwrap();
    let mut ctrl: Box<dyn Controller<4>> = build(&cfg, &inp.robot, TS).unwrap();
    let reference = if use_yd { inp.reference_yd } else { inp.reference };
    let mut tau = Vector::<4>::zeros();
    let mut k = 0usize;
    let mut t = 0.0;
    c.bench_function(id, |b| {
        b.iter(|| {
            k ^= 1;
            t += TS;
            ctrl.step(t, black_box(&inp.measured[k]), black_box(&reference), &mut tau)
                .unwrap();
            black_box(&tau);
        })
    });
    // Keep the adaptive estimates from drifting without bound over millions of iterations
    // (they would not change the cost, but keep the run representative).
    ctrl.reset();
}

fn regressor(c: &mut Criterion) {
    // The cost that precomputing Y_d removes from the loop: Y(q_d, q̇_d, q̈_d) at the desired
    // pose (kinematic state, J̇ q̇ and the regressor; no forward model).
    let inp = inputs();
    let r = inp.reference;
    c.bench_function("veloce/regressor Y_d (desired trajectory)", |b| {
        b.iter(|| {
            let kin = inp.robot.kinematics(black_box(&r.q), black_box(&r.x));
            black_box(inp.robot.regressor(&kin, &r.qd, &r.qdd))
        })
    });
}

fn controllers(c: &mut Criterion) {
    bench_step(c, "veloce/adaptive-tsm (precomputed Y_d)", "adaptive-tsm", true);
    bench_step(c, "veloce/adaptive-tsm (Y_d computed)", "adaptive-tsm", false);
    bench_step(c, "veloce/tsm (non-singular, model at measured state)", "tsm", false);
    bench_step(c, "veloce/standard-tsm", "standard-tsm", false);
    bench_step(c, "veloce/computed-torque", "computed-torque", false);
    bench_step(c, "veloce/augmented-pd", "augmented-pd", false);
    bench_step(c, "veloce/slotine-li", "slotine-li", false);
    bench_step(c, "veloce/pid", "pid", false);
    bench_step(c, "veloce/pd", "pd", false);
    regressor(c);
}

criterion_group!(benches, controllers);
criterion_main!(benches);
