//! Running a scenario: preparation (robot, plant, checked reference table), one closed-loop
//! run per controller, and the run's outcome as data.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use pkm_control::{build_tunable, Controller, ControllerConfig, Reference, TunableController};
use pkm_model::Vector;
use serde::{Deserialize, Serialize};

pub use crate::envelope::Envelope;
pub use crate::error::SimError;
use crate::metrics::{EstimateSummary, Metrics};
pub use crate::prepare::{load_robot, reference_key, resolve, Prepared};
use crate::recording::Recording;
use crate::replay::{JointSource, MotionTrack};
use crate::robot::{PeriodEnd, SimRobot};
use crate::series::SeriesError;
pub use crate::status::RunStatus;
use crate::telemetry::{GainAccess, Telemetry};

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
/// [`RunControl::keep_series`]): what the CSV series holds, as flat row-major columns of `dof`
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
