//! The plant server's settings, its summary and its errors: what a user sets and reads.

use pkm_sim::scenario::ScenarioError;
use pkm_traj::metrics::Metrics;
use serde::{Deserialize, Serialize};

use pkm_rt::config::{check_rate, ConfigError};
use pkm_rt::histogram::HistogramSummary;
use pkm_rt::protocol::RejectCounts;
use pkm_rt::wait::WaitMode;

/// What the plant does when commands stop arriving (or the session ends). The default is
/// [`BrakeMode::Hold`]: what a robot's servo drives do when they are disabled (their holding
/// brakes engage), so that the end of every session — a finished run, a safe stop, a
/// controller gone — leaves the arms where they were, as on the real robot. [`BrakeMode::Zero`]
/// lets the simulated arms fall under gravity until the simulation reaches a pose it cannot
/// evaluate: a configured fall, reported as such, never a fault of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum BrakeMode {
    /// Zero torque: the robot falls under gravity (motors without holding brakes).
    Zero,
    /// `τ = −D q̇`: the robot sinks slowly.
    Damping {
        /// D (N·m·s/rad).
        gain: f64,
    },
    /// Holding brakes: the joints are locked where they are (the default).
    #[default]
    Hold,
}

impl BrakeMode {
    /// Human-readable form.
    pub fn describe(&self) -> String {
        match self {
            BrakeMode::Zero => "zero torque".into(),
            BrakeMode::Damping { gain } => format!("damping torque (D = {gain} N·m·s/rad)"),
            BrakeMode::Hold => "holding brakes (joints locked)".into(),
        }
    }
}

/// Settings of the server.
#[derive(Clone, Debug, PartialEq)]
pub struct ServerConfig {
    /// Address to bind (`127.0.0.1:0` picks a free port).
    pub bind: String,
    /// Plant rate (Hz).
    pub rate_hz: u32,
    /// Brake behaviour.
    pub brake: BrakeMode,
    /// No valid command for this long → brake (ns).
    pub command_timeout_ns: u64,
    /// A command computed from a measurement older than this is stale (ns).
    pub stale_ns: u64,
    /// Fault injection: drop every n-th reply (0 = never).
    pub drop_every: u64,
    /// Fault injection: delay every n-th reply (0 = never) by `delay_ns`.
    pub delay_every: u64,
    /// Delay of the delayed replies (ns).
    pub delay_ns: u64,
    /// Exit after the first session ends.
    pub once: bool,
    /// Exit after this long (s) in any case.
    pub max_run_s: Option<f64>,
    /// Lockstep: one plant period per applied command, no clock.
    pub lockstep: bool,
    /// How to wait between ticks (real time only).
    pub wait: WaitMode,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1:5500".into(),
            rate_hz: 10_000,
            brake: BrakeMode::Hold,
            command_timeout_ns: 10_000_000,
            stale_ns: 10_000_000,
            drop_every: 0,
            delay_every: 0,
            delay_ns: 0,
            once: false,
            max_run_s: None,
            lockstep: false,
            wait: WaitMode::Sleep,
        }
    }
}

impl ServerConfig {
    /// Checks every setting: rate 1 to 100 000 Hz, command timeout and staleness bound > 0,
    /// a finite damping gain ≥ 0, a delay for delayed replies, a finite `max_run_s` > 0, a
    /// spin margin > 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_rate("rate_hz", self.rate_hz)?;
        if self.command_timeout_ns == 0 {
            return Err(ConfigError::new("command_timeout_ns", 0, "a timeout > 0"));
        }
        if self.stale_ns == 0 {
            return Err(ConfigError::new("stale_ns", 0, "a bound > 0"));
        }
        if let BrakeMode::Damping { gain } = self.brake {
            if !(gain.is_finite() && gain >= 0.0) {
                return Err(ConfigError::new(
                    "brake.gain",
                    gain,
                    "a finite damping gain ≥ 0 N·m·s/rad",
                ));
            }
        }
        if self.delay_every > 0 && self.delay_ns == 0 {
            return Err(ConfigError::new("delay_ns", 0, "a delay > 0 when delay_every is set"));
        }
        if let Some(m) = self.max_run_s {
            if !(m.is_finite() && m > 0.0) {
                return Err(ConfigError::new("max_run_s", m, "a finite duration > 0 s"));
            }
        }
        if let WaitMode::Spin { margin_ns: 0 } = self.wait {
            return Err(ConfigError::new("wait", "spin=0", "a spin margin > 0 (or sleep)"));
        }
        Ok(())
    }
}

/// The tracking metrics of one session, from the true plant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionReport {
    /// Session id (hexadecimal).
    pub session: String,
    /// The controller's address.
    pub client: String,
    /// Plant periods simulated in the session.
    pub ticks: u64,
    /// Commands applied in the session.
    pub applied: u64,
    /// How it ended.
    pub end: String,
    /// First time (s) the true joint error exceeded the scenario's divergence threshold.
    pub diverged_at_s: Option<f64>,
    /// The metrics over the scenario's metric window, from the measured and the true state
    /// (the plant does not see the controller's estimates); `None` if no sample was recorded.
    pub metrics: Option<Metrics>,
    /// The same over the scenario's steady window, if it has one and it holds samples.
    pub steady_metrics: Option<Metrics>,
}

/// Counters of a server run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ServerSummary {
    /// Bound address.
    pub addr: String,
    /// Plant rate (Hz).
    pub rate_hz: u32,
    /// Lockstep or real time.
    pub lockstep: bool,
    /// How the server waited (`sleep`, `spin=M`, `poll`).
    pub wait: String,
    /// Sessions started.
    pub sessions: u64,
    /// Plant periods simulated.
    pub ticks: u64,
    /// Ticks processed more than one period late.
    pub late_ticks: u64,
    /// Times the schedule was resynchronised after falling more than 100 ms behind.
    pub resyncs: u64,
    /// Datagrams received (valid or not).
    pub received: u64,
    /// Commands applied.
    pub applied: u64,
    /// Rejected datagrams by reason (stale commands are answered, with the STALE flag, but
    /// not applied).
    pub rejected: RejectCounts,
    /// Replies sent.
    pub replies: u64,
    /// Replies dropped by the `drop_every` fault injection.
    pub dropped: u64,
    /// Replies delayed by the `delay_every` fault injection.
    pub delayed: u64,
    /// Times the command timeout engaged the brake.
    pub brake_events: u64,
    /// Sessions ended by the controller (STOP).
    pub stops: u64,
    /// Plant failures during a session (the simulation could not go on while commands were
    /// applied).
    pub faults: u64,
    /// Simulations that stopped after a session ended, the brake (`zero` or `damping`)
    /// having let the arms fall until the simulated robot could not be evaluated: the brake
    /// behaviour as configured, not a fault.
    #[serde(default)]
    pub falls_after_brake: u64,
    /// Tick lateness (real time).
    pub tick_lateness: HistogramSummary,
    /// The spin margin's budget (real time, spin mode).
    #[serde(default)]
    pub spin_budget: Option<pkm_rt::report::SpinBudgetReport>,
    /// One report per session.
    pub session_reports: Vec<SessionReport>,
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum BindError {
    /// A setting is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A setting of the simulated robot (sensors, actuators, integrator, disturbance) is out
    /// of range.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The socket could not be bound or configured.
    #[error("{bind}: {source}")]
    Io {
        /// The address asked for.
        bind: String,
        /// The OS error.
        source: std::io::Error,
    },
}
