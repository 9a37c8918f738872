//! Time: a mockable [`Clock`] and the absolute-deadline [`Scheduler`].
//!
//! Deadline `k` is `start + ⌊k · 10⁹ / rate⌋` ns, computed from the index every time, never
//! accumulated: a late wake-up delays one cycle, not the ones after it, and there is no drift
//! from relative sleeps (`sleep(period − work)` loses the wake-up latency every period).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use crate::sys;
use crate::wait::WaitMode;

/// A monotonic time source that can sleep until an absolute time.
pub trait Clock {
    /// Current time (ns, arbitrary origin, monotonic).
    fn now_ns(&self) -> u64;
    /// Returns at or after `deadline_ns` (immediately if it has passed).
    fn sleep_until_ns(&self, deadline_ns: u64);
}

/// `CLOCK_MONOTONIC` with `clock_nanosleep(TIMER_ABSTIME)`.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    #[inline(always)]
    fn now_ns(&self) -> u64 {
        sys::monotonic_ns()
    }

    #[inline]
    fn sleep_until_ns(&self, deadline_ns: u64) {
        if deadline_ns > sys::monotonic_ns() {
            sys::sleep_until_ns(deadline_ns);
        }
    }
}

/// The real clock whose sleeps return at once: runs the loop flat out (benchmarks).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoSleepClock;

impl Clock for NoSleepClock {
    #[inline(always)]
    fn now_ns(&self) -> u64 {
        sys::monotonic_ns()
    }

    #[inline(always)]
    fn sleep_until_ns(&self, _deadline_ns: u64) {}
}

/// A simulated clock for tests: time moves only when told to ([`MockClock::advance`]) or when
/// sleeping (to the deadline plus the wake-up latency produced by `latency`).
pub struct MockClock {
    now: AtomicU64,
    wakes: AtomicU64,
    read_cost: u64,
    latency: Box<dyn Fn(u64) -> u64 + Send + Sync>,
}

impl MockClock {
    /// A clock at `start` ns; `latency(n)` is the lateness (ns) of the `n`-th wake-up.
    pub fn new(start: u64, latency: impl Fn(u64) -> u64 + Send + Sync + 'static) -> Self {
        Self {
            now: AtomicU64::new(start),
            wakes: AtomicU64::new(0),
            read_cost: 0,
            latency: Box::new(latency),
        }
    }

    /// Every [`Clock::now_ns`] call also advances time by `ns` (so that busy-waits end).
    pub fn with_read_cost(mut self, ns: u64) -> Self {
        self.read_cost = ns;
        self
    }

    /// Moves time forward by `ns` (work being done).
    pub fn advance(&self, ns: u64) {
        self.now.fetch_add(ns, Ordering::Relaxed);
    }

    /// Number of sleeps so far.
    pub fn wakes(&self) -> u64 {
        self.wakes.load(Ordering::Relaxed)
    }
}

impl Clock for MockClock {
    fn now_ns(&self) -> u64 {
        self.now.fetch_add(self.read_cost, Ordering::Relaxed)
    }

    fn sleep_until_ns(&self, deadline_ns: u64) {
        let n = self.wakes.fetch_add(1, Ordering::Relaxed);
        if deadline_ns > self.now.load(Ordering::Relaxed) {
            self.now.store(deadline_ns + (self.latency)(n), Ordering::Relaxed);
        }
    }
}

impl<C: Clock + ?Sized> Clock for &C {
    #[inline(always)]
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
    #[inline(always)]
    fn sleep_until_ns(&self, deadline_ns: u64) {
        (**self).sleep_until_ns(deadline_ns)
    }
}

impl<C: Clock + ?Sized> Clock for Arc<C> {
    #[inline(always)]
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
    #[inline(always)]
    fn sleep_until_ns(&self, deadline_ns: u64) {
        (**self).sleep_until_ns(deadline_ns)
    }
}

/// Absolute-deadline periodic schedule, waiting as its [`WaitMode`] says.
#[derive(Clone, Copy, Debug)]
pub struct Scheduler {
    start_ns: u64,
    rate_hz: u64,
    wait: WaitMode,
}

