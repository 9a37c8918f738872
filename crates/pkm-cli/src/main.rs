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
mod rt_cmd;
mod study_cmd;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Arc;

use clap::{Parser, Subcommand};
use pkm_sim::experiment::{
    any_interrupted, incomplete_runs, prepare_scenarios, PreparedBatch, RunOptions, ScenarioReport,
};
use pkm_sim::output::{self, write_atomic};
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

static STDOUT_CLOSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Writes a line to stdout; a closed pipe is not an error of the command (see `out!`).
fn write_stdout(line: &str) {
    use std::io::Write;
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut o = std::io::stdout().lock();
    if let Err(e) = writeln!(o, "{line}") {
        STDOUT_CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("warning: writing to stdout: {e}");
        }
    }
}

fn unix_time() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn sim_err(e: pkm_sim::run::SimError) -> CliError {
    if e.is_input() {
        CliError::Input(e.to_string())
    } else {
        CliError::Failed(e.to_string())
    }
}

/// Where the process stands with Ctrl-C, SIGTERM and SIGHUP (one state, so that the signal
/// handler and the command never disagree about who handles an interrupt).
static INTERRUPT_STATE: AtomicU8 = AtomicU8::new(IMMEDIATE);
/// No command takes interrupts cooperatively (start-up, or a command without a stop flag): an
/// interrupt ends the process at once with code 130; nothing has been written yet.
const IMMEDIATE: u8 = 0;
/// The command watches [`stop_flag`]: the first interrupt sets it.
const COOPERATIVE: u8 = 1;
/// The first interrupt arrived: the runs are stopping and writing what they recorded; a second
/// one ends the process at once.
const STOPPING: u8 = 2;
/// The handler is ending the process.
const EXITING: u8 = 3;

/// The stop flag the cooperative commands hand to their runs.
fn stop_flag_cell() -> &'static Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| Arc::new(AtomicBool::new(false)))
}

/// Installs the interrupt handler: the first thing `main` does, before any work, so that no
/// interrupt finds the process without it. Until a command asks for [`stop_flag`] an interrupt
/// exits at once with code 130 (nothing has been written: the commands that write a run
/// directory take the flag before they make it).
fn install_interrupt_handler() {
    let installed = ctrlc::set_handler(move || loop {
        match INTERRUPT_STATE.load(Ordering::SeqCst) {
            COOPERATIVE => {
                if INTERRUPT_STATE
                    .compare_exchange(COOPERATIVE, STOPPING, Ordering::SeqCst, Ordering::SeqCst)
                    .is_ok()
                {
                    stop_flag_cell().store(true, Ordering::SeqCst);
                    eprintln!("\ninterrupted: stopping the runs and writing what they recorded (interrupt again to quit at once)");
                    return;
                }
            }
            IMMEDIATE => {
                if INTERRUPT_STATE
                    .compare_exchange(IMMEDIATE, EXITING, Ordering::SeqCst, Ordering::SeqCst)
                    .is_ok()
                {
                    eprintln!("\ninterrupted");
                    std::process::exit(130);
                }
            }
            STOPPING => {
                INTERRUPT_STATE.store(EXITING, Ordering::SeqCst);
                eprintln!("\nstopped at once (second interrupt): the runs' outputs may be incomplete");
                std::process::exit(130);
            }
            _ => return,
        }
    });
    if let Err(e) = installed {
        eprintln!("warning: Ctrl-C will not stop the runs cleanly: {e}");
    }
    unblock_interrupts();
}

/// Unblocks SIGINT, SIGTERM and SIGHUP in the main thread, now that the handler is in place: a
/// parent that starts `pkm` with them blocked (a supervisor closing the start-up window, or
/// the tests) has an interrupt sent at any moment since the exec delivered here, to the
/// handler, instead of the default action. Threads started from now on inherit the mask.
#[cfg(unix)]
#[allow(unsafe_code)]
fn unblock_interrupts() {
    // SAFETY: `set` is initialised by sigemptyset before sigaddset and pthread_sigmask read
    // it; the old-mask pointer may be null. These calls only change this thread's signal mask.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaddset(&mut set, sig);
        }
        libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut());
    }
}

