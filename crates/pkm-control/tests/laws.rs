//! Each law's output at a hand-computed state.
//!
//! The reference sits at the check pose `X_d = (0.05, −0.08, −0.55, 0.7)` and moves
//! (`q̇_d`, `q̈_d` from the inverse models of a non-zero `Ẋ_d`, `Ẍ_d`); the measured state is
//! the reference plus known offsets. The expected torques are formed in the test from the
//! equations of docs/controllers.md, with the model terms taken from pkm-model's
//! `mass_matrix`, `coriolis_matrix` and `gravity` (not the `inverse_dynamics_with` /
//! `regressor` paths the laws use), and the regressor assembled column by column from the
//! model's linearity in Θ.

mod common;

use approx::assert_relative_eq;
use common::*;
use pkm_control::gains::ParamMap;
use pkm_control::{
    build, AdaptiveTsmGains, AugmentedPdGains, ComputedTorqueGains, Controller, ControllerConfig, Diag, JointState,
    PdGains, PidGains, Reference, SlotineLiGains, StandardTsmGains, TsmGains,
};
use pkm_model::{Robot, Theta, Vector};

fn per_joint(v: [f64; 4]) -> Diag {
    Diag::PerJoint(v.to_vec())
}

fn vec4(v: [f64; 4]) -> Vector<4> {
    Vector::<4>::from(v)
}

/// One step of a law built from `cfg`.
fn step(
    robot: &Robot<4>,
    cfg: &ControllerConfig,
    m: &JointState<4>,
    r: &Reference<4>,
) -> (Box<dyn Controller<4>>, Vector<4>) {
    let mut c = build(cfg, robot, TS).unwrap();
    let mut tau = Vector::<4>::zeros();
    c.step(0.0, m, r, &mut tau).unwrap();
    (c, tau)
}

fn assert_torque(got: &Vector<4>, want: &Vector<4>) {
    for i in 0..4 {
        assert_relative_eq!(got[i], want[i], epsilon = 1e-11, max_relative = 1e-9);
    }
}

/// The measured pose (forward model from the desired pose, as the laws' first step).
fn measured_pose(robot: &Robot<4>, m: &JointState<4>, r: &Reference<4>) -> Vector<4> {
    fk_at(robot, &m.q, &r.x)
}

#[test]
fn the_tests_model_helpers_reproduce_the_spec_check_values() {
    // docs/paper.md's test vector: Y Θ_nominal at X = (0.05, −0.08, −0.55, 0.7), q̇ = (0.3, −0.2, 0.5, 0.1),
    // q̈ = (10, −5, 3, 2).
    let robot = veloce();
    let x = x_check();
    let q = robot.ik(&x).unwrap();
    let qd = vec4([0.3, -0.2, 0.5, 0.1]);
    let qdd = vec4([10.0, -5.0, 3.0, 2.0]);
    let want = [-0.823466413, -1.286531021, -0.971810255, -1.315605766];
    let by_terms = model_torque(&robot, &q, &x, &qd, &qdd, &qd, &robot.theta_nominal);
    let by_columns = regressor_by_columns(&robot, &q, &x, &qd, &qdd, &qd) * robot.theta_nominal;
    for i in 0..4 {
        assert!((by_terms[i] - want[i]).abs() < 1e-8, "{by_terms}");
        assert!((by_columns[i] - want[i]).abs() < 1e-8, "{by_columns}");
    }
}

