//! Results that can be trusted at every edge: each test names what must never happen again.
//!
//! Tables never compare a run that did not complete, a window without samples is "n/a" and
//! `null`, a partly covered window says its span, saturation is reported, interrupted runs keep
//! what they recorded, bad values are refused before anything runs, with file, line and key,
//! and a run directory's `scenario.toml` reproduces its summary.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use pkm_model::{Robot, RobotDescription};
use pkm_sim::experiment::{prepare_scenarios, run_scenarios, RunOptions, ScenarioReport};
use pkm_sim::output;
use pkm_sim::run::{Prepared, RunStatus, SimError};
use pkm_sim::scenario::{self, load_str, Scenario, ScenarioError};

fn paper_text() -> String {
    scenario::builtin_text("paper-s1").unwrap().to_string()
}

/// A paper-s1 variant with only TSM and adaptive TSM, without CSV files or plots.
fn two_controllers(text: &str) -> String {
    let cut = text.find("# ... and the baselines").unwrap();
    text[..cut]
        .replace("csv = true", "csv = false")
        .replace("plots = true", "plots = false")
}

fn run_text(text: &str, duration: Option<f64>, dir: &Path) -> ScenarioReport {
    let sc = load_str(text, "test.toml").unwrap();
    let opts = RunOptions {
        duration,
        quiet: true,
        ..RunOptions::default()
    };
    run_scenarios(&[(sc, None, dir.to_path_buf())], &opts)
        .unwrap()
        .remove(0)
}

fn table_row<'a>(tables: &'a str, section: &str, row: &str) -> &'a str {
    let s = tables
        .find(section)
        .unwrap_or_else(|| panic!("no section `{section}` in\n{tables}"));
    let rest = &tables[s..];
    let r = rest.find(&format!("| {row} |")).unwrap();
    rest[r..].lines().next().unwrap()
}

#[test]
fn a_diverged_run_is_never_an_improvement() {
    let text = two_controllers(&paper_text())
        .replace("xi = { m_p = 1.5, I_a = 0.015 }", "xi = { m_p = 1e12, I_a = 1e10 }")
        .replace("steady_window = [80.0, 100.0]", "steady_window = [0.3, 0.5]");
    let dir = tempfile::tempdir().unwrap();
    let rep = run_text(&text, Some(0.5), &dir.path().join("run"));
    let atsm = &rep.results[1];
    let RunStatus::Diverged { t, .. } = atsm.status else {
        panic!("expected a divergence, got {:?}", atsm.status)
    };
    assert!(t < 0.5);
    let tables = rep.tables_markdown();
    for section in ["Over the whole run", "Over [0.3, 0.5] s"] {
        let row = table_row(&tables, section, "RMSE_c [mm]");
        assert!(row.contains(&format!("diverged at t = {t:.4} s")), "{row}");
        assert!(
            row.trim_end().ends_with("| — |"),
            "an improvement over a diverged run: {row}"
        );
        assert!(!row.contains("0.0000") && !row.contains("100.00 %"), "{row}");
    }
    // the E_τ of a run stopped early is not compared with a full one
    let row = table_row(&tables, "Over the whole run", "E_τ [N·m]");
    assert!(row.trim_end().ends_with("| — |"), "{row}");
    // the summary keeps the partial metrics with the span they cover
    let j = output::summary_json(&rep);
    let m = &j["runs"][1]["metrics"];
    assert!(m["span"][1].as_f64().unwrap() <= t + 1e-9);
    assert_eq!(j["runs"][1]["partial"], true);
}

#[test]
fn a_window_without_samples_is_na_and_null_never_zero() {
    let dir = tempfile::tempdir().unwrap();
    let rep = run_text(&two_controllers(&paper_text()), Some(0.3), &dir.path().join("run"));
    assert!(rep
        .results
        .iter()
        .all(|r| r.status.is_completed() && r.steady.is_none()));
    let tables = rep.tables_markdown();
    let row = table_row(&tables, "Over [80, 100] s", "RMSE_c [mm]");
    assert_eq!(row, "| RMSE_c [mm] | n/a | n/a | — |");
    assert!(!tables.contains("0.00 %"), "{tables}");
    let j = output::summary_json(&rep);
    assert!(j["runs"][0]["steady_metrics"].is_null());
    assert!(j["runs"][0]["metrics"].is_object());
}