#[cfg(not(unix))]
fn unblock_interrupts() {}

/// The stop flag of `simulate`, `reproduce`, `sweep` and `tune`: from this call on, the first
/// Ctrl-C or SIGTERM asks the runs to stop (they end within a fraction of a second and their
/// outputs are written); a second one quits at once. An interrupt that arrived before the call
/// has already ended the process (or is ending it: then this call does not return).
fn stop_flag() -> Arc<AtomicBool> {
    if INTERRUPT_STATE
        .compare_exchange(IMMEDIATE, COOPERATIVE, Ordering::SeqCst, Ordering::SeqCst)
        .is_err()
        && INTERRUPT_STATE.load(Ordering::SeqCst) == EXITING
    {
        // the handler is calling exit(130)
        loop {
            std::thread::park();
        }
    }
    stop_flag_cell().clone()
}

/// True once an interrupt asked the runs to stop.
fn interrupted() -> bool {
    stop_flag_cell().load(Ordering::SeqCst)
}

/// The error of an interrupt that came before anything was written.
fn interrupted_before_start() -> CliError {
    CliError::Interrupted("interrupted before any run started: nothing was written".into())
}

/// Warns about runs that would write a lot.
fn warn_large_outputs(batch: &PreparedBatch) {
    for plan in batch.plan(false) {
        if plan.outputs.total_bytes > output::LARGE_OUTPUT_BYTES {
            eprintln!(
                "warning: {} will write about {} ({} series files); set outputs.csv = false or lower metrics.record_rate to write less (`pkm scenario check` lists the files)",
                plan.name,
                output::human_bytes(plan.outputs.total_bytes),
                plan.controllers.len()
            );
        }
    }
}

/// The exit status of finished runs: interrupted (130), runs that did not complete or files
/// that could not be written (1), or success; warnings about saturation on stderr.
fn report_status(reports: &[ScenarioReport], extra_failures: &[(String, String)]) -> Result<(), CliError> {
    for rep in reports {
        for r in &rep.results {
            for w in r.saturation.warnings() {
                eprintln!("warning: {} / {}: {w}", rep.scenario.name, r.label);
            }
            if let Some(e) = &r.series_error {
                eprintln!("error: {} / {}: time series: {e}", rep.scenario.name, r.label);
            }
        }
    }
    let mut write_failures: Vec<String> = Vec::new();
    for rep in reports {
        if !rep.write_failures.is_empty() {
            write_failures.push(format!(
                "could not write {} (kept in {}: {})",
                rep.write_failures
                    .iter()
                    .map(|(p, m)| format!("{p}: {m}"))
                    .collect::<Vec<_>>()
                    .join("; "),
                rep.dir.display(),
                output::kept_files(&rep.dir).join(", ")
            ));
        }
    }
    for (p, m) in extra_failures {
        write_failures.push(format!("could not write {p}: {m}"));
    }
    let series_failed = reports
        .iter()
        .any(|rep| rep.results.iter().any(|r| r.series_error.is_some()));
    let failed = incomplete_runs(reports);
    if any_interrupted(reports) {
        return Err(CliError::Interrupted(format!(
            "interrupted; the outputs of what ran are written:\n  {}",
            failed.join("\n  ")
        )));
    }
    if interrupted() {
        // the interrupt came after the last run had ended, while the outputs were written
        return Err(CliError::Interrupted(
            "interrupted after every run had ended; every output is written".into(),
        ));
    }
    let mut msgs = Vec::new();
    if !failed.is_empty() {
        msgs.push(format!(
            "{} run(s) did not complete:\n  {}",
            failed.len(),
            failed.join("\n  ")
        ));
    }
    msgs.extend(write_failures);
    if series_failed && msgs.is_empty() {
        msgs.push("some time series could not be written (see above)".into());
    }
    if msgs.is_empty() {
        Ok(())
    } else {
        Err(CliError::Failed(msgs.join("\n")))
    }
}

/// Applies `--replay` to a scenario's outputs.
pub(crate) fn set_replay(sc: &mut scenario::Scenario, replay: Option<&str>) -> Result<(), CliError> {
    if let Some(r) = replay {
        sc.outputs.replay = r
            .parse()
            .map_err(|e: String| CliError::Input(format!("--replay: {e}")))?;
    }
    Ok(())
}

