//! `pkm plant serve` and `pkm rt`: the simulated robot as a UDP plant (real time or lockstep),
//! and the control loop against it (or against the in-process simulation). Every value is
//! checked by the library type it configures (`Limits`, `RunnerConfig`, `ServerConfig`, the
//! conversions of `pkm_rt::config`); this file maps the options onto them and names the option
//! in the error. The plant's command is in `rt_cmd/serve.rs`, what both share in
//! `rt_cmd/common.rs`.

mod common;
mod serve;

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use pkm_model::{AnyRobot, Robot};
use pkm_plant::session::select_controller;
use pkm_plant::{Session, SessionError, SessionOption, SessionOptions, SetupRecord};
use pkm_rt::config as rtconfig;
use pkm_rt::rt_setup;
use pkm_rt::wait::WaitRequest;
use pkm_rt::{OverrunAction, RobotInterface, SafeTorque};
use pkm_sim::run::{load_robot, Prepared};
use pkm_sim::scenario::Scenario;

use crate::CliError;
use common::{apply_rate, input, load, print_rt_items, RtSetupArgs};
pub use serve::{plant, PlantCmd};

/// Overrun action after the grace period.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum OverrunArg {
    /// Count the misses and carry on.
    Continue,
    /// Stop safely after --max-misses consecutive misses.
    Stop,
}

/// Safe-stop torque.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SafeArg {
    /// Zero torque.
    Zero,
    /// Damping torque −D q̇ on the last fresh measurement (see --damping).
    Damping,
}

/// `pkm rt`.
#[derive(Args, Debug)]
pub struct RtArgs {
    /// Scenario: a built-in name or a TOML file (robot, trajectory, controllers).
    #[arg(long)]
    pub scenario: String,
    /// Controller: a label or law name of the scenario, or a law name (default gains).
    #[arg(long)]
    pub controller: String,
    /// The robot: `sim` (in-process simulation), `udp://HOST:PORT` (`pkm plant serve`) or
    /// `ethercat://IFACE` (CiA 402 drives; needs --hw).
    #[arg(long, default_value = "sim")]
    pub plant: String,
    /// The hardware description for `--plant ethercat://IFACE` (see `pkm hw check`).
    #[arg(long)]
    pub hw: Option<PathBuf>,
    /// Lockstep: no clock; each command is sent once the previous period's measurement has
    /// arrived (against `pkm plant serve --lockstep`, or the in-process plant). Gives the
    /// numbers of `pkm simulate`, bit for bit.
    #[arg(long)]
    pub lockstep: bool,
    /// Loop rate (Hz); default the scenario's control_rate (10000 for the built-ins).
    #[arg(long)]
    pub rate: Option<u32>,
    /// Run length (s); default the scenario's duration.
    #[arg(long)]
    pub duration: Option<f64>,
    /// JSON report (default runs/rt-SCENARIO-UNIXTIME-PID.json).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the report as JSON on stdout (the summary then goes to stderr).
    #[arg(long)]
    pub json: bool,
    /// Write the run's 3D replay beside the report (`html`: `REPORT.replay.html`) or not
    /// (`none`); default: the scenario's `outputs.replay`.
    #[arg(long)]
    pub replay: Option<String>,
    /// Fail unless every real-time setup item is applied.
    #[arg(long)]
    pub require_rt: bool,
    /// Real-time setup.
    #[command(flatten)]
    pub rt: RtSetupArgs,
    /// Live view and recording (docs/live.md).
    #[command(flatten)]
    pub live: pkm_live::cli::LiveArgs,
    /// Same as `--wait spin=US` (0: as --wait says).
    #[arg(long, default_value_t = 0.0)]
    pub spin_us: f64,
    /// What to do after the grace period when cycles overrun.
    #[arg(long, value_enum, default_value = "stop")]
    pub overrun: OverrunArg,
    /// Consecutive misses that stop the loop with `--overrun stop`.
    #[arg(long, default_value_t = 10)]
    pub max_misses: u32,
    /// Start-up grace period (s): misses are counted, not acted on; timing statistics start
    /// after it.
    #[arg(long, default_value_t = 0.2)]
    pub grace: f64,
    /// Watchdog: executed periods in a row without a fresh measurement before a safe stop
    /// (100 = 10 ms at 10 kHz).
    #[arg(long, default_value_t = 100)]
    pub watchdog: u32,
    /// UDP: a measurement answering a command more than this many commands old is stale.
    #[arg(long, default_value_t = 10)]
    pub stale_after: u32,
    /// UDP, real time: how long each write waits for the answer (µs); default half a period,
    /// or less with a spin margin: what the margin leaves of the period, less 5 %.
    #[arg(long)]
    pub reply_wait_us: Option<f64>,
    /// Torque after a safe stop.
    #[arg(long, value_enum, default_value = "damping")]
    pub safe_stop: SafeArg,
    /// Damping gain of `--safe-stop damping` (N·m·s/rad).
    #[arg(long, default_value_t = 2.0)]
    pub damping: f64,
    /// How long the safe torque is sent before the session ends (s).
    #[arg(long, default_value_t = 0.05)]
    pub stop_hold: f64,
    /// Torque limit (N·m); default the scenario's actuator torque limit.
    #[arg(long)]
    pub torque_limit: Option<f64>,
    /// Torque-rate limit (N·m/s); default the whole torque limit in 0.1 ms (1.27e6 N·m/s for
    /// 127 N·m): trips on violent jumps only (a blown-up or bang-bang law); set it tighter for
    /// your drives.
    #[arg(long)]
    pub torque_rate_limit: Option<f64>,
    /// Joint speed limit (rad/s); default the scenario's actuator speed limit.
    #[arg(long)]
    pub velocity_limit: Option<f64>,
    /// Joint position window: the reference's range widened by this much (rad).
    #[arg(long, default_value_t = 0.3)]
    pub position_margin: f64,
    /// Joint tracking error limit (rad); default the scenario's divergence threshold.
    #[arg(long)]
    pub tracking_limit: Option<f64>,
    /// How long to wait for the plant's first answer (s) and, with --lockstep, for every
    /// answer.
    #[arg(long, default_value_t = 2.0)]
    pub connect_timeout: f64,
    /// Only the final summary.
    #[arg(long)]
    pub quiet: bool,
}

