//! The sliding surfaces of the TSM laws, as properties of the closed loop.
//!
//! With the controllers' own nominal model as the plant (an exact model, so the model-based
//! laws turn the error dynamics into a double integrator `ë = v − q̈_d`), Veloce is driven by
//! the library's laws at 10 kHz (RK4, zero-order hold) from a reference at rest at the check
//! pose:
//!
//! * non-singular TSM started **on** its surface reaches `e ≈ 0` within the eq 18 bound;
//! * its reaching phase is finite-time when `ρ < 2 − γ`. With Table II's exponents
//!   (`ρ = 0.75 = 2 − γ`) it is only exponential near the surface: in the quasi-steady
//!   reaching regime `|ė|^{2−γ} ∝ |s|^ρ`, so `ṡ ∝ −|ė|^{γ−1} |s|^ρ ∝ −|s|^{ρ/(2−γ)}`, finite-time
//!   iff `ρ/(2−γ) < 1`. Both behaviours are checked;
//! * standard TSM reaches its surface at the rate `ρ_s + η`, within `|s(0)| / η`, then chatters
//!   on it while `e → 0`.

mod common;

use common::*;
use pkm_control::{build, Controller, ControllerConfig, NonsingularTsm, Reference, StandardTsmGains, TsmGains};
use pkm_model::Vector;

/// A logged run: time, error and sliding variable per sample.
struct Log {
    t: Vec<f64>,
    e: Vec<Vector<4>>,
    s: Vec<Vector<4>>,
}

impl Log {
    /// First time after which `|f(sample)| < th` for the rest of the run.
    fn settles(&self, th: f64, f: impl Fn(usize) -> f64) -> Option<f64> {
        let n = self.t.len();
        let last_above = (0..n).rev().find(|&k| f(k) >= th);
        match last_above {
            None => Some(self.t[0]),
            Some(k) if k + 1 < n => Some(self.t[k + 1]),
            Some(_) => None,
        }
    }

    fn e_settles(&self, j: usize, th: f64) -> Option<f64> {
        self.settles(th, |k| self.e[k][j].abs())
    }

    fn s_settles(&self, j: usize, th: f64) -> Option<f64> {
        self.settles(th, |k| self.s[k][j].abs())
    }

    fn s_norm_settles(&self, th: f64) -> Option<f64> {
        self.settles(th, |k| self.s[k].amax())
    }
}

fn at_rest() -> (pkm_model::Robot<4>, Reference<4>) {
    let robot = veloce();
    let x = x_check();
    let q = robot.ik(&x).unwrap();
    (robot, Reference::at_rest(q, x))
}

/// Runs `ctrl` on the exact nominal plant from `(q_d + e0, ė0)`.
fn run_exact(ctrl: &mut dyn Controller<4>, r: &Reference<4>, e0: Vector<4>, ed0: Vector<4>, seconds: f64) -> Log {
    let robot = veloce();
    let mut plant = NominalPlant::new(&robot);
    plant.x = r.x;
    let mut log = Log {
        t: vec![],
        e: vec![],
        s: vec![],
    };
    let steps = (seconds / TS).round() as usize;
    run(
        ctrl,
        &mut plant,
        r.q + e0,
        r.qd + ed0,
        TS,
        steps,
        |_| *r,
        |smp, c| {
            log.t.push(smp.t);
            log.e.push(smp.e);
            log.s.push(c.sliding_variable().expect("TSM laws expose s"));
        },
    )
    .unwrap();
    log
}

#[test]
fn eq18_bound_matches_its_formula() {
    let robot = veloce();
    let law = NonsingularTsm::new(&robot, &TsmGains::default()).unwrap();
    // t_r = γ β^{1/γ} |e0|^{(γ−1)/γ} / (γ − 1) with β = 0.004, γ = 1.25: 5 · 0.004^0.8 · |e0|^0.2.
    for e0 in [1e-3, -2e-2, 0.3] {
        let want = 5.0 * 0.004f64.powf(0.8) * f64::abs(e0).powf(0.2);
        assert!((law.convergence_time_bound(0, e0) - want).abs() < 1e-15, "{e0}");
    }
    assert_eq!(law.convergence_time_bound(2, 0.0), 0.0);
}

