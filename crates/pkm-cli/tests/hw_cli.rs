//! `pkm hw check`: the example hardware file passes, a bad one is a located error, exit 2.

use std::process::Command;

fn pkm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pkm"))
}

fn example() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/hw/veloce-example.toml")
}

#[test]
fn the_example_hardware_file_checks() {
    let o = pkm().args(["hw", "check"]).arg(example()).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("4 axes"), "{s}");
    assert!(s.contains("the drives' sync-manager watchdog 100 ms"), "{s}");
    assert!(s.contains("q4: position 3 (vendor 0x504b4d00"), "{s}");
}

#[test]
fn a_bad_hardware_file_is_exit_2_with_a_located_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(example()).unwrap();
    let bad = dir.path().join("HW.toml");
    std::fs::write(&bad, text.replacen("torque_limit = 20.0", "torque_limit = 0.0", 1)).unwrap();
    let o = pkm().args(["hw", "check"]).arg(&bad).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("HW.toml:24: invalid value for `axis[0].torque_limit`: 0 (allowed:"),
        "{e}"
    );
    assert_eq!(e.trim_end().lines().count(), 1, "{e}");
    // a missing file
    let o = pkm().args(["hw", "check", "/nonexistent/HW.toml"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn ethercat_plants_need_a_hardware_file_and_an_interface_name() {
    let o = pkm()
        .args([
            "rt",
            "--scenario",
            "paper-s1",
            "--controller",
            "Adaptive TSM",
            "--plant",
            "ethercat://lo",
        ])
        .args(["--duration", "0.01", "--no-rt", "--quiet"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--plant ethercat://lo needs --hw HW.toml"), "{e}");
    let o = pkm()
        .args(["hw", "status", "--plant", "udp://127.0.0.1:1", "--hw"])
        .arg(example())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("allowed `ethercat://IFACE`"), "{e}");
}
