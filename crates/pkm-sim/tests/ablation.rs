//! The ablation of the TSM → adaptive TSM step and the consistency bound of RMSE_c against
//! RMSE_q: what the tables say, and the numbers they rest on.

use pkm_model::{Robot, RobotDescription};
use pkm_sim::experiment::{position_sensitivity, run_scenarios, RunOptions, ScenarioReport};
use pkm_sim::reference::{ReferenceTable, TrajectoryChecks};
use pkm_sim::scenario::{self, load_str};
use pkm_sim::trajectory::T2;

/// paper-s1 without the baselines (TSM, adaptive TSM and the two ablation rows), no files.
fn ablation_text() -> String {
    let text = scenario::builtin_text("paper-s1").unwrap();
    let cut = text.find("# ... and the baselines").unwrap();
    let ablation = text.find("# The ablation").unwrap();
    format!("{}{}", &text[..cut], &text[ablation..])
        .replace("csv = true", "csv = false")
        .replace("plots = true", "plots = false")
        .replace("steady_window = [80.0, 100.0]", "steady_window = [0.2, 0.4]")
}

fn run(text: &str, duration: f64) -> ScenarioReport {
    let dir = tempfile::tempdir().unwrap();
    let sc = load_str(text, "ablation.toml").unwrap();
    let opts = RunOptions {
        duration: Some(duration),
        quiet: true,
        ..RunOptions::default()
    };
    run_scenarios(&[(sc, None, dir.path().join("run"))], &opts)
        .unwrap()
        .remove(0)
}

#[test]
fn the_paper_scenarios_carry_the_two_ablation_rows_after_the_paper_controllers() {
    for name in ["paper-s1", "paper-s2"] {
        let (sc, _) = scenario::load(name).unwrap();
        let labels: Vec<&str> = sc.controllers.keys().map(|s| s.as_str()).collect();
        assert_eq!(&labels[..2], &["TSM", "Adaptive TSM"], "{name}");
        assert!(labels.contains(&"Adaptive TSM, fixed nominal Θ"), "{name}: {labels:?}");
        assert!(labels.contains(&"Adaptive TSM from nominal Θ"), "{name}: {labels:?}");
    }
}

#[test]
fn the_ablation_table_orders_the_variants_and_holds_the_fixed_estimates_at_the_nominal_theta() {
    let rep = run(&ablation_text(), 0.4);
    assert!(rep.all_completed());
    let t = rep.tables_markdown();
    let ab = &t[t.find("Ablation of the TSM").expect("an ablation table")..];
    let rows: Vec<&str> = ab
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| controller"))
        .collect();
    assert!(
        rows[0].starts_with("| TSM | measured state | yes | none | nominal Θ |"),
        "{ab}"
    );
    assert!(
        rows[1].starts_with("| Adaptive TSM, fixed nominal Θ | desired trajectory | no | off"),
        "{ab}"
    );
    assert!(
        rows[2].starts_with("| Adaptive TSM from nominal Θ | desired trajectory | no | on (m_p, I_a) | nominal Θ |"),
        "{ab}"
    );
    assert!(
        rows[3].starts_with("| Adaptive TSM | desired trajectory | no | on (m_p, I_a) | m_p = I_a = 0 |"),
        "{ab}"
    );
    assert!(ab.contains("- model on the desired trajectory and no ė term (TSM → Adaptive TSM, fixed nominal Θ): "));
    assert!(ab.contains("- all three at once (the paper's comparison) (TSM → Adaptive TSM): "));
    // the pinned estimates never move from the nominal Θ
    let fixed = rep
        .results
        .iter()
        .find(|r| r.label == "Adaptive TSM, fixed nominal Θ")
        .unwrap();
    let est = fixed.estimates.as_ref().unwrap();
    assert!((est.last[0] - 1.159).abs() < 1e-12 && (est.last[2] - rep.nominal_theta[2]).abs() < 1e-12);
    // the tables of the paper's comparison are unchanged by the extra rows: TSM against the
    // first adaptive TSM
    assert!(t.contains("| | TSM | Adaptive TSM | Improvement |"), "{t}");
}

