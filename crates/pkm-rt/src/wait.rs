//! How the loop and the plant server wait: calibrated on the machine they run on.
//!
//! A machine without a real-time kernel (a laptop, a cloud or CI virtual machine, a lab PC)
//! often wakes a sleeping thread tens of µs after its deadline — as long as a 10 kHz period.
//! At start-up [`calibrate`] measures this machine's wake-up lateness (a few hundred sleeps of
//! one period, on the calling thread, after its real-time setup) and [`choose`] picks how to
//! wait ([`WaitMode`]):
//!
//! | mode | how | chosen by `auto` when | CPU |
//! |---|---|---|---|
//! | `sleep` | `clock_nanosleep` to the deadline | p99 lateness ≤ 10 % of the period | the work only |
//! | `spin=M` | sleep until `M` µs before the deadline, then busy-wait | otherwise, with `M` = 1.2 × p99.9 + 2 µs, at most 80 % of the period | ≈ `M` / period |
//! | `poll` | busy-wait the whole period | `M` would exceed 80 % of the period and the thread is not SCHED_FIFO | one CPU |
//!
//! The kernel stops a real-time thread that runs more than 95 % of a second
//! (`sched_rt_runtime_us`) for 50 ms. A SCHED_FIFO thread therefore never busy-waits all the
//! time: it spins at most 80 % of the period, and a [`SpinBudget`] shrinks the margin whenever
//! the thread ran more than 80 % of the last 100 ms (how much a margin leaves asleep depends on
//! the machine's wake-up latency, so it is measured as the loop runs). A `poll` waiter runs
//! under the normal policy (forced with `--wait poll`, the caller drops SCHED_FIFO, see
//! [`crate::rt_setup::relax_for_polling`]).

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;
use crate::histogram::{HistogramSummary, LogHistogram};
use crate::sys;

/// How to wait for a deadline (or for a datagram).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "kebab-case")]
pub enum WaitMode {
    /// Sleep to the deadline.
    Sleep,
    /// Sleep until `margin_ns` before the deadline, then busy-wait.
    Spin {
        /// Busy-wait margin (ns).
        margin_ns: u64,
    },
    /// Busy-wait all the time.
    Poll,
}

impl WaitMode {
    /// `sleep`, `spin=25` (µs) or `poll`.
    pub fn describe(&self) -> String {
        match self {
            WaitMode::Sleep => "sleep".into(),
            WaitMode::Spin { margin_ns } => format!("spin={}", fmt_us(*margin_ns)),
            WaitMode::Poll => "poll".into(),
        }
    }

    /// Whether waiting for a datagram should busy-poll the socket (every mode but `sleep`).
    pub fn busy(&self) -> bool {
        !matches!(self, WaitMode::Sleep)
    }

    /// The busy-wait margin before a deadline (ns): 0, the margin, or everything.
    pub fn margin_ns(&self) -> u64 {
        match self {
            WaitMode::Sleep => 0,
            WaitMode::Spin { margin_ns } => *margin_ns,
            WaitMode::Poll => u64::MAX,
        }
    }

    /// How long (ns) a thread waiting this way busy-polls for an answer that is due within
    /// `bound_ns`: nothing when sleeping (it sleeps on the socket), the whole bound otherwise —
    /// a sleep would wake up late, by as much as the period on a slow machine, and turn a
    /// silent period of the plant into a deadline miss of the loop.
    pub fn answer_poll_ns(&self, bound_ns: u64) -> u64 {
        match self {
            WaitMode::Sleep => 0,
            WaitMode::Spin { .. } | WaitMode::Poll => bound_ns,
        }
    }
}

fn fmt_us(ns: u64) -> String {
    let us = ns as f64 / 1e3;
    if us.fract() == 0.0 {
        format!("{us:.0}")
    } else {
        format!("{us:.1}")
    }
}

