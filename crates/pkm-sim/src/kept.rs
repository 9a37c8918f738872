//! What a run keeps in memory for its caller: the plots' data ([`PlotData`]) and, when asked,
//! its time series at the record rate ([`SeriesData`]). Both are filled by the run loop
//! (`crate::run`) and handed over in its `RunResult`.

use crate::envelope::Envelope;

/// Signals kept in memory for the plots: the zoom window at the record rate, the whole run as
/// 10 ms min/max envelopes.
#[derive(Clone, Debug, Default)]
pub struct PlotData {
    /// Times of the zoomed samples.
    pub zoom_t: Vec<f64>,
    /// Pose errors (measured) in the zoom window: mm for x, y, z; deg for α.
    pub zoom_ex: Vec<Vec<f64>>,
    /// Torques in the zoom window (N·m).
    pub zoom_tau: Vec<Vec<f64>>,
    /// `Some([a, b])` when the run ended before the end of the configured zoom window: the
    /// zoomed samples are then the last `b − a` seconds of the run instead.
    pub zoom_fallback: Option<[f64; 2]>,
    /// Joint errors (deg), every control step, as 10 ms envelopes.
    pub slow_eq: Envelope,
    /// Estimates Θ̂ (adaptive laws), every control step, as 10 ms envelopes.
    pub slow_theta: Envelope,
}

/// A run's time series kept in memory at the record rate (when asked with
/// [`RunControl::keep_series`](crate::run::RunControl::keep_series)): what the CSV series holds, as flat row-major columns of `dof`
/// values per row (`theta`: 4 per row, adaptive laws only).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SeriesData {
    /// Degrees of freedom (values per row of the joint and pose columns).
    pub dof: usize,
    /// Times (s).
    pub t: Vec<f64>,
    /// Desired joints `q_d` (rad).
    pub q_des: Vec<f64>,
    /// Measured joints `q` (rad).
    pub q: Vec<f64>,
    /// Desired pose `X_d` (m, rad).
    pub x_des: Vec<f64>,
    /// Pose from the forward model of the measured joints (m, rad).
    pub x: Vec<f64>,
    /// Applied (saturated) torques (N·m).
    pub tau: Vec<f64>,
    /// Estimates Θ̂ (adaptive laws), 4 per row.
    pub theta: Option<Vec<f64>>,
}

impl SeriesData {
    pub(crate) fn with_capacity(dof: usize, rows: usize, adaptive: bool) -> Self {
        Self {
            dof,
            t: Vec::with_capacity(rows),
            q_des: Vec::with_capacity(rows * dof),
            q: Vec::with_capacity(rows * dof),
            x_des: Vec::with_capacity(rows * dof),
            x: Vec::with_capacity(rows * dof),
            tau: Vec::with_capacity(rows * dof),
            theta: adaptive.then(|| Vec::with_capacity(rows * 4)),
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True if there is no row.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}
