//! Random study specifications, built from valid and invalid pieces (huge counts included),
//! fed to the loader, the tuning check and `--check`'s plan: no panic, every refusal a located
//! one-line input error, no hang (a study is either small here or refused by its count), and
//! no large allocation (this binary's allocator counts the live bytes and their peak).
// The allocator below is `unsafe` by nature; it forwards every call unchanged to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use pkm_study::study::Study;
use proptest::prelude::*;

/// Counts the live bytes of the process and their peak.
struct Peak;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to `System`; the counting uses atomics only.
unsafe impl GlobalAlloc for Peak {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
            let now = LIVE.fetch_add(new_size, Ordering::Relaxed) + new_size;
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
}

#[global_allocator]
static GLOBAL: Peak = Peak;

/// A count: small, at the limits, or huge.
fn count() -> impl Strategy<Value = String> {
    prop_oneof![
        12 => (1u64..4).prop_map(|n| n.to_string()),
        1 => Just("0".to_string()),
        1 => Just("50001".to_string()),
        1 => Just("1000000000".to_string()),
        1 => Just("4294967295".to_string()),
        1 => Just("18446744073709551615".to_string()),
        1 => Just("-1".to_string()),
        1 => Just("1e9".to_string()),
        1 => Just("\"3\"".to_string()),
    ]
}

fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        12 => (0.0f64..0.1).prop_map(|x| format!("{x:?}")),
        2 => (-2.0f64..2.0).prop_map(|x| format!("{x:?}")),
        1 => Just("0.0".to_string()),
        1 => Just("1e300".to_string()),
        1 => Just("-1e300".to_string()),
        1 => Just("nan".to_string()),
        1 => Just("inf".to_string()),
        1 => Just("\"x\"".to_string()),
    ]
}

fn key() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => Just("plant.friction.coulomb"),
        4 => Just("plant.friction.viscous"),
        4 => Just("plant.payload.mass"),
        2 => Just("sensors.noise_std"),
        1 => Just("actuators.delay_samples"),
        1 => Just("controllers.PD.kp"),
        1 => Just("controllers.\"Adaptive TSM\".k3"),
        1 => Just("plant.nothing"),
        1 => Just("duration"),
        1 => Just("..."),
        1 => Just(""),
    ]
    .prop_map(|k| k.replace('"', "\\\""))
}

fn axis() -> impl Strategy<Value = String> {
    let values = prop_oneof![
        3 => proptest::collection::vec(number(), 0..4).prop_map(|v| format!("values = [{}]", v.join(", "))),
        2 => (number(), number(), count(), any::<bool>())
            .prop_map(|(a, b, n, l)| format!("range = {{ from = {a}, to = {b}, steps = {n}, log = {l} }}")),
        1 => proptest::collection::vec(number(), 0..3).prop_map(|v| format!("scale = [{}]", v.join(", "))),
    ];
    (key(), values).prop_map(|(k, v)| format!("[[axis]]\nkey = \"{k}\"\n{v}\n"))
}

fn monte_carlo() -> impl Strategy<Value = String> {
    (
        count(),
        key(),
        prop_oneof![Just("uniform"), Just("normal"), Just("log-uniform"), Just("cauchy")],
        number(),
        number(),
    )
        .prop_map(|(draws, k, d, a, b)| {
            let params = match d {
                "normal" => format!("mean = {a}\nstd = {b}\nmin = 0.0\nmax = 1.0"),
                _ => format!("low = {a}\nhigh = {b}"),
            };
            format!("[monte_carlo]\ndraws = {draws}\nseed = 3\n[[monte_carlo.vary]]\nkey = \"{k}\"\ndistribution = \"{d}\"\n{params}\n")
        })
}

fn tune() -> impl Strategy<Value = String> {
    (count(), number(), number(), number()).prop_map(|(budget, low, high, max)| {
        format!("[tune]\ncontroller = \"PD\"\nobjective = \"rmse_q_deg\"\nbudget = {budget}\n[[tune.gain]]\nkey = \"kp\"\nlow = {low}\nhigh = {high}\n[[tune.constraint]]\nmetric = \"torque_share\"\nmax = {max}\n")
    })
}

fn spec() -> impl Strategy<Value = String> {
    (
        prop_oneof![4 => Just("[\"PD\"]"), 2 => Just("[\"PD\", \"TSM\"]"), 1 => Just("[]"), 1 => Just("[\"nope\"]")],
        prop_oneof![8 => Just("0.05"), 1 => Just("0.0"), 1 => Just("-1.0"), 1 => Just("1e12"), 1 => Just("nan")],
        count(),
        proptest::collection::vec(axis(), 0..3),
        proptest::option::of(monte_carlo()),
        proptest::option::of(tune()),
        prop_oneof![
            3 => Just(String::new()),
            1 => (key(), number()).prop_map(|(k, v)| format!("[[set]]\nkey = \"{k}\"\nvalue = {v}\n")),
            1 => number().prop_map(|g| format!("[outputs]\nseries = true\nmax_gb = {g}\n")),
            1 => Just("unknown = 1\n".to_string()),
            1 => Just("[report]\nmetrics = [\"rmse_c_mm\", \"nope\"]\n".to_string()),
        ],
    )
        .prop_map(|(controllers, duration, reps, axes, mc, tune, extra)| {
            // top-level keys first, then the tables
            format!(
                "name = \"fuzz\"\nbase = \"paper-s1\"\ncontrollers = {controllers}\nduration = {duration}\nreplications = {reps}\n{}{}{}{}",
                axes.concat(),
                mc.unwrap_or_default(),
                tune.unwrap_or_default(),
                extra
            )
        })
}

/// The most live memory a check of a random specification may take (the base scenario and a
/// study of at most a few hundred small points).
const PEAK_BYTES: usize = 1 << 30;

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_specs_are_checked_without_panic_hang_or_large_allocation(text in spec()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fuzz.toml");
        std::fs::write(&path, &text).unwrap();
        let before = LIVE.load(Ordering::Relaxed);
        PEAK.store(before, Ordering::Relaxed);
        match Study::load(&path) {
            Err(e) => {
                prop_assert!(e.is_input(), "{e}");
                let m = e.to_string();
                prop_assert!(!m.contains('\n'), "one line: {m}");
                prop_assert!(m.contains("fuzz.toml"), "names the file: {m}");
                // a cited line is a line of the file
                if let Some(line) = m
                    .split_once("fuzz.toml:")
                    .and_then(|(_, r)| r.split(|c: char| !c.is_ascii_digit()).next())
                    .and_then(|n| n.parse::<usize>().ok())
                {
                    prop_assert!(line >= 1 && line <= text.lines().count(), "line {line}: {m}\n{text}");
                }
            }
            Ok(study) => {
                prop_assert!(study.points.len() as u64 <= pkm_study::study::MAX_POINTS);
                if study.spec.tune.is_some() {
                    let _ = pkm_study::tune::Tuning::new(&study).map(|_| ());
                } else if study.runs.len() <= 8 {
                    // `--check`: every run prepared (short runs: 0.05 s)
                    if let Err(e) = pkm_study::exec::plan(&study, None, None) {
                        prop_assert!(e.is_input() && !e.to_string().contains('\n'), "{e}");
                    }
                }
            }
        }
        let peak = PEAK.load(Ordering::Relaxed).saturating_sub(before);
        prop_assert!(peak < PEAK_BYTES, "peak {peak} bytes for\n{text}");
    }
}
