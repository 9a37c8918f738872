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
//!    then, with [`Runner::new_tunable`], the gain changes due are taken from their ring and
//!    the gains being ramped set for this cycle ([`crate::tuning`]);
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

mod types;

use pkm_control::tunable::TunableController;
use pkm_control::{Controller, Reference};
use pkm_model::{Robot, Theta, Vector};
use pkm_traj::recorder::TrackingRecorder;

use crate::clock::{Clock, Scheduler};
use crate::config::ConfigError;
use crate::frames::{Frame, FrameSink, SupervisorState};
use crate::interface::{Command, Measurement, RobotError, RobotInterface};
use crate::supervisor::{own_stall, PlantFault, StopCause, Supervisor};
use crate::sys;
use crate::tuning::TuningRx;
use crate::wait::{SpinBudget, WaitMode};

pub use types::{
    ConstantReference, OverrunAction, OverrunPolicy, Record, ReferenceSource, RunOutcome, RunStatus, RunnerConfig,
    StopEvent, Telemetry, MAX_RECORDS,
};

/// The metrics recorder and the robot model it needs for the forward model of the measured
/// joints.
struct Tracking<'a, const N: usize> {
    robot: &'a Robot<N>,
    rec: TrackingRecorder<N>,
    /// Control time reached by the recorded cycles (s): the last one's `t + T_s`.
    until: f64,
}

/// The controller, as the loop holds it: tunable ([`Runner::new_tunable`]) or not.
enum Ctrl<'a, const N: usize> {
    Plain(&'a mut dyn Controller<N>),
    Tunable(&'a mut dyn TunableController<N>),
}

impl<const N: usize> Ctrl<'_, N> {
    #[inline(always)]
    fn get(&mut self) -> &mut dyn Controller<N> {
        match self {
            Ctrl::Plain(c) => &mut **c,
            Ctrl::Tunable(c) => &mut **c,
        }
    }

    #[inline(always)]
    fn get_ref(&self) -> &dyn Controller<N> {
        match self {
            Ctrl::Plain(c) => &**c,
            Ctrl::Tunable(c) => &**c,
        }
    }
}

/// The loop: controller, robot, clock, reference and supervisor.
pub struct Runner<'a, const N: usize, R: RobotInterface<N>, C: Clock> {
    cfg: RunnerConfig,
    ts: f64,
    ctrl: Ctrl<'a, N>,
    robot: R,
    clock: C,
    refs: &'a dyn ReferenceSource<N>,
    sup: Supervisor<N>,
    sched: Scheduler,
    tuning: Option<TuningRx<N>>,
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
        Self::with_ctrl(cfg, Ctrl::Plain(ctrl), robot, clock, refs, sup)
    }

    /// A loop whose controller's tunable gains are set, while it runs, from the changes that
    /// arrive through `tuning` ([`crate::tuning`]): taken at the start of a cycle, ramped,
    /// acknowledged with the cycle. Otherwise as [`Runner::new`].
    pub fn new_tunable(
        cfg: RunnerConfig,
        ctrl: &'a mut dyn TunableController<N>,
        robot: R,
        clock: C,
        refs: &'a dyn ReferenceSource<N>,
        sup: Supervisor<N>,
        tuning: TuningRx<N>,
    ) -> Result<Self, ConfigError> {
        let mut r = Self::with_ctrl(cfg, Ctrl::Tunable(ctrl), robot, clock, refs, sup)?;
        r.tuning = Some(tuning);
        Ok(r)
    }

    fn with_ctrl(
        cfg: RunnerConfig,
        ctrl: Ctrl<'a, N>,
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
            tuning: None,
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
        let (wake, period, timed) = self.wake(k);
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
        if let Some(c) = self.note_freshness(k, fresh) {
            return Some(c);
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
        if let (Some(tu), Ctrl::Tunable(c)) = (self.tuning.as_mut(), &mut self.ctrl) {
            // gain changes at the cycle boundary, before the step
            tu.apply(k, &mut **c);
        }
        if stepped {
            self.unused = false;
            if let Err(e) = self.ctrl.get().step(t, &self.meas.state, &reference, &mut self.tau) {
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
        self.bookkeep(k, t, &reference);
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
        self.overrun(k, end, timed)
    }

    /// Waits for cycle `k`'s deadline (real time) and records the lateness and the period:
    /// `(wake, period, timed)`, `timed` once the grace cycles are over.
    #[inline]
    fn wake(&mut self, k: u64) -> (u64, u64, bool) {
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
        (wake, period, timed)
    }

    /// The watchdog's bookkeeping of cycle `k`: a fresh measurement resets it, a missing one
    /// counts, and more than `watchdog_periods` executed cycles in a row without one stop.
    #[inline]
    fn note_freshness(&mut self, k: u64, fresh: bool) -> Option<StopCause> {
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
        None
    }

    /// Step 5 of cycle `k` (time `t`): the torque's total variation, the metrics recorder, and
    /// at each record cycle the tracking sample.
    #[inline]
    fn bookkeep(&mut self, k: u64, t: f64, reference: &Reference<N>) {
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
            let theta = self.ctrl.get_ref().estimates();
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
    }

    /// Step 6 of cycle `k` in real time: the deadline miss of a cycle that ended at `end`,
    /// the overrun policy, the skip over lost periods; sets the next cycle's index.
    #[inline]
    fn overrun(&mut self, k: u64, end: u64, timed: bool) -> Option<StopCause> {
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
            s: self
                .ctrl
                .get_ref()
                .sliding_variable()
                .unwrap_or(Vector::<N>::repeat(f64::NAN)),
            theta: self.ctrl.get_ref().estimates().unwrap_or(Theta::repeat(f64::NAN)),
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
mod tests;
