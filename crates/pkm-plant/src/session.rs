//! A real-time session: a prepared scenario, one of its controllers, a robot behind
//! [`RobotInterface`] and the session's options in; the run's report out. What `pkm rt` does
//! between reading its options and printing the summary, so that every caller (the CLI, the
//! tests, a user's program) gets the same defaults, the same checks and the same report.
//!
//! ```text
//! SessionOptions ──► Session::new ──► (real-time setup, Session::set_wait) ──► Session::run(robot)
//!  (defaults beside      checks every option,              the caller's            │
//!   their fields)        builds the controller,                                   ▼
//!                        supervisor and loop settings                 SessionRun { report, outcome }
//!                                                                          └─► SessionRun::write
//! ```
//!
//! Every option that can be refused has a [`SessionOption`]: an error names it as a value of
//! that enum (never by its message text), and the caller words it in its own terms (the CLI
//! names the flag). [`SessionOption::ALL`] is the one list of them.

use std::path::Path;
use std::time::Duration;

use pkm_control::tunable::{build_tunable, TuningBounds};
use pkm_control::{build, ControllerConfig};
use pkm_rt::config::{self as rtconfig, ConfigError};
use pkm_rt::frames::FrameSink;
use pkm_rt::rt_setup::{RtEnvironment, RtItem, RtRequest};
use pkm_rt::tuning::TuningRx;
use pkm_rt::{
    Limits, MonotonicClock, OverrunPolicy, RobotError, RobotInterface, RtReport, RunOutcome, RunStatus, Runner,
    RunnerConfig, Supervisor, TrackingReport, UdpClient, UdpClientConfig, WaitChoice, WaitMode,
};
use pkm_sim::replay::{write_replay, ReplayError, ReplayFormat, ReplayMeta, ReplayRun};
use pkm_sim::run::{Prepared, SimError};
use pkm_sim::scenario::{Scenario, ScenarioError};

pub use crate::session_options::{SessionOption, SessionOptions};
use crate::sim_plant::SimPlant;

/// Why a session could not be set up or run.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// An option (or the scenario value it depends on) was refused. `field` is the setting of
    /// the runtime's type that refused it, when it is not the option itself.
    #[error("{}", describe_invalid(option.name(), field.as_deref(), value, allowed))]
    Invalid {
        /// The option.
        option: SessionOption,
        /// The runtime's setting that refused it, if it is not the option itself.
        field: Option<String>,
        /// The value, as given.
        value: String,
        /// What is allowed.
        allowed: &'static str,
    },
    /// A runtime setting refused that no option of the session sets (a defect, reported as
    /// such rather than hidden).
    #[error("{0}")]
    Config(ConfigError),
    /// The controller's gains are invalid.
    #[error("{label}: {source}")]
    Controller {
        /// The controller's label.
        label: String,
        /// Why.
        source: pkm_control::ConfigError,
    },
    /// The scenario's simulated robot could not be built.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The robot could not be reached, or failed while running.
    #[error("{plant}: {source}")]
    Robot {
        /// The robot's description.
        plant: String,
        /// Why.
        source: RobotError,
    },
}

fn describe_invalid(option: &str, field: Option<&str>, value: &str, allowed: &str) -> String {
    match field {
        Some(f) => format!("{option}: {f} = {value}: allowed {allowed}"),
        None => format!("{option} = {value}: allowed {allowed}"),
    }
}

impl SessionError {
    /// The error worded with the caller's name for each option (the CLI's flags): `name`
    /// replaces [`SessionOption::name`].
    pub fn describe_with(&self, name: impl Fn(SessionOption) -> String) -> String {
        match self {
            SessionError::Invalid {
                option,
                field,
                value,
                allowed,
            } => describe_invalid(&name(*option), field.as_deref(), value, allowed),
            e => e.to_string(),
        }
    }

    /// A refusal of `option` by its own conversion (the option is the field).
    fn own(option: SessionOption, e: ConfigError) -> Self {
        SessionError::Invalid {
            option,
            field: None,
            value: e.value,
            allowed: e.allowed,
        }
    }

