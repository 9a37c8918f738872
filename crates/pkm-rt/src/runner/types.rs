//! The loop's settings and what a run produces.

use std::time::Duration;

use pkm_control::Reference;
use pkm_model::{Theta, Vector};
use pkm_traj::metrics::{EstimateSummary, Metrics};
use pkm_traj::reference::ReferenceTable;

use crate::config::{check_rate, ConfigError};
use crate::histogram::LogHistogram;
use crate::interface::LinkStats;
use crate::supervisor::StopCause;
use crate::wait::WaitMode;

/// Most tracking samples kept (10⁶: 1000 s at a 1 kHz record rate); later ones are not
/// recorded, so that the record never reallocates (or locks much memory) in the loop.
pub const MAX_RECORDS: u64 = 1_000_000;

/// Where the loop gets the reference of cycle `k`.
pub trait ReferenceSource<const N: usize> {
    /// The reference at cycle `k` (time `k · T_s`).
    fn reference(&self, k: usize) -> Reference<N>;
}

impl<const N: usize> ReferenceSource<N> for ReferenceTable<N> {
    #[inline(always)]
    fn reference(&self, k: usize) -> Reference<N> {
        ReferenceTable::reference(self, k)
    }
}

/// A constant reference (tests, benchmarks).
#[derive(Clone, Copy, Debug)]
pub struct ConstantReference<const N: usize>(pub Reference<N>);

impl<const N: usize> ReferenceSource<N> for ConstantReference<N> {
    #[inline(always)]
    fn reference(&self, _k: usize) -> Reference<N> {
        self.0
    }
}

/// What to do after the grace period when cycles overrun.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OverrunAction {
    /// Count misses and carry on.
    Continue,
    /// Stop safely after this many consecutive misses.
    Stop {
        /// Consecutive misses that stop the loop.
        consecutive: u32,
    },
}

/// The overrun policy (as Simulink Real-Time's): a start-up grace period, then an action.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OverrunPolicy {
    /// Cycles at the start during which misses are counted but never acted on, and timing
    /// statistics are not recorded (cold caches, page faults, the plant's first answers).
    pub grace_cycles: u64,
    /// After the grace period.
    pub action: OverrunAction,
}

impl OverrunPolicy {
    /// Human-readable form.
    pub fn describe(&self) -> String {
        match self.action {
            OverrunAction::Continue => format!("continue (grace {} cycles)", self.grace_cycles),
            OverrunAction::Stop { consecutive } => {
                format!(
                    "stop after {consecutive} consecutive misses (grace {} cycles)",
                    self.grace_cycles
                )
            }
        }
    }
}

/// Settings of the loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunnerConfig {
    /// Loop rate (Hz).
    pub rate_hz: u32,
    /// Cycles to run.
    pub cycles: u64,
    /// How to wait for each deadline ([`crate::wait::choose`] picks it for this machine).
    pub wait: WaitMode,
    /// Lockstep: no deadlines, one plant period per answered command (see the module doc).
    pub lockstep: bool,
    /// Overrun policy.
    pub overrun: OverrunPolicy,
    /// Watchdog budget: periods without a fresh measurement before a safe stop.
    pub watchdog_periods: u32,
    /// Cycles of safe torque after a stop, before the session ends.
    pub stop_hold_cycles: u64,
    /// Record the tracking sample every this many cycles.
    pub record_every: u64,
    /// How long [`RobotInterface::start`](crate::RobotInterface::start) may take.
    pub start_timeout: Duration,
    /// Stop on SIGINT / SIGTERM (needs [`crate::install_stop_signals`]).
    pub watch_signals: bool,
}

impl RunnerConfig {
    /// Defaults for `rate_hz` and `cycles`: sleep only, real time, stop after 10 consecutive
    /// misses after a 0.2 s grace, watchdog 100 periods, 0.05 s of safe torque after a stop,
    /// 1 kHz tracking record. Check the result with [`RunnerConfig::validate`] (the runner
    /// does).
    pub fn new(rate_hz: u32, cycles: u64) -> Self {
        let r = rate_hz as u64;
        Self {
            rate_hz,
            cycles,
            wait: WaitMode::Sleep,
            lockstep: false,
            overrun: OverrunPolicy {
                grace_cycles: r / 5,
                action: OverrunAction::Stop { consecutive: 10 },
            },
            watchdog_periods: 100,
            stop_hold_cycles: (r / 20).max(1),
            record_every: (r / 1000).max(1),
            start_timeout: Duration::from_secs(2),
            watch_signals: false,
        }
    }

