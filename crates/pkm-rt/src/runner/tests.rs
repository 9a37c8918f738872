//! The loop's unit tests (mock clocks, fixed controllers).

use super::*;
use crate::clock::MockClock;
use crate::interface::NullRobot;
use crate::supervisor::{Limits, SafeTorque};
use pkm_control::{ControlError, JointState, Snapshot};
use pkm_model::Theta;
use std::sync::Arc;
use std::time::Duration;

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