#[test]
fn nonsingular_tsm_on_its_surface_reaches_zero_error_within_the_eq18_bound() {
    let (robot, r) = at_rest();
    let g = TsmGains::default();
    let (beta, gamma) = (0.004, g.gamma);
    let law = NonsingularTsm::new(&robot, &g).unwrap();
    let e0 = Vector::<4>::new(1e-2, -2e-2, 5e-3, -1.5e-2);
    // On the surface s = e + β sig(ė)^γ = 0: ė(0) = −sig(e0/β)^{1/γ}.
    let ed0 = e0.map(|e| -sig(e / beta, 1.0 / gamma));
    let mut ctrl = build(&ControllerConfig::Tsm(g), &robot, TS).unwrap();
    let log = run_exact(&mut *ctrl, &r, e0, ed0, 0.3);
    assert!(log.s[0].amax() < 1e-15, "starts on the surface: s(0) = {}", log.s[0]);
    for j in 0..4 {
        let t_r = law.convergence_time_bound(j, e0[j]);
        // Within the bound the error has dropped by two orders of magnitude and stays there
        // (the rest is the 10 kHz sampling: near e = 0 the zero-order hold lets the state
        // drift off the surface by a relative O(1) amount).
        let t100 = log.e_settles(j, 1e-2 * e0[j].abs()).expect("error settles");
        assert!(
            t100 <= t_r,
            "joint {j}: |e| ≤ |e0|/100 from t = {t100} s, eq 18 bound {t_r} s"
        );
        // The bound is tight on the surface: there |e|^{(γ−1)/γ} falls linearly to 0 at t_r,
        // so at t_r/2 it is half its initial value.
        let k = (0.5 * t_r / TS).round() as usize;
        let p = (gamma - 1.0) / gamma;
        let ratio = log.e[k][j].abs().powf(p) / e0[j].abs().powf(p);
        assert!((ratio - 0.5).abs() < 0.03, "joint {j}: |e|^p ratio {ratio} at t_r/2");
        // The state stays near the surface all along.
        let smax = log.s.iter().map(|s| s[j].abs()).fold(0.0, f64::max);
        assert!(smax < 1e-2 * e0[j].abs(), "joint {j}: max |s| = {smax}");
    }
}

/// Time for ‖s‖∞ to settle below `hi`, then below `lo`: `(t_hi, t_lo)`.
fn decade_times(log: &Log, ths: &[f64]) -> Vec<f64> {
    ths.iter()
        .map(|&th| log.s_norm_settles(th).unwrap_or(f64::INFINITY))
        .collect()
}

#[test]
fn nonsingular_tsm_reaches_its_surface_in_finite_time_when_rho_is_below_two_minus_gamma() {
    let (robot, r) = at_rest();
    // γ = 1.25 (Table II), ρ = 0.5 < 2 − γ = 0.75.
    let g = TsmGains {
        rho: 0.5,
        ..TsmGains::default()
    };
    let mut ctrl = build(&ControllerConfig::Tsm(g), &robot, TS).unwrap();
    let e0 = Vector::<4>::new(1e-3, -2e-3, 5e-4, -1.5e-3);
    let log = run_exact(&mut *ctrl, &r, e0, Vector::<4>::zeros(), 0.2);
    let t = decade_times(&log, &[1e-4, 1e-5, 1e-8, 1e-9]);
    // Reached, to 1e-9, in finite time and for good.
    assert!(t[3] < 0.12, "‖s‖∞ < 1e-9 from t = {} s", t[3]);
    // Each decade is faster than the last: the signature of finite-time convergence (an
    // exponential law spends the same time on every decade).
    let early = t[1] - t[0];
    let late = t[3] - t[2];
    assert!(
        late < 0.5 * early,
        "decade 1e-4→1e-5 took {early} s, 1e-8→1e-9 took {late} s"
    );
    // And the error with it.
    for j in 0..4 {
        assert!(log.e_settles(j, 1e-9).is_some_and(|t| t < 0.12), "joint {j}");
    }
}