impl Scheduler {
    /// A schedule at `rate_hz` whose deadline 0 is `start_ns`; each wait sleeps until
    /// `deadline − spin_ns` and busy-waits the rest (`spin_ns = 0`: sleep only).
    ///
    /// Panics if `rate_hz` is 0 (a validated [`crate::RunnerConfig`] never is).
    pub fn new(start_ns: u64, rate_hz: u32, spin_ns: u64) -> Self {
        let wait = if spin_ns == 0 {
            WaitMode::Sleep
        } else {
            WaitMode::Spin { margin_ns: spin_ns }
        };
        Self::with_wait(start_ns, rate_hz, wait)
    }

    /// A schedule at `rate_hz` from `start_ns` that waits as `wait` says.
    ///
    /// Panics if `rate_hz` is 0 (a validated [`crate::RunnerConfig`] never is).
    pub fn with_wait(start_ns: u64, rate_hz: u32, wait: WaitMode) -> Self {
        assert!(rate_hz > 0, "rate must be positive");
        Self {
            start_ns,
            rate_hz: rate_hz as u64,
            wait,
        }
    }

    /// How it waits.
    pub fn wait_mode(&self) -> WaitMode {
        self.wait
    }

    /// Deadline 0 (ns).
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// The rate (Hz).
    pub fn rate_hz(&self) -> u32 {
        self.rate_hz as u32
    }

    /// The nominal period (ns, rounded down; deadlines use the exact rational value).
    pub fn period_ns(&self) -> u64 {
        1_000_000_000 / self.rate_hz
    }

    /// Deadline of cycle `k`: `start + ⌊k · 10⁹ / rate⌋` (ns).
    #[inline(always)]
    pub fn deadline(&self, k: u64) -> u64 {
        self.start_ns + ((k as u128 * 1_000_000_000u128) / self.rate_hz as u128) as u64
    }

    /// The last cycle whose deadline is at or before `t_ns` (0 before the start).
    #[inline]
    pub fn index_at(&self, t_ns: u64) -> u64 {
        if t_ns <= self.start_ns {
            return 0;
        }
        let mut k = (((t_ns - self.start_ns) as u128 * self.rate_hz as u128) / 1_000_000_000u128) as u64;
        // integer rounding can put k one past: make deadline(k) <= t < deadline(k + 1)
        while k > 0 && self.deadline(k) > t_ns {
            k -= 1;
        }
        while self.deadline(k + 1) <= t_ns {
            k += 1;
        }
        k
    }

    /// Waits for deadline `k`; returns the wake-up time (ns), not before the deadline with a
    /// real clock.
    #[inline]
    pub fn wait<C: Clock>(&self, clock: &C, k: u64) -> u64 {
        self.wait_with_margin(clock, k, self.wait.margin_ns()).0
    }

