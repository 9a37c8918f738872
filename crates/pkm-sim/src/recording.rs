//! What one simulated run records as it goes ([`Recording`]): the observer of each control
//! period of the simulator's run loop (`Prepared::run_with`).

use std::collections::VecDeque;
use std::ops::ControlFlow;

use pkm_control::{Controller, ControllerConfig};
use pkm_model::{Robot, Theta, Vector, NPARAM};

use crate::cadence::Cadence;
use crate::envelope::{Envelope, OpenBucket};
use crate::prepare::Prepared;
use crate::replay::{JointSource, MotionTrack};
use crate::robot::SimRobot;
use crate::run::{PlotData, RunControl, RunStatus, SeriesData};
use crate::series::{csv_header, SeriesError, SeriesWriter};
use crate::status::{Divergence, PlantCause};
use crate::telemetry::{RunStart, StepObserver, StepView};
use pkm_traj::recorder::TrackingRecorder;
use pkm_traj::reference::RefSample;

/// What one simulated run records as it goes, observing each control period before the plant
/// moves ([`SimRobot::period`]): the metrics and estimates ([`TrackingRecorder`]), the
/// divergence check, the plots' envelopes and zoom window, the replay's motion, the series
/// file and the kept series.
pub(crate) struct Recording<const N: usize> {
    pub(crate) rec: TrackingRecorder<N>,
    pub(crate) writer: Option<SeriesWriter>,
    pub(crate) plots: PlotData,
    /// The open buckets of the plots' joint-error and estimate envelopes (handed to `plots`
    /// as each closes, and at the end of the run).
    eq_bucket: OpenBucket<N>,
    theta_bucket: OpenBucket<NPARAM>,
    pub(crate) motion: MotionTrack,
    /// The last (z1 − z0) seconds before the zoom window, for a run that ends before it does.
    ring: VecDeque<(f64, Vector<N>, Vector<N>)>,
    ring_len: usize,
    pub(crate) kept: Option<SeriesData>,
    ts: f64,
    /// The plot buckets', records' and series rows' steps.
    cadence: Cadence,
    zoom: (f64, f64),
    divergence: f64,
    pub(crate) observer: Option<Box<dyn StepObserver>>,
}

impl<const N: usize> Recording<N> {
    /// The recording of the run `label` of `config` on `p`, with its observer if the
    /// telemetry has one (and the series file's creation error, if any: the run goes on
    /// without it).
    pub(crate) fn new(
        p: &Prepared<N>,
        (label, config): (&str, &ControllerConfig),
        control: &RunControl,
        adaptive: bool,
    ) -> (Self, Option<SeriesError>) {
        let sc = &p.scenario;
        let steps = sc.steps();
        let rec_every = sc.record_every();
        let bucket_every = ((sc.control_rate / 100.0).round() as usize).max(1);
        // the series rows are a subset of the record steps (or every step with full_rate), so
        // that the forward model is evaluated at the same steps whatever the series' rate
        let log_every = if sc.outputs.full_rate {
            1
        } else {
            rec_every * control.series_stride.max(1)
        };
        // the metrics, the estimates' history and the forward model of the measured joints,
        // as every loop that runs a controller records them
        let rec = p.recorder(adaptive.then(|| config.adapted()), rec_every as u64);
        let mut writer = None;
        let mut series_error = None;
        if let Some(path) = control.series.filter(|_| sc.outputs.csv) {
            match SeriesWriter::create(path, csv_header::<N>(adaptive)) {
                Ok(w) => writer = Some(w),
                Err(e) => series_error = Some(e),
            }
        }
        let buckets = steps / bucket_every + 2;
        let plots = PlotData {
            slow_eq: Envelope::with_capacity(N, buckets),
            slow_theta: Envelope::with_capacity(if adaptive { 4 } else { 0 }, if adaptive { buckets } else { 0 }),
            ..PlotData::default()
        };
        let motion = MotionTrack::new(&p.robot, JointSource::Measured, steps / bucket_every + 1);
        let (z0, z1) = (sc.outputs.zoom[0], sc.outputs.zoom[1]);
        let ring_len = (((z1 - z0) * sc.metrics.record_rate).ceil() as usize + 1).min(1 << 22);
        let recorded = steps / rec_every + 1;
        let kept = control
            .keep_series
            .then(|| SeriesData::with_capacity(N, recorded, adaptive));
        let recording = Self {
            rec,
            writer,
            plots,
            eq_bucket: OpenBucket::default(),
            theta_bucket: OpenBucket::default(),
            motion,
            ring: VecDeque::with_capacity(ring_len),
            ring_len,
            kept,
            ts: 1.0 / sc.control_rate,
            cadence: Cadence::new([bucket_every, rec_every, log_every]),
            zoom: (z0, z1),
            divergence: sc.metrics.divergence_joint_error,
            observer: control.telemetry.and_then(|tm| {
                tm.observer(&RunStart {
                    scenario: sc,
                    label,
                    config,
                    dof: N,
                })
            }),
        };
        (recording, series_error)
    }