/// A live session's error: bad settings exit 2, a failure 1.
pub fn live_error(e: pkm_live::LiveError) -> CliError {
    match e {
        pkm_live::LiveError::Input(m) => CliError::Input(m),
        e => CliError::Failed(e.to_string()),
    }
}

// ---------------------------------------------------------------- rt

/// `pkm rt`.
pub fn rt(a: &RtArgs) -> Result<(), CliError> {
    let (mut sc, base) = load(&a.scenario)?;
    apply_rate(&mut sc, a.rate, a.duration)?;
    crate::set_replay(&mut sc, a.replay.as_deref())?;
    match load_robot(&sc, base.as_deref()).map_err(input)? {
        AnyRobot::Three(r) => rt_n::<3>(*r, &sc, base.as_deref(), a),
        AnyRobot::Four(r) => rt_n::<4>(*r, &sc, base.as_deref(), a),
    }
}

/// The flag of `pkm rt` that sets each session option: one exhaustive match, so that a new
/// option cannot be left without its flag.
fn rt_flag(o: SessionOption) -> String {
    match o {
        SessionOption::Rate => "--rate",
        SessionOption::RecordRate => "metrics.record_rate",
        SessionOption::Grace => "--grace",
        SessionOption::Overrun => "--max-misses",
        SessionOption::Watchdog => "--watchdog",
        SessionOption::StaleAfter => "--stale-after",
        SessionOption::ReplyWait => "--reply-wait-us",
        SessionOption::SafeTorque => "--damping",
        SessionOption::StopHold => "--stop-hold",
        SessionOption::TorqueLimit => "--torque-limit",
        SessionOption::TorqueRateLimit => "--torque-rate-limit",
        SessionOption::VelocityLimit => "--velocity-limit",
        SessionOption::PositionMargin => "--position-margin",
        SessionOption::TrackingLimit => "--tracking-limit",
        SessionOption::ConnectTimeout => "--connect-timeout",
        SessionOption::Wait => "--wait",
    }
    .to_string()
}

