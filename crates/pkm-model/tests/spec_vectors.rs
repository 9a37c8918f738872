//! The independent test vectors of docs/paper.md ("The test vectors": kinematics, nominal model,
//! plant, Delta), to 1e-9.

use pkm_model::{Plant, PlantConfig, Robot, RobotDescription, Vector};
use std::f64::consts::FRAC_PI_2;

fn veloce() -> Robot<4> {
    Robot::new(RobotDescription::veloce()).unwrap()
}

fn delta() -> Robot<3> {
    Robot::new(RobotDescription::delta()).unwrap()
}

fn assert_close<const N: usize>(got: &Vector<N>, want: &[f64; N], tol: f64, what: &str) {
    for i in 0..N {
        assert!(
            (got[i] - want[i]).abs() < tol,
            "{what}[{i}]: got {:.12}, want {:.12} (tol {tol:e})",
            got[i],
            want[i]
        );
    }
}

const IK_VECTORS: [([f64; 4], [f64; 4]); 5] = [
    (
        [0.0, 0.0, -0.55, 0.0],
        [0.505799303, 0.334550580, 0.505799303, 0.334550580],
    ),
    (
        [0.1, 0.0, -0.55, 0.0],
        [0.283794109, 0.383323914, 0.797714194, 0.383323914],
    ),
    (
        [0.0, 0.15, -0.525, 0.0],
        [0.508114817, -0.119010283, 0.508114817, 0.739335586],
    ),
    (
        [0.05, -0.08, -0.55, 0.7],
        [0.415480205, 0.549727071, 0.674354962, 0.094479633],
    ),
    (
        [0.0, 0.0, -0.55, FRAC_PI_2],
        [0.505799303, 0.225172344, 0.505799303, 0.225172344],
    ),
];

#[test]
fn ik_matches_spec_vectors() {
    let r = veloce();
    for (x, q) in IK_VECTORS {
        let got = r.ik(&Vector::<4>::from(x)).unwrap();
        assert_close(&got, &q, 1e-9, &format!("q at X = {x:?}"));
    }
}

#[test]
fn fk_recovers_spec_poses_warm_and_cold() {
    let r = veloce();
    for (x, q) in IK_VECTORS {
        let qv = Vector::<4>::from(q);
        let cold = r.fk_cold(&qv).unwrap();
        // spec q values have 9 decimals: the pose they give is within ~1e-9 of X
        assert_close(&cold.x, &x, 1e-8, "cold FK");
        let exact_q = r.ik(&Vector::<4>::from(x)).unwrap();
        let warm = r.fk(&exact_q, &r.home).unwrap();
        // positions to 1e-11 m; α is seen through the screw (k = 0.016 m/rad), so a 1e-12 m
        // residual leaves ~1e-10 rad on α
        assert_close(&warm.x, &x, 1e-10, "warm FK");
        assert!(warm.residual < 1e-12);
    }
}

#[test]
fn jacobian_check_values() {
    let r = veloce();
    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let q = r.ik(&x).unwrap();
    let kin = r.kinematics(&q, &x);
    assert_close(
        &kin.jq,
        &[-0.104677779, -0.103880525, -0.104653894, -0.099704217],
        1e-9,
        "J_q diagonal",
    );
    let row_alpha = kin.j.row(3).transpose();
    assert_close(
        &row_alpha,
        &[6.973885635, -7.822414563, 7.771148742, -6.882856626],
        1e-8,
        "row α of J",
    );
}

const QD: [f64; 4] = [0.3, -0.2, 0.5, 0.1];
const QDD: [f64; 4] = [10.0, -5.0, 3.0, 2.0];