#[test]
fn a_diverged_variant_shows_its_status_and_no_improvement_in_the_ablation() {
    let text = ablation_text();
    // the last variant (from nominal Θ) adapts absurdly fast and diverges
    let cut = text.rfind("xi = { m_p = 1.5, I_a = 0.015 }").unwrap();
    let text = format!(
        "{}xi = {{ m_p = 1e12, I_a = 1e10 }}{}",
        &text[..cut],
        &text[cut + "xi = { m_p = 1.5, I_a = 0.015 }".len()..]
    );
    let rep = run(&text, 0.4);
    let r = rep
        .results
        .iter()
        .find(|r| r.label == "Adaptive TSM from nominal Θ")
        .unwrap();
    assert!(!r.status.is_completed(), "{:?}", r.status);
    let t = rep.ablation_markdown();
    let row = t
        .lines()
        .find(|l| l.starts_with("| Adaptive TSM from nominal Θ |"))
        .unwrap();
    assert!(row.contains("diverged at t ="), "{row}");
    let step = t
        .lines()
        .find(|l| l.starts_with("- adaptation, from the nominal Θ"))
        .unwrap();
    assert!(step.contains(": — over"), "{step}");
}

#[test]
fn every_run_obeys_the_consistency_bound_of_its_reference() {
    let rep = run(&ablation_text(), 0.4);
    let ps = rep.position_sensitivity.expect("a bound for Veloce");
    let bound = ps.along_reference * 1e3 * std::f64::consts::PI / 180.0;
    for r in &rep.results {
        let m = r.metrics.as_ref().unwrap();
        // first order in errors of 1e-4 rad: the ratio stays below the bound
        assert!(
            m.rmse_c_mm / m.rmse_q_deg <= bound * (1.0 + 1e-6),
            "{}: {}",
            r.label,
            m.rmse_c_mm / m.rmse_q_deg
        );
        let sum: f64 = m.rmse_q_joint_deg.iter().map(|v| v * v).sum();
        assert!((sum.sqrt() - m.rmse_q_deg).abs() <= 1e-12 * m.rmse_q_deg);
        assert!((m.rmse_q_per_joint_deg - m.rmse_q_deg / 2.0).abs() <= 1e-12 * m.rmse_q_deg);
    }
    let t = rep.consistency_markdown();
    assert!(
        t.contains("| published Table III, TSM | 0.2096 | 0.0190 | 11.03 |"),
        "{t}"
    );
}

#[test]
fn the_position_sensitivity_is_the_largest_singular_value_of_the_position_rows_of_j() {
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let ts = 1e-3;
    let table = ReferenceTable::build(&robot, &T2::default(), ts, 4000, &TrajectoryChecks::default()).unwrap();
    let ps = position_sensitivity(&robot, &table).unwrap();
    // independent: singular values of the 3×4 block, by nalgebra's SVD, over every sample
    let mut best = 0.0f64;
    for k in 0..table.stored() {
        let s = table.sample(k);
        let kin = robot.kinematics(&s.q, &s.x);
        let jp = kin.j.fixed_view::<3, 4>(0, 0).into_owned();
        best = best.max(jp.singular_values().max());
    }
    assert!(
        (ps.along_reference - best).abs() <= 1e-12 * best,
        "{} vs {best}",
        ps.along_reference
    );
    // and by finite differences of the forward model at the worst sample
    let k = (ps.along_reference_t / ts).round() as usize;
    let s = table.sample(k);
    let h = 1e-7;
    let mut fd = nalgebra::Matrix3x4::<f64>::zeros();
    for j in 0..4 {
        let mut dq = s.q;
        dq[j] += h;
        let xp = robot.fk(&dq, &s.x).unwrap().x;
        dq[j] -= 2.0 * h;
        let xm = robot.fk(&dq, &s.x).unwrap().x;
        for i in 0..3 {
            fd[(i, j)] = (xp[i] - xm[i]) / (2.0 * h);
        }
    }
    let sv = fd.singular_values().max();
    assert!(
        (sv - ps.along_reference).abs() < 1e-6 * sv,
        "{sv} vs {}",
        ps.along_reference
    );
    // the reference lies in the working box: the box's bound is at least close to it (the
    // grid has 11 points per coordinate, so it may miss the exact maximum by a little)
    let over_box = ps.over_box.unwrap();
    assert!(over_box > 0.9 * ps.along_reference, "{over_box}");
}
