//! Calls of the C ABI whose answers are pinned: finite but huge inputs refused (not answered
//! with NaN), a pose that is not the pose of `q`, optional outputs of `pkm_trajectory_sample`,
//! the controller a scenario configures under a label, and the initial estimates of
//! `adaptive-tsm`.
#![allow(unsafe_code)]

use std::ffi::{CStr, CString};
use std::ptr;

use pkm_ffi::*;

fn last_error() -> String {
    unsafe { CStr::from_ptr(pkm_last_error()) }
        .to_string_lossy()
        .into_owned()
}

fn veloce() -> *mut PkmRobot {
    let mut r = ptr::null_mut();
    assert_eq!(unsafe { pkm_robot_builtin(c"veloce".as_ptr(), &mut r) }, PkmStatus::Ok);
    r
}

const X: [f64; 4] = [0.05, -0.08, -0.55, 0.7];

#[test]
fn huge_finite_inputs_are_refused_and_nothing_is_written() {
    let r = veloce();
    let big = [1e300; 4];
    let (mut q, mut qd, mut qdd) = ([7.0; 4], [7.0; 4], [7.0; 4]);
    let st = unsafe {
        pkm_robot_inverse_models(
            r,
            X.as_ptr(),
            big.as_ptr(),
            big.as_ptr(),
            4,
            q.as_mut_ptr(),
            qd.as_mut_ptr(),
            qdd.as_mut_ptr(),
        )
    };
    assert_eq!(st, PkmStatus::NonFinite, "{}", last_error());
    assert!(
        last_error().contains("is not finite at these inputs"),
        "{}",
        last_error()
    );
    assert_eq!((q, qd, qdd), ([7.0; 4], [7.0; 4], [7.0; 4]));

    let mut qx = [0.0; 4];
    assert_eq!(
        unsafe { pkm_robot_ik(r, X.as_ptr(), 4, qx.as_mut_ptr()) },
        PkmStatus::Ok
    );
    let zero = [0.0; 4];
    let mut y = [7.0; 16];
    let st = unsafe {
        pkm_robot_regressor(
            r,
            qx.as_ptr(),
            X.as_ptr(),
            big.as_ptr(),
            zero.as_ptr(),
            4,
            y.as_mut_ptr(),
        )
    };
    assert_eq!(st, PkmStatus::NonFinite, "{}", last_error());
    assert_eq!(y, [7.0; 16]);
    // huge joint values with a pose: no configuration
    let st = unsafe {
        pkm_robot_regressor(
            r,
            big.as_ptr(),
            big.as_ptr(),
            zero.as_ptr(),
            zero.as_ptr(),
            4,
            y.as_mut_ptr(),
        )
    };
    assert_eq!(st, PkmStatus::InvalidArgument, "{}", last_error());
    // a pose 1 mm away from the pose of q
    let off = [X[0] + 1e-3, X[1], X[2], X[3]];
    let st = unsafe {
        pkm_robot_regressor(
            r,
            qx.as_ptr(),
            off.as_ptr(),
            zero.as_ptr(),
            zero.as_ptr(),
            4,
            y.as_mut_ptr(),
        )
    };
    assert_eq!(st, PkmStatus::InvalidArgument);
    assert!(
        last_error().starts_with("x is not the pose of q: leg"),
        "{}",
        last_error()
    );
    // the consistent configuration works
    let st = unsafe {
        pkm_robot_regressor(
            r,
            qx.as_ptr(),
            X.as_ptr(),
            zero.as_ptr(),
            zero.as_ptr(),
            4,
            y.as_mut_ptr(),
        )
    };
    assert_eq!(st, PkmStatus::Ok);
    assert!(y.iter().all(|v| v.is_finite()) && y.iter().any(|v| *v != 0.0));
    unsafe { pkm_robot_free(r) };
}

#[test]
fn trajectory_outputs_may_be_null() {
    let mut tr = ptr::null_mut();
    assert_eq!(
        unsafe { pkm_trajectory_t2(0.1, 0.1, 0.025, -0.55, 0.785, 1.0, 2.0, &mut tr) },
        PkmStatus::Ok
    );
    let (mut x, mut xd, mut xdd) = ([0.0; 4], [0.0; 4], [0.0; 4]);
    let st = unsafe { pkm_trajectory_sample(tr, 3.3, 4, x.as_mut_ptr(), xd.as_mut_ptr(), xdd.as_mut_ptr()) };
    assert_eq!(st, PkmStatus::Ok);
    let mut only_x = [9.0; 4];
    let st = unsafe { pkm_trajectory_sample(tr, 3.3, 4, only_x.as_mut_ptr(), ptr::null_mut(), ptr::null_mut()) };
    assert_eq!(st, PkmStatus::Ok, "{}", last_error());
    assert_eq!(only_x, x);
    let mut only_xdd = [9.0; 3];
    let st = unsafe { pkm_trajectory_sample(tr, 3.3, 3, ptr::null_mut(), ptr::null_mut(), only_xdd.as_mut_ptr()) };
    assert_eq!(st, PkmStatus::Ok);
    assert_eq!(only_xdd, [xdd[0], xdd[1], xdd[2]]);
    let st = unsafe { pkm_trajectory_sample(tr, 3.3, 4, ptr::null_mut(), ptr::null_mut(), ptr::null_mut()) };
    assert_eq!(st, PkmStatus::Ok);
    unsafe { pkm_trajectory_free(tr) };
}

