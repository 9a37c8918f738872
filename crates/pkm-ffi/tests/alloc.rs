//! `pkm_controller_step` allocates nothing, through the C entry point itself, for every law and
//! with and without a precomputed `Y_d` (`pkm_testkit::CountingAllocator` counts this thread's
//! allocations). A failing step allocates only to store its message.
//!
//! The C entry points are `unsafe` to call: this test calls them as C does.
#![allow(unsafe_code)]

use std::ptr;

use pkm_control::LAW_NAMES;
use pkm_ffi::*;

#[global_allocator]
static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;

use pkm_testkit::allocations;

struct Inputs {
    q: [f64; 4],
    qd: [f64; 4],
    q_d: [f64; 4],
    qd_d: [f64; 4],
    qdd_d: [f64; 4],
    x_d: [f64; 4],
    y_d: [f64; 16],
}

fn inputs(robot: *const PkmRobot, k: usize) -> Inputs {
    let t = 0.3 + k as f64 * 1e-4;
    let x = [0.05 * t.cos(), 0.04 * t.sin(), -0.55 + 0.01 * t.sin(), 0.3 * t.sin()];
    let xd = [-0.05 * t.sin(), 0.04 * t.cos(), 0.01 * t.cos(), 0.3 * t.cos()];
    let xdd = [-0.05 * t.cos(), -0.04 * t.sin(), -0.01 * t.sin(), -0.3 * t.sin()];
    let mut inp = Inputs {
        q: [0.0; 4],
        qd: [0.0; 4],
        q_d: [0.0; 4],
        qd_d: [0.0; 4],
        qdd_d: [0.0; 4],
        x_d: x,
        y_d: [0.0; 16],
    };
    let st = unsafe {
        pkm_robot_inverse_models(
            robot,
            x.as_ptr(),
            xd.as_ptr(),
            xdd.as_ptr(),
            4,
            inp.q_d.as_mut_ptr(),
            inp.qd_d.as_mut_ptr(),
            inp.qdd_d.as_mut_ptr(),
        )
    };
    assert_eq!(st, PkmStatus::Ok);
    let st = unsafe {
        pkm_robot_regressor(
            robot,
            inp.q_d.as_ptr(),
            x.as_ptr(),
            inp.qd_d.as_ptr(),
            inp.qdd_d.as_ptr(),
            4,
            inp.y_d.as_mut_ptr(),
        )
    };
    assert_eq!(st, PkmStatus::Ok);
    for j in 0..4 {
        let off = 1e-3 * (0.3 * k as f64 + j as f64).sin();
        inp.q[j] = inp.q_d[j] + off;
        inp.qd[j] = inp.qd_d[j] + 10.0 * off;
    }
    inp
}

unsafe fn step(c: *mut PkmController, inp: &Inputs, with_yd: bool, tau: &mut [f64; 4]) -> PkmStatus {
    unsafe {
        pkm_controller_step(
            c,
            0.0,
            inp.q.as_ptr(),
            inp.qd.as_ptr(),
            inp.q_d.as_ptr(),
            inp.qd_d.as_ptr(),
            inp.qdd_d.as_ptr(),
            inp.x_d.as_ptr(),
            if with_yd { inp.y_d.as_ptr() } else { ptr::null() },
            4,
            tau.as_mut_ptr(),
        )
    }
}

#[test]
fn controller_step_through_the_c_abi_allocates_nothing() {
    let mut robot = ptr::null_mut();
    assert_eq!(
        unsafe { pkm_robot_builtin(c"veloce".as_ptr(), &mut robot) },
        PkmStatus::Ok
    );
    let samples: Vec<Inputs> = (0..100).map(|k| inputs(robot, k)).collect();
    for law in LAW_NAMES {
        for with_yd in [false, true] {
            let config = std::ffi::CString::new(format!("controller = \"{law}\"")).unwrap();
            let mut c = ptr::null_mut();
            assert_eq!(
                unsafe { pkm_controller_new(robot, config.as_ptr(), 1e-4, &mut c) },
                PkmStatus::Ok,
                "{law}"
            );
            let mut tau = [0.0; 4];
            // a first step outside the window (lazy one-time set-up, if any, is not the loop's)
            assert_eq!(unsafe { step(c, &samples[0], with_yd, &mut tau) }, PkmStatus::Ok);
            let mut statuses = [PkmStatus::Panic; 100];
            let n = allocations(|| {
                for (k, inp) in samples.iter().enumerate() {
                    statuses[k] = unsafe { step(c, inp, with_yd, &mut tau) };
                }
            });
            assert!(statuses.iter().all(|s| *s == PkmStatus::Ok), "{law}: {statuses:?}");
            assert_eq!(n, 0, "{law} (Y_d precomputed: {with_yd}): {n} allocations in 100 steps");
            assert!(tau.iter().all(|v| v.is_finite()));
            unsafe { pkm_controller_free(c) };
        }
    }
    unsafe { pkm_robot_free(robot) };
}

#[test]
fn a_failing_step_reports_without_touching_the_torque() {
    let mut robot = ptr::null_mut();
    assert_eq!(
        unsafe { pkm_robot_builtin(c"veloce".as_ptr(), &mut robot) },
        PkmStatus::Ok
    );
    let mut c = ptr::null_mut();
    let config = c"controller = \"tsm\"";
    assert_eq!(
        unsafe { pkm_controller_new(robot, config.as_ptr(), 1e-4, &mut c) },
        PkmStatus::Ok
    );
    let mut inp = inputs(robot, 0);
    inp.qd[3] = f64::INFINITY;
    let mut tau = [5.0; 4];
    assert_eq!(unsafe { step(c, &inp, false, &mut tau) }, PkmStatus::NonFinite);
    assert_eq!(tau, [5.0; 4]);
    let msg = unsafe { std::ffi::CStr::from_ptr(pkm_last_error()) };
    assert_eq!(msg.to_str().unwrap(), "non-finite input: measured q̇");
    unsafe { pkm_controller_free(c) };
    unsafe { pkm_robot_free(robot) };
}
