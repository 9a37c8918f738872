//! The real-time loop.
//!
//! One cycle `k` (deadline `d_k` from the [`Scheduler`]):
//!
//! 1. wait for `d_k`; lateness = wake-up − `d_k`, period = wake-up − previous wake-up;
//! 2. [`RobotInterface::read`] (never blocks): the newest measurement, fresh when its plant
//!    tick is new; the watchdog stops the loop after more than `watchdog_periods` executed
//!    cycles in a row without a fresh one (a stall of the loop itself counts as one cycle:
//!    it is an overrun, handled by the overrun policy); a braking or faulted plant stops it
//!    at once;
//! 3. supervisor checks on a fresh measurement (position window, speed, tracking error);
//! 4. [`Controller::step`] on the reference of cycle `k` (timed: compute time), when there is
//!    a measurement the controller has not used yet; otherwise the previous command is held
//!    and sent again (a missing sample is held, not extrapolated: stepping the controller on
//!    a frozen measurement against a moving reference would wind it up);
//! 5. supervisor checks on a new command (finite, torque, torque rate);
//! 6. [`RobotInterface::write`] (bounded);
//! 7. overrun check: the cycle ended after `d_{k+1}` is a deadline miss. During the start-up
//!    grace period misses are only counted; after it, the overrun policy either continues or
//!    stops after N consecutive misses. If whole periods were lost, the loop skips to the
//!    latest passed deadline (so the reference stays on wall-clock time, like the plant).
//!
//! On any stop cause (and at the end of the run) the loop sends the supervisor's safe torque
//! for `stop_hold_cycles` more cycles, then ends the session ([`RobotInterface::stop`]).
//! Nothing in a cycle allocates: histograms, the tracking record and the metrics recorder
//! are allocated up front, and the stop causes are `Copy` (test: `tests/alloc.rs`).
//!
//! **Lockstep** ([`RunnerConfig::lockstep`]): no deadlines. Each cycle runs as soon as the
//! previous one ended; the interface's `write` returns only once the plant has answered (the
//! plant advances exactly one period per command), so cycle `k` always has the measurement of
//! plant sample `k` and nothing depends on the wall clock: a lockstep run gives the same
//! numbers as the simulator, bit for bit. Lateness and deadline misses are not recorded; the
//! period histogram is then the cost of one exchange.
//!
//! **Metrics** ([`Runner::with_tracking`]): the loop feeds a
//! [`pkm_traj::recorder::TrackingRecorder`] exactly as the simulator does — the applied torque
//! every cycle, and at each record cycle the measured joints, the reference and the
//! estimates — so that [`RunOutcome::metrics`] are the simulator's metrics of the same run
//! (the controller does not see the true state: the true-state fields are NaN).

use std::time::Duration;

use pkm_control::{Controller, Reference};
use pkm_model::{Robot, Theta, Vector};
use pkm_traj::metrics::{EstimateSummary, Metrics};
use pkm_traj::recorder::TrackingRecorder;
use pkm_traj::reference::ReferenceTable;

use crate::clock::{Clock, Scheduler};
use crate::config::{check_rate, ConfigError};
use crate::frames::{Frame, FrameSink, SupervisorState};
use crate::histogram::LogHistogram;
use crate::interface::{Command, LinkStats, Measurement, RobotError, RobotInterface};
use crate::supervisor::{own_stall, PlantFault, StopCause, Supervisor};
use crate::sys;
use crate::wait::{SpinBudget, WaitMode};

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
    /// How long [`RobotInterface::start`] may take.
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
    /// [`SpinBudget`] brought it to, and the highest running share of a 100 ms window (ns, ns,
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
    /// The tracking metrics over the metric window (with [`Runner::with_tracking`]; `None`
    /// without it, or when no sample was recorded in the window); the true-state fields are NaN
    /// (the controller does not see the true state).
    pub metrics: Option<Metrics>,
    /// The same over the steady window, if the recorder has one and it holds samples.
    pub steady_metrics: Option<Metrics>,
    /// How the adaptive estimates converged (adaptive laws, with [`Runner::with_tracking`]).
    pub estimates: Option<EstimateSummary>,
}

/// The metrics recorder and the robot model it needs for the forward model of the measured
/// joints.
struct Tracking<'a, const N: usize> {
    robot: &'a Robot<N>,
    rec: TrackingRecorder<N>,
    /// Control time reached by the recorded cycles (s): the last one's `t + T_s`.
    until: f64,
}