/// A session error in `pkm rt`'s words: bad input (exit 2) unless the robot failed.
fn session_error(e: SessionError) -> CliError {
    match e {
        SessionError::Robot { .. } => CliError::Failed(e.to_string()),
        e => CliError::Input(e.describe_with(rt_flag)),
    }
}

impl RtArgs {
    /// The session options these flags give (the library's defaults where a flag has none).
    fn session_options(&self, wait: &WaitRequest) -> Result<SessionOptions, CliError> {
        let reply_wait_s = match self.reply_wait_us {
            // `--reply-wait-us` is checked in its own unit, as typed
            Some(us) => Some(rtconfig::to_ns("--reply-wait-us", us, 1e3, true).map_err(input)? as f64 * 1e-9),
            None => None,
        };
        for (flag, v) in [("--grace", self.grace), ("--stop-hold", self.stop_hold)] {
            rtconfig::to_cycles(flag, v, 1).map_err(input)?;
        }
        rtconfig::to_ns("--connect-timeout", self.connect_timeout, 1e9, false).map_err(input)?;
        Ok(SessionOptions {
            lockstep: self.lockstep,
            grace_s: self.grace,
            overrun: match self.overrun {
                OverrunArg::Continue => OverrunAction::Continue,
                OverrunArg::Stop => OverrunAction::Stop {
                    consecutive: self.max_misses,
                },
            },
            watchdog_periods: self.watchdog,
            stale_after: self.stale_after,
            reply_wait_s,
            safe_torque: match self.safe_stop {
                SafeArg::Zero => SafeTorque::Zero,
                SafeArg::Damping => SafeTorque::Damping { gain: self.damping },
            },
            stop_hold_s: self.stop_hold,
            torque_limit: self.torque_limit,
            torque_rate_limit: self.torque_rate_limit,
            velocity_limit: self.velocity_limit,
            position_margin: self.position_margin,
            tracking_limit: self.tracking_limit,
            connect_timeout_s: self.connect_timeout,
            wait: match wait {
                WaitRequest::Forced(m) => Some(*m),
                _ => None,
            },
            watch_signals: true,
        })
    }
}

/// What `--plant` names.
enum PlantTarget<'a> {
    Sim,
    Udp(&'a str),
    Ethercat,
}

fn plant_target(plant: &str) -> Result<PlantTarget<'_>, CliError> {
    if plant == "sim" {
        Ok(PlantTarget::Sim)
    } else if let Some(hp) = plant.strip_prefix("udp://") {
        Ok(PlantTarget::Udp(hp))
    } else if plant.starts_with("ethercat://") {
        Ok(PlantTarget::Ethercat)
    } else {
        Err(CliError::Input(format!(
            "--plant {plant}: allowed `sim`, `udp://HOST:PORT` or `ethercat://IFACE`"
        )))
    }
}

/// What a live session gives the run: the frames' sink, the session, the tuning ring's
/// receiver and the tuner (each `None` when not asked for).
type LiveParts<const N: usize> = (
    Option<pkm_rt::FrameSink<N>>,
    Option<pkm_live::LiveSession>,
    Option<pkm_rt::TuningRx<N>>,
    Option<pkm_live::SharedTuner>,
);

/// The live page of a run (served with `--live`), or none if the robot cannot be drawn
/// (said on stderr; the protocol is served all the same).
pub fn live_page(info: &pkm_live::RunInfo, robot: &pkm_model::RobotDescription) -> Option<std::sync::Arc<[u8]>> {
    let title = format!("{} / {}", info.scenario, info.controller);
    match pkm_sim::live_page::live_page_html(&title, robot) {
        Ok(html) => Some(std::sync::Arc::from(html.into_bytes())),
        Err(e) => {
            eprintln!("live: no live page ({e}); Foxglove clients can still connect");
            None
        }
    }
}

