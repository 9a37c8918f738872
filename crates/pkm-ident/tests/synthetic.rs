//! Identification on synthetic data whose answer is known: torques computed from the nominal
//! model `Y Θ` (plus friction) along smooth trajectories.

use pkm_ident::{identify, parse_log, preprocess, FrictionModel, IdentError, Preprocessing, Settings, Signals};
use pkm_model::{Robot, RobotDescription, Theta, Vector};
use pkm_traj::trajectory::Fourier;
use pkm_traj::{Trajectory, T2};

/// Exact signals along `traj` at `rate` Hz for `secs` s, torques from Θ and friction.
fn exact<const N: usize>(
    robot: &Robot<N>,
    traj: &dyn Trajectory<N>,
    rate: f64,
    secs: f64,
    theta: &Theta,
    fv: f64,
    fc: f64,
) -> Signals<N> {
    let n = (secs * rate) as usize;
    let mut s = Signals {
        origin: "exact".into(),
        t: Vec::new(),
        q: Vec::new(),
        qd: Vec::new(),
        qdd: Vec::new(),
        tau: Vec::new(),
        coulomb: Vec::new(),
        lines: Vec::new(),
        log_rate_hz: rate,
        decimation: 1,
    };
    for k in 0..n {
        let t = k as f64 / rate;
        let (x, xd, xdd) = traj.sample(t);
        let (kin, qd, qdd) = robot.inverse_models(&x, &xd, &xdd).unwrap();
        let tau = robot.regressor(&kin, &qd, &qdd) * theta + qd * fv + qd.map(|v| fc * (v / 1e-3).tanh());
        s.t.push(t);
        s.q.push(kin.q);
        s.qd.push(qd);
        s.qdd.push(qdd);
        s.tau.push(tau);
        s.coulomb.push(qd.map(|v| (v / 1e-3).tanh()));
        s.lines.push(k + 2);
    }
    s
}

fn rich() -> Fourier<4> {
    Fourier::new(
        Vector::<4>::new(0.0, 0.0, -0.55, 0.0),
        4.0,
        1.0,
        vec![
            Vector::<4>::new(0.08, 0.05, 0.02, 0.6),
            Vector::<4>::new(0.02, 0.04, 0.01, 0.3),
            Vector::<4>::new(0.01, 0.01, 0.005, 0.2),
        ],
        vec![Vector::<4>::new(0.0, 0.02, 0.0, 0.1)],
    )
    .unwrap()
}

fn veloce() -> Robot<4> {
    Robot::<4>::new(RobotDescription::veloce()).unwrap()
}

#[test]
fn noiseless_torques_give_back_theta_and_friction_exactly() {
    let robot = veloce();
    let truth = Theta::new(1.7, 3.1e-4, 0.0155, 0.071);
    let sig = exact(&robot, &rich(), 200.0, 8.0, &truth, 0.04, 0.12);
    let id = identify(&robot, &sig, &Settings::default()).unwrap();
    for j in 0..4 {
        assert!(
            (id.theta[j] - truth[j]).abs() < 1e-8 * truth[j],
            "Θ[{j}] = {} vs {}",
            id.theta[j],
            truth[j]
        );
    }
    for i in 0..4 {
        assert!((id.viscous.as_ref().unwrap()[i] - 0.04).abs() < 1e-8);
        assert!((id.coulomb.as_ref().unwrap()[i] - 0.12).abs() < 1e-8);
    }
    assert!(id.unidentifiable.is_empty());
    assert!(
        id.condition_number.is_finite() && id.condition_number < 1e3,
        "{}",
        id.condition_number
    );
    let v = id.validation.as_ref().unwrap();
    assert!(v.rmse_all < 1e-9, "held-out RMSE {}", v.rmse_all);
    // the nominal model does worse on the same held-out samples
    assert!(id.validation_nominal.as_ref().unwrap().rmse_all > 1e-2);
    // unweighted gives the same answer on exact data
    let id2 = identify(
        &robot,
        &sig,
        &Settings {
            weighted: false,
            ..Settings::default()
        },
    )
    .unwrap();
    assert!((id2.theta_vector() - truth).norm() < 1e-8);
}