/// The rate of `pkm reproduce`'s CSV series unless `--series-rate` says otherwise (Hz): 18
/// runs of 100 s at 50 Hz write about 60 MB of CSV, at the 1 kHz record rate 1.2 GB.
const REPRODUCE_SERIES_RATE_HZ: f64 = 50.0;

/// What the CSV series of a command are: none, or at a rate (`None`: the record rate).
#[derive(Clone, Copy, Debug)]
struct SeriesChoice {
    write: bool,
    rate_hz: Option<f64>,
}

/// Applies `--series-rate` (checked by the library: a divisor of each scenario's record rate).
fn set_series(batch: &mut PreparedBatch, series: SeriesChoice) -> Result<(), CliError> {
    batch
        .set_series_rate(series.rate_hz)
        .map_err(|e| CliError::Input(format!("--series-rate: {e}")))
}

fn reproduce(
    out: Option<PathBuf>,
    duration: Option<f64>,
    controllers: Vec<String>,
    quiet: bool,
    replay: Option<&str>,
    series: SeriesChoice,
) -> Result<(), CliError> {
    let names = ["paper-s1", "paper-s2"];
    let mut items = Vec::new();
    for name in names {
        let (mut sc, base) = scenario::load(name).map_err(|e| CliError::Input(e.to_string()))?;
        set_replay(&mut sc, replay)?;
        sc.outputs.csv &= series.write;
        items.push((sc, base, PathBuf::from(name)));
    }
    let opts = RunOptions {
        controllers,
        duration,
        quiet,
        stop: Some(stop_flag()),
        keep_series: false,
    };
    // everything is checked before the output directory is made
    let mut batch = prepare_scenarios(&items, &opts).map_err(sim_err)?;
    set_series(&mut batch, series)?;
    if interrupted() {
        return Err(interrupted_before_start());
    }
    warn_large_outputs(&batch);
    let root = match out {
        Some(o) => o,
        None => output::new_run_dir(Path::new("runs"), "reproduce").map_err(sim_err)?,
    };
    let _claim = output::claim_run_dir(&root).map_err(sim_err)?;
    for (i, name) in names.iter().enumerate() {
        batch.set_dir(i, root.join(name));
    }
    let reports = batch.run().map_err(sim_err)?;
    let mut md = String::from("# pkm reproduce: the paper's Tables III and IV\n\n");
    md.push_str("Table III is scenario paper-s1 (nominal), Table IV is paper-s2 (0.5 kg payload). Each scenario's directory holds its report with the figures (the paper's Fig. 3-5 for paper-s1, Fig. 6-8 for paper-s2), the CSV series and summary.json.\n\n");
    md.push_str(&match (series.write, series.rate_hz) {
        (false, _) => "No CSV series were written (`--no-series`).\n\n".to_string(),
        (true, Some(hz)) => format!("The CSV series `series-LABEL.csv` hold a row every {} ms ({hz} Hz); the metrics, tables, plots and replays use every sample of the 1 kHz record (`--series-rate 1000` writes them all).\n\n", 1e3 / hz),
        (true, None) => "The CSV series `series-LABEL.csv` hold every recorded sample (the record rate).\n\n".to_string(),
    });
    for (rep, table) in reports.iter().zip(["Table III", "Table IV"]) {
        let t = rep.tables_markdown();
        out!("{table} ({}):\n", rep.scenario.name);
        out!("{t}");
        md.push_str(&format!(
            "## {table}\n\n{t}\n{}[full report]({}/report.md)\n\n",
            rep.paper_comparison_markdown(),
            rep.scenario.name
        ));
    }
    let mut extra = Vec::new();
    let report = root.join("report.md");
    if let Err(pkm_sim::run::SimError::Write { failures, .. }) = write_atomic(&report, md.as_bytes()) {
        extra.extend(failures);
    }
    for rep in &reports {
        let wall: f64 = rep.results.iter().map(|r| r.wall_s).sum();
        eprintln!(
            "{}: {} runs, {:.2} s of run loops in total",
            rep.scenario.name,
            rep.results.len(),
            wall
        );
    }
    out!("report: {}", report.display());
    report_status(&reports, &extra)
}

