//! Zero-phase low-pass filtering, differentiation and fractional delays of uniformly sampled
//! signals.
//!
//! * [`Butterworth`]: a digital Butterworth low-pass of order `n` designed by the bilinear
//!   transform with the cut-off pre-warped (`c = tan(π f_c / f_s)`), as second-order
//!   sections. One pass has gain `1/√2` (−3 dB) at `f_c`.
//! * [`Butterworth::filtfilt`]: the filter run forward then backward: zero phase at every
//!   frequency, magnitude `|H|²` (order `2n`, gain ½ = −6 dB at `f_c`). The signal is
//!   extended at both ends by its odd reflection (`2 x₀ − x_j`) over `3 f_s / f_c` samples
//!   (which continues its value and slope) and each pass starts in the steady state of the
//!   line fitted to its first samples, so the edges carry almost no start-up transient (a
//!   straight line passes exactly); callers still drop a few cut-off periods at each end.
//! * [`central_differences`]: `ẋ_k = (x_{k+1} − x_{k−1}) / 2h`, `ẍ_k = (x_{k+1} − 2x_k +
//!   x_{k−1}) / h²` (second order; one-sided second-order stencils at the ends). Applied to a
//!   filtered signal whose content lies well below `f_s`, the relative error at frequency `f`
//!   is `(2π f h)²/6` for `ẋ` and `(2π f h)²/12` for `ẍ`.
//! * [`delay`]: `y(t_k) = x(t_k − δ)` by four-point (cubic) Lagrange interpolation.

use std::f64::consts::PI;

/// One second-order section `H(z) = (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Section {
    /// Numerator coefficients.
    pub b: [f64; 3],
    /// Denominator coefficients `a1, a2` (`a0 = 1`).
    pub a: [f64; 2],
}

impl Section {
    /// Group delay at zero frequency (samples); with unit DC gain, a ramp leaves the section
    /// delayed by exactly this much.
    fn dc_delay(&self) -> f64 {
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        (b1 + 2.0 * b2) / (b0 + b1 + b2) - (a1 + 2.0 * a2) / (1.0 + a1 + a2)
    }

    /// Runs the section over `x` in place (transposed direct form II), starting in the
    /// steady state of the ramp `x_j = x0 + slope · j` (`j < 0`), whose output is the ramp
    /// delayed by [`Section::dc_delay`] (the DC gain of every section here is 1).
    fn run(&self, x: &mut [f64], x0: f64, slope: f64) {
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let d = self.dc_delay();
        let xin = |j: f64| x0 + slope * j;
        let yout = |j: f64| x0 + slope * (j - d);
        let mut z2 = b2 * xin(-1.0) - a2 * yout(-1.0);
        let mut z1 = b1 * xin(-1.0) - a1 * yout(-1.0) + b2 * xin(-2.0) - a2 * yout(-2.0);
        for v in x.iter_mut() {
            let xi = *v;
            let y = b0 * xi + z1;
            z1 = b1 * xi - a1 * y + z2;
            z2 = b2 * xi - a2 * y;
            *v = y;
        }
    }

    /// Frequency response at `f / f_s` (cycles per sample).
    fn response(&self, nu: f64) -> (f64, f64) {
        let w = 2.0 * PI * nu;
        let (s1, c1) = w.sin_cos();
        let (s2, c2) = (2.0 * w).sin_cos();
        // e^{-iw} = c1 − i s1
        let nr = self.b[0] + self.b[1] * c1 + self.b[2] * c2;
        let ni = -(self.b[1] * s1 + self.b[2] * s2);
        let dr = 1.0 + self.a[0] * c1 + self.a[1] * c2;
        let di = -(self.a[0] * s1 + self.a[1] * s2);
        let den = dr * dr + di * di;
        ((nr * dr + ni * di) / den, (ni * dr - nr * di) / den)
    }
}

/// A digital Butterworth low-pass filter as cascaded sections.
#[derive(Clone, Debug, PartialEq)]
pub struct Butterworth {
    sections: Vec<Section>,
    order: usize,
    cutoff_ratio: f64,
}

