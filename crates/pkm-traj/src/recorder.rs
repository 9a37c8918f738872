//! The per-sample tracking recorder: what a closed loop records for the paper's metrics,
//! written once for every loop that runs a controller against a plant (the simulator, the
//! real-time runner, the plant server).
//!
//! Per control step `k` (time `t_k = k T_s`) the loop calls
//!
//! 1. [`TrackingRecorder::control_step`] with the torque applied at that step (every step: the
//!    torque total variation needs them all);
//! 2. at a record step ([`TrackingRecorder::is_record_step`], every `record_every` steps),
//!    [`TrackingRecorder::measured_pose`] (the forward model of the measured joints,
//!    warm-started from the previous record's solution, as a real robot would compute it) and
//!    [`TrackingRecorder::record_errors`], or both at once with [`TrackingRecorder::record`];
//!
//! and [`TrackingRecorder::finish`] at the end (with the time the run reached). It accumulates
//! the metrics over the metric window and, if there is one, the steady window, and the history
//! of the adaptive estimates for their [`EstimateSummary`] (final value, running-mean settle
//! time, ripple). A window without samples has no metrics (`None`), never zeros.
//!
//! A loop that does not see the true state (a controller talking to a robot) passes no true
//! pose: the true-state fields of its [`Metrics`] (`rmse_c_true_mm`, `rmse_r_true_deg`) are
//! then NaN, "not known here". A simulated plant that sees the true state but not the
//! controller's estimates records without estimates; [`combine`] merges the two views.
//!
//! After [`TrackingRecorder::new`] nothing allocates: the estimate history has its capacity
//! up front (samples beyond it are not kept).

use pkm_model::{KinematicsError, Robot, Theta, Vector};

use crate::metrics::{EstimateSummary, Metrics, MetricsAccumulator};

/// What to record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecorderConfig {
    /// Metric window `[start, end]` (s); the simulator's default is the whole run.
    pub window: (f64, f64),
    /// A second window (s), if any (the paper scenarios use [80, 100] s).
    pub steady_window: Option<(f64, f64)>,
    /// Record every this many control steps (≥ 1; 0 is taken as 1).
    pub record_every: u64,
    /// For an adaptive law, which of the four parameters adapt (their settle times are
    /// reported); `None` for a law without estimates.
    pub adapted: Option<[bool; 4]>,
    /// Most estimate samples kept (the number of record steps of the run).
    pub capacity: usize,
    /// The averaging period of the estimates' running mean (s): one trajectory period (1 s
    /// when the trajectory has none), see [`EstimateSummary`].
    pub period: f64,
}

impl RecorderConfig {
    /// A configuration for `steps` control steps recorded every `record_every`.
    pub fn for_run(
        window: (f64, f64),
        steady_window: Option<(f64, f64)>,
        record_every: u64,
        steps: u64,
        adapted: Option<[bool; 4]>,
    ) -> Self {
        let every = record_every.max(1);
        Self {
            window,
            steady_window,
            record_every: every,
            adapted,
            capacity: (steps / every + 2) as usize,
            period: 1.0,
        }
    }

    /// The same with the estimates averaged over `period` seconds (one trajectory period).
    pub fn with_period(mut self, period: f64) -> Self {
        if period.is_finite() && period > 0.0 {
            self.period = period;
        }
        self
    }
}

/// What a recorder gives at the end of a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recorded {
    /// Metrics over the metric window; `None` if no sample fell in it.
    pub metrics: Option<Metrics>,
    /// Metrics over the steady window, if there is one and it holds samples.
    pub steady: Option<Metrics>,
    /// How the adaptive estimates converged (adaptive laws with a recorded history).
    pub estimates: Option<EstimateSummary>,
}

/// The recorder of one run.
#[derive(Clone, Debug)]
pub struct TrackingRecorder<const N: usize> {
    cfg: RecorderConfig,
    all: MetricsAccumulator<N>,
    steady: Option<MetricsAccumulator<N>>,
    x_guess: Vector<N>,
    theta_t: Vec<f64>,
    theta: Vec<Theta>,
}