    /// A refusal by a runtime type's check, traced back to the option that set it.
    fn of(e: ConfigError) -> Self {
        match SessionOption::of_field(&e.field) {
            Some(option) => SessionError::Invalid {
                option,
                field: Some(e.field),
                value: e.value,
                allowed: e.allowed,
            },
            None => SessionError::Config(e),
        }
    }
}

/// The scenario's controller named `name`: a label, else the first controller of that law,
/// else the law itself with its default gains. `Err` lists what the scenario has.
pub fn select_controller(sc: &Scenario, name: &str) -> Result<(String, ControllerConfig), String> {
    if let Some((l, c)) = sc.controllers.iter().find(|(l, _)| l.as_str() == name) {
        return Ok((l.clone(), c.clone()));
    }
    if let Some((l, c)) = sc.controllers.iter().find(|(_, c)| c.law() == name) {
        return Ok((l.clone(), c.clone()));
    }
    match ControllerConfig::default_for(name) {
        Ok(c) => Ok((name.to_string(), c)),
        Err(_) => {
            let known: Vec<String> = sc
                .controllers
                .iter()
                .map(|(l, c)| format!("{l} ({})", c.law()))
                .collect();
            Err(format!(
                "not in scenario {} (it has: {}) and not a law name ({})",
                sc.name,
                known.join(", "),
                pkm_control::LAW_NAMES.join(", ")
            ))
        }
    }
}

/// What the caller's real-time setup did, for the report.
#[derive(Clone, Debug, Default)]
pub struct SetupRecord {
    /// What was asked of the real-time setup.
    pub requested: Option<RtRequest>,
    /// Each item of the setup, applied or refused.
    pub items: Vec<RtItem>,
    /// The machine, read before the setup pinned this thread.
    pub environment: Option<RtEnvironment>,
    /// The waiting strategy chosen, and why.
    pub wait: Option<WaitChoice>,
}

/// A session, checked and ready to run.
pub struct Session<'p, const N: usize> {
    prepared: &'p Prepared<N>,
    label: String,
    config: ControllerConfig,
    opts: SessionOptions,
    rate: u32,
    runner: RunnerConfig,
    limits: Limits<N>,
    supervisor: Supervisor<N>,
    connect_ns: u64,
    reply_wait_ns: Option<u64>,
}

impl<'p, const N: usize> Session<'p, N> {
    /// Checks every option against the prepared scenario and builds the controller's
    /// configuration check, the supervisor and the loop's settings. Nothing is started.
    pub fn new(
        prepared: &'p Prepared<N>,
        label: &str,
        config: &ControllerConfig,
        opts: SessionOptions,
    ) -> Result<Self, SessionError> {
        let sc = &prepared.scenario;
        let rate = rtconfig::whole_rate("control_rate", sc.control_rate)
            .map_err(|e| SessionError::own(SessionOption::Rate, e))?;
        let ts = 1.0 / rate as f64;
        build(config, &prepared.robot, ts).map_err(|source| SessionError::Controller {
            label: label.to_string(),
            source,
        })?;
        let torque_max = opts.torque_limit.unwrap_or(sc.actuators.torque_limit);
        let limits = Limits::around_reference(
            (0..prepared.table.steps).map(|k| prepared.table.sample(k).q),
            opts.position_margin,
            opts.velocity_limit
                .unwrap_or(sc.actuators.speed_limit_rpm * 2.0 * std::f64::consts::PI / 60.0),
            torque_max,
            opts.torque_rate_limit.unwrap_or(torque_max / 1e-4),
            opts.tracking_limit.unwrap_or(sc.metrics.divergence_joint_error),
        )
        .map_err(SessionError::of)?;
        let supervisor = Supervisor::new(limits, opts.safe_torque, ts).map_err(SessionError::of)?;

        let mut runner = RunnerConfig::new(rate, prepared.table.steps as u64);
        runner.lockstep = opts.lockstep;
        runner.overrun = OverrunPolicy {
            grace_cycles: rtconfig::to_cycles("grace_s", opts.grace_s, rate)
                .map_err(|e| SessionError::own(SessionOption::Grace, e))?,
            action: opts.overrun,
        };
        runner.watchdog_periods = opts.watchdog_periods;
        runner.stop_hold_cycles = rtconfig::to_cycles("stop_hold_s", opts.stop_hold_s, rate)
            .map_err(|e| SessionError::own(SessionOption::StopHold, e))?;
        runner.record_every = ((rate as f64 / sc.metrics.record_rate).round() as u64).max(1);
        let connect_ns = rtconfig::to_ns("connect_timeout_s", opts.connect_timeout_s, 1e9, false)
            .map_err(|e| SessionError::own(SessionOption::ConnectTimeout, e))?;
        runner.start_timeout = Duration::from_nanos(connect_ns);
        runner.watch_signals = opts.watch_signals;
        if let Some(m) = opts.wait {
            runner.wait = m;
        }
        runner.validate().map_err(SessionError::of)?;
        let reply_wait_ns = match opts.reply_wait_s {
            Some(s) => Some(
                rtconfig::to_ns("reply_wait_s", s, 1e9, true)
                    .map_err(|e| SessionError::own(SessionOption::ReplyWait, e))?,
            ),
            None => None,
        };
        Ok(Self {
            prepared,
            label: label.to_string(),
            config: config.clone(),
            opts,
            rate,
            runner,
            limits,
            supervisor,
            connect_ns,
            reply_wait_ns,
        })
    }

