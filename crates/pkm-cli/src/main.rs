//! `pkm`: reproduce the paper's experiments, simulate scenarios, run studies (sweeps, Monte Carlo,
//! shards) and tune gains, identify a robot's parameters from its logs, run the real-time loop
//! against a plant (`pkm rt`, `pkm plant serve`), query the robot model.
//!
//! Exit codes: 0 success; 1 a run did not complete (diverged, plant or controller failure) or
//! its results could not all be written; 2 bad input (arguments, files, values, unreachable
//! poses); 130 interrupted (Ctrl-C, SIGTERM), after writing what the runs recorded.

/// `println!` that survives a closed pipe (`pkm simulate … --json | head`): once stdout is
/// closed, further output is dropped and the command goes on to its real exit status.
macro_rules! out {
    ($($t:tt)*) => {
        $crate::write_stdout(&format!($($t)*))
    };
}

mod export_cmd;
mod hw_cmd;
mod identify_cmd;
mod model_cmd;
mod process;
mod rt_cmd;
mod sim_cmd;
mod study_cmd;

use process::*;
use sim_cmd::*;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use pkm_sim::scenario;

/// Model-based robust and adaptive control of parallel kinematic manipulators: reproduce the
/// paper's experiments, simulate scenarios, sweep and tune over studies, identify parameters from
/// logs, run the real-time loop against a plant or EtherCAT drives (watched live, recorded) and
/// read its recordings, query the robot model, export FMUs and MuJoCo models.
///
/// Documentation: README.md and docs/ in the source tree. Exit codes: 0 success; 1 a run did not
/// complete or a file could not be written; 2 bad input; 130 interrupted.
#[derive(Parser, Debug)]
#[command(name = "pkm", version)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the paper's two scenarios (Tables III-IV, Fig. 3-8) with TSM, adaptive TSM and the
    /// baselines, print both tables and write the report.
    Reproduce {
        /// Output directory (default: runs/reproduce-YYYYMMDD-HHMMSS, UTC, made unique); must
        /// not exist or be empty.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the duration of both scenarios (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Only these controllers (labels or law names), repeatable.
        #[arg(long = "controller")]
        controllers: Vec<String>,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
        /// Write each scenario's 3D replay (`html`, the default) or not (`none`).
        #[arg(long, value_parser = ["html", "none"])]
        replay: Option<String>,
        /// Rate of the CSV series (Hz): default 50, a row every 20 ms (about 3 MB per run);
        /// 1000 writes every recorded sample (about 70 MB per run, 1.2 GB in all). The
        /// metrics, tables, plots and replays use every 1 kHz sample whatever this says.
        #[arg(long, value_name = "HZ")]
        series_rate: Option<f64>,
        /// Write no CSV series at all.
        #[arg(long, conflicts_with = "series_rate")]
        no_series: bool,
    },
    /// Run a scenario (a built-in name or a TOML file).
    Simulate {
        /// Scenario: a built-in (paper-s1, paper-s2, pick-and-place, excitation; `pkm scenario list`) or a file.
        scenario: String,
        /// Only these controllers (labels or law names), repeatable.
        #[arg(long = "controller")]
        controllers: Vec<String>,
        /// Override the duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Output directory (default: runs/NAME-YYYYMMDD-HHMMSS, UTC, made unique); must not
        /// exist or be empty.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
        /// Write the 3D replay `replay.html` (`html`) or not (`none`); default: the scenario's
        /// `outputs.replay`.
        #[arg(long, value_parser = ["html", "none"])]
        replay: Option<String>,
        /// Rate of the CSV series (Hz), a divisor of the scenario's record rate; default the
        /// record rate (every recorded sample). The metrics use every sample regardless.
        #[arg(long, value_name = "HZ")]
        series_rate: Option<f64>,
        /// Write no CSV series at all (the scenario's `outputs.csv = false`).
        #[arg(long, conflicts_with = "series_rate")]
        no_series: bool,
        /// Live view, recording and pace (docs/live.md).
        #[command(flatten)]
        view: pkm_live::cli::SimViewArgs,
    },
    /// Built-in scenarios.
    Scenario {
        #[command(subcommand)]
        cmd: ScenarioCmd,
    },
    /// Robot descriptions.
    Robot {
        #[command(subcommand)]
        cmd: RobotCmd,
    },
    /// The robot model: ik, fk, jacobian, dynamics.
    Model {
        #[command(subcommand)]
        cmd: model_cmd::ModelCmd,
    },
    /// The simulated robot as a real-time UDP plant (`pkm plant serve`).
    Plant {
        #[command(subcommand)]
        cmd: rt_cmd::PlantCmd,
    },
    /// The real-time control loop against a plant (in-process or UDP), with timing telemetry,
    /// a watchdog and a safety stop.
    Rt(Box<rt_cmd::RtArgs>),
    /// EtherCAT drives: check a hardware description (HW.toml), list the bus.
    Hw {
        #[command(subcommand)]
        cmd: hw_cmd::HwCmd,
    },
    /// Identify the robot's dynamic parameters Θ (and actuator friction) from a log of joint
    /// positions and torques; writes a scenario snippet for TSM and a report.
    Identify(identify_cmd::IdentifyArgs),
    /// A study: sweeps, Monte Carlo draws and replications over any scenario key, in
    /// parallel, resumable, in shards (`pkm sweep merge` joins them); see docs/studies.md.
    Sweep(study_cmd::SweepArgs),
    /// Tune a controller's gains (Nelder-Mead) over one scenario, a grid or Monte Carlo draws.
    Tune(study_cmd::TuneArgs),
    /// Export a controller or the simulated robot as an FMI 3.0 co-simulation FMU, for
    /// Simulink, OpenModelica, Dymola or FMPy (docs/fmi.md).
    Export {
        #[command(subcommand)]
        cmd: export_cmd::ExportCmd,
    },
    /// Read a run's MCAP recording (`pkm rt --record FILE`): `pkm log show FILE`.
    Log {
        #[command(subcommand)]
        cmd: pkm_live::cli::LogCmd,
    },
}