impl<const N: usize> TrackingRecorder<N> {
    /// A recorder whose forward model starts from `x0` (the reference's first pose). Allocates
    /// the estimate history.
    pub fn new(cfg: RecorderConfig, x0: Vector<N>) -> Self {
        let cap = if cfg.adapted.is_some() { cfg.capacity } else { 0 };
        Self {
            all: MetricsAccumulator::new(cfg.window),
            steady: cfg.steady_window.map(MetricsAccumulator::new),
            cfg,
            x_guess: x0,
            theta_t: Vec::with_capacity(cap),
            theta: Vec::with_capacity(cap),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &RecorderConfig {
        &self.cfg
    }

    /// Whether step `k` is a record step.
    #[inline(always)]
    pub fn is_record_step(&self, k: u64) -> bool {
        k.is_multiple_of(self.cfg.record_every.max(1))
    }

    /// Every control step: the torque applied at it.
    #[inline]
    pub fn control_step(&mut self, t: f64, applied: &Vector<N>) {
        self.all.control_step(t, applied);
        if let Some(s) = self.steady.as_mut() {
            s.control_step(t, applied);
        }
    }

    /// The forward model of the measured joints `q`, warm-started from the last solution
    /// (which it becomes).
    #[inline]
    pub fn measured_pose(&mut self, robot: &Robot<N>, q: &Vector<N>) -> Result<Vector<N>, KinematicsError> {
        let x = robot.fk(q, &self.x_guess)?.x;
        self.x_guess = x;
        Ok(x)
    }

    /// A recorded sample: the measured pose error `X(q) − X_d`, the true one if known, the
    /// joint error `q − q_d`, the applied torque and the estimates (adaptive laws).
    #[inline]
    pub fn record_errors(
        &mut self,
        t: f64,
        ex_meas: &Vector<N>,
        ex_true: Option<&Vector<N>>,
        eq: &Vector<N>,
        applied: &Vector<N>,
        theta: Option<Theta>,
    ) {
        let unknown = Vector::<N>::repeat(f64::NAN);
        let ex_true = ex_true.unwrap_or(&unknown);
        self.all.record(t, ex_meas, ex_true, eq, applied);
        if let Some(s) = self.steady.as_mut() {
            s.record(t, ex_meas, ex_true, eq, applied);
        }
        if let Some(th) = theta {
            if self.theta.len() < self.theta.capacity() {
                self.theta_t.push(t);
                self.theta.push(th);
            }
        }
    }

    /// [`Self::measured_pose`] then [`Self::record_errors`] for a record step: measured joints
    /// `q`, the reference `q_d`, `x_d`, the true pose if known. Returns the measured pose.
    #[inline]
    pub fn record(
        &mut self,
        robot: &Robot<N>,
        t: f64,
        q: &Vector<N>,
        q_d: &Vector<N>,
        x_d: &Vector<N>,
        x_true: Option<&Vector<N>>,
        applied: &Vector<N>,
        theta: Option<Theta>,
    ) -> Result<Vector<N>, KinematicsError> {
        let xm = self.measured_pose(robot, q)?;
        let ext = x_true.map(|x| x - x_d);
        self.record_errors(t, &(xm - x_d), ext.as_ref(), &(q - q_d), applied, theta);
        Ok(xm)
    }

    /// The metrics of a run that reached `t_end` (s) over the window and the steady window,
    /// and the estimates' summary.
    pub fn finish(&self, t_end: f64) -> Recorded {
        Recorded {
            metrics: self.all.finish(t_end),
            steady: self.steady.as_ref().and_then(|s| s.finish(t_end)),
            estimates: self
                .cfg
                .adapted
                .and_then(|a| EstimateSummary::from_history(&self.theta_t, &self.theta, a, self.cfg.period)),
        }
    }
}

/// One set of metrics from two partial views of the same run: everything from `controller`
/// (which saw the measurements, the commands and the estimates) except the true-state errors,
/// which come from `plant` (which saw the true state).
pub fn combine(controller: &Metrics, plant: &Metrics) -> Metrics {
    Metrics {
        rmse_c_true_mm: plant.rmse_c_true_mm,
        rmse_r_true_deg: plant.rmse_r_true_deg,
        ..controller.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pkm_model::RobotDescription;

    #[test]
    fn records_at_the_rate_and_in_both_windows() {
        let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        let x0 = robot.home;
        let q0 = robot.ik(&x0).unwrap();
        let cfg = RecorderConfig::for_run(
            (0.0, 1.0),
            Some((0.5, 1.0)),
            10,
            1_000,
            Some([true, false, true, false]),
        )
        .with_period(0.1);
        let mut r = TrackingRecorder::<4>::new(cfg, x0);
        let dx = Vector::<4>::new(1e-3, 0.0, 0.0, 0.0);
        let q1 = robot.ik(&(x0 + dx)).unwrap();
        for k in 0..1_000u64 {
            let t = k as f64 * 1e-3;
            let tau = Vector::<4>::repeat(if k % 2 == 0 { 1.0 } else { -1.0 });
            r.control_step(t, &tau);
            if r.is_record_step(k) {
                let th = Theta::new(k as f64, 0.0, 1.0, 0.0);
                let xm = r.record(&robot, t, &q1, &q0, &x0, None, &tau, Some(th)).unwrap();
                assert!((xm - (x0 + dx)).amax() < 1e-9);
            }
        }
        let rec = r.finish(1.0);
        let (m, s) = (rec.metrics.unwrap(), rec.steady.unwrap());
        assert_eq!(m.samples, 100);
        assert_eq!(s.samples, 50);
        // a 1 mm offset at every sample
        assert!((m.rmse_c_mm - 1.0).abs() < 1e-6, "{}", m.rmse_c_mm);
        assert!(m.rmse_c_true_mm.is_nan(), "the true state was not given");
        // |Δτ| = 2 on four joints, 999 changes in the window, 500 in [0.5, 1]
        assert_eq!(m.torque_tv, 8.0 * 999.0);
        assert_eq!(s.torque_tv, 8.0 * 499.0);
        let est = rec.estimates.unwrap();
        assert_eq!(est.last, vec![990.0, 0.0, 1.0, 0.0]);
        assert_eq!(est.settle_s[1], None, "not adapted");
        // θ_3 is constant: settled at the first full period; θ_1 is still ramping: not settled
        assert!(est.settle_s[2].is_some() && est.settle_s[0].is_none());
    }

    #[test]
    fn the_estimate_history_never_grows_past_its_capacity() {
        let cfg = RecorderConfig {
            window: (0.0, 10.0),
            steady_window: None,
            record_every: 1,
            adapted: Some([true; 4]),
            capacity: 3,
            period: 1.0,
        };
        let mut r = TrackingRecorder::<4>::new(cfg, Vector::<4>::zeros());
        let z = Vector::<4>::zeros();
        for k in 0..10 {
            r.record_errors(k as f64, &z, Some(&z), &z, &z, Some(Theta::repeat(k as f64)));
        }
        let rec = r.finish(10.0);
        let m = rec.metrics.unwrap();
        assert_eq!(m.samples, 10);
        assert_eq!(rec.estimates.unwrap().last, vec![2.0; 4]);
        assert_eq!(m.rmse_c_true_mm, 0.0);
    }

    #[test]
    fn combine_takes_the_truth_from_the_plant() {
        let c = Metrics {
            rmse_c_mm: 1.0,
            rmse_c_true_mm: f64::NAN,
            rmse_r_true_deg: f64::NAN,
            samples: 7,
            ..Metrics::default()
        };
        let p = Metrics {
            rmse_c_mm: 1.0,
            rmse_c_true_mm: 0.9,
            rmse_r_true_deg: 0.1,
            ..Metrics::default()
        };
        let m = combine(&c, &p);
        assert_eq!((m.rmse_c_mm, m.rmse_c_true_mm, m.rmse_r_true_deg), (1.0, 0.9, 0.1));
        assert_eq!(m.samples, 7);
    }
}
