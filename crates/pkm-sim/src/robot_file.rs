//! Robot description files: the TOML form of [`RobotDescription`], read and written here, at
//! the edge (the model layer, `pkm-model`, reads no files).
//!
//! A robot is named by `veloce`, `delta` or the path of a TOML file; [`load`] picks the number
//! of legs from the file. The format is documented in `docs/model.md` §6; `pkm robot show
//! veloce` prints a complete example.

use std::path::Path;

use pkm_model::{AnyRobot, ModelError, RobotDescription};

/// Parses a TOML description; `origin` names the source in errors (syntax errors and unknown
/// keys come with their line and column).
pub fn parse(text: &str, origin: &str) -> Result<RobotDescription, ModelError> {
    toml::from_str(text).map_err(|e| ModelError::Parse {
        file: origin.to_string(),
        message: e.to_string().trim_end().to_string(),
    })
}

/// The description as TOML (what `pkm robot show` prints).
pub fn to_toml(desc: &RobotDescription) -> String {
    toml::to_string_pretty(desc).expect("a robot description always serializes")
}

/// Reads and parses a description file. A missing file is "no such file", with the path.
pub fn read(path: &Path) -> Result<RobotDescription, ModelError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ModelError::Io {
        message: if e.kind() == std::io::ErrorKind::NotFound {
            format!(
                "no such file (a robot is {} or the path of a robot TOML file)",
                RobotDescription::BUILTIN_NAMES
            )
        } else {
            e.to_string()
        },
        file: file.clone(),
    })?;
    parse(&text, &file)
}

/// `veloce`, `delta`, or the path of a TOML description; validated, with the size chosen from
/// the number of legs. Errors found after parsing name the file.
pub fn load(spec: &str) -> Result<AnyRobot, ModelError> {
    if let Some(r) = AnyRobot::builtin(spec) {
        return Ok(r);
    }
    let desc = read(Path::new(spec))?;
    AnyRobot::from_description(desc).map_err(|e| e.in_file(spec))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pkm_model::{Robot, Vector};

    #[test]
    fn toml_round_trip_of_the_builtins() {
        let v = RobotDescription::veloce();
        let back = parse(&to_toml(&v), "veloce.toml").unwrap();
        assert_eq!(back, v);
        let (a, b) = (Robot::<4>::new(v).unwrap(), Robot::<4>::new(back).unwrap());
        for x in [
            a.home,
            Vector::<4>::new(0.05, -0.08, -0.55, 0.7),
            a.workspace_min,
            a.workspace_max,
        ] {
            assert_eq!(a.ik(&x).unwrap(), b.ik(&x).unwrap());
        }
        assert_eq!(a.theta_nominal, b.theta_nominal);

        let d = RobotDescription::delta();
        let back = parse(&to_toml(&d), "delta.toml").unwrap();
        assert_eq!(back, d);
        let (a, b) = (Robot::<3>::new(d).unwrap(), Robot::<3>::new(back).unwrap());
        for x in [a.home, a.workspace_min, a.workspace_max] {
            assert_eq!(a.ik(&x).unwrap(), b.ik(&x).unwrap());
        }
    }

    #[test]
    fn unknown_toml_key_is_a_parse_error_with_its_line() {
        let mut text = to_toml(&RobotDescription::veloce());
        let line = text.lines().count() + 1;
        text.push_str("unknown_key = 1\n");
        match parse(&text, "custom.toml") {
            Err(ModelError::Parse { file, message }) => {
                assert_eq!(file, "custom.toml");
                assert!(message.contains(&format!("line {line}")), "{message}");
                assert!(message.contains("unknown_key"), "{message}");
            }
            other => panic!("unexpected {other:?}"),
        }
        // a misspelt field inside a table
        let text = to_toml(&RobotDescription::veloce()).replace("forearm_mass", "forearm_mas");
        match parse(&text, "custom.toml") {
            Err(ModelError::Parse { message, .. }) => {
                assert!(message.contains("forearm_mas"), "{message}");
                assert!(message.contains("line"), "{message}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn a_missing_robot_file_says_no_such_file_with_its_path() {
        let e = load("/nonexistent/dir/robot.toml").unwrap_err();
        match &e {
            ModelError::Io { file, message } => {
                assert_eq!(file, "/nonexistent/dir/robot.toml");
                assert!(message.starts_with("no such file"), "{message}");
            }
            other => panic!("unexpected {other:?}"),
        }
        let msg = e.to_string();
        assert!(msg.contains("/nonexistent/dir/robot.toml: no such file"), "{msg}");
        assert!(msg.contains("veloce, delta"), "{msg}");
    }

    #[test]
    fn loads_builtins_and_files() {
        assert!(matches!(load("veloce"), Ok(AnyRobot::Four(_))));
        assert!(matches!(load("delta"), Ok(AnyRobot::Three(_))));
        assert_eq!(load("delta").unwrap().description(), &RobotDescription::delta());

        let dir = tempfile::tempdir().unwrap();
        // a valid file: a Veloce with longer forearms
        let mut d = RobotDescription::veloce();
        d.name = "long".into();
        d.forearm = 0.6;
        d.home[2] = -0.6;
        d.workspace_min[2] = -0.65;
        d.workspace_max[2] = -0.55;
        let good = dir.path().join("long.toml");
        std::fs::write(&good, to_toml(&d)).unwrap();
        match load(good.to_str().unwrap()) {
            Ok(AnyRobot::Four(r)) => assert_eq!(r.description, d),
            other => panic!("unexpected {other:?}"),
        }
        // an invalid value in a file: the error names the file and the field
        let mut bad = d.clone();
        bad.forearm = -1.0;
        let bad_path = dir.path().join("bad.toml");
        std::fs::write(&bad_path, to_toml(&bad)).unwrap();
        match load(bad_path.to_str().unwrap()) {
            Err(ModelError::InFile { file, source }) => {
                assert!(file.ends_with("bad.toml"));
                assert!(matches!(*source, ModelError::Invalid { ref field, .. } if field == "forearm"));
            }
            other => panic!("unexpected {other:?}"),
        }
        // a file that is not a robot description
        let junk = dir.path().join("junk.toml");
        std::fs::write(&junk, "name = \"x\"\nrear_arm = \"long\"\n").unwrap();
        match load(junk.to_str().unwrap()) {
            Err(ModelError::Parse { file, message }) => {
                assert!(file.ends_with("junk.toml"));
                assert!(message.contains("line 2"), "{message}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}
