//! Running a scenario: preparation (robot, plant, checked reference table), one closed-loop
//! run per controller, and the run's outcome as data.

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use pkm_control::{build_tunable, Controller, ControllerConfig, Reference, TunableController};
use pkm_model::{Robot, Theta, Vector, NPARAM};
use serde::{Deserialize, Serialize};

use crate::cadence::Cadence;
pub use crate::envelope::Envelope;
use crate::envelope::OpenBucket;
pub use crate::error::SimError;
pub use crate::kept::{PlotData, SeriesData};
use crate::metrics::{EstimateSummary, Metrics};
pub use crate::prepare::{load_robot, reference_key, resolve, Prepared};
use crate::replay::{JointSource, MotionTrack};
use crate::robot::{PeriodEnd, SimRobot};
use crate::series::{csv_header, SeriesError, SeriesWriter};
pub use crate::status::RunStatus;
use crate::status::{Divergence, PlantCause};
use crate::telemetry::{GainAccess, RunStart, StepObserver, StepView, Telemetry};
use pkm_traj::recorder::TrackingRecorder;
use pkm_traj::reference::RefSample;

/// How a run is driven: where its CSV series goes, progress, the stop flag, and whether its
/// series is kept in memory ([`RunResult::series_data`]).
#[derive(Clone, Copy)]
pub struct RunControl<'a> {
    /// CSV path of the series (written only if the scenario's `outputs.csv` is on).
    pub series: Option<&'a Path>,
    /// Receives the number of steps done, every 10,000 steps.
    pub progress: &'a (dyn Fn(u64) + Sync),
    /// Cooperative stop: when it becomes true the run ends with [`RunStatus::Interrupted`].
    pub stop: Option<&'a AtomicBool>,
    /// Keep the series in memory at the record rate.
    pub keep_series: bool,
    /// Write one recorded sample in `series_stride` to the CSV series (1, the default: every
    /// recorded sample; 20 at a 1 kHz record rate: a row every 20 ms). The metrics, the plots
    /// and the series kept in memory use every recorded sample regardless. Ignored with
    /// `outputs.full_rate` (every control step); 0 counts as 1.
    pub series_stride: usize,
    /// Every step to an observer ([`crate::telemetry`]: `pkm simulate --live` / `--record`);
    /// none by default.
    pub telemetry: Option<&'a dyn Telemetry>,
}

fn no_progress(_: u64) {}

impl Default for RunControl<'_> {
    fn default() -> Self {
        Self {
            series: None,
            progress: &no_progress,
            stop: None,
            keep_series: false,
            series_stride: 1,
            telemetry: None,
        }
    }
}

/// How often the commands hit the actuators' limits over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Saturation {
    /// Control steps with at least one joint's command beyond the torque limit.
    pub torque_steps: u64,
    /// `torque_steps` over the steps run.
    pub torque_share: f64,
    /// First time (s) a command was beyond the torque limit.
    pub torque_first_s: Option<f64>,
    /// Control periods with at least one joint faster than the speed limit.
    pub speed_steps: u64,
    /// `speed_steps` over the steps run.
    pub speed_share: f64,
    /// First time (s) the speed limit was exceeded.
    pub speed_first_s: Option<f64>,
}

/// A share of saturated samples above which the reports warn: 1 %.
pub const SATURATION_WARNING: f64 = 0.01;

impl Saturation {
    /// Warnings for shares above [`SATURATION_WARNING`], in words.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if self.torque_share > SATURATION_WARNING {
            w.push(format!(
                "commands at the torque limit on {:.1} % of the steps (first at t = {:.4} s)",
                100.0 * self.torque_share,
                self.torque_first_s.unwrap_or(0.0)
            ));
        }
        if self.speed_share > SATURATION_WARNING {
            w.push(format!(
                "joint speed above the actuator limit on {:.1} % of the steps (first at t = {:.4} s)",
                100.0 * self.speed_share,
                self.speed_first_s.unwrap_or(0.0)
            ));
        }
        w
    }
}

