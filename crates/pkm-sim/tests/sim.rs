//! Simulator tests: trajectories, sensors and actuators, determinism, short closed-loop runs
//! of every controller, scenario files.

use pkm_model::{Plant, PlantConfig, Robot, RobotDescription, Vector};
use pkm_sim::reference::{ReferenceError, ReferenceTable, TrajectoryChecks};
use pkm_sim::robot::{
    quantize, ActuatorConfig, DisturbanceConfig, IntegratorConfig, SensorConfig, SimRobot, VelocityEstimator,
};
use pkm_sim::run::{Prepared, RunStatus};
use pkm_sim::scenario::{self, load_str, Scenario, ScenarioError};
use pkm_sim::trajectory::{parse_csv, PickAndPlace, Spline, Trajectory, Waypoints, T2};

fn veloce() -> Robot<4> {
    Robot::new(RobotDescription::veloce()).unwrap()
}

/// Central differences of X and Ẋ against the analytic Ẋ and Ẍ.
fn check_derivatives(traj: &dyn Trajectory<4>, times: &[f64], tol_v: f64, tol_a: f64) {
    let h = 1e-6;
    for &t in times {
        let (_, xd, xdd) = traj.sample(t);
        let (xp, xdp, _) = traj.sample(t + h);
        let (xm, xdm, _) = traj.sample(t - h);
        let fd_v = (xp - xm) / (2.0 * h);
        let fd_a = (xdp - xdm) / (2.0 * h);
        assert!((fd_v - xd).amax() < tol_v, "Ẋ at t={t}: analytic {xd:?} vs FD {fd_v:?}");
        assert!(
            (fd_a - xdd).amax() < tol_a,
            "Ẍ at t={t}: analytic {xdd:?} vs FD {fd_a:?}"
        );
    }
}

#[test]
fn t2_derivatives_match_finite_differences_and_start_at_rest() {
    let t2 = T2::default();
    let times: Vec<f64> = (1..60).map(|k| k as f64 * 0.0731).collect();
    check_derivatives(&t2, &times, 1e-7, 1e-5);
    let (x, xd, xdd) = <T2 as Trajectory<4>>::sample(&t2, 0.0);
    assert!((x - Vector::<4>::new(0.1, 0.0, -0.55, 0.0)).norm() < 1e-15);
    assert_eq!(xd.norm(), 0.0);
    assert_eq!(xdd.norm(), 0.0);
    // periodic after the ramp with the path's period
    let (a, _, _) = <T2 as Trajectory<4>>::sample(&t2, 2.3);
    let (b, _, _) = <T2 as Trajectory<4>>::sample(&t2, 3.3);
    assert!((a - b).norm() < 1e-12);
    assert_eq!(<T2 as Trajectory<4>>::periodicity(&t2), Some((2.0, 1.0)));
}

#[test]
fn pick_and_place_derivatives_waypoints_and_payload_schedule() {
    let p = PickAndPlace::default();
    let times: Vec<f64> = (1..40).map(|k| k as f64 * 0.0277).collect();
    check_derivatives(&p, &times, 1e-7, 1e-4);
    let (pick, v0, _) = <PickAndPlace as Trajectory<4>>::sample(&p, 0.1);
    assert!((pick - Vector::<4>::new(0.0, -0.1525, -0.5625, -std::f64::consts::FRAC_PI_4)).norm() < 1e-12);
    assert_eq!(v0.norm(), 0.0);
    let (place, _, _) = <PickAndPlace as Trajectory<4>>::sample(&p, 0.2 + 0.3 + 0.05);
    assert!((place - Vector::<4>::new(0.0, 0.1525, -0.5625, std::f64::consts::FRAC_PI_4)).norm() < 1e-12);
    // mid-travel: at the top (z centre + height/2) and half-way along y
    let (mid, vmid, _) = <PickAndPlace as Trajectory<4>>::sample(&p, 0.2 + 0.15);
    assert!((mid[1]).abs() < 1e-12 && (mid[2] - (-0.5375)).abs() < 1e-12);
    // peak speed of the quintic travel: 1.875 · 0.305 / 0.3 ≈ 1.906 m/s
    assert!((vmid[1] - 1.875 * 0.305 / 0.3).abs() < 1e-9);
    assert_eq!(<PickAndPlace as Trajectory<4>>::carrying(&p, 0.1), Some(false));
    assert_eq!(<PickAndPlace as Trajectory<4>>::carrying(&p, 0.3), Some(true));
    assert_eq!(<PickAndPlace as Trajectory<4>>::carrying(&p, 0.6), Some(false));
    assert_eq!(<PickAndPlace as Trajectory<4>>::carrying(&p, 0.8), Some(false));
}

