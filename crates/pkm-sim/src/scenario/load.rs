//! Loading a scenario: built-ins and files, parsed with located errors, and resolved into its
//! self-contained form.

use std::path::{Path, PathBuf};

use pkm_model::RobotDescription;

use crate::invalid::io_words;
use crate::scenario::locate::{key_in_error_table, line_col, one_line};
use crate::scenario::types::{RobotSpec, Scenario, ScenarioError, Source, TrajectoryConfig, BUILTIN};

impl Scenario {
    /// The self-contained form of the scenario: a robot file becomes its inline description,
    /// a CSV trajectory its samples (`kind = "spline"`), so that the result depends on nothing
    /// but this value. `base` is the directory relative paths are resolved against.
    pub fn resolved(&self, base: Option<&Path>) -> Result<Scenario, ScenarioError> {
        let mut sc = self.clone();
        let unreadable = |key: &str, path: &Path, e: std::io::Error| ScenarioError::Unreadable {
            file: self.source.origin().to_string(),
            line: self.source.line_of(&key.split('.').collect::<Vec<_>>()),
            key: key.into(),
            path: path.display().to_string(),
            message: io_words(&e),
        };
        if let RobotSpec::Named(name) = &self.robot {
            if RobotDescription::builtin(name).is_none() {
                let p = resolve_path(base, name);
                let text = std::fs::read_to_string(&p).map_err(|e| unreadable("robot", &p, e))?;
                let desc =
                    crate::robot_file::parse(&text, &p.display().to_string()).map_err(|e| ScenarioError::Parse {
                        file: p.display().to_string(),
                        line: None,
                        column: None,
                        message: one_line(&e.to_string()),
                    })?;
                sc.robot = RobotSpec::Inline(Box::new(desc));
            }
        }
        if let TrajectoryConfig::Csv { path } = &self.trajectory {
            let p = resolve_path(base, path);
            let text = std::fs::read_to_string(&p).map_err(|e| unreadable("trajectory.path", &p, e))?;
            let (times, poses) =
                pkm_traj::trajectory::parse_csv_samples(&text, &p.display().to_string()).map_err(|e| {
                    ScenarioError::Parse {
                        file: p.display().to_string(),
                        line: None,
                        column: None,
                        message: e.to_string(),
                    }
                })?;
            sc.trajectory = TrajectoryConfig::Spline { times, poses };
        }
        Ok(sc)
    }
}

/// Resolves a path relative to a scenario's directory.
pub fn resolve_path(base: Option<&Path>, p: &str) -> PathBuf {
    let pb = PathBuf::from(p);
    match base {
        Some(b) if pb.is_relative() => b.join(pb),
        _ => pb,
    }
}

/// Parses a TOML text from `origin` into `T`, with errors located as the scenario loader
/// locates them: `file:line:column`, an unknown key at its own line. Other TOML files of the
/// project (study specifications) use it too.
pub fn from_toml_located<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T, ScenarioError> {
    toml::from_str(text).map_err(|e| {
        let mut offset = e.span().map(|s| s.start);
        if let Some(span) = e.span() {
            if let Some(k) = key_in_error_table(text, span, e.message()) {
                offset = Some(k);
            }
        }
        let (line, column) = match offset {
            Some(o) => {
                let (l, c) = line_col(text, o);
                (Some(l), Some(c))
            }
            None => (None, None),
        };
        ScenarioError::Parse {
            file: origin.into(),
            line,
            column,
            message: one_line(e.message()),
        }
    })
}

/// Parses and validates a scenario text from `origin` (a file name or `builtin:NAME`).
pub fn load_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
    let mut sc: Scenario = from_toml_located(text, origin)?;
    sc.source = Source::new(origin, text);
    sc.validate().map_err(|e| sc.located(e))?;
    Ok(sc)
}

/// A built-in scenario's text.
pub fn builtin_text(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Names of the built-ins.
pub fn builtin_names() -> String {
    BUILTIN.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// Loads a built-in by name or a file by path; returns the scenario and its directory (for
/// relative paths inside it).
pub fn load(spec: &str) -> Result<(Scenario, Option<std::path::PathBuf>), ScenarioError> {
    if let Some(t) = builtin_text(spec) {
        return Ok((load_str(t, &format!("builtin:{spec}"))?, None));
    }
    let p = std::path::Path::new(spec);
    let text = std::fs::read_to_string(p).map_err(|_| ScenarioError::NotFound(spec.into(), builtin_names()))?;
    let sc = load_str(&text, spec)?;
    Ok((sc, p.parent().map(|d| d.to_path_buf())))
}