    /// The loop's rate (Hz).
    pub fn rate_hz(&self) -> u32 {
        self.rate
    }

    /// The loop's period (ns).
    pub fn period_ns(&self) -> u64 {
        1_000_000_000 / self.rate as u64
    }

    /// The loop's settings.
    pub fn runner_config(&self) -> &RunnerConfig {
        &self.runner
    }

    /// The controller's label.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// The controller's configuration.
    pub fn controller(&self) -> &ControllerConfig {
        &self.config
    }

    /// The waiting strategy the real-time setup chose (after its calibration).
    pub fn set_wait(&mut self, mode: WaitMode) -> Result<(), SessionError> {
        let mut r = self.runner;
        r.wait = mode;
        r.validate().map_err(SessionError::of)?;
        self.runner = r;
        Ok(())
    }

    /// How long a UDP write waits for its answer (ns): the option, else half a period, and
    /// with a spin margin no more than what the margin leaves less 5 % (a cycle that waits
    /// into the next deadline's margin would turn a silent plant into an overrun instead of a
    /// watchdog stop).
    pub fn reply_wait_ns(&self) -> u64 {
        let period_ns = self.period_ns();
        self.reply_wait_ns.unwrap_or(match self.runner.wait {
            WaitMode::Spin { margin_ns } => (period_ns / 2).min(period_ns.saturating_sub(margin_ns + period_ns / 20)),
            _ => period_ns / 2,
        })
    }

    /// The scenario's simulated robot in-process.
    pub fn sim_plant(&self) -> Result<SimPlant<N>, SessionError> {
        Ok(SimPlant::new(self.prepared)?)
    }

    /// A UDP plant at `host_port` (`pkm plant serve`), with the session's answer policy.
    pub fn udp_plant(&self, host_port: &str) -> Result<UdpClient<N>, SessionError> {
        let ucfg = if self.opts.lockstep {
            UdpClientConfig {
                stale_after: self.opts.stale_after,
                ..UdpClientConfig::lockstep(self.connect_ns)
            }
        } else {
            let reply_wait_ns = self.reply_wait_ns();
            UdpClientConfig {
                reply_wait_ns,
                stale_after: self.opts.stale_after,
                // a sleeping receiver adds its wake-up latency to every round trip
                spin_ns: self.runner.wait.answer_poll_ns(reply_wait_ns),
                lockstep: false,
            }
        };
        UdpClient::<N>::connect_checked(host_port, ucfg)
            .map_err(SessionError::of)?
            .map_err(|source| SessionError::Robot {
                plant: format!("udp://{host_port}"),
                source,
            })
    }