/// A filter design that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// The order is outside 1..=12.
    #[error("filter order {0} (allowed: 1 to 12)")]
    Order(usize),
    /// The cut-off is not strictly between 0 and the Nyquist frequency.
    #[error("cut-off {cutoff_hz} Hz at a sample rate of {rate_hz} Hz (allowed: 0 < cut-off < {} Hz, 0.45 × the rate)", 0.45 * rate_hz)]
    Cutoff {
        /// Cut-off (Hz).
        cutoff_hz: f64,
        /// Sample rate (Hz).
        rate_hz: f64,
    },
}

impl Butterworth {
    /// Designs an order-`order` low-pass with cut-off `cutoff_hz` for samples at `rate_hz`.
    /// The cut-off must lie below 0.45 × the rate (the bilinear warping is strong above).
    pub fn lowpass(order: usize, cutoff_hz: f64, rate_hz: f64) -> Result<Self, FilterError> {
        if order == 0 || order > 12 {
            return Err(FilterError::Order(order));
        }
        if !(rate_hz.is_finite() && rate_hz > 0.0 && cutoff_hz.is_finite() && cutoff_hz > 0.0)
            || cutoff_hz >= 0.45 * rate_hz
        {
            return Err(FilterError::Cutoff { cutoff_hz, rate_hz });
        }
        let c = (PI * cutoff_hz / rate_hz).tan();
        let c2 = c * c;
        let mut sections = Vec::new();
        for k in 0..order / 2 {
            // pole pair of the analog prototype: s² + q s + 1, q = 2 sin(π (2k+1) / 2n)
            let q = 2.0 * (PI * (2 * k + 1) as f64 / (2 * order) as f64).sin();
            let a0 = 1.0 + q * c + c2;
            sections.push(Section {
                b: [c2 / a0, 2.0 * c2 / a0, c2 / a0],
                a: [2.0 * (c2 - 1.0) / a0, (1.0 - q * c + c2) / a0],
            });
        }
        if order % 2 == 1 {
            // real pole: s + 1
            let a0 = 1.0 + c;
            sections.push(Section {
                b: [c / a0, c / a0, 0.0],
                a: [(c - 1.0) / a0, 0.0],
            });
        }
        Ok(Self {
            sections,
            order,
            cutoff_ratio: cutoff_hz / rate_hz,
        })
    }

    /// The order of one pass.
    pub fn order(&self) -> usize {
        self.order
    }

    /// The sections.
    pub fn sections(&self) -> &[Section] {
        &self.sections
    }

    /// Gain `|H|` of one pass at frequency `f_hz` for samples at `rate_hz`.
    pub fn gain(&self, f_hz: f64, rate_hz: f64) -> f64 {
        let (mut re, mut im) = (1.0, 0.0);
        for s in &self.sections {
            let (r, i) = s.response(f_hz / rate_hz);
            (re, im) = (re * r - im * i, re * i + im * r);
        }
        (re * re + im * im).sqrt()
    }

    /// Samples of odd-reflection padding used at each end by [`Butterworth::filtfilt`].
    pub fn pad_len(&self) -> usize {
        (3.0 / self.cutoff_ratio).ceil() as usize
    }

    /// One causal pass over `x` in place, starting in the steady state of the straight line
    /// fitted (least squares) to the first half cut-off period of `x`, so that a signal that
    /// starts as a line leaves no start-up transient.
    pub fn filter_in_place(&self, x: &mut [f64]) {
        let n = x.len();
        if n < 2 {
            // a constant: the steady state of a unit-DC-gain filter
            return;
        }
        let len = ((0.5 / self.cutoff_ratio).ceil() as usize).clamp(2, n);
        let (x0, slope) = {
            // least-squares line through (j, x_j), j = 0..len
            let m = len as f64;
            let jm = (m - 1.0) / 2.0;
            let xm = x[..len].iter().sum::<f64>() / m;
            let (mut sxy, mut sxx) = (0.0, 0.0);
            for (j, v) in x[..len].iter().enumerate() {
                let dj = j as f64 - jm;
                sxy += dj * (v - xm);
                sxx += dj * dj;
            }
            let slope = sxy / sxx;
            (xm - slope * jm, slope)
        };
        let mut lag = 0.0;
        for s in &self.sections {
            s.run(x, x0 - slope * lag, slope);
            lag += s.dc_delay();
        }
    }