#[test]
fn the_whole_pipeline_from_a_csv_text_recovers_theta_to_the_filters_accuracy() {
    let robot = veloce();
    let truth = Theta::new(1.4, 2.4e-4, 0.0141, 0.066);
    let sig = exact(&robot, &rich(), 1000.0, 12.0, &truth, 0.05, 0.0);
    let mut csv = String::from("# synthetic\nt,q1,q2,q3,q4,tau1,tau2,tau3,tau4,other\n");
    for k in 0..sig.len() {
        let (q, tau) = (sig.q[k], sig.tau[k]);
        csv += &format!(
            "{},{},{},{},{},{},{},{},{},x\n",
            sig.t[k], q[0], q[1], q[2], q[3], tau[0], tau[1], tau[2], tau[3]
        );
    }
    let log = parse_log::<4>(&csv, "synthetic.csv").unwrap();
    let pre = preprocess(&log, &Preprocessing::default()).unwrap();
    assert_eq!(pre.decimation, 20);
    let id = identify(
        &robot,
        &pre,
        &Settings {
            friction: FrictionModel::Viscous,
            ..Settings::default()
        },
    )
    .unwrap();
    for j in 0..4 {
        let rel = (id.theta[j] - truth[j]).abs() / truth[j];
        assert!(rel < 2e-4, "Θ[{j}] = {} vs {} ({rel:e})", id.theta[j], truth[j]);
    }
    for f in id.viscous.as_ref().unwrap() {
        assert!((f - 0.05).abs() < 1e-4, "{f}");
    }
    assert!(id.validation.as_ref().unwrap().relative_percent < 0.05);
}

#[test]
fn a_trajectory_without_rotation_names_the_tool_inertia_unidentifiable_and_keeps_it_nominal() {
    let robot = veloce();
    let flat = T2 {
        alpha_amp: 0.0,
        ..T2::default()
    };
    let truth = Theta::new(1.5, 5e-4, 0.014, 0.07);
    let sig = exact(&robot, &flat, 200.0, 6.0, &truth, 0.0, 0.0);
    let id = identify(
        &robot,
        &sig,
        &Settings {
            friction: FrictionModel::None,
            ..Settings::default()
        },
    )
    .unwrap();
    assert_eq!(id.unidentifiable.len(), 1, "{:?}", id.unidentifiable);
    assert_eq!(id.unidentifiable[0].describe(), "I_p");
    let ip = id.estimate("I_p").unwrap();
    assert!(!ip.identifiable());
    assert_eq!(id.theta[1], robot.theta_nominal[1], "{:#?}", id.estimates);
    for j in [0, 2, 3] {
        assert!((id.theta[j] - truth[j]).abs() < 1e-8 * truth[j], "Θ[{j}]");
        assert!(id.estimates[j].identifiable());
    }
    assert!(id.condition_number > 1e6);
}

