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
    // nothing wrong with this log: no offset stands out, Θ usable
    assert_eq!(json["identification"]["usable"], true, "{}", stderr(&o));
    assert!(json["identification"]["detected_offsets"]
        .as_array()
        .unwrap()
        .is_empty());
    let floats =
        |v: &serde_json::Value| -> Vec<f64> { v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect() };
    let clean_offsets = floats(&json["identification"]["offsets_of_that_fit"]);
    let clean_with = floats(&json["identification"]["theta_with_offsets"]);
    // a second identification into the same directory is refused, the first kept
    let o = pkm(&["identify", path(&log), "--out", path(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));

    // the same log with a constant 0.5 N·m bias on joint 1's torque (a current sensor's
    // offset): Θ moves with the offsets, and that is reported
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let col = header.split(',').position(|c| c == "tau1").unwrap();
    let mut biased = format!("{header}\n");
    for l in lines {
        let mut f: Vec<String> = l.split(',').map(String::from).collect();
        f[col] = format!("{}", f[col].parse::<f64>().unwrap() + 0.5);
        biased += &f.join(",");
        biased.push('\n');
    }
    let bdir = dir.path().join("biased");
    std::fs::create_dir(&bdir).unwrap();
    let blog = bdir.join("log.csv");
    std::fs::write(&blog, biased).unwrap();
    let bout = dir.path().join("identify-biased");
    let o = pkm(&[
        "identify",
        path(&blog),
        "--torque-delay",
        "0.00015",
        "--no-plots",
        "--out",
        path(&bout),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("warning: Θ depends on torque offsets"), "{e}");
    assert!(e.contains("m_a_r_Ga moves +"), "{e}");
    // with --offsets the bias is identified and Θ is that of the unbiased log
    let oout = dir.path().join("identify-offsets");
    let o = pkm(&[
        "identify",
        path(&blog),
        "--torque-delay",
        "0.00015",
        "--offsets",
        "--no-plots",
        "--json",
        "--out",
        path(&oout),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let off: Vec<f64> = j["identification"]["offsets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    // the bias is identified: 0.5 N·m more on joint 1 than the clean log's offsets (which
    // absorb what the model cannot represent), and Θ is the clean log's with offsets
    assert!(
        (off[0] - clean_offsets[0] - 0.5).abs() < 1e-3,
        "{off:?} vs {clean_offsets:?}"
    );
    for i in 1..4 {
        assert!((off[i] - clean_offsets[i]).abs() < 1e-3, "{off:?} vs {clean_offsets:?}");
    }
    assert_eq!(j["identification"]["usable"], true);
    for jj in 0..4 {
        let t = j["identification"]["theta"][jj].as_f64().unwrap();
        assert!(
            (t - clean_with[jj]).abs() < 1e-3 * clean_with[jj].abs(),
            "Θ[{jj}] {t} vs {}",
            clean_with[jj]
        );
    }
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
fn a_log_of_the_robot_at_rest_is_refused_saying_why_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let log = plain_log(dir.path());
    let out = dir.path().join("id");
    let o = pkm(&["identify", path(&log), "--out", path(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(
        e.contains("log.csv: the log does not excite the robot's dynamics, nothing can be identified from it: the joints move at "),
        "{e}"
    );
    assert!(!out.exists());
    // the same with a byte order mark before the header (what some spreadsheets write): the
    // header is read, the refusal is the same
    let text = std::fs::read_to_string(&log).unwrap();
    let bom = dir.path().join("bom.csv");
    std::fs::write(&bom, format!("\u{feff}{text}")).unwrap();
    let o = pkm(&["identify", path(&bom), "--out", path(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("does not excite"), "{}", stderr(&o));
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
    // a torque delay longer than the trimmed end of the log
    let o = pkm(&[
        "identify",
        path(&log),
        "--torque-delay",
        "11",
        "--out",
        path(&dir.path().join("e")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--torque-delay: 11 (allowed: 0 to 0.15 s, the time dropped at each end of the log"),
        "{}",
        stderr(&o)
    );
    let o = pkm(&["identify", path(&dir.path().join("none.csv"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("none.csv: cannot read the log"), "{}", stderr(&o));
}
