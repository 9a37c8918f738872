//! `--replay none|html` on `pkm simulate` and `pkm reproduce`.

use std::process::{Command, Output};

fn pkm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(args)
        .output()
        .expect("pkm runs")
}

#[test]
fn replay_switch_writes_or_skips_the_page() {
    let dir = tempfile::tempdir().unwrap();
    let with = dir.path().join("with");
    let o = pkm(&[
        "simulate",
        "paper-s1",
        "--duration",
        "0.05",
        "--controller",
        "pd",
        "--quiet",
        "--out",
        with.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(with.join("replay.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>") && html.contains("id=\"pkm-replay-data\""));
    assert!(std::fs::read_to_string(with.join("report.md"))
        .unwrap()
        .contains("(replay.html)"));

    let without = dir.path().join("without");
    let o = pkm(&[
        "simulate",
        "paper-s1",
        "--duration",
        "0.05",
        "--controller",
        "pd",
        "--quiet",
        "--replay",
        "none",
        "--out",
        without.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(without.join("summary.json").exists() && !without.join("replay.html").exists());

    let repro = dir.path().join("repro");
    let o = pkm(&[
        "reproduce",
        "--duration",
        "0.05",
        "--controller",
        "pd",
        "--quiet",
        "--replay",
        "none",
        "--out",
        repro.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(repro.join("paper-s1/summary.json").exists() && !repro.join("paper-s1/replay.html").exists());

    let o = pkm(&["simulate", "paper-s1", "--replay", "svg"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--replay") && err.contains("svg") && err.contains("html"),
        "{err}"
    );
}
