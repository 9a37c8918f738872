//! Performance criteria of the paper (eq 23-26) and a few more, accumulated as a run streams.
//!
//! Over the `n` recorded samples in the metric window:
//!
//! ```text
//! RMSE_c = √( (1/n) Σ (e_x² + e_y² + e_z²) )        (eq 23, reported in mm)
//! RMSE_r = √( (1/n) Σ e_α² )                          (eq 24, deg)
//! RMSE_q = √( (1/n) Σ Σ_j e_qj² )                     (eq 25, deg; the paper's "RMSE_i")
//! E_τ    = Σ_j Σ_samples |τ_j|                        (eq 26, N·m)
//! ```
//!
//! Cartesian errors are computed from the forward model of the *measured* joints (what a real
//! robot sees) and, separately, from the true state. Also: maximum errors, the torque total
//! variation `Σ_k Σ_j |τ_j,k − τ_j,k−1|` over every control step in the window (chattering),
//! and the time after which each estimate stays within 5 % of its final value.

use pkm_model::{Theta, Vector};
use serde::{Deserialize, Serialize};

/// Streaming accumulator for one run.
#[derive(Clone, Debug)]
pub struct MetricsAccumulator<const N: usize> {
    window: (f64, f64),
    n: u64,
    sum_c: f64,
    sum_r: f64,
    sum_q: f64,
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
    /// Recorded samples in the window.
    pub samples: u64,
    /// RMSE_c (mm), from the forward model of the measured joints.
    pub rmse_c_mm: f64,
    /// RMSE_r (deg), measured.
    pub rmse_r_deg: f64,
    /// RMSE_q (deg).
    pub rmse_q_deg: f64,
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
    /// Time (s) after which each adapted estimate stays within 5 % of its final value.
    pub theta_settle_s: Option<Vec<Option<f64>>>,
    /// Final estimates Θ̂ (adaptive laws).
    pub theta_final: Option<Vec<f64>>,
}

impl<const N: usize> MetricsAccumulator<N> {
    /// Accumulates over `[start, end]` (s).
    pub fn new(window: (f64, f64)) -> Self {
        Self {
            window,
            n: 0,
            sum_c: 0.0,
            sum_r: 0.0,
            sum_q: 0.0,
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
        self.e_tau += tau.abs().sum();
        self.max_c = self.max_c.max(c2.sqrt());
        self.max_q = self.max_q.max(eq.amax());
        self.max_tau = self.max_tau.max(tau.amax());
    }

    /// The metrics; `theta_history` is `(t, Θ̂)` at the record rate for adaptive laws.
    pub fn finish(&self, theta_history: Option<(&[f64], &[Theta], [bool; 4])>) -> Metrics {
        let n = self.n.max(1) as f64;
        let (settle, fin) = match theta_history {
            Some((ts, th, adapted)) if !th.is_empty() => {
                let last = th[th.len() - 1];
                let settle = (0..4)
                    .map(|j| {
                        if !adapted[j] {
                            return None;
                        }
                        let tol = 0.05 * last[j].abs();
                        // last time it was outside the band
                        let mut t_out = None;
                        for (k, v) in th.iter().enumerate().rev() {
                            if (v[j] - last[j]).abs() > tol {
                                t_out = Some(k);
                                break;
                            }
                        }
                        Some(match t_out {
                            None => ts[0],
                            Some(k) if k + 1 < ts.len() => ts[k + 1],
                            Some(_) => ts[ts.len() - 1],
                        })
                    })
                    .collect();
                (Some(settle), Some(last.iter().copied().collect()))
            }
            _ => (None, None),
        };
        Metrics {
            samples: self.n,
            rmse_c_mm: (self.sum_c / n).sqrt() * 1e3,
            rmse_r_deg: (self.sum_r / n).sqrt().to_degrees(),
            rmse_q_deg: (self.sum_q / n).sqrt().to_degrees(),
            e_tau: self.e_tau,
            rmse_c_true_mm: (self.sum_c_true / n).sqrt() * 1e3,
            rmse_r_true_deg: (self.sum_r_true / n).sqrt().to_degrees(),
            max_c_mm: self.max_c * 1e3,
            max_r_deg: self.max_r.to_degrees(),
            max_q_deg: self.max_q.to_degrees(),
            max_tau: self.max_tau,
            torque_tv: self.tv,
            theta_settle_s: settle,
            theta_final: fin,
        }
    }
}

/// Improvement of `new` over `base` in % (`100 (base − new) / base`), as in Tables III/IV.
pub fn improvement(base: f64, new: f64) -> f64 {
    if base == 0.0 {
        0.0
    } else {
        100.0 * (base - new) / base
    }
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
        let r = m.finish(None);
        assert_eq!(r.samples, 2);
        // RMSE_c = sqrt((25e-6 + 0)/2) = 3.5355e-3 m
        assert!((r.rmse_c_mm - (12.5e-6f64).sqrt() * 1e3).abs() < 1e-12);
        assert!((r.rmse_r_deg - (0.0001f64 / 2.0).sqrt().to_degrees()).abs() < 1e-12);
        assert!((r.rmse_q_deg - (0.0001f64 / 2.0).sqrt().to_degrees()).abs() < 1e-12);
        assert!((r.e_tau - 4.5).abs() < 1e-12);
        assert!((r.max_c_mm - 5.0).abs() < 1e-9);
        assert!((r.torque_tv - 3.0).abs() < 1e-12);
        assert!((improvement(0.2096, 0.0652) - 68.89).abs() < 0.01);
    }

    #[test]
    fn settle_time_of_estimates() {
        let m = MetricsAccumulator::<4>::new((0.0, 10.0));
        let ts: Vec<f64> = (0..10).map(|k| k as f64).collect();
        let th: Vec<Theta> = (0..10)
            .map(|k| Theta::new(if k < 4 { k as f64 * 0.25 } else { 1.0 }, 0.0, 0.0, 0.0))
            .collect();
        let r = m.finish(Some((&ts, &th, [true, false, false, false])));
        let s = r.theta_settle_s.unwrap();
        // values 0, .25, .5, .75, 1...: last outside 5 % at k = 3, so settled at t = 4
        assert_eq!(s[0], Some(4.0));
        assert_eq!(s[1], None);
    }
}
