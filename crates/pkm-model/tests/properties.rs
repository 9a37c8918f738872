//! Numerical properties of the model layer, in the style of Pinocchio's and nalgebra's tests:
//! analytic derivatives against central finite differences with a tolerance tied to the step,
//! identities between algorithms (`Y Θ` = inverse dynamics, gravity = dynamics at rest), the
//! plant against a first-principles Lagrangian, energy conservation of free motion, and
//! proptest invariants over the working box.
//!
//! Finite differences of the forward model need `X(q)` to full precision, not just to the
//! forward model's stopping tolerance (1e-12 m, which divided by a 1e-6 step would swamp the
//! comparison): [`solve`] polishes every forward solution with two extra Newton steps.

use std::sync::OnceLock;

use nalgebra::Vector3;
use pkm_model::{
    AnyRobot, Friction, KinState, ModelError, Payload, Plant, PlantConfig, PlateDescription, Robot, RobotDescription,
    Theta, Vector, GRAVITY,
};
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;

// ---------------------------------------------------------------------------------------------
// Fixtures and helpers
// ---------------------------------------------------------------------------------------------

fn veloce() -> &'static Robot<4> {
    static R: OnceLock<Robot<4>> = OnceLock::new();
    R.get_or_init(|| Robot::new(RobotDescription::veloce()).unwrap())
}

fn delta() -> &'static Robot<3> {
    static R: OnceLock<Robot<3>> = OnceLock::new();
    R.get_or_init(|| Robot::new(RobotDescription::delta()).unwrap())
}

/// Proptest configuration shared by every property: enough cases to cover the box, small
/// enough to keep `cargo test` quick.
fn config() -> ProptestConfig {
    ProptestConfig {
        // regressions next to this file: tests/properties.proptest-regressions
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))),
        ..ProptestConfig::with_cases(200)
    }
}

/// A point of the robot's working box from coordinates in [0, 1].
fn in_box<const N: usize>(r: &Robot<N>, u: [f64; N]) -> Vector<N> {
    Vector::<N>::from_fn(|i, _| r.workspace_min[i] + u[i] * (r.workspace_max[i] - r.workspace_min[i]))
}

fn unit<const N: usize>() -> impl Strategy<Value = [f64; N]> {
    proptest::array::uniform::<_, N>(0.0..=1.0f64)
}

fn sym<const N: usize>(bound: f64) -> impl Strategy<Value = Vector<N>> {
    proptest::array::uniform::<_, N>(-bound..=bound).prop_map(Vector::<N>::from)
}

/// Forward model warm-started from `guess`, polished by two Newton steps beyond the solver's
/// tolerance, with its kinematic state.
fn solve<const N: usize>(r: &Robot<N>, q: &Vector<N>, guess: &Vector<N>) -> KinState<N> {
    let mut x = r.fk(q, guess).expect("forward model").x;
    for _ in 0..2 {
        let kin = r.kinematics(q, &x);
        x -= kin.lu.solve(&r.constraints(q, &x)) * 0.5;
    }
    r.kinematics(q, &x)
}

/// Row-wise comparison: `|a_rc − b_rc| ≤ tol · max(max_c |a_rc|, floor)`.
fn assert_rows_close<const R: usize, const C: usize>(
    a: &nalgebra::SMatrix<f64, R, C>,
    b: &nalgebra::SMatrix<f64, R, C>,
    tol: f64,
    floor: f64,
    what: &str,
) {
    for r in 0..R {
        let scale = (0..C).fold(floor, |m, c| m.max(a[(r, c)].abs()));
        for c in 0..C {
            let err = (a[(r, c)] - b[(r, c)]).abs();
            assert!(
                err <= tol * scale,
                "{what}: entry ({r},{c}): {:.15e} vs {:.15e}, error {err:.3e} > {:.3e}",
                a[(r, c)],
                b[(r, c)],
                tol * scale
            );
        }
    }
}

/// `‖a − b‖ ≤ tol · max(‖a‖, floor)`.
fn assert_vec_close<const N: usize>(a: &Vector<N>, b: &Vector<N>, tol: f64, floor: f64, what: &str) {
    let err = (a - b).norm();
    let scale = a.norm().max(floor);
    assert!(
        err <= tol * scale,
        "{what}: {a:?} vs {b:?}: error {err:.3e} > {:.3e}",
        tol * scale
    );
}

// ---------------------------------------------------------------------------------------------
// Geometric models: FK ∘ IK = identity
// ---------------------------------------------------------------------------------------------

