//! `pkm model`: the robot model on the command line.

//!
//! Every number printed is finite: a result that overflows or is NaN at the given inputs is an
//! error (exit 2) naming the quantity, never a NaN in the output. The forward model answers in
//! the robot's working mode only (see `Robot::fk_cold`) and says so.

use clap::{Args, Subcommand};
use pkm_model::{AnyRobot, Friction, Matrix, Payload, Plant, PlantConfig, Robot, Vector};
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
    /// Plant: add the spec's default actuator friction (f_v = 0.05, f_c = 0.1, v_s = 1e-3).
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

/// The output object; every vector and matrix put into it is checked to be finite.
struct Out(Map<String, Value>);

impl Out {
    fn finite(key: &str, vals: &[f64]) -> Result<(), CliError> {
        if vals.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(CliError::Input(format!(
                "the model's `{key}` is not finite (NaN or infinite) at these inputs: they are beyond what \
                 the model can evaluate in double precision"
            )))
        }
    }

    fn vec<const N: usize>(&mut self, key: &str, v: &Vector<N>) -> Result<(), CliError> {
        Self::finite(key, v.as_slice())?;
        self.0
            .insert(key.into(), json!(v.iter().copied().collect::<Vec<f64>>()));
        Ok(())
    }

    fn mat<const R: usize, const C: usize>(
        &mut self,
        key: &str,
        m: &nalgebra::SMatrix<f64, R, C>,
    ) -> Result<(), CliError> {
        Self::finite(key, m.as_slice())?;
        let rows: Vec<Vec<f64>> = (0..R).map(|r| (0..C).map(|c| m[(r, c)]).collect()).collect();
        self.0.insert(key.into(), json!(rows));
        Ok(())
    }

    fn num(&mut self, key: &str, v: f64) -> Result<(), CliError> {
        Self::finite(key, &[v])?;
        self.0.insert(key.into(), json!(v));
        Ok(())
    }

    fn put(&mut self, key: &str, v: Value) {
        self.0.insert(key.into(), v);
    }
}

fn finite_or_null(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// Pose and joints from `--pose` or `--joints`.
fn configuration<const N: usize>(robot: &Robot<N>, c: &Common) -> Result<(Vector<N>, Vector<N>), CliError> {
    match (&c.pose, &c.joints) {
        (Some(p), None) => {
            let x = parse_vec::<N>("pose", p)?;
            let q = robot.ik(&x).map_err(|e| CliError::Input(e.to_string()))?;
            Ok((q, x))
        }
        (None, Some(j)) => {
            let q = parse_vec::<N>("joints", j)?;
            // the working mode only: another assembly mode is an error naming it
            let sol = robot.fk_cold(&q).map_err(|e| CliError::Input(e.to_string()))?;
            Ok((q, sol.x))
        }
        (Some(_), Some(_)) => Err(CliError::Input("give --pose or --joints, not both".into())),
        (None, None) => Err(CliError::Input(
            "give --pose x,y,z[,alpha] or --joints q1,q2,...".into(),
        )),
    }
}

fn run_n<const N: usize>(robot: &Robot<N>, cmd: &ModelCmd) -> Result<(Map<String, Value>, bool), CliError> {
    let mut out = Out(Map::new());
    let (c, which) = match cmd {
        ModelCmd::Ik(c) => (c, 0),
        ModelCmd::Fk(c) => (c, 1),
        ModelCmd::Jacobian(c) => (c, 2),
        ModelCmd::Dynamics(c) => (c, 3),
    };
    out.put("robot", json!(robot.name()));
    match which {
        0 => {
            let p = c
                .pose
                .as_ref()
                .ok_or_else(|| CliError::Input("ik needs --pose x,y,z[,alpha]".into()))?;
            let x = parse_vec::<N>("pose", p)?;
            let q = robot.ik(&x).map_err(|e| CliError::Input(e.to_string()))?;
            out.vec("X", &x)?;
            out.vec("q", &q)?;
        }
        1 => {
            let j = c
                .joints
                .as_ref()
                .ok_or_else(|| CliError::Input("fk needs --joints q1,q2,...".into()))?;
            let q = parse_vec::<N>("joints", j)?;
            let sol = robot.fk_cold(&q).map_err(|e| CliError::Input(e.to_string()))?;
            let mode = robot.assembly_mode(&robot.kinematics(&q, &sol.x));
            out.vec("q", &q)?;
            out.vec("X", &sol.x)?;
            out.put("assembly_mode", json!(mode.describe(N)));
            out.put("iterations", json!(sol.iterations));
            out.num("residual_m", sol.residual)?;
        }
        2 => {
            let (q, x) = configuration(robot, c)?;
            let kin = robot.kinematics(&q, &x);
            let m = robot.singularity_measures(&kin);
            out.vec("q", &q)?;
            out.vec("X", &x)?;
            out.mat("Jx", &kin.jx)?;
            out.mat("Jq", &Matrix::<N>::from_diagonal(&kin.jq))?;
            // at a parallel singularity J has no finite value: that is the answer, not an error
            if kin.j.iter().all(|v| v.is_finite()) {
                out.mat("J", &kin.j)?;
            } else {
                out.put("J", Value::Null);
            }
            out.put("cond_Jx", finite_or_null(m.cond_jx));
            out.put("cond_J", finite_or_null(m.cond_j));
            out.num("det_Jx", m.det_jx)?;
            out.num("serial_measure", m.serial)?;
            out.num("parallel_measure", m.parallel)?;
        }
        _ => {
            let (q, x) = configuration(robot, c)?;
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
            let kin = robot.kinematics(&q, &x);
            let th = robot.theta_nominal;
            let terms = robot.nominal_terms(&kin, &qd, &qdd, &th);
            let tau_nom = terms.y * th;
            let cfg = PlantConfig {
                friction: if c.friction {
                    Friction::default()
                } else {
                    Friction::NONE
                },
                payload: Payload {
                    mass: c.payload,
                    inertia: 0.0,
                },
                ..PlantConfig::ideal()
            };
            let plant = Plant::new(robot, &cfg).map_err(|e| CliError::Input(e.to_string()))?;
            let pt = plant.terms(&kin, &qd);
            let tau_plant = plant.inverse_dynamics(&kin, &qd, &qdd);
            out.vec("q", &q)?;
            out.vec("X", &x)?;
            out.vec("qd", &qd)?;
            out.vec("qdd", &qdd)?;
            out.vec("Jdot_qd", &terms.jdot_qd)?;
            out.mat("M", &terms.m)?;
            out.vec("C_qd", &terms.c_qd)?;
            out.vec("G", &terms.g)?;
            out.mat("Y", &terms.y)?;
            out.vec("theta", &th)?;
            out.vec("tau_nominal", &tau_nom)?;
            out.mat("M_plant", &pt.m)?;
            out.vec("h_plant", &pt.h)?;
            out.vec("tau_plant", &tau_plant)?;
            if let Some(t) = &c.torques {
                let tau = parse_vec::<N>("torques", t)?;
                let qdd_p = plant
                    .acceleration(&kin, &qd, &tau, &Vector::<N>::zeros())
                    .map_err(|e| CliError::Input(e.to_string()))?;
                out.vec("torques", &tau)?;
                out.vec("qdd_plant", &qdd_p)?;
            }
        }
    }
    Ok((out.0, c.json))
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
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(CliError::Failed(format!("writing to stdout: {e}")))
        }
        _ => Ok(()),
    }
}
