//! From a joint log to the signals the regressor needs: `q, q̇, q̈` and the torque that acted.
//!
//! 1. **Zero-phase low-pass** of every position and torque channel with the same filter
//!    ([`Butterworth::filtfilt`], default order 4 per pass, cut-off 20 Hz). Filtering the
//!    torques with the filter of the positions keeps the two consistent ("parallel
//!    filtering"): the filter's own attenuation near the cut-off affects both sides of
//!    `Y Θ = τ` alike, and what the filter removes (encoder quantization, the controller's
//!    chattering, the fast tracking transients) leaves both.
//! 2. **Differentiation** of the filtered positions at the log rate by central differences
//!    ([`central_differences`]). The Coulomb friction regressor `tanh(q̇ / v_s)` is formed
//!    there too, at the log rate, and filtered like the torques: the plant's friction torque
//!    flips at each velocity reversal and the filter spreads that step over a cut-off period
//!    in the measured torque; the regressor must carry the same spread step, not the sharp
//!    step of the filtered velocity's sign.
//! 3. **Torque timing.** A command logged at `t_k` and applied after a computation delay of
//!    `d` control periods `T_c`, held over one period (zero-order hold), acts on average
//!    `δ = (d + ½) T_c` after its time stamp: the torque that acted at `t` is the filtered
//!    command at `t − δ` ([`delay`]). pkm's simulator applies the command of sample `k` from
//!    sample `k + 1` (`actuators.delay_samples = 1`) at 10 kHz, so `δ = 0.15 ms` there.
//! 4. **Trimming and decimation.** Samples closer than `trim` to either end of the log are
//!    dropped (default 3 cut-off periods, `3 / f_c`); of the rest, every `m`-th is kept,
//!    by default `m = ⌊f_s / (2.5 f_c)⌋` (50 Hz for a 1 kHz log and a 20 Hz cut-off): the
//!    filtered signals have almost nothing above `f_c`, so nothing aliases, and samples
//!    `1/(2.5 f_c)` apart have nearly uncorrelated residuals, which is what the least
//!    squares' standard errors assume.

use pkm_model::Vector;
use serde::{Deserialize, Serialize};

use crate::filter::{central_differences, delay, Butterworth, FilterError};
use crate::log::JointLog;
use crate::IdentError;

/// How a log becomes the regressor's signals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Preprocessing {
    /// Cut-off of the zero-phase low-pass (Hz); default 20. Must lie below 0.45 × the log
    /// rate; it should lie well above the motion's bandwidth (a few times the excitation's
    /// highest harmonic).
    pub cutoff_hz: f64,
    /// Butterworth order of one pass (1-12; the forward-backward filter has twice it);
    /// default 4.
    pub order: usize,
    /// Keep every `decimate`-th sample; default `⌊rate / (2.5 cut-off)⌋` (at least 1).
    pub decimate: Option<usize>,
    /// Mean delay between a logged torque and its effect, `(d + ½) T_c` (s); default 0.
    pub torque_delay_s: f64,
    /// Samples this close to either end of the log are dropped (s); default `3 / cutoff_hz`.
    pub trim_s: Option<f64>,
    /// Only the samples in `[start, end]` (s) are used (filtered with the whole log around
    /// them); default the whole log.
    pub window: Option<[f64; 2]>,
    /// Smoothing velocity `v_s` of the Coulomb regressor `tanh(q̇ / v_s)` (rad/s); default
    /// 1e-3, the simulated plant's.
    pub coulomb_smoothing: f64,
}

impl Default for Preprocessing {
    fn default() -> Self {
        Self {
            cutoff_hz: 20.0,
            order: 4,
            decimate: None,
            torque_delay_s: 0.0,
            trim_s: None,
            window: None,
            coulomb_smoothing: 1e-3,
        }
    }
}

