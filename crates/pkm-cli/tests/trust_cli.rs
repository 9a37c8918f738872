//! The command line at its edges: an interrupted run keeps its results and exits 130, a failed
//! write exits 1 with the OS error in words, bad input exits 2 and leaves no directory behind,
//! default directories never collide, a run directory reproduces its summary, and
//! `pkm scenario check` says what a run will be without running it.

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

fn scenario_text() -> String {
    let o = pkm_in(Path::new("."), &["scenario", "show", "paper-s1"]);
    stdout(&o)
}

#[cfg(unix)]
#[test]
fn ctrl_c_stops_the_runs_keeps_what_they_recorded_and_exits_130() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(["simulate", "paper-s1", "--quiet", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // wait until the runs are writing their series (no timing is asserted: only the order)
    let start = Instant::now();
    while !std::fs::read_dir(&out)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .any(|e| e.file_name().to_string_lossy().ends_with(".csv.tmp"))
        })
        .unwrap_or(false)
    {
        assert!(start.elapsed() < Duration::from_secs(300), "the run never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(j["interrupted"], true);
    let statuses: Vec<String> = j["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["status"]["status"].as_str().unwrap().to_string())
        .collect();
    assert!(statuses.iter().any(|s| s == "interrupted"), "{statuses:?}");
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
    assert!(names.iter().any(|n| n.ends_with(".partial.csv")), "{names:?}");
    for f in ["tables.md", "report.md", "cartesian-errors.png", "timing.json"] {
        assert!(names.iter().any(|n| n == f), "missing {f}: {names:?}");
    }
    assert!(std::fs::read_to_string(out.join("tables.md"))
        .unwrap()
        .contains("interrupted at t ="));
}

#[test]
fn bad_input_exits_2_and_leaves_no_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let text = scenario_text();
    let f = dir.path().join("bad.toml");
    for bad in [
        text.replace("k2 = 35.0", "k2 = -35.0"),
        text.replace("[controllers.PID]", "[controllers.pd]"),
        text.replace(
            "[plant.friction]",
            "[plant.disturbance]\nconstant = [1.0, 1.0, 1.0, 1.0]\nfrequency_hz = nan\n\n[plant.friction]",
        ),
        text.replace("zoom = [85.0, 90.0]", "zoom = [85.0, 90.0, 95.0]"),
    ] {
        std::fs::write(&f, &bad).unwrap();
        let o = pkm_in(dir.path(), &["simulate", "bad.toml", "--quiet", "--out", "given"]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let e = stderr(&o);
        assert!(e.starts_with("error: bad.toml:"), "{e}");
        assert_eq!(e.trim_end().lines().count(), 1, "{e}");
        assert!(!dir.path().join("given").exists(), "a directory was made for bad input");
        let o = pkm_in(dir.path(), &["simulate", "bad.toml", "--quiet"]);
        assert_eq!(o.status.code(), Some(2));
        assert!(
            !dir.path().join("runs").exists(),
            "a default directory was made for bad input"
        );
    }
}

#[test]
fn default_run_directories_never_collide() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "simulate",
        "paper-s1",
        "--duration",
        "0.05",
        "--controller",
        "pd",
        "--quiet",
    ];
    let a = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .current_dir(dir.path())
        .args(args)
        .output()
        .unwrap();
    let b = pkm_in(dir.path(), &args);
    assert!(a.status.success(), "{}", stderr(&a));
    assert!(b.status.success(), "{}", stderr(&b));
    let runs: Vec<_> = std::fs::read_dir(dir.path().join("runs")).unwrap().collect();
    assert_eq!(runs.len(), 2);
}