    /// Runs the session against `robot` on the monotonic clock and fills the report: the
    /// timing, the supervisor's verdict, the tracking metrics recorded as the simulator
    /// records them, the settings, and `setup` (what the caller's real-time setup did).
    pub fn run<R: RobotInterface<N>>(self, robot: R, setup: SetupRecord) -> Result<SessionRun<N>, SessionError> {
        self.run_with_frames(robot, setup, None)
    }

    /// [`Session::run`], pushing one telemetry frame per cycle into `frames` when given (the
    /// live view and the recording read them on another thread: [`pkm_rt::frames`]).
    pub fn run_with_frames<R: RobotInterface<N>>(
        self,
        robot: R,
        setup: SetupRecord,
        frames: Option<FrameSink<N>>,
    ) -> Result<SessionRun<N>, SessionError> {
        self.run_live(robot, setup, frames, None)
    }

    /// The resolved `[tuning]` of the scenario for this session's controller (its ranges,
    /// steps and ramp: [`pkm_control::tunable::TuningBounds`]); an error is located in the
    /// scenario's file (`tuning.gains.k1` at its line).
    pub fn tuning_bounds(&self) -> Result<TuningBounds<N>, SessionError> {
        Ok(self.prepared.scenario.tuning_bounds::<N>(&self.config)?)
    }

    /// [`Session::run_with_frames`], with the controller's tunable gains set while it runs
    /// from the changes that arrive through `tuning` ([`pkm_rt::tuning`]).
    pub fn run_live<R: RobotInterface<N>>(
        self,
        robot: R,
        setup: SetupRecord,
        frames: Option<FrameSink<N>>,
        tuning: Option<TuningRx<N>>,
    ) -> Result<SessionRun<N>, SessionError> {
        let prepared = self.prepared;
        let ts = 1.0 / self.rate as f64;
        let reply_wait_ns = self.reply_wait_ns();
        let mut ctrl = build_tunable(&self.config, &prepared.robot, ts).map_err(|source| SessionError::Controller {
            label: self.label.clone(),
            source,
        })?;
        let plant = robot.describe();
        let recorder = prepared.recorder(
            ctrl.estimates().map(|_| self.config.adapted()),
            self.runner.record_every,
        );
        let runner = match tuning {
            Some(t) => Runner::new_tunable(
                self.runner,
                ctrl.as_mut(),
                robot,
                MonotonicClock,
                prepared.table.as_ref(),
                self.supervisor,
                t,
            ),
            None => Runner::new(
                self.runner,
                ctrl.as_mut(),
                robot,
                MonotonicClock,
                prepared.table.as_ref(),
                self.supervisor,
            ),
        }
        .map_err(SessionError::of)?
        .with_tracking(&prepared.robot, recorder);
        let mut runner = match frames {
            Some(f) => runner.with_frames(f),
            None => runner,
        };
        let outcome = runner.run().map_err(|source| SessionError::Robot {
            plant: plant.clone(),
            source,
        })?;
        let cfg = &self.runner;
        let record_rate = self.rate as f64 / cfg.record_every as f64;
        let tracking = |m: &pkm_traj::metrics::Metrics| TrackingReport::from_metrics(m, record_rate);
        let mut rep = RtReport::from_outcome(
            &outcome,
            self.rate,
            cfg.overrun.grace_cycles,
            cfg.watchdog_periods,
            cfg.overrun.describe(),
            outcome.metrics.as_ref().map(tracking),
        );
        rep.tracking_steady = outcome.steady_metrics.as_ref().map(tracking);
        let sc = &prepared.scenario;
        rep.scenario = sc.name.clone();
        rep.controller = self.label.clone();
        rep.law = self.config.law().to_string();
        rep.plant = plant;
        rep.lockstep = self.opts.lockstep;
        rep.wait = setup.wait;
        rep.duration_s = sc.duration;
        rep.rt_setup = setup.items;
        rep.environment = setup.environment;
        rep.settings = serde_json::json!({
            "rt_requested": setup.requested,
            "limits": self.limits,
            "safe_torque": self.opts.safe_torque,
            "stop_hold_s": self.opts.stop_hold_s,
            "reply_wait_us": reply_wait_ns as f64 / 1e3,
            "stale_after_commands": self.opts.stale_after,
            "record_every_cycles": cfg.record_every,
        });
        Ok(SessionRun {
            report: rep,
            outcome,
            ts,
        })
    }
}

