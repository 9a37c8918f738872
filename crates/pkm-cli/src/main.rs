//! `pkm`: reproduce the paper's experiments, simulate scenarios, query the robot model.
//!
//! Exit codes: 0 success; 1 a run did not complete (diverged, plant or controller failure);
//! 2 bad input (arguments, files, values, unreachable poses).

mod model_cmd;
mod rt_cmd;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use pkm_sim::experiment::{run_scenarios, RunOptions, ScenarioReport};
use pkm_sim::output::write_atomic;
use pkm_sim::scenario;

/// Model-based robust and adaptive control of parallel kinematic manipulators.
#[derive(Parser, Debug)]
#[command(name = "pkm", version, about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run the paper's two scenarios (Tables III-IV, Fig. 3-8) with TSM, adaptive TSM and the
    /// baselines, print both tables and write the report.
    Reproduce {
        /// Output directory (default: runs/reproduce-UNIXTIME); must not exist or be empty.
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
    },
    /// Run a scenario (a built-in name or a TOML file).
    Simulate {
        /// Scenario: paper-s1, paper-s2, pick-and-place, or a file.
        scenario: String,
        /// Only these controllers (labels or law names), repeatable.
        #[arg(long = "controller")]
        controllers: Vec<String>,
        /// Override the duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Output directory (default: runs/NAME-UNIXTIME).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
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
    Rt(rt_cmd::RtArgs),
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
}

#[derive(Subcommand, Debug)]
enum RobotCmd {
    /// Print a robot description as TOML (`veloce`, `delta` or a file).
    Show {
        /// Robot.
        name: String,
    },
}

/// CLI errors.
#[derive(Debug)]
pub enum CliError {
    /// Bad input: exit code 2.
    Input(String),
    /// A run did not complete: exit code 1.
    Failed(String),
}

fn unix_time() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn sim_err(e: pkm_sim::run::SimError) -> CliError {
    CliError::Input(e.to_string())
}

fn report_status(reports: &[ScenarioReport]) -> Result<(), CliError> {
    let failed: Vec<String> = reports
        .iter()
        .flat_map(|r| {
            r.results
                .iter()
                .filter(|x| !x.status.is_completed())
                .map(move |x| format!("{} / {}: {}", r.scenario.name, x.label, x.status.describe()))
        })
        .collect();
    if failed.is_empty() {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "{} run(s) did not complete:\n  {}",
            failed.len(),
            failed.join("\n  ")
        )))
    }
}

fn reproduce(
    out: Option<PathBuf>,
    duration: Option<f64>,
    controllers: Vec<String>,
    quiet: bool,
) -> Result<(), CliError> {
    let root = out.unwrap_or_else(|| PathBuf::from(format!("runs/reproduce-{}", unix_time())));
    pkm_sim::output::create_run_dir(&root).map_err(sim_err)?;
    let mut items = Vec::new();
    for name in ["paper-s1", "paper-s2"] {
        let (sc, base) = scenario::load(name).map_err(|e| CliError::Input(e.to_string()))?;
        items.push((sc, base, root.join(name)));
    }
    let opts = RunOptions {
        controllers,
        duration,
        quiet,
    };
    let reports = run_scenarios(&items, &opts).map_err(sim_err)?;
    let mut md = String::from("# pkm reproduce: the paper's Tables III and IV\n\n");
    md.push_str("Table III is scenario paper-s1 (nominal), Table IV is paper-s2 (0.5 kg payload). Each scenario's directory holds its report with the figures, the CSV series and summary.json.\n\n");
    for (rep, table) in reports.iter().zip(["Table III", "Table IV"]) {
        let t = rep.tables_markdown();
        println!("{table} ({}):\n", rep.scenario.name);
        println!("{t}");
        md.push_str(&format!(
            "## {table}\n\n{t}\n[full report]({}/report.md)\n\n",
            rep.scenario.name
        ));
    }
    write_atomic(&root.join("report.md"), md.as_bytes()).map_err(sim_err)?;
    for rep in &reports {
        let wall: f64 = rep.results.iter().map(|r| r.wall_s).sum();
        eprintln!(
            "{}: {} runs, {:.2} s of run loops in total",
            rep.scenario.name,
            rep.results.len(),
            wall
        );
    }
    println!("report: {}", root.join("report.md").display());
    report_status(&reports)
}

fn simulate(
    spec: &str,
    controllers: Vec<String>,
    duration: Option<f64>,
    out: Option<PathBuf>,
    json: bool,
    quiet: bool,
) -> Result<(), CliError> {
    let (sc, base) = scenario::load(spec).map_err(|e| CliError::Input(e.to_string()))?;
    let dir = out.unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}", sc.name, unix_time())));
    let opts = RunOptions {
        controllers,
        duration,
        quiet,
    };
    let reports = run_scenarios(&[(sc, base, dir.clone())], &opts).map_err(sim_err)?;
    let rep = &reports[0];
    if json {
        println!("{}", pkm_sim::output::summary_json(rep));
    } else {
        println!("{}", rep.tables_markdown());
        println!("report: {}", Path::new(&dir).join("report.md").display());
    }
    report_status(&reports)
}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.cmd {
        Cmd::Reproduce {
            out,
            duration,
            controllers,
            quiet,
        } => reproduce(out, duration, controllers, quiet),
        Cmd::Simulate {
            scenario,
            controllers,
            duration,
            out,
            json,
            quiet,
        } => simulate(&scenario, controllers, duration, out, json, quiet),
        Cmd::Scenario { cmd } => match cmd {
            ScenarioCmd::List => {
                for (name, text) in scenario::BUILTIN {
                    let desc = scenario::load_str(text, name)
                        .map(|s| s.description)
                        .unwrap_or_default();
                    println!("{name:<16} {desc}");
                }
                Ok(())
            }
            ScenarioCmd::Show { name } => match scenario::builtin_text(&name) {
                Some(t) => {
                    print!("{t}");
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
            print!("{}", pkm_sim::robot_file::to_toml(r.description()));
            Ok(())
        }
        Cmd::Model { cmd } => model_cmd::run(&cmd),
        Cmd::Plant { cmd } => rt_cmd::plant(&cmd),
        Cmd::Rt(args) => rt_cmd::rt(&args),
    }
}

fn main() -> ExitCode {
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
    }
}