#[test]
fn a_run_directory_reproduces_its_summary_from_anywhere() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    std::fs::create_dir(&src).unwrap();
    // a robot file and a CSV trajectory, both relative to the scenario
    let robot = stdout(&pkm_in(dir.path(), &["robot", "show", "veloce"]));
    std::fs::write(src.join("my-robot.toml"), robot.replace("0.541", "0.55")).unwrap();
    let mut csv = String::from("t,x,y,z,alpha\n");
    for k in 0..=20 {
        let t = k as f64 * 0.05;
        let s = (std::f64::consts::PI * t).sin();
        csv.push_str(&format!(
            "{t},{},{},-0.55,{}\n",
            0.02 * s * s,
            0.01 * s * s,
            0.1 * s * s
        ));
    }
    std::fs::write(src.join("path.csv"), csv).unwrap();
    let text = scenario_text()
        .replace("robot = \"veloce\"", "robot = \"my-robot.toml\"")
        .replace(
            "kind = \"t2\"\na = 0.1\nb = 0.1\nc = 0.025\nz0 = -0.55\nalpha_amp_deg = 45.0\nfrequency_hz = 1.0\nramp = 2.0",
            "kind = \"csv\"\npath = \"path.csv\"",
        );
    assert!(text.contains("path.csv"));
    std::fs::write(src.join("s.toml"), text).unwrap();
    let first = dir.path().join("first");
    let o = pkm_in(
        dir.path(),
        &[
            "simulate",
            "src/s.toml",
            "--duration",
            "0.3",
            "--controller",
            "TSM",
            "--controller",
            "Adaptive TSM",
            "--quiet",
            "--out",
            first.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // from another working directory, with the source files gone
    std::fs::remove_dir_all(&src).unwrap();
    let elsewhere = tempfile::tempdir().unwrap();
    let second = dir.path().join("second");
    let o = pkm_in(
        elsewhere.path(),
        &[
            "simulate",
            first.join("scenario.toml").to_str().unwrap(),
            "--quiet",
            "--out",
            second.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let a = std::fs::read(first.join("summary.json")).unwrap();
    let b = std::fs::read(second.join("summary.json")).unwrap();
    assert!(a == b, "summary.json differs between the run and its rerun");
}

#[test]
fn scenario_check_says_what_a_run_will_be_without_running_it() {
    let dir = tempfile::tempdir().unwrap();
    let o = pkm_in(dir.path(), &["scenario", "check", "paper-s1", "--no-trial"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = stdout(&o);
    assert!(s.contains("paper-s1: valid."), "{s}");
    assert!(s.contains("1000000 control steps per run"), "{s}");
    assert!(s.contains("series-adaptive-tsm.csv: 78 MB"), "{s}");
    assert!(!dir.path().join("runs").exists(), "check ran something");
    // a very long run: its size is said before anything is written
    let o = pkm_in(
        dir.path(),
        &["scenario", "check", "paper-s1", "--duration", "90000", "--no-trial"],
    );
    let s = stdout(&o);
    assert!(s.contains("warning: more than 2.0 GB"), "{s}");
    // with the trial runs, a run time
    let o = pkm_in(
        dir.path(),
        &[
            "scenario",
            "check",
            "paper-s1",
            "--controller",
            "pd",
            "--duration",
            "2",
            "--json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!(j[0]["step_cost_us"][0].as_f64().unwrap() > 0.0);
    assert_eq!(j[0]["steps"], 20000);
    // and bad input is exit 2, as for simulate
    let f = dir.path().join("bad.toml");
    std::fs::write(&f, scenario_text().replace("k1 = 1000.0", "k1 = -1.0")).unwrap();
    let o = pkm_in(dir.path(), &["scenario", "check", "bad.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("controllers.TSM.k1"), "{}", stderr(&o));
}

/// A full disk, as a 1 MB tmpfs; needs the right to mount (root). Without it the test says it
/// is skipped.
#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_exits_1_with_the_os_error_in_words_and_keeps_what_was_written() {
    let dir = tempfile::tempdir().unwrap();
    let mnt = dir.path().join("small");
    std::fs::create_dir(&mnt).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
        .arg(&mnt)
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !mounted {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    }
    struct Unmount<'a>(&'a Path);
    impl Drop for Unmount<'_> {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg("-l").arg(self.0).status();
        }
    }
    let _guard = Unmount(&mnt);
    let out = mnt.join("run");
    let o = pkm_in(
        dir.path(),
        &[
            "simulate",
            "paper-s1",
            "--duration",
            "0.5",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("No space left on device"), "{e}");
    assert!(!e.contains("os error") && !e.contains("IoError"), "{e}");
    // no temporary file is left, what was written is readable
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
    if names.iter().any(|n| n == "summary.json") {
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        assert!(j["runs"].is_array());
    }
}

#[test]
fn a_closed_stdout_pipe_is_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        vec![
            "simulate",
            "paper-s1",
            "--duration",
            "0.05",
            "--controller",
            "pd",
            "--json",
            "--quiet",
            "--out",
            "run",
        ],
        vec!["scenario", "show", "paper-s1"],
        vec!["scenario", "check", "paper-s1", "--no-trial"],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pkm"))
            .current_dir(dir.path())
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take()); // the reader is gone before anything is written
        let o = child.wait_with_output().unwrap();
        let e = stderr(&o);
        assert!(!e.contains("panicked"), "{args:?}: {e}");
        assert_eq!(o.status.code(), Some(0), "{args:?}: {e}");
    }
}
