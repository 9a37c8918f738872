//! SIGTERM at any moment of `pkm simulate`: from right after the exec, through the start-up
//! (arguments, scenario, trajectory table), the run loops and the writing of the outputs.
//! Every time the command exits 130, leaves no `*.tmp` file, and either made no run directory
//! (the signal came before it) or wrote `summary.json` saying what was interrupted.
//!
//! The child starts with SIGTERM blocked, as a supervisor that wants no start-up window would
//! start it: a signal sent before `main` installed its handler stays pending until the handler
//! is in place, so that even the first microseconds are covered. What is asserted never depends
//! on when the signal landed, only on what the command did with it.
#![cfg(unix)]
#![allow(unsafe_code)]

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

fn spawn(out: &Path, duration: &str) -> Child {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_pkm"));
    cmd.args([
        "simulate",
        "paper-s1",
        "--controller",
        "TSM",
        "--duration",
        duration,
        "--quiet",
        "--out",
    ])
    .arg(out)
    .stdout(Stdio::null())
    .stderr(Stdio::piped());
    // SAFETY: the closure runs in the forked child before exec and calls only
    // async-signal-safe functions (sigemptyset, sigaddset, sigprocmask) on a local set.
    unsafe {
        cmd.pre_exec(|| {
            let mut set: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut set);
            libc::sigaddset(&mut set, libc::SIGTERM);
            libc::sigprocmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
            Ok(())
        });
    }
    cmd.spawn().expect("pkm starts")
}

fn term(child: &Child) {
    // SAFETY: kill(2) with the pid of our own child, not yet waited for (so not reused).
    let r = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(r, 0, "kill failed");
}

/// Waits for the child, bounded: a command that ignores the signal fails the test.
fn wait(child: &mut Child) -> (ExitStatus, String) {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            return (status, err);
        }
        if start.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("pkm did not stop within 120 s of SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn files(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.filter_map(|e| e.ok()) {
            let p = e.path();
            if p.is_dir() {
                out.extend(files(&p));
            } else {
                out.push(p.display().to_string());
            }
        }
    }
    out
}

/// What every signalled run must satisfy; returns the statuses of its runs (empty without a
/// run directory).
fn check(what: &str, out: &Path, status: ExitStatus, err: &str) -> Vec<String> {
    // a machine fast enough to finish the run before the signal: a completed run, nothing lost
    let finished_first = status.code() == Some(0) && out.join("summary.json").exists();
    if !finished_first {
        assert_eq!(status.code(), Some(130), "{what}: {status:?}, stderr: {err}");
    }
    let names = files(out);
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{what}: {names:?}");
    if !out.exists() {
        return Vec::new();
    }
    let summary = out.join("summary.json");
    assert!(
        summary.exists(),
        "{what}: a run directory without summary.json: {names:?}"
    );
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert!(!out.join(".pkm-run-in-progress").exists(), "{what}: claim left");
    let statuses: Vec<String> = j["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["status_text"].as_str().unwrap().to_string())
        .collect();
    for s in &statuses {
        // interrupted while running, before it began, or (a signal that came while the
        // outputs were written) after it completed
        assert!(
            s.starts_with("interrupted at t = ") || s.starts_with("not started") || s == "completed",
            "{what}: {s}"
        );
    }
    assert_eq!(
        j["interrupted"].as_bool().unwrap(),
        statuses.iter().any(|s| s != "completed"),
        "{what}: {statuses:?}"
    );
    statuses
}

#[test]
fn sigterm_at_any_moment_of_start_up_and_run_exits_130_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    // the start-up: from right after the exec to well into the run
    for (i, ms) in [0u64, 1, 2, 3, 5, 8, 13, 20, 35, 60, 100, 200, 400, 800, 1500]
        .into_iter()
        .enumerate()
    {
        let out = dir.path().join(format!("start-{i}"));
        let mut child = spawn(&out, "100");
        std::thread::sleep(Duration::from_millis(ms));
        term(&child);
        let (status, err) = wait(&mut child);
        check(&format!("TERM {ms} ms after the start"), &out, status, &err);
    }
    // the run: from the moment its series file exists
    let mut interrupted_runs = 0;
    for (i, ms) in [0u64, 1, 10, 50].into_iter().enumerate() {
        let out = dir.path().join(format!("run-{i}"));
        let mut child = spawn(&out, "30");
        let start = Instant::now();
        while !files(&out).iter().any(|n| n.ends_with(".csv.tmp")) {
            if let Some(status) = child.try_wait().unwrap() {
                panic!("pkm ended before its run began: {status:?}");
            }
            assert!(start.elapsed() < Duration::from_secs(120), "the run never started");
            std::thread::sleep(Duration::from_millis(2));
        }
        std::thread::sleep(Duration::from_millis(ms));
        term(&child);
        let (status, err) = wait(&mut child);
        let statuses = check(&format!("TERM {ms} ms into the run"), &out, status, &err);
        assert_eq!(statuses.len(), 1);
        interrupted_runs += statuses[0].starts_with("interrupted at t = ") as usize;
        let names = files(&out);
        assert!(names.iter().any(|n| n.ends_with("series-tsm.partial.csv")), "{names:?}");
    }
    // 30 s of simulated time take far longer than 50 ms: every run was caught running
    assert_eq!(interrupted_runs, 4);
}
