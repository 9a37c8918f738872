//! Performance criteria of the paper (eq 23-26) and a few more, accumulated as a run streams.
//!
//! Over the `n` recorded samples in the metric window:
//!
//! ```text
//! RMSE_c = √( (1/n) Σ (e_x² + e_y² + e_z²) )        (eq 23, reported in mm)
//! RMSE_r = √( (1/n) Σ e_α² )                          (eq 24, deg)
//! RMSE_q = √( (1/n) Σ Σ_j e_qj² )                     (eq 25, deg; the paper's "RMSE_i")
//! RMSE_qj = √( (1/n) Σ e_qj² )                        (each joint, deg)
//! E_τ    = Σ_j Σ_samples |τ_j|                        (eq 26, N·m)
//! ```
//!
//! Eq 25 sums the squared errors of the N joints; the paper does not say whether its table
//! reports that or the per-joint figure `RMSE_q / √N` (the quadratic mean of the joints'
//! RMSEs): both are reported ([`Metrics::rmse_q_per_joint_deg`], [`Metrics::rmse_q_joint_deg`]).
//!
//! Cartesian errors are computed from the forward model of the *measured* joints (what a real
//! robot sees) and, separately, from the true state. Also: maximum errors, the torque total
//! variation `Σ_k Σ_j |τ_j,k − τ_j,k−1|` over every control step in the window (chattering).
//!
//! A window is honest about what it covers: [`MetricsAccumulator::finish`] returns `None` when
//! no sample fell inside it (the report prints "n/a", `summary.json` has `null`), and
//! [`Metrics::span`] is the part of the requested [`Metrics::window`] that the run actually
//! covered (a run stopped at 0.04 s covers [0, 0.04] s of a [0, 0.5] s window).
//!
//! [`EstimateSummary`] describes how adaptive estimates converged: the final value (mean over
//! the last trajectory period), the settle time (from when the running mean over one period
//! stays within 5 % of the final value, provided it has stopped moving by the end of the run)
//! and the ripple band around it.

use pkm_model::{Theta, Vector, PARAM_NAMES};
use serde::{Deserialize, Serialize};

/// Streaming accumulator for one run.
#[derive(Clone, Debug)]
pub struct MetricsAccumulator<const N: usize> {
    window: (f64, f64),
    n: u64,
    first_t: f64,
    sum_c: f64,
    sum_r: f64,
    sum_q: f64,
    sum_q_joint: Vector<N>,
    sum_c_true: f64,
    sum_r_true: f64,
    e_tau: f64,
    max_c: f64,
    max_r: f64,
    max_q: f64,
    tv: f64,
    prev_tau: Option<Vector<N>>,
    max_tau: f64,
}

/// The metrics of one run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The requested window `[start, end]` (s).
    pub window: [f64; 2],
    /// The part of the window the run covered, `[start, min(end, t_end)]` (s): equal to
    /// `window` for a run that went through it, shorter for a run that ended inside it.
    pub span: [f64; 2],
    /// Recorded samples in the window.
    pub samples: u64,
    /// RMSE_c (mm), from the forward model of the measured joints.
    pub rmse_c_mm: f64,
    /// RMSE_r (deg), measured.
    pub rmse_r_deg: f64,
    /// RMSE_q (deg), eq 25 as printed: the joints' squared errors summed.
    pub rmse_q_deg: f64,
    /// RMSE_q per joint (deg): eq 25 divided by √N, the quadratic mean of the joints' RMSEs.
    #[serde(default)]
    pub rmse_q_per_joint_deg: f64,
    /// Each joint's RMSE (deg), joint 1 first.
    #[serde(default)]
    pub rmse_q_joint_deg: Vec<f64>,
    /// E_τ (N·m), over the recorded samples.
    pub e_tau: f64,
    /// RMSE_c (mm) from the true state.
    pub rmse_c_true_mm: f64,
    /// RMSE_r (deg) from the true state.
    pub rmse_r_true_deg: f64,
    /// Max Cartesian position error (mm), measured.
    pub max_c_mm: f64,
    /// Max rotation error (deg), measured.
    pub max_r_deg: f64,
    /// Max joint error (deg).
    pub max_q_deg: f64,
    /// Max |torque| (N·m).
    pub max_tau: f64,
    /// Torque total variation (N·m) over all control steps in the window.
    pub torque_tv: f64,
}