#[test]
fn pd_is_minus_kp_e_minus_kd_edot() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let kp = [1000.0, 1500.0, 2000.0, 2500.0];
    let kd = [10.0, 20.0, 30.0, 40.0];
    let cfg = ControllerConfig::Pd(PdGains {
        kp: per_joint(kp),
        kd: per_joint(kd),
        gravity_compensation: false,
    });
    let (_, tau) = step(&robot, &cfg, &m, &r);
    let (e, ed) = (m.q - r.q, m.qd - r.qd);
    let want = Vector::<4>::from_fn(|i, _| -kp[i] * e[i] - kd[i] * ed[i]);
    assert_torque(&tau, &want);
    // With gravity compensation: + G(q_d), the nominal gravity at the desired pose.
    let cfg = ControllerConfig::Pd(PdGains {
        kp: per_joint(kp),
        kd: per_joint(kd),
        gravity_compensation: true,
    });
    let (_, tau) = step(&robot, &cfg, &m, &r);
    let g_d = robot.gravity(&robot.kinematics(&r.q, &r.x), &robot.theta_nominal);
    assert_torque(&tau, &(want + g_d));
}

#[test]
fn pid_integrates_the_error_after_the_output_with_anti_windup() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let (kp, ki, kd) = (2000.0, 20000.0, 20.0);
    let cfg = |ilim: f64| {
        ControllerConfig::Pid(PidGains {
            kp: Diag::Scalar(kp),
            ki: Diag::Scalar(ki),
            kd: Diag::Scalar(kd),
            integral_limit: Diag::Scalar(ilim),
            torque_limit: 127.0,
        })
    };
    let (e, ed) = (m.q - r.q, m.qd - r.qd);
    // Step 0 uses z = 0 and leaves z = T_s e; step 1 uses it and leaves 2 T_s e.
    let (mut c, tau0) = step(&robot, &cfg(5.0), &m, &r);
    assert_torque(&tau0, &(-e * kp - ed * kd));
    assert_eq!(c.snapshot().integral, e * TS);
    let mut tau1 = Vector::<4>::zeros();
    c.step(TS, &m, &r, &mut tau1).unwrap();
    assert_torque(&tau1, &(-e * kp - e * (TS * ki) - ed * kd));
    assert_eq!(c.snapshot().integral, e * TS + e * TS);

    // Integral action clamped to ±integral_limit (K_i T_s |e| = 2..5e-3 N·m against 3e-3 on
    // joints 0 and 3), and z itself held at ±integral_limit / K_i.
    let ilim = 3.0e-3;
    let zmax = ilim / ki;
    let (mut c, _) = step(&robot, &cfg(ilim), &m, &r);
    c.step(TS, &m, &r, &mut tau1).unwrap();
    let want =
        Vector::<4>::from_fn(|i, _| -kp * e[i] - (ki * (TS * e[i]).clamp(-zmax, zmax)).clamp(-ilim, ilim) - kd * ed[i]);
    assert_torque(&tau1, &want);
    assert_relative_eq!(tau1[0], -kp * e[0] - ilim - kd * ed[0], max_relative = 1e-12);
    assert_relative_eq!(tau1[3], -kp * e[3] + ilim - kd * ed[3], max_relative = 1e-12);
    let z = c.snapshot().integral;
    for i in 0..4 {
        assert_relative_eq!(
            z[i],
            ((TS * e[i]).clamp(-zmax, zmax) + TS * e[i]).clamp(-zmax, zmax),
            max_relative = 1e-12
        );
        assert!(z[i].abs() <= zmax);
    }

    // Conditional integration: a command beyond the torque limit with the error pushing it
    // further out does not integrate (joint 0: e = −0.1 → −K_p e = 200 > 127).
    let big = JointState {
        q: r.q + vec4([-0.1, 0.0, 0.0, 0.0]),
        qd: r.qd,
    };
    let (c, tau) = step(&robot, &cfg(5.0), &big, &r);
    assert_relative_eq!(tau[0], 200.0, max_relative = 1e-12);
    assert_eq!(c.snapshot().integral[0], 0.0);
}