#[test]
fn a_partly_covered_window_is_labelled_with_the_span_used() {
    let text = two_controllers(&paper_text()).replace("steady_window = [80.0, 100.0]", "steady_window = [0.2, 1.0]");
    let dir = tempfile::tempdir().unwrap();
    let rep = run_text(&text, Some(0.5), &dir.path().join("run"));
    let tables = rep.tables_markdown();
    assert!(
        tables.contains("Over [0.2, 0.5] s (the steady window [0.2, 1] s, cut short by the end of the run)"),
        "{tables}"
    );
    assert!(!tables.contains("Over [0.2, 1] s,"), "{tables}");
    let m = rep.results[0].steady.as_ref().unwrap();
    assert_eq!(m.window, [0.2, 1.0]);
    assert!((m.span[1] - 0.5).abs() < 1e-9);
}

#[test]
fn paper_labels_only_on_a_paper_scenario_run_for_its_whole_duration() {
    let dir = tempfile::tempdir().unwrap();
    let rep = run_text(&two_controllers(&paper_text()), Some(0.3), &dir.path().join("a"));
    let tables = rep.tables_markdown();
    assert!(!tables.contains("the paper's"), "{tables}");
    assert!(!tables.contains("after the adaptation transient"), "{tables}");
    assert!(
        tables.contains("[this run: 0.3 s instead of the file's 100 s]"),
        "{tables}"
    );
    // the same scenario at its own duration (shortened in the file) keeps the paper label
    let text = two_controllers(&paper_text()).replace("duration = 100.0", "duration = 0.3");
    let rep = run_text(&text, None, &dir.path().join("b"));
    assert!(rep.tables_markdown().contains("(the paper's Table III)"));
    // a scenario that is not the paper's never says so
    let text = text.replace("paper = \"Table III\"\n", "");
    let rep = run_text(&text, None, &dir.path().join("c"));
    let tables = rep.tables_markdown();
    assert!(
        !tables.contains("the paper's") && !tables.contains("adaptation transient"),
        "{tables}"
    );
}

#[test]
fn saturation_is_reported_not_hidden_behind_completed() {
    let text = paper_text().replace(
        "[controllers.PD]\ncontroller = \"pd\"",
        "[controllers.PD]\ncontroller = \"pd\"\nkp = 1e6",
    );
    let sc = load_str(&text, "pd.toml").unwrap();
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let mut short = sc.clone();
    short.duration = 0.05;
    let p = Prepared::new(robot, &short, None).unwrap();
    let r = p.run("PD", &sc.controllers["PD"], None, &|_| {}).unwrap();
    assert!(r.saturation.torque_share > 0.9, "{:?}", r.saturation);
    assert!(r.saturation.torque_first_s.is_some());
    assert!(r.saturation.warnings()[0].contains("torque limit"));
    // and TSM does not saturate
    let r = p.run("TSM", &sc.controllers["TSM"], None, &|_| {}).unwrap();
    assert_eq!(r.saturation.torque_steps, 0);
    assert!(r.saturation.warnings().is_empty());
}

#[test]
fn an_interrupted_run_keeps_its_partial_results_and_leaves_no_tmp_file() {
    let (mut sc, _) = scenario::load("paper-s1").unwrap();
    sc.duration = 5.0;
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let p = Prepared::new(robot, &sc, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let stop = AtomicBool::new(false);
    // stop after 1 s of simulated time, from the progress callback
    let progress = |k: u64| {
        if k >= 10_000 {
            stop.store(true, Ordering::Relaxed);
        }
    };
    let series = dir.path().join("series-pd.csv");
    let r = p
        .run_until("PD", &sc.controllers["PD"], Some(&series), &progress, Some(&stop))
        .unwrap();
    let RunStatus::Interrupted { t } = r.status else {
        panic!("{:?}", r.status)
    };
    assert!((1.0..1.2).contains(&t), "stopped at {t}");
    assert_eq!(
        r.series.as_deref(),
        Some(dir.path().join("series-pd.partial.csv").as_path())
    );
    let csv = std::fs::read_to_string(dir.path().join("series-pd.partial.csv")).unwrap();
    assert!(csv.lines().count() > 1000);
    assert_eq!(r.metrics.as_ref().unwrap().samples, (t * 1000.0).round() as u64);
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
    // a run asked to stop before it starts writes nothing and says so
    let r = p
        .run_until(
            "PD",
            &sc.controllers["PD"],
            Some(&dir.path().join("x.csv")),
            &|_| {},
            Some(&stop),
        )
        .unwrap();
    assert_eq!(r.status, RunStatus::NotStarted);
    assert!(r.metrics.is_none() && r.series.is_none());
    assert!(!dir.path().join("x.csv.tmp").exists() && !dir.path().join("x.partial.csv").exists());
}

#[test]
fn an_interrupted_batch_writes_every_output_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let sc = load_str(&two_controllers(&paper_text()), "s.toml").unwrap();
    let stop = Arc::new(AtomicBool::new(true));
    let opts = RunOptions {
        duration: Some(0.2),
        quiet: true,
        stop: Some(stop),
        ..RunOptions::default()
    };
    let out = dir.path().join("run");
    let rep = run_scenarios(&[(sc, None, out.clone())], &opts).unwrap().remove(0);
    assert!(rep.interrupted());
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(j["interrupted"], true);
    assert_eq!(j["runs"][0]["status"]["status"], "not-started");
    assert!(std::fs::read_to_string(out.join("tables.md"))
        .unwrap()
        .contains("not started"));
}