/// The result of one controller's run.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// Label in the scenario.
    pub label: String,
    /// Law name.
    pub law: String,
    /// Outcome.
    pub status: RunStatus,
    /// Metrics over the scenario's metric window (default the whole run), over the part of it
    /// the run covered (see [`Metrics::span`]); `None` if no sample was recorded in it.
    pub metrics: Option<Metrics>,
    /// The same metrics over the scenario's steady window, if it has one and the run recorded
    /// samples in it.
    pub steady: Option<Metrics>,
    /// How the adaptive estimates converged (adaptive laws).
    pub estimates: Option<EstimateSummary>,
    /// Control steps done.
    pub steps: u64,
    /// Simulated time reached (s): `steps × T_s`.
    pub t_end: f64,
    /// Wall-clock time of the run loop (s).
    pub wall_s: f64,
    /// Torque and speed limit shares.
    pub saturation: Saturation,
    /// Plot signals.
    pub plots: PlotData,
    /// Time series file written, if any.
    pub series: Option<PathBuf>,
    /// Why the time series file could not be written completely (the OS error in words, and
    /// what was kept), if it failed.
    pub series_error: Option<SeriesError>,
    /// The motion at 100 Hz for the 3D replay (measured joints).
    pub motion: MotionTrack,
    /// The series at the record rate, when asked with [`RunControl::keep_series`].
    pub series_data: Option<SeriesData>,
}

/// How often the run loop looks at the stop flag (control steps): every 0.1 s of simulated
/// time at 10 kHz, about a millisecond of wall time.
pub const STOP_CHECK_EVERY: usize = 1000;

impl<const N: usize> Prepared<N> {
    /// Runs one controller (see [`Prepared::run_until`]), never interrupted.
    pub fn run(
        &self,
        label: &str,
        config: &ControllerConfig,
        series: Option<&Path>,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<RunResult, SimError> {
        self.run_until(label, config, series, progress, None)
    }

    /// Runs one controller. `series` is the CSV path to write (atomically: a `.tmp` file renamed
    /// at the end; a run that does not complete is renamed to `*.partial.csv`). `progress`
    /// receives the number of steps done, every 10,000 steps. When `stop` becomes true the run
    /// ends within [`STOP_CHECK_EVERY`] steps with [`RunStatus::Interrupted`], and everything it
    /// recorded so far is kept.
    pub fn run_until(
        &self,
        label: &str,
        config: &ControllerConfig,
        series: Option<&Path>,
        progress: &(dyn Fn(u64) + Sync),
        stop: Option<&AtomicBool>,
    ) -> Result<RunResult, SimError> {
        self.run_with(
            label,
            config,
            &RunControl {
                series,
                progress,
                stop,
                ..RunControl::default()
            },
        )
    }

    /// Runs one controller as `control` says (see [`Prepared::run_until`] for the files and the
    /// stop flag). The loop: the controller's step on the last measurement, the saturation
    /// count, then one period of the simulated robot ([`SimRobot::period`]) observed by the
    /// run's recording (metrics, plots, replay motion, series).
    pub fn run_with(
        &self,
        label: &str,
        config: &ControllerConfig,
        control: &RunControl,
    ) -> Result<RunResult, SimError> {
        let (progress, stop) = (control.progress, control.stop);
        let sc = &self.scenario;
        let ts = 1.0 / sc.control_rate;
        let steps = sc.steps();
        // the factory's controller, whose tunable gains an observer may set between two steps
        let mut ctrl = build_tunable(config, &self.robot, ts).map_err(|source| sc.controller_error(label, source))?;
        if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            return Ok(self.not_started(label, config));
        }
        let mut sim = self.sim_robot(None)?;
        let adaptive = ctrl.estimates().is_some();
        let (mut recording, mut series_error) = Recording::new(self, (label, config), control, adaptive);
        let tunes = recording.observer.as_ref().is_some_and(|o| o.tunes());
        let mut torque = Vector::<N>::zeros();
        let mut status = RunStatus::Completed;
        let torque_limit = sc.actuators.torque_limit;
        let mut sat = Saturation::default();
        let start = Instant::now();
        let mut k = 0usize;
        // the measurement of t_0; each period ends with the next one
        let mut meas = sim.measure();
        while k < steps {
            let t = k as f64 * ts;
            if k.is_multiple_of(STOP_CHECK_EVERY) && stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                status = RunStatus::Interrupted { t };
                break;
            }
            let rs = self.table.sample(k);
            let reference = Reference {
                q: rs.q,
                qd: rs.qd,
                qdd: rs.qdd,
                x: rs.x,
                yd: Some(rs.yd),
            };
            if tunes {
                if let Some(o) = recording.observer.as_mut() {
                    // gain changes at the step's boundary, before the controller's step
                    o.tune(k as u64, &mut Gains(&mut *ctrl));
                }
            }
            if let Err(e) = ctrl.step(t, &meas, &reference, &mut torque) {
                status = RunStatus::ControllerError { t, cause: e };
                break;
            }
            if torque.iter().any(|v| v.abs() > torque_limit) {
                sat.torque_steps += 1;
                sat.torque_first_s.get_or_insert(t);
            }
            let ctrl: &dyn Controller<N> = &*ctrl;
            let observe = |sim: &SimRobot<N>, applied: &Vector<N>| {
                recording.observe(&self.robot, k, rs, &meas.q, sim, applied, ctrl)
            };
            match sim.period(t, rs.carrying, &torque, observe) {
                Ok(PeriodEnd::Measured(m)) => meas = m,
                Ok(PeriodEnd::Stopped(s)) => {
                    status = s;
                    break;
                }
                Err(e) => {
                    status = RunStatus::PlantFailure { t, cause: e.into() };
                    break;
                }
            }
            k += 1;
            if k.is_multiple_of(10_000) {
                progress(k as u64);
            }
        }
        progress(k as u64);
        let wall_s = start.elapsed().as_secs_f64();
        let t_end = k as f64 * ts;
        recording.finish_plots(t_end);
        sat.finish(k, &sim);
        let Recording {
            rec,
            writer,
            plots,
            motion,
            kept,
            observer,
            ..
        } = recording;
        if let Some(o) = observer {
            o.finish(k as u64);
        }
        let recorded = rec.finish(t_end);
        let mut series_path = None;
        if let Some(w) = writer {
            match w.finish(status.is_completed()) {
                Ok(p) => series_path = Some(p),
                Err(e) => series_error = Some(e),
            }
        }
        Ok(RunResult {
            label: label.to_string(),
            law: config.law().to_string(),
            status,
            metrics: recorded.metrics,
            steady: recorded.steady,
            estimates: recorded.estimates,
            steps: k as u64,
            t_end,
            wall_s,
            saturation: sat,
            plots,
            series: series_path,
            series_error,
            motion,
            series_data: kept,
        })
    }

    /// The result of a run stopped before its first step.
    fn not_started(&self, label: &str, config: &ControllerConfig) -> RunResult {
        RunResult {
            label: label.to_string(),
            law: config.law().to_string(),
            status: RunStatus::NotStarted,
            metrics: None,
            steady: None,
            estimates: None,
            steps: 0,
            t_end: 0.0,
            wall_s: 0.0,
            saturation: Saturation::default(),
            plots: PlotData::default(),
            series: None,
            series_error: None,
            motion: MotionTrack::new(&self.robot, JointSource::Measured, 0),
            series_data: None,
        }
    }
}

