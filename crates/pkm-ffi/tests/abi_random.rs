//! Random calls through the C ABI, as a careless or hostile C program makes them: seeded random
//! values (ordinary, NaN, ±∞, ±1e300, tiny), lengths that are wrong, null pointers, handles of
//! the wrong kind, freed handles, bad TOML and labels. Whatever the call, it returns a status
//! (never `PKM_STATUS_PANIC`, never a crash); on `PKM_STATUS_OK` every value it wrote is finite,
//! on an error it wrote nothing and `pkm_last_error()` says why.
//!
//! One test function, on one thread: the freed-handle checks rely on no other thread
//! allocating between a free and the next call.
#![allow(unsafe_code)]

use std::ffi::{c_char, CStr, CString};
use std::ptr;

use pkm_ffi::*;

/// splitmix64: a small, seeded generator (the sequence is the same on every machine).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
    /// A value a C caller might pass: mostly plausible, sometimes hostile.
    fn value(&mut self) -> f64 {
        match self.below(12) {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 1e300,
            4 => -1e300,
            5 => 1e-300,
            6 => 0.0,
            7 => 1e6 * (2.0 * self.unit() - 1.0),
            _ => 2.0 * self.unit() - 1.0,
        }
    }
    /// Mostly a pose near Veloce's working box, sometimes hostile values.
    fn pose(&mut self) -> [f64; 16] {
        let mut a = [0.0; 16];
        if self.chance(0.6) {
            a[0] = 0.1 * (2.0 * self.unit() - 1.0);
            a[1] = 0.1 * (2.0 * self.unit() - 1.0);
            a[2] = -0.55 + 0.05 * (2.0 * self.unit() - 1.0);
            a[3] = 0.7 * (2.0 * self.unit() - 1.0);
        } else {
            for v in a.iter_mut().take(4) {
                *v = self.value();
            }
        }
        for v in a.iter_mut().skip(4) {
            *v = self.value();
        }
        a
    }
    fn values(&mut self) -> [f64; 16] {
        let mut a = [0.0; 16];
        for v in a.iter_mut() {
            *v = if self.chance(0.5) {
                2.0 * self.unit() - 1.0
            } else {
                self.value()
            };
        }
        a
    }
    fn len(&mut self) -> usize {
        [4, 4, 4, 4, 3, 0, 1, 5, 16, usize::MAX][self.below(10)]
    }
}

const SENTINEL: f64 = 123_456.789;

fn last_error() -> String {
    unsafe { CStr::from_ptr(pkm_last_error()) }
        .to_string_lossy()
        .into_owned()
}

/// Checks one call's outcome: not a panic; OK → the written outputs are finite; an error →
/// nothing written, a message.
fn outcome(call: &str, status: PkmStatus, outputs: &[&[f64]], calls: &mut Calls) {
    assert_ne!(status, PkmStatus::Panic, "{call}: {}", last_error());
    if status == PkmStatus::Ok {
        calls.ok += 1;
        for o in outputs {
            for v in o.iter().filter(|v| **v != SENTINEL) {
                assert!(v.is_finite(), "{call}: OK with a non-finite output {v} in {o:?}");
            }
        }
    } else {
        calls.refused += 1;
        assert!(!last_error().is_empty(), "{call}: {status:?} without a message");
        for o in outputs {
            assert!(
                o.iter().all(|v| *v == SENTINEL),
                "{call}: {status:?} but an output was written: {o:?}"
            );
        }
    }
}

#[derive(Default)]
struct Calls {
    ok: usize,
    refused: usize,
}

fn out() -> [f64; 16] {
    [SENTINEL; 16]
}

/// A pointer to `a`, or null now and then.
fn maybe(rng: &mut Rng, a: &[f64; 16]) -> *const f64 {
    if rng.chance(0.05) {
        ptr::null()
    } else {
        a.as_ptr()
    }
}

fn maybe_mut(rng: &mut Rng, a: &mut [f64; 16]) -> *mut f64 {
    if rng.chance(0.05) {
        ptr::null_mut()
    } else {
        a.as_mut_ptr()
    }
}

