//! `pkm model`: the robot model on the command line.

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

fn vj<const N: usize>(v: &Vector<N>) -> Value {
    json!(v.iter().copied().collect::<Vec<f64>>())
}

fn mj<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Value {
    json!((0..R)
        .map(|r| (0..C).map(|c| m[(r, c)]).collect::<Vec<f64>>())
        .collect::<Vec<_>>())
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
    let mut out = Map::new();
    let (c, which) = match cmd {
        ModelCmd::Ik(c) => (c, 0),
        ModelCmd::Fk(c) => (c, 1),
        ModelCmd::Jacobian(c) => (c, 2),
        ModelCmd::Dynamics(c) => (c, 3),
    };
    out.insert("robot".into(), json!(robot.name()));
    match which {
        0 => {
            let p = c
                .pose
                .as_ref()
                .ok_or_else(|| CliError::Input("ik needs --pose x,y,z[,alpha]".into()))?;
            let x = parse_vec::<N>("pose", p)?;
            let q = robot.ik(&x).map_err(|e| CliError::Input(e.to_string()))?;
            out.insert("X".into(), vj(&x));
            out.insert("q".into(), vj(&q));
        }
        1 => {
            let j = c
                .joints
                .as_ref()
                .ok_or_else(|| CliError::Input("fk needs --joints q1,q2,...".into()))?;
            let q = parse_vec::<N>("joints", j)?;
            let sol = robot.fk_cold(&q).map_err(|e| CliError::Input(e.to_string()))?;
            out.insert("q".into(), vj(&q));
            out.insert("X".into(), vj(&sol.x));
            out.insert("iterations".into(), json!(sol.iterations));
            out.insert("residual_m".into(), json!(sol.residual));
        }
        2 => {
            let (q, x) = configuration(robot, c)?;
            let kin = robot.kinematics(&q, &x);
            let m = robot.singularity_measures(&kin);
            out.insert("q".into(), vj(&q));
            out.insert("X".into(), vj(&x));
            out.insert("Jx".into(), mj(&kin.jx));
            out.insert("Jq".into(), mj(&Matrix::<N>::from_diagonal(&kin.jq)));
            out.insert("J".into(), mj(&kin.j));
            out.insert("cond_Jx".into(), finite_or_null(m.cond_jx));
            out.insert("cond_J".into(), finite_or_null(m.cond_j));
            out.insert("det_Jx".into(), json!(m.det_jx));
            out.insert("serial_measure".into(), json!(m.serial));
            out.insert("parallel_measure".into(), json!(m.parallel));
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
            out.insert("q".into(), vj(&q));
            out.insert("X".into(), vj(&x));
            out.insert("qd".into(), vj(&qd));
            out.insert("qdd".into(), vj(&qdd));
            out.insert("Jdot_qd".into(), vj(&terms.jdot_qd));
            out.insert("M".into(), mj(&terms.m));
            out.insert("C_qd".into(), vj(&terms.c_qd));
            out.insert("G".into(), vj(&terms.g));
            out.insert("Y".into(), mj(&terms.y));
            out.insert("theta".into(), vj(&th));
            out.insert("tau_nominal".into(), vj(&tau_nom));
            out.insert("M_plant".into(), mj(&pt.m));
            out.insert("h_plant".into(), vj(&pt.h));
            out.insert("tau_plant".into(), vj(&tau_plant));
            if let Some(t) = &c.torques {
                let tau = parse_vec::<N>("torques", t)?;
                let qdd_p = plant
                    .acceleration(&kin, &qd, &tau, &Vector::<N>::zeros())
                    .map_err(|e| CliError::Input(e.to_string()))?;
                out.insert("torques".into(), vj(&tau));
                out.insert("qdd_plant".into(), vj(&qdd_p));
            }
        }
    }
    Ok((out, c.json))
}

fn common(cmd: &ModelCmd) -> &Common {
    match cmd {
        ModelCmd::Ik(c) | ModelCmd::Fk(c) | ModelCmd::Jacobian(c) | ModelCmd::Dynamics(c) => c,
    }
}

fn print_table(out: &Map<String, Value>) {
    for (k, v) in out {
        match v {
            Value::Array(rows) if rows.first().is_some_and(|r| r.is_array()) => {
                println!("{k}:");
                for r in rows {
                    let cells: Vec<String> = r
                        .as_array()
                        .into_iter()
                        .flatten()
                        .map(|x| format!("{:>14.9}", x.as_f64().unwrap_or(f64::NAN)))
                        .collect();
                    println!("  [{}]", cells.join(" "));
                }
            }
            Value::Array(vals) => {
                let cells: Vec<String> = vals
                    .iter()
                    .map(|x| format!("{:.9}", x.as_f64().unwrap_or(f64::NAN)))
                    .collect();
                println!("{k:<18} ({})", cells.join(", "));
            }
            Value::String(s) => println!("{k:<18} {s}"),
            other => println!("{k:<18} {other}"),
        }
    }
}

/// Runs a model subcommand.
pub fn run(cmd: &ModelCmd) -> Result<(), CliError> {
    let robot = pkm_sim::robot_file::load(&common(cmd).robot).map_err(|e| CliError::Input(e.to_string()))?;
    let (out, as_json) = match &robot {
        AnyRobot::Three(r) => run_n(r, cmd)?,
        AnyRobot::Four(r) => run_n(r, cmd)?,
    };
    if as_json {
        println!("{}", Value::Object(out));
    } else {
        print_table(&out);
    }
    Ok(())
}
