//! `pkm model`: the robot model on the command line.

//!
//! Every number printed is finite: a result that overflows or is NaN at the given inputs is an
//! error (exit 2) naming the quantity, never a NaN in the output. The forward model answers in
//! the robot's working mode only (see `Robot::fk_cold`) and says so.

use clap::{Args, Subcommand};
use pkm_model::{AnyRobot, Robot, Vector};
use pkm_sim::model_report::{self, Configuration, PlantChoice};
use serde_json::{json, Map, Value};

use crate::CliError;

/// Model queries.
#[derive(Subcommand, Debug)]
pub enum ModelCmd {
    /// Inverse geometric model: pose → joints.
    Ik(Common),
    /// Forward geometric model: joints → pose.
    Fk(Common),
    /// Jacobians J_x, J_q, J, condition numbers and singularity measures.
    Jacobian(Common),
    /// Nominal dynamics (M, C q̇, G, Y, Y·Θ) and the plant's (M_t, h_t, Γ, q̈).
    Dynamics(Common),
}

/// Options shared by the model subcommands.
#[derive(Args, Debug)]
pub struct Common {
    /// `veloce`, `delta` or a robot TOML file.
    #[arg(long, default_value = "veloce")]
    robot: String,
    /// Pose X, comma-separated (m, rad): x,y,z or x,y,z,alpha.
    #[arg(long, allow_hyphen_values = true)]
    pose: Option<String>,
    /// Joint positions q (rad), comma-separated.
    #[arg(long, allow_hyphen_values = true)]
    joints: Option<String>,
    /// Joint velocities q̇ (rad/s) (dynamics; default 0).
    #[arg(long, allow_hyphen_values = true)]
    velocities: Option<String>,
    /// Joint accelerations q̈ (rad/s²) (dynamics; default 0).
    #[arg(long, allow_hyphen_values = true)]
    accelerations: Option<String>,
    /// Joint torques Γ (N·m) for the plant's forward dynamics (dynamics).
    #[arg(long, allow_hyphen_values = true)]
    torques: Option<String>,
    /// Plant: add the default actuator friction of the simulated robot (f_v = 0.05, f_c = 0.1, v_s = 1e-3).
    #[arg(long)]
    friction: bool,
    /// Plant: payload mass on the tool (kg).
    #[arg(long, default_value_t = 0.0)]
    payload: f64,
    /// One JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
}

fn parse_vec<const N: usize>(name: &str, s: &str) -> Result<Vector<N>, CliError> {
    let parts: Vec<&str> = s.split(',').map(|p| p.trim()).collect();
    if parts.len() != N {
        return Err(CliError::Input(format!(
            "--{name} needs {N} comma-separated numbers, got {} in `{s}`",
            parts.len()
        )));
    }
    let mut v = Vector::<N>::zeros();
    for (i, p) in parts.iter().enumerate() {
        let x: f64 = p
            .parse()
            .map_err(|_| CliError::Input(format!("--{name}: `{p}` (entry {}) is not a number", i + 1)))?;
        if !x.is_finite() {
            return Err(CliError::Input(format!("--{name}: entry {} is not finite", i + 1)));
        }
        v[i] = x;
    }
    Ok(v)
}

/// The configuration of `--pose` or `--joints`.
fn configuration<const N: usize>(c: &Common) -> Result<Configuration<N>, CliError> {
    match (&c.pose, &c.joints) {
        (Some(p), None) => Ok(Configuration::Pose(parse_vec::<N>("pose", p)?)),
        (None, Some(j)) => Ok(Configuration::Joints(parse_vec::<N>("joints", j)?)),
        (Some(_), Some(_)) => Err(CliError::Input("give --pose or --joints, not both".into())),
        (None, None) => Err(CliError::Input(
            "give --pose x,y,z[,alpha] or --joints q1,q2,...".into(),
        )),
    }
}

fn input(e: impl std::fmt::Display) -> CliError {
    CliError::Input(e.to_string())
}