fn check_fk_ik<const N: usize>(r: &Robot<N>, x: &Vector<N>) {
    let q = r.ik(x).expect("every pose of the box is reachable");
    let warm = r.fk(&q, &r.home).expect("warm FK from home");
    let cold = r.fk_cold(&q).expect("cold FK");
    for (sol, how) in [(warm, "warm"), (cold, "cold")] {
        assert!(sol.residual <= pkm_model::FK_TOLERANCE);
        for i in 0..N {
            let tol = if i < 3 { 1e-10 } else { 1e-9 };
            assert!(
                (sol.x[i] - x[i]).abs() <= tol,
                "{how} FK at X = {x:?}: coordinate {i}: {} (error {:.3e})",
                sol.x[i],
                (sol.x[i] - x[i]).abs()
            );
        }
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn veloce_fk_inverts_ik_over_the_box(u in unit::<4>()) {
        check_fk_ik(veloce(), &in_box(veloce(), u));
    }

    #[test]
    fn delta_fk_inverts_ik_over_the_box(u in unit::<3>()) {
        let r = delta();
        let x = in_box(r, u);
        check_fk_ik(r, &x);
        let q = r.ik(&x).unwrap();
        let cf = r.fk_closed_form(&q).unwrap();
        prop_assert!((cf - x).norm() < 1e-10, "closed form {cf:?} vs {x:?}");
    }
}

#[test]
fn fk_ik_identity_at_the_corners_of_the_box() {
    for corner in 0..16usize {
        let u: [f64; 4] = std::array::from_fn(|i| (corner >> i & 1) as f64);
        check_fk_ik(veloce(), &in_box(veloce(), u));
    }
    for corner in 0..8usize {
        let u: [f64; 3] = std::array::from_fn(|i| (corner >> i & 1) as f64);
        check_fk_ik(delta(), &in_box(delta(), u));
    }
}

#[test]
fn ik_satisfies_the_loop_closure() {
    let r = veloce();
    let x = Vector::<4>::new(-0.12, 0.07, -0.58, -1.2);
    let q = r.ik(&x).unwrap();
    let f = r.constraints(&q, &x);
    assert!(f.amax() < 1e-14, "{f:?}");
    // The other branch, q' = atan2(b, a) + acos(K / r), closes the loop too; the working
    // (elbow-out) branch is the one with the arm turned less far down, its elbow pointing away
    // from the robot's axis.
    for i in 0..4 {
        let leg = &r.legs[i];
        let d = r.plate_point(i, &x) - leg.pivot;
        let (a, b) = (d.dot(&leg.dir), -d.z);
        let k = (r.l * r.l + d.norm_squared() - r.big_l * r.big_l) / (2.0 * r.l);
        let other = b.atan2(a) + (k / (a * a + b * b).sqrt()).acos();
        let mut q2 = q;
        q2[i] = other;
        assert!(r.constraints(&q2, &x)[i].abs() < 1e-14);
        assert!(q[i] < other);
        assert!((r.elbow(i, q[i]) - leg.pivot).dot(&leg.dir) > 0.0);
    }
}

// ---------------------------------------------------------------------------------------------
// Differential kinematics against finite differences
// ---------------------------------------------------------------------------------------------

/// Step of the finite differences of the forward model (rad).
const H: f64 = 1e-6;

/// `J` column by column against `(X(q + h e_c) − X(q − h e_c)) / 2h`. With `X` polished to
/// rounding, the error is `O(h²) + O(ε/h)` ≈ 1e-10 relative: 1e-7 leaves a wide margin and
/// still catches any wrong entry.
fn check_jacobian<const N: usize>(r: &Robot<N>, x: &Vector<N>) {
    let q = r.ik(x).unwrap();
    let kin = r.kinematics(&q, x);
    let mut fd = nalgebra::SMatrix::<f64, N, N>::zeros();
    for c in 0..N {
        let mut e = Vector::<N>::zeros();
        e[c] = H;
        let xp = solve(r, &(q + e), x).x;
        let xm = solve(r, &(q - e), x).x;
        fd.set_column(c, &((xp - xm) / (2.0 * H)));
    }
    assert_rows_close(&kin.j, &fd, 1e-7, 1e-3, "J vs finite differences of FK");
}

/// `J̇ q̇` against `(J(q + h q̇) − J(q − h q̇)) / 2h · q̇`, `X` from the forward model; and the
/// full matrix `J̇` against the same difference quotient before it is applied to `q̇`. Row `r`
/// of `J̇ q̇` is compared with the tolerance `1e-6 · max_c |J̇_rc| · ‖q̇‖₁`, the size its terms
/// have (the rows differ in units: m/s² and rad/s²).
fn check_jdot<const N: usize>(r: &Robot<N>, x: &Vector<N>, qd: &Vector<N>) {
    let q = r.ik(x).unwrap();
    let kin = r.kinematics(&q, x);
    let jdqd = r.jdot_qd(&kin, qd);
    let jp = solve(r, &(q + qd * H), x).j;
    let jm = solve(r, &(q - qd * H), x).j;
    let fd = (jp - jm) / (2.0 * H);
    let full = r.jdot(&kin, qd);
    assert_rows_close(&full, &fd, 1e-6, 1e-12, "J̇ vs finite differences of J");
    let fd_qd = fd * qd;
    for row in 0..N {
        let scale = (0..N).fold(1e-12f64, |m, c| m.max(fd[(row, c)].abs())) * qd.lp_norm(1);
        let err = (jdqd[row] - fd_qd[row]).abs();
        assert!(
            err <= 1e-6 * scale,
            "J̇q̇ vs finite differences, row {row}: {} vs {}, error {err:.3e} > {:.3e}",
            jdqd[row],
            fd_qd[row],
            1e-6 * scale
        );
    }
    assert_vec_close(&jdqd, &(full * qd), 1e-13, 1e-12, "J̇ (full matrix) q̇ vs jdot_qd");
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn veloce_jacobian_matches_finite_differences(u in unit::<4>()) {
        check_jacobian(veloce(), &in_box(veloce(), u));
    }

    #[test]
    fn delta_jacobian_matches_finite_differences(u in unit::<3>()) {
        check_jacobian(delta(), &in_box(delta(), u));
    }

    #[test]
    fn veloce_jdot_qd_matches_finite_differences(u in unit::<4>(), qd in sym::<4>(3.0)) {
        check_jdot(veloce(), &in_box(veloce(), u), &qd);
    }

    #[test]
    fn delta_jdot_qd_matches_finite_differences(u in unit::<3>(), qd in sym::<3>(3.0)) {
        check_jdot(delta(), &in_box(delta(), u), &qd);
    }

    #[test]
    fn inverse_velocity_and_acceleration_models_invert_the_forward_ones(
        u in unit::<4>(),
        qd in sym::<4>(3.0),
        qdd in sym::<4>(50.0),
    ) {
        let r = veloce();
        let x = in_box(r, u);
        let q = r.ik(&x).unwrap();
        let kin = r.kinematics(&q, &x);
        let xd = r.pose_velocity(&kin, &qd);
        assert_vec_close(&r.joint_velocity(&kin, &xd), &qd, 1e-12, 1e-12, "q̇ from Ẋ(q̇)");
        let xdd = r.pose_acceleration(&kin, &qd, &qdd);
        assert_vec_close(
            &r.joint_acceleration(&kin, &xd, &xdd, &qd), &qdd, 1e-11, 1e-9, "q̈ from Ẍ(q̇, q̈)",
        );
        // and the other way round, from task-space data
        let qd2 = r.joint_velocity(&kin, &xd);
        assert_vec_close(&r.pose_velocity(&kin, &qd2), &xd, 1e-12, 1e-12, "Ẋ from q̇(Ẋ)");
        let (kin2, qd3, qdd3) = r.inverse_models(&x, &xd, &xdd).unwrap();
        prop_assert_eq!(kin2.q, q);
        assert_vec_close(&qd3, &qd, 1e-12, 1e-12, "inverse_models q̇");
        assert_vec_close(&qdd3, &qdd, 1e-11, 1e-9, "inverse_models q̈");
    }
}

#[test]
fn pose_acceleration_matches_second_differences_of_fk() {
    // Ẍ along q(t) = q + t q̇ + t²/2 q̈ against (X(h) − 2 X(0) + X(−h)) / h²: error O(h²)
    // + O(ε/h²); h = 1e-4 gives ≈ 1e-8 relative.
    let r = veloce();
    let h = 1e-4;
    for (x, qd, qdd) in [
        (
            Vector::<4>::new(0.05, -0.08, -0.55, 0.7),
            Vector::<4>::new(0.3, -0.2, 0.5, 0.1),
            Vector::<4>::new(10.0, -5.0, 3.0, 2.0),
        ),
        (
            Vector::<4>::new(-0.14, 0.12, -0.51, -1.4),
            Vector::<4>::new(-2.0, 1.5, 0.7, -1.1),
            Vector::<4>::new(-30.0, 20.0, 45.0, -8.0),
        ),
    ] {
        let q = r.ik(&x).unwrap();
        let kin = r.kinematics(&q, &x);
        let xdd = r.pose_acceleration(&kin, &qd, &qdd);
        let at = |t: f64| solve(r, &(q + qd * t + qdd * (0.5 * t * t)), &x).x;
        let fd = (at(h) - at(0.0) * 2.0 + at(-h)) / (h * h);
        assert_rows_close(
            &Vector::<4>::from(xdd),
            &fd,
            1e-5,
            1e-2,
            "Ẍ vs second differences of FK",
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Nominal dynamic model
// ---------------------------------------------------------------------------------------------

/// Random positive parameters around the nominal ones (the identities hold for any Θ).
fn theta_strategy() -> impl Strategy<Value = Theta> {
    proptest::array::uniform4(0.2..=3.0f64).prop_map(|s| {
        let n = veloce().theta_nominal;
        Theta::new(n[0] * s[0], n[1] * s[1], n[2] * s[2], n[3] * s[3])
    })
}

/// Nominal potential energy `V = m_p g (z + ρ (h0 + k α)) − m_a r_Ga g Σ sin q_i`, whose
/// gradient is `G`.
fn nominal_potential<const N: usize>(r: &Robot<N>, kin: &KinState<N>, th: &Theta) -> f64 {
    let alpha = if N == 4 { kin.x[3] } else { 0.0 };
    let lift = if N == 4 { r.rho * (r.h0 + r.k * alpha) } else { 0.0 };
    th[0] * GRAVITY * (kin.x[2] + lift) - th[3] * GRAVITY * kin.q.iter().map(|q| q.sin()).sum::<f64>()
}

fn check_nominal<const N: usize>(r: &Robot<N>, x: &Vector<N>, qd: &Vector<N>, qdd: &Vector<N>, th: &Theta) {
    let q = r.ik(x).unwrap();
    let kin = r.kinematics(&q, x);
    let m = r.mass_matrix(&kin, th);

    // M symmetric positive definite, and M ≥ I_a 1 (Jᵀ M_p J is positive semi-definite)
    assert!((m - m.transpose()).amax() <= 1e-15 * m.amax(), "M not symmetric: {m}");
    let shifted = m - nalgebra::SMatrix::<f64, N, N>::identity() * (th[2] * (1.0 - 1e-9));
    assert!(shifted.cholesky().is_some(), "λ_min(M) < I_a = {}: {m}", th[2]);

    // Ṁ − 2C skew-symmetric, Ṁ by central differences along q̇
    let c = r.coriolis_matrix(&kin, qd, th);
    let mp = r.mass_matrix(&solve(r, &(q + qd * H), x), th);
    let mm = r.mass_matrix(&solve(r, &(q - qd * H), x), th);
    let mdot = (mp - mm) / (2.0 * H);
    let n = mdot - c * 2.0;
    let scale = mdot.amax().max(c.amax()).max(1e-9);
    assert!(
        (n + n.transpose()).amax() <= 1e-6 * scale,
        "Ṁ − 2C not skew-symmetric: {n} (scale {scale:e})"
    );

    // C q̇ from the matrix and from the vector routine
    let jdqd = r.jdot_qd(&kin, qd);
    let cqd = r.coriolis_qd(&kin, &jdqd, th);
    assert_vec_close(&(c * qd), &cqd, 1e-12, 1e-12, "C(q, q̇) q̇ vs coriolis_qd");

    // Y Θ = M q̈ + C q̇ + G, and the direct inverse dynamics
    let g = r.gravity(&kin, th);
    let tau = m * qdd + cqd + g;
    let y = r.regressor(&kin, qd, qdd);
    assert_vec_close(&(y * th), &tau, 1e-12, 1e-12, "Y Θ vs M q̈ + C q̇ + G");
    let direct = r.inverse_dynamics_with(&kin, &jdqd, qdd, th);
    assert_vec_close(&direct, &tau, 1e-12, 1e-12, "inverse_dynamics_with vs M q̈ + C q̇ + G");
    let xdd = r.pose_acceleration(&kin, qd, qdd);
    let yt = r.regressor_task(&kin, &xdd, qdd);
    assert_vec_close(&(yt * th), &tau, 1e-12, 1e-12, "regressor_task Θ");

    // nominal_terms: the same values, computed together
    let t = r.nominal_terms(&kin, qd, qdd, th);
    assert!((t.m - m).amax() <= 1e-15 * m.amax());
    assert_vec_close(&t.c_qd, &cqd, 1e-15, 1e-15, "nominal_terms.c_qd");
    assert_vec_close(&t.g, &g, 1e-15, 1e-15, "nominal_terms.g");
    assert_vec_close(&t.jdot_qd, &jdqd, 1e-15, 1e-15, "nominal_terms.jdot_qd");
    assert!((t.y - y).amax() <= 1e-15 * y.amax());

    // G = ∂V/∂q, by central differences along each joint
    let mut dv = Vector::<N>::zeros();
    for i in 0..N {
        let mut e = Vector::<N>::zeros();
        e[i] = H;
        let vp = nominal_potential(r, &solve(r, &(q + e), x), th);
        let vm = nominal_potential(r, &solve(r, &(q - e), x), th);
        dv[i] = (vp - vm) / (2.0 * H);
    }
    assert_vec_close(&dv, &g, 1e-7, 1e-6, "G vs ∂V/∂q");
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn veloce_nominal_model_structure(
        u in unit::<4>(),
        qd in sym::<4>(3.0),
        qdd in sym::<4>(50.0),
        th in theta_strategy(),
    ) {
        check_nominal(veloce(), &in_box(veloce(), u), &qd, &qdd, &th);
        check_nominal(veloce(), &in_box(veloce(), u), &qd, &qdd, &veloce().theta_nominal);
    }

    #[test]
    fn delta_nominal_model_structure(
        u in unit::<3>(),
        qd in sym::<3>(3.0),
        qdd in sym::<3>(50.0),
    ) {
        let r = delta();
        check_nominal(r, &in_box(r, u), &qd, &qdd, &r.theta_nominal);
    }
}

#[test]
fn regressor_columns_are_the_documented_ones() {
    // Each column is the model with a unit parameter and the others zero.
    let r = veloce();
    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let q = r.ik(&x).unwrap();
    let kin = r.kinematics(&q, &x);
    let qd = Vector::<4>::new(0.3, -0.2, 0.5, 0.1);
    let qdd = Vector::<4>::new(10.0, -5.0, 3.0, 2.0);
    let y = r.regressor(&kin, &qd, &qdd);
    for c in 0..4 {
        let mut th = Theta::zeros();
        th[c] = 1.0;
        let t = r.nominal_terms(&kin, &qd, &qdd, &th);
        let tau = t.m * qdd + t.c_qd + t.g;
        assert_vec_close(&tau, &y.column(c).into_owned(), 1e-12, 1e-12, &format!("column {c}"));
    }
    // column I_a is q̈ and column m_a r_Ga is −g cos q
    for i in 0..4 {
        assert_eq!(y[(i, 2)], qdd[i]);
        assert!((y[(i, 3)] + GRAVITY * q[i].cos()).abs() < 1e-15);
    }
    // Delta: the I_p column is identically zero
    let d = delta();
    let xd = Vector::<3>::new(0.01, -0.02, -0.25);
    let qd3 = d.ik(&xd).unwrap();
    let kd = d.kinematics(&qd3, &xd);
    let yd = d.regressor(
        &kd,
        &Vector::<3>::new(1.0, -2.0, 0.5),
        &Vector::<3>::new(3.0, 1.0, -4.0),
    );
    assert!(yd.column(1).iter().all(|v| *v == 0.0));
}

// ---------------------------------------------------------------------------------------------
// High-fidelity plant: first-principles Lagrangian
// ---------------------------------------------------------------------------------------------

/// Kinetic energy of the plant written from its physical description (docs/model.md §4), independently
/// of `Plant`: rotors and rear arms about their axes, forearms as uniform rods
/// (`m/6 (v_B² + v_B·v_C + v_C²)`), parts A (with the payload) and B as point masses, and the
/// tool shaft (with the payload's inertia) rotating with α.
fn kinetic_first_principles<const N: usize>(p: &Plant<N>, kin: &KinState<N>, qd: &Vector<N>) -> f64 {
    let r = &p.robot;
    let m = &p.inertia;
    let xd = kin.j * qd;
    let alpha_d = if N == 4 { xd[3] } else { 0.0 };
    let vp = Vector3::new(xd[0], xd[1], xd[2]);
    let ez = Vector3::z();
    let mut t = 0.0;
    for i in 0..N {
        let leg = &r.legs[i];
        let qi = kin.q[i];
        t += 0.5 * (m.actuator_inertia + m.rear_arm_inertia) * qd[i] * qd[i];
        let vb = -r.l * (qi.sin() * leg.dir + qi.cos() * ez) * qd[i];
        let vc = vp + ez * (leg.sigma * r.k * alpha_d);
        t += m.forearm_mass / 6.0 * (vb.norm_squared() + vb.dot(&vc) + vc.norm_squared());
    }
    t += 0.5 * (m.plate_a_mass + p.payload.mass) * vp.norm_squared();
    t += 0.5 * m.plate_b_mass * (vp + ez * (r.k * alpha_d)).norm_squared();
    t += 0.5 * (m.tool_inertia + p.payload.inertia) * alpha_d * alpha_d;
    t
}

/// Potential energy from first principles: arm centres of mass at `r_ra` from the pivot, rods'
/// weights at their midpoints, the two plate parts.
fn potential_first_principles<const N: usize>(p: &Plant<N>, kin: &KinState<N>) -> f64 {
    let r = &p.robot;
    let m = &p.inertia;
    let alpha = if N == 4 { kin.x[3] } else { 0.0 };
    let mut v = 0.0;
    for i in 0..N {
        let leg = &r.legs[i];
        let qi = kin.q[i];
        let arm_com = leg.pivot + m.rear_arm_com * (qi.cos() * leg.dir - qi.sin() * Vector3::z());
        v += m.rear_arm_mass * GRAVITY * arm_com.z;
        let b = r.elbow(i, qi);
        let c = r.plate_point(i, &kin.x);
        v += m.forearm_mass * GRAVITY * 0.5 * (b.z + c.z);
    }
    let z = kin.x[2];
    v += (m.plate_a_mass + p.payload.mass) * GRAVITY * z;
    v += m.plate_b_mass * GRAVITY * (z + r.h0 + r.k * alpha);
    v
}

/// The mass matrix of a quadratic form by polarization (exact up to rounding).
fn polarize<const N: usize>(t: impl Fn(&Vector<N>) -> f64) -> nalgebra::SMatrix<f64, N, N> {
    let mut m = nalgebra::SMatrix::<f64, N, N>::zeros();
    let e = |i: usize| {
        let mut v = Vector::<N>::zeros();
        v[i] = 1.0;
        v
    };
    for i in 0..N {
        m[(i, i)] = 2.0 * t(&e(i));
        for j in 0..i {
            let mij = t(&(e(i) + e(j))) - t(&e(i)) - t(&e(j));
            m[(i, j)] = mij;
            m[(j, i)] = mij;
        }
    }
    m
}

/// Checks `M_t` and `M_t q̈ + h_t` against the Lagrangian `d/dt ∂T/∂q̇ − ∂T/∂q + ∂V/∂q` of the
/// first-principles energies, all derivatives by central differences (step 1e-5: error
/// `O(h²) + O(ε/h)` ≈ 1e-10 relative; tolerance 1e-7).
fn check_plant_lagrangian<const N: usize>(p: &Plant<N>, x: &Vector<N>, qd: &Vector<N>, qdd: &Vector<N>) {
    let r = &p.robot;
    let q = r.ik(x).unwrap();
    let kin = r.kinematics(&q, x);
    let terms = p.terms(&kin, qd);

    // M_t: symmetric positive definite, equal to the first-principles one
    let m = terms.m;
    assert!((m - m.transpose()).amax() <= 1e-15 * m.amax(), "M_t not symmetric");
    assert!(m.cholesky().is_some(), "M_t not positive definite: {m}");
    let mfp = polarize(|v| kinetic_first_principles(p, &kin, v));
    assert!(
        (m - mfp).amax() <= 1e-12 * m.amax(),
        "M_t {m} vs first principles {mfp}"
    );
    let ke = p.kinetic_energy(&kin, qd);
    assert!((ke - kinetic_first_principles(p, &kin, qd)).abs() <= 1e-12 * ke.max(1e-12));
    let pe = p.potential_energy(&kin);
    assert!((pe - potential_first_principles(p, &kin)).abs() <= 1e-12 * pe.abs().max(1.0));

    // Lagrangian: momentum p(t) = M(q(t)) q̇(t) along q(t) = q + t q̇ + t²/2 q̈
    let h = 1e-5;
    let momentum = |t: f64| {
        let qt = q + qd * t + qdd * (0.5 * t * t);
        let kt = solve(r, &qt, x);
        let mt = polarize(|v| kinetic_first_principles(p, &kt, v));
        mt * (qd + qdd * t)
    };
    let dp_dt = (momentum(h) - momentum(-h)) / (2.0 * h);
    let mut dt_dq = Vector::<N>::zeros();
    let mut dv_dq = Vector::<N>::zeros();
    for i in 0..N {
        let mut e = Vector::<N>::zeros();
        e[i] = h;
        let kp = solve(r, &(q + e), x);
        let km = solve(r, &(q - e), x);
        dt_dq[i] = (kinetic_first_principles(p, &kp, qd) - kinetic_first_principles(p, &km, qd)) / (2.0 * h);
        dv_dq[i] = (potential_first_principles(p, &kp) - potential_first_principles(p, &km)) / (2.0 * h);
    }
    let lagrange = dp_dt - dt_dq + dv_dq;
    let tau = m * qdd + terms.h;
    assert_vec_close(&tau, &lagrange, 1e-7, 1e-3, "M_t q̈ + h_t vs Lagrangian");
    let inv = p.inverse_dynamics(&kin, qd, qdd);
    assert_vec_close(&inv, &(tau + p.friction_torque(qd)), 1e-14, 1e-14, "inverse_dynamics");
}

fn payload_plant<const N: usize>(r: &Robot<N>) -> Plant<N> {
    let mut cfg = PlantConfig::ideal();
    cfg.payload = Payload {
        mass: 0.5,
        inertia: 3e-4,
    };
    cfg.mismatch.forearm_mass.scale = 1.3;
    cfg.mismatch.plate_b_mass.offset = 0.05;
    cfg.mismatch.rear_arm_com.scale = 0.9;
    cfg.mismatch.tool_inertia.scale = 2.0;
    Plant::new(r, &cfg).unwrap()
}

fn ideal_veloce() -> &'static Plant<4> {
    static P: OnceLock<Plant<4>> = OnceLock::new();
    P.get_or_init(|| Plant::new(veloce(), &PlantConfig::ideal()).unwrap())
}

fn loaded_veloce() -> &'static Plant<4> {
    static P: OnceLock<Plant<4>> = OnceLock::new();
    P.get_or_init(|| payload_plant(veloce()))
}

fn ideal_delta() -> &'static Plant<3> {
    static P: OnceLock<Plant<3>> = OnceLock::new();
    P.get_or_init(|| Plant::new(delta(), &PlantConfig::ideal()).unwrap())
}

/// `h_t(q, 0) = ∂V/∂q` by central differences of `potential_energy`, and the plant at rest
/// gives the nominal gravity vector exactly when it has the nominal structure.
fn check_plant_gravity<const N: usize>(p: &Plant<N>, x: &Vector<N>, nominal: bool) {
    let r = &p.robot;
    let q = r.ik(x).unwrap();
    let kin = r.kinematics(&q, x);
    let h0 = p.terms(&kin, &Vector::<N>::zeros()).h;
    let mut dv = Vector::<N>::zeros();
    for i in 0..N {
        let mut e = Vector::<N>::zeros();
        e[i] = H;
        let vp = p.potential_energy(&solve(r, &(q + e), x));
        let vm = p.potential_energy(&solve(r, &(q - e), x));
        dv[i] = (vp - vm) / (2.0 * H);
    }
    assert_vec_close(&h0, &dv, 1e-7, 1e-6, "h_t(q, 0) vs ∂V/∂q");
    if nominal {
        let g = r.gravity(&kin, &r.theta_nominal);
        assert_vec_close(&h0, &g, 1e-12, 1e-12, "plant at rest vs nominal gravity");
        let rest = p.inverse_dynamics(&kin, &Vector::<N>::zeros(), &Vector::<N>::zeros());
        assert_vec_close(&rest, &g, 1e-12, 1e-12, "plant inverse dynamics at rest");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..config() })]

    #[test]
    fn veloce_plant_matches_the_lagrangian(
        u in unit::<4>(),
        qd in sym::<4>(3.0),
        qdd in sym::<4>(50.0),
    ) {
        let x = in_box(veloce(), u);
        check_plant_lagrangian(ideal_veloce(), &x, &qd, &qdd);
        check_plant_lagrangian(loaded_veloce(), &x, &qd, &qdd);
    }

    #[test]
    fn delta_plant_matches_the_lagrangian(
        u in unit::<3>(),
        qd in sym::<3>(3.0),
        qdd in sym::<3>(50.0),
    ) {
        let x = in_box(delta(), u);
        check_plant_lagrangian(ideal_delta(), &x, &qd, &qdd);
        check_plant_lagrangian(&payload_plant(delta()), &x, &qd, &qdd);
    }

    #[test]
    fn half_split_forearms_overestimate_the_kinetic_energy_by_the_rod_term(
        u in unit::<4>(),
        qd in sym::<4>(3.0),
    ) {
        // Assumption 2 (halves at the ends) vs a uniform rod: ½m(|v_B|² + |v_C|²)/2 − (m/6)(|v_B|²
        // + v_B·v_C + |v_C|²) = (m/12)|v_C − v_B|² per forearm; everything else is identical
        // when the plant has the nominal structure.
        let r = veloce();
        let x = in_box(r, u);
        let q = r.ik(&x).unwrap();
        let kin = r.kinematics(&q, &x);
        let nominal = 0.5 * qd.dot(&(r.mass_matrix(&kin, &r.theta_nominal) * qd));
        let plant = ideal_veloce().kinetic_energy(&kin, &qd);
        let xd = kin.j * qd;
        let mut rod = 0.0;
        for i in 0..4 {
            let vc = Vector3::new(xd[0], xd[1], xd[2] + r.legs[i].sigma * r.k * xd[3]);
            let vb = kin.db[i] * qd[i];
            rod += r.inertia.forearm_mass / 12.0 * (vc - vb).norm_squared();
        }
        prop_assert!(
            (nominal - plant - rod).abs() <= 1e-13 * nominal,
            "T_nominal − T_plant = {:e}, rod term {rod:e}",
            nominal - plant
        );
    }

    #[test]
    fn plant_gravity_is_the_gradient_of_the_potential(u in unit::<4>(), v in unit::<3>()) {
        check_plant_gravity(ideal_veloce(), &in_box(veloce(), u), true);
        check_plant_gravity(loaded_veloce(), &in_box(veloce(), u), false);
        check_plant_gravity(ideal_delta(), &in_box(delta(), v), true);
    }

    #[test]
    fn plant_forward_dynamics_inverts_inverse_dynamics(
        u in unit::<4>(),
        qd in sym::<4>(3.0),
        tau in sym::<4>(20.0),
        dist in sym::<4>(2.0),
    ) {
        let mut cfg = PlantConfig::ideal();
        cfg.friction = Friction::default();
        cfg.payload.mass = 0.5;
        let p = Plant::new(veloce(), &cfg).unwrap();
        let x = in_box(veloce(), u);
        let q = veloce().ik(&x).unwrap();
        // warm start from a guess 1 mm / 10 mrad off
        let guess = x + Vector::<4>::new(1e-3, -1e-3, 1e-3, 1e-2);
        let (qdd, xs) = p.forward_dynamics(&q, &qd, &guess, &tau, &dist).unwrap();
        prop_assert!((xs - x).norm() < 1e-9);
        let kin = veloce().kinematics(&q, &xs);
        let back = p.inverse_dynamics(&kin, &qd, &qdd);
        assert_vec_close(&back, &(tau + dist), 1e-10, 1.0, "M_t q̈ + h_t + Γ_f vs Γ + Γ_d");
        let qdd2 = p.acceleration(&kin, &qd, &tau, &dist).unwrap();
        assert_vec_close(&qdd2, &qdd, 1e-12, 1e-9, "acceleration vs forward_dynamics");
    }
}

