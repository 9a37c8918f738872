//! Sensor-side signal processing that a real-time loop needs as much as the simulator: the
//! joint velocity estimate from quantized encoder positions (backward difference through a
//! first-order low-pass filter; docs/simulation.md, "One control period").
//!
//! ```text
//! v_k = (q_k − q_{k−1}) / T_s,   y_k = y_{k−1} + g (v_k − y_{k−1}),   g = 1 − exp(−2π f_c T_s)
//! ```

use pkm_model::Vector;

/// Backward difference plus first-order low-pass filter.
#[derive(Clone, Copy, Debug)]
pub struct VelocityEstimator<const N: usize> {
    prev: Vector<N>,
    y: Vector<N>,
    gain: f64,
    ts: f64,
}

impl<const N: usize> VelocityEstimator<N> {
    /// Filter for period `ts` and cut-off `fc` (Hz, 0 = none), starting at rest at `q0`.
    pub fn new(q0: Vector<N>, ts: f64, fc: f64) -> Self {
        let gain = if fc > 0.0 {
            1.0 - (-2.0 * std::f64::consts::PI * fc * ts).exp()
        } else {
            1.0
        };
        Self {
            prev: q0,
            y: Vector::<N>::zeros(),
            gain,
            ts,
        }
    }

    /// Feeds a new position, returns the velocity estimate.
    #[inline(always)]
    pub fn update(&mut self, q: &Vector<N>) -> Vector<N> {
        let raw = (q - self.prev) / self.ts;
        self.prev = *q;
        self.y += (raw - self.y) * self.gain;
        self.y
    }

    /// The filter's discrete gain `1 − exp(−2π f_c T_s)`.
    pub fn gain(&self) -> f64 {
        self.gain
    }
}