/// The answer of a subcommand: `pkm_sim::model_report` computes it (the Python package
/// returns the same), this adds the robot's name.
fn run_n<const N: usize>(robot: &Robot<N>, cmd: &ModelCmd) -> Result<(Map<String, Value>, bool), CliError> {
    let mut out = Map::new();
    let (c, which) = match cmd {
        ModelCmd::Ik(c) => (c, 0),
        ModelCmd::Fk(c) => (c, 1),
        ModelCmd::Jacobian(c) => (c, 2),
        ModelCmd::Dynamics(c) => (c, 3),
    };
    out.insert("robot".into(), json!(robot.name()));
    let report = match which {
        0 => {
            let p = c
                .pose
                .as_ref()
                .ok_or_else(|| CliError::Input("ik needs --pose x,y,z[,alpha]".into()))?;
            let x = parse_vec::<N>("pose", p)?;
            model_report::ik(robot, &x).map_err(input)?.json().map_err(input)?
        }
        1 => {
            let j = c
                .joints
                .as_ref()
                .ok_or_else(|| CliError::Input("fk needs --joints q1,q2,...".into()))?;
            let q = parse_vec::<N>("joints", j)?;
            model_report::fk(robot, &q).map_err(input)?.json().map_err(input)?
        }
        2 => model_report::jacobian(robot, &configuration::<N>(c)?)
            .map_err(input)?
            .json()
            .map_err(input)?,
        _ => {
            let at = configuration::<N>(c)?;
            // the configuration is checked before the other vectors
            at.solve(robot).map_err(input)?;
            let qd = match &c.velocities {
                Some(s) => parse_vec::<N>("velocities", s)?,
                None => Vector::<N>::zeros(),
            };
            let qdd = match &c.accelerations {
                Some(s) => parse_vec::<N>("accelerations", s)?,
                None => Vector::<N>::zeros(),
            };
            if !(c.payload.is_finite() && c.payload >= 0.0) {
                return Err(CliError::Input(format!(
                    "--payload {}: must be a mass ≥ 0 (kg)",
                    c.payload
                )));
            }
            let torques = match &c.torques {
                Some(t) => Some(parse_vec::<N>("torques", t)?),
                None => None,
            };
            let plant = PlantChoice {
                friction: c.friction,
                payload: c.payload,
            };
            model_report::dynamics(robot, &at, &qd, &qdd, torques.as_ref(), &plant)
                .map_err(input)?
                .json()
                .map_err(input)?
        }
    };
    out.extend(report);
    Ok((out, c.json))
}

fn common(cmd: &ModelCmd) -> &Common {
    match cmd {
        ModelCmd::Ik(c) | ModelCmd::Fk(c) | ModelCmd::Jacobian(c) | ModelCmd::Dynamics(c) => c,
    }
}

/// A number for the table: nine decimals, or scientific notation when it is large; a JSON
/// `null` (an infinite condition number at a singularity) prints as "inf".
fn fmt_num(x: &Value) -> String {
    match x.as_f64() {
        Some(v) if v.abs() < 1e9 => format!("{v:.9}"),
        Some(v) => format!("{v:.6e}"),
        None => "inf".into(),
    }
}

fn table(out: &Map<String, Value>) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    for (k, v) in out {
        match v {
            Value::Array(rows) if rows.first().is_some_and(|r| r.is_array()) => {
                let _ = writeln!(t, "{k}:");
                for r in rows {
                    let cells: Vec<String> = r
                        .as_array()
                        .into_iter()
                        .flatten()
                        .map(|x| format!("{:>14}", fmt_num(x)))
                        .collect();
                    let _ = writeln!(t, "  [{}]", cells.join(" "));
                }
            }
            Value::Array(vals) => {
                let cells: Vec<String> = vals.iter().map(fmt_num).collect();
                let _ = writeln!(t, "{k:<18} ({})", cells.join(", "));
            }
            Value::String(s) => {
                let _ = writeln!(t, "{k:<18} {s}");
            }
            other => {
                let _ = writeln!(t, "{k:<18} {other}");
            }
        }
    }
    t
}

/// Runs a model subcommand.
pub fn run(cmd: &ModelCmd) -> Result<(), CliError> {
    let robot = pkm_sim::robot_file::load(&common(cmd).robot).map_err(|e| CliError::Input(e.to_string()))?;
    let (out, as_json) = match &robot {
        AnyRobot::Three(r) => run_n(r, cmd)?,
        AnyRobot::Four(r) => run_n(r, cmd)?,
    };
    let text = if as_json {
        format!("{}\n", Value::Object(out))
    } else {
        table(&out)
    };
    // a closed pipe (`pkm model … | head`) is not an error of the model
    out!("{}", text.trim_end_matches('\n'));
    Ok(())
}