/// Steps a controller along a fixed sequence; returns the torques' bits.
fn torques(c: *mut PkmController, robot: *const PkmRobot) -> Vec<u64> {
    let mut q_d = [0.0; 4];
    assert_eq!(
        unsafe { pkm_robot_ik(robot, X.as_ptr(), 4, q_d.as_mut_ptr()) },
        PkmStatus::Ok
    );
    let zero = [0.0; 4];
    let mut out = Vec::new();
    for k in 0..200 {
        let q: Vec<f64> = (0..4).map(|j| q_d[j] + 1e-3 * ((k + j) as f64).sin()).collect();
        let mut tau = [0.0; 4];
        let st = unsafe {
            pkm_controller_step(
                c,
                k as f64 * 1e-4,
                q.as_ptr(),
                zero.as_ptr(),
                q_d.as_ptr(),
                zero.as_ptr(),
                zero.as_ptr(),
                X.as_ptr(),
                ptr::null(),
                4,
                tau.as_mut_ptr(),
            )
        };
        assert_eq!(st, PkmStatus::Ok, "{}", last_error());
        out.extend(tau.iter().map(|v| v.to_bits()));
    }
    out
}

#[test]
fn a_scenarios_controller_by_label_is_the_one_pkm_simulate_runs() {
    let r = veloce();
    for (name, text) in pkm_sim::scenario::BUILTIN {
        let sc = pkm_sim::scenario::load_str(text, name).unwrap();
        for (label, config) in &sc.controllers {
            let (cn, cl) = (CString::new(name).unwrap(), CString::new(label.as_str()).unwrap());
            let mut a = ptr::null_mut();
            let st = unsafe { pkm_controller_from_scenario(r, cn.as_ptr(), cl.as_ptr(), 1e-4, &mut a) };
            assert_eq!(st, PkmStatus::Ok, "{name} {label}: {}", last_error());
            // the same configuration as the simulator's scenario loader reads
            let got = pkm_ffi::scenarios::controller_config(name, label).unwrap();
            assert_eq!(&got, config, "{name} {label}");
            // and the same torques as the configuration's TOML through pkm_controller_new
            let body = CString::new(toml::to_string(config).unwrap()).unwrap();
            let mut b = ptr::null_mut();
            assert_eq!(
                unsafe { pkm_controller_new(r, body.as_ptr(), 1e-4, &mut b) },
                PkmStatus::Ok,
                "{name} {label}"
            );
            assert_eq!(torques(a, r), torques(b, r), "{name} {label}");
            unsafe {
                pkm_controller_free(a);
                pkm_controller_free(b);
            }
        }
    }
    let names: Vec<&str> = pkm_sim::scenario::BUILTIN.iter().map(|(n, _)| *n).collect();
    let ours: Vec<&str> = pkm_ffi::scenarios::BUILTIN.iter().map(|(n, _)| *n).collect();
    assert_eq!(names, ours);
    for ((_, a), (_, b)) in pkm_sim::scenario::BUILTIN
        .iter()
        .zip(pkm_ffi::scenarios::BUILTIN.iter())
    {
        assert_eq!(a, b);
    }

    let mut c = ptr::null_mut();
    let st = unsafe { pkm_controller_from_scenario(r, c"paper-s1".as_ptr(), c"nonesuch".as_ptr(), 1e-4, &mut c) };
    assert_eq!(st, PkmStatus::InvalidArgument);
    assert!(last_error().starts_with("no controller `nonesuch` in scenario paper-s1 (it has: TSM, Adaptive TSM"));
    assert!(c.is_null());
    unsafe { pkm_robot_free(r) };
}

#[test]
fn adaptive_tsm_starts_its_adapted_estimates_from_zero() {
    let r = veloce();
    let nominal = pkm_model::Robot::<4>::new(pkm_model::RobotDescription::veloce())
        .unwrap()
        .theta_nominal;
    for (make, what) in [
        (&b"controller = \"adaptive-tsm\"\0"[..], "defaults"),
        (&b"paper-s1\0"[..], "paper-s1"),
    ] {
        let mut c = ptr::null_mut();
        let st = if what == "defaults" {
            unsafe { pkm_controller_new(r, make.as_ptr().cast(), 1e-4, &mut c) }
        } else {
            unsafe { pkm_controller_from_scenario(r, make.as_ptr().cast(), c"Adaptive TSM".as_ptr(), 1e-4, &mut c) }
        };
        assert_eq!(st, PkmStatus::Ok);
        let mut theta = [7.0; 4];
        let mut adaptive = false;
        assert_eq!(
            unsafe { pkm_controller_estimates(c, theta.as_mut_ptr(), 4, &mut adaptive) },
            PkmStatus::Ok
        );
        assert!(adaptive);
        assert_eq!(theta, [0.0, nominal[1], 0.0, nominal[3]], "{what}");
        unsafe { pkm_controller_free(c) };
    }
    unsafe { pkm_robot_free(r) };
}
