//! `pkm model` at the edges of the model: every printed number is finite, out-of-reach poses
//! and other assembly modes are errors in plain words, a missing robot file says so. Each case
//! is bad input: exit 2 with one line on stderr.

use std::process::{Command, Output};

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

/// Exit 2, nothing on stdout, one line on stderr; returns it.
fn bad_input(args: &[&str]) -> String {
    let o = pkm(args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {e}\n{}", stdout(&o));
    assert!(stdout(&o).is_empty(), "{args:?} printed {}", stdout(&o));
    assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: {e}");
    assert!(e.starts_with("error: "), "{e}");
    e
}

#[test]
fn a_non_finite_result_is_an_error_for_every_subcommand() {
    // a pose too large for the arithmetic: an unreachable pose, not a NaN angle
    let e = bad_input(&["model", "ik", "--robot", "delta", "--pose=1e300,0,-0.25"]);
    assert!(e.contains("leg 1 cannot reach") && e.contains("too far"), "{e}");
    assert!(!e.contains("NaN"), "{e}");
    for sub in ["jacobian", "dynamics"] {
        let e = bad_input(&["model", sub, "--robot", "delta", "--pose=1e300,0,-0.25"]);
        assert!(e.contains("cannot reach"), "{e}");
    }
    // velocities whose products overflow
    let e = bad_input(&[
        "model",
        "dynamics",
        "--pose",
        "0,0,-0.55,0",
        "--velocities",
        "1e200,0,0,0",
    ]);
    assert!(e.contains("not finite") && e.contains('`'), "{e}");
    let e = bad_input(&[
        "model",
        "dynamics",
        "--pose",
        "0,0,-0.55,0",
        "--velocities",
        "1e160,1e160,1e160,1e160",
        "--torques",
        "0,0,0,0",
    ]);
    assert!(e.contains("not finite"), "{e}");
    // non-finite inputs are refused before any evaluation
    let e = bad_input(&["model", "fk", "--joints", "nan,0,0,0"]);
    assert!(e.contains("not finite"), "{e}");
    // and at ordinary inputs every number of every subcommand is finite
    for args in [
        vec!["model", "ik", "--pose", "0.05,-0.08,-0.55,0.7", "--json"],
        vec!["model", "fk", "--joints", "0.5,0.33,0.5,0.33", "--json"],
        vec!["model", "jacobian", "--pose", "0.05,-0.08,-0.55,0.7", "--json"],
        vec![
            "model",
            "dynamics",
            "--pose",
            "0.05,-0.08,-0.55,0.7",
            "--velocities",
            "1,2,3,4",
            "--torques",
            "1,1,1,1",
            "--json",
        ],
    ] {
        let o = pkm(&args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        let text = stdout(&o);
        assert!(!text.contains("null") && !text.contains("NaN"), "{args:?}: {text}");
    }
}

#[test]
fn an_unreachable_pose_says_which_leg_which_side_and_how_much_in_plain_words() {
    let far = bad_input(&["model", "ik", "--pose", "0,0,-2,0"]);
    assert!(far.contains("leg 1 cannot reach"), "{far}");
    assert!(far.contains("too far") && far.contains("1.2725 m too short"), "{far}");
    let close = bad_input(&["model", "ik", "--pose", "0,0,-0.05,0"]);
    assert!(close.contains("too close") && close.contains("mm too long"), "{close}");
    for e in [&far, &close] {
        assert!(!e.contains("K|") && !e.contains("√"), "{e}");
    }
}

#[test]
fn the_forward_model_says_its_assembly_mode_and_refuses_another() {
    let o = pkm(&["model", "fk", "--joints", "0.5,0.33,0.5,0.33", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!(j["assembly_mode"].as_str().unwrap().starts_with("working mode"), "{j}");
    let o = pkm(&["model", "fk", "--joints", "0.5,0.33,0.5,0.33"]);
    assert!(stdout(&o).contains("assembly_mode      working mode"), "{}", stdout(&o));

    // q = 3 rad on every joint: Newton finds a pose with every leg elbow-in (residual 0), whose
    // inverse model gives other joints; that is an error, not an answer
    let e = bad_input(&["model", "fk", "--joints", "3,3,3,3"]);
    assert!(
        e.contains("outside the robot's working mode") && e.contains("legs 1, 2, 3, 4 are elbow-in"),
        "{e}"
    );
    let e = bad_input(&["model", "jacobian", "--joints", "3,3,3,3"]);
    assert!(e.contains("working mode"), "{e}");
    let e = bad_input(&["model", "fk", "--robot", "delta", "--joints", "2.5,2.5,2.5"]);
    assert!(e.contains("working mode"), "{e}");
}

#[test]
fn a_missing_robot_file_says_no_such_file_with_its_path() {
    let e = bad_input(&[
        "model",
        "ik",
        "--robot",
        "/nonexistent/robot.toml",
        "--pose",
        "0,0,-0.55,0",
    ]);
    assert!(e.contains("/nonexistent/robot.toml: no such file"), "{e}");
    let e = bad_input(&["robot", "show", "/nonexistent/robot.toml"]);
    assert!(e.contains("/nonexistent/robot.toml: no such file"), "{e}");
}

#[test]
fn a_closed_pipe_is_not_a_panic() {
    use std::io::Read;
    let mut child = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(["model", "dynamics", "--pose", "0,0,-0.55,0"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away before pkm writes
    let status = child.wait().unwrap();
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(status.code(), Some(0), "{err}");
}
