//! Gain changes into the real-time thread ([`Runner::new_tunable`](crate::Runner::new_tunable)).
//!
//! A second wait-free single-producer, single-consumer ring carries checked gain changes
//! ([`GainChange`]) from a non-real-time thread into the loop; a third carries back, for each
//! change, the cycle at which the loop started applying it ([`Applied`]). At the start of a
//! cycle (before the controller's step) the loop takes the changes that are due, and sets
//! each tunable gain being ramped to its value for the cycle: over `ramp_cycles` cycles from
//! cycle `c`, the value at cycle `c + i` is `g_old + (g_new − g_old)·(i + 1)/ramp_cycles`, and
//! exactly `g_new` from cycle `c + ramp_cycles − 1` on. A new change of a gain that is still
//! ramping starts from the value it reached. Nothing here allocates after [`tuning_ring`];
//! nothing waits.
//!
//! The checks (the law's validation, the scenario's bounds) are made before a change is pushed
//! ([`pkm_control::tunable::TuningBounds::check`]): the loop trusts what it receives.
//!
//! ```
//! use pkm_rt::tuning::{tuning_ring, GainChange};
//! use pkm_model::Vector;
//!
//! let (mut tx, _rx) = tuning_ring::<4>(8);
//! // gain 0 of the law to 1200 on every joint, ramped over 10 cycles, from cycle 500 on
//! let change = GainChange { seq: 1, index: 0, value: Vector::<4>::repeat(1200.0), ramp_cycles: 10, not_before: 500 };
//! assert!(tx.push(change).is_ok());
//! assert!(tx.applied().is_none()); // no loop ran it yet
//! ```

use pkm_control::tunable::TunableController;
use pkm_model::Vector;

/// The most tunable gains a law may have.
pub const MAX_TUNABLE: usize = 8;

/// A checked change of one tunable gain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainChange<const N: usize> {
    /// The sender's number for it (returned in [`Applied`]).
    pub seq: u64,
    /// The gain's index among the law's tunable gains.
    pub index: usize,
    /// The new per-joint value.
    pub value: Vector<N>,
    /// Cycles over which it is ramped (0 or 1: at once).
    pub ramp_cycles: u64,
    /// The first cycle at which it may be applied (0: the next cycle). A scheduled change:
    /// the same change at the same cycle as a live one, for a run to compare with.
    pub not_before: u64,
}

/// A change the loop started applying.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Applied {
    /// The change's [`GainChange::seq`].
    pub seq: u64,
    /// The cycle of its first ramp step.
    pub cycle: u64,
    /// Whether the law has that gain (a change of an index it does not have is dropped).
    pub known: bool,
}

/// The sender's side (a non-real-time thread).
pub struct TuningTx<const N: usize> {
    tx: rtrb::Producer<GainChange<N>>,
    acks: rtrb::Consumer<Applied>,
}

#[derive(Clone, Copy)]
struct Ramp<const N: usize> {
    active: bool,
    from: Vector<N>,
    to: Vector<N>,
    start: u64,
    cycles: u64,
}

/// The loop's side: taken by [`Runner::new_tunable`](crate::Runner::new_tunable).
pub struct TuningRx<const N: usize> {
    rx: rtrb::Consumer<GainChange<N>>,
    acks: rtrb::Producer<Applied>,
    ramps: [Ramp<N>; MAX_TUNABLE],
    lost_acks: u64,
}

/// A ring of `capacity` changes (at least 1), and one of as many acknowledgements: the sender
/// for the tuning thread, the receiver for the loop.
pub fn tuning_ring<const N: usize>(capacity: usize) -> (TuningTx<N>, TuningRx<N>) {
    let (tx, rx) = rtrb::RingBuffer::new(capacity.max(1));
    let (ack_tx, ack_rx) = rtrb::RingBuffer::new(capacity.max(1));
    let idle = Ramp {
        active: false,
        from: Vector::<N>::zeros(),
        to: Vector::<N>::zeros(),
        start: 0,
        cycles: 1,
    };
    (
        TuningTx { tx, acks: ack_rx },
        TuningRx {
            rx,
            acks: ack_tx,
            ramps: [idle; MAX_TUNABLE],
            lost_acks: 0,
        },
    )
}

impl<const N: usize> TuningTx<N> {
    /// Queues a change; gives it back when the ring is full.
    pub fn push(&mut self, change: GainChange<N>) -> Result<(), GainChange<N>> {
        self.tx.push(change).map_err(|rtrb::PushError::Full(c)| c)
    }

    /// The next acknowledgement, if any.
    pub fn applied(&mut self) -> Option<Applied> {
        self.acks.pop().ok()
    }

    /// Whether the loop's side is gone (the run ended).
    pub fn is_abandoned(&self) -> bool {
        self.tx.is_abandoned()
    }
}

impl<const N: usize> TuningRx<N> {
    /// At the start of cycle `k`: takes the changes due, then sets every ramping gain of
    /// `ctrl` to its value for the cycle. Wait-free, allocation-free.
    #[inline]
    pub fn apply(&mut self, k: u64, ctrl: &mut dyn TunableController<N>) {
        while let Ok(c) = self.rx.peek() {
            if c.not_before > k {
                break;
            }
            let Ok(c) = self.rx.pop() else { break };
            let known = c.index < MAX_TUNABLE && ctrl.gain_mut(c.index).is_some();
            if known {
                let from = ctrl.gain_mut(c.index).map_or(c.value, |g| *g);
                self.ramps[c.index] = Ramp {
                    active: true,
                    from,
                    to: c.value,
                    start: k,
                    cycles: c.ramp_cycles.max(1),
                };
            }
            if self
                .acks
                .push(Applied {
                    seq: c.seq,
                    cycle: k,
                    known,
                })
                .is_err()
            {
                self.lost_acks += 1;
            }
        }
        for (i, r) in self.ramps.iter_mut().enumerate() {
            if !r.active {
                continue;
            }
            let step = k - r.start + 1;
            let value = if step >= r.cycles {
                r.active = false;
                r.to
            } else {
                r.from + (r.to - r.from) * (step as f64 / r.cycles as f64)
            };
            if let Some(g) = ctrl.gain_mut(i) {
                *g = value;
            }
        }
    }

    /// Acknowledgements the sender's ring could not take (it did not read them).
    pub fn lost_acks(&self) -> u64 {
        self.lost_acks
    }
}