fn expect_invalid(text: &str, key: &str, allowed_part: &str) -> ScenarioError {
    let e = load_str(text, "bad.toml").unwrap_err();
    match &e {
        ScenarioError::Invalid {
            key: k, allowed, file, ..
        } => {
            assert_eq!(k, key, "{e}");
            assert_eq!(file, "bad.toml");
            assert!(allowed.contains(allowed_part), "{e}");
        }
        ScenarioError::Parse { message, .. } => {
            assert!(message.contains(allowed_part), "{e}");
        }
        other => panic!("unexpected {other}"),
    }
    assert_eq!(e.to_string().lines().count(), 1, "one line: {e}");
    e
}

#[test]
fn bad_values_are_refused_with_file_line_and_key() {
    let base = paper_text();
    let e = expect_invalid(
        &base.replace("steady_window = [80.0, 100.0]", "steady_window = [100.0, 80.0]"),
        "metrics.steady_window",
        "start < end",
    );
    let line = base.lines().position(|l| l.starts_with("steady_window")).unwrap() + 1;
    assert!(e.to_string().starts_with(&format!("bad.toml:{line}:")), "{e}");
    expect_invalid(
        &base.replace("steady_window = [80.0, 100.0]", "steady_window = [nan, 1.0]"),
        "metrics.steady_window",
        "finite",
    );
    // three values where two are expected: at the key's line
    let text = base.replace("zoom = [85.0, 90.0]", "zoom = [85.0, 90.0, 95.0]");
    match load_str(&text, "bad.toml").unwrap_err() {
        ScenarioError::Parse { line, message, .. } => {
            let at = text.lines().position(|l| l.starts_with("zoom")).unwrap() + 1;
            assert_eq!(line, Some(at));
            assert!(message.contains("2 numbers"), "{message}");
        }
        other => panic!("unexpected {other}"),
    }
    expect_invalid(
        &base.replace("[metrics]", "[checks]\nspeed_limit = -1.0\n\n[metrics]"),
        "checks.speed_limit",
        "> 0",
    );
    expect_invalid(
        &base.replace("[metrics]", "[checks]\nserial_min = -0.1\n\n[metrics]"),
        "checks.serial_min",
        "≥ 0",
    );
    expect_invalid(
        &base.replace(
            "[plant.friction]",
            "[plant.disturbance]\nconstant = [1.0, 2.0, 3.0, 4.0]\nfrequency_hz = nan\n\n[plant.friction]",
        ),
        "plant.disturbance.frequency_hz",
        "finite",
    );
    expect_invalid(
        &base.replace("duration = 100.0", "duration = 1e-9"),
        "duration",
        "one control period",
    );
    // a TOML syntax error fits one line
    let e = load_str(&base.replace("k1 = 1000.0", "k1 = = 1000.0"), "bad.toml").unwrap_err();
    assert_eq!(e.to_string().lines().count(), 1, "{e}");
    assert!(e.to_string().starts_with("bad.toml:"), "{e}");
}