/// The controller's tunable gains, for an observer that sets them ([`StepObserver::tune`]).
struct Gains<'a, const N: usize>(&'a mut dyn TunableController<N>);

impl<const N: usize> GainAccess for Gains<'_, N> {
    fn names(&self) -> &'static [&'static str] {
        self.0.tunable()
    }
    fn gain(&mut self, index: usize) -> Option<&mut [f64]> {
        self.0.gain_mut(index).map(|g| g.as_mut_slice())
    }
}

impl Saturation {
    /// The shares of the `k` steps run, and the speed violations the simulated robot counted.
    fn finish<const N: usize>(&mut self, k: usize, sim: &SimRobot<N>) {
        let steps_done = (k as u64).max(1) as f64;
        self.torque_share = self.torque_steps as f64 / steps_done;
        self.speed_steps = sim.speed_violations;
        self.speed_first_s = sim.first_speed_violation;
        self.speed_share = self.speed_steps as f64 / steps_done;
        if k == 0 {
            self.torque_share = 0.0;
            self.speed_share = 0.0;
        }
    }
}

/// What one simulated run records as it goes, observing each control period before the plant
/// moves ([`SimRobot::period`]): the metrics and estimates ([`TrackingRecorder`]), the
/// divergence check, the plots' envelopes and zoom window, the replay's motion, the series
/// file and the kept series.
struct Recording<const N: usize> {
    rec: TrackingRecorder<N>,
    writer: Option<SeriesWriter>,
    plots: PlotData,
    /// The open buckets of the plots' joint-error and estimate envelopes (handed to `plots`
    /// as each closes, and at the end of the run).
    eq_bucket: OpenBucket<N>,
    theta_bucket: OpenBucket<NPARAM>,
    motion: MotionTrack,
    /// The last (z1 − z0) seconds before the zoom window, for a run that ends before it does.
    ring: VecDeque<(f64, Vector<N>, Vector<N>)>,
    ring_len: usize,
    kept: Option<SeriesData>,
    ts: f64,
    /// The plot buckets', records' and series rows' steps.
    cadence: Cadence,
    zoom: (f64, f64),
    divergence: f64,
    observer: Option<Box<dyn StepObserver>>,
}

impl<const N: usize> Recording<N> {
    /// The recording of the run `label` of `config` on `p`, with its observer if the
    /// telemetry has one (and the series file's creation error, if any: the run goes on
    /// without it).
    fn new(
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
    fn observe(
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
    fn finish_plots(&mut self, t_end: f64) {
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