/// Starts `--live` / `--record` / `--tune` when asked for; with `--tune`, the scenario's
/// `[tuning]` is checked for this law first (its errors located in the file).
fn start_live<const N: usize>(
    session: &Session<N>,
    prepared: &Prepared<N>,
    (sc, base): (&Scenario, Option<&Path>),
    label: &str,
    config: &pkm_control::ControllerConfig,
    a: &RtArgs,
) -> Result<LiveParts<N>, CliError> {
    let live_info = pkm_live::RunInfo {
        scenario: sc.name.clone(),
        scenario_toml: pkm_live::scenario_toml(sc),
        controller: label.to_string(),
        law: config.law().to_string(),
        gains: serde_json::to_value(config).unwrap_or_default(),
        rate_hz: session.rate_hz(),
        plant: a.plant.clone(),
    };
    let tune = if a.live.tuning.tune {
        // the scenario's [tuning] for this law, its errors located in the file
        session.tuning_bounds().map_err(session_error)?;
        let (resolved, label) = (sc.resolved(base).map_err(input)?, label.to_string());
        let saver: pkm_live::tune::Saver = Box::new(move |c: &pkm_control::ControllerConfig| {
            let mut s = resolved.clone();
            s.controllers.insert(label.clone(), c.clone());
            Ok(s.to_toml())
        });
        Some(pkm_live::cli::TuneContext {
            config,
            section: &sc.tuning,
            saver,
        })
    } else {
        None
    };
    let page = a
        .live
        .view
        .live
        .as_ref()
        .and_then(|_| live_page(&live_info, &prepared.robot.description));
    Ok(
        match a
            .live
            .start(&prepared.robot, &live_info, a.lockstep, tune, page)
            .map_err(live_error)?
        {
            Some(s) => (Some(s.frames), Some(s.session), s.tuning, s.tuner),
            None => (None, None, None, None),
        },
    )
}

/// `--require-rt`: every real-time setup item applied, or the run does not start (the setup is
/// undone).
fn check_require_rt(a: &RtArgs, items: &[rt_setup::RtItem]) -> Result<(), CliError> {
    if !a.require_rt {
        return Ok(());
    }
    let refused: Vec<String> = items
        .iter()
        .filter(|i| !i.applied)
        .map(|i| format!("{}: {}", i.item, i.detail))
        .collect();
    if a.rt.no_rt {
        rt_setup::relax();
        return Err(CliError::Failed("--require-rt with --no-rt: nothing was set up".into()));
    }
    if !refused.is_empty() {
        rt_setup::relax();
        return Err(CliError::Failed(format!(
            "--require-rt: {} item(s) refused:\n  {}",
            refused.len(),
            refused.join("\n  ")
        )));
    }
    Ok(())
}

/// The robot interface the session runs against: the in-process plant, the UDP plant, or the
/// EtherCAT drives (the bus up to OP and configured; enabled by the run). On an error the
/// real-time setup is undone.
fn open_robot_interface<const N: usize>(
    session: &mut Session<'_, N>,
    target: &PlantTarget,
    choice: Option<&pkm_rt::wait::WaitChoice>,
    a: &RtArgs,
) -> Result<Box<dyn RobotInterface<N>>, CliError> {
    // the loop's period: the drives' SYNC0 cycle
    let period = std::time::Duration::from_nanos(session.period_ns());
    let robot_if: Result<Option<Box<dyn RobotInterface<N>>>, SessionError> = choice
        .map_or(Ok(()), |c| session.set_wait(c.mode))
        .and_then(|_| match target {
            PlantTarget::Sim => Ok(Some(Box::new(session.sim_plant()?) as Box<dyn RobotInterface<N>>)),
            PlantTarget::Udp(hp) => Ok(Some(Box::new(session.udp_plant(hp)?) as Box<dyn RobotInterface<N>>)),
            PlantTarget::Ethercat => Ok(None),
        });
    match robot_if {
        Ok(Some(r)) => Ok(r),
        // CiA 402 drives over EtherCAT: the bus up to OP and configured (enabled by the run)
        Ok(None) => match pkm_ethercat::open_robot::<N>(&a.plant, a.hw.as_deref(), period) {
            Ok(r) => Ok(r),
            Err(e) => {
                rt_setup::relax();
                Err(match e {
                    pkm_ethercat::OpenError::Input(m) => CliError::Input(m),
                    pkm_ethercat::OpenError::Failed(m) => CliError::Failed(m),
                })
            }
        },
        Err(SessionError::Robot { source, .. }) => {
            rt_setup::relax();
            Err(CliError::Input(format!("--plant {}: {source}", a.plant)))
        }
        Err(e) => {
            rt_setup::relax();
            Err(session_error(e))
        }
    }
}

