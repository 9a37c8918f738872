//! No allocation in the EtherCAT cycle after start-up: the real-time runner's cycle (the
//! Adaptive TSM step, the supervisor, one process-data exchange with the virtual drives over
//! a veth pair) and the safe stop allocate nothing, counted on every thread of this process:
//! the cycle's thread and the master's frame transport (the virtual drives run in another
//! process, in their own network namespace). Needs root (skipped with a printed reason
//! otherwise); lockstep, no timing involved.
//!
//! pkm-testkit's allocator counts one thread; the transport runs on its own, so this test
//! counts process-wide (nothing else runs in this binary while it counts).
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use pkm_ethercat::EthercatRobot;
use pkm_model::AnyRobot;
use pkm_rt::{Limits, NoSleepClock, RobotInterface, RunStatus, Runner, RunnerConfig, SafeTorque, Supervisor};
use pkm_sim::run::{load_robot, Prepared};

mod common;
use common::{hw, skip_reason, Rig, PERIOD, SERIAL};

/// Counts every thread's allocations while `ON`.
struct AllThreads;

static ON: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicUsize = AtomicUsize::new(0);
/// Those of the thread that measures.
static HERE: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static MEASURING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn note() {
    if ON.load(Ordering::Relaxed) {
        COUNT.fetch_add(1, Ordering::Relaxed);
        if MEASURING.try_with(|m| m.get()).unwrap_or(false) {
            HERE.fetch_add(1, Ordering::Relaxed);
        }
    }
}

// SAFETY: every call is forwarded unchanged to `System`; the counting touches two atomics.
unsafe impl GlobalAlloc for AllThreads {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: AllThreads = AllThreads;

/// Allocations of every thread while `f` runs, and of this thread alone.
fn allocations(f: impl FnOnce()) -> (usize, usize) {
    COUNT.store(0, Ordering::SeqCst);
    HERE.store(0, Ordering::SeqCst);
    MEASURING.with(|m| m.set(true));
    ON.store(true, Ordering::SeqCst);
    f();
    ON.store(false, Ordering::SeqCst);
    MEASURING.with(|m| m.set(false));
    (COUNT.load(Ordering::SeqCst), HERE.load(Ordering::SeqCst))
}

const LABEL: &str = "Adaptive TSM";
const WARM: u64 = 200;
const COUNTED: u64 = 2_000;

#[test]
fn the_ethercat_cycle_and_the_safe_stop_allocate_nothing() {
    // the counter counts: a Vec allocates, on another thread too
    assert_eq!(allocations(|| drop(black_box(vec![1u8; 16]))), (1, 1));
    let (all, here) = allocations(|| {
        std::thread::scope(|s| {
            s.spawn(|| {
                std::thread::park_timeout(std::time::Duration::ZERO);
                drop(black_box(vec![1u8; 16]))
            });
        })
    });
    assert!(all > here, "another thread's allocations: {all} in all, {here} here");
    if let Some(r) = skip_reason() {
        eprintln!("skipped: {r}");
        return;
    }
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rig = Rig::new("alc", &["--duration", "3"]);
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.control_rate = 1000.0;
    sc.metrics.record_rate = sc.metrics.record_rate.min(1000.0);
    sc.duration = 3.0;
    let p = match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::<4>::new(*r, &sc, base.as_deref()).unwrap(),
        _ => unreachable!(),
    };
    let robot = EthercatRobot::<4>::open(&rig.iface, &hw(), PERIOD).expect("bus to OP");
    // with distributed clocks (the example's default): the exchange carries the system time
    assert!(robot.describe().ends_with(", SYNC0)"), "{}", robot.describe());
    let ts = 1e-3;
    let mut ctrl = pkm_control::build(&p.scenario.controllers[LABEL], &p.robot, ts).unwrap();
    let mut cfg = RunnerConfig::new(1000, p.table.steps as u64);
    cfg.lockstep = true;
    cfg.start_timeout = std::time::Duration::from_secs(20);
    let limits = Limits::around_reference(
        (0..p.table.steps).map(|k| p.table.sample(k).q),
        0.3,
        57.6,
        20.0,
        1.27e6,
        0.2,
    )
    .unwrap();
    let sup = Supervisor::new(limits, SafeTorque::Damping { gain: 2.0 }, ts).unwrap();
    let mut runner = Runner::new(cfg, ctrl.as_mut(), robot, NoSleepClock, p.table.as_ref(), sup).unwrap();
    runner.start().unwrap();
    for _ in 0..WARM {
        assert_eq!(runner.cycle(), None);
    }
    let mut stops = 0;
    let n = allocations(|| {
        for _ in 0..COUNTED {
            if black_box(runner.cycle()).is_some() {
                stops += 1;
            }
        }
    });
    assert_eq!(stops, 0, "the run stopped");
    assert_eq!(runner.cycle_index(), WARM + COUNTED);
    assert_eq!(
        n,
        (0, 0),
        "allocations in {COUNTED} EtherCAT cycles (in all, on the cycle's thread)"
    );
    let n = allocations(|| {
        black_box(runner.safe_stop(&RunStatus::Completed));
    });
    assert_eq!(n, (0, 0), "the safe stop's allocations (in all, on the cycle's thread)");
}