#[test]
fn labels_that_map_to_one_file_name_are_refused_before_any_run() {
    let base = paper_text();
    let e = expect_invalid(
        &base.replace("[controllers.PID]", "[controllers.pd]"),
        "controllers.pd",
        "`PD`",
    );
    assert!(e.to_string().contains("series-pd.csv"), "{e}");
    let long = "L".repeat(80);
    expect_invalid(
        &base.replace("[controllers.PID]", &format!("[controllers.{long}]")),
        &format!("controllers.{long}"),
        "at most 64",
    );
    expect_invalid(
        &base.replace("[controllers.PID]", "[controllers.\"???\"]"),
        "controllers.\"???\"",
        "letter or digit",
    );
}

#[test]
fn robot_dependent_lengths_and_gains_are_located_in_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let base = paper_text();
    let bad = |text: &str| {
        let sc = load_str(text, "bad.toml").unwrap();
        let err = prepare_scenarios(&[(sc, None, dir.path().join("never"))], &RunOptions::default()).err();
        err.expect("refused")
    };
    // a disturbance of the wrong length is refused, not padded or truncated
    let text = base.replace(
        "[plant.friction]",
        "[plant.disturbance]\nconstant = [1.0, 2.0]\n\n[plant.friction]",
    );
    let e = bad(&text);
    let line = text.lines().position(|l| l.starts_with("constant")).unwrap() + 1;
    assert_eq!(
        e.to_string(),
        format!("bad.toml:{line}: invalid value for `plant.disturbance.constant`: [1.0, 2.0] (2 values) (allowed: empty (no disturbance) or 4 values, one per joint)")
    );
    // a gain error names the file, the line and the key
    let text = base.replace("k2 = 35.0", "k2 = -35.0");
    let e = bad(&text);
    let line = text.lines().position(|l| l.starts_with("k2 = -35")).unwrap() + 1;
    assert!(
        e.to_string()
            .starts_with(&format!("bad.toml:{line}: invalid value for `controllers.TSM.k2`: -35")),
        "{e}"
    );
    assert!(e.is_input());
    // even when only another controller is selected
    let sc = load_str(&text, "bad.toml").unwrap();
    let opts = RunOptions {
        controllers: vec!["PD".into()],
        ..RunOptions::default()
    };
    assert!(prepare_scenarios(&[(sc, None, dir.path().join("never"))], &opts).is_err());
    // a duration override is checked as the override
    let sc = load_str(&base, "s.toml").unwrap();
    let opts = RunOptions {
        duration: Some(1e-9),
        ..RunOptions::default()
    };
    let e = prepare_scenarios(&[(sc, None, dir.path().join("never"))], &opts)
        .err()
        .unwrap();
    assert!(matches!(e, SimError::Duration { value, .. } if value == 1e-9));
    assert!(
        e.to_string().starts_with("--duration 0.000000001: invalid value"),
        "{e}"
    );
    assert!(
        !dir.path().join("never").exists(),
        "an error before the runs made a directory"
    );
}

#[test]
fn a_run_directory_is_claimed_once_and_default_names_never_collide() {
    let dir = tempfile::tempdir().unwrap();
    let a = output::new_run_dir(dir.path(), "s").unwrap();
    let b = output::new_run_dir(dir.path(), "s").unwrap();
    assert_ne!(a, b);
    let claim = output::claim_run_dir(&a).unwrap();
    let again = output::claim_run_dir(&a).unwrap_err();
    assert!(again.to_string().contains("another run is writing"), "{again}");
    drop(claim);
    std::fs::write(a.join("summary.json"), "{}").unwrap();
    let full = output::claim_run_dir(&a).unwrap_err();
    assert!(full.to_string().contains("not empty"), "{full}");
    assert_eq!(output::utc_stamp(0), "19700101-000000");
    assert_eq!(output::utc_stamp(1_797_335_231), "20261215-114711");
}