fn setting(key: &'static str, value: impl std::fmt::Display, allowed: impl Into<String>) -> IdentError {
    IdentError::Setting {
        key,
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

impl Preprocessing {
    /// Checks the settings against a log rate (Hz).
    pub fn validate(&self, rate_hz: f64) -> Result<(), IdentError> {
        Butterworth::lowpass(self.order, self.cutoff_hz, rate_hz).map_err(|e| match e {
            FilterError::Order(o) => setting("order", o, "1 to 12"),
            FilterError::Cutoff { cutoff_hz, rate_hz } => setting(
                "cutoff_hz",
                cutoff_hz,
                format!("0 < cut-off < {} Hz (0.45 × the log rate {rate_hz} Hz)", 0.45 * rate_hz),
            ),
        })?;
        if self.decimate == Some(0) {
            return Err(setting("decimate", 0, "an integer ≥ 1"));
        }
        if !(self.torque_delay_s.is_finite() && self.torque_delay_s >= 0.0) {
            return Err(setting("torque_delay_s", self.torque_delay_s, "a finite value ≥ 0 (s)"));
        }
        if let Some(t) = self.trim_s {
            if !(t.is_finite() && t >= 0.0) {
                return Err(setting("trim_s", t, "a finite value ≥ 0 (s)"));
            }
        }
        // the torque of a kept sample is read `torque_delay_s` earlier: inside the log only if
        // the delay is at most the time dropped at the start
        if self.torque_delay_s > self.trim() {
            return Err(setting(
                "torque_delay_s",
                self.torque_delay_s,
                format!(
                    "0 to {} s, the time dropped at each end of the log (`trim_s`), so that every kept sample's torque was logged; a real actuator delay is a few control periods",
                    self.trim()
                ),
            ));
        }
        if !(self.coulomb_smoothing.is_finite() && self.coulomb_smoothing > 0.0) {
            return Err(setting(
                "coulomb_smoothing",
                self.coulomb_smoothing,
                "a finite value > 0 (rad/s)",
            ));
        }
        if let Some([a, b]) = self.window {
            if !(a.is_finite() && b.is_finite() && b > a) {
                return Err(setting(
                    "window",
                    format!("[{a}, {b}]"),
                    "[start, end] (s) with start < end",
                ));
            }
        }
        Ok(())
    }

    /// The decimation factor for a log at `rate_hz`.
    pub fn decimation(&self, rate_hz: f64) -> usize {
        self.decimate
            .unwrap_or_else(|| ((rate_hz / (2.5 * self.cutoff_hz)).floor() as usize).max(1))
    }

    /// The trimmed time at each end (s).
    pub fn trim(&self) -> f64 {
        self.trim_s.unwrap_or(3.0 / self.cutoff_hz)
    }
}

/// The signals of the regressor at the kept samples.
#[derive(Clone, Debug, PartialEq)]
pub struct Signals<const N: usize> {
    /// Where the log came from.
    pub origin: String,
    /// Times (s).
    pub t: Vec<f64>,
    /// Filtered joint positions (rad).
    pub q: Vec<Vector<N>>,
    /// Joint velocities (rad/s).
    pub qd: Vec<Vector<N>>,
    /// Joint accelerations (rad/s²).
    pub qdd: Vec<Vector<N>>,
    /// Filtered torques that acted at `t` (N·m).
    pub tau: Vec<Vector<N>>,
    /// The Coulomb friction regressor `tanh(q̇ / v_s)` per joint, filtered like the torques.
    pub coulomb: Vec<Vector<N>>,
    /// The log line of each kept sample.
    pub lines: Vec<usize>,
    /// The log's rate (Hz).
    pub log_rate_hz: f64,
    /// The decimation factor used.
    pub decimation: usize,
}

impl<const N: usize> Signals<N> {
    /// Number of kept samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}

/// Filters, differentiates, re-times, trims and decimates a log.
pub fn preprocess<const N: usize>(log: &JointLog<N>, p: &Preprocessing) -> Result<Signals<N>, IdentError> {
    let h = log.period();
    let rate = 1.0 / h;
    p.validate(rate)?;
    let filt = Butterworth::lowpass(p.order, p.cutoff_hz, rate).expect("validated");
    let n = log.len();
    let m = p.decimation(rate);
    let trim = (p.trim() * rate).ceil() as usize;
    let (w0, w1) = match p.window {
        Some([a, b]) => (a, b),
        None => (f64::NEG_INFINITY, f64::INFINITY),
    };
    let keep: Vec<usize> = (trim..n.saturating_sub(trim))
        .filter(|&k| log.t[k] >= w0 && log.t[k] <= w1)
        .step_by(m)
        .collect();
    if keep.len() < 8 {
        return Err(IdentError::TooShort {
            samples: keep.len(),
            needed: 8,
            what: format!(
                "samples left in {} after trimming {:.3} s at each end{} and keeping every {m}-th",
                log.origin,
                p.trim(),
                p.window
                    .map(|[a, b]| format!(", within [{a}, {b}] s"))
                    .unwrap_or_default()
            ),
        });
    }
    let mut out = Signals {
        origin: log.origin.clone(),
        t: keep.iter().map(|&k| log.t[k]).collect(),
        q: vec![Vector::<N>::zeros(); keep.len()],
        qd: vec![Vector::<N>::zeros(); keep.len()],
        qdd: vec![Vector::<N>::zeros(); keep.len()],
        tau: vec![Vector::<N>::zeros(); keep.len()],
        coulomb: vec![Vector::<N>::zeros(); keep.len()],
        lines: keep.iter().map(|&k| log.lines[k]).collect(),
        log_rate_hz: rate,
        decimation: m,
    };
    for i in 0..N {
        let q: Vec<f64> = log.q.iter().map(|v| v[i]).collect();
        let qf = filt.filtfilt(&q);
        let (qd, qdd) = central_differences(&qf, h);
        let tau: Vec<f64> = log.tau.iter().map(|v| v[i]).collect();
        let tf = delay(&filt.filtfilt(&tau), h, p.torque_delay_s);
        let sign: Vec<f64> = qd.iter().map(|v| (v / p.coulomb_smoothing).tanh()).collect();
        let cf = filt.filtfilt(&sign);
        for (j, &k) in keep.iter().enumerate() {
            out.q[j][i] = qf[k];
            out.qd[j][i] = qd[k];
            out.qdd[j][i] = qdd[k];
            out.tau[j][i] = tf[k];
            out.coulomb[j][i] = cf[k];
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn log(rate: f64, secs: f64) -> JointLog<2> {
        let n = (secs * rate) as usize;
        let t: Vec<f64> = (0..n).map(|k| k as f64 / rate).collect();
        JointLog {
            origin: "synthetic".into(),
            q: t.iter()
                .map(|&t| Vector::<2>::new((2.0 * PI * t).sin(), 0.5 * (2.0 * PI * 0.5 * t).cos()))
                .collect(),
            tau: t.iter().map(|&t| Vector::<2>::new(t, (2.0 * PI * t).cos())).collect(),
            lines: (2..n + 2).collect(),
            t,
        }
    }

    #[test]
    fn signals_are_the_analytic_derivatives_and_the_delayed_torque() {
        let lg = log(1000.0, 6.0);
        let p = Preprocessing {
            torque_delay_s: 0.15e-3,
            ..Preprocessing::default()
        };
        let s = preprocess(&lg, &p).unwrap();
        assert_eq!(s.decimation, 20);
        assert_eq!(s.t[0], 0.15);
        assert!((s.t[1] - s.t[0] - 0.02).abs() < 1e-12);
        let w = 2.0 * PI;
        for (j, &t) in s.t.iter().enumerate() {
            assert!((s.q[j][0] - (w * t).sin()).abs() < 1e-5);
            assert!((s.qd[j][0] - w * (w * t).cos()).abs() < 1e-3, "t {t}");
            assert!((s.qdd[j][0] + w * w * (w * t).sin()).abs() < 1e-2, "t {t}");
            assert!((s.qd[j][1] + 0.5 * PI * (PI * t).sin()).abs() < 1e-3);
            assert!((s.tau[j][0] - (t - 0.15e-3)).abs() < 1e-9, "t {t}");
            assert!((s.tau[j][1] - (w * (t - 0.15e-3)).cos()).abs() < 1e-5);
        }
        assert_eq!(s.lines[0], 152);
    }

    #[test]
    fn the_coulomb_regressor_is_filtered_like_the_torque_it_explains() {
        // a torque that is pure Coulomb friction of a sinusoidal motion: a square wave
        let rate = 1000.0;
        let n = 4000;
        let w = 2.0 * PI;
        let t: Vec<f64> = (0..n).map(|k| k as f64 / rate).collect();
        let lg = JointLog::<1> {
            origin: "coulomb".into(),
            q: t.iter().map(|&t| Vector::<1>::new((w * t).sin())).collect(),
            tau: t
                .iter()
                .map(|&t| Vector::<1>::new(0.1 * (w * (w * t).cos() / 1e-3).tanh()))
                .collect(),
            lines: (2..n + 2).collect(),
            t,
        };
        let s = preprocess(&lg, &Preprocessing::default()).unwrap();
        let mut worst: f64 = 0.0;
        let mut worst_sharp: f64 = 0.0;
        for j in 0..s.len() {
            worst = worst.max((s.tau[j][0] - 0.1 * s.coulomb[j][0]).abs());
            worst_sharp = worst_sharp.max((s.tau[j][0] - 0.1 * (s.qd[j][0] / 1e-3).tanh()).abs());
        }
        // the filtered regressor explains the filtered step; the sign of the filtered
        // velocity does not, near each reversal
        assert!(worst < 1e-3, "{worst}");
        assert!(worst_sharp > 10.0 * worst, "{worst_sharp} vs {worst}");
    }

    #[test]
    fn the_window_and_the_settings_are_checked() {
        let lg = log(1000.0, 3.0);
        let s = preprocess(
            &lg,
            &Preprocessing {
                window: Some([1.0, 2.0]),
                decimate: Some(1),
                ..Preprocessing::default()
            },
        )
        .unwrap();
        assert_eq!(s.t.first().copied(), Some(1.0));
        assert!((s.t.last().unwrap() - 2.0).abs() < 1e-9);
        let bad = |p: Preprocessing| preprocess(&lg, &p).unwrap_err().to_string();
        assert_eq!(
            bad(Preprocessing {
                cutoff_hz: 600.0,
                ..Preprocessing::default()
            }),
            "invalid value for `cutoff_hz`: 600 (allowed: 0 < cut-off < 450 Hz (0.45 × the log rate 1000 Hz))"
        );
        assert!(bad(Preprocessing {
            decimate: Some(0),
            ..Preprocessing::default()
        })
        .contains("`decimate`"));
        // a delay longer than the trimmed end would read torques before the log began
        assert_eq!(
            bad(Preprocessing {
                torque_delay_s: 11.0,
                ..Preprocessing::default()
            }),
            "invalid value for `torque_delay_s`: 11 (allowed: 0 to 0.15 s, the time dropped at each end of the log (`trim_s`), so that every kept sample's torque was logged; a real actuator delay is a few control periods)"
        );
        assert!(preprocess(
            &lg,
            &Preprocessing {
                torque_delay_s: 0.15,
                ..Preprocessing::default()
            }
        )
        .is_ok());
        assert!(bad(Preprocessing {
            window: Some([2.0, 1.0]),
            ..Preprocessing::default()
        })
        .contains("`window`"));
        assert!(bad(Preprocessing {
            window: Some([10.0, 20.0]),
            ..Preprocessing::default()
        })
        .starts_with("too few samples: 0"));
    }
}