fn simulate(
    spec: &str,
    controllers: Vec<String>,
    duration: Option<f64>,
    out: Option<PathBuf>,
    json: bool,
    quiet: bool,
    replay: Option<&str>,
    series: SeriesChoice,
) -> Result<(), CliError> {
    let (mut sc, base) = scenario::load(spec).map_err(|e| CliError::Input(e.to_string()))?;
    set_replay(&mut sc, replay)?;
    sc.outputs.csv &= series.write;
    let name = sc.name.clone();
    let opts = RunOptions {
        controllers,
        duration,
        quiet,
        stop: Some(stop_flag()),
        keep_series: false,
    };
    let placeholder = out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&name));
    // everything is checked before the output directory is made
    let mut batch = prepare_scenarios(&[(sc, base, placeholder)], &opts).map_err(sim_err)?;
    set_series(&mut batch, series)?;
    if interrupted() {
        return Err(interrupted_before_start());
    }
    warn_large_outputs(&batch);
    let dir = match out {
        Some(o) => o,
        None => output::new_run_dir(Path::new("runs"), &output::slug(&name)).map_err(sim_err)?,
    };
    batch.set_dir(0, dir.clone());
    let reports = batch.run().map_err(sim_err)?;
    let rep = &reports[0];
    if json {
        out!("{}", pkm_sim::output::summary_json(rep));
    } else {
        out!("{}", rep.tables_markdown());
        out!("report: {}", Path::new(&dir).join("report.md").display());
        let replay = Path::new(&dir).join("replay.html");
        if replay.exists() {
            out!("replay: {}", replay.display());
        }
    }
    report_status(&reports, &[])
}

fn check(
    spec: &str,
    duration: Option<f64>,
    controllers: Vec<String>,
    no_trial: bool,
    json: bool,
) -> Result<(), CliError> {
    let (sc, base) = scenario::load(spec).map_err(|e| CliError::Input(e.to_string()))?;
    let name = sc.name.clone();
    let opts = RunOptions {
        controllers,
        duration,
        quiet: true,
        stop: None,
        keep_series: false,
    };
    let batch = prepare_scenarios(&[(sc, base, PathBuf::from("runs").join(&name))], &opts).map_err(sim_err)?;
    let plans = batch.plan(!no_trial);
    if json {
        out!("{}", serde_json::to_string_pretty(&plans).unwrap_or_default());
        return Ok(());
    }
    for p in &plans {
        out!("{}: valid.", p.name);
        out!(
            "  robot {} ({} DOF); {} s at {} Hz = {} control steps per run, {} recorded samples",
            p.robot,
            p.dof,
            p.duration_s,
            p.control_rate_hz,
            p.steps,
            p.recorded_samples
        );
        out!("  controllers:");
        for (i, (label, law)) in p.controllers.iter().enumerate() {
            let cost = match p.step_cost_us[i] {
                Some(us) => format!("{us:.2} µs per step, ≈ {:.1} s for the run", us * 1e-6 * p.steps as f64),
                None => "not timed".into(),
            };
            out!("    {label} ({law}): {cost}");
        }
        if let Some(cpu) = p.cpu_time_s() {
            let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
            let par = p.controllers.len().min(cores).max(1);
            out!(
                "  estimated run time: ≈ {:.1} s of CPU, ≈ {:.1} s on {par} core(s), plus writing the files (from a 1 s trial of each controller on this machine)",
                cpu,
                cpu / par as f64
            );
        }
        out!(
            "  outputs (estimated), in a new directory such as runs/{}-YYYYMMDD-HHMMSS:",
            output::slug(&p.name)
        );
        for (f, b) in &p.outputs.files {
            out!("    {f}: {}", output::human_bytes(*b));
        }
        out!("    total: {}", output::human_bytes(p.outputs.total_bytes));
        if p.outputs.total_bytes > output::LARGE_OUTPUT_BYTES {
            out!(
                "  warning: more than {}: set outputs.csv = false or lower metrics.record_rate to write less",
                output::human_bytes(output::LARGE_OUTPUT_BYTES)
            );
        }
    }
    Ok(())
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
