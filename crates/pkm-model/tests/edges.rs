//! The model's answers at its edges: poses out of reach, joints whose pose is in another
//! assembly mode, inputs too large for the arithmetic. Each answer is an error that says what
//! happened in lengths and legs a user can picture, never a NaN or a pose of another mode.

use pkm_model::{KinematicsError, Reach, Robot, RobotDescription, Vector};

fn veloce() -> Robot<4> {
    Robot::new(RobotDescription::veloce()).unwrap()
}

fn delta() -> Robot<3> {
    Robot::new(RobotDescription::delta()).unwrap()
}

/// The shortest and longest distance from the plate point of leg `i` to its elbow over one turn
/// of the arm, by brute force over the joint angle (an independent check of the closed form).
fn distance_range<const N: usize>(r: &Robot<N>, i: usize, x: &Vector<N>) -> (f64, f64) {
    let c = r.plate_point(i, x);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    let n = 2_000_000;
    for k in 0..n {
        let q = -std::f64::consts::PI + 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let d = (c - r.elbow(i, q)).norm();
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (lo, hi)
}

fn unreachable<const N: usize>(r: &Robot<N>, x: &Vector<N>) -> (usize, Reach, f64, String) {
    match r.ik(x) {
        Err(e @ KinematicsError::Unreachable { leg, reach, excess, .. }) => (leg, reach, excess, e.to_string()),
        other => panic!("expected an unreachable pose, got {other:?}"),
    }
}

#[test]
fn an_unreachable_pose_names_the_leg_the_side_and_the_real_shortfall() {
    let r = veloce();
    // far below: every forearm is too short; the error names leg 1 and how much is missing
    let x = Vector::<4>::new(0.0, 0.0, -2.0, 0.0);
    let (leg, reach, by, msg) = unreachable(&r, &x);
    assert_eq!((leg, reach), (0, Reach::TooFar), "{msg}");
    let (lo, _) = distance_range(&r, leg, &x);
    assert!((by - (lo - r.big_l)).abs() < 1e-9, "shortfall {by} vs {}", lo - r.big_l);
    assert!(msg.starts_with("leg 1 cannot reach"), "{msg}");
    assert!(msg.contains("too far") && msg.contains("too short"), "{msg}");
    assert!(msg.contains(&format!("{by:.4} m")), "{msg}");
    // in plain words: none of the closed form's symbols
    for sym in ["K", "|", "√", "a²", "b²"] {
        assert!(!msg.contains(sym), "{msg}");
    }

    // just under the actuators: the forearms cannot fold enough
    let x = Vector::<4>::new(0.0, 0.0, -0.05, 0.0);
    let (leg, reach, by, msg) = unreachable(&r, &x);
    assert_eq!(reach, Reach::TooClose, "{msg}");
    let (_, hi) = distance_range(&r, leg, &x);
    assert!((by - (r.big_l - hi)).abs() < 1e-9, "excess {by} vs {}", r.big_l - hi);
    assert!(
        msg.contains("too close") && msg.contains("too long") && msg.contains("mm"),
        "{msg}"
    );

    // a pose off to one side: only the leg on the far side misses, and it is that leg
    let x = Vector::<4>::new(0.0, -0.6, -0.3, 0.0);
    let (leg, reach, by, _) = unreachable(&r, &x);
    assert_eq!(reach, Reach::TooFar);
    let (lo, _) = distance_range(&r, leg, &x);
    assert!((by - (lo - r.big_l)).abs() < 1e-9);
    for i in 0..=leg {
        let (lo, hi) = distance_range(&r, i, &x);
        let reaches = lo <= r.big_l && r.big_l <= hi;
        assert_eq!(reaches, i < leg, "leg {}: [{lo}, {hi}]", i + 1);
    }

    // Delta, both sides
    let d = delta();
    for (x, want) in [
        (Vector::<3>::new(0.0, 0.0, -0.5), Reach::TooFar),
        (Vector::<3>::new(0.0, 0.0, -0.02), Reach::TooClose),
    ] {
        let (leg, reach, by, msg) = unreachable(&d, &x);
        assert_eq!(reach, want, "{msg}");
        let (lo, hi) = distance_range(&d, leg, &x);
        let want_by = if want == Reach::TooFar {
            lo - d.big_l
        } else {
            d.big_l - hi
        };
        assert!((by - want_by).abs() < 1e-9, "{by} vs {want_by}: {msg}");
    }
}

#[test]
fn poses_too_large_for_the_arithmetic_are_errors_not_nans() {
    let d = delta();
    for x in [
        Vector::<3>::new(1e300, 0.0, -0.25),
        Vector::<3>::new(0.0, -1e200, -0.25),
        Vector::<3>::new(0.0, 0.0, f64::MAX),
    ] {
        match d.ik(&x) {
            Err(KinematicsError::Unreachable { reach, excess, .. }) => {
                assert_eq!(reach, Reach::TooFar);
                assert!(excess.is_finite() && excess > 1e100, "{excess}");
            }
            other => panic!("{x:?}: {other:?}"),
        }
        assert!(d.kinematics_at_pose(&x, true).is_err());
        assert!(d.pose_geometry(&x).is_err());
    }
    let r = veloce();
    let x = Vector::<4>::new(0.0, 0.0, -0.55, 1e300);
    assert!(matches!(r.ik(&x), Err(KinematicsError::Unreachable { .. })));
    assert!(r.pose_geometry(&x).is_err());
}

#[test]
fn the_cold_forward_model_answers_in_the_working_mode_only() {
    let r = veloce();
    // arms turned almost all the way in: the only pose Newton finds has every leg elbow-in
    let q = Vector::<4>::new(3.0, 3.0, 3.0, 3.0);
    match r.fk_cold(&q) {
        Err(e @ KinematicsError::OtherAssemblyMode { elbow_in, x, .. }) => {
            assert_eq!(elbow_in, 0b1111, "{e}");
            // the pose found does satisfy the loop closures, with other joints from the IK
            let xv = Vector::<4>::from_column_slice(&x);
            assert!(r.constraints(&q, &xv).amax() < 1e-9);
            let q_ik = r.ik(&xv).unwrap();
            assert!((q_ik - q).amax() > 0.1);
            let msg = e.to_string();
            assert!(
                msg.contains("working mode") && msg.contains("legs 1, 2, 3, 4 are elbow-in"),
                "{msg}"
            );
        }
        other => panic!("unexpected {other:?}"),
    }
    // the warm forward model keeps to the mode of its guess, and says so through the mode
    let sol = r.fk(&q, &Vector::<4>::new(0.0, 0.0, -0.549, -2.5)).unwrap();
    let mode = r.assembly_mode(&r.kinematics(&q, &sol.x));
    assert!(!mode.is_working() && mode.elbow_in == 0b1111);
    assert!(mode.describe(4).contains("elbow-in"));

    // Delta
    let d = delta();
    match d.fk_cold(&Vector::<3>::new(2.5, 2.5, 2.5)) {
        Err(KinematicsError::OtherAssemblyMode { elbow_in, .. }) => assert_eq!(elbow_in, 0b111),
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn every_pose_of_the_working_box_is_in_the_working_mode_and_fk_cold_returns_it() {
    for r in [veloce()] {
        let (lo, hi) = (r.workspace_min, r.workspace_max);
        let mut k = 0u32;
        for a in 0..4 {
            for b in 0..4 {
                for c in 0..3 {
                    for e in 0..3 {
                        let t = Vector::<4>::new(a as f64 / 3.0, b as f64 / 3.0, c as f64 / 2.0, e as f64 / 2.0);
                        let x = lo + (hi - lo).component_mul(&t);
                        let q = r.ik(&x).unwrap();
                        let kin = r.kinematics(&q, &x);
                        assert!(r.assembly_mode(&kin).is_working(), "{x:?}");
                        let sol = r.fk_cold(&q).unwrap();
                        assert!((sol.x - x).amax() < 1e-8, "{x:?} → {:?}", sol.x);
                        k += 1;
                    }
                }
            }
        }
        assert_eq!(k, 144);
    }
    let d = delta();
    for x in [d.home, d.workspace_min, d.workspace_max] {
        let q = d.ik(&x).unwrap();
        assert!(d.assembly_mode(&d.kinematics(&q, &x)).is_working());
        assert!((d.fk_cold(&q).unwrap().x - x).amax() < 1e-9);
    }
}

#[test]
fn a_home_pose_outside_the_working_box_is_refused() {
    let mut d = pkm_model::RobotDescription::veloce();
    d.home[2] = -0.45; // above the box's top, z ∈ [−0.6, −0.5]
    let e = pkm_model::Robot::<4>::new(d).expect_err("refused");
    let msg = e.to_string();
    assert!(
        msg.contains("`home`") && msg.contains("-0.45") && msg.contains("[-0.6, -0.5]"),
        "{msg}"
    );
}