// ---------------------------------------------------------------------------------------------
// Plant: energy conservation of free motion
// ---------------------------------------------------------------------------------------------

/// Outcome of a free-motion run.
#[derive(Debug)]
struct EnergyRun {
    /// Largest |E(t) − E(0)| (J).
    drift: f64,
    /// Largest kinetic energy reached (J): the energy exchanged, the scale of the drift.
    t_max: f64,
    /// Largest increase of E over one step (J) (for dissipative runs).
    max_rise: f64,
    /// E(end) − E(0) (J).
    change: f64,
    /// Every pose visited stayed in the working box.
    in_box: bool,
}

impl EnergyRun {
    fn relative_drift(&self) -> f64 {
        self.drift / self.t_max
    }
}

/// Joint accelerations `(q̈, X)` from `(q, q̇, X guess)`.
type Accel<'a, const N: usize> = dyn Fn(&Vector<N>, &Vector<N>, &Vector<N>) -> (Vector<N>, Vector<N>) + 'a;

/// Fixed-step RK4 at `dt` on the state (q, q̇) under the constant torque `tau`, each stage
/// solving the forward model warm-started from the previous stage's pose (as the simulator
/// does). The energy is `E = T + V − τᵀq`: a constant torque is conservative.
fn free_motion<const N: usize>(
    p: &Plant<N>,
    q0: &Vector<N>,
    x_guess: &Vector<N>,
    qd0: &Vector<N>,
    tau: &Vector<N>,
    dt: f64,
    steps: usize,
    accel: &Accel<'_, N>,
) -> EnergyRun {
    let r = &p.robot;
    let mut q = *q0;
    let mut qd = *qd0;
    let mut x = r.fk(&q, x_guess).expect("initial state assembles").x;
    let energy = |q: &Vector<N>, qd: &Vector<N>, x: &Vector<N>| {
        let kin = r.kinematics(q, x);
        let t = p.kinetic_energy(&kin, qd);
        (t, t + p.potential_energy(&kin) - tau.dot(q))
    };
    let (t0, e0) = energy(&q, &qd, &x);
    let mut run = EnergyRun {
        drift: 0.0,
        t_max: t0,
        max_rise: f64::NEG_INFINITY,
        change: 0.0,
        in_box: r.in_workspace(&x),
    };
    let mut e_prev = e0;
    let h2 = dt / 2.0;
    for _ in 0..steps {
        let (a1, x1) = accel(&q, &qd, &x);
        let (a2, x2) = accel(&(q + qd * h2), &(qd + a1 * h2), &x1);
        let (a3, x3) = accel(&(q + (qd + a1 * h2) * h2), &(qd + a2 * h2), &x2);
        let (a4, _) = accel(&(q + (qd + a2 * h2) * dt), &(qd + a3 * dt), &x3);
        q += (qd * 6.0 + (a1 + a2 + a3) * dt) * (dt / 6.0);
        qd += (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (dt / 6.0);
        x = r.fk(&q, &x).expect("free motion stays assembled").x;
        let (t, e) = energy(&q, &qd, &x);
        run.drift = run.drift.max((e - e0).abs());
        run.t_max = run.t_max.max(t);
        run.max_rise = run.max_rise.max(e - e_prev);
        run.in_box &= r.in_workspace(&x);
        e_prev = e;
    }
    run.change = e_prev - e0;
    run
}

/// The plant's own forward dynamics.
fn plant_accel<const N: usize>(p: &Plant<N>, tau: Vector<N>) -> Box<Accel<'_, N>> {
    Box::new(move |q, qd, guess| {
        p.forward_dynamics(q, qd, guess, &tau, &Vector::<N>::zeros())
            .expect("forward dynamics")
    })
}