#[test]
fn waypoints_and_spline_derivatives() {
    let home = Vector::<4>::new(0.0, 0.0, -0.55, 0.0);
    let w = Waypoints::new(
        vec![0.0, 0.5, 1.2],
        vec![home, home + Vector::<4>::new(0.05, 0.02, -0.01, 0.3), home],
    )
    .unwrap();
    check_derivatives(&w, &[0.1, 0.3, 0.49, 0.7, 1.0], 1e-7, 1e-4);
    let (x, _, _) = w.sample(0.5);
    assert!((x - (home + Vector::<4>::new(0.05, 0.02, -0.01, 0.3))).norm() < 1e-12);
    let csv = "t,x,y,z,alpha\n0,0,0,-0.55,0\n0.5,0.02,0.01,-0.55,0.1\n1.0,0.03,-0.01,-0.54,0.2\n1.5,0,0,-0.55,0\n";
    let s: Spline<4> = parse_csv(csv, "test.csv").unwrap();
    check_derivatives(&s, &[0.1, 0.4, 0.7, 1.2], 1e-6, 1e-4);
    let (x, v, _) = s.sample(1.0);
    assert!((x - Vector::<4>::new(0.03, -0.01, -0.54, 0.2)).norm() < 1e-12);
    let (_, v0, _) = s.sample(0.0);
    assert!(v0.norm() < 1e-12 && v.norm() > 0.0);
    let bad = parse_csv::<4>("0,0,0,-0.55\n", "bad.csv").unwrap_err();
    assert!(bad.to_string().contains("bad.csv:1") && bad.to_string().contains("expected 5 columns"));
    assert!(Waypoints::<4>::new(vec![0.0, 0.0], vec![home, home]).is_err());
}