    /// Observes step `k` (reference `rs`, measured joints `q`, the torque `applied`) before the
    /// plant moves: records it, or stops the run (divergence, a measured pose the forward model
    /// cannot solve).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) fn observe(
        &mut self,
        robot: &Robot<N>,
        k: usize,
        rs: &RefSample<N>,
        q: &Vector<N>,
        sim: &SimRobot<N>,
        applied: &Vector<N>,
        ctrl: &dyn Controller<N>,
    ) -> ControlFlow<RunStatus> {
        let t = k as f64 * self.ts;
        self.rec.control_step(t, applied);
        if let Some((joint, error)) = sim.joint_error_beyond(&rs.q, self.divergence) {
            let cause = Divergence {
                joint,
                error,
                threshold: self.divergence,
            };
            return ControlFlow::Break(RunStatus::Diverged { t, cause });
        }
        let eq = q - rs.q;
        let due = self.cadence.at(k);
        let bucket_t = due.bucket_start as f64 * self.ts;
        self.eq_bucket
            .push(&mut self.plots.slow_eq, bucket_t, &eq.map(f64::to_degrees).into());
        let theta = ctrl.estimates();
        if let Some(th) = &theta {
            self.theta_bucket
                .push(&mut self.plots.slow_theta, bucket_t, &(*th).into());
        }
        let (record, new_bucket) = (due.record, due.bucket_start == k);
        let log = self.writer.is_some() && due.log;
        if !(record || log || new_bucket) {
            if self.observer.is_some() {
                self.notify(k, t, (rs, q, None), sim, applied, ctrl, theta.as_ref());
            }
            return ControlFlow::Continue(());
        }
        let xm = match self.rec.measured_pose(robot, q) {
            Ok(x) => x,
            Err(e) => {
                return ControlFlow::Break(RunStatus::PlantFailure {
                    t,
                    cause: PlantCause::MeasuredPose(e),
                })
            }
        };
        let ex = xm - rs.x;
        let xt = sim.true_pose();
        let ext = xt - rs.x;
        if record {
            self.record(t, rs, q, &xm, &ex, &ext, &eq, applied, theta);
        }
        if new_bucket {
            self.motion.push(t, &rs.x, Some(&xt), &xm, q, applied);
        }
        if log {
            if let Some(w) = self.writer.as_mut() {
                let sv = ctrl.sliding_variable();
                w.row(|row| {
                    row.push(t);
                    for v in [&rs.q, q, &eq, &rs.x, &xm, &ex, applied] {
                        row.extend(v.iter());
                    }
                    if let Some(th) = &theta {
                        row.extend(th.iter());
                    }
                    match &sv {
                        Some(v) => row.extend(v.iter()),
                        None => row.extend(std::iter::repeat_n(f64::NAN, N)),
                    }
                });
            }
        }
        if self.observer.is_some() {
            self.notify(k, t, (rs, q, Some(&xm)), sim, applied, ctrl, theta.as_ref());
        }
        ControlFlow::Continue(())
    }

    /// Step `k` to the observer (with the measured pose `x` when this step computed it).
    #[allow(clippy::too_many_arguments)]
    #[cold]
    fn notify(
        &mut self,
        k: usize,
        t: f64,
        (rs, q, x): (&RefSample<N>, &Vector<N>, Option<&Vector<N>>),
        sim: &SimRobot<N>,
        applied: &Vector<N>,
        ctrl: &dyn Controller<N>,
        theta: Option<&Theta>,
    ) {
        let Some(o) = self.observer.as_mut() else { return };
        let s = ctrl.sliding_variable();
        let xt = sim.true_pose();
        o.step(&StepView {
            cycle: k as u64,
            t,
            q: q.as_slice(),
            q_true: sim.q.as_slice(),
            q_d: rs.q.as_slice(),
            x_d: rs.x.as_slice(),
            x: x.map(|v| v.as_slice()),
            x_true: xt.as_slice(),
            tau: applied.as_slice(),
            s: s.as_ref().map(|v| v.as_slice()),
            theta: theta.map(|v| v.as_slice()),
        });
    }

    /// A record step: the kept series, the metrics' errors, the zoom window (or the ring
    /// before it).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn record(
        &mut self,
        t: f64,
        rs: &RefSample<N>,
        q: &Vector<N>,
        xm: &Vector<N>,
        ex: &Vector<N>,
        ext: &Vector<N>,
        eq: &Vector<N>,
        applied: &Vector<N>,
        theta: Option<Theta>,
    ) {
        if let Some(d) = self.kept.as_mut() {
            d.t.push(t);
            d.q_des.extend(rs.q.iter());
            d.q.extend(q.iter());
            d.x_des.extend(rs.x.iter());
            d.x.extend(xm.iter());
            d.tau.extend(applied.iter());
            if let (Some(v), Some(th)) = (d.theta.as_mut(), &theta) {
                v.extend(th.iter());
            }
        }
        self.rec.record_errors(t, ex, Some(ext), eq, applied, theta);
        let ex_disp = Vector::<N>::from_fn(|i, _| if i < 3 { ex[i] * 1e3 } else { ex[i].to_degrees() });
        let (z0, z1) = self.zoom;
        if t >= z0 - 1e-12 && t <= z1 + 1e-12 {
            self.plots.zoom_t.push(t);
            self.plots.zoom_ex.push(ex_disp.iter().copied().collect());
            self.plots.zoom_tau.push(applied.iter().copied().collect());
        } else if t < z0 {
            if self.ring.len() == self.ring_len {
                self.ring.pop_front();
            }
            self.ring.push_back((t, ex_disp, *applied));
        }
    }

    /// The plots of a run that ended at `t_end`: the envelopes' last buckets, and the zoom
    /// window's fallback.
    pub(crate) fn finish_plots(&mut self, t_end: f64) {
        self.eq_bucket.close(&mut self.plots.slow_eq);
        self.theta_bucket.close(&mut self.plots.slow_theta);
        self.zoom_fallback(t_end);
    }

    /// For a run that ended at `t_end` before the zoom window's end: the zoom plots show its
    /// last (z1 − z0) seconds instead.
    fn zoom_fallback(&mut self, t_end: f64) {
        let (z0, z1) = self.zoom;
        if t_end >= z1 - self.ts {
            return;
        }
        let plots = &mut self.plots;
        let mut last: Vec<(f64, Vec<f64>, Vec<f64>)> = std::mem::take(&mut self.ring)
            .into_iter()
            .map(|(t, e, a)| (t, e.iter().copied().collect(), a.iter().copied().collect()))
            .collect();
        last.extend(
            plots
                .zoom_t
                .drain(..)
                .zip(plots.zoom_ex.drain(..).zip(plots.zoom_tau.drain(..)))
                .map(|(t, (e, a))| (t, e, a)),
        );
        let keep_from = last.partition_point(|(t, _, _)| *t < t_end - (z1 - z0) - 1e-12);
        for (t, e, a) in last.drain(keep_from..) {
            plots.zoom_t.push(t);
            plots.zoom_ex.push(e);
            plots.zoom_tau.push(a);
        }
        plots.zoom_fallback = Some([(t_end - (z1 - z0)).max(0.0), t_end]);
    }
}