#[cfg(target_os = "linux")]
#[test]
fn a_failed_write_says_what_failed_in_words_and_keeps_the_rest() {
    // /dev/full refuses every write with ENOSPC: a symlink to it stands for a full disk
    let dir = tempfile::tempdir().unwrap();
    let (mut sc, _) = scenario::load("paper-s1").unwrap();
    sc.duration = 0.3;
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let p = Prepared::new(robot, &sc, None).unwrap();
    let series = dir.path().join("series-pd.csv");
    std::os::unix::fs::symlink("/dev/full", dir.path().join("series-pd.csv.tmp")).unwrap();
    let r = p.run("PD", &sc.controllers["PD"], Some(&series), &|_| {}).unwrap();
    assert!(r.status.is_completed(), "the run itself completes");
    let e = r.series_error.unwrap();
    assert!(
        matches!(&e, pkm_sim::series::SeriesError::Write { reason, .. } if reason.contains("No space left on device")),
        "{e}"
    );
    assert!(!dir.path().join("series-pd.csv.tmp").exists());
    // an atomic write that fails leaves no temporary file and says why in words
    std::os::unix::fs::symlink("/dev/full", dir.path().join("summary.json.tmp")).unwrap();
    let e = output::write_atomic(&dir.path().join("summary.json"), b"{}").unwrap_err();
    assert!(!e.is_input());
    assert!(
        e.to_string().contains("No space left on device") && !e.to_string().contains("os error"),
        "{e}"
    );
    assert!(!dir.path().join("summary.json.tmp").exists());
}

#[test]
fn a_short_run_shows_its_last_seconds_in_the_zoomed_figures() {
    let (mut sc, _) = scenario::load("pick-and-place").unwrap();
    sc.duration = 2.0;
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let p = Prepared::new(robot, &sc, None).unwrap();
    // picks and drops are known for the figures' markers: one of each per 1 s cycle
    assert_eq!(p.payload_events.len(), 4, "{:?}", p.payload_events);
    assert!(p.payload_events[0].1 && !p.payload_events[1].1);
    let r = p.run("TSM", &sc.controllers["TSM"], None, &|_| {}).unwrap();
    // the zoom window [15, 20] s is beyond the run: the last 2 s (all of it) are shown
    let [a, b] = r.plots.zoom_fallback.unwrap();
    assert!((b - 2.0).abs() < 1e-9 && a == 0.0, "[{a}, {b}]");
    assert!(r.plots.zoom_t.len() >= 1999, "{}", r.plots.zoom_t.len());
    // a run that reaches the window's end keeps the window
    let mut sc2 = sc.clone();
    sc2.duration = 1.0;
    sc2.outputs.zoom = [0.2, 0.5];
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let p2 = Prepared::new(robot, &sc2, None).unwrap();
    let r = p2.run("TSM", &sc2.controllers["TSM"], None, &|_| {}).unwrap();
    assert!(r.plots.zoom_fallback.is_none());
    assert!((r.plots.zoom_t[0] - 0.2).abs() < 1e-9);
    // a run that ends inside the zoom window shows its last 0.3 s
    sc2.duration = 0.4;
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let p3 = Prepared::new(robot, &sc2, None).unwrap();
    let r = p3.run("TSM", &sc2.controllers["TSM"], None, &|_| {}).unwrap();
    let [a, b] = r.plots.zoom_fallback.unwrap();
    assert!((a - 0.1).abs() < 1e-9 && (b - 0.4).abs() < 1e-9);
    assert!((r.plots.zoom_t[0] - 0.1).abs() < 2e-3, "{}", r.plots.zoom_t[0]);
}

#[test]
fn a_csv_trajectory_allows_one_header_line_only() {
    use pkm_sim::trajectory::{parse_csv, parse_csv_samples};
    let ok = "t,x,y,z,alpha\n0,0,0,-0.55,0\n1,0.01,0,-0.55,0\n";
    assert!(parse_csv::<4>(ok, "a.csv").is_ok());
    // a semicolon-separated file used to read as "0 samples"
    let semi = "t;x;y;z;alpha\n0;0;0;-0.55;0\n1;0.01;0;-0.55;0\n";
    let e = parse_csv_samples(semi, "b.csv").unwrap_err().to_string();
    assert!(
        e.starts_with("b.csv:2: column 1: `0;0;0;-0.55;0` is not a number"),
        "{e}"
    );
    let two = "t,x,y,z,alpha\nunits,m,m,m,rad\n0,0,0,-0.55,0\n";
    assert!(parse_csv_samples(two, "c.csv")
        .unwrap_err()
        .to_string()
        .starts_with("c.csv:2:"));
}

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

