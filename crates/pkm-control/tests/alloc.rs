//! `Controller::step` allocates nothing, for every law built by the factory.
//!
//! A counting wrapper around the system allocator; everything (controllers, inputs) is built
//! first, and only the steps are inside the measured window. One test function, so that no
//! other test thread allocates meanwhile.
#![allow(unsafe_code)] // implementing `GlobalAlloc` is `unsafe` by definition

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use common::{build_default, veloce, Trajectory, TS};
use pkm_control::{Controller, ControllerConfig, JointState, PdGains, Reference, LAW_NAMES};
use pkm_model::Vector;

/// One sample of inputs: measured state and reference.
type Sample = (JointState<4>, Reference<4>);

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to `System`, which upholds the contract.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        System.alloc(layout)
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        System.alloc_zeroed(layout)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        System.realloc(ptr, layout, new_size)
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    std::hint::black_box(vec![0u8; 16]);
    assert!(
        ALLOCATIONS.load(Ordering::SeqCst) > before,
        "the counting allocator is installed"
    );
    let mut failures = Vec::with_capacity(laws.len());
    for (label, ctrl, inputs) in laws.iter_mut() {
        let mut tau = Vector::<4>::zeros();
        let mut errors = 0usize;
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        for (k, (m, r)) in inputs.iter().enumerate() {
            if ctrl.step(k as f64 * TS, m, r, &mut tau).is_err() {
                errors += 1;
            }
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        std::hint::black_box(&tau);
        failures.push((label.clone(), after - before, errors));
    }
    for (label, n, errors) in &failures {
        assert_eq!(*errors, 0, "{label}: steps failed");
        assert_eq!(*n, 0, "{label}: {n} allocations in {} steps", samples.len());
    }
}