/// `--wait auto|sleep|spin=US|poll`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaitRequest {
    /// Calibrate and choose.
    Auto,
    /// This mode, whatever the calibration says.
    Forced(WaitMode),
}

impl WaitRequest {
    /// Parses `auto`, `sleep`, `spin=US` (µs, > 0) or `poll`.
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        const ALLOWED: &str = "auto, sleep, spin=US (a margin in µs > 0) or poll";
        match s {
            "auto" => Ok(WaitRequest::Auto),
            "sleep" => Ok(WaitRequest::Forced(WaitMode::Sleep)),
            "poll" => Ok(WaitRequest::Forced(WaitMode::Poll)),
            _ => {
                let us = s
                    .strip_prefix("spin=")
                    .and_then(|v| v.parse::<f64>().ok())
                    .filter(|v| v.is_finite() && *v > 0.0 && *v < 1e9)
                    .ok_or_else(|| ConfigError::new("wait", s, ALLOWED))?;
                Ok(WaitRequest::Forced(WaitMode::Spin {
                    margin_ns: (us * 1e3).round() as u64,
                }))
            }
        }
    }

    /// The request as given.
    pub fn describe(&self) -> String {
        match self {
            WaitRequest::Auto => "auto".into(),
            WaitRequest::Forced(m) => m.describe(),
        }
    }
}

/// This machine's wake-up lateness after sleeps of one period.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The sleep length (ns): the period it was measured for.
    pub period_ns: u64,
    /// Wake-up lateness (µs): wake-up − deadline.
    pub lateness: HistogramSummary,
    /// How long the calibration took (ms).
    pub took_ms: f64,
}

impl Calibration {
    /// A calibration from measured lateness values (ns), for tests and other clocks.
    pub fn from_samples(period_ns: u64, lateness_ns: &[u64]) -> Self {
        let mut h = LogHistogram::new();
        for &v in lateness_ns {
            h.record(v);
        }
        Self {
            period_ns,
            lateness: h.summary(),
            took_ms: 0.0,
        }
    }

    /// `p50 … / p99 … / p99.9 … / max … µs over N sleeps of P µs`.
    pub fn line(&self) -> String {
        format!(
            "wake-up lateness p50 {:.1} / p99 {:.1} / p99.9 {:.1} / max {:.1} µs over {} sleeps of {} µs",
            self.lateness.p50_us,
            self.lateness.p99_us,
            self.lateness.p999_us,
            self.lateness.max_us,
            self.lateness.count,
            fmt_us(self.period_ns)
        )
    }
}

/// Measures the calling thread's wake-up lateness: sleeps of `period_ns`, for about
/// `duration_ns` (at least 200, at most 5000 sleeps).
pub fn calibrate(period_ns: u64, duration_ns: u64) -> Calibration {
    let period = period_ns.max(1_000);
    let n = (duration_ns / period).clamp(200, 5_000);
    let mut h = LogHistogram::new();
    let t0 = sys::monotonic_ns();
    for _ in 0..n {
        let d = sys::monotonic_ns() + period;
        sys::sleep_until_ns(d);
        h.record(sys::monotonic_ns().saturating_sub(d));
    }
    Calibration {
        period_ns: period,
        lateness: h.summary(),
        took_ms: (sys::monotonic_ns() - t0) as f64 * 1e-6,
    }
}

/// What was chosen and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WaitChoice {
    /// As requested (`auto`, `sleep`, `spin=…`, `poll`).
    pub requested: String,
    /// The mode in use.
    pub mode: WaitMode,
    /// The mode in words (`spin=24`).
    pub chosen: String,
    /// Why, with the figures it rests on.
    pub reason: String,
    /// The measurement it rests on (`auto` only).
    pub calibration: Option<Calibration>,
}