#[test]
fn nominal_dynamics_check_values() {
    let r = veloce();
    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let q = r.ik(&x).unwrap();
    let kin = r.kinematics(&q, &x);
    let qd = Vector::<4>::from(QD);
    let qdd = Vector::<4>::from(QDD);
    let jdqd = r.jdot_qd(&kin, &qd);
    assert_close(
        &jdqd,
        &[0.007145893, -0.002374218, 0.017555428, -0.393667913],
        1e-9,
        "J̇ q̇",
    );
    let y = r.regressor(&kin, &qd, &qdd);
    let tau = y * r.theta_nominal;
    assert_close(
        &tau,
        &[-0.823466413, -1.286531021, -0.971810255, -1.315605766],
        1e-9,
        "Y Θ",
    );
    let direct = r.inverse_dynamics_with(&kin, &jdqd, &qdd, &r.theta_nominal);
    assert_close(
        &direct,
        &[-0.823466413, -1.286531021, -0.971810255, -1.315605766],
        1e-9,
        "inverse dynamics",
    );
}

#[test]
fn nominal_parameters_match_spec_table() {
    let r = veloce();
    let t = r.theta_nominal;
    assert!((t[0] - 1.159).abs() < 1e-12);
    assert!((t[1] - 2.0e-4).abs() < 1e-15);
    assert!((t[2] - 0.0129133).abs() < 1e-7);
    assert!((t[3] - 0.0621).abs() < 1e-12);
    assert!((r.rho - 0.413287).abs() < 1e-6);
    assert!((r.k - 0.0159155).abs() < 1e-7);
}

#[test]
fn plant_check_values() {
    let r = veloce();
    let plant = Plant::new(&r, &PlantConfig::ideal()).unwrap();
    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let q = r.ik(&x).unwrap();
    let kin = r.kinematics(&q, &x);
    let qd = Vector::<4>::from(QD);
    let qdd = Vector::<4>::from(QDD);
    let tau = plant.inverse_dynamics(&kin, &qd, &qdd);
    assert_close(
        &tau,
        &[-0.836149857, -1.273923861, -0.961726599, -1.326800703],
        1e-9,
        "M_t q̈ + h_t",
    );
}

#[test]
fn delta_ik_matches_tutorial_values() {
    let r = delta();
    let q = r.ik(&Vector::<3>::new(0.0, 0.0, -0.2)).unwrap();
    for i in 0..3 {
        assert!(
            (q[i].to_degrees() - 36.0678).abs() < 5e-5,
            "leg {i}: {}",
            q[i].to_degrees()
        );
    }
    let q = r.ik(&Vector::<3>::new(0.0, 0.0, -0.3)).unwrap();
    for i in 0..3 {
        assert!(
            (q[i].to_degrees() - 73.9832).abs() < 5e-5,
            "leg {i}: {}",
            q[i].to_degrees()
        );
    }
}

#[test]
fn delta_closed_form_fk_matches_newton_and_ik() {
    let r = delta();
    for x in [
        [0.0, 0.0, -0.2],
        [0.03, -0.02, -0.25],
        [-0.04, 0.04, -0.29],
        [0.04, 0.0, -0.22],
    ] {
        let xv = Vector::<3>::from(x);
        let q = r.ik(&xv).unwrap();
        let cf = r.fk_closed_form(&q).unwrap();
        assert!((cf - xv).norm() < 1e-12, "closed form {cf:?} vs {xv:?}");
        let nw = r.fk(&q, &r.home).unwrap();
        assert!((nw.x - xv).norm() < 1e-12);
    }
}

#[test]
fn jdot_mul_matches_full_jdot_matrix() {
    let r = veloce();
    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let q = r.ik(&x).unwrap();
    let kin = r.kinematics(&q, &x);
    let qd = Vector::<4>::from(QD);
    let v = Vector::<4>::new(-0.4, 0.9, 0.2, -0.7);
    let full = r.jdot(&kin, &qd) * v;
    let fast = r.jdot_mul(&kin, &qd, &v);
    assert!((full - fast).norm() < 1e-13 * (1.0 + full.norm()));
    assert!((r.jdot_mul(&kin, &qd, &qd) - r.jdot_qd(&kin, &qd)).norm() < 1e-14);
}
