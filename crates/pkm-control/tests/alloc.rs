//! `Controller::step` allocates nothing, for every law built by the factory.
//!
//! `pkm_testkit::CountingAllocator` counts this thread's allocations; everything
//! (controllers, inputs) is built first, and only the steps are inside the measured window.

mod common;

use common::{build_default, veloce, Trajectory, TS};
use pkm_control::{Controller, ControllerConfig, JointState, PdGains, Reference, LAW_NAMES};
use pkm_model::Vector;

/// One sample of inputs: measured state and reference.
type Sample = (JointState<4>, Reference<4>);

#[global_allocator]
static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;

use pkm_testkit::allocations;

#[test]
fn step_allocates_nothing_for_any_law() {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    // Inputs: a varying measurement around a moving reference, prepared up front; once with
    // and once without a precomputed Y_d.
    let samples: Vec<Sample> = (0..200)
        .map(|k| {
            let r = traj.reference(&robot, 0.2 + k as f64 * TS);
            let off = Vector::<4>::from_fn(|j, _| 1e-3 * (0.3 * k as f64 + j as f64).sin());
            (
                JointState {
                    q: r.q + off,
                    qd: r.qd + off * 10.0,
                },
                r,
            )
        })
        .collect();
    let with_yd: Vec<Sample> = samples
        .iter()
        .map(|(m, r)| {
            let kin = robot.kinematics(&r.q, &r.x);
            let yd = robot.regressor(&kin, &r.qd, &r.qdd);
            (*m, Reference { yd: Some(yd), ..*r })
        })
        .collect();
    let mut laws: Vec<(String, Box<dyn Controller<4>>, &[Sample])> = vec![];
    for name in LAW_NAMES {
        laws.push((name.to_string(), build_default(&robot, name), &samples));
    }
    laws.push((
        "adaptive-tsm (precomputed Y_d)".into(),
        build_default(&robot, "adaptive-tsm"),
        &with_yd,
    ));
    let pd_g = ControllerConfig::Pd(PdGains {
        gravity_compensation: true,
        ..PdGains::default()
    });
    laws.push((
        "pd (gravity compensation)".into(),
        pkm_control::build(&pd_g, &robot, TS).unwrap(),
        &samples,
    ));
    // The counter works: an allocation inside a window is seen.
    assert!(
        allocations(|| drop(std::hint::black_box(vec![0u8; 16]))) > 0,
        "the counting allocator is installed"
    );
    let mut failures = Vec::with_capacity(laws.len());
    for (label, ctrl, inputs) in laws.iter_mut() {
        let mut tau = Vector::<4>::zeros();
        let mut errors = 0usize;
        let n = allocations(|| {
            for (k, (m, r)) in inputs.iter().enumerate() {
                if ctrl.step(k as f64 * TS, m, r, &mut tau).is_err() {
                    errors += 1;
                }
            }
        });
        std::hint::black_box(&tau);
        failures.push((label.clone(), n, errors));
    }
    for (label, n, errors) in &failures {
        assert_eq!(*errors, 0, "{label}: steps failed");
        assert_eq!(*n, 0, "{label}: {n} allocations in {} steps", samples.len());
    }
}