#[test]
fn computed_torque_is_the_model_at_the_measured_state_with_a_pd_outer_loop() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let kp = [9000.0, 10000.0, 11000.0, 12000.0];
    let kd = [150.0, 200.0, 250.0, 300.0];
    let cfg = ControllerConfig::ComputedTorque(ComputedTorqueGains {
        kp: per_joint(kp),
        kd: per_joint(kd),
        theta: None,
    });
    let (_, tau) = step(&robot, &cfg, &m, &r);
    let (e, ed) = (m.q - r.q, m.qd - r.qd);
    let a = Vector::<4>::from_fn(|i, _| r.qdd[i] - kd[i] * ed[i] - kp[i] * e[i]);
    let x = measured_pose(&robot, &m, &r);
    let want = model_torque(&robot, &m.q, &x, &m.qd, &a, &m.qd, &robot.theta_nominal);
    assert_torque(&tau, &want);

    // A user-given Θ replaces the nominal one.
    let theta = [2.0, 1e-3, 0.02, 0.1];
    let cfg = ControllerConfig::ComputedTorque(ComputedTorqueGains {
        kp: per_joint(kp),
        kd: per_joint(kd),
        theta: Some(theta),
    });
    let (_, tau) = step(&robot, &cfg, &m, &r);
    let want = model_torque(&robot, &m.q, &x, &m.qd, &a, &m.qd, &Theta::from(theta));
    assert_torque(&tau, &want);
}

#[test]
fn augmented_pd_is_the_feedforward_on_the_desired_motion_plus_pd() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let kp = [1500.0, 2000.0, 2500.0, 3000.0];
    let kd = [15.0, 20.0, 25.0, 30.0];
    let cfg = ControllerConfig::AugmentedPd(AugmentedPdGains {
        kp: per_joint(kp),
        kd: per_joint(kd),
        theta: None,
    });
    let (_, tau) = step(&robot, &cfg, &m, &r);
    let (e, ed) = (m.q - r.q, m.qd - r.qd);
    let x = measured_pose(&robot, &m, &r);
    // M(q) q̈_d + C(q, q̇) q̇_d + G(q) − K_p e − K_d ė
    let ff = model_torque(&robot, &m.q, &x, &m.qd, &r.qdd, &r.qd, &robot.theta_nominal);
    let want = Vector::<4>::from_fn(|i, _| ff[i] - kp[i] * e[i] - kd[i] * ed[i]);
    assert_torque(&tau, &want);
}

#[test]
fn slotine_li_output_and_one_step_adaptation() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let lambda = [40.0, 50.0, 60.0, 70.0];
    let kd = [10.0, 20.0, 30.0, 40.0];
    let rate = Theta::new(5.0, 0.0, 0.05, 0.0);
    let cfg = ControllerConfig::SlotineLi(SlotineLiGains {
        lambda: per_joint(lambda),
        kd: per_joint(kd),
        gamma_a: ParamMap {
            m_p: Some(rate[0]),
            i_a: Some(rate[2]),
            ..Default::default()
        },
        initial: ParamMap::default(),
        bounds: ParamMap::default(),
    });
    let (mut c, tau) = step(&robot, &cfg, &m, &r);
    let (e, ed) = (m.q - r.q, m.qd - r.qd);
    let lam = vec4(lambda);
    let qd_r = r.qd - lam.component_mul(&e);
    let qdd_r = r.qdd - lam.component_mul(&ed);
    let s = ed + lam.component_mul(&e);
    let x = measured_pose(&robot, &m, &r);
    let y = regressor_by_columns(&robot, &m.q, &x, &m.qd, &qdd_r, &qd_r);
    // Adapted parameters start at 0, the others at their nominal values.
    let nom = robot.theta_nominal;
    let theta0 = Theta::new(0.0, nom[1], 0.0, nom[3]);
    let want = y * theta0 - vec4(kd).component_mul(&s);
    assert_torque(&tau, &want);
    assert_torque(&c.sliding_variable().unwrap(), &s);

    // Θ̂_1 = Θ̂_0 − T_s Γ_a Yᵀ s on the adapted entries; the others stay nominal, bit for bit.
    let theta1_want = theta0 - (y.transpose() * s).component_mul(&rate) * TS;
    let theta1 = c.estimates().unwrap();
    assert_relative_eq!(theta1[0], theta1_want[0], max_relative = 1e-9);
    assert_relative_eq!(theta1[2], theta1_want[2], max_relative = 1e-9);
    assert_ne!(theta1[0], 0.0);
    assert_ne!(theta1[2], 0.0);
    assert_eq!(theta1[1], nom[1]);
    assert_eq!(theta1[3], nom[3]);

    // The next output uses Θ̂_1.
    let mut tau1 = Vector::<4>::zeros();
    c.step(TS, &m, &r, &mut tau1).unwrap();
    assert_torque(&tau1, &(y * theta1 - vec4(kd).component_mul(&s)));
}

