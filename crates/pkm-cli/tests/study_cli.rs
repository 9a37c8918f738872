//! `pkm sweep`, `pkm sweep merge` and `pkm tune` at the command line: bad specs exit 2 with
//! one located line and leave nothing behind, a finished study run again does nothing, shards
//! merge, Ctrl-C keeps what finished and exits 130.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn pkm_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pkm"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("pkm runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

const SPEC: &str = r#"name = "cli"
base = "paper-s1"
controllers = ["TSM", "Adaptive TSM"]
duration = 0.1

[[axis]]
key = "actuators.delay_samples"
values = [0, 1, 2]
"#;

#[test]
fn a_bad_spec_exits_2_with_one_located_line_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    for (bad, line) in [
        (SPEC.replace("values = [0, 1, 2]", "values = [0, 1, 99]"), 7),
        (SPEC.replace("actuators.delay_samples", "actuators.delay"), 7),
        (SPEC.replace("duration = 0.1", "duration = 0.1\nreplicatons = 2"), 5),
    ] {
        std::fs::write(dir.path().join("bad.toml"), &bad).unwrap();
        for args in [
            &["sweep", "bad.toml", "--quiet", "--out", "given"][..],
            &["sweep", "bad.toml", "--check"][..],
        ] {
            let o = pkm_in(dir.path(), args);
            assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
            let e = stderr(&o);
            assert!(e.starts_with(&format!("error: bad.toml:{line}")), "{e}");
            assert_eq!(e.trim_end().lines().count(), 1, "{e}");
            assert!(!dir.path().join("given").exists());
        }
    }
    let o = pkm_in(dir.path(), &["sweep", "nope.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope.toml"), "{}", stderr(&o));
    // a tuning spec is run by `pkm tune`, a study without [tune] is not
    std::fs::write(dir.path().join("ok.toml"), SPEC).unwrap();
    let o = pkm_in(dir.path(), &["tune", "ok.toml", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no [tune] table"), "{}", stderr(&o));
    let o = pkm_in(dir.path(), &["sweep", "ok.toml", "--shard", "3/2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--shard 3/2"), "{}", stderr(&o));
}

#[test]
fn a_study_runs_resumes_and_merges_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("s.toml"), SPEC).unwrap();
    let o = pkm_in(dir.path(), &["sweep", "s.toml", "--check"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("cli: valid. 3 points × 2 controllers"),
        "{}",
        stdout(&o)
    );
    assert!(!dir.path().join("runs").exists(), "--check runs nothing");
    let o = pkm_in(dir.path(), &["sweep", "s.toml", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("cli: 6 runs: 0 already done, 6 run now"),
        "{}",
        stderr(&o)
    );
    assert!(dir.path().join("runs/sweep-cli/results.csv").is_file());
    let report = std::fs::read_to_string(dir.path().join("runs/sweep-cli/report.md")).unwrap();
    pkm_testkit::markdown::check_tables(&report).unwrap_or_else(|e| panic!("{e}\n{report}"));
    let o = pkm_in(dir.path(), &["sweep", "s.toml", "--quiet"]);
    assert!(stderr(&o).contains("6 already done, 0 run now"), "{}", stderr(&o));
    for i in 1..=2 {
        let o = pkm_in(
            dir.path(),
            &["sweep", "s.toml", "--quiet", "--shard", &format!("{i}/2")],
        );
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    let o = pkm_in(
        dir.path(),
        &[
            "sweep",
            "merge",
            "runs/sweep-cli-shard-1-of-2",
            "runs/sweep-cli-shard-2-of-2",
            "--out",
            "merged",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("6 of 6 runs"), "{}", stdout(&o));
    assert_eq!(
        std::fs::read(dir.path().join("merged/report.md")).unwrap(),
        std::fs::read(dir.path().join("runs/sweep-cli/report.md")).unwrap()
    );
    // one shard alone is incomplete: written, and said, with exit code 1
    let o = pkm_in(
        dir.path(),
        &["sweep", "merge", "runs/sweep-cli-shard-1-of-2", "--out", "half"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("of 6 runs are missing"), "{}", stderr(&o));
}

#[cfg(unix)]
#[test]
fn ctrl_c_keeps_the_finished_runs_exits_130_and_the_same_command_finishes_the_study() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SPEC
        .replace("duration = 0.1", "duration = 20.0")
        .replace("values = [0, 1, 2]", "values = [0, 1, 2, 3, 4, 5, 6, 7]");
    std::fs::write(dir.path().join("s.toml"), spec).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .current_dir(dir.path())
        .args(["sweep", "s.toml", "--quiet", "--jobs", "1", "--out", "o"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // wait for the first finished run (only the order of events matters, not their timing)
    let stream = dir.path().join("o/runs.partial.csv");
    let start = Instant::now();
    while std::fs::read_to_string(&stream)
        .map(|t| t.lines().count() < 2)
        .unwrap_or(true)
    {
        assert!(start.elapsed() < Duration::from_secs(600), "no run finished");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let results = std::fs::read_to_string(dir.path().join("o/results.csv")).unwrap();
    let finished = results.lines().filter(|l| l.contains(",completed,")).count();
    assert!((1..16).contains(&finished), "{results}");
    // the same command does the rest
    let o = pkm_in(dir.path(), &["sweep", "s.toml", "--quiet", "--out", "o"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("{finished} already done")),
        "{}",
        stderr(&o)
    );
    let results = std::fs::read_to_string(dir.path().join("o/results.csv")).unwrap();
    assert_eq!(results.lines().filter(|l| l.contains(",completed,")).count(), 16);
    assert!(!dir.path().join("o/runs.partial.csv").exists());
}

#[test]
fn jobs_and_output_size_are_refused_by_the_check_as_by_the_run() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("s.toml"), SPEC).unwrap();
    for args in [
        &["sweep", "s.toml", "--quiet", "--jobs", "100000", "--out", "o"][..],
        &["sweep", "s.toml", "--check", "--jobs", "100000"][..],
    ] {
        let o = pkm_in(dir.path(), args);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains("--jobs 100000: at most"), "{}", stderr(&o));
    }
    let big = format!("{SPEC}\n[outputs]\nseries = true\nmax_gb = 0.0001\n");
    std::fs::write(dir.path().join("big.toml"), big).unwrap();
    for args in [
        &["sweep", "big.toml", "--check"][..],
        &["sweep", "big.toml", "--quiet", "--out", "o"][..],
    ] {
        let o = pkm_in(dir.path(), args);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains("outputs.max_gb"), "{}", stderr(&o));
    }
    assert!(!dir.path().join("o").exists());
}

const TUNE_SPEC: &str = r#"name = "tune-pd"
base = "paper-s1"
controllers = ["PD"]
duration = 0.2

[tune]
controller = "PD"
objective = "rmse_q_deg"
budget = 400
tolerance = 0.0

[[tune.gain]]
key = "kp"
low = 1000.0
high = 100000.0
"#;

#[cfg(unix)]
#[test]
fn a_tuning_killed_with_sigkill_does_not_block_the_next_one() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("t.toml"), TUNE_SPEC).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .current_dir(dir.path())
        .args(["tune", "t.toml", "--quiet", "--jobs", "1", "--out", "o"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // kill it once it holds its directory (the order of events matters, not their timing)
    let start = Instant::now();
    while !dir.path().join("o/.pkm-study.lock").exists() {
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "the tuning never claimed its directory"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !dir.path().join("o/tuned.toml").exists(),
        "killed before the end (400 runs)"
    );
    let small = TUNE_SPEC.replace("budget = 400", "budget = 3");
    std::fs::write(dir.path().join("t.toml"), small).unwrap();
    let o = pkm_in(dir.path(), &["tune", "t.toml", "--quiet", "--out", "o"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(dir.path().join("o/tuned.toml").is_file());
    // the default directory is runs/tune-NAME-…, with `tune-` once
    let o = pkm_in(dir.path(), &["tune", "t.toml", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let made: Vec<String> = std::fs::read_dir(dir.path().join("runs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(
        made.len() == 1 && made[0].starts_with("tune-pd-") && !made[0].starts_with("tune-tune-"),
        "{made:?}"
    );
}
