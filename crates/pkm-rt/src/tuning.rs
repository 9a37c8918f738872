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

use pkm_control::tunable::Tunable;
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
    /// `ctrl` to its value for the cycle. Wait-free, allocation-free. `ctrl` is the loop's
    /// controller (a [`pkm_control::TunableController`]) or any other holder of its gains (the
    /// simulator's: `pkm_live::sim`).
    #[inline]
    pub fn apply<T: Tunable<N> + ?Sized>(&mut self, k: u64, ctrl: &mut T) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use pkm_control::tunable::Tunable;
    use pkm_control::{ControlError, Controller, JointState, Reference, Snapshot};
    use pkm_model::Theta;

    /// A controller with one tunable gain, `k`.
    struct OneGain {
        k: Vector<2>,
    }

    impl Controller<2> for OneGain {
        fn law(&self) -> &'static str {
            "one-gain"
        }
        fn step(&mut self, _: f64, _: &JointState<2>, _: &Reference<2>, t: &mut Vector<2>) -> Result<(), ControlError> {
            *t = self.k;
            Ok(())
        }
        fn reset(&mut self) {}
        fn snapshot(&self) -> Snapshot<2> {
            Snapshot {
                law: "one-gain",
                steps: 0,
                integral: Vector::<2>::zeros(),
                theta: Theta::zeros(),
                x_guess: None,
                warm_start: None,
            }
        }
        fn restore(&mut self, _: &Snapshot<2>) -> Result<(), ControlError> {
            Ok(())
        }
    }

    impl Tunable<2> for OneGain {
        fn tunable(&self) -> &'static [&'static str] {
            &["k"]
        }
        fn gain_mut(&mut self, index: usize) -> Option<&mut Vector<2>> {
            (index == 0).then_some(&mut self.k)
        }
    }

    fn change(seq: u64, index: usize, v: f64, ramp_cycles: u64, not_before: u64) -> GainChange<2> {
        GainChange {
            seq,
            index,
            value: Vector::<2>::repeat(v),
            ramp_cycles,
            not_before,
        }
    }

    #[test]
    fn a_change_is_taken_when_due_and_ramped_linearly_to_its_value() {
        let mut c = OneGain {
            k: Vector::<2>::repeat(1000.0),
        };
        let (mut tx, mut rx) = tuning_ring::<2>(4);
        tx.push(change(1, 0, 2000.0, 4, 10)).unwrap();
        let mut seen = Vec::new();
        for k in 0..16 {
            rx.apply(k, &mut c);
            seen.push(c.k[0]);
        }
        // nothing before cycle 10; then a quarter of the way per cycle, exactly the value at 13
        assert_eq!(&seen[..10], &[1000.0; 10]);
        assert_eq!(&seen[10..], &[1250.0, 1500.0, 1750.0, 2000.0, 2000.0, 2000.0]);
        assert_eq!(
            tx.applied(),
            Some(Applied {
                seq: 1,
                cycle: 10,
                known: true
            })
        );

        // a change of a gain still ramping starts from where it is; one of a gain the law does
        // not have is acknowledged as unknown and changes nothing
        tx.push(change(2, 0, 1000.0, 2, 0)).unwrap();
        tx.push(change(3, 5, 1.0, 1, 0)).unwrap();
        rx.apply(20, &mut c);
        assert_eq!(c.k[0], 1500.0);
        tx.push(change(4, 0, 3000.0, 2, 0)).unwrap();
        rx.apply(21, &mut c);
        assert_eq!(c.k[0], 2250.0, "halfway from 1500 to 3000");
        rx.apply(22, &mut c);
        assert_eq!(c.k, Vector::<2>::repeat(3000.0));
        let acks: Vec<(u64, u64, bool)> = std::iter::from_fn(|| tx.applied())
            .map(|a| (a.seq, a.cycle, a.known))
            .collect();
        assert_eq!(acks, [(2, 20, true), (3, 20, false), (4, 21, true)]);

        // a full ring gives the change back; no ramp: at once
        for s in 0..4 {
            tx.push(change(10 + s, 0, 500.0, 0, 100)).unwrap();
        }
        assert_eq!(tx.push(change(99, 0, 1.0, 0, 0)).unwrap_err().seq, 99);
        rx.apply(100, &mut c);
        assert_eq!(c.k[0], 500.0);
        assert_eq!(rx.lost_acks(), 0);
    }
}
