//! The `pkm` command end to end: model queries, scenario printing, simulate and reproduce,
//! error messages and exit codes.

use std::process::{Command, Output};

use pkm_testkit::markdown::check_tables;

fn pkm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(args)
        .output()
        .expect("pkm runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn arr(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn model_ik_and_fk_json_match_the_spec_vector() {
    let o = pkm(&["model", "ik", "--pose", "0.05,-0.08,-0.55,0.7", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let q = arr(&j["q"]);
    for (a, b) in q.iter().zip([0.415480205, 0.549727071, 0.674354962, 0.094479633]) {
        assert!((a - b).abs() < 1e-9);
    }
    let o = pkm(&[
        "model",
        "fk",
        "--joints",
        "0.505799303,0.334550580,0.505799303,0.334550580",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let x = arr(&j["X"]);
    assert!(x[0].abs() < 1e-8 && x[1].abs() < 1e-8 && (x[2] + 0.55).abs() < 1e-8 && x[3].abs() < 1e-7);
}

#[test]
fn model_dynamics_json_has_every_key_and_the_check_values() {
    let o = pkm(&[
        "model",
        "dynamics",
        "--pose",
        "0.05,-0.08,-0.55,0.7",
        "--velocities",
        "0.3,-0.2,0.5,0.1",
        "--accelerations",
        "10,-5,3,2",
        "--torques",
        "0,0,0,0",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert_eq!(out.lines().count(), 1, "one JSON object on one line");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    for key in [
        "q",
        "X",
        "Jdot_qd",
        "M",
        "C_qd",
        "G",
        "Y",
        "theta",
        "tau_nominal",
        "M_plant",
        "h_plant",
        "tau_plant",
        "qdd_plant",
    ] {
        assert!(j.get(key).is_some(), "missing {key}");
    }
    for (a, b) in arr(&j["tau_nominal"])
        .iter()
        .zip([-0.823466413, -1.286531021, -0.971810255, -1.315605766])
    {
        assert!((a - b).abs() < 1e-9);
    }
    for (a, b) in arr(&j["tau_plant"])
        .iter()
        .zip([-0.836149857, -1.273923861, -0.961726599, -1.326800703])
    {
        assert!((a - b).abs() < 1e-9);
    }
    assert_eq!(j["M"].as_array().unwrap().len(), 4);
    assert_eq!(j["Y"].as_array().unwrap()[0].as_array().unwrap().len(), 4);
    let o = pkm(&["model", "jacobian", "--robot", "delta", "--pose", "0,0,-0.2", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["J"].as_array().unwrap().len(), 3);
    assert!(j["cond_J"].as_f64().unwrap() >= 1.0);
}

#[test]
fn bad_vectors_and_unreachable_poses_exit_2_with_one_line() {
    for args in [
        vec!["model", "ik", "--pose", "0.1,0.2"],
        vec!["model", "ik", "--pose", "0.1,abc,-0.5,0"],
        vec!["model", "ik", "--pose", "0,0,-2,0"],
        vec!["model", "dynamics", "--joints", "0.5,0.3,0.5"],
        vec!["model", "ik", "--robot", "no-such-robot.toml", "--pose", "0,0,-0.55,0"],
    ] {
        let o = pkm(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: {e}");
        assert!(e.starts_with("error: "), "{e}");
    }
    let e = stderr(&pkm(&["model", "ik", "--pose", "0,0,-2,0"]));
    assert!(e.contains("leg") && e.contains("cannot reach"), "{e}");
}

#[test]
fn scenario_show_prints_a_file_that_simulate_accepts() {
    let o = pkm(&["scenario", "show", "paper-s1"]);
    assert!(o.status.success());
    let text = stdout(&o);
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("mine.toml");
    // edit the copy: a short run with two controllers
    std::fs::write(&f, text.replace("duration = 100.0", "duration = 0.2")).unwrap();
    let out = dir.path().join("run");
    let o = pkm(&[
        "simulate",
        f.to_str().unwrap(),
        "--controller",
        "tsm",
        "--controller",
        "Adaptive TSM",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["runs"].as_array().unwrap().len(), 2);
    assert_eq!(j["all_completed"], true);
    for f in [
        "summary.json",
        "tables.md",
        "report.md",
        "scenario.toml",
        "series-tsm.csv",
        "series-adaptive-tsm.csv",
        "cartesian-errors.png",
        "cartesian-errors.svg",
        "torques.png",
        "joint-errors.svg",
    ] {
        assert!(out.join(f).exists(), "missing {f}");
    }
    // never overwrite an existing run directory
    let o = pkm(&[
        "simulate",
        f.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
    // bad values name the file and the line
    std::fs::write(&f, text.replace("counts_per_rev = 1280000.0", "counts_per_rev = -1.0")).unwrap();
    let o = pkm(&[
        "simulate",
        f.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("mine.toml:") && e.contains("sensors.counts_per_rev") && e.contains("-1"),
        "{e}"
    );
}

#[test]
fn a_diverging_run_is_reported_keeps_partial_logs_and_exits_1() {
    let text = stdout(&pkm(&["scenario", "show", "paper-s1"]));
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("push.toml");
    // a PD with zero gains: nothing holds the arms up against gravity
    assert!(text.contains("[controllers.PD]\ncontroller = \"pd\"\n"));
    let text = text.replace("duration = 100.0", "duration = 1.0").replace(
        "[controllers.PD]\ncontroller = \"pd\"\n",
        "[controllers.PD]\ncontroller = \"pd\"\nkp = 0.0\nkd = 0.0\n",
    );
    std::fs::write(&f, text).unwrap();
    let out = dir.path().join("run");
    let o = pkm(&[
        "simulate",
        f.to_str().unwrap(),
        "--controller",
        "pd",
        "--controller",
        "tsm",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let runs = j["runs"].as_array().unwrap();
    let pd = runs.iter().find(|r| r["controller"] == "pd").unwrap();
    assert_eq!(pd["status"]["status"], "diverged");
    assert!(pd["status"]["t"].as_f64().unwrap() < 1.0);
    assert_eq!(pd["partial"], true);
    assert!(out.join("series-pd.partial.csv").exists());
    // the other run went on
    let tsm = runs.iter().find(|r| r["controller"] == "tsm").unwrap();
    assert_eq!(tsm["steps"], 10000);
    assert!(stderr(&o).contains("diverged at t ="), "{}", stderr(&o));
}

#[test]
fn reproduce_prints_both_tables_and_writes_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("repro");
    let o = pkm(&[
        "reproduce",
        "--duration",
        "0.3",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = stdout(&o);
    assert!(s.contains("Table III") && s.contains("Table IV"), "{s}");
    assert!(s.contains("| RMSE_c [mm] |") && s.contains("Improvement"));
    for sc in ["paper-s1", "paper-s2"] {
        let d = out.join(sc);
        for f in [
            "report.md",
            "summary.json",
            "tables.md",
            "cartesian-errors.png",
            "torques.png",
            "estimates-adaptive-tsm.png",
            "joint-errors.png",
        ] {
            assert!(d.join(f).exists(), "{sc}: missing {f}");
        }
        let md = std::fs::read_to_string(d.join("report.md")).unwrap();
        assert!(md.contains("![") && md.contains("cartesian-errors.png"));
        let tables = std::fs::read_to_string(d.join("tables.md")).unwrap();
        for (what, text) in [("report.md", &md), ("tables.md", &tables)] {
            let n = check_tables(text).unwrap_or_else(|e| panic!("{sc}/{what}: {e}\n{text}"));
            assert!(n >= 5, "{sc}/{what}: {n} tables");
        }
        // shortened: no comparison with the paper's 100 s, no paper figure numbers
        assert!(md.contains("No comparison: the paper's Table"), "{md}");
        // the default series: a row every 20 ms (50 Hz), the metrics from every 1 kHz sample
        let series = std::fs::read_to_string(d.join("series-tsm.csv")).unwrap();
        let t: Vec<f64> = series
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap().parse().unwrap())
            .collect();
        assert_eq!(&t[..3], &[0.0, 0.02, 0.04], "{sc}");
        assert_eq!(t.len(), 15, "{sc}: 0.3 s at 50 Hz");
    }
    let root = std::fs::read_to_string(out.join("report.md")).unwrap();
    check_tables(&root).unwrap_or_else(|e| panic!("report.md: {e}\n{root}"));
    assert!(root.contains("a row every 20 ms (50 Hz)"), "{root}");
}

#[test]
fn the_series_rate_is_an_option_checked_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bad");
    let o = pkm(&[
        "simulate",
        "paper-s1",
        "--controller",
        "PD",
        "--duration",
        "0.1",
        "--series-rate",
        "300",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(
            "--series-rate: series rate 300 Hz: allowed a rate that divides scenario paper-s1's record rate of 1000 Hz"
        ),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists(), "bad input leaves nothing behind");
    let out = dir.path().join("none");
    let o = pkm(&[
        "simulate",
        "paper-s1",
        "--controller",
        "PD",
        "--duration",
        "0.1",
        "--no-series",
        "--replay",
        "none",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("summary.json").is_file() && !out.join("series-pd.csv").exists());
    let out = dir.path().join("100hz");
    let o = pkm(&[
        "simulate",
        "paper-s1",
        "--controller",
        "PD",
        "--duration",
        "0.1",
        "--series-rate",
        "100",
        "--replay",
        "none",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = std::fs::read_to_string(out.join("series-pd.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows, 1 + 10, "0.1 s at 100 Hz");
}