impl Metrics {
    /// Whether the run covered the whole requested window (to within `tol` seconds).
    pub fn covers_window(&self, tol: f64) -> bool {
        self.span[1] >= self.window[1] - tol && self.span[0] <= self.window[0] + tol
    }
}

impl<const N: usize> MetricsAccumulator<N> {
    /// Accumulates over `[start, end]` (s).
    pub fn new(window: (f64, f64)) -> Self {
        Self {
            window,
            n: 0,
            first_t: f64::NAN,
            sum_c: 0.0,
            sum_r: 0.0,
            sum_q: 0.0,
            sum_q_joint: Vector::<N>::zeros(),
            sum_c_true: 0.0,
            sum_r_true: 0.0,
            e_tau: 0.0,
            max_c: 0.0,
            max_r: 0.0,
            max_q: 0.0,
            tv: 0.0,
            prev_tau: None,
            max_tau: 0.0,
        }
    }

    fn inside(&self, t: f64) -> bool {
        t >= self.window.0 - 1e-12 && t <= self.window.1 + 1e-12
    }

    /// Every control step: the applied command, for the total variation.
    #[inline(always)]
    pub fn control_step(&mut self, t: f64, tau: &Vector<N>) {
        if !self.inside(t) {
            return;
        }
        if let Some(p) = &self.prev_tau {
            self.tv += (tau - p).abs().sum();
        }
        self.prev_tau = Some(*tau);
    }

    /// A recorded sample: pose errors (measured and true, `X − X_d`), joint errors, torque.
    pub fn record(&mut self, t: f64, ex_meas: &Vector<N>, ex_true: &Vector<N>, eq: &Vector<N>, tau: &Vector<N>) {
        if !self.inside(t) {
            return;
        }
        if self.n == 0 {
            self.first_t = t;
        }
        self.n += 1;
        let c2 = ex_meas[0] * ex_meas[0] + ex_meas[1] * ex_meas[1] + ex_meas[2] * ex_meas[2];
        let c2t = ex_true[0] * ex_true[0] + ex_true[1] * ex_true[1] + ex_true[2] * ex_true[2];
        self.sum_c += c2;
        self.sum_c_true += c2t;
        if N == 4 {
            self.sum_r += ex_meas[3] * ex_meas[3];
            self.sum_r_true += ex_true[3] * ex_true[3];
            self.max_r = self.max_r.max(ex_meas[3].abs());
        }
        self.sum_q += eq.norm_squared();
        self.sum_q_joint += eq.component_mul(eq);
        self.e_tau += tau.abs().sum();
        self.max_c = self.max_c.max(c2.sqrt());
        self.max_q = self.max_q.max(eq.amax());
        self.max_tau = self.max_tau.max(tau.amax());
    }

    /// The metrics of a run that reached `t_end` (s), or `None` if no sample fell inside the
    /// window (nothing was measured: never report zeros for it).
    pub fn finish(&self, t_end: f64) -> Option<Metrics> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        let (a, b) = self.window;
        Some(Metrics {
            window: [a, b],
            span: [a.max(0.0), b.min(t_end)],
            samples: self.n,
            rmse_c_mm: (self.sum_c / n).sqrt() * 1e3,
            rmse_r_deg: (self.sum_r / n).sqrt().to_degrees(),
            rmse_q_deg: (self.sum_q / n).sqrt().to_degrees(),
            rmse_q_per_joint_deg: (self.sum_q / (n * N as f64)).sqrt().to_degrees(),
            rmse_q_joint_deg: self.sum_q_joint.iter().map(|s| (s / n).sqrt().to_degrees()).collect(),
            e_tau: self.e_tau,
            rmse_c_true_mm: (self.sum_c_true / n).sqrt() * 1e3,
            rmse_r_true_deg: (self.sum_r_true / n).sqrt().to_degrees(),
            max_c_mm: self.max_c * 1e3,
            max_r_deg: self.max_r.to_degrees(),
            max_q_deg: self.max_q.to_degrees(),
            max_tau: self.max_tau,
            torque_tv: self.tv,
        })
    }

    /// Time of the first recorded sample in the window (NaN if none).
    pub fn first_sample_time(&self) -> f64 {
        self.first_t
    }
}