/// The loop: controller, robot, clock, reference and supervisor.
pub struct Runner<'a, const N: usize, R: RobotInterface<N>, C: Clock> {
    cfg: RunnerConfig,
    ts: f64,
    ctrl: &'a mut dyn Controller<N>,
    robot: R,
    clock: C,
    refs: &'a dyn ReferenceSource<N>,
    sup: Supervisor<N>,
    sched: Scheduler,
    tel: Telemetry,
    records: Vec<Record<N>>,
    tracking: Option<Tracking<'a, N>>,
    budget: Option<SpinBudget>,
    k: u64,
    cycles_run: u64,
    meas: Measurement<N>,
    fresh_cycle: u64,
    missing_run: u64,
    consecutive: u32,
    prev_wake: Option<u64>,
    /// The longest interval between two wake-ups since the last fresh measurement (ns, real
    /// time only): a stall of this process, told apart from a silent plant.
    gap_since_fresh: u64,
    tau: Vector<N>,
    prev_tau: Option<Vector<N>>,
    tv: f64,
    next_record: u64,
    unused: bool,
    started: bool,
    frames: Option<FrameSink<N>>,
}

impl<'a, const N: usize, R: RobotInterface<N>, C: Clock> Runner<'a, N, R, C> {
    /// A loop (allocates its histograms and the tracking record); checks the configuration.
    pub fn new(
        cfg: RunnerConfig,
        ctrl: &'a mut dyn Controller<N>,
        robot: R,
        clock: C,
        refs: &'a dyn ReferenceSource<N>,
        sup: Supervisor<N>,
    ) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let cap = (cfg.cycles / cfg.record_every + 2).min(MAX_RECORDS) as usize;
        let now = clock.now_ns();
        Ok(Self {
            sched: Scheduler::with_wait(now, cfg.rate_hz, cfg.wait),
            ts: cfg.period_s(),
            cfg,
            ctrl,
            robot,
            clock,
            refs,
            sup,
            tel: Telemetry::default(),
            records: Vec::with_capacity(cap),
            tracking: None,
            budget: None,
            k: 0,
            cycles_run: 0,
            meas: Measurement::new(
                pkm_control::JointState {
                    q: Vector::<N>::zeros(),
                    qd: Vector::<N>::zeros(),
                },
                0,
            ),
            fresh_cycle: 0,
            missing_run: 0,
            consecutive: 0,
            prev_wake: None,
            gap_since_fresh: 0,
            tau: Vector::<N>::zeros(),
            prev_tau: None,
            tv: 0.0,
            next_record: 0,
            unused: false,
            started: false,
            frames: None,
        })
    }

    /// Also records the tracking metrics, as the simulator does: `robot` is the controller's
    /// model (for the forward model of the measured joints). The recorder's `record_every`
    /// should be the loop's.
    pub fn with_tracking(mut self, robot: &'a Robot<N>, recorder: TrackingRecorder<N>) -> Self {
        self.tracking = Some(Tracking {
            robot,
            rec: recorder,
            until: 0.0,
        });
        self
    }

    /// Also pushes one [`Frame`] per executed cycle into `sink` (see [`crate::frames`]): wait-free,
    /// allocation-free, a full ring drops and counts.
    pub fn with_frames(mut self, sink: FrameSink<N>) -> Self {
        self.frames = Some(sink);
        self
    }

    /// The robot interface.
    pub fn robot(&self) -> &R {
        &self.robot
    }

    /// The telemetry so far.
    pub fn telemetry(&self) -> &Telemetry {
        &self.tel
    }

    /// The schedule (valid after [`Runner::start`]).
    pub fn scheduler(&self) -> &Scheduler {
        &self.sched
    }

    /// The next cycle's index.
    pub fn cycle_index(&self) -> u64 {
        self.k
    }

    /// Starts the robot's session and anchors the schedule: deadline 0 is now.
    pub fn start(&mut self) -> Result<(), RobotError> {
        let m0 = self.robot.start(self.cfg.start_timeout)?;
        self.meas = m0;
        self.unused = true;
        self.fresh_cycle = 0;
        self.k = 0;
        self.sched = Scheduler::with_wait(self.clock.now_ns(), self.cfg.rate_hz, self.cfg.wait);
        self.budget = match self.cfg.wait {
            WaitMode::Spin { margin_ns } if !self.cfg.lockstep => {
                Some(SpinBudget::new(margin_ns, self.sched.period_ns()))
            }
            _ => None,
        };
        self.started = true;
        Ok(())
    }

    /// One control cycle (see the module documentation); `Some(cause)` to stop.
    #[inline]
    pub fn cycle(&mut self) -> Option<StopCause> {
        let k = self.k;
        let lockstep = self.cfg.lockstep;
        let wake = if lockstep {
            self.clock.now_ns()
        } else if let Some(b) = self.budget.as_mut() {
            let (w, slept) = self.sched.wait_with_margin(&self.clock, k, b.margin_ns());
            b.note(slept, self.prev_wake.map(|p| w.saturating_sub(p)).unwrap_or(0));
            w
        } else {
            self.sched.wait(&self.clock, k)
        };
        let timed = k >= self.cfg.overrun.grace_cycles;
        if timed {
            if !lockstep {
                self.tel.lateness.record(wake.saturating_sub(self.sched.deadline(k)));
            }
            if let Some(p) = self.prev_wake {
                self.tel.period.record(wake.saturating_sub(p));
            }
        }
        let period = self.prev_wake.map_or(0, |p| wake.saturating_sub(p));
        if let (Some(p), false) = (self.prev_wake, lockstep) {
            self.gap_since_fresh = self.gap_since_fresh.max(wake.saturating_sub(p));
        }
        self.prev_wake = Some(wake);
        if self.cfg.watch_signals && sys::signal_pending() {
            return Some(StopCause::Interrupted);
        }
        self.cycles_run += 1;

        // 1. measurement
        let fresh = match self.robot.read(k) {
            Ok(Some(m)) => {
                let fresh = m.tick > self.meas.tick;
                if m.fault {
                    self.meas = m;
                    return Some(StopCause::PlantFault(PlantFault::Reported));
                }
                if m.brake {
                    self.meas = m;
                    return Some(StopCause::PlantBrake {
                        own_stall_ns: self.own_stall(),
                    });
                }
                if let Some(rtt) = m.round_trip_ns {
                    if timed {
                        self.tel.round_trip.record(rtt);
                    }
                }
                if fresh || m.tick == self.meas.tick {
                    self.meas = m;
                }
                fresh
            }
            Ok(None) => false,
            Err(e) => return Some(cause_of(e)),
        };
        let t_read = self.clock.now_ns();
        if fresh {
            self.fresh_cycle = k;
            self.missing_run = 0;
            self.gap_since_fresh = 0;
        } else if k > self.fresh_cycle {
            self.tel.missing_measurements += 1;
            self.missing_run += 1;
            if self.missing_run > self.tel.max_missing_run {
                self.tel.max_missing_run = self.missing_run;
            }
            // counted in executed cycles: a stall of the loop itself is an overrun, not a
            // silent plant
            if self.missing_run > self.cfg.watchdog_periods as u64 {
                return Some(StopCause::Watchdog {
                    periods: self.missing_run,
                    budget: self.cfg.watchdog_periods,
                    last_fresh_cycle: self.fresh_cycle,
                    own_stall_ns: self.own_stall(),
                });
            }
        }

        // 2. supervision of the measurement
        let reference = self.refs.reference(k as usize);
        if fresh {
            if let Err(c) = self.sup.check_measurement(&self.meas.state) {
                return Some(c);
            }
            if let Err(c) = self.sup.check_tracking(&self.meas.state.q, &reference.q) {
                return Some(c);
            }
        }

        // 3. control, on a measurement the controller has not seen yet; otherwise the last
        // command is held (sample and hold of the missing measurement)
        if fresh {
            self.unused = true;
        }
        let stepped = self.unused;
        let t = k as f64 * self.ts;
        if stepped {
            self.unused = false;
            if let Err(e) = self.ctrl.step(t, &self.meas.state, &reference, &mut self.tau) {
                return Some(StopCause::Controller(e));
            }
        }
        let t_ctrl = self.clock.now_ns();
        if stepped {
            if let Err(c) = self.sup.check_torque(k, &self.tau) {
                return Some(c);
            }
        }

        // 4. command
        let cmd = Command {
            cycle: k,
            torque: self.tau,
            ack_tick: self.meas.tick,
            safe: false,
        };
        if let Err(e) = self.robot.write(&cmd) {
            return Some(cause_of(e));
        }
        let end = self.clock.now_ns();

        // 5. bookkeeping
        if let Some(p) = &self.prev_tau {
            self.tv += (self.tau - p).abs().sum();
        }
        self.prev_tau = Some(self.tau);
        if let Some(tr) = self.tracking.as_mut() {
            tr.rec.control_step(t, &self.tau);
            tr.until = t + self.ts;
        }
        if k >= self.next_record {
            // at the first executed cycle of each record interval (skipped cycles lose none)
            self.next_record = (k / self.cfg.record_every + 1) * self.cfg.record_every;
            let theta = self.ctrl.estimates();
            if let Some(tr) = self.tracking.as_mut() {
                // a measured pose the forward model cannot place is left out of the metrics
                // (the supervisor's position window is what guards the robot)
                let _ = tr.rec.record(
                    tr.robot,
                    t,
                    &self.meas.state.q,
                    &reference.q,
                    &reference.x,
                    None,
                    &self.tau,
                    theta,
                );
            }
            if self.records.len() < self.records.capacity() {
                self.records.push(Record {
                    cycle: k,
                    q: self.meas.state.q,
                    q_d: reference.q,
                    x_d: reference.x,
                    tau: self.tau,
                    theta,
                });
            }
        }
        if self.frames.is_some() {
            self.push_frame(k, wake, period, (stepped, t_ctrl - t_read), fresh, &reference);
        }
        if timed {
            if stepped {
                self.tel.compute.record(t_ctrl - t_read);
            }
            self.tel.io.record((t_read - wake) + (end - t_ctrl));
            self.tel.busy.record(end - wake);
        }

        // 6. overruns (real time only)
        if lockstep {
            self.k = k + 1;
            return None;
        }
        let next = self.sched.deadline(k + 1);
        if end > next {
            if !timed {
                self.tel.grace_misses += 1;
            } else {
                self.tel.misses += 1;
                if self.tel.first_miss_cycle.is_none() {
                    self.tel.first_miss_cycle = Some(k);
                }
                self.consecutive += 1;
                if self.consecutive > self.tel.max_consecutive_misses {
                    self.tel.max_consecutive_misses = self.consecutive;
                }
                if let OverrunAction::Stop { consecutive } = self.cfg.overrun.action {
                    if self.consecutive >= consecutive {
                        return Some(StopCause::Overrun {
                            consecutive: self.consecutive,
                        });
                    }
                }
            }
            if end >= self.sched.deadline(k + 2) {
                // (never past the end of the run)
                let j = self.sched.index_at(end).min(self.cfg.cycles.max(k + 1));
                self.tel.skipped_cycles += j - (k + 1);
                self.k = j;
                return None;
            }
        } else {
            self.consecutive = 0;
        }
        self.k = k + 1;
        None
    }

    /// The telemetry frame of cycle `k` (with [`Runner::with_frames`]).
    #[inline]
    fn push_frame(
        &mut self,
        k: u64,
        wake: u64,
        period: u64,
        (stepped, compute): (bool, u64),
        fresh: bool,
        reference: &Reference<N>,
    ) {
        let Some(sink) = self.frames.as_mut() else { return };
        let lateness = if self.cfg.lockstep {
            0
        } else {
            wake.saturating_sub(self.sched.deadline(k))
        };
        sink.push(&Frame {
            cycle: k,
            t: k as f64 * self.ts,
            q: self.meas.state.q,
            q_d: reference.q,
            x_d: reference.x,
            tau: self.tau,
            s: self.ctrl.sliding_variable().unwrap_or(Vector::<N>::repeat(f64::NAN)),
            theta: self.ctrl.estimates().unwrap_or(Theta::repeat(f64::NAN)),
            lateness_ns: lateness,
            period_ns: period,
            compute_ns: if stepped { compute } else { 0 },
            round_trip_ns: if fresh { self.meas.round_trip_ns } else { None },
            state: if fresh {
                SupervisorState::Running
            } else {
                SupervisorState::Holding
            },
            misses: self.tel.misses,
            missing_measurements: self.tel.missing_measurements,
            skipped_cycles: self.tel.skipped_cycles,
            dropped_frames: 0,
        });
    }

    /// A stall of this process since the last fresh measurement longer than the watchdog
    /// budget ([`crate::supervisor::own_stall`] on the loop's own wake-up times); `None` in
    /// lockstep (no clock).
    fn own_stall(&self) -> Option<u64> {
        if self.cfg.lockstep {
            return None;
        }
        let period = self.sched.period_ns();
        own_stall(self.gap_since_fresh, period, period * self.cfg.watchdog_periods as u64)
    }

    /// Runs the loop to the end or to a safe stop, then holds the safe torque and ends the
    /// session. Fails only if the session cannot start.
    pub fn run(&mut self) -> Result<RunOutcome<N>, RobotError> {
        if !self.started {
            self.start()?;
        }
        let t0 = self.clock.now_ns();
        let mut status = RunStatus::Completed;
        while self.k < self.cfg.cycles {
            if let Some(cause) = self.cycle() {
                let now = self.clock.now_ns();
                status = RunStatus::Stopped(StopEvent {
                    cause,
                    cycle: self.k,
                    t: self.k as f64 * self.ts,
                    wall_s: (now - t0) as f64 * 1e-9,
                });
                break;
            }
        }
        let elapsed_s = (self.clock.now_ns() - t0) as f64 * 1e-9;
        let last_cycle = self.k;
        if let (Some(b), WaitMode::Spin { margin_ns }) = (&self.budget, self.cfg.wait) {
            self.tel.spin_budget = Some((margin_ns, b.min_margin_ns(), b.max_running_share()));
        }
        let stop_torque = self.safe_stop(&status);
        let recorded = self
            .tracking
            .as_ref()
            .map(|tr| tr.rec.finish(tr.until))
            .unwrap_or_default();
        Ok(RunOutcome {
            status,
            cycles_run: self.cycles_run,
            last_cycle,
            elapsed_s,
            telemetry: std::mem::take(&mut self.tel),
            records: std::mem::take(&mut self.records),
            torque_tv: self.tv,
            link: self.robot.link_stats(),
            stop_torque,
            metrics: recorded.metrics,
            steady_metrics: recorded.steady,
            estimates: recorded.estimates,
        })
    }

    /// The stop sequence after the loop ended with `status`: the supervisor's safe torque for
    /// `stop_hold_cycles` cycles (none when the link or the plant is gone), then the session's
    /// end ([`RobotInterface::stop`]). Returns the safe torque sent last. Allocates nothing.
    pub fn safe_stop(&mut self, status: &RunStatus) -> Vector<N> {
        let link_dead = matches!(
            status,
            RunStatus::Stopped(StopEvent {
                cause: StopCause::Link(_) | StopCause::PlantFault(_),
                ..
            })
        );
        let mut torque = Vector::<N>::zeros();
        let mut k = self.k + 1;
        for _ in 0..self.cfg.stop_hold_cycles {
            if link_dead {
                break;
            }
            if !self.cfg.lockstep {
                self.sched.wait(&self.clock, k);
            }
            if let Ok(Some(m)) = self.robot.read(k) {
                if m.tick > self.meas.tick {
                    self.fresh_cycle = k;
                }
                self.meas = m;
            }
            let fresh = k.saturating_sub(self.fresh_cycle) <= self.cfg.watchdog_periods as u64;
            torque = self.sup.safe_torque(&self.meas.state, fresh);
            let cmd = Command {
                cycle: k,
                torque,
                ack_tick: self.meas.tick,
                safe: true,
            };
            if self.robot.write(&cmd).is_err() {
                break;
            }
            k += 1;
        }
        let cmd = Command {
            cycle: k,
            torque,
            ack_tick: self.meas.tick,
            safe: true,
        };
        let _ = self.robot.stop(&cmd);
        torque
    }
}