fn rt_n<const N: usize>(robot: Robot<N>, sc: &Scenario, base: Option<&Path>, a: &RtArgs) -> Result<(), CliError> {
    let (label, config) = select_controller(sc, &a.controller)
        .map_err(|e| CliError::Input(format!("--controller {}: {e}", a.controller)))?;
    let wait_request = a.rt.wait_request(a.spin_us)?;
    let opts = a.session_options(&wait_request)?;
    let prepared = Prepared::<N>::new(robot, sc, base).map_err(input)?;
    let mut session = Session::new(&prepared, &label, &config, opts).map_err(session_error)?;
    let target = plant_target(&a.plant)?;
    let out_path = a.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "runs/rt-{}-{}-{}.json",
            sc.name,
            crate::unix_time(),
            std::process::id()
        ))
    });

    // the live view and the recording, on threads started before the real-time setup (so that
    // they inherit neither its priority nor its CPU)
    let (frames, live, tuning, tuner) = start_live(&session, &prepared, (sc, base), &label, &config, a)?;

    // real-time setup (the environment is read before it, so that it shows every CPU), then
    // the calibration on this thread; the robot after it (its waiting depends on the choice)
    let environment = rt_setup::environment();
    let (request, items, choice) = a.rt.apply(true, a.lockstep, session.period_ns(), wait_request)?;
    let robot_if = open_robot_interface(&mut session, &target, choice.as_ref(), a)?;
    let plant_name = robot_if.describe();
    if !a.quiet {
        print_rt_items(&items, choice.as_ref(), a.lockstep, "rt");
    }
    check_require_rt(a, &items)?;
    pkm_rt::install_stop_signals();
    if !a.quiet {
        eprintln!(
            "rt: {} / {label} ({}) at {} Hz for {} s against {plant_name}{}; Ctrl-C stops safely",
            sc.name,
            config.law(),
            session.rate_hz(),
            sc.duration,
            if a.lockstep { ", lockstep" } else { "" }
        );
    }
    let setup = SetupRecord {
        requested: Some(request),
        items,
        environment: Some(environment),
        wait: choice,
    };
    let run = session.run_live(robot_if, setup, frames, tuning);
    rt_setup::relax();
    let mut run = run.map_err(|e| match e {
        SessionError::Robot { .. } => CliError::Failed(e.to_string()),
        e => session_error(e),
    })?;
    // a recording that could not be completed is reported after the report is safe
    let save = a.live.tuning.tune_save.is_some();
    let (live_summary, live_failure) = match pkm_live::cli::finish(live, tuner.as_ref(), save) {
        Ok(s) => (s, None),
        Err(e) => (None, Some(e)),
    };
    if let Some(l) = &live_summary {
        run.report.settings["live"] = serde_json::to_value(l).unwrap_or_default();
        if let Some(t) = &l.tuning {
            run.report.settings["tuning"] = serde_json::to_value(t).unwrap_or_default();
        }
    }

    // the report, and the 3D replay beside it (a failure to write the replay is reported
    // after the report is safe)
    let replay_error = run
        .write(&prepared, &out_path)
        .map_err(|e| CliError::Failed(e.to_string()))?;
    let summary = run.report.summary();
    if a.json {
        out!("{}", run.json());
        eprint!("{summary}");
    } else {
        out!("{}", summary.trim_end_matches('\n'));
    }
    eprintln!("report: {}", out_path.display());
    if let Some(r) = &run.report.replay {
        eprintln!("replay: {r}");
    }
    if let Some(e) = live_failure {
        return Err(CliError::Failed(format!("{e} (the report was written)")));
    }
    if let Some(e) = replay_error {
        return Err(CliError::Failed(format!(
            "the replay was not written: {e} (the report was)"
        )));
    }
    match run.stop_words() {
        None => Ok(()),
        Some(w) => Err(CliError::Failed(w)),
    }
}