/// A deliberately wrong plant: `h_t` with the forearm-rod term `(m_fa/6) Σ Jᵀ E_iᵀ ∂²B_i q̇_i²`
/// dropped (`drop_rod`), or with its velocity-dependent part 1 % too large.
fn broken_accel(p: &Plant<4>, tau: Vector<4>, drop_rod: bool) -> Box<Accel<'_, 4>> {
    Box::new(move |q, qd, guess| {
        let r = &p.robot;
        let kin = r.fk_kinematics(q, guess).expect("forward model");
        let t = p.terms(&kin, qd);
        let mut h = t.h;
        if drop_rod {
            let c6 = p.inertia.forearm_mass / 6.0;
            for i in 0..4 {
                let leg = &r.legs[i];
                let (c, s) = (kin.cos_q[i], kin.sin_q[i]);
                let ddb = -r.l * Vector3::new(c * leg.dir.x, c * leg.dir.y, -s);
                let e = Vector::<4>::new(ddb.x, ddb.y, ddb.z, leg.sigma * r.k * ddb.z);
                h -= kin.j.tr_mul(&e) * (c6 * qd[i] * qd[i]);
            }
        } else {
            let h0 = p.terms(&kin, &Vector::<4>::zeros()).h;
            h += (h - h0) * 0.01;
        }
        let qdd = t.m.cholesky().expect("M_t is SPD").solve(&(tau - h));
        (qdd, kin.x)
    })
}