fn cause_of(e: RobotError) -> StopCause {
    match e {
        RobotError::Plant { t, error } => StopCause::PlantFault(PlantFault::Simulation { t, error }),
        other => StopCause::Link(other),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::MockClock;
    use crate::interface::NullRobot;
    use crate::supervisor::{Limits, SafeTorque};
    use pkm_control::{ControlError, JointState, Snapshot};
    use pkm_model::Theta;
    use std::sync::Arc;

    struct Fixed {
        tau: f64,
        fail_at: Option<u64>,
        steps: u64,
        work_ns: u64,
        clock: Option<Arc<MockClock>>,
    }

    impl Controller<2> for Fixed {
        fn law(&self) -> &'static str {
            "fixed"
        }
        fn step(
            &mut self,
            _t: f64,
            _m: &JointState<2>,
            _r: &Reference<2>,
            torque: &mut Vector<2>,
        ) -> Result<(), ControlError> {
            self.steps += 1;
            if let Some(c) = &self.clock {
                c.advance(self.work_ns);
            }
            if Some(self.steps) == self.fail_at {
                return Err(ControlError::NonFiniteOutput { law: "fixed" });
            }
            *torque = Vector::<2>::repeat(self.tau);
            Ok(())
        }
        fn reset(&mut self) {}
        fn snapshot(&self) -> Snapshot<2> {
            Snapshot {
                law: "fixed",
                steps: self.steps,
                integral: Vector::<2>::zeros(),
                theta: Theta::zeros(),
                x_guess: None,
                warm_start: None,
            }
        }
        fn restore(&mut self, _s: &Snapshot<2>) -> Result<(), ControlError> {
            Ok(())
        }
    }

    fn limits() -> Limits<2> {
        Limits {
            q_min: Vector::<2>::repeat(-1.0),
            q_max: Vector::<2>::repeat(1.0),
            qd_max: 10.0,
            torque_max: 10.0,
            torque_rate_max: 1e9,
            tracking_max: 1.0,
        }
    }

    fn reference() -> ConstantReference<2> {
        ConstantReference(Reference::at_rest(Vector::<2>::zeros(), Vector::<2>::zeros()))
    }

    fn state() -> JointState<2> {
        JointState {
            q: Vector::<2>::zeros(),
            qd: Vector::<2>::zeros(),
        }
    }

    #[test]
    fn completes_and_counts_cycles() {
        let clock = Arc::new(MockClock::new(1_000, |_| 2_000));
        let mut ctrl = Fixed {
            tau: 1.0,
            fail_at: None,
            steps: 0,
            work_ns: 10_000,
            clock: Some(clock.clone()),
        };
        let refs = reference();
        let mut cfg = RunnerConfig::new(10_000, 5_000);
        cfg.overrun.grace_cycles = 0;
        let mut r = Runner::new(
            cfg,
            &mut ctrl,
            NullRobot::new(state()),
            clock.clone(),
            &refs,
            Supervisor::new(limits(), SafeTorque::Zero, 1e-4).unwrap(),
        )
        .unwrap();
        let out = r.run().unwrap();
        assert_eq!(out.status, RunStatus::Completed);
        assert_eq!(out.cycles_run, 5_000);
        assert_eq!(out.telemetry.misses, 0);
        assert_eq!(out.telemetry.lateness.max(), 2_000);
        assert_eq!(out.telemetry.compute.max(), 10_000);
        assert_eq!(out.records.len(), 500);
        // the end time is on the grid: no drift
        assert!((out.elapsed_s - 0.5).abs() < 1e-4, "{}", out.elapsed_s);
        assert!(r.robot().last.unwrap().safe);
    }

    #[test]
    fn overrun_policy_stops_after_n_consecutive_misses() {
        let clock = Arc::new(MockClock::new(0, |_| 0));
        let mut ctrl = Fixed {
            tau: 1.0,
            fail_at: None,
            steps: 0,
            work_ns: 150_000, // longer than the 100 µs period
            clock: Some(clock.clone()),
        };
        let refs = reference();
        let mut cfg = RunnerConfig::new(10_000, 1_000);
        cfg.overrun = OverrunPolicy {
            grace_cycles: 10,
            action: OverrunAction::Stop { consecutive: 5 },
        };
        let mut r = Runner::new(
            cfg,
            &mut ctrl,
            NullRobot::new(state()),
            clock.clone(),
            &refs,
            Supervisor::new(limits(), SafeTorque::Zero, 1e-4).unwrap(),
        )
        .unwrap();
        let out = r.run().unwrap();
        match &out.status {
            RunStatus::Stopped(e) => assert_eq!(e.cause, StopCause::Overrun { consecutive: 5 }),
            s => panic!("{s:?}"),
        }
        assert!(out.telemetry.grace_misses > 0);
        assert_eq!(out.telemetry.misses, 5);

        // with `continue`, the loop runs to the end, skipping the lost periods
        let clock = Arc::new(MockClock::new(0, |_| 0));
        let mut ctrl = Fixed {
            tau: 1.0,
            fail_at: None,
            steps: 0,
            work_ns: 250_000,
            clock: Some(clock.clone()),
        };
        cfg.overrun.action = OverrunAction::Continue;
        let mut r = Runner::new(
            cfg,
            &mut ctrl,
            NullRobot::new(state()),
            clock.clone(),
            &refs,
            Supervisor::new(limits(), SafeTorque::Zero, 1e-4).unwrap(),
        )
        .unwrap();
        let out = r.run().unwrap();
        assert_eq!(out.status, RunStatus::Completed);
        assert!(out.telemetry.skipped_cycles > 500, "{:?}", out.telemetry.skipped_cycles);
        assert!(out.cycles_run < 450, "{}", out.cycles_run);
        assert_eq!(out.cycles_run + out.telemetry.skipped_cycles, 1_000);

        // whatever the run's length, the skips never count past its end
        for cycles in 1_000..1_004 {
            let clock = Arc::new(MockClock::new(0, |_| 0));
            let mut ctrl = Fixed {
                tau: 1.0,
                fail_at: None,
                steps: 0,
                work_ns: 350_000,
                clock: Some(clock.clone()),
            };
            let cfg = RunnerConfig { cycles, ..cfg };
            let mut r = Runner::new(
                cfg,
                &mut ctrl,
                NullRobot::new(state()),
                clock.clone(),
                &refs,
                Supervisor::new(limits(), SafeTorque::Zero, 1e-4).unwrap(),
            )
            .unwrap();
            let out = r.run().unwrap();
            assert_eq!(out.cycles_run + out.telemetry.skipped_cycles, cycles);
            assert_eq!(out.last_cycle, cycles);
        }
    }

    #[test]
    fn controller_error_and_limit_stop_with_their_cause() {
        let clock = Arc::new(MockClock::new(0, |_| 0));
        let refs = reference();
        let mut ctrl = Fixed {
            tau: 1.0,
            fail_at: Some(42),
            steps: 0,
            work_ns: 0,
            clock: None,
        };
        let cfg = RunnerConfig::new(1_000, 1_000);
        let mut r = Runner::new(
            cfg,
            &mut ctrl,
            NullRobot::new(state()),
            clock.clone(),
            &refs,
            Supervisor::new(limits(), SafeTorque::Zero, 1e-3).unwrap(),
        )
        .unwrap();
        let out = r.run().unwrap();
        match &out.status {
            RunStatus::Stopped(e) => {
                assert_eq!(e.cause.kind(), "controller-error");
                assert_eq!(e.cycle, 41);
                assert!((e.t - 0.041).abs() < 1e-12);
            }
            s => panic!("{s:?}"),
        }

        let mut ctrl = Fixed {
            tau: 11.0,
            fail_at: None,
            steps: 0,
            work_ns: 0,
            clock: None,
        };
        let mut r = Runner::new(
            cfg,
            &mut ctrl,
            NullRobot::new(state()),
            clock.clone(),
            &refs,
            Supervisor::new(limits(), SafeTorque::Zero, 1e-3).unwrap(),
        )
        .unwrap();
        let out = r.run().unwrap();
        match &out.status {
            RunStatus::Stopped(e) => {
                assert_eq!(e.cause.kind(), "torque-limit");
                assert_eq!(e.cycle, 0);
            }
            s => panic!("{s:?}"),
        }
        assert_eq!(out.stop_torque, Vector::<2>::zeros());
    }

    /// A robot whose measurements stop after a while: the watchdog fires after exactly the
    /// budget.
    struct Dying {
        inner: NullRobot<2>,
        alive_until: u64,
    }

    impl RobotInterface<2> for Dying {
        fn describe(&self) -> String {
            "dying".into()
        }
        fn start(&mut self, t: Duration) -> Result<Measurement<2>, RobotError> {
            self.inner.start(t)
        }
        fn read(&mut self, cycle: u64) -> Result<Option<Measurement<2>>, RobotError> {
            if cycle < self.alive_until {
                self.inner.read(cycle)
            } else {
                Ok(None)
            }
        }
        fn write(&mut self, cmd: &Command<2>) -> Result<(), RobotError> {
            self.inner.write(cmd)
        }
        fn stop(&mut self, cmd: &Command<2>) -> Result<(), RobotError> {
            self.inner.stop(cmd)
        }
    }

    #[test]
    fn watchdog_fires_after_the_budget() {
        let clock = Arc::new(MockClock::new(0, |_| 0));
        let refs = reference();
        let mut ctrl = Fixed {
            tau: 1.0,
            fail_at: None,
            steps: 0,
            work_ns: 0,
            clock: None,
        };
        let mut cfg = RunnerConfig::new(1_000, 1_000);
        cfg.watchdog_periods = 7;
        let robot = Dying {
            inner: NullRobot::new(state()),
            alive_until: 100,
        };
        let mut r = Runner::new(
            cfg,
            &mut ctrl,
            robot,
            clock.clone(),
            &refs,
            Supervisor::new(limits(), SafeTorque::Damping { gain: 1.0 }, 1e-3).unwrap(),
        )
        .unwrap();
        let out = r.run().unwrap();
        match &out.status {
            RunStatus::Stopped(e) => {
                assert_eq!(
                    e.cause,
                    StopCause::Watchdog {
                        periods: 8,
                        budget: 7,
                        last_fresh_cycle: 99,
                        own_stall_ns: None
                    }
                );
                assert_eq!(e.cycle, 107);
            }
            s => panic!("{s:?}"),
        }
        assert_eq!(out.telemetry.max_missing_run, 8);
        // damping falls back to zero torque without fresh measurements
        assert_eq!(out.stop_torque, Vector::<2>::zeros());
    }

    /// A clock that stalls once: the first wake-up due at or after `stall_at` ns comes
    /// `stall` ns late (this process not being run), every other one on time.
    struct StallClock {
        now: std::sync::atomic::AtomicU64,
        stall_at: u64,
        stall: u64,
        stalled: std::sync::atomic::AtomicBool,
    }

    impl Clock for StallClock {
        fn now_ns(&self) -> u64 {
            self.now.load(std::sync::atomic::Ordering::Relaxed)
        }
        fn sleep_until_ns(&self, deadline_ns: u64) {
            use std::sync::atomic::Ordering::Relaxed;
            let mut t = self.now.load(Relaxed).max(deadline_ns);
            if deadline_ns >= self.stall_at && !self.stalled.swap(true, Relaxed) {
                t += self.stall;
            }
            self.now.store(t, Relaxed);
        }
    }

    /// The watchdog stop of a robot that died at cycle 100 (1 kHz, budget 7 periods), with
    /// this process stalled for `stall_ms` at 105 ms.
    fn watchdog_after_stall(stall_ms: u64) -> StopCause {
        let clock = StallClock {
            now: std::sync::atomic::AtomicU64::new(0),
            stall_at: 105_000_000,
            stall: stall_ms * 1_000_000,
            stalled: std::sync::atomic::AtomicBool::new(false),
        };
        let refs = reference();
        let mut ctrl = Fixed {
            tau: 1.0,
            fail_at: None,
            steps: 0,
            work_ns: 0,
            clock: None,
        };
        let mut cfg = RunnerConfig::new(1_000, 1_000);
        cfg.watchdog_periods = 7;
        let robot = Dying {
            inner: NullRobot::new(state()),
            alive_until: 100,
        };
        let mut r = Runner::new(
            cfg,
            &mut ctrl,
            robot,
            &clock,
            &refs,
            Supervisor::new(limits(), SafeTorque::Zero, 1e-3).unwrap(),
        )
        .unwrap();
        match r.run().unwrap().status {
            RunStatus::Stopped(e) => e.cause,
            s => panic!("{s:?}"),
        }
    }

    #[test]
    fn a_watchdog_stop_after_a_stall_of_this_process_says_so() {
        // 13 ms without running, longer than the 7 ms budget: the gap between two wake-ups
        // (104 ms → 118 ms) is 14 ms, one period of which was due
        let cause = watchdog_after_stall(13);
        assert!(
            matches!(
                cause,
                StopCause::Watchdog {
                    budget: 7,
                    last_fresh_cycle: 99,
                    own_stall_ns: Some(13_000_000),
                    ..
                }
            ),
            "{cause:?}"
        );
        let words = cause.describe(1e-3);
        assert!(words.contains("this machine did not run pkm for 13.0 ms"), "{words}");
        // a stall within the budget is not the reason: the plant went silent
        let cause = watchdog_after_stall(5);
        assert!(
            matches!(cause, StopCause::Watchdog { own_stall_ns: None, .. }),
            "{cause:?}"
        );
        assert!(
            cause.describe(1e-3).contains("the plant went silent"),
            "{}",
            cause.describe(1e-3)
        );
        // the classification itself: the gap beyond one period, against the budget
        assert_eq!(own_stall(14_000_000, 1_000_000, 7_000_000), Some(13_000_000));
        assert_eq!(own_stall(8_000_000, 1_000_000, 7_000_000), None);
        assert_eq!(own_stall(0, 1_000_000, 7_000_000), None);
    }

    #[test]
    fn bad_settings_are_errors_not_panics() {
        let refs = reference();
        let mk = |cfg: RunnerConfig| {
            let mut ctrl = Fixed {
                tau: 1.0,
                fail_at: None,
                steps: 0,
                work_ns: 0,
                clock: None,
            };
            let sup = Supervisor::new(limits(), SafeTorque::Zero, 1e-3).unwrap();
            Runner::new(
                cfg,
                &mut ctrl,
                NullRobot::new(state()),
                NoSleepClockForTests,
                &refs,
                sup,
            )
            .err()
            .map(|e| e.field)
        };
        let base = RunnerConfig::new(1_000, 10);
        assert_eq!(mk(base), None);
        let cases: Vec<(RunnerConfig, &str)> = vec![
            (RunnerConfig { rate_hz: 0, ..base }, "rate_hz"),
            (
                RunnerConfig {
                    rate_hz: 200_000,
                    ..base
                },
                "rate_hz",
            ),
            (
                RunnerConfig {
                    record_every: 0,
                    ..base
                },
                "record_every",
            ),
            (
                RunnerConfig {
                    watchdog_periods: 0,
                    ..base
                },
                "watchdog_periods",
            ),
            (
                RunnerConfig {
                    overrun: OverrunPolicy {
                        grace_cycles: 0,
                        action: OverrunAction::Stop { consecutive: 0 },
                    },
                    ..base
                },
                "overrun.consecutive",
            ),
            (
                RunnerConfig {
                    start_timeout: Duration::ZERO,
                    ..base
                },
                "start_timeout",
            ),
            (
                RunnerConfig {
                    wait: WaitMode::Spin { margin_ns: 0 },
                    ..base
                },
                "wait",
            ),
        ];
        for (cfg, field) in cases {
            assert_eq!(mk(cfg).as_deref(), Some(field));
        }
        // `RunnerConfig::new(0, …)` itself does not divide by zero either
        assert_eq!(RunnerConfig::new(0, 10).validate().unwrap_err().field, "rate_hz");
    }

    /// A clock for tests that never sleeps and never moves.
    #[derive(Clone, Copy)]
    struct NoSleepClockForTests;

    impl Clock for NoSleepClockForTests {
        fn now_ns(&self) -> u64 {
            0
        }
        fn sleep_until_ns(&self, _deadline_ns: u64) {}
    }

    #[test]
    fn lockstep_never_waits_and_never_misses() {
        // work far longer than the period: in real time every cycle would miss
        let clock = Arc::new(MockClock::new(0, |_| 0));
        let mut ctrl = Fixed {
            tau: 1.0,
            fail_at: None,
            steps: 0,
            work_ns: 1_000_000,
            clock: Some(clock.clone()),
        };
        let refs = reference();
        let mut cfg = RunnerConfig::new(10_000, 2_000);
        cfg.lockstep = true;
        cfg.overrun.grace_cycles = 0;
        let mut r = Runner::new(
            cfg,
            &mut ctrl,
            NullRobot::new(state()),
            clock.clone(),
            &refs,
            Supervisor::new(limits(), SafeTorque::Zero, 1e-4).unwrap(),
        )
        .unwrap();
        let out = r.run().unwrap();
        assert_eq!(out.status, RunStatus::Completed);
        assert_eq!(out.cycles_run, 2_000);
        assert_eq!(clock.wakes(), 0, "lockstep never sleeps");
        let t = &out.telemetry;
        assert_eq!((t.misses, t.skipped_cycles, t.lateness.count()), (0, 0, 0));
        // the period histogram is the cost of one exchange: here the controller's 1 ms
        assert_eq!(t.period.count(), 1_999);
        assert_eq!(t.period.quantile(0.5), 1_000_000);
        assert_eq!(out.records.len(), 200);
    }
}
