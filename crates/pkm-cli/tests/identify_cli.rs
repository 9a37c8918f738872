//! `pkm identify` end to end: a simulated excitation identified into a snippet that a
//! scenario accepts, a plain log, and the one-line errors with their exit code.

use std::path::Path;
use std::process::{Command, Output};

fn pkm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(args)
        .output()
        .expect("pkm runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn an_excitation_run_is_identified_into_a_snippet_that_runs_tsm_with_the_estimates() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("excitation");
    let o = pkm(&[
        "simulate",
        "excitation",
        "--duration",
        "5",
        "--out",
        path(&run),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("identify");
    let log = run.join("series-tsm.csv");
    let o = pkm(&["identify", path(&log), "--out", path(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("best fit to the plant"), "{stdout}");
    for f in [
        "identified.toml",
        "identification.json",
        "report.md",
        "fit.png",
        "prediction.svg",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("identification.json")).unwrap()).unwrap();
    let theta: Vec<f64> = json["identification"]["theta"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    // the torque delay came from the run's scenario.toml: (1 + ½) / 10 kHz
    assert!((json["context"]["preprocessing"]["torque_delay_s"].as_f64().unwrap() - 1.5e-4).abs() < 1e-12);
    // the estimates are those of the best fit to the simulated plant, within 2 % of the
    // plant's values (with the payload on plate part A, which the nominal model cannot
    // represent, the best fit's I_a is a small compromise value)
    let (eq, best) = (&json["context"]["comparisons"][0], &json["context"]["comparisons"][1]);
    assert_eq!(eq["label"], "plant (equivalent)");
    assert_eq!(best["label"], "best fit to the plant");
    for j in [0, 2, 3] {
        let b = best["theta"][j].as_f64().unwrap();
        let scale = eq["theta"][j].as_f64().unwrap();
        assert!(
            (theta[j] - b).abs() < 0.02 * scale,
            "Θ[{j}] {} vs best fit {b}",
            theta[j]
        );
    }
    // the snippet appended to a scenario adds TSM with exactly these parameters
    let snippet = std::fs::read_to_string(out.join("identified.toml")).unwrap();
    let text = format!("{}\n{snippet}", pkm_sim::scenario::builtin_text("paper-s2").unwrap());
    let sc = pkm_sim::scenario::load_str(&text, "paper-s2 + identified.toml").unwrap();
    match &sc.controllers["TSM (identified)"] {
        pkm_control::ControllerConfig::Tsm(g) => {
            let t = g.theta.unwrap();
            for j in 0..4 {
                assert!((t[j] - theta[j]).abs() <= 1e-5 * theta[j].abs(), "{t:?} vs {theta:?}");
            }
        }
        other => panic!("not TSM: {other:?}"),
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    pkm_testkit::markdown::check_tables(&report).unwrap_or_else(|e| panic!("{e}\n{report}"));
    assert!(report.contains("Condition number of the weighted, column-normalized regressor"));
    assert!(report.contains("![Torques on the held-out samples: measured vs predicted](prediction.png)"));
    // a second identification into the same directory is refused, the first kept
    let o = pkm(&["identify", path(&log), "--out", path(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
}

fn plain_log(dir: &Path) -> std::path::PathBuf {
    // a robot at rest at its home pose: torques are gravity alone
    let mut csv = String::from("# my robot\nt,q1,q2,q3,q4,tau1,tau2,tau3,tau4\n");
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        csv += &format!("{t},0.5058,0.3346,0.5058,0.3346,-1.9,-2.1,-1.9,-2.1\n");
    }
    let p = dir.join("log.csv");
    std::fs::write(&p, csv).unwrap();
    p
}

#[test]
fn a_plain_log_without_motion_names_what_it_cannot_identify() {
    let dir = tempfile::tempdir().unwrap();
    let log = plain_log(dir.path());
    let out = dir.path().join("id");
    let o = pkm(&[
        "identify",
        path(&log),
        "--out",
        path(&out),
        "--json",
        "--no-plots",
        "--friction",
        "none",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let id = &json["identification"];
    assert!(!id["unidentifiable"].as_array().unwrap().is_empty());
    assert!(
        stderr(&o).contains("warning: not identifiable from this log"),
        "{}",
        stderr(&o)
    );
    assert_eq!(json["context"]["preprocessing"]["torque_delay_s"].as_f64(), Some(0.0));
    assert!(json["context"]["comparisons"].as_array().unwrap().is_empty());
    assert!(!out.join("fit.png").exists());
}

#[test]
fn bad_logs_and_settings_exit_2_with_one_line_naming_the_place() {
    let dir = tempfile::tempdir().unwrap();
    let log = plain_log(dir.path());
    let text = std::fs::read_to_string(&log)
        .unwrap()
        .replacen("0.3346,-1.9", "0.3346,-1.9e", 1);
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, text).unwrap();
    let o = pkm(&["identify", path(&bad), "--out", path(&dir.path().join("a"))]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(
        e.contains("bad.csv:3: column 6 `tau1`: `-1.9e` (allowed: a finite number)"),
        "{e}"
    );
    let o = pkm(&[
        "identify",
        path(&log),
        "--cutoff",
        "600",
        "--out",
        path(&dir.path().join("b")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--cutoff: 600 (allowed: 0 < cut-off < 450 Hz"),
        "{}",
        stderr(&o)
    );
    let o = pkm(&[
        "identify",
        path(&log),
        "--holdout",
        "0.95",
        "--out",
        path(&dir.path().join("c")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--holdout: 0.95 (allowed: a fraction from 0 to 0.9)"),
        "{}",
        stderr(&o)
    );
    let o = pkm(&[
        "identify",
        path(&log),
        "--robot",
        "delta",
        "--out",
        path(&dir.path().join("d")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("log.csv:2: column 5 `q4`: a joint the robot does not have"),
        "{}",
        stderr(&o)
    );
    let o = pkm(&["identify", path(&dir.path().join("none.csv"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("none.csv: cannot read the log"), "{}", stderr(&o));
}