#[test]
fn standard_tsm_output_and_its_guarded_singular_term() {
    let robot = veloce();
    let r = check_reference(&robot);
    let beta = [8.0, 10.0, 12.0, 14.0];
    let rr = 5.0 / 7.0;
    let rho_s = [1.0, 2.0, 3.0, 4.0];
    let eta = [3.0, 3.0, 2.0, 1.0];
    let e_floor = 1e-5;
    let cfg = ControllerConfig::StandardTsm(StandardTsmGains {
        beta: per_joint(beta),
        r: rr,
        rho_s: per_joint(rho_s),
        eta: per_joint(eta),
        e_floor,
        theta: None,
    });
    // Joint 1 sits exactly on its reference (e = 0): the singular term uses the floor.
    let mut off = dq();
    off[1] = 0.0;
    let m = JointState {
        q: r.q + off,
        qd: r.qd + dqd(),
    };
    let (c, tau) = step(&robot, &cfg, &m, &r);
    let (e, ed) = (m.q - r.q, m.qd - r.qd);
    let s = Vector::<4>::from_fn(|i, _| ed[i] + beta[i] * sig(e[i], rr));
    let v = Vector::<4>::from_fn(|i, _| {
        let gain = e[i].abs().max(e_floor).powf(rr - 1.0);
        r.qdd[i] - beta[i] * rr * gain * ed[i] - (rho_s[i] + eta[i]) * s[i].signum()
    });
    // v_1 with the floored gain, written out: |e|^{r−1} → 1e-5^{−2/7} ≈ 26.8.
    assert_relative_eq!(
        v[1],
        r.qdd[1] - beta[1] * rr * 1e-5f64.powf(rr - 1.0) * ed[1] - (rho_s[1] + eta[1]) * ed[1].signum(),
        max_relative = 1e-14
    );
    let x = measured_pose(&robot, &m, &r);
    let want = model_torque(&robot, &m.q, &x, &m.qd, &v, &m.qd, &robot.theta_nominal);
    assert_torque(&tau, &want);
    assert_torque(&c.sliding_variable().unwrap(), &s);
}