    /// The period (s), `1 / rate` (as the simulator's `T_s`).
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz as f64
    }

    /// Checks every setting: rate 1 to 100 000 Hz, `record_every` ≥ 1, watchdog ≥ 1 period,
    /// ≥ 1 consecutive miss to stop, a start timeout > 0, a spin margin > 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_rate("rate_hz", self.rate_hz)?;
        if self.record_every == 0 {
            return Err(ConfigError::new("record_every", 0, "≥ 1 cycle"));
        }
        if self.watchdog_periods == 0 {
            return Err(ConfigError::new("watchdog_periods", 0, "≥ 1 period"));
        }
        if let OverrunAction::Stop { consecutive: 0 } = self.overrun.action {
            return Err(ConfigError::new("overrun.consecutive", 0, "≥ 1 consecutive miss"));
        }
        if self.start_timeout.is_zero() {
            return Err(ConfigError::new("start_timeout", "0 s", "a timeout > 0"));
        }
        if let WaitMode::Spin { margin_ns: 0 } = self.wait {
            return Err(ConfigError::new("wait", "spin=0", "a spin margin > 0 (or sleep)"));
        }
        Ok(())
    }
}

/// Timing statistics of a run.
#[derive(Clone, Debug, Default)]
pub struct Telemetry {
    /// Wake-up lateness (ns).
    pub lateness: LogHistogram,
    /// Wake-up to wake-up interval (ns).
    pub period: LogHistogram,
    /// Controller step (ns).
    pub compute: LogHistogram,
    /// Time in `read` + `write` (ns).
    pub io: LogHistogram,
    /// Command-to-measurement round trip, when the interface measures it (ns).
    pub round_trip: LogHistogram,
    /// Wake-up to end of the cycle's work (ns).
    pub busy: LogHistogram,
    /// Deadline misses after the grace period.
    pub misses: u64,
    /// Deadline misses during the grace period.
    pub grace_misses: u64,
    /// Longest run of consecutive misses (after the grace period).
    pub max_consecutive_misses: u32,
    /// Cycles skipped because whole periods were lost.
    pub skipped_cycles: u64,
    /// First cycle that missed its deadline after the grace period.
    pub first_miss_cycle: Option<u64>,
    /// Cycles without a fresh measurement.
    pub missing_measurements: u64,
    /// Longest run of cycles without a fresh measurement.
    pub max_missing_run: u64,
    /// With a spin margin under SCHED_FIFO: the margin it started with, the smallest the
    /// [`SpinBudget`](crate::wait::SpinBudget) brought it to, and the highest running share of a 100 ms window (ns, ns,
    /// share).
    pub spin_budget: Option<(u64, u64, f64)>,
}

/// One tracking sample (at the record rate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Record<const N: usize> {
    /// Cycle.
    pub cycle: u64,
    /// Measured joints (the last measurement).
    pub q: Vector<N>,
    /// Desired joints.
    pub q_d: Vector<N>,
    /// Desired pose.
    pub x_d: Vector<N>,
    /// Command sent.
    pub tau: Vector<N>,
    /// The controller's estimates after its step (adaptive laws).
    pub theta: Option<Theta>,
}

/// A safe stop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopEvent {
    /// Why.
    pub cause: StopCause,
    /// Cycle at which it was detected.
    pub cycle: u64,
    /// Control time `cycle · T_s` (s).
    pub t: f64,
    /// Wall-clock time since the loop started (s).
    pub wall_s: f64,
}

/// How the run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum RunStatus {
    /// All cycles ran.
    Completed,
    /// A safe stop.
    Stopped(StopEvent),
}

/// Everything the run produced.
#[derive(Clone, Debug)]
pub struct RunOutcome<const N: usize> {
    /// How it ended.
    pub status: RunStatus,
    /// Control cycles executed (without the stop hold).
    pub cycles_run: u64,
    /// Index reached (cycles run + skipped).
    pub last_cycle: u64,
    /// Wall-clock duration of the loop (s).
    pub elapsed_s: f64,
    /// Timing.
    pub telemetry: Telemetry,
    /// Tracking samples.
    pub records: Vec<Record<N>>,
    /// Torque total variation `Σ_k Σ_j |τ_j,k − τ_j,k−1|` (N·m).
    pub torque_tv: f64,
    /// Link counters.
    pub link: Option<LinkStats>,
    /// The safe torque of the stop hold.
    pub stop_torque: Vector<N>,
    /// The tracking metrics over the metric window (with [`Runner::with_tracking`](crate::Runner::with_tracking); `None`
    /// without it, or when no sample was recorded in the window); the true-state fields are NaN
    /// (the controller does not see the true state).
    pub metrics: Option<Metrics>,
    /// The same over the steady window, if the recorder has one and it holds samples.
    pub steady_metrics: Option<Metrics>,
    /// How the adaptive estimates converged (adaptive laws, with [`Runner::with_tracking`](crate::Runner::with_tracking)).
    pub estimates: Option<EstimateSummary>,
}