#[test]
fn the_scenario_hash_covers_the_robot_file_and_the_trajectory_samples() {
    let dir = tempfile::tempdir().unwrap();
    let robot_toml = pkm_sim::robot_file::to_toml(&RobotDescription::veloce());
    write(&dir.path().join("robot.toml"), &robot_toml);
    write(
        &dir.path().join("traj.csv"),
        "t,x,y,z,alpha\n0,0,0,-0.55,0\n0.5,0.01,0,-0.55,0.1\n1,0,0,-0.55,0\n",
    );
    let text = two_controllers(&paper_text())
        .replace("robot = \"veloce\"", "robot = \"robot.toml\"")
        .replace(
            "kind = \"t2\"\na = 0.1\nb = 0.1\nc = 0.025\nz0 = -0.55\nalpha_amp_deg = 45.0\nfrequency_hz = 1.0\nramp = 2.0",
            "kind = \"csv\"\npath = \"traj.csv\"",
        );
    let sc: Scenario = load_str(&text, "s.toml").unwrap();
    let h1 = sc.resolved(Some(dir.path())).unwrap().hash();
    // same names, other contents: another hash
    write(&dir.path().join("robot.toml"), &robot_toml.replace("0.541", "0.600"));
    let h2 = sc.resolved(Some(dir.path())).unwrap().hash();
    assert_ne!(h1, h2);
    write(
        &dir.path().join("traj.csv"),
        "t,x,y,z,alpha\n0,0,0,-0.55,0\n0.5,0.02,0,-0.55,0.1\n1,0,0,-0.55,0\n",
    );
    let h3 = sc.resolved(Some(dir.path())).unwrap().hash();
    assert_ne!(h2, h3);
    // the resolved form depends on no file
    let resolved = sc.resolved(Some(dir.path())).unwrap();
    let again = load_str(&resolved.to_toml(), "resolved.toml").unwrap();
    assert_eq!(again.hash(), h3);
    assert_eq!(again.resolved(None).unwrap().hash(), h3);
    // a missing robot file is named, with the OS error in words
    write(&dir.path().join("s.toml"), &text.replace("robot.toml", "nope.toml"));
    let sc = load_str(&text.replace("robot.toml", "nope.toml"), "s.toml").unwrap();
    let e = sc.resolved(Some(dir.path())).unwrap_err().to_string();
    assert!(
        e.contains("nope.toml") && e.contains("No such file or directory"),
        "{e}"
    );
}

#[test]
fn library_users_get_the_same_checks_as_the_command_line() {
    // a scenario changed in code is checked again when it is prepared
    let (mut sc, _) = scenario::load("paper-s1").unwrap();
    sc.metrics.record_rate = 0.0;
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let e = Prepared::new(robot.clone(), &sc, None).err().unwrap();
    assert!(e.to_string().contains("metrics.record_rate"), "{e}");
    // the reference table refuses settings that would divide by zero
    use pkm_sim::reference::{ReferenceError, ReferenceTable, TrajectoryChecks};
    use pkm_sim::trajectory::T2;
    for (ts, steps) in [(0.0, 10), (f64::NAN, 10), (1e-3, 0)] {
        let e = ReferenceTable::build(&robot, &T2::default(), ts, steps, &TrajectoryChecks::default()).unwrap_err();
        assert!(matches!(e, ReferenceError::Settings { .. }), "{e}");
    }
}

#[test]
fn a_series_kept_in_memory_is_the_csv_series() {
    use pkm_sim::run::RunControl;
    let (mut sc, _) = scenario::load("paper-s1").unwrap();
    sc.duration = 0.2;
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let p = Prepared::new(robot, &sc, None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("s.csv");
    let control = RunControl {
        series: Some(&csv),
        keep_series: true,
        ..RunControl::default()
    };
    let r = p
        .run_with("Adaptive TSM", &sc.controllers["Adaptive TSM"], &control)
        .unwrap();
    let d = r.series_data.unwrap();
    assert_eq!(d.len() as u64, r.metrics.unwrap().samples);
    let text = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for (row, line) in text.lines().skip(1).enumerate() {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
        assert_eq!(v[col("t")], d.t[row]);
        assert_eq!(v[col("q3")], d.q[row * 4 + 2]);
        assert_eq!(v[col("qd2")], d.q_des[row * 4 + 1]);
        assert_eq!(v[col("X_alpha")], d.x[row * 4 + 3]);
        assert_eq!(v[col("Xd_z")], d.x_des[row * 4 + 2]);
        assert_eq!(v[col("tau4")], d.tau[row * 4 + 3]);
        assert_eq!(v[col("theta_m_p")], d.theta.as_ref().unwrap()[row * 4]);
    }
}