#[test]
fn nonsingular_tsm_output_with_table_ii_gains() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let (beta, gamma, rho, k1, k2) = (0.004, 1.25, 0.75, 1000.0, 35.0);
    let (_, tau) = step(&robot, &ControllerConfig::default_for("tsm").unwrap(), &m, &r);
    let (e, ed) = (m.q - r.q, m.qd - r.qd);
    // s = e + β sig(ė)^γ;  v = q̈_d − (1/(βγ)) sig(ė)^{2−γ};  Γ = M v + C q̇ + G − K1 s − K2 sig(s)^ρ
    let s = Vector::<4>::from_fn(|i, _| e[i] + beta * sig(ed[i], gamma));
    let v = Vector::<4>::from_fn(|i, _| r.qdd[i] - sig(ed[i], 2.0 - gamma) / (beta * gamma));
    let x = measured_pose(&robot, &m, &r);
    let model = model_torque(&robot, &m.q, &x, &m.qd, &v, &m.qd, &robot.theta_nominal);
    let want = Vector::<4>::from_fn(|i, _| model[i] - k1 * s[i] - k2 * sig(s[i], rho));
    assert_torque(&tau, &want);

    // Per-joint gains go to their own joints.
    let cfg = ControllerConfig::Tsm(TsmGains {
        beta: per_joint([0.002, 0.004, 0.006, 0.008]),
        gamma: 1.5,
        rho: 0.5,
        k1: per_joint([500.0, 1000.0, 1500.0, 2000.0]),
        k2: per_joint([10.0, 20.0, 30.0, 40.0]),
        theta: None,
    });
    let (c, tau) = step(&robot, &cfg, &m, &r);
    let b = [0.002, 0.004, 0.006, 0.008];
    let k1 = [500.0, 1000.0, 1500.0, 2000.0];
    let k2 = [10.0, 20.0, 30.0, 40.0];
    let s = Vector::<4>::from_fn(|i, _| e[i] + b[i] * sig(ed[i], 1.5));
    let v = Vector::<4>::from_fn(|i, _| r.qdd[i] - sig(ed[i], 0.5) / (b[i] * 1.5));
    let model = model_torque(&robot, &m.q, &x, &m.qd, &v, &m.qd, &robot.theta_nominal);
    let want = Vector::<4>::from_fn(|i, _| model[i] - k1[i] * s[i] - k2[i] * sig(s[i], 0.5));
    assert_torque(&tau, &want);
    assert_torque(&c.sliding_variable().unwrap(), &s);
}

/// Expected adaptive-TSM quantities at the check state with Table II gains.
struct AtsmExpect {
    yd: pkm_model::Regressor<4>,
    s: Vector<4>,
    sig_s: Vector<4>,
}

fn atsm_expect(robot: &Robot<4>, m: &JointState<4>, r: &Reference<4>) -> AtsmExpect {
    let (e, ed) = (m.q - r.q, m.qd - r.qd);
    let s = Vector::<4>::from_fn(|i, _| e[i] + 0.004 * sig(ed[i], 1.25));
    AtsmExpect {
        // Y(q_d, q̇_d, q̈_d): the model on the desired trajectory, at the desired pose.
        yd: regressor_by_columns(robot, &r.q, &r.x, &r.qd, &r.qdd, &r.qd),
        s,
        sig_s: sigv(&s, 0.75),
    }
}

#[test]
fn adaptive_tsm_output_and_one_step_adaptation_with_table_ii_gains() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let (k1, k2, k3, k4) = (1000.0, 35.0, 20.0, 1.0);
    let xi = Theta::new(1.5, 0.0, 0.015, 0.0);
    let x = atsm_expect(&robot, &m, &r);
    let nom = robot.theta_nominal;
    let theta0 = Theta::new(0.0, nom[1], 0.0, nom[3]);

    let mut c = build(&ControllerConfig::default_for("adaptive-tsm").unwrap(), &robot, TS).unwrap();
    assert_eq!(
        c.estimates().unwrap(),
        theta0,
        "Θ̂(0): m_p = I_a = 0, the others nominal"
    );
    let mut tau = Vector::<4>::zeros();
    c.step(0.0, &m, &r, &mut tau).unwrap();
    let want = x.yd * theta0 - x.s * k1 - x.sig_s * k2;
    assert_torque(&tau, &want);
    assert_torque(&c.sliding_variable().unwrap(), &x.s);

    // Θ̂_1 = Θ̂_0 − T_s Ξ Y_dᵀ (K3 s + K4 sig(s)^ρ) on m_p and I_a only.
    let w = x.s * k3 + x.sig_s * k4;
    let theta1_want = theta0 - (x.yd.transpose() * w).component_mul(&xi) * TS;
    let theta1 = c.estimates().unwrap();
    assert_relative_eq!(theta1[0], theta1_want[0], max_relative = 1e-9);
    assert_relative_eq!(theta1[2], theta1_want[2], max_relative = 1e-9);
    assert!(theta1[0] != 0.0 && theta1[2] != 0.0);
    assert_eq!(theta1[1], nom[1], "I_p is not adapted");
    assert_eq!(theta1[3], nom[3], "m_a r_Ga is not adapted");

    // The second output uses Θ̂_1.
    let mut tau1 = Vector::<4>::zeros();
    c.step(TS, &m, &r, &mut tau1).unwrap();
    assert_torque(&tau1, &(x.yd * theta1 - x.s * k1 - x.sig_s * k2));
}