/// Chooses the wait mode for a loop of period `period_ns` (see the module's table); `fifo`:
/// whether the thread runs under SCHED_FIFO (then it never busy-polls all the time).
pub fn choose(request: WaitRequest, calibration: Option<Calibration>, period_ns: u64, fifo: bool) -> WaitChoice {
    let p = period_ns as f64 / 1e3;
    let (mode, reason) = match (request, &calibration) {
        (WaitRequest::Forced(m), _) => (m, "forced by --wait".to_string()),
        (WaitRequest::Auto, None) => (WaitMode::Sleep, "no calibration: sleeping".to_string()),
        (WaitRequest::Auto, Some(c)) => {
            let l = &c.lateness;
            let needed = (1.2 * l.p999_us + 2.0).ceil();
            let cap = (MAX_SPIN_SHARE * p).floor();
            if l.p99_us <= 0.1 * p {
                (
                    WaitMode::Sleep,
                    format!(
                        "sleeping wakes up in time: p99 lateness {:.1} µs ≤ 10 % of the {p:.0} µs period",
                        l.p99_us
                    ),
                )
            } else if needed <= cap || fifo {
                let m = needed.min(cap);
                let capped = if needed > cap {
                    format!(
                        ", capped at {:.0} % of the period: later wake-ups delay their cycle",
                        100.0 * MAX_SPIN_SHARE
                    )
                } else {
                    String::new()
                };
                (
                    WaitMode::Spin {
                        margin_ns: (m * 1e3) as u64,
                    },
                    format!(
                        "sleeping wakes up late (p99 {:.1} / p99.9 {:.1} µs, more than 10 % of the {p:.0} µs period): sleep until {m:.0} µs before each deadline (1.2 × p99.9 + 2 µs{capped}), then busy-wait; the margin shrinks whenever the thread runs more than 80 % of the time (the kernel stops a real-time thread running over 95 %)",
                        l.p99_us, l.p999_us
                    ),
                )
            } else {
                (
                    WaitMode::Poll,
                    format!(
                        "sleeping wakes up too late for this period (p99.9 {:.1} µs: a {needed:.0} µs spin margin would exceed {:.0} % of the {p:.0} µs period) and SCHED_FIFO is not in use: busy-poll (one CPU at 100 %)",
                        l.p999_us,
                        100.0 * MAX_SPIN_SHARE
                    ),
                )
            }
        }
    };
    WaitChoice {
        requested: request.describe(),
        mode,
        chosen: mode.describe(),
        reason,
        calibration,
    }
}

/// The largest share of the period a spin margin starts with; [`SpinBudget`] then keeps the
/// thread's running share below the kernel's 95 % real-time budget.
pub const MAX_SPIN_SHARE: f64 = 0.8;

/// Keeps a spinning SCHED_FIFO thread within the kernel's real-time budget: a thread that
/// runs more than 95 % of a second (`sched_rt_runtime_us`) is stopped for 50 ms. Every 100 ms
/// it compares the time the thread slept with the time that passed and adjusts the spin
/// margin: down by 5 % of the period when the thread ran more than 80 % of the time, up by
/// 1 % (to the margin asked for) when it ran less than 70 %. How much sleeping a margin leaves
/// depends on this machine's wake-up latency (a slow wake-up is time asleep, too), so the
/// margin is measured, not guessed. Allocation-free.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpinBudget {
    margin_ns: u64,
    max_ns: u64,
    period_ns: u64,
    window: u64,
    n: u64,
    asleep_ns: u64,
    elapsed_ns: u64,
    min_margin_ns: u64,
    max_running: f64,
}

impl SpinBudget {
    /// Above this running share the margin shrinks (the kernel's limit is 95 %; the thread's
    /// own measure misses what the kernel charges it for around its system calls).
    pub const HIGH: f64 = 0.80;
    /// Below this running share the margin grows back.
    pub const LOW: f64 = 0.70;

    /// A budget for a margin of `margin_ns` (the most it will use) at `period_ns`.
    pub fn new(margin_ns: u64, period_ns: u64) -> Self {
        let window = (100_000_000 / period_ns.max(1)).max(10);
        Self {
            margin_ns,
            max_ns: margin_ns,
            period_ns,
            window,
            n: 0,
            asleep_ns: 0,
            elapsed_ns: 0,
            min_margin_ns: margin_ns,
            max_running: 0.0,
        }
    }