/// How the adaptive estimates of one run converged.
///
/// With `T` the averaging period (one trajectory period; 1 s for a trajectory that has none)
/// and `m_j(t)` the running mean of `Θ̂_j` over `[t − T, t]`:
///
/// * `final_value[j]` = `m_j(t_end)`, the mean over the last period (the value a ripple
///   oscillates about);
/// * `settle_s[j]` = the earliest `t_s` from which `|m_j(t') − final| ≤ 5 % |final|` (the
///   band) for every later `t'`, provided the estimate has stopped moving: the band held for
///   more than one period before the end, and over the second half of `[t_s, t_end]` the running
///   mean moved by at most a third of the band ([`SETTLE_DRIFT`]). Otherwise `None` ("not
///   settled"), and also when the run is shorter than two periods. A value that approaches its
///   limit (exponentially, say) moves at most a quarter of the band over that second half,
///   whatever the run's length, and keeps its settle time in a longer run; one still ramping
///   at the end moves half the band there (it entered the band at its edge) and is not settled,
///   whatever the run's length;
/// * `ripple_pct[j]` = the largest `|Θ̂_j − final| / |final|` (in %) after the settle time:
///   the band the estimate stays in once settled.
///
/// Only adapted parameters have entries (`None` for the fixed ones).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EstimateSummary {
    /// Parameter names in Θ order.
    pub names: Vec<String>,
    /// Which parameters are adapted.
    pub adapted: Vec<bool>,
    /// The last estimate Θ̂(t_end).
    pub last: Vec<f64>,
    /// Mean of each estimate over the last averaging period.
    pub final_value: Vec<f64>,
    /// Settle time (s) of each adapted parameter, `None` if it did not settle.
    pub settle_s: Vec<Option<f64>>,
    /// Ripple band (±%) after settling.
    pub ripple_pct: Vec<Option<f64>>,
    /// The averaging period `T` (s).
    pub period_s: f64,
    /// The tolerance on the running mean (fraction of the final value): 0.05.
    pub tolerance: f64,
}

/// The settle tolerance of [`EstimateSummary`]: 5 % of the final value.
pub const SETTLE_TOLERANCE: f64 = 0.05;

/// The largest move of the running mean over the second half of the settled stretch, as a
/// fraction of the settle band, for an estimate to count as settled ([`EstimateSummary`]).
pub const SETTLE_DRIFT: f64 = 1.0 / 3.0;

impl EstimateSummary {
    /// Summarizes an estimate history `(t_k, Θ̂_k)` sampled at a fixed rate; `period` is the
    /// averaging period `T` (s). `None` for an empty history.
    pub fn from_history(ts: &[f64], th: &[Theta], adapted: [bool; 4], period: f64) -> Option<Self> {
        if th.is_empty() || ts.len() != th.len() {
            return None;
        }
        let n = th.len();
        let dt = if n > 1 {
            (ts[n - 1] - ts[0]) / (n - 1) as f64
        } else {
            0.0
        };
        // samples per averaging window (at least one)
        let w = if dt > 0.0 {
            ((period / dt).round() as usize).max(1)
        } else {
            1
        };
        let last = th[n - 1];
        let mut final_value = vec![0.0; 4];
        let mut settle_s = vec![None; 4];
        let mut ripple_pct = vec![None; 4];
        for j in 0..4 {
            // prefix sums for the running means
            let mut prefix = Vec::with_capacity(n + 1);
            prefix.push(0.0);
            let mut acc = 0.0;
            for v in th {
                acc += v[j];
                prefix.push(acc);
            }
            let mean_at = |k: usize| {
                // mean over samples (k + 1 − w, k], clipped at the start
                let lo = (k + 1).saturating_sub(w);
                (prefix[k + 1] - prefix[lo]) / (k + 1 - lo) as f64
            };
            let fin = mean_at(n - 1);
            final_value[j] = fin;
            if !adapted[j] || n < 2 * w {
                continue;
            }
            let tol = SETTLE_TOLERANCE * fin.abs();
            // the last full-window running mean outside the band
            let mut first_ok = w - 1;
            for k in (w - 1..n).rev() {
                let dev = (mean_at(k) - fin).abs();
                if dev > tol || dev.is_nan() {
                    first_ok = k + 1;
                    break;
                }
            }
            // settled only if the band held for at least one period before the last one, and
            // the running mean has stopped moving: over the second half of the settled
            // stretch it moved by at most SETTLE_DRIFT of the band (a ramp moves half of it)
            let mid = ((first_ok + n - 1) / 2).max(w - 1);
            let drift = (fin - mean_at(mid)).abs();
            if first_ok + w < n && drift <= SETTLE_DRIFT * tol {
                let t_settle = ts[first_ok];
                settle_s[j] = Some(t_settle);
                let band = th[first_ok..].iter().map(|v| (v[j] - fin).abs()).fold(0.0, f64::max);
                ripple_pct[j] = Some(if fin != 0.0 {
                    100.0 * band / fin.abs()
                } else {
                    f64::INFINITY
                });
            }
        }
        Some(Self {
            names: PARAM_NAMES.iter().map(|s| s.to_string()).collect(),
            adapted: adapted.to_vec(),
            last: last.iter().copied().collect(),
            final_value,
            settle_s,
            ripple_pct,
            period_s: period,
            tolerance: SETTLE_TOLERANCE,
        })
    }
}