/// Relative energy drift allowed (drift over the largest kinetic energy of the run). Measured
/// (see `docs/model.md`): ≤ 1e-11 in and near the box, ≈ 1e-8 at the hanging equilibrium
/// (a stiff, nearly serial-singular configuration); a 1 % error in the velocity terms or the
/// missing rod term gives ≥ 7e-5.
const ENERGY_TOL: f64 = 1e-6;

/// Three free motions: (1) around home, held by the constant torque that balances gravity
/// there (stays in the box); (2) zero torque, falling from home for 0.2 s (the plate drops
/// 17 cm, T reaches 3.3 J; after that the motion nears a parallel singularity); (3) zero torque
/// around the hanging equilibrium (every leg nearly stretched, outside the box).
fn energy_scenarios() -> [(&'static str, Vector<4>, Vector<4>, Vector<4>, Vector<4>, usize); 3] {
    let r = veloce();
    let q_home = r.ik(&r.home).unwrap();
    let hold = r.gravity(&r.kinematics(&q_home, &r.home), &r.theta_nominal);
    let v = Vector::<4>::new(0.2, -0.1, 0.1, 0.3);
    let zero = Vector::<4>::zeros();
    [
        ("held at home", q_home, r.home, v, hold, 30_000),
        ("falling from home", q_home, r.home, v, zero, 2_000),
        (
            "hanging",
            Vector::<4>::new(1.65, 1.64, 1.65, 1.64),
            Vector::<4>::new(0.0, 0.0, -0.7227, -2.5008),
            v,
            zero,
            30_000,
        ),
    ]
}

#[test]
fn free_motion_conserves_energy() {
    let p = ideal_veloce();
    for (name, q0, x0, qd0, tau, steps) in energy_scenarios() {
        let run = free_motion(p, &q0, &x0, &qd0, &tau, 1e-4, steps, &*plant_accel(p, tau));
        eprintln!(
            "{name}: {:.1} s, drift {:.3e} J, T_max {:.3e} J, relative {:.3e}",
            steps as f64 * 1e-4,
            run.drift,
            run.t_max,
            run.relative_drift()
        );
        assert!(
            run.relative_drift() < ENERGY_TOL,
            "{name}: energy drift {:.3e} relative to T_max = {:.3e} J",
            run.relative_drift(),
            run.t_max
        );
        if name == "held at home" {
            assert!(run.in_box, "the held motion left the working box");
        }
    }
}

#[test]
fn energy_test_catches_a_wrong_velocity_term() {
    // The same runs with a wrong h_t drift by far more than the tolerance (two of them are
    // enough: the short fall and 1 s around home).
    let p = ideal_veloce();
    for (name, q0, x0, qd0, tau, steps) in energy_scenarios().into_iter().take(2) {
        for drop_rod in [false, true] {
            let steps = steps.min(10_000);
            let run = free_motion(p, &q0, &x0, &qd0, &tau, 1e-4, steps, &*broken_accel(p, tau, drop_rod));
            eprintln!(
                "{name}, {}: relative drift {:.3e}",
                if drop_rod {
                    "rod term dropped"
                } else {
                    "velocity terms +1 %"
                },
                run.relative_drift()
            );
            assert!(
                run.relative_drift() > 20.0 * ENERGY_TOL,
                "{name}: a wrong model went unnoticed (drift {:.3e})",
                run.relative_drift()
            );
        }
    }
}

/// RK4 on `(X, Ẋ)` with [`Plant::pose_acceleration_lanes`], the form the simulator integrates:
/// the loop closure is solved in closed form at every stage (no Newton iteration). Returns the
/// largest |E − E(0)| and the largest kinetic energy, `E = T + V − τᵀq`.
fn free_motion_in_pose_space(
    p: &Plant<4>,
    x0: &Vector<4>,
    xd0: &Vector<4>,
    tau: &Vector<4>,
    dt: f64,
    steps: usize,
) -> (f64, f64) {
    let r = &p.robot;
    let zero = Vector::<4>::zeros();
    let acc = |x: &Vector<4>, xd: &Vector<4>| p.pose_acceleration_lanes(x, xd, tau, &zero).expect("pose dynamics").0;
    let energy = |x: &Vector<4>, xd: &Vector<4>| {
        let kin = r.kinematics_at_pose(x, true).unwrap();
        let qd = r.joint_velocity(&kin, xd);
        let t = p.kinetic_energy(&kin, &qd);
        (t, t + p.potential_energy(&kin) - tau.dot(&kin.q))
    };
    let (mut x, mut xd) = (*x0, *xd0);
    let (t0, e0) = energy(&x, &xd);
    let (mut drift, mut t_max) = (0.0f64, t0);
    let h2 = dt / 2.0;
    for _ in 0..steps {
        let a1 = acc(&x, &xd);
        let a2 = acc(&(x + xd * h2), &(xd + a1 * h2));
        let a3 = acc(&(x + (xd + a1 * h2) * h2), &(xd + a2 * h2));
        let a4 = acc(&(x + (xd + a2 * h2) * dt), &(xd + a3 * dt));
        x += (xd * 6.0 + (a1 + a2 + a3) * dt) * (dt / 6.0);
        xd += (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (dt / 6.0);
        let (t, e) = energy(&x, &xd);
        drift = drift.max((e - e0).abs());
        t_max = t_max.max(t);
    }
    (drift, t_max)
}

#[test]
fn free_motion_in_pose_space_conserves_energy() {
    // The first two scenarios of `energy_scenarios` (the hanging one has legs past the
    // elbow-out branch, which the closed-form loop closure does not follow).
    let p = ideal_veloce();
    let r = veloce();
    for (name, q0, x0, qd0, tau, steps) in energy_scenarios().into_iter().take(2) {
        let kin = r.kinematics(&q0, &x0);
        let xd0 = r.pose_velocity(&kin, &qd0);
        let (drift, t_max) = free_motion_in_pose_space(p, &x0, &xd0, &tau, 1e-4, steps);
        eprintln!(
            "{name}, in pose space: drift {drift:.3e} J, T_max {t_max:.3e} J, relative {:.3e}",
            drift / t_max
        );
        assert!(
            drift / t_max < ENERGY_TOL,
            "{name}: relative drift {:.3e}",
            drift / t_max
        );
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn pose_space_plant_dynamics_match_the_joint_space_ones(
        u in unit::<4>(),
        xd in sym::<4>(1.0),
        tau in sym::<4>(20.0),
        dist in sym::<4>(2.0),
        loaded in proptest::bool::ANY,
    ) {
        // Ẍ = J q̈ + J̇ q̇ with q̈ from `forward_dynamics` at q = IK(X), q̇ = −J_q⁻¹ J_x Ẋ.
        let mut cfg = PlantConfig::ideal();
        if loaded {
            cfg.friction = Friction::default();
            cfg.payload = Payload { mass: 0.5, inertia: 1e-4 };
            cfg.mismatch.forearm_mass.scale = 1.2;
        }
        let p = Plant::new(veloce(), &cfg).unwrap();
        let r = veloce();
        let x = in_box(r, u);
        let q = r.ik(&x).unwrap();
        let kin = r.kinematics(&q, &x);
        let qd = r.joint_velocity(&kin, &xd);
        let (qdd, _) = p.forward_dynamics(&q, &qd, &x, &tau, &dist).unwrap();
        let want = r.pose_acceleration(&kin, &qd, &qdd);
        let (a1, qdd1, qd1) = p.pose_dynamics(&x, &xd, &tau, &dist).unwrap();
        assert_vec_close(&a1, &want, 1e-10, 1e-6, "pose_dynamics Ẍ");
        assert_vec_close(&qdd1, &qdd, 1e-10, 1e-6, "pose_dynamics q̈");
        assert_vec_close(&qd1, &qd, 1e-12, 1e-12, "pose_dynamics q̇");
        let (a2, qd2) = p.pose_acceleration_lanes(&x, &xd, &tau, &dist).unwrap();
        assert_vec_close(&a2, &want, 1e-10, 1e-6, "pose_acceleration_lanes Ẍ");
        assert_vec_close(&qd2, &qd, 1e-12, 1e-12, "pose_acceleration_lanes q̇");
        // the same through a geometry computed once (what the simulator reuses across stages)
        let geo = r.pose_geometry(&x).unwrap();
        let (a3, qd3) = p.pose_acceleration_at(&geo, &xd, &tau, &dist).unwrap();
        assert_eq!((a3, qd3), (a2, qd2));
    }

    #[test]
    fn delta_pose_space_plant_dynamics_match_the_joint_space_ones(
        u in unit::<3>(),
        xd in sym::<3>(1.0),
        tau in sym::<3>(2.0),
    ) {
        let r = delta();
        let p = Plant::new(r, &PlantConfig::default()).unwrap();
        let x = in_box(r, u);
        let q = r.ik(&x).unwrap();
        let kin = r.kinematics(&q, &x);
        let qd = r.joint_velocity(&kin, &xd);
        let (qdd, _) = p.forward_dynamics(&q, &qd, &x, &tau, &Vector::<3>::zeros()).unwrap();
        let want = r.pose_acceleration(&kin, &qd, &qdd);
        let (a, qd2) = p.pose_acceleration_lanes(&x, &xd, &tau, &Vector::<3>::zeros()).unwrap();
        assert_vec_close(&a, &want, 1e-10, 1e-6, "Delta pose_acceleration_lanes Ẍ");
        assert_vec_close(&qd2, &qd, 1e-12, 1e-12, "Delta pose_acceleration_lanes q̇");
    }

    /// The lane form of the legs' geometry (all legs at once, one SIMD lane per leg) runs the
    /// same leg primitives as the joint-space routines: bit for bit the same numbers.
    #[test]
    fn the_lane_geometry_is_the_joint_space_geometry_bit_for_bit(u in unit::<4>(), v in unit::<3>()) {
        fn check<const N: usize>(r: &Robot<N>, x: &Vector<N>) {
            let geo = r.pose_geometry(x).unwrap();
            let kin = r.kinematics_at_pose(x, true).unwrap();
            assert_eq!(geo.cos_q(), kin.cos_q);
            assert_eq!(geo.jq(), kin.jq.map(|v| 1.0 / (1.0 / v)));
            let q = r.ik(x).unwrap();
            let qa = geo.joint_angles();
            for i in 0..N {
                // the vectorized atan2 is within 2 ulp of libm's
                assert!((qa[i] - q[i]).abs() <= 4.5e-16 * (1.0 + q[i].abs()), "{} vs {}", qa[i], q[i]);
            }
        }
        check(veloce(), &in_box(veloce(), u));
        check(delta(), &in_box(delta(), v));
    }
}

#[test]
fn friction_only_dissipates() {
    let mut cfg = PlantConfig::ideal();
    cfg.friction = Friction::default();
    let p = Plant::new(veloce(), &cfg).unwrap();
    let [(_, q0, x0, qd0, tau, _), ..] = energy_scenarios();
    let run = free_motion(&p, &q0, &x0, &(qd0 * 5.0), &tau, 1e-4, 5_000, &*plant_accel(&p, tau));
    assert!(
        run.max_rise <= 1e-12,
        "energy rose by {:.3e} J in one step",
        run.max_rise
    );
    assert!(
        run.change < -0.5 * run.t_max,
        "friction dissipated only {:.3e} J",
        -run.change
    );
}

// ---------------------------------------------------------------------------------------------
// Plant: friction, payload, mismatch
// ---------------------------------------------------------------------------------------------

#[test]
fn friction_torque_follows_the_formula() {
    let f = Friction {
        viscous: 0.07,
        coulomb: 0.3,
        smoothing_velocity: 2e-3,
    };
    let mut cfg = PlantConfig::ideal();
    cfg.friction = f;
    let p = Plant::new(veloce(), &cfg).unwrap();
    let qd = Vector::<4>::new(0.5, -1e-3, 0.0, -3.0);
    let tf = p.friction_torque(&qd);
    for i in 0..4 {
        let want = 0.07 * qd[i] + 0.3 * (qd[i] / 2e-3).tanh();
        assert!((tf[i] - want).abs() < 1e-15, "leg {i}: {} vs {want}", tf[i]);
    }
    // odd, and bounded by the Coulomb level plus the viscous part
    assert_eq!(p.friction_torque(&-qd), -tf);
    assert!((tf[0] - (0.07 * 0.5 + 0.3)).abs() < 1e-12);
    // the default friction of the simulated robot
    let d = Friction::default();
    assert_eq!((d.viscous, d.coulomb, d.smoothing_velocity), (0.05, 0.10, 1e-3));
    assert_eq!(ideal_veloce().friction_torque(&qd), Vector::<4>::zeros());
    // friction enters the plant as −Γ_f
    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let q = veloce().ik(&x).unwrap();
    let kin = veloce().kinematics(&q, &x);
    let qdd = Vector::<4>::new(1.0, 2.0, -3.0, 0.5);
    let without = Plant::new(veloce(), &PlantConfig::ideal()).unwrap();
    let diff = p.inverse_dynamics(&kin, &qd, &qdd) - without.inverse_dynamics(&kin, &qd, &qdd);
    assert_vec_close(&diff, &tf, 1e-12, 1e-12, "friction in the inverse dynamics");
}

#[test]
fn equivalent_theta_carries_the_payload_and_the_mismatch() {
    let r = veloce();
    let ideal = ideal_veloce();
    assert_vec_close(
        &ideal.equivalent_theta(),
        &r.theta_nominal,
        1e-15,
        1e-15,
        "ideal plant Θ",
    );
    let mut cfg = PlantConfig::ideal();
    cfg.payload = Payload {
        mass: 0.5,
        inertia: 1e-4,
    };
    let p = Plant::new(r, &cfg).unwrap();
    let th = p.equivalent_theta();
    assert!((th[0] - (r.theta_nominal[0] + 0.5)).abs() < 1e-15);
    assert!((th[1] - (r.theta_nominal[1] + 1e-4)).abs() < 1e-18);
    assert_eq!(th[2], r.theta_nominal[2]);
    assert_eq!(th[3], r.theta_nominal[3]);

    // scale and offset: value = nominal · scale + offset
    let mut cfg = PlantConfig::ideal();
    cfg.mismatch.plate_a_mass.scale = 1.5;
    cfg.mismatch.plate_a_mass.offset = 0.01;
    cfg.mismatch.actuator_inertia.offset = 1e-3;
    let p = Plant::new(r, &cfg).unwrap();
    assert!((p.inertia.plate_a_mass - (0.6 * 1.5 + 0.01)).abs() < 1e-15);
    let th = p.equivalent_theta();
    assert!((th[0] - (r.theta_nominal[0] + 0.3 + 0.01)).abs() < 1e-14);
    assert!((th[2] - (r.theta_nominal[2] + 1e-3)).abs() < 1e-15);

    // Delta: no I_p, payload still adds to m_p
    let mut cfg = PlantConfig::ideal();
    cfg.payload.mass = 0.05;
    let pd = Plant::new(delta(), &cfg).unwrap();
    let th = pd.equivalent_theta();
    assert!((th[0] - (delta().theta_nominal[0] + 0.05)).abs() < 1e-15);
    assert_eq!(th[1], 0.0);
}

#[test]
fn payload_changes_the_plant_at_rest_by_its_weight() {
    // A payload m on part A adds m g Jᵀ e_z to the static torque.
    let r = veloce();
    let mut cfg = PlantConfig::ideal();
    cfg.payload.mass = 0.5;
    let p = Plant::new(r, &cfg).unwrap();
    let x = Vector::<4>::new(-0.1, 0.04, -0.52, -0.9);
    let q = r.ik(&x).unwrap();
    let kin = r.kinematics(&q, &x);
    let zero = Vector::<4>::zeros();
    let diff = p.terms(&kin, &zero).h - ideal_veloce().terms(&kin, &zero).h;
    let want = kin.j.tr_mul(&Vector::<4>::new(0.0, 0.0, 0.5 * GRAVITY, 0.0));
    assert_vec_close(&diff, &want, 1e-12, 1e-12, "payload weight");
}

#[test]
fn plant_rejects_negative_parameters_naming_the_field() {
    let mut cfg = PlantConfig::ideal();
    cfg.mismatch.forearm_mass.scale = -1.0;
    match Plant::new(veloce(), &cfg) {
        Err(ModelError::Invalid { field, .. }) => assert_eq!(field, "mismatch.forearm_mass"),
        other => panic!("unexpected {other:?}"),
    }
    let mut cfg = PlantConfig::ideal();
    cfg.payload.mass = f64::NAN;
    match Plant::new(veloce(), &cfg) {
        Err(ModelError::Invalid { field, .. }) => assert_eq!(field, "payload.mass"),
        other => panic!("unexpected {other:?}"),
    }
    let mut cfg = PlantConfig::ideal();
    cfg.friction.smoothing_velocity = 0.0;
    match Plant::new(veloce(), &cfg) {
        Err(ModelError::Invalid { field, .. }) => assert_eq!(field, "friction.smoothing_velocity"),
        other => panic!("unexpected {other:?}"),
    }
}

// ---------------------------------------------------------------------------------------------
// Robot descriptions
// ---------------------------------------------------------------------------------------------

fn expect_invalid<T: std::fmt::Debug>(r: Result<T, ModelError>, want_field: &str) -> String {
    match r {
        Err(e @ ModelError::Invalid { .. }) => {
            let ModelError::Invalid { field, .. } = &e else {
                unreachable!()
            };
            assert_eq!(field, want_field, "{e}");
            e.to_string()
        }
        other => panic!("expected an invalid `{want_field}`, got {other:?}"),
    }
}

#[test]
fn invalid_descriptions_name_the_field() {
    let mut d = RobotDescription::veloce();
    d.forearm = -0.53;
    let msg = expect_invalid(Robot::<4>::new(d), "forearm");
    assert!(msg.contains("-0.53"), "{msg}");

    let mut d = RobotDescription::veloce();
    d.rear_arm = f64::NAN;
    expect_invalid(Robot::<4>::new(d), "rear_arm");

    // a leg count that does not match the robot type
    expect_invalid(Robot::<4>::new(RobotDescription::delta()), "leg");
    expect_invalid(Robot::<3>::new(RobotDescription::veloce()), "leg");
    let mut d = RobotDescription::veloce();
    d.legs.pop();
    d.legs.pop();
    expect_invalid(AnyRobot::from_description(d), "leg");

    // the plate kind must match the leg count
    let mut d = RobotDescription::veloce();
    d.plate = PlateDescription::Rigid;
    expect_invalid(Robot::<4>::new(d), "plate.kind");
    let mut d = RobotDescription::delta();
    d.plate = PlateDescription::Screw { lead: 0.1, h0: 0.0 };
    expect_invalid(Robot::<3>::new(d), "plate.kind");

    let mut d = RobotDescription::veloce();
    d.plate = PlateDescription::Screw { lead: 0.0, h0: 0.04 };
    expect_invalid(Robot::<4>::new(d), "plate.lead");

    let mut d = RobotDescription::veloce();
    d.inertia.forearm_mass = -0.08;
    expect_invalid(Robot::<4>::new(d), "inertia.forearm_mass");

    let mut d = RobotDescription::veloce();
    d.legs[2].pivot[1] = f64::INFINITY;
    let msg = expect_invalid(Robot::<4>::new(d), "leg.pivot");
    // legs are numbered from 1 in messages, coordinates by name
    assert!(msg.contains("inf in y of leg 3"), "{msg}");

    let mut d = RobotDescription::delta();
    d.legs[1].part = pkm_model::PlatePart::B;
    let msg = expect_invalid(Robot::<3>::new(d), "leg.part");
    assert!(msg.contains("leg 2"), "{msg}");

    let mut d = RobotDescription::veloce();
    d.legs[3].azimuth_deg = f64::NAN;
    let msg = expect_invalid(Robot::<4>::new(d), "leg.azimuth_deg");
    assert!(msg.contains("leg 4"), "{msg}");

    let mut d = RobotDescription::veloce();
    for leg in &mut d.legs {
        leg.part = pkm_model::PlatePart::A;
    }
    expect_invalid(Robot::<4>::new(d), "leg.part");

    let mut d = RobotDescription::veloce();
    d.home = vec![0.0, 0.0, -0.55];
    expect_invalid(Robot::<4>::new(d), "home");

    let mut d = RobotDescription::veloce();
    d.workspace_min[2] = -0.4;
    let msg = expect_invalid(Robot::<4>::new(d), "workspace_min");
    assert!(msg.contains("in z"), "{msg}");

    let mut d = RobotDescription::veloce();
    d.home[3] = f64::NAN;
    let msg = expect_invalid(Robot::<4>::new(d), "home");
    assert!(msg.contains("NaN in alpha"), "{msg}");

    // a box that cannot be reached is an assembly error
    let mut d = RobotDescription::veloce();
    d.workspace_min[2] = -1.0;
    match Robot::<4>::new(d) {
        Err(ModelError::Assembly { message }) => assert!(message.contains("corner"), "{message}"),
        other => panic!("unexpected {other:?}"),
    }
}