#[test]
fn adaptive_tsm_with_precomputed_regressor_matches_the_computed_one() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let cfg = ControllerConfig::default_for("adaptive-tsm").unwrap();
    let mut a = build(&cfg, &robot, TS).unwrap();
    let mut b = build(&cfg, &robot, TS).unwrap();
    let kin = robot.kinematics(&r.q, &r.x);
    let pre = Reference {
        yd: Some(robot.regressor(&kin, &r.qd, &r.qdd)),
        ..r
    };
    let (mut ta, mut tb) = (Vector::<4>::zeros(), Vector::<4>::zeros());
    for k in 0..5 {
        a.step(k as f64 * TS, &m, &r, &mut ta).unwrap();
        b.step(k as f64 * TS, &m, &pre, &mut tb).unwrap();
        assert_torque(&ta, &tb);
    }
    // A precomputed Y_d is used as given (here: a deliberately different one).
    let mut c = build(&cfg, &robot, TS).unwrap();
    let other = Reference {
        yd: Some(pkm_model::Regressor::<4>::zeros()),
        ..r
    };
    let mut tc = Vector::<4>::zeros();
    c.step(0.0, &m, &other, &mut tc).unwrap();
    let x = atsm_expect(&robot, &m, &r);
    assert_torque(&tc, &(-x.s * 1000.0 - x.sig_s * 35.0));
    assert_eq!(
        c.estimates().unwrap(),
        Theta::new(0.0, robot.theta_nominal[1], 0.0, robot.theta_nominal[3]),
        "Y_d = 0: no adaptation"
    );
}

#[test]
fn adaptive_tsm_custom_adapted_set_initial_values_and_projection() {
    let robot = veloce();
    let r = check_reference(&robot);
    let m = measured(&r);
    let nom = robot.theta_nominal;
    let g = AdaptiveTsmGains {
        xi: ParamMap {
            m_p: Some(1.5),
            i_p: Some(1e-3),
            ..Default::default()
        },
        initial: ParamMap {
            m_p: Some(1.0),
            i_p: Some(1e-4),
            ..Default::default()
        },
        // A tight box on m_p: the update is clamped to it.
        bounds: ParamMap {
            m_p: Some([1.0, 1.0 + 1e-9]),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut c = build(&ControllerConfig::AdaptiveTsm(g), &robot, TS).unwrap();
    assert_eq!(c.estimates().unwrap(), Theta::new(1.0, 1e-4, nom[2], nom[3]));
    let mut tau = Vector::<4>::zeros();
    c.step(0.0, &m, &r, &mut tau).unwrap();
    let x = atsm_expect(&robot, &m, &r);
    let theta0 = Theta::new(1.0, 1e-4, nom[2], nom[3]);
    assert_torque(&tau, &(x.yd * theta0 - x.s * 1000.0 - x.sig_s * 35.0));
    let w = x.s * 20.0 + x.sig_s;
    let raw = theta0 - (x.yd.transpose() * w).component_mul(&Theta::new(1.5, 1e-3, 0.0, 0.0)) * TS;
    let t1 = c.estimates().unwrap();
    assert_eq!(t1[0], raw[0].clamp(1.0, 1.0 + 1e-9));
    assert!(
        raw[0] < 1.0 || raw[0] > 1.0 + 1e-9,
        "the test must exercise the projection (raw {})",
        raw[0]
    );
    assert_relative_eq!(t1[1], raw[1], max_relative = 1e-9);
    assert_eq!(t1[2], nom[2]);
    assert_eq!(t1[3], nom[3]);
}