/// Improvement of `new` over `base` in % (`100 (base − new) / base`), as in Tables III/IV;
/// `None` when it is undefined (a zero or non-finite base).
pub fn improvement(base: f64, new: f64) -> Option<f64> {
    let v = 100.0 * (base - new) / base;
    (base != 0.0 && v.is_finite()).then_some(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

    #[test]
    fn hand_computed_small_log() {
        let mut m = MetricsAccumulator::<4>::new((0.0, 10.0));
        // two samples: e = (3e-3, 4e-3, 0, 0.01) then (0, 0, 0, 0); eq = (0.01, 0, 0, 0) then 0
        m.record(
            0.0,
            &Vector4::new(3e-3, 4e-3, 0.0, 0.01),
            &Vector4::zeros(),
            &Vector4::new(0.01, 0.0, 0.0, 0.0),
            &Vector4::new(1.0, -2.0, 0.5, 0.0),
        );
        m.record(
            1.0,
            &Vector4::zeros(),
            &Vector4::zeros(),
            &Vector4::zeros(),
            &Vector4::new(-1.0, 0.0, 0.0, 0.0),
        );
        m.record(
            11.0,
            &Vector4::repeat(1.0),
            &Vector4::zeros(),
            &Vector4::repeat(1.0),
            &Vector4::repeat(100.0),
        ); // outside
        m.control_step(0.0, &Vector4::new(1.0, 0.0, 0.0, 0.0));
        m.control_step(0.5, &Vector4::new(-1.0, 1.0, 0.0, 0.0));
        let r = m.finish(10.0).unwrap();
        assert_eq!(r.samples, 2);
        assert_eq!(r.window, [0.0, 10.0]);
        assert_eq!(r.span, [0.0, 10.0]);
        // RMSE_c = sqrt((25e-6 + 0)/2) = 3.5355e-3 m
        assert!((r.rmse_c_mm - (12.5e-6f64).sqrt() * 1e3).abs() < 1e-12);
        assert!((r.rmse_r_deg - (0.0001f64 / 2.0).sqrt().to_degrees()).abs() < 1e-12);
        assert!((r.rmse_q_deg - (0.0001f64 / 2.0).sqrt().to_degrees()).abs() < 1e-12);
        // per joint: eq 25 over √4; joint 1 carries the whole error
        assert!((r.rmse_q_per_joint_deg - r.rmse_q_deg / 2.0).abs() < 1e-12);
        assert_eq!(r.rmse_q_joint_deg.len(), 4);
        assert!((r.rmse_q_joint_deg[0] - r.rmse_q_deg).abs() < 1e-12);
        assert_eq!(&r.rmse_q_joint_deg[1..], &[0.0, 0.0, 0.0]);
        assert!((r.e_tau - 4.5).abs() < 1e-12);
        assert!((r.max_c_mm - 5.0).abs() < 1e-9);
        assert!((r.torque_tv - 3.0).abs() < 1e-12);
        assert!((improvement(0.2096, 0.0652).unwrap() - 68.89).abs() < 0.01);
        assert_eq!(improvement(0.0, 1.0), None);
        assert_eq!(improvement(f64::NAN, 1.0), None);
    }

    #[test]
    fn a_window_with_no_samples_has_no_metrics_and_a_partly_covered_one_says_its_span() {
        let mut m = MetricsAccumulator::<4>::new((80.0, 100.0));
        let z = Vector4::zeros();
        // a 5 s run records nothing in [80, 100]
        for k in 0..5 {
            m.record(k as f64, &z, &z, &z, &z);
        }
        assert_eq!(m.finish(5.0), None);
        // an 82 s run covers [80, 82] only
        for k in 80..82 {
            m.record(k as f64, &z, &z, &z, &Vector4::repeat(1.0));
        }
        let r = m.finish(82.0).unwrap();
        assert_eq!(r.samples, 2);
        assert_eq!(r.span, [80.0, 82.0]);
        assert!(!r.covers_window(1e-3));
        assert!(m.finish(100.0).unwrap().covers_window(1e-3));
    }

    fn history(f: impl Fn(f64) -> f64, t_end: f64, dt: f64) -> (Vec<f64>, Vec<Theta>) {
        let n = (t_end / dt).round() as usize + 1;
        let ts: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
        let th = ts.iter().map(|&t| Theta::new(f(t), 0.0, 0.0, 0.0)).collect();
        (ts, th)
    }

    #[test]
    fn settle_time_of_a_rippling_estimate_is_when_its_mean_settles() {
        // converges as 1 − e^{−t/2} (within 5 % from t = 2 ln 20 ≈ 6 s) with a ±6 % ripple at
        // the trajectory frequency (1 Hz): the strict "stays within 5 %" time would be ~100 s
        let (ts, th) = history(
            |t| 1.0 - (-t / 2.0).exp() + 0.06 * (2.0 * std::f64::consts::PI * t).sin(),
            100.0,
            1e-2,
        );
        let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
        let settle = e.settle_s[0].unwrap();
        // the running mean over [t − 1, t] of 1 − e^{−τ/2} is within 5 % from t ≈ 6.5 s
        assert!(settle > 5.5 && settle < 7.5, "settle {settle}");
        let ripple = e.ripple_pct[0].unwrap();
        assert!(ripple > 6.0 && ripple < 10.0, "ripple {ripple}");
        assert!((e.final_value[0] - 1.0).abs() < 1e-3);
        assert_eq!(e.settle_s[1], None);
    }

    #[test]
    fn the_settle_time_of_a_settled_estimate_does_not_depend_on_the_run_length() {
        // exponential convergence with a ripple: once settled, a longer run gives the same
        // settle time (the final value, hence the band, barely moves)
        let f = |t: f64| 1.0 - (-t / 2.0).exp() + 0.06 * (2.0 * std::f64::consts::PI * t).sin();
        let mut times = Vec::new();
        for t_end in [20.0, 30.0, 60.0, 100.0, 200.0] {
            let (ts, th) = history(f, t_end, 1e-2);
            let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
            times.push(e.settle_s[0].expect("settled"));
        }
        for t in &times {
            assert!((t - times[0]).abs() <= 0.02, "{times:?}");
        }
        // the same estimate cut while still converging steeply is not settled: 7.5 s is just
        // inside the band, still moving
        let (ts, th) = history(f, 7.5, 1e-2);
        let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
        assert_eq!(e.settle_s[0], None);
        // approaching from above, a negative value: the same rule
        let g = |t: f64| -2.0 - 3.0 * (-t / 3.0).exp();
        let mut times = Vec::new();
        for t_end in [40.0, 80.0, 160.0] {
            let (ts, th) = history(g, t_end, 1e-2);
            let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
            times.push(e.settle_s[0].expect("settled"));
        }
        assert!((times[0] - times[2]).abs() <= 0.02, "{times:?}");
    }

    #[test]
    fn an_estimate_still_moving_at_the_end_has_not_settled() {
        // still accelerating: within 5 % of its final mean only over the last period
        let (ts, th) = history(|t| t * t, 10.0, 1e-2);
        let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
        assert_eq!(e.settle_s[0], None);
        assert_eq!(e.ripple_pct[0], None);
        // a slow drift, however long the run: within 5 % of its last value over the last few
        // percent of the run, but still moving
        for t_end in [10.0, 30.0, 50.0, 200.0] {
            let (ts, th) = history(|t| 0.1 * t, t_end, 1e-2);
            let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
            assert_eq!(e.settle_s[0], None, "ramp over {t_end} s");
        }
        // a slow approach still rising at the end of the run (the ramp, bent): not settled
        // until it flattens
        let (ts, th) = history(|t| 0.9 - 0.4 * (-t / 40.0).exp(), 30.0, 1e-2);
        let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
        assert_eq!(e.settle_s[0], None);
        // a run shorter than two periods cannot say either
        let (ts, th) = history(|_| 1.0, 1.5, 1e-2);
        let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
        assert_eq!(e.settle_s[0], None);
        // a constant one settles at the first full period
        let (ts, th) = history(|_| 1.0, 10.0, 1e-2);
        let e = EstimateSummary::from_history(&ts, &th, [true, false, false, false], 1.0).unwrap();
        assert!((e.settle_s[0].unwrap() - 0.99).abs() < 1e-9);
        assert_eq!(e.ripple_pct[0], Some(0.0));
    }
}
