//! The clock of ethercrab's timeouts (an embassy-time driver, ethercrab built without its
//! `std` feature): a fixed table of wake-ups served by one thread. Arming a timeout, which
//! ethercrab does at every process-data exchange, allocates nothing (the async-io timers of
//! ethercrab's `std` feature allocate in their reactor at every one).
// `time_driver_impl!` exports the driver's two functions by name.
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex, Once, OnceLock};
use std::task::Waker;
use std::time::{Duration, Instant};

use embassy_time_driver::Driver;

/// Distinct wakers waiting at once (one per thread blocked on the bus, in practice).
const SLOTS: usize = 32;

struct Clock {
    slots: Mutex<[Option<(u64, Waker)>; SLOTS]>,
    changed: Condvar,
    thread: Once,
}

embassy_time_driver::time_driver_impl!(static CLOCK: Clock = Clock {
    slots: Mutex::new([const { None }; SLOTS]),
    changed: Condvar::new(),
    thread: Once::new(),
});

static NO_THREAD: AtomicBool = AtomicBool::new(false);

fn epoch() -> Instant {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    *EPOCH.get_or_init(Instant::now)
}

/// Nanoseconds since the clock's epoch (the first call): the time base of the bus.
pub fn now_ns() -> u64 {
    epoch().elapsed().as_nanos() as u64
}

impl Driver for Clock {
    /// Microseconds (embassy-time's default tick rate, 1 MHz).
    fn now(&self) -> u64 {
        epoch().elapsed().as_micros() as u64
    }

    fn schedule_wake(&self, at: u64, waker: &Waker) {
        self.thread.call_once(|| {
            let _ = epoch();
            // spawned once, at the first timeout (start-up)
            let spawned = std::thread::Builder::new()
                .name("ethercat-clock".into())
                .spawn(|| CLOCK.serve());
            // without its thread every wake-up is immediate: the timeouts still expire (a
            // timer polled again checks the time), busily
            NO_THREAD.store(spawned.is_err(), Ordering::Relaxed);
        });
        if NO_THREAD.load(Ordering::Relaxed) {
            waker.wake_by_ref();
            return;
        }
        let mut slots = self.slots.lock().unwrap_or_else(|e| e.into_inner());
        // one slot per waker, at its earliest time
        if let Some((t, _)) = slots.iter_mut().flatten().find(|(_, w)| w.will_wake(waker)) {
            if at < *t {
                *t = at;
                self.changed.notify_one();
            }
            return;
        }
        if let Some(free) = slots.iter_mut().find(|s| s.is_none()) {
            *free = Some((at, waker.clone()));
            self.changed.notify_one();
            return;
        }
        drop(slots);
        // the table is full: wake now (the future polls again and asks again)
        waker.wake_by_ref();
    }
}

impl Clock {
    /// Wakes each waker at its time.
    fn serve(&self) {
        let mut due: [Option<Waker>; SLOTS] = [const { None }; SLOTS];
        let mut slots = self.slots.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            let now = self.now();
            let mut next = u64::MAX;
            for (k, s) in slots.iter_mut().enumerate() {
                match s {
                    Some((t, _)) if *t <= now => due[k] = s.take().map(|(_, w)| w),
                    Some((t, _)) => next = next.min(*t),
                    None => {}
                }
            }
            if due.iter().any(Option::is_some) {
                drop(slots);
                for w in due.iter_mut() {
                    if let Some(w) = w.take() {
                        w.wake();
                    }
                }
                slots = self.slots.lock().unwrap_or_else(|e| e.into_inner());
                continue;
            }
            slots = if next == u64::MAX {
                self.changed.wait(slots).unwrap_or_else(|e| e.into_inner())
            } else {
                let wait = Duration::from_micros(next - now);
                self.changed
                    .wait_timeout(slots, wait)
                    .unwrap_or_else(|e| e.into_inner())
                    .0
            };
        }
    }
}
