//! The `excitation` scenario: its trajectory makes every unknown identifiable, and its
//! Fourier-series keys are checked like every scenario key.

use nalgebra::DMatrix;
use pkm_ident::identify::regressor_matrix;
use pkm_ident::lsq::scaled_condition_number;
use pkm_ident::{FrictionModel, Signals};
use pkm_model::{Robot, RobotDescription};
use pkm_sim::run::{Prepared, SimError};
use pkm_sim::scenario::{self, load_str, Scenario};

fn veloce() -> Robot<4> {
    Robot::<4>::new(RobotDescription::veloce()).unwrap()
}

/// The exact reference motion of a scenario at 100 Hz over `[t0, t1]`, as signals.
fn reference(sc: &Scenario, t0: f64, t1: f64) -> Signals<4> {
    let prep = Prepared::new(veloce(), sc, None).unwrap();
    let mut s = Signals {
        origin: sc.name.clone(),
        t: vec![],
        q: vec![],
        qd: vec![],
        qdd: vec![],
        tau: vec![],
        coulomb: vec![],
        lines: vec![],
        log_rate_hz: 100.0,
        decimation: 1,
    };
    let every = (sc.control_rate / 100.0) as usize;
    for k in ((t0 * sc.control_rate) as usize..(t1 * sc.control_rate) as usize).step_by(every) {
        let r = prep.table.sample(k);
        s.t.push(k as f64 / sc.control_rate);
        s.q.push(r.q);
        s.qd.push(r.qd);
        s.qdd.push(r.qdd);
        s.tau.push(r.qd);
        s.coulomb.push(r.qd.map(|v| (v / 1e-3).tanh()));
        s.lines.push(k);
    }
    s
}

#[test]
fn the_excitation_trajectory_keeps_theta_and_friction_well_conditioned() {
    let (sc, _) = scenario::load("excitation").unwrap();
    let friction = FrictionModel::ViscousCoulomb;
    let (a, _) = regressor_matrix(&veloce(), &reference(&sc, 1.0, 3.0), friction).unwrap();
    let cond = scaled_condition_number(&a);
    assert!(cond < 6.0, "condition number {cond} over one period");
    // the same path without its rotation cannot see the tool inertia
    let mut flat = sc.clone();
    if let scenario::TrajectoryConfig::Fourier { sin, cos, .. } = &mut flat.trajectory {
        for v in sin.iter_mut().chain(cos.iter_mut()) {
            v[3] = 0.0;
        }
    }
    let (a, _) = regressor_matrix(&veloce(), &reference(&flat, 1.0, 3.0), friction).unwrap();
    assert_eq!(scaled_condition_number(&a), f64::INFINITY);
}

#[test]
fn fourier_keys_are_checked_with_their_line_and_length() {
    let text = scenario::builtin_text("excitation").unwrap();
    let e = load_str(&text.replace("period = 2.0", "period = 0.0"), "exc.toml").unwrap_err();
    let line = text.lines().position(|l| l.starts_with("period =")).unwrap() + 1;
    assert_eq!(
        e.to_string(),
        format!("exc.toml:{line}: invalid value for `trajectory.period`: 0 (allowed: a finite value > 0)")
    );
    let sc = load_str(&text.replace("[0.0, 0.03, 0.0, 0.0],", "[0.0, 0.03, 0.0],"), "exc.toml").unwrap();
    match Prepared::new(veloce(), &sc, None) {
        Err(e @ SimError::PoseLength { got: 3, need: 4, .. }) => {
            assert_eq!(
                e.to_string(),
                "trajectory: trajectory.sin[1] (harmonic 2) has 3 values, the robot needs 4"
            )
        }
        other => panic!("{:?}", other.err()),
    }
}

/// Standard errors per unit of torque noise, relative to the nominal values (%): the
/// `√((AᵀA)⁻¹_jj) / |Θ_j|` of Θ's four entries, friction identified alongside.
fn relative_errors_per_noise(a: &DMatrix<f64>) -> [f64; 4] {
    let svd = a.clone().svd(false, true);
    let v = svd.v_t.unwrap().transpose();
    let inv = &v * DMatrix::from_diagonal(&svd.singular_values.map(|s| 1.0 / (s * s))) * v.transpose();
    let theta = veloce().theta_nominal;
    [0, 1, 2, 3].map(|j| 100.0 * inv[(j, j)].sqrt() / theta[j])
}

#[test]
fn per_unit_of_noise_the_excitation_determines_theta_better_than_the_paper_path() {
    let (exc, _) = scenario::load("excitation").unwrap();
    let (mut t2, _) = scenario::load("paper-s2").unwrap();
    t2.duration = 10.0;
    let friction = FrictionModel::ViscousCoulomb;
    // 8 s of each, after its start-up
    let (ae, _) = regressor_matrix(&veloce(), &reference(&exc, 1.0, 9.0), friction).unwrap();
    let (at, _) = regressor_matrix(&veloce(), &reference(&t2, 2.0, 10.0), friction).unwrap();
    let (e, t) = (relative_errors_per_noise(&ae), relative_errors_per_noise(&at));
    eprintln!(
        "excitation {e:.2?} T2 {t:.2?}; condition numbers {:.2} {:.2}",
        scaled_condition_number(&ae),
        scaled_condition_number(&at)
    );
    // m_p, I_p, m_a r_Ga: at most 60 % of T2's standard error; I_a: no worse
    for j in [0, 1, 3] {
        assert!(e[j] < 0.6 * t[j], "Θ[{j}]: {} vs T2 {}", e[j], t[j]);
    }
    assert!(e[2] < 1.1 * t[2], "I_a: {} vs T2 {}", e[2], t[2]);
}