    /// The zero-phase (forward-backward) filtered signal.
    pub fn filtfilt(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n < 2 {
            return x.to_vec();
        }
        let pad = self.pad_len().min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        for j in (1..=pad).rev() {
            ext.push(2.0 * x[0] - x[j]);
        }
        ext.extend_from_slice(x);
        for j in 1..=pad {
            ext.push(2.0 * x[n - 1] - x[n - 1 - j]);
        }
        self.filter_in_place(&mut ext);
        ext.reverse();
        self.filter_in_place(&mut ext);
        ext.reverse();
        ext[pad..pad + n].to_vec()
    }
}

/// First and second derivatives of samples `x` spaced `h` apart, by central differences
/// (one-sided second-order stencils at the ends). Needs at least 4 samples; shorter inputs
/// give zeros.
pub fn central_differences(x: &[f64], h: f64) -> (Vec<f64>, Vec<f64>) {
    let n = x.len();
    let mut d1 = vec![0.0; n];
    let mut d2 = vec![0.0; n];
    if n < 4 {
        return (d1, d2);
    }
    let (i2h, ih2) = (0.5 / h, 1.0 / (h * h));
    for k in 1..n - 1 {
        d1[k] = (x[k + 1] - x[k - 1]) * i2h;
        d2[k] = (x[k + 1] - 2.0 * x[k] + x[k - 1]) * ih2;
    }
    d1[0] = (-3.0 * x[0] + 4.0 * x[1] - x[2]) * i2h;
    d1[n - 1] = (3.0 * x[n - 1] - 4.0 * x[n - 2] + x[n - 3]) * i2h;
    d2[0] = (2.0 * x[0] - 5.0 * x[1] + 4.0 * x[2] - x[3]) * ih2;
    d2[n - 1] = (2.0 * x[n - 1] - 5.0 * x[n - 2] + 4.0 * x[n - 3] - x[n - 4]) * ih2;
    (d1, d2)
}