    /// Waits for deadline `k`, sleeping until `margin_ns` before it and busy-waiting the rest
    /// (0: sleep only, `u64::MAX`: busy-wait only); returns the wake-up time and how long the
    /// thread slept (ns).
    #[inline]
    pub fn wait_with_margin<C: Clock>(&self, clock: &C, k: u64, margin_ns: u64) -> (u64, u64) {
        let d = self.deadline(k);
        let mut slept = 0;
        if margin_ns > 0 {
            let coarse = d.saturating_sub(margin_ns);
            let before = clock.now_ns();
            if margin_ns != u64::MAX && before < coarse {
                clock.sleep_until_ns(coarse);
                slept = clock.now_ns().saturating_sub(before);
            }
            loop {
                let now = clock.now_ns();
                if now >= d {
                    return (now, slept);
                }
                std::hint::spin_loop();
            }
        }
        // the clock's contract: never returns before the deadline (MonotonicClock resumes its
        // sleep after signals); NoSleepClock runs ahead on purpose
        let before = clock.now_ns();
        clock.sleep_until_ns(d);
        let now = clock.now_ns();
        (now, now.saturating_sub(before))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_are_exact_multiples() {
        let s = Scheduler::new(1_000, 10_000, 0);
        assert_eq!(s.deadline(0), 1_000);
        assert_eq!(s.deadline(1), 101_000);
        assert_eq!(s.deadline(10_000_000), 1_000 + 1_000_000_000_000);
        // a rate that does not divide 1e9: the error stays below 1 ns forever
        let s3 = Scheduler::new(0, 3_000, 0);
        assert_eq!(s3.deadline(3_000), 1_000_000_000);
        assert_eq!(s3.deadline(3_000 * 3_600), 3_600 * 1_000_000_000);
        assert_eq!(s3.deadline(1), 333_333);
    }

    #[test]
    fn index_at_inverts_deadline() {
        let s = Scheduler::new(500, 3_000, 0);
        for k in [0u64, 1, 2, 5, 1000, 123_456] {
            let d = s.deadline(k);
            assert_eq!(s.index_at(d), k);
            assert_eq!(s.index_at(d + 1), k);
            if k > 0 {
                assert_eq!(s.index_at(d - 1), k - 1);
            }
        }
        assert_eq!(s.index_at(0), 0);
    }

    /// Many periods with random wake-up latency and work: every wake-up is late relative to
    /// its own absolute deadline only; the schedule does not drift. A relative-sleep loop
    /// under the same latencies drifts by the sum of them.
    #[test]
    fn absolute_deadlines_do_not_drift() {
        let latency = |n: u64| {
            // deterministic pseudo-random latency in [0, 40) µs
            let x = n.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 33) % 40_000
        };
        let clock = MockClock::new(7_000, latency);
        let s = Scheduler::new(clock.now_ns(), 10_000, 0);
        let n = 1_000_000u64;
        let mut max_late = 0;
        for k in 0..n {
            let wake = s.wait(&clock, k);
            let late = wake - s.deadline(k);
            assert!(late < 100_000, "cycle {k} late by {late} ns");
            max_late = max_late.max(late);
            clock.advance(20_000); // the work of the cycle
        }
        // after 10⁶ periods (100 s) the last cycle ends one latency + work after its deadline,
        // which is exactly start + (n − 1) periods
        let end = clock.now_ns();
        let last = s.deadline(n - 1);
        assert_eq!(last, 7_000 + (n - 1) * 100_000);
        assert!(
            end >= last + 20_000 && end < last + 60_000,
            "end {end}, last deadline {last}"
        );
        assert!(max_late < 60_000);

        // the naive relative sleep drifts: every wake-up latency accumulates
        let clock2 = MockClock::new(7_000, latency);
        let t0 = clock2.now_ns();
        let mut t = t0;
        for _ in 0..n {
            let work_start = clock2.now_ns();
            clock2.advance(20_000);
            let spent = clock2.now_ns() - work_start;
            clock2.sleep_until_ns(clock2.now_ns() + (100_000 - spent));
            t = clock2.now_ns();
        }
        let drift = t - (t0 + n * 100_000);
        assert!(drift > 1_000_000_000, "relative sleeps drifted only {drift} ns");
    }

    #[test]
    fn spin_wakes_at_the_deadline() {
        let clock = MockClock::new(0, |_| 0).with_read_cost(1_000);
        let s = Scheduler::new(0, 1_000, 50_000);
        let wake = s.wait(&clock, 3);
        assert!((3_000_000..3_001_000).contains(&wake), "{wake}");
        assert_eq!(clock.wakes(), 1, "one coarse sleep, then the spin");
    }

    #[test]
    fn poll_never_sleeps() {
        let clock = MockClock::new(0, |_| 0).with_read_cost(1_000);
        let s = Scheduler::with_wait(0, 1_000, WaitMode::Poll);
        let wake = s.wait(&clock, 2);
        assert!((2_000_000..2_001_000).contains(&wake), "{wake}");
        assert_eq!(clock.wakes(), 0, "busy-waited the whole way");
    }

    #[test]
    fn real_clock_wait_is_never_early() {
        let c = MonotonicClock;
        let s = Scheduler::new(c.now_ns(), 20_000, 0);
        for k in 1..200 {
            let w = s.wait(&c, k);
            assert!(w >= s.deadline(k));
        }
        let s2 = Scheduler::new(c.now_ns(), 20_000, 20_000);
        for k in 1..200 {
            let w = s2.wait(&c, k);
            assert!(w >= s2.deadline(k));
        }
    }
}