    /// The margin to use now (ns).
    #[inline(always)]
    pub fn margin_ns(&self) -> u64 {
        self.margin_ns
    }

    /// The smallest margin used so far (ns).
    pub fn min_margin_ns(&self) -> u64 {
        self.min_margin_ns
    }

    /// The highest running share of a 100 ms window so far.
    pub fn max_running_share(&self) -> f64 {
        self.max_running
    }

    /// One wait: `asleep_ns` slept in `elapsed_ns` (the time since the previous one).
    #[inline]
    pub fn note(&mut self, asleep_ns: u64, elapsed_ns: u64) {
        self.asleep_ns += asleep_ns;
        self.elapsed_ns += elapsed_ns;
        self.n += 1;
        if self.n < self.window {
            return;
        }
        let running = 1.0 - self.asleep_ns as f64 / self.elapsed_ns.max(1) as f64;
        self.max_running = self.max_running.max(running);
        if running > Self::HIGH {
            self.margin_ns = self.margin_ns.saturating_sub(self.period_ns / 20);
            self.min_margin_ns = self.min_margin_ns.min(self.margin_ns);
        } else if running < Self::LOW {
            self.margin_ns = (self.margin_ns + self.period_ns / 100).min(self.max_ns);
        }
        self.n = 0;
        self.asleep_ns = 0;
        self.elapsed_ns = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal(lateness_us: &[f64]) -> Calibration {
        let ns: Vec<u64> = lateness_us.iter().map(|v| (v * 1e3) as u64).collect();
        Calibration::from_samples(100_000, &ns)
    }

    #[test]
    fn parses_the_wait_option() {
        assert_eq!(WaitRequest::parse("auto"), Ok(WaitRequest::Auto));
        assert_eq!(WaitRequest::parse("sleep"), Ok(WaitRequest::Forced(WaitMode::Sleep)));
        assert_eq!(WaitRequest::parse("poll"), Ok(WaitRequest::Forced(WaitMode::Poll)));
        assert_eq!(
            WaitRequest::parse("spin=25"),
            Ok(WaitRequest::Forced(WaitMode::Spin { margin_ns: 25_000 }))
        );
        for bad in ["", "spin", "spin=", "spin=0", "spin=-3", "spin=nan", "busy"] {
            let e = WaitRequest::parse(bad).unwrap_err();
            assert_eq!(e.field, "wait", "{bad}");
            assert!(e.allowed.contains("spin=US"));
        }
        assert_eq!(WaitMode::Spin { margin_ns: 24_500 }.describe(), "spin=24.5");
    }

    #[test]
    fn auto_sleeps_spins_or_polls_by_the_measured_lateness() {
        // 10 kHz: 100 µs period
        let quiet = vec![3.0; 1000];
        let c = choose(WaitRequest::Auto, Some(cal(&quiet)), 100_000, true);
        assert_eq!(c.mode, WaitMode::Sleep, "{}", c.reason);

        // p99 at 20 µs, p99.9 at 25 µs: spin 1.2 × 25 + 2 = 32 µs
        let mut late: Vec<f64> = vec![5.0; 980];
        late.extend(vec![20.0; 18]);
        late.extend(vec![25.0; 2]);
        let c = choose(WaitRequest::Auto, Some(cal(&late)), 100_000, true);
        match c.mode {
            WaitMode::Spin { margin_ns } => assert!((30_000..=34_000).contains(&margin_ns), "{margin_ns}"),
            m => panic!("{m:?}: {}", c.reason),
        }
        assert!(c.reason.contains("busy-wait"), "{}", c.reason);

        // a median of 62 µs (the machine): 1.2 × 62 + 2 = 77 µs of spin margin
        let slow = vec![62.0; 1000];
        let c = choose(WaitRequest::Auto, Some(cal(&slow)), 100_000, true);
        match c.mode {
            WaitMode::Spin { margin_ns } => assert!((76_000..=78_000).contains(&margin_ns), "{margin_ns}"),
            m => panic!("{m:?}: {}", c.reason),
        }
        // 200 µs: a SCHED_FIFO thread spins 80 % of the period, a normal one busy-polls
        let slower = vec![200.0; 1000];
        let c = choose(WaitRequest::Auto, Some(cal(&slower)), 100_000, true);
        assert_eq!(c.mode, WaitMode::Spin { margin_ns: 80_000 }, "{}", c.reason);
        assert!(c.reason.contains("capped at 80 %"), "{}", c.reason);
        let c = choose(WaitRequest::Auto, Some(cal(&slower)), 100_000, false);
        assert_eq!(c.mode, WaitMode::Poll, "{}", c.reason);
        // ... while at 1 kHz the same machine can sleep (62 µs ≤ 10 % of 1 ms), and spin at 2 kHz
        let c = choose(WaitRequest::Auto, Some(cal(&slow)), 1_000_000, false);
        assert_eq!(c.mode, WaitMode::Sleep, "{}", c.reason);
        let c = choose(WaitRequest::Auto, Some(cal(&slow)), 500_000, false);
        assert!(matches!(c.mode, WaitMode::Spin { .. }), "{}", c.reason);

        let c = choose(WaitRequest::Forced(WaitMode::Poll), None, 100_000, true);
        assert_eq!((c.mode, c.requested.as_str()), (WaitMode::Poll, "poll"));
    }

    #[test]
    fn the_spin_budget_keeps_the_running_share_below_the_kernels_limit() {
        let p = 100_000;
        let mut b = SpinBudget::new(80_000, p);
        // a machine that wakes in 2 µs: sleeping until 80 µs before the deadline leaves
        // 100 − 12 (work) − 80 + 2 = 10 µs asleep per period, 90 % running: the margin shrinks
        // until the thread sleeps enough
        let asleep = |m: u64| (p - 12_000).saturating_sub(m) + 2_000;
        assert!(1.0 - asleep(80_000) as f64 / p as f64 > SpinBudget::HIGH);
        for _ in 0..100 {
            for _ in 0..1_000 {
                let m = b.margin_ns();
                b.note(asleep(m), p);
            }
        }
        let m = b.margin_ns();
        let running = 1.0 - asleep(m) as f64 / p as f64;
        assert!(
            running <= SpinBudget::HIGH && running > 0.5,
            "margin {m}, running {running}"
        );
        assert!(b.min_margin_ns() < 80_000);
        assert!(b.max_running_share() > SpinBudget::HIGH, "it was too high at first");
        // a slow waker (40 µs of latency) keeps the whole margin
        let mut b = SpinBudget::new(80_000, p);
        for _ in 0..10_000 {
            b.note((p - 10_000).saturating_sub(80_000) + 40_000, p);
        }
        assert_eq!(b.margin_ns(), 80_000);
        assert_eq!(b.min_margin_ns(), 80_000);
    }

    #[test]
    fn only_a_sleeper_sleeps_on_the_socket() {
        assert_eq!(WaitMode::Sleep.answer_poll_ns(50_000), 0);
        assert_eq!(WaitMode::Spin { margin_ns: 50_000 }.answer_poll_ns(50_000), 50_000);
        assert_eq!(WaitMode::Poll.answer_poll_ns(50_000), 50_000);
    }

    #[test]
    fn calibration_measures_real_sleeps() {
        let c = calibrate(100_000, 0);
        assert_eq!(c.lateness.count, 200);
        assert!(
            c.took_ms >= 20.0,
            "200 sleeps of 100 µs take at least 20 ms: {}",
            c.took_ms
        );
        assert!(c.line().contains("over 200 sleeps of 100 µs"), "{}", c.line());
    }
}