#[derive(Subcommand, Debug)]
enum ScenarioCmd {
    /// List the built-in scenarios.
    List,
    /// Print a built-in scenario's TOML (copy it, edit it, run it with `pkm simulate FILE`).
    Show {
        /// Name.
        name: String,
    },
    /// Check a scenario completely without running it (values, robot, trajectory, every
    /// controller) and print what the run will be: steps, controllers, files and their
    /// estimated sizes, and an estimated run time from a 1 s trial of each controller.
    Check {
        /// Scenario: a built-in name or a file.
        scenario: String,
        /// Override the duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Only these controllers (labels or law names), repeatable.
        #[arg(long = "controller")]
        controllers: Vec<String>,
        /// Skip the trial runs (no run-time estimate).
        #[arg(long)]
        no_trial: bool,
        /// Print the plan as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand, Debug)]
enum RobotCmd {
    /// Print a robot description as TOML (`veloce`, `delta` or a file).
    Show {
        /// Robot.
        name: String,
    },
    /// Write a robot as a model for another simulator: `--format mjcf`, MuJoCo's MJCF (the
    /// plant: actuated hinges, rear arms, forearm rods closed to the plate by equality
    /// constraints, the plate parts, torque motors, gravity; see docs/mujoco.md).
    Export {
        /// Robot: `veloce`, `delta` or a robot TOML file.
        name: String,
        /// Output format.
        #[arg(long, value_parser = ["mjcf"])]
        format: String,
        /// Write to FILE (temporary file, then renamed) instead of stdout.
        #[arg(short = 'o', long = "output", value_name = "FILE")]
        output: Option<std::path::PathBuf>,
        /// The motors' torque limit, their ctrlrange (N·m); default: the simulator's
        /// `actuators.torque_limit`.
        #[arg(long)]
        torque_limit: Option<f64>,
        /// MuJoCo's timestep (s).
        #[arg(long, default_value_t = 1e-4)]
        timestep: f64,
        /// Add the simulator's default actuator friction (hinge damping f_v = 0.05 and
        /// frictionloss f_c = 0.1).
        #[arg(long)]
        friction: bool,
    },
}

/// `pkm robot export`: the library writes the text, this only puts it where it was asked.
fn robot_export(
    name: &str,
    output: Option<&std::path::Path>,
    torque_limit: Option<f64>,
    timestep: f64,
    friction: bool,
) -> Result<(), CliError> {
    let robot = pkm_sim::robot_file::load(name).map_err(|e| CliError::Input(e.to_string()))?;
    let options = pkm_model::MjcfOptions {
        torque_limit: torque_limit.unwrap_or(pkm_sim::robot::ActuatorConfig::default().torque_limit),
        timestep,
        friction: if friction {
            pkm_model::Friction::default()
        } else {
            pkm_model::Friction::NONE
        },
    };
    let xml = match &robot {
        pkm_model::AnyRobot::Three(r) => r.to_mjcf(&options),
        pkm_model::AnyRobot::Four(r) => r.to_mjcf(&options),
    }
    .map_err(|e| CliError::Input(format!("{name}: {e}")))?;
    match output {
        None => {
            out!("{}", xml.trim_end_matches('\n'));
            Ok(())
        }
        Some(path) => pkm_sim::output::write_atomic(path, xml.as_bytes()).map_err(|e| CliError::Failed(e.to_string())),
    }
}

/// CLI errors.
#[derive(Debug)]
pub enum CliError {
    /// Bad input: exit code 2.
    Input(String),
    /// A run did not complete, or its results could not all be written: exit code 1.
    Failed(String),
    /// Interrupted by Ctrl-C or SIGTERM (what was recorded is written): exit code 130.
    Interrupted(String),
}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.cmd {
        Cmd::Reproduce {
            out,
            duration,
            controllers,
            quiet,
            replay,
            series_rate,
            no_series,
        } => reproduce(
            out,
            duration,
            controllers,
            quiet,
            replay.as_deref(),
            SeriesChoice {
                write: !no_series,
                rate_hz: Some(series_rate.unwrap_or(REPRODUCE_SERIES_RATE_HZ)),
            },
        ),
        Cmd::Simulate {
            scenario,
            controllers,
            duration,
            out,
            json,
            quiet,
            replay,
            series_rate,
            no_series,
            view,
        } => simulate(
            &scenario,
            controllers,
            duration,
            out,
            json,
            quiet,
            replay.as_deref(),
            SeriesChoice {
                write: !no_series,
                rate_hz: series_rate,
            },
            &view,
        ),
        Cmd::Scenario { cmd } => match cmd {
            ScenarioCmd::List => {
                for (name, text) in scenario::BUILTIN {
                    let desc = scenario::load_str(text, name)
                        .map(|s| s.description)
                        .unwrap_or_default();
                    out!("{name:<16} {desc}");
                }
                Ok(())
            }
            ScenarioCmd::Check {
                scenario,
                duration,
                controllers,
                no_trial,
                json,
            } => check(&scenario, duration, controllers, no_trial, json),
            ScenarioCmd::Show { name } => match scenario::builtin_text(&name) {
                Some(t) => {
                    out!("{}", t.trim_end_matches('\n'));
                    Ok(())
                }
                None => Err(CliError::Input(format!(
                    "no built-in scenario `{name}` (built-ins: {})",
                    scenario::builtin_names()
                ))),
            },
        },
        Cmd::Robot {
            cmd: RobotCmd::Show { name },
        } => {
            let r = pkm_sim::robot_file::load(&name).map_err(|e| CliError::Input(e.to_string()))?;
            out!(
                "{}",
                pkm_sim::robot_file::to_toml(r.description()).trim_end_matches('\n')
            );
            Ok(())
        }
        Cmd::Robot {
            cmd:
                RobotCmd::Export {
                    name,
                    format: _,
                    output,
                    torque_limit,
                    timestep,
                    friction,
                },
        } => robot_export(&name, output.as_deref(), torque_limit, timestep, friction),
        Cmd::Model { cmd } => model_cmd::run(&cmd),
        Cmd::Plant { cmd } => rt_cmd::plant(&cmd),
        Cmd::Rt(args) => rt_cmd::rt(&args),
        Cmd::Hw { cmd } => hw_cmd::run(&cmd),
        Cmd::Identify(args) => identify_cmd::run(&args),
        Cmd::Sweep(args) => study_cmd::sweep(args),
        Cmd::Tune(args) => study_cmd::tune(args),
        Cmd::Export { cmd } => export_cmd::run(&cmd),
        Cmd::Log { cmd } => pkm_live::cli::log(&cmd)
            .map(|s| out!("{s}"))
            .map_err(rt_cmd::live_error),
    }
}

fn main() -> ExitCode {
    install_interrupt_handler();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::Input(m)) => {
            eprintln!("error: {m}");
            ExitCode::from(2)
        }
        Err(CliError::Failed(m)) => {
            eprintln!("error: {m}");
            ExitCode::from(1)
        }
        Err(CliError::Interrupted(m)) => {
            eprintln!("{m}");
            ExitCode::from(130)
        }
    }
}