#[test]
fn a_robot_at_rest_is_refused_saying_why() {
    let robot = veloce();
    let x = Vector::<4>::new(0.05, -0.03, -0.56, 0.2);
    let still = pkm_traj::Waypoints::new(vec![0.0, 10.0], vec![x, x]).unwrap();
    let truth = Theta::new(1.5, 5e-4, 0.014, 0.07);
    let sig = exact(&robot, &still, 100.0, 2.0, &truth, 0.05, 0.1);
    let e = identify(&robot, &sig, &Settings::default()).unwrap_err();
    assert!(matches!(e, IdentError::NotExcited { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.starts_with("exact: the log does not excite the robot's dynamics, nothing can be identified from it: the joints move at 0.00e0 rad/s and accelerate at 0.00e0 rad/s²"),
        "{msg}"
    );
    assert!(msg.contains("carry 0.00e0 % of the measured torque"), "{msg}");
}

/// A log of the robot at rest with µrad noise on the encoders, as a CSV: the noise, filtered
/// and differentiated twice, is no excitation.
#[test]
fn a_robot_at_rest_with_encoder_noise_is_refused_too() {
    let robot = veloce();
    let (kin, _, _) = robot
        .inverse_models(&robot.home, &Vector::<4>::zeros(), &Vector::<4>::zeros())
        .unwrap();
    let tau = robot.regressor(&kin, &Vector::<4>::zeros(), &Vector::<4>::zeros()) * robot.theta_nominal;
    let mut s = 12345u64;
    let mut noise = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2e-6
    };
    let mut csv = String::from("t,q1,q2,q3,q4,tau1,tau2,tau3,tau4\n");
    for k in 0..12_000 {
        let q: Vec<String> = (0..4).map(|i| format!("{}", kin.q[i] + noise())).collect();
        let t: Vec<String> = (0..4).map(|i| format!("{}", tau[i])).collect();
        csv += &format!("{},{},{}\n", k as f64 * 1e-3, q.join(","), t.join(","));
    }
    let log = parse_log::<4>(&csv, "rest.csv").unwrap();
    let sig = preprocess(&log, &Preprocessing::default()).unwrap();
    let e = identify(&robot, &sig, &Settings::default()).unwrap_err().to_string();
    assert!(
        e.starts_with("rest.csv: the log does not excite the robot's dynamics"),
        "{e}"
    );
}

#[test]
fn a_torque_offset_is_detected_and_reported_and_identified_when_asked() {
    let robot = veloce();
    let truth = Theta::new(1.7, 3.1e-4, 0.0155, 0.071);
    let mut sig = exact(&robot, &rich(), 100.0, 8.0, &truth, 0.05, 0.1);
    // a constant 0.5 N·m bias on joint 2's torque
    for tau in sig.tau.iter_mut() {
        tau[1] += 0.5;
    }
    let id = identify(&robot, &sig, &Settings::default()).unwrap();
    assert_eq!(id.detected_offsets.len(), 1, "{:?}", id.detected_offsets);
    let d = &id.detected_offsets[0];
    assert_eq!(d.joint, 2);
    assert!((d.value - 0.5).abs() < 1e-6, "{d:?}");
    assert!(!id.usable);
    assert!(
        id.unusable_because[0].contains("torque offset on joint(s) 2"),
        "{:?}",
        id.unusable_because
    );
    let w = id.offset_warnings();
    assert!(
        w[0].starts_with("joint 2 has a constant torque offset of 0.500 ± "),
        "{w:?}"
    );
    // the fit with the offsets gives back the truth
    let with = id.theta_with_offsets.unwrap();
    for j in 0..4 {
        assert!(
            (with[j] - truth[j]).abs() < 1e-6 * truth[j],
            "Θ[{j}] {} vs {}",
            with[j],
            truth[j]
        );
    }
    // identified as unknowns: Θ, friction and the offset exact, nothing detected besides
    let id = identify(
        &robot,
        &sig,
        &Settings {
            offsets: true,
            ..Settings::default()
        },
    )
    .unwrap();
    assert!(id.detected_offsets.is_empty() && id.usable);
    let o = id.offsets.as_ref().unwrap();
    for (i, v) in o.iter().enumerate() {
        let want = if i == 1 { 0.5 } else { 0.0 };
        assert!((v - want).abs() < 1e-8, "offset {i}: {v}");
    }
    for j in 0..4 {
        assert!((id.theta[j] - truth[j]).abs() < 1e-8 * truth[j], "Θ[{j}]");
    }
    assert!(id.estimates.iter().all(|e| e.determined), "{:#?}", id.estimates);
    // without a bias, nothing is detected
    let clean = exact(&robot, &rich(), 100.0, 8.0, &truth, 0.05, 0.1);
    let id = identify(&robot, &clean, &Settings::default()).unwrap();
    assert!(id.detected_offsets.is_empty() && id.usable, "{:?}", id.detected_offsets);
}

#[test]
fn a_non_physical_estimate_is_not_determined_and_its_snippet_not_usable() {
    let robot = veloce();
    // torques of a "robot" with a negative tool inertia: the fit finds it exactly
    let truth = Theta::new(1.7, -3.1e-4, 0.0155, 0.071);
    let sig = exact(&robot, &rich(), 100.0, 6.0, &truth, 0.0, 0.0);
    let id = identify(
        &robot,
        &sig,
        &Settings {
            friction: FrictionModel::None,
            ..Settings::default()
        },
    )
    .unwrap();
    let ip = id.estimate("I_p").unwrap();
    assert!(ip.identifiable() && !ip.determined);
    assert_eq!(ip.why_not.as_deref(), Some("not physical"));
    assert!(!id.usable);
    assert!(
        id.unusable_because[0].starts_with("I_p = -0.0003100 kg·m² is not physical"),
        "{:?}",
        id.unusable_because
    );
    let ctx = pkm_ident::ReportContext {
        log: "exact".into(),
        robot: "veloce".into(),
        log_samples: sig.len(),
        log_rate_hz: 100.0,
        log_span: [0.0, 6.0],
        kept_samples: sig.len(),
        decimation: 1,
        preprocessing: Preprocessing::default(),
        settings: Settings::default(),
        torque_delay_note: String::new(),
        comparisons: Vec::new(),
    };
    let snippet = pkm_ident::report::snippet_toml(&id, &ctx);
    assert!(snippet.starts_with("# NOT USABLE"), "{snippet}");
    assert!(snippet.lines().all(|l| l.starts_with('#')), "{snippet}");
    // appended to a scenario it adds no controller
    let text = format!("{}\n{snippet}", pkm_sim::scenario::builtin_text("paper-s2").unwrap());
    let sc = pkm_sim::scenario::load_str(&text, "paper-s2 + identified.toml").unwrap();
    assert!(!sc.controllers.contains_key("TSM (identified)"));
    let md = pkm_ident::report::markdown(&id, &ctx, &[]);
    assert!(md.contains("**Θ is not usable by a model-based law**"), "{md}");
}

#[test]
fn an_estimate_with_a_large_standard_error_is_not_determined() {
    let robot = veloce();
    let truth = Theta::new(1.7, 3.1e-4, 0.0155, 0.071);
    let mut sig = exact(&robot, &rich(), 100.0, 4.0, &truth, 0.0, 0.0);
    // large torque noise: the tool inertia's small torques drown in it
    let mut s = 7u64;
    for tau in sig.tau.iter_mut() {
        for i in 0..4 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            tau[i] += ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 20.0;
        }
    }
    let settings = Settings {
        friction: FrictionModel::None,
        ..Settings::default()
    };
    let id = identify(&robot, &sig, &settings).unwrap();
    // the tool inertia carries too little of these torques to count as excited; the actuator
    // inertia is excited, but its estimate is all noise
    let ip = id.estimate("I_p").unwrap();
    assert!(!ip.excitation.is_excited() && !ip.determined, "{ip:?}");
    assert!(
        ip.why_not.as_ref().unwrap().starts_with("not excited: carries 0.0"),
        "{ip:?}"
    );
    let ia = id.estimate("I_a").unwrap();
    assert!(ia.identifiable() && ia.excitation.is_excited(), "{ia:?}");
    assert!(ia.relative_std_error_percent() > 50.0, "{ia:?}");
    assert!(!ia.determined);
    assert!(ia.why_not.as_ref().unwrap().starts_with("standard error "), "{ia:?}");
    // and whatever is said determined has a standard error within half its estimate
    for e in id.estimates.iter().filter(|e| e.determined) {
        assert!(e.relative_std_error_percent() <= 50.0, "{e:?}");
    }
    // with a tenth of the noise the masses are determined again
    let mut quiet = exact(&robot, &rich(), 100.0, 4.0, &truth, 0.0, 0.0);
    let mut s = 7u64;
    for tau in quiet.tau.iter_mut() {
        for i in 0..4 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            tau[i] += ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0;
        }
    }
    let id = identify(&robot, &quiet, &settings).unwrap();
    assert!(id.estimate("m_p").unwrap().determined, "{:#?}", id.estimates);
}