const CONFIGS: [&str; 10] = [
    "controller = \"adaptive-tsm\"",
    "controller = \"tsm\"\nk1 = 900.0",
    "controller = \"pd\"",
    "controller = \"pid\"",
    "controller = \"computed-torque\"",
    "controller = \"augmented-pd\"",
    "controller = \"slotine-li\"",
    "controller = \"standard-tsm\"",
    "controller = \"tsm\"\nk1 = -1.0",
    "controller = [1, 2",
];

const LABELS: [&str; 6] = ["Adaptive TSM", "TSM", "PD", "tsm", "nonesuch", ""];
const SCENARIOS: [&str; 5] = ["paper-s1", "paper-s2", "pick-and-place", "nonesuch", "[controllers]\n"];

#[test]
fn random_calls_never_panic_crash_or_answer_ok_with_nan() {
    let mut rng = Rng(0x5EED_0001);
    let mut calls = Calls::default();

    let mut veloce = ptr::null_mut();
    let mut delta = ptr::null_mut();
    assert_eq!(
        unsafe { pkm_robot_builtin(c"veloce".as_ptr(), &mut veloce) },
        PkmStatus::Ok
    );
    assert_eq!(
        unsafe { pkm_robot_builtin(c"delta".as_ptr(), &mut delta) },
        PkmStatus::Ok
    );
    let mut traj = ptr::null_mut();
    assert_eq!(
        unsafe { pkm_trajectory_t2(0.1, 0.1, 0.025, -0.55, 0.785, 1.0, 2.0, &mut traj) },
        PkmStatus::Ok
    );
    let mut ctrls: Vec<*mut PkmController> = Vec::new();
    for config in CONFIGS.iter().take(8) {
        let c = CString::new(*config).unwrap();
        let mut h = ptr::null_mut();
        assert_eq!(
            unsafe { pkm_controller_new(veloce, c.as_ptr(), 1e-4, &mut h) },
            PkmStatus::Ok
        );
        ctrls.push(h);
    }

    // robots as the calls see them: live ones, null, and handles of other kinds cast to it
    let robot = |rng: &mut Rng, ctrls: &[*mut PkmController]| -> *const PkmRobot {
        match rng.below(10) {
            0 => ptr::null(),
            1 => traj.cast::<PkmRobot>(),
            2 => ctrls[0].cast::<PkmRobot>(),
            3 => delta,
            _ => veloce,
        }
    };
    let controller = |rng: &mut Rng, ctrls: &[*mut PkmController]| -> *mut PkmController {
        match rng.below(12) {
            0 => ptr::null_mut(),
            1 => veloce.cast::<PkmController>(),
            2 => traj.cast::<PkmController>(),
            _ => ctrls[rng.below(ctrls.len())],
        }
    };

    for k in 0..20_000 {
        let call = rng.below(11);
        let a = rng.pose();
        let b = rng.values();
        let c = rng.values();
        let d = rng.values();
        let n = rng.len();
        let (mut o1, mut o2, mut o3) = (out(), out(), out());
        let r = robot(&mut rng, &ctrls);
        match call {
            0 => {
                let st = unsafe { pkm_robot_ik(r, maybe(&mut rng, &a), n, maybe_mut(&mut rng, &mut o1)) };
                outcome(&format!("#{k} ik"), st, &[&o1], &mut calls);
            }
            1 => {
                let guess = if rng.chance(0.5) { ptr::null() } else { b.as_ptr() };
                let st = unsafe { pkm_robot_fk(r, maybe(&mut rng, &c), guess, n, maybe_mut(&mut rng, &mut o1)) };
                outcome(&format!("#{k} fk"), st, &[&o1], &mut calls);
            }
            2 => {
                let st = unsafe {
                    pkm_robot_inverse_models(
                        r,
                        maybe(&mut rng, &a),
                        maybe(&mut rng, &b),
                        maybe(&mut rng, &c),
                        n,
                        maybe_mut(&mut rng, &mut o1),
                        maybe_mut(&mut rng, &mut o2),
                        maybe_mut(&mut rng, &mut o3),
                    )
                };
                outcome(&format!("#{k} inverse_models"), st, &[&o1, &o2, &o3], &mut calls);
            }
            3 => {
                // q from the pose's inverse model when it has one (a consistent configuration),
                // else random values
                let mut q = out();
                let qs = unsafe { pkm_robot_ik(veloce, a.as_ptr(), 4, q.as_mut_ptr()) };
                if qs != PkmStatus::Ok || rng.chance(0.2) {
                    q = c;
                }
                let st = unsafe {
                    pkm_robot_regressor(
                        r,
                        maybe(&mut rng, &q),
                        maybe(&mut rng, &a),
                        maybe(&mut rng, &b),
                        maybe(&mut rng, &d),
                        n,
                        maybe_mut(&mut rng, &mut o1),
                    )
                };
                outcome(&format!("#{k} regressor"), st, &[&o1], &mut calls);
            }
            4 => {
                let ctrl = controller(&mut rng, &ctrls);
                let yd = if rng.chance(0.5) { ptr::null() } else { d.as_ptr() };
                let mut q = out();
                let _ = unsafe { pkm_robot_ik(veloce, a.as_ptr(), 4, q.as_mut_ptr()) };
                if rng.chance(0.3) {
                    q = b;
                }
                let t = if rng.chance(0.9) { k as f64 * 1e-4 } else { rng.value() };
                let st = unsafe {
                    pkm_controller_step(
                        ctrl,
                        t,
                        maybe(&mut rng, &q),
                        maybe(&mut rng, &c),
                        maybe(&mut rng, &q),
                        maybe(&mut rng, &b),
                        maybe(&mut rng, &d),
                        maybe(&mut rng, &a),
                        yd,
                        n,
                        maybe_mut(&mut rng, &mut o1),
                    )
                };
                outcome(&format!("#{k} step"), st, &[&o1], &mut calls);
                if rng.chance(0.05) {
                    let st = unsafe { pkm_controller_reset(controller(&mut rng, &ctrls)) };
                    outcome(&format!("#{k} reset"), st, &[], &mut calls);
                }
            }
            5 => {
                let ctrl = controller(&mut rng, &ctrls);
                let mut adaptive = false;
                let st = unsafe {
                    pkm_controller_estimates(
                        ctrl,
                        maybe_mut(&mut rng, &mut o1),
                        [4, 4, 3, 0][rng.below(4)],
                        &mut adaptive,
                    )
                };
                outcome(&format!("#{k} estimates"), st, &[&o1], &mut calls);
                let mut law: *const c_char = ptr::null();
                let st = unsafe { pkm_controller_law(ctrl, &mut law) };
                outcome(&format!("#{k} law"), st, &[], &mut calls);
                if st == PkmStatus::Ok {
                    assert!(!unsafe { CStr::from_ptr(law) }.to_bytes().is_empty());
                }
            }
            6 => {
                let tr = match rng.below(6) {
                    0 => ptr::null(),
                    1 => veloce.cast::<PkmTrajectory>(),
                    _ => traj.cast_const(),
                };
                let t = if rng.chance(0.7) {
                    10.0 * rng.unit()
                } else {
                    rng.value()
                };
                let nn = [4, 3, 4, 2, 0, 5][rng.below(6)];
                let st = unsafe {
                    pkm_trajectory_sample(
                        tr,
                        t,
                        nn,
                        maybe_mut(&mut rng, &mut o1),
                        maybe_mut(&mut rng, &mut o2),
                        maybe_mut(&mut rng, &mut o3),
                    )
                };
                outcome(&format!("#{k} sample"), st, &[&o1, &o2, &o3], &mut calls);
            }
            7 => {
                let mut h = ptr::null_mut();
                let [p0, p1, p2, p3, p4, p5, p6] = [b[0], b[1], b[2], b[3], b[4], b[5], b[6]];
                let st = unsafe { pkm_trajectory_t2(p0, p1, p2, p3, p4, p5.abs(), p6.abs(), &mut h) };
                outcome(&format!("#{k} t2"), st, &[], &mut calls);
                if st == PkmStatus::Ok {
                    let st =
                        unsafe { pkm_trajectory_sample(h, 3.0, 4, o1.as_mut_ptr(), o2.as_mut_ptr(), o3.as_mut_ptr()) };
                    outcome(&format!("#{k} sample of t2({b:?})"), st, &[&o1, &o2, &o3], &mut calls);
                    unsafe { pkm_trajectory_free(h) };
                }
            }
            8 => {
                let config = CString::new(CONFIGS[rng.below(CONFIGS.len())]).unwrap();
                let ts = [1e-4, 1e-3, 0.0, -1e-4, f64::NAN, 1e300][rng.below(6)];
                let mut h = ptr::null_mut();
                let st = unsafe { pkm_controller_new(r, config.as_ptr(), ts, &mut h) };
                outcome(&format!("#{k} controller_new"), st, &[], &mut calls);
                unsafe { pkm_controller_free(h) };
            }
            9 => {
                let sc = CString::new(SCENARIOS[rng.below(SCENARIOS.len())]).unwrap();
                let label = CString::new(LABELS[rng.below(LABELS.len())]).unwrap();
                let mut h = ptr::null_mut();
                let st = unsafe { pkm_controller_from_scenario(r, sc.as_ptr(), label.as_ptr(), 1e-4, &mut h) };
                outcome(&format!("#{k} controller_from_scenario"), st, &[], &mut calls);
                unsafe { pkm_controller_free(h) };
            }
            _ => {
                let mut dof = 0usize;
                let st = unsafe { pkm_robot_dof(r, &mut dof) };
                outcome(&format!("#{k} dof"), st, &[], &mut calls);
                if st == PkmStatus::Ok {
                    assert!(dof == 3 || dof == 4);
                }
            }
        }
    }
    // the budget reached both sides
    assert!(
        calls.ok > 3000 && calls.refused > 3000,
        "ok {}, refused {}",
        calls.ok,
        calls.refused
    );

    // a freed handle: every call refuses it (nothing is allocated between the free and the
    // call), and freeing it again is ignored
    let mut gone = ptr::null_mut();
    assert_eq!(
        unsafe { pkm_robot_builtin(c"veloce".as_ptr(), &mut gone) },
        PkmStatus::Ok
    );
    unsafe { pkm_robot_free(gone) };
    let mut dof = 0usize;
    let st = unsafe { pkm_robot_dof(gone, &mut dof) };
    assert_eq!(st, PkmStatus::InvalidHandle);
    assert!(
        last_error().contains("expected a live PkmRobot handle"),
        "{}",
        last_error()
    );
    let x = [0.0, 0.0, -0.55, 0.0];
    let mut q = out();
    assert_eq!(
        unsafe { pkm_robot_ik(gone, x.as_ptr(), 4, q.as_mut_ptr()) },
        PkmStatus::InvalidHandle
    );
    assert_eq!(q, out());
    unsafe { pkm_robot_free(gone) };
    assert!(last_error().contains("PkmRobot"), "{}", last_error());

    let mut stale = ptr::null_mut();
    let cfg = c"controller = \"adaptive-tsm\"";
    assert_eq!(
        unsafe { pkm_controller_new(veloce, cfg.as_ptr(), 1e-4, &mut stale) },
        PkmStatus::Ok
    );
    unsafe { pkm_controller_free(stale) };
    assert_eq!(unsafe { pkm_controller_reset(stale) }, PkmStatus::InvalidHandle);
    unsafe { pkm_controller_free(stale) };

    // a handle of another kind, by name
    let st = unsafe { pkm_robot_dof(traj.cast::<PkmRobot>(), &mut dof) };
    assert_eq!(st, PkmStatus::InvalidHandle);
    assert_eq!(
        last_error(),
        "`robot`: expected a live PkmRobot handle, got a PkmTrajectory handle"
    );
    // freeing a handle through the wrong function frees nothing: the robot still works
    unsafe { pkm_trajectory_free(veloce.cast::<PkmTrajectory>()) };
    assert_eq!(unsafe { pkm_robot_dof(veloce, &mut dof) }, PkmStatus::Ok);
    assert_eq!(dof, 4);

    for c in ctrls {
        unsafe { pkm_controller_free(c) };
    }
    unsafe {
        pkm_trajectory_free(traj);
        pkm_robot_free(delta);
        pkm_robot_free(veloce);
    }
}
