//! The loop closed: the simulator runs a known plant through the `excitation` scenario, its
//! log is identified, the estimates are compared with the plant's parameters, and TSM with
//! the identified parameters is run against TSM with the nominal ones.
//!
//! Kept short for the default test run (6 s of excitation, 4 s of T2); the full-length
//! figures of docs/identification.md come from `scripts/identification-figures.sh`.
//!
//! What "recovered" means. The log is identified with the nominal model, whose structure is
//! fixed (forearms as two point masses, the plate's B share ρ): even perfect measurements of
//! this plant give the nominal model's *best fit* Θ*, not the plant's equivalent Θ_eq
//! (`Plant::equivalent_theta`). Θ* is computed here exactly (the plant's inverse dynamics along
//! the reference motion, fitted with the same settings). The tolerance is then
//!
//!   |Θ̂ − Θ_eq| ≤ |Θ* − Θ_eq| + tol,   tol = max(4 σ̂, r |Θ*|)
//!
//! with σ̂ the standard error of the estimate and `r` the signal-processing allowance
//! (0.5 % for m_p, I_a, m_a r_Ga, 3 % for the small tool inertia I_p): what separates a log from
//! perfect measurements — the tracking error (Θ* uses the reference motion), filtering and
//! differentiation of quantized positions. The scenario logs at the 10 kHz control rate; the
//! full-length runs of docs/identification.md land within 0.05 % of Θ* (1 % for I_p), a
//! 1 kHz subsample of the same log within 1 % (7 % for I_p).

use std::path::Path;

use pkm_control::{ControllerConfig, TsmGains};
use pkm_ident::{identify, parse_log, plant_signals, preprocess, Identification, Preprocessing, Settings};
use pkm_model::{Adjust, Plant, Robot, RobotDescription, Theta};
use pkm_sim::run::Prepared;
use pkm_sim::scenario::{self, Scenario};

fn builtin(name: &str) -> Scenario {
    scenario::load(name).unwrap().0
}

fn veloce() -> Robot<4> {
    Robot::<4>::new(RobotDescription::veloce()).unwrap()
}

/// A plant heavier than its description in every part, keeping the plate's B share ρ
/// (plate parts and forearms scaled alike).
fn mismatched(sc: &mut Scenario, payload: f64) {
    let m = &mut sc.plant.mismatch;
    let s = |scale| Adjust { scale, offset: 0.0 };
    m.actuator_inertia = s(1.3);
    m.rear_arm_mass = s(1.15);
    m.rear_arm_inertia = s(1.15);
    m.plate_a_mass = s(1.2);
    m.plate_b_mass = s(1.2);
    m.forearm_mass = s(1.2);
    m.tool_inertia = s(1.5);
    sc.plant.payload.mass = payload;
}

/// Runs the first controller of `sc` and returns its series CSV text.
fn simulate(sc: &Scenario, dir: &Path) -> String {
    let prep = Prepared::new(veloce(), sc, None).unwrap();
    let (label, config) = sc.controllers.first().unwrap();
    let path = dir.join("series.csv");
    let r = prep.run(label, config, Some(&path), &|_| {}).unwrap();
    assert!(r.status.is_completed(), "{}", r.status.describe());
    std::fs::read_to_string(path).unwrap()
}

/// The nominal model's best fit to the scenario's plant along its reference motion, at the
/// given times, with the same settings.
fn best_fit(sc: &Scenario, robot: &Robot<4>, times: &[f64], settings: &Settings) -> Identification {
    let prep = Prepared::new(robot.clone(), sc, None).unwrap();
    let motion: Vec<_> = times
        .iter()
        .map(|&t| {
            let r = prep.table.sample((t * sc.control_rate).round() as usize);
            (t, r.q, r.qd, r.qdd, r.x)
        })
        .collect();
    identify(robot, &plant_signals(&prep.plant, &motion, 1e-3), settings).unwrap()
}

/// `δ = (d + ½) / f_c` of the scenario.
fn delay(sc: &Scenario) -> f64 {
    (sc.actuators.delay_samples as f64 + 0.5) / sc.control_rate
}

fn identify_log(sc: &Scenario, text: &str) -> (Identification, Vec<f64>) {
    let robot = veloce();
    let log = parse_log::<4>(text, "series.csv").unwrap();
    let pre = Preprocessing {
        torque_delay_s: delay(sc),
        ..Preprocessing::default()
    };
    let sig = preprocess(&log, &pre).unwrap();
    (identify(&robot, &sig, &Settings::default()).unwrap(), sig.t)
}