/// `y_k = x(t_k − δ)` for samples `x` spaced `h` apart, by four-point Lagrange interpolation
/// (exact for cubics); before the first sample the first value is held.
pub fn delay(x: &[f64], h: f64, delta: f64) -> Vec<f64> {
    let n = x.len();
    if n == 0 || delta == 0.0 {
        return x.to_vec();
    }
    let at = |i: isize| x[i.clamp(0, n as isize - 1) as usize];
    (0..n)
        .map(|k| {
            let s = k as f64 - delta / h;
            if s <= 0.0 {
                return x[0];
            }
            let i = s.floor() as isize;
            let u = s - i as f64;
            let (p0, p1, p2, p3) = (at(i - 1), at(i), at(i + 1), at(i + 2));
            // Lagrange basis on nodes −1, 0, 1, 2 at u
            let l0 = -u * (u - 1.0) * (u - 2.0) / 6.0;
            let l1 = (u + 1.0) * (u - 1.0) * (u - 2.0) / 2.0;
            let l2 = -(u + 1.0) * u * (u - 2.0) / 2.0;
            let l3 = (u + 1.0) * u * (u - 1.0) / 6.0;
            l0 * p0 + l1 * p1 + l2 * p2 + l3 * p3
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: f64 = 1000.0;

    fn sine(f: f64, n: usize, phase: f64) -> Vec<f64> {
        (0..n).map(|k| (2.0 * PI * f * k as f64 / RATE + phase).sin()).collect()
    }

    #[test]
    fn one_pass_is_minus_3_db_at_the_cutoff_with_unit_dc_gain_for_every_order() {
        for order in 1..=8 {
            let f = Butterworth::lowpass(order, 20.0, RATE).unwrap();
            assert!((f.gain(20.0, RATE) - 0.5f64.sqrt()).abs() < 1e-12, "order {order}");
            assert!((f.gain(0.0, RATE) - 1.0).abs() < 1e-12);
            // maximally flat: below the cut-off the gain follows 1/sqrt(1 + (f/fc)^2n) of the
            // pre-warped frequency
            let warp = |fr: f64| (PI * fr / RATE).tan() / (PI * 20.0 / RATE).tan();
            for fr in [5.0, 40.0, 100.0] {
                let want = 1.0 / (1.0 + warp(fr).powi(2 * order as i32)).sqrt();
                assert!((f.gain(fr, RATE) - want).abs() < 1e-12, "order {order} f {fr}");
            }
        }
    }

    #[test]
    fn filtfilt_has_zero_phase_and_squared_gain_on_a_sine() {
        let filt = Butterworth::lowpass(4, 20.0, RATE).unwrap();
        for (f, phase) in [(3.0, 0.3), (15.0, 1.0), (20.0, -0.4)] {
            let x = sine(f, 4000, phase);
            let y = filt.filtfilt(&x);
            let g = filt.gain(f, RATE).powi(2);
            // away from the ends, y is the same sine scaled by |H|², without any lag
            for k in 1000..3000 {
                assert!(
                    (y[k] - g * x[k]).abs() < 1e-6,
                    "f = {f}, k = {k}: {} vs {}",
                    y[k],
                    g * x[k]
                );
            }
        }
        // a causal pass of the same filter lags
        let x = sine(15.0, 4000, 0.0);
        let mut c = x.clone();
        filt.filter_in_place(&mut c);
        let worst = (1000..3000)
            .map(|k| (c[k] - filt.gain(15.0, RATE) * x[k]).abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.3, "a one-way pass must show its phase lag ({worst})");
    }

    #[test]
    fn filtfilt_passes_a_line_and_a_constant_unchanged_up_to_the_ends() {
        let filt = Butterworth::lowpass(4, 10.0, RATE).unwrap();
        let x: Vec<f64> = (0..2000).map(|k| 0.3 + 2e-3 * k as f64).collect();
        let y = filt.filtfilt(&x);
        for k in 0..2000 {
            assert!((y[k] - x[k]).abs() < 1e-9, "k = {k}: {} vs {}", y[k], x[k]);
        }
    }

    #[test]
    fn derivatives_of_a_filtered_sine_match_the_analytic_ones() {
        let filt = Butterworth::lowpass(4, 25.0, RATE).unwrap();
        let f = 2.0;
        let w = 2.0 * PI * f;
        let x = sine(f, 5000, 0.2);
        let y = filt.filtfilt(&x);
        let (d1, d2) = central_differences(&y, 1.0 / RATE);
        for k in 500..4500 {
            let t = k as f64 / RATE;
            let v = w * (w * t + 0.2).cos();
            let a = -w * w * (w * t + 0.2).sin();
            assert!((d1[k] - v).abs() < 2e-4 * w, "k {k}: {} vs {v}", d1[k]);
            assert!((d2[k] - a).abs() < 2e-4 * w * w, "k {k}: {} vs {a}", d2[k]);
        }
    }

    #[test]
    fn central_differences_are_exact_on_a_quadratic_including_the_ends() {
        let h = 0.01;
        let x: Vec<f64> = (0..10)
            .map(|k| 1.0 + 2.0 * (k as f64 * h) + 3.0 * (k as f64 * h).powi(2))
            .collect();
        let (d1, d2) = central_differences(&x, h);
        for k in 0..10 {
            let t = k as f64 * h;
            assert!((d1[k] - (2.0 + 6.0 * t)).abs() < 1e-9, "k {k}");
            assert!((d2[k] - 6.0).abs() < 1e-6, "k {k}");
        }
    }

    #[test]
    fn a_fractional_delay_shifts_a_sine_by_the_delay() {
        let f = 5.0;
        let x = sine(f, 2000, 0.0);
        for delta in [0.15e-3, 1.0e-3, 2.6e-3] {
            let y = delay(&x, 1.0 / RATE, delta);
            for k in 10..1990 {
                let t = k as f64 / RATE;
                let want = (2.0 * PI * f * (t - delta)).sin();
                assert!((y[k] - want).abs() < 1e-6, "delta {delta} k {k}");
            }
        }
        assert_eq!(delay(&x, 1.0 / RATE, 0.0), x);
    }

    #[test]
    fn bad_designs_are_errors() {
        assert!(matches!(
            Butterworth::lowpass(0, 10.0, RATE),
            Err(FilterError::Order(0))
        ));
        assert!(matches!(
            Butterworth::lowpass(4, 450.0, RATE),
            Err(FilterError::Cutoff { .. })
        ));
        assert!(Butterworth::lowpass(4, -1.0, RATE).is_err());
        assert!(Butterworth::lowpass(4, f64::NAN, RATE).is_err());
    }
}