/// A finished session: its report and the loop's outcome (records, telemetry).
pub struct SessionRun<const N: usize> {
    /// The report (`pkm rt`'s JSON).
    pub report: RtReport,
    /// What the loop returned.
    pub outcome: RunOutcome<N>,
    ts: f64,
}

impl<const N: usize> SessionRun<N> {
    /// Writes the report as JSON at `path` (atomically) and, when the scenario asks for it
    /// (`outputs.replay = "html"`) and the run recorded motion, the 3D replay beside it
    /// (`PATH.replay.html`, named in the report). A replay that could not be written does not
    /// stop the report: it is returned as `Ok(Some(error))`.
    pub fn write(&mut self, prepared: &Prepared<N>, path: &Path) -> Result<Option<ReplayError>, SimError> {
        if let Some(dir) = path.parent() {
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir).map_err(|e| SimError::write(dir, &e))?;
            }
        }
        let mut replay_error = None;
        if prepared.scenario.outputs.replay == ReplayFormat::Html && !self.outcome.records.is_empty() {
            let replay = path.with_extension("replay.html");
            match self.write_replay(prepared, &replay) {
                Ok(_) => self.report.replay = Some(replay.display().to_string()),
                Err(e) => replay_error = Some(e),
            }
        }
        pkm_sim::output::write_atomic(path, self.json().as_bytes())?;
        Ok(replay_error)
    }

    /// The report as JSON (what [`SessionRun::write`] writes).
    pub fn json(&self) -> String {
        serde_json::to_string_pretty(&self.report).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }

    /// The safe stop in words, or `None` if the session completed.
    pub fn stop_words(&self) -> Option<String> {
        match &self.outcome.status {
            RunStatus::Completed => None,
            RunStatus::Stopped(e) => Some(format!(
                "safe stop at t = {:.4} s (cycle {}, {:.3} s after the start): {}",
                e.t,
                e.cycle,
                e.wall_s,
                e.cause.describe(self.ts)
            )),
        }
    }

    /// The replay page of the run: its recorded motion at 100 Hz (the measured joints and
    /// their forward model; the true pose is the plant's, not shown), labelled with the
    /// controller and how the run ended.
    fn write_replay(&self, prepared: &Prepared<N>, path: &Path) -> Result<u64, ReplayError> {
        let (sc, rep) = (&prepared.scenario, &self.report);
        let rate = rep.rate_hz;
        let motion = crate::replay::motion_track(&prepared.robot, &self.outcome.records, rate);
        let description = format!(
            "{} ({}) in {} against {}",
            rep.controller,
            rep.law,
            if rep.lockstep { "lockstep" } else { "real time" },
            rep.plant
        );
        let source = format!(
            "pkm {} rt · scenario hash {} · {} s at {rate} Hz",
            env!("CARGO_PKG_VERSION"),
            &sc.hash()[..16],
            sc.duration
        );
        let meta = ReplayMeta {
            title: &sc.name,
            description: &description,
            source: &source,
        };
        let completed = matches!(self.outcome.status, RunStatus::Completed);
        let outcome_text = match (&rep.status.cause, rep.status.t_s) {
            (Some(c), Some(t)) => format!("safe stop at t = {t:.4} s: {c}"),
            _ => rep.status.status.clone(),
        };
        let run = ReplayRun {
            label: &rep.controller,
            law: &rep.law,
            outcome: outcome_text,
            completed,
            metrics: None,
            motion: &motion,
        };
        write_replay(path, &meta, motion.robot(), &[run])
    }
}

#[cfg(test)]
mod tests;
