//! What a run writes and how it reads: every Markdown table of `tables.md` and `report.md`
//! parses as a table with equal cell counts (checked with a Markdown parser); a paper
//! scenario's report sets its table beside the published one and numbers its figures as the
//! paper does; decimated CSV series are the full series' rows, one in N, with the metrics
//! unchanged.

use pkm_model::{Robot, RobotDescription};
use pkm_sim::experiment::{prepare_scenarios, run_scenarios, RunOptions};
use pkm_sim::replay::ReplayFormat;
use pkm_sim::run::{Prepared, RunControl};
use pkm_sim::scenario;
use pkm_testkit::markdown::check_tables;

#[test]
fn the_reports_tables_parse_and_a_paper_run_sits_beside_the_paper() {
    let dir = tempfile::tempdir().unwrap();
    let (mut sc, base) = scenario::load("paper-s1").unwrap();
    // the scenario's own duration (not an override): a paper run, for the comparison
    sc.duration = 1.0;
    sc.metrics.steady_window = Some([0.5, 1.0]);
    sc.outputs.csv = false;
    sc.outputs.replay = ReplayFormat::None;
    let opts = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    let rep = run_scenarios(&[(sc.clone(), base.clone(), dir.path().join("s1"))], &opts)
        .unwrap()
        .remove(0);
    assert!(rep.all_completed());
    let tables = std::fs::read_to_string(dir.path().join("s1/tables.md")).unwrap();
    // the paper layout (whole run and steady window), all controllers, ablation, consistency
    assert_eq!(check_tables(&tables), Ok(5), "{tables}");
    assert!(tables.contains("| max \\|τ\\| [N·m] |"), "{tables}");
    let report = std::fs::read_to_string(dir.path().join("s1/report.md")).unwrap();
    assert_eq!(check_tables(&report), Ok(6), "{report}");
    assert!(report.contains("### Beside the paper's Table III"), "{report}");
    let row = report
        .lines()
        .find(|l| l.starts_with("| RMSE_c [mm] |") && l.contains("0.2096"))
        .unwrap_or_else(|| panic!("no RMSE_c row beside the paper's 0.2096:\n{report}"));
    let cells: Vec<&str> = row.trim_matches('|').split('|').map(str::trim).collect();
    let m = rep.results[0].metrics.as_ref().unwrap();
    assert_eq!(cells[1], format!("{:.4}", m.rmse_c_mm));
    assert_eq!(cells[2], "0.2096");
    assert_eq!(cells[3], format!("{:+.1} %", 100.0 * (m.rmse_c_mm - 0.2096) / 0.2096));
    assert_eq!(cells[8], "68.89 %");
    for fig in ["### Fig. 3: ", "### Fig. 4: ", "### Fig. 5: "] {
        assert!(report.contains(fig), "no {fig:?} in\n{report}");
    }
    assert!(!report.contains("Fig. 6"), "{report}");

    // a shortened run is not set beside the paper's 100 s
    let opts = RunOptions {
        quiet: true,
        duration: Some(0.5),
        ..RunOptions::default()
    };
    sc.outputs.plots = false;
    run_scenarios(&[(sc, base, dir.path().join("short"))], &opts).unwrap();
    let report = std::fs::read_to_string(dir.path().join("short/report.md")).unwrap();
    assert!(
        report.contains("No comparison: the paper's Table III is over the whole 1 s run"),
        "{report}"
    );
    assert!(!report.contains("Fig. 3"), "{report}");
    check_tables(&report).unwrap();
}

#[test]
fn decimated_series_are_rows_of_the_full_series_and_change_no_metric() {
    let (mut sc, _) = scenario::load("paper-s2").unwrap();
    sc.duration = 0.3;
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let p = Prepared::new(robot, &sc, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = |stride: usize| {
        let csv = dir.path().join(format!("s{stride}.csv"));
        let control = RunControl {
            series: Some(&csv),
            series_stride: stride,
            ..RunControl::default()
        };
        let r = p
            .run_with("Adaptive TSM", &sc.controllers["Adaptive TSM"], &control)
            .unwrap();
        (r, std::fs::read_to_string(&csv).unwrap())
    };
    let (full, full_csv) = run(1);
    let (small, small_csv) = run(20);
    // the metrics and estimates use every recorded sample, whatever the series keeps
    assert_eq!(
        serde_json::to_value((&full.metrics, &full.steady, &full.estimates)).unwrap(),
        serde_json::to_value((&small.metrics, &small.steady, &small.estimates)).unwrap()
    );
    let full_rows: Vec<&str> = full_csv.lines().collect();
    let small_rows: Vec<&str> = small_csv.lines().collect();
    let n = full_rows.len() - 1;
    assert!(n >= 300, "1 kHz over 0.3 s: {n} rows");
    assert_eq!(small_rows.len() - 1, n.div_ceil(20), "50 Hz over 0.3 s");
    assert_eq!(small_rows[0], full_rows[0], "the same columns");
    for (i, row) in small_rows.iter().enumerate().skip(1) {
        assert_eq!(*row, full_rows[1 + 20 * (i - 1)], "row {i}");
    }
}

#[test]
fn a_series_rate_must_divide_the_record_rate() {
    let (sc, base) = scenario::load("paper-s1").unwrap();
    let opts = RunOptions {
        quiet: true,
        duration: Some(0.1),
        ..RunOptions::default()
    };
    let mut batch = prepare_scenarios(&[(sc, base, "unused".into())], &opts).unwrap();
    for bad in [0.0, -50.0, 300.0, 2000.0, f64::NAN, f64::INFINITY] {
        let e = batch.set_series_rate(Some(bad)).unwrap_err().to_string();
        assert!(
            e.contains("divides scenario paper-s1's record rate of 1000 Hz"),
            "{bad}: {e}"
        );
    }
    for good in [1000.0, 500.0, 100.0, 50.0, 1.0] {
        batch.set_series_rate(Some(good)).unwrap();
    }
    // the estimate of the files follows the rate
    batch.set_series_rate(None).unwrap();
    let full: u64 = batch.plan(false)[0].outputs.files[0].1;
    batch.set_series_rate(Some(50.0)).unwrap();
    let small: u64 = batch.plan(false)[0].outputs.files[0].1;
    assert!(full > 15 * small && full < 25 * small, "{full} {small}");
}