#[test]
fn trajectory_leaving_the_workspace_is_rejected_at_the_right_time() {
    let r = veloce();
    let home = Vector::<4>::new(0.0, 0.0, -0.55, 0.0);
    // x goes from 0 to 0.2 m over 1 s (quintic); the box ends at x = 0.1525
    let w = Waypoints::new(vec![0.0, 1.0], vec![home, home + Vector::<4>::new(0.2, 0.0, 0.0, 0.0)]).unwrap();
    let ts = 1e-3;
    let err = ReferenceTable::build(&r, &w, ts, 1000, &TrajectoryChecks::default()).unwrap_err();
    // independent: first sample k with 0.2 S(k ts) > 0.1525, S(τ) = 10τ³ − 15τ⁴ + 6τ⁵
    let s = |t: f64| 10.0 * t.powi(3) - 15.0 * t.powi(4) + 6.0 * t.powi(5);
    let k_first = (0..1000).find(|k| 0.2 * s(*k as f64 * ts) > 0.1525 + 1e-9).unwrap();
    match err {
        ReferenceError::OutsideWorkspace { t, coord, .. } => {
            assert_eq!(coord, 0);
            assert!(
                (t - k_first as f64 * ts).abs() < 1e-12,
                "t = {t}, expected {}",
                k_first as f64 * ts
            );
        }
        other => panic!("unexpected {other}"),
    }
    // with the box check off, the same path is unreachable further out
    let far = Waypoints::new(
        vec![0.0, 20.0],
        vec![home, home + Vector::<4>::new(0.0, 0.0, -0.5, 0.0)],
    )
    .unwrap();
    let checks = TrajectoryChecks {
        workspace: false,
        ..TrajectoryChecks::default()
    };
    let err = ReferenceTable::build(&r, &far, 1e-2, 2000, &checks).unwrap_err();
    assert!(
        matches!(
            err,
            ReferenceError::Singular { kind: "serial", .. } | ReferenceError::Unreachable { .. }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("t = "));
}

#[test]
fn reference_table_is_periodic_and_matches_direct_evaluation() {
    let r = veloce();
    let t2 = T2::default();
    let ts = 1e-3;
    let table = ReferenceTable::build(&r, &t2, ts, 10_000, &TrajectoryChecks::default()).unwrap();
    assert!(table.is_periodic());
    assert_eq!(table.stored(), 3000);
    for k in [0usize, 1500, 2999, 3000, 7777, 9999] {
        let (x, xd, xdd) = <T2 as Trajectory<4>>::sample(&t2, k as f64 * ts);
        let (_, qd, qdd) = r.inverse_models(&x, &xd, &xdd).unwrap();
        let s = table.sample(k);
        assert!((s.x - x).norm() < 1e-9, "k={k}");
        assert!((s.qd - qd).norm() < 1e-7 && (s.qdd - qdd).norm() < 1e-5, "k={k}");
    }
}

#[test]
fn encoder_quantization_and_velocity_filter() {
    let step = 2.0 * std::f64::consts::PI / 1_280_000.0;
    assert_eq!(quantize(0.4 * step, step), 0.0);
    assert_eq!(quantize(0.6 * step, step), step);
    assert_eq!(quantize(-1.6 * step, step), -2.0 * step);
    // filter: a constant-velocity ramp from rest; the estimate follows 1 − (1 − g)^k
    let ts = 1e-4;
    let fc = 1000.0;
    let mut f = VelocityEstimator::<4>::new(Vector::<4>::zeros(), ts, fc);
    let g = 1.0 - (-2.0 * std::f64::consts::PI * fc * ts).exp();
    assert!((f.gain() - g).abs() < 1e-15);
    let v = 2.0;
    for k in 1..=20 {
        let est = f.update(&Vector::<4>::repeat(v * ts * k as f64));
        let expect = v * (1.0 - (1.0 - g).powi(k));
        assert!((est[0] - expect).abs() < 1e-9, "k={k}: {} vs {expect}", est[0]);
    }
    // time constant: after 1/(2π fc) the step response reaches 1 − 1/e
    let mut f = VelocityEstimator::<4>::new(Vector::<4>::zeros(), 1e-6, fc);
    let n = (1.0 / (2.0 * std::f64::consts::PI * fc) / 1e-6).round() as i32;
    let mut est = Vector::<4>::zeros();
    for k in 1..=n {
        est = f.update(&Vector::<4>::repeat(v * 1e-6 * k as f64));
    }
    assert!((est[0] / v - (1.0 - (-1.0f64).exp())).abs() < 2e-3);
}

fn sim_robot(delay: usize, noise: f64) -> SimRobot<4> {
    let r = veloce();
    let home = r.home;
    let q0 = r.ik(&home).unwrap();
    let plant = Plant::new(&r, &PlantConfig::ideal()).unwrap();
    SimRobot::new(
        plant,
        None,
        q0,
        home,
        1e-4,
        SensorConfig {
            noise_std: noise,
            ..SensorConfig::default()
        },
        ActuatorConfig {
            delay_samples: delay,
            ..ActuatorConfig::default()
        },
        IntegratorConfig::default(),
        &DisturbanceConfig::default(),
        7,
    )
    .unwrap()
}

/// A library user building the simulated robot by hand gets the scenario's errors, by key,
/// instead of a division by zero or a NaN later.
#[test]
fn the_simulated_robot_refuses_settings_out_of_range_by_key() {
    let r = veloce();
    let home = r.home;
    let q0 = r.ik(&home).unwrap();
    let plant = Plant::new(&r, &PlantConfig::ideal()).unwrap();
    let build = |ts: f64, sensors: SensorConfig, actuators: ActuatorConfig, substeps: usize, d: DisturbanceConfig| {
        SimRobot::new(
            plant.clone(),
            None,
            q0,
            home,
            ts,
            sensors,
            actuators,
            IntegratorConfig { substeps },
            &d,
            1,
        )
        .err()
        .map(|e| e.to_string())
    };
    let s0 = SensorConfig::default();
    let a0 = ActuatorConfig::default();
    let d0 = DisturbanceConfig::default();
    assert_eq!(build(1e-4, s0, a0, 1, d0.clone()), None);
    for (got, key) in [
        (
            build(
                1e-4,
                SensorConfig {
                    counts_per_rev: 0.0,
                    ..s0
                },
                a0,
                1,
                d0.clone(),
            ),
            "sensors.counts_per_rev",
        ),
        (
            build(
                1e-4,
                SensorConfig {
                    noise_std: f64::NAN,
                    ..s0
                },
                a0,
                1,
                d0.clone(),
            ),
            "sensors.noise_std",
        ),
        (
            build(
                1e-4,
                s0,
                ActuatorConfig {
                    torque_limit: -1.0,
                    ..a0
                },
                1,
                d0.clone(),
            ),
            "actuators.torque_limit",
        ),
        (
            build(
                1e-4,
                s0,
                ActuatorConfig {
                    delay_samples: 99,
                    ..a0
                },
                1,
                d0.clone(),
            ),
            "actuators.delay_samples",
        ),
        (build(1e-4, s0, a0, 0, d0.clone()), "integrator.substeps"),
        (build(0.0, s0, a0, 1, d0.clone()), "ts"),
        (
            build(
                1e-4,
                s0,
                a0,
                1,
                DisturbanceConfig {
                    constant: vec![1.0, 2.0],
                    ..d0.clone()
                },
            ),
            "plant.disturbance.constant",
        ),
        (
            build(
                1e-4,
                s0,
                a0,
                1,
                DisturbanceConfig {
                    frequency_hz: f64::INFINITY,
                    ..d0.clone()
                },
            ),
            "plant.disturbance.frequency_hz",
        ),
    ] {
        let msg = got.unwrap_or_else(|| panic!("{key}: accepted"));
        assert!(msg.starts_with(&format!("invalid value for `{key}")), "{msg}");
        assert!(msg.contains("allowed: "), "{msg}");
    }
}

#[test]
fn computation_delay_is_exactly_one_sample_and_saturation_holds() {
    let mut s = sim_robot(1, 0.0);
    let c0 = Vector::<4>::new(1.0, 2.0, 3.0, 4.0);
    let c1 = Vector::<4>::new(-1.0, 0.5, 200.0, -300.0);
    let applied0 = s.command(&c0);
    assert_eq!(applied0, c0);
    assert_eq!(
        s.held_torque(),
        Vector::<4>::zeros(),
        "sample 0 holds the previous (zero) command"
    );
    s.command(&c1);
    assert_eq!(
        s.held_torque(),
        c0,
        "the command of sample 0 is applied during sample 1"
    );
    s.command(&Vector::<4>::zeros());
    assert_eq!(
        s.held_torque(),
        Vector::<4>::new(-1.0, 0.5, 127.0, -127.0),
        "saturated at ±127 N·m"
    );
    let mut s = sim_robot(0, 0.0);
    s.command(&c0);
    assert_eq!(s.held_torque(), c0, "no delay when delay_samples = 0");
}

#[test]
fn measured_positions_are_quantized_and_noise_is_seeded() {
    let step = 2.0 * std::f64::consts::PI / 1_280_000.0;
    let mut s = sim_robot(1, 0.0);
    let m = s.measure();
    for i in 0..4 {
        let c = m.q[i] / step;
        assert!((c - c.round()).abs() < 1e-6);
        assert!((m.q[i] - s.q[i]).abs() <= 0.5 * step + 1e-15);
    }
    let mut a = sim_robot(1, 1e-5);
    let mut b = sim_robot(1, 1e-5);
    for _ in 0..10 {
        assert_eq!(a.measure().q, b.measure().q);
    }
}

fn short(name: &str, duration: f64) -> (Scenario, Prepared<4>) {
    let (mut sc, base) = scenario::load(name).unwrap();
    sc.duration = duration;
    sc.outputs.csv = false;
    let p = Prepared::new(veloce(), &sc, base.as_deref()).unwrap();
    (sc, p)
}

#[test]
fn every_controller_completes_a_short_paper_s1_run_with_bounded_errors() {
    let (sc, p) = short("paper-s1", 1.5);
    let mut laws = std::collections::BTreeSet::new();
    for (label, c) in &sc.controllers {
        let r = p.run(label, c, None, &|_| {}).unwrap();
        assert_eq!(r.status, RunStatus::Completed, "{label}: {}", r.status.describe());
        let m = r.metrics.as_ref().unwrap();
        assert!(m.max_q_deg < 0.5, "{label}: max joint error {} deg", m.max_q_deg);
        assert!(m.rmse_c_mm < 1.0, "{label}: RMSE_c {} mm", m.rmse_c_mm);
        laws.insert(r.law.clone());
    }
    for law in [
        "tsm",
        "adaptive-tsm",
        "pd",
        "pid",
        "computed-torque",
        "augmented-pd",
        "slotine-li",
    ] {
        assert!(laws.contains(law), "paper-s1 runs {law}");
    }
    // the remaining law, standard TSM, on the same scenario
    let c = pkm_control::ControllerConfig::default_for("standard-tsm").unwrap();
    let r = p.run("standard TSM", &c, None, &|_| {}).unwrap();
    assert_eq!(r.status, RunStatus::Completed, "{}", r.status.describe());
}

#[test]
fn adaptive_run_moves_estimates_towards_the_plant() {
    let (sc, p) = short("paper-s1", 3.0);
    let c = &sc.controllers["Adaptive TSM"];
    let r = p.run("Adaptive TSM", c, None, &|_| {}).unwrap();
    let th = r.estimates.as_ref().unwrap().last.clone();
    let truth = p.plant.equivalent_theta();
    // from 0, both adapted estimates moved up towards the plant's values
    assert!(
        th[0] > 0.05 * truth[0] && th[0] < 1.5 * truth[0],
        "m_p {} vs {}",
        th[0],
        truth[0]
    );
    assert!(
        th[2] > 0.05 * truth[2] && th[2] < 2.0 * truth[2],
        "I_a {} vs {}",
        th[2],
        truth[2]
    );
    // the non-adapted ones stay nominal
    assert_eq!(th[1], p.robot.theta_nominal[1]);
    assert_eq!(th[3], p.robot.theta_nominal[3]);
}

#[test]
fn two_runs_with_one_seed_are_bit_identical() {
    let (mut sc, base) = scenario::load("paper-s2").unwrap();
    sc.duration = 0.3;
    sc.sensors.noise_std = 2e-6;
    let p = Prepared::new(veloce(), &sc, base.as_deref()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let c = &sc.controllers["Adaptive TSM"];
    let a = p.run("a", c, Some(&dir.path().join("a.csv")), &|_| {}).unwrap();
    let b = p.run("b", c, Some(&dir.path().join("b.csv")), &|_| {}).unwrap();
    assert_eq!(a.metrics, b.metrics);
    let fa = std::fs::read(dir.path().join("a.csv")).unwrap();
    let fb = std::fs::read(dir.path().join("b.csv")).unwrap();
    assert!(fa.len() > 1000);
    assert_eq!(fa, fb);
    // and a different seed gives a different run
    sc.seed = 2;
    let p2 = Prepared::new(veloce(), &sc, base.as_deref()).unwrap();
    let c2 = p2.run("c", c, None, &|_| {}).unwrap();
    assert_ne!(c2.metrics, a.metrics);
}

#[test]
fn builtin_scenarios_parse_and_round_trip() {
    for (name, text) in scenario::BUILTIN {
        let sc = load_str(text, name).unwrap_or_else(|e| panic!("{name}: {e}"));
        let again = load_str(&sc.to_toml(), "round-trip").unwrap();
        assert_eq!(sc, again, "{name}");
        assert_eq!(sc.hash(), again.hash());
    }
    let s1 = load_str(scenario::builtin_text("paper-s1").unwrap(), "s1").unwrap();
    let s2 = load_str(scenario::builtin_text("paper-s2").unwrap(), "s2").unwrap();
    assert_eq!(s1.plant.payload.mass, 0.0);
    assert_eq!(s2.plant.payload.mass, 0.5);
    assert_eq!(s1.duration, 100.0);
    assert_ne!(s1.hash(), s2.hash());
}

#[test]
fn bad_scenario_files_name_file_line_key_value_and_range() {
    let base = scenario::builtin_text("paper-s1").unwrap();
    // an unknown key
    let text = base.replace("[sensors]\n", "[sensors]\nfrobnicate = 3\n");
    match load_str(&text, "my.toml").unwrap_err() {
        ScenarioError::Parse {
            file,
            line,
            column,
            message,
        } => {
            assert_eq!(file, "my.toml");
            // at the key's own line, not its table's header
            let at = text.lines().position(|l| l.starts_with("frobnicate")).unwrap() + 1;
            assert_eq!((line, column), (Some(at), Some(1)));
            assert!(message.contains("frobnicate") && !message.contains('\n'), "{message}");
        }
        other => panic!("unexpected {other}"),
    }
    // a value out of range, located on its line
    let text = base.replace("velocity_cutoff_hz = 1000.0", "velocity_cutoff_hz = -5.0");
    let line = text.lines().position(|l| l.starts_with("velocity_cutoff_hz")).unwrap() + 1;
    let e = load_str(&text, "my.toml").unwrap_err();
    match &e {
        ScenarioError::Invalid {
            file,
            line: l,
            key,
            value,
            allowed,
        } => {
            assert_eq!(file, "my.toml");
            assert_eq!(*l, Some(line));
            assert_eq!(key, "sensors.velocity_cutoff_hz");
            assert_eq!(value, "-5");
            assert!(allowed.contains("≥ 0"));
        }
        other => panic!("unexpected {other}"),
    }
    assert!(e.to_string().starts_with(&format!("my.toml:{line}:")));
    // a wrong type
    let text = base.replace("duration = 100.0", "duration = \"long\"");
    assert!(matches!(load_str(&text, "x.toml"), Err(ScenarioError::Parse { .. })));
    // an unknown controller
    let text = base.replace("controller = \"pd\"", "controller = \"magic\"");
    let e = load_str(&text, "x.toml").unwrap_err();
    assert!(e.to_string().contains("magic"), "{e}");
    // an unknown built-in / missing file
    assert!(matches!(
        scenario::load("no-such-scenario"),
        Err(ScenarioError::NotFound(..))
    ));
}