#[test]
fn with_table_ii_exponents_the_reaching_tail_is_not_finite_time() {
    // ρ = 0.75 = 2 − γ: near the surface ṡ ∝ −|s|^{ρ/(2−γ)} = −|s|: the decades take
    // (at least) as long as each other. This documents the law as the paper gives it.
    let (robot, r) = at_rest();
    let mut ctrl = build(&ControllerConfig::default_for("tsm").unwrap(), &robot, TS).unwrap();
    let e0 = Vector::<4>::new(1e-3, -2e-3, 5e-4, -1.5e-3);
    let log = run_exact(&mut *ctrl, &r, e0, Vector::<4>::zeros(), 1.0);
    let t = decade_times(&log, &[1e-4, 1e-5, 1e-6]);
    assert!(t[2] < 1.0, "still converges: ‖s‖∞ < 1e-6 from {} s", t[2]);
    let first = t[1] - t[0];
    let second = t[2] - t[1];
    assert!(
        second > 0.8 * first,
        "decade 1e-4→1e-5 took {first} s, 1e-5→1e-6 took {second} s"
    );
}

#[test]
fn standard_tsm_reaches_its_surface_within_s0_over_eta_then_chatters_while_e_goes_to_zero() {
    let (robot, r) = at_rest();
    let g = StandardTsmGains::default();
    let (beta, rr) = (10.0, g.r);
    let (rho_s, eta) = (20.0, 3.0);
    assert_eq!((g.rho_s.clone(), g.eta.clone()), (rho_s.into(), eta.into()));
    let mut ctrl = build(&ControllerConfig::StandardTsm(g), &robot, TS).unwrap();
    let e0 = Vector::<4>::new(1e-2, -2e-2, 5e-3, -1.5e-2);
    let seconds = 0.4;
    let log = run_exact(&mut *ctrl, &r, e0, Vector::<4>::zeros(), seconds);
    // The chattering band of a sampled sign(s) law: |ṡ| = ρ_s + η over one period, twice.
    let band = 2.0 * (rho_s + eta) * TS;
    for j in 0..4 {
        // s(0) = ė(0) + β sig(e0)^r with ė(0) = 0.
        let s0 = beta * sig(e0[j], rr);
        assert!((log.s[0][j] - s0).abs() < 1e-12);
        let t_reach = log.s_settles(j, band).expect("reaches the surface");
        // With the exact model ṡ = −(ρ_s + η) sign(s): t = |s0| / (ρ_s + η) ≤ |s0| / η.
        let exact = s0.abs() / (rho_s + eta);
        assert!(t_reach <= s0.abs() / eta, "joint {j}: {t_reach} s > |s0|/η");
        assert!(
            (t_reach - exact).abs() < 0.02 * exact + 2.0 * TS,
            "joint {j}: reached at {t_reach} s, |s0|/(ρ_s+η) = {exact} s"
        );
        // On the surface ė = −β sig(e)^r: e = 0 within |e|^{1−r} / (β (1 − r)) more.
        let t_slide = e0[j].abs().powf(1.0 - rr) / (beta * (1.0 - rr));
        let t_e = log.e_settles(j, 1e-5).expect("error converges");
        assert!(
            t_e <= t_reach + t_slide,
            "joint {j}: |e| < 1e-5 from {t_e} s, bound {}",
            t_reach + t_slide
        );
        // The discontinuous law chatters on its surface: s changes sign nearly every sample.
        let k0 = (t_reach / TS) as usize + 10;
        let flips = (k0..log.s.len() - 1)
            .filter(|&k| log.s[k][j] * log.s[k + 1][j] < 0.0)
            .count();
        let samples = log.s.len() - 1 - k0;
        assert!(
            flips * 4 > samples,
            "joint {j}: {flips} sign changes in {samples} samples"
        );
    }
}

#[test]
fn nonsingular_tsm_does_not_chatter() {
    // The continuous law, in the same situation as the standard one above, keeps the sign of s.
    let (robot, r) = at_rest();
    let mut ctrl = build(&ControllerConfig::default_for("tsm").unwrap(), &robot, TS).unwrap();
    let e0 = Vector::<4>::new(1e-2, -2e-2, 5e-3, -1.5e-2);
    let log = run_exact(&mut *ctrl, &r, e0, Vector::<4>::zeros(), 0.2);
    for j in 0..4 {
        let flips = (0..log.s.len() - 1)
            .filter(|&k| log.s[k][j] * log.s[k + 1][j] < 0.0)
            .count();
        assert!(flips <= 2, "joint {j}: {flips} sign changes");
    }
}
