//! Per-cycle telemetry frames out of the real-time thread.
//!
//! With [`crate::Runner::with_frames`], every executed cycle copies one fixed-size [`Frame`]
//! (the cycle's time, joints, reference, torque, the controller's sliding variable and
//! estimates, its timing and the loop's counters) into a wait-free single-producer,
//! single-consumer ring ([`frame_ring`]). The loop never waits for the reader: when the ring is
//! full the frame is dropped and counted ([`FrameSource::dropped`], and every later frame
//! carries the count). Pushing allocates nothing (the ring is allocated once, by
//! [`frame_ring`]); a reader on another thread ([`FrameSource::pop`]) decimates, encodes and
//! serves the frames (the `pkm-live` crate).
//!
//! What the loop does not compute is left to the reader: the joint error `q − q_d`
//! ([`Frame::e_q`]) and the measured pose (the forward model of `q`, too costly for the cycle).
//!
//! ```
//! use pkm_rt::frames::{frame_ring, Frame};
//!
//! let (mut sink, mut source) = frame_ring::<4>(2);
//! for k in 0..3 {
//!     sink.push(&Frame { cycle: k, ..Frame::empty() });
//! }
//! // the third did not fit: dropped and counted, the loop went on
//! assert_eq!(source.dropped(), 1);
//! assert_eq!(source.pop().map(|f| f.cycle), Some(0));
//! assert_eq!(source.pop().map(|f| f.cycle), Some(1));
//! assert!(source.pop().is_none());
//! ```

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use pkm_model::{Theta, Vector, NPARAM};

/// The supervisor's view of a cycle, as a frame tells it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum SupervisorState {
    /// A fresh measurement, checked, and a new command.
    Running = 0,
    /// No fresh measurement this cycle: the last command is held.
    Holding = 1,
}

impl SupervisorState {
    /// The state's name (`"running"`, `"holding"`).
    pub fn name(self) -> &'static str {
        match self {
            SupervisorState::Running => "running",
            SupervisorState::Holding => "holding",
        }
    }
}

/// One executed cycle, as the real-time thread saw it (fixed size, `Copy`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame<const N: usize> {
    /// Cycle index.
    pub cycle: u64,
    /// Control time `cycle · T_s` (s).
    pub t: f64,
    /// Measured joints, the last measurement (rad).
    pub q: Vector<N>,
    /// Desired joints (rad).
    pub q_d: Vector<N>,
    /// Desired pose (m, m, m, rad).
    pub x_d: Vector<N>,
    /// Command sent (N·m).
    pub tau: Vector<N>,
    /// The controller's sliding variable after its step (NaN for laws without one).
    pub s: Vector<N>,
    /// The controller's estimates after its step (NaN for laws that do not adapt).
    pub theta: Theta,
    /// Wake-up lateness (ns; 0 in lockstep).
    pub lateness_ns: u64,
    /// Wake-up to wake-up interval (ns; 0 at the first cycle).
    pub period_ns: u64,
    /// Controller step (ns; 0 when the command was held).
    pub compute_ns: u64,
    /// Command-to-measurement round trip of this cycle's measurement (ns), if measured.
    pub round_trip_ns: Option<u64>,
    /// The supervisor's state.
    pub state: SupervisorState,
    /// Deadline misses so far (after the grace period).
    pub misses: u64,
    /// Cycles without a fresh measurement so far.
    pub missing_measurements: u64,
    /// Cycles skipped so far.
    pub skipped_cycles: u64,
    /// Frames dropped so far because the ring was full.
    pub dropped_frames: u64,
}

impl<const N: usize> Frame<N> {
    /// A frame of zeros (NaN sliding variable and estimates) at cycle 0.
    pub fn empty() -> Self {
        Self {
            cycle: 0,
            t: 0.0,
            q: Vector::<N>::zeros(),
            q_d: Vector::<N>::zeros(),
            x_d: Vector::<N>::zeros(),
            tau: Vector::<N>::zeros(),
            s: Vector::<N>::repeat(f64::NAN),
            theta: Theta::repeat(f64::NAN),
            lateness_ns: 0,
            period_ns: 0,
            compute_ns: 0,
            round_trip_ns: None,
            state: SupervisorState::Running,
            misses: 0,
            missing_measurements: 0,
            skipped_cycles: 0,
            dropped_frames: 0,
        }
    }

    /// The joint error `q − q_d` (rad), as the tracking metrics define it.
    pub fn e_q(&self) -> Vector<N> {
        self.q - self.q_d
    }

    /// Whether the frame carries estimates.
    pub fn has_estimates(&self) -> bool {
        !self.theta[0].is_nan()
    }

    /// Whether the frame carries a sliding variable.
    pub fn has_sliding_variable(&self) -> bool {
        !self.s[0].is_nan()
    }
}

/// Number of estimates a frame carries.
pub const FRAME_ESTIMATES: usize = NPARAM;

/// The real-time side of a frame ring: [`FrameSink::push`] never blocks and never allocates.
pub struct FrameSink<const N: usize> {
    tx: rtrb::Producer<Frame<N>>,
    dropped: Arc<AtomicU64>,
    dropped_local: u64,
    lossless: bool,
}

/// The reader's side of a frame ring.
pub struct FrameSource<const N: usize> {
    rx: rtrb::Consumer<Frame<N>>,
    dropped: Arc<AtomicU64>,
}

/// A ring of `capacity` frames (at least 1; allocated here, once): the sink for the loop, the
/// source for the reader's thread.
pub fn frame_ring<const N: usize>(capacity: usize) -> (FrameSink<N>, FrameSource<N>) {
    let (tx, rx) = rtrb::RingBuffer::new(capacity.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    (
        FrameSink {
            tx,
            dropped: dropped.clone(),
            dropped_local: 0,
            lossless: false,
        },
        FrameSource { rx, dropped },
    )
}

impl<const N: usize> FrameSink<N> {
    /// Copies `frame` into the ring (its `dropped_frames` set to the count so far), or, when
    /// the ring is full, drops it and counts it. Wait-free.
    #[inline]
    pub fn push(&mut self, frame: &Frame<N>) {
        let mut f = *frame;
        f.dropped_frames = self.dropped_local;
        loop {
            match self.tx.push(f) {
                Ok(()) => return,
                Err(rtrb::PushError::Full(back)) if self.lossless && !self.tx.is_abandoned() => {
                    f = back;
                    std::thread::yield_now();
                }
                Err(_) => break,
            }
        }
        self.dropped_local += 1;
        self.dropped.store(self.dropped_local, Ordering::Relaxed);
    }

    /// Lossless: [`FrameSink::push`] waits for room instead of dropping (while the reader is
    /// there). For lockstep runs only, where no deadline is kept and every frame is wanted
    /// (a recording that equals the run's series); never in real time.
    pub fn set_lossless(&mut self, lossless: bool) {
        self.lossless = lossless;
    }

    /// Frames dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped_local
    }
}

impl<const N: usize> FrameSource<N> {
    /// The oldest frame not read yet, if any.
    #[inline]
    pub fn pop(&mut self) -> Option<Frame<N>> {
        self.rx.pop().ok()
    }

    /// Frames dropped so far because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Whether the loop's side is gone (the runner was dropped) — with an empty ring, no frame
    /// will come any more.
    pub fn is_abandoned(&self) -> bool {
        self.rx.is_abandoned()
    }

    /// Frames waiting in the ring.
    pub fn len(&self) -> usize {
        self.rx.slots()
    }

    /// Whether no frame is waiting.
    pub fn is_empty(&self) -> bool {
        self.rx.is_empty()
    }
}
