//! A wait-free single-producer, single-consumer ring of any `Copy` frame (the simulator's and
//! the plant server's frames; the real-time loop's has its own, [`pkm_rt::frames`]).
//!
//! [`Sink::push`] never allocates (the ring is allocated once, by [`ring`]); when the ring is
//! full it drops the frame and counts it, or, lossless ([`Sink::set_lossless`]), waits for
//! room while the reader is there (a simulation or a lockstep run: no deadline to keep, and
//! every frame is wanted).
//!
//! ```
//! let (mut sink, mut source) = pkm_live::ring::ring::<u64>(2);
//! for k in 0..3 {
//!     sink.push(k);
//! }
//! assert_eq!(sink.dropped(), 1);
//! assert_eq!(source.pop(), Some(0));
//! assert_eq!(source.pop(), Some(1));
//! assert_eq!(source.pop(), None);
//! ```

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The producer's side.
pub struct Sink<T> {
    tx: rtrb::Producer<T>,
    dropped: Arc<AtomicU64>,
    dropped_local: u64,
    lossless: bool,
}

/// The reader's side.
pub struct Source<T> {
    rx: rtrb::Consumer<T>,
    dropped: Arc<AtomicU64>,
}

/// A ring of `capacity` frames (at least 1).
pub fn ring<T>(capacity: usize) -> (Sink<T>, Source<T>) {
    let (tx, rx) = rtrb::RingBuffer::new(capacity.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    (
        Sink {
            tx,
            dropped: dropped.clone(),
            dropped_local: 0,
            lossless: false,
        },
        Source { rx, dropped },
    )
}

impl<T> Sink<T> {
    /// Copies `frame` into the ring; when it is full, drops it and counts it (or, lossless,
    /// waits for room while the reader is there). Returns whether it went in.
    #[inline]
    pub fn push(&mut self, frame: T) -> bool {
        let mut f = frame;
        loop {
            match self.tx.push(f) {
                Ok(()) => return true,
                Err(rtrb::PushError::Full(back)) if self.lossless && !self.tx.is_abandoned() => {
                    f = back;
                    std::thread::yield_now();
                }
                Err(_) => break,
            }
        }
        self.dropped_local += 1;
        self.dropped.store(self.dropped_local, Ordering::Relaxed);
        false
    }

    /// Lossless: [`Sink::push`] waits for room instead of dropping. Never in real time.
    pub fn set_lossless(&mut self, lossless: bool) {
        self.lossless = lossless;
    }

    /// Frames dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped_local
    }
}

impl<T> Source<T> {
    /// The oldest frame not read yet, if any.
    #[inline]
    pub fn pop(&mut self) -> Option<T> {
        self.rx.pop().ok()
    }

    /// Frames dropped so far because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Whether the producer is gone.
    pub fn is_abandoned(&self) -> bool {
        self.rx.is_abandoned()
    }

    /// Whether no frame is waiting.
    pub fn is_empty(&self) -> bool {
        self.rx.is_empty()
    }
}
