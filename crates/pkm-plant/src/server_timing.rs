//! The real-time server's timing: the controller's cadence and phase, and how to wait.

use pkm_rt::wait::WaitMode;

/// The phases (ns into the plant's period) at which the last commands arrived.
///
/// And the controller's cadence: how many plant periods apart its commands come (1 for a
/// controller at the plant's rate, 10 for a 1 kHz controller against a 10 kHz plant), the
/// smallest of the last 8 intervals. The plant spins for the next command from just before it
/// is due, not from the next plant period: a plant that spun through the nine silent periods
/// of a slower controller would run over the kernel's real-time budget (95 % of each second)
/// and be throttled for 50 ms, a silence both sides would take for the other's death.
#[derive(Default)]
pub(crate) struct PhaseTracker {
    last: [u64; 16],
    n: usize,
    last_cmd_ns: Option<u64>,
    intervals: [u64; 8],
    m: usize,
}

impl PhaseTracker {
    pub(crate) fn note(&mut self, phase: u64) {
        self.last[self.n % 16] = phase;
        self.n += 1;
    }

    /// A command applied at `now`.
    pub(crate) fn note_command(&mut self, now: u64, period_ns: u64) {
        if let Some(prev) = self.last_cmd_ns {
            let periods = (now.saturating_sub(prev) + period_ns / 2) / period_ns.max(1);
            self.intervals[self.m % 8] = periods.max(1);
            self.m += 1;
        }
        self.last_cmd_ns = Some(now);
    }

    /// Plant periods between two commands (1 before two commands were seen).
    pub(crate) fn cadence(&self) -> u64 {
        self.intervals[..self.m.min(8)].iter().copied().min().unwrap_or(1)
    }

    /// The earliest of the last 16 (0 before any).
    pub(crate) fn earliest(&self) -> u64 {
        self.last[..self.n.min(16)].iter().copied().min().unwrap_or(0)
    }
}

/// How the real-time server waits for the next event (the tick at `target`, or the next
/// command, `expected`, when the controller's phase is known): `(busy, until)`, spinning when
/// busy, else sleeping on the socket until `until`.
pub(crate) fn wait_plan(
    ticking: bool,
    wait: WaitMode,
    expected: Option<u64>,
    now: u64,
    margin: u64,
    target: u64,
) -> (bool, u64) {
    match (ticking, wait) {
        (false, _) | (true, WaitMode::Sleep) => (false, target),
        (true, WaitMode::Poll) => (true, now),
        (true, WaitMode::Spin { .. }) => match expected {
            // from `margin` before the expected command until it has been answered
            // (a silent controller ends the session after the command timeout);
            // otherwise sleep until then, or until the tick, whose lateness the
            // next command's catch-up absorbs
            Some(e) if now + margin >= e => (true, now),
            // before it: sleep until the tick or `margin` before the command, whichever
            // comes first (the ticks between the commands of a slower controller are
            // not waited for with a margin: nothing waits for them)
            Some(e) => (false, target.min(e - margin)),
            // no command expected yet: spin up to the tick
            None => (now.saturating_add(margin) >= target, target.saturating_sub(margin)),
        },
    }
}