#[test]
fn a_three_leg_robot_has_no_tool_inertia_column() {
    let robot = Robot::<3>::new(RobotDescription::delta()).unwrap();
    let path = T2 {
        a: 0.03,
        b: 0.03,
        c: 0.02,
        z0: -0.25,
        omega: 2.0 * std::f64::consts::PI * 1.5,
        ..T2::default()
    };
    let truth = Theta::new(0.2, 0.0, 4e-4, 5e-3);
    let sig = exact(&robot, &path, 200.0, 6.0, &truth, 0.01, 0.0);
    let id = identify(
        &robot,
        &sig,
        &Settings {
            friction: FrictionModel::Viscous,
            ..Settings::default()
        },
    )
    .unwrap();
    assert!(id.estimate("I_p").is_none());
    assert_eq!(id.estimates.len(), 3 + 3);
    assert_eq!(id.theta[1], 0.0);
    for j in [0, 2, 3] {
        assert!(
            (id.theta[j] - truth[j]).abs() < 1e-8 * truth[j],
            "Θ[{j}] {} vs {}",
            id.theta[j],
            truth[j]
        );
    }
}

#[test]
fn settings_and_short_logs_are_errors_naming_the_setting() {
    let robot = veloce();
    let sig = exact(&robot, &rich(), 100.0, 1.0, &robot.theta_nominal, 0.0, 0.0);
    let err = |s: Settings| identify(&robot, &sig, &s).unwrap_err().to_string();
    assert_eq!(
        err(Settings {
            holdout: 1.5,
            ..Settings::default()
        }),
        "invalid value for `holdout`: 1.5 (allowed: a fraction from 0 to 0.9)"
    );
    assert!(err(Settings {
        rank_tol: 0.0,
        ..Settings::default()
    })
    .contains("`rank_tol`"));

    let short = Signals {
        t: sig.t[..3].to_vec(),
        q: sig.q[..3].to_vec(),
        qd: sig.qd[..3].to_vec(),
        qdd: sig.qdd[..3].to_vec(),
        tau: sig.tau[..3].to_vec(),
        coulomb: sig.coulomb[..3].to_vec(),
        lines: sig.lines[..3].to_vec(),
        ..sig.clone()
    };
    let e = identify(&robot, &short, &Settings::default()).unwrap_err().to_string();
    assert!(e.starts_with("too few samples: 3 kept samples for 12 unknowns"), "{e}");
}

#[test]
fn a_forward_model_failure_names_the_line_and_time_of_the_sample() {
    let robot = veloce();
    let mut sig = exact(&robot, &rich(), 100.0, 2.0, &robot.theta_nominal, 0.0, 0.0);
    sig.q[57][2] = f64::NAN;
    let e = identify(&robot, &sig, &Settings::default()).unwrap_err().to_string();
    assert!(
        e.starts_with("exact:59: t = 0.57 s: the forward model of the filtered joint positions failed"),
        "{e}"
    );
}