#[test]
fn a_closed_loop_log_of_a_mismatched_plant_gives_back_its_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let mut sc = builtin("excitation");
    sc.duration = 6.0;
    mismatched(&mut sc, 0.0);
    let text = simulate(&sc, dir.path());
    let (id, times) = identify_log(&sc, &text);
    let robot = veloce();
    let plant = Plant::new(&robot, &sc.plant.model()).unwrap();
    let eq = plant.equivalent_theta();
    let star = best_fit(&sc, &robot, &times, &Settings::default()).theta_vector();
    let allowance = [0.005, 0.03, 0.005, 0.005];
    for j in 0..4 {
        let e = &id.estimates[j];
        assert!(e.identifiable(), "{}", e.name);
        let tol = (4.0 * e.std_error).max(allowance[j] * star[j].abs());
        let (got, bias) = (id.theta[j], (star[j] - eq[j]).abs());
        assert!(
            (got - star[j]).abs() <= tol,
            "{}: {got} vs best fit {} (tol {tol})",
            e.name,
            star[j]
        );
        assert!(
            (got - eq[j]).abs() <= bias + tol,
            "{}: {got} vs equivalent {} (structural bias {bias}, tol {tol})",
            e.name,
            eq[j]
        );
        // the structure that the nominal model lacks (the forearms' rod inertia) costs at
        // most 6 % here
        assert!(bias <= 0.06 * eq[j], "{}: structural bias {bias} of {}", e.name, eq[j]);
    }
    // the plant is far from the description: the identification moved every parameter
    for j in [0, 2, 3] {
        assert!((id.theta[j] - robot.theta_nominal[j]).abs() > 0.1 * robot.theta_nominal[j]);
    }
    // friction: within 15 % on every actuator
    for (name, v) in [
        ("viscous", id.viscous.as_ref().unwrap()),
        ("Coulomb", id.coulomb.as_ref().unwrap()),
    ] {
        let truth = if name == "viscous" { 0.05 } else { 0.10 };
        for (i, f) in v.iter().enumerate() {
            assert!(
                (f - truth).abs() < 0.5 * truth,
                "{name} friction of joint {}: {f}",
                i + 1
            );
        }
    }
    let val = id.validation.as_ref().unwrap();
    let nom = id.validation_nominal.as_ref().unwrap();
    assert!(val.relative_percent < 5.0, "held-out {:.2} %", val.relative_percent);
    assert!(
        val.rmse_all < 0.25 * nom.rmse_all,
        "{} vs nominal {}",
        val.rmse_all,
        nom.rmse_all
    );
    assert!(id.condition_number < 10.0, "{}", id.condition_number);
}

#[test]
fn tsm_with_the_identified_parameters_tracks_a_payload_it_was_not_told_about() {
    let dir = tempfile::tempdir().unwrap();
    // identify the loaded, mismatched robot with the excitation experiment ...
    let mut exc = builtin("excitation");
    exc.duration = 6.0;
    mismatched(&mut exc, 0.5);
    let (id, _) = identify_log(&exc, &simulate(&exc, dir.path()));
    // ... then track paper-s2's T2 with nominal and with identified TSM on the same plant
    let mut s2 = builtin("paper-s2");
    s2.duration = 4.0;
    mismatched(&mut s2, 0.5);
    s2.metrics.window = Some([2.0, 4.0]);
    s2.metrics.steady_window = None;
    let run = |theta: Option<Theta>| {
        let prep = Prepared::new(veloce(), &s2, None).unwrap();
        let gains = TsmGains {
            theta: theta.map(|t| t.into()),
            ..TsmGains::default()
        };
        let r = prep.run("TSM", &ControllerConfig::Tsm(gains), None, &|_| {}).unwrap();
        assert!(r.status.is_completed());
        r.metrics.expect("samples in the window")
    };
    let nominal = run(None);
    let identified = run(Some(id.theta_vector()));
    assert!(
        identified.rmse_c_mm < 0.8 * nominal.rmse_c_mm,
        "RMSE_c {} (identified) vs {} (nominal)",
        identified.rmse_c_mm,
        nominal.rmse_c_mm
    );
    assert!(identified.rmse_q_deg < 0.8 * nominal.rmse_q_deg);
    // the payload shows up in the translating mass
    assert!(id.theta[0] > veloce().theta_nominal[0] + 0.3, "m_p {}", id.theta[0]);
}
