//! Running a scenario: preparation (robot, plant, checked reference table), one closed-loop
//! run per controller, and the run's outcome as data.

use std::collections::VecDeque;
use std::io::Write;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use pkm_control::{build, ControllerConfig, Reference};
use pkm_model::{AnyRobot, Plant, Robot, RobotDescription, Vector, PARAM_NAMES};
use serde::{Deserialize, Serialize};

use crate::metrics::{EstimateSummary, Metrics};
use crate::reference::{ReferenceError, ReferenceTable};
use crate::replay::{JointSource, MotionTrack};
use crate::robot::{PeriodEnd, SimRobot};
use crate::scenario::{RobotSpec, Scenario, TrajectoryConfig};
use crate::trajectory::{parse_csv, Fourier, PickAndPlace, Spline, Trajectory, Waypoints, T2};
use pkm_traj::recorder::{RecorderConfig, TrackingRecorder};

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "kebab-case")]
pub enum RunStatus {
    /// Ran to the end.
    Completed,
    /// The joint error exceeded the divergence threshold.
    Diverged {
        /// Time (s).
        t: f64,
        /// What diverged.
        cause: String,
    },
    /// The plant could not be evaluated (forward model failure, singular mass matrix, NaN).
    PlantFailure {
        /// Time (s).
        t: f64,
        /// Cause.
        cause: String,
    },
    /// The controller returned an error (non-finite input or output, model failure).
    ControllerError {
        /// Time (s).
        t: f64,
        /// Cause.
        cause: String,
    },
    /// Stopped on request (Ctrl-C, SIGTERM, or the caller's stop flag) at time `t`.
    Interrupted {
        /// Time (s).
        t: f64,
    },
    /// The stop request came before the run started: nothing ran.
    NotStarted,
}

impl RunStatus {
    /// True for [`RunStatus::Completed`].
    pub fn is_completed(&self) -> bool {
        matches!(self, RunStatus::Completed)
    }

    /// One-line description.
    pub fn describe(&self) -> String {
        match self {
            RunStatus::Completed => "completed".into(),
            RunStatus::Diverged { t, cause } => format!("diverged at t = {t:.4} s: {cause}"),
            RunStatus::PlantFailure { t, cause } => {
                format!("plant failure at t = {t:.4} s: {cause}")
            }
            RunStatus::ControllerError { t, cause } => {
                format!("controller error at t = {t:.4} s: {cause}")
            }
            RunStatus::Interrupted { t } => format!("interrupted at t = {t:.4} s"),
            RunStatus::NotStarted => "not started (interrupted before it began)".into(),
        }
    }

    /// A short form for a table cell: "diverged at t = 0.0400 s", "interrupted at t = 3.2000 s".
    pub fn short(&self) -> String {
        match self {
            RunStatus::Completed => "completed".into(),
            RunStatus::Diverged { t, .. } => format!("diverged at t = {t:.4} s"),
            RunStatus::PlantFailure { t, .. } => format!("plant failure at t = {t:.4} s"),
            RunStatus::ControllerError { t, .. } => format!("controller error at t = {t:.4} s"),
            RunStatus::Interrupted { t } => format!("interrupted at t = {t:.4} s"),
            RunStatus::NotStarted => "not started (interrupted)".into(),
        }
    }

    /// True for [`RunStatus::Interrupted`] and [`RunStatus::NotStarted`].
    pub fn is_interrupted(&self) -> bool {
        matches!(self, RunStatus::Interrupted { .. } | RunStatus::NotStarted)
    }
}

/// Errors of a scenario run. [`SimError::is_input`] tells bad input (exit code 2: nothing ran)
/// from a failure while running or writing (exit code 1).
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The robot could not be loaded.
    #[error("robot: {0}")]
    Robot(#[from] pkm_model::ModelError),
    /// A scenario value is invalid (with file, line and key when known).
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// A controller's gains are invalid.
    #[error("controller `{label}`: {source}")]
    Controller {
        /// Label.
        label: String,
        /// Cause.
        source: pkm_control::ConfigError,
    },
    /// The trajectory was rejected.
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    /// The trajectory definition is unusable.
    #[error("trajectory: {0}")]
    Trajectory(String),
    /// A run option is invalid (`--controller`, `--duration`, an output directory).
    #[error("{0}")]
    Options(String),
    /// A file could not be read (input) — a missing CSV trajectory, an unreadable robot file.
    #[error("{path}: {message}")]
    Read {
        /// Path.
        path: String,
        /// The OS error, in words.
        message: String,
    },
    /// Writing results failed (disk full, permission lost): the runs happened, some files were
    /// not written. `kept` lists what is on disk and readable.
    #[error("{}", describe_write_failure(failures, kept))]
    Write {
        /// `(path, OS error in words)` for every failed write.
        failures: Vec<(String, String)>,
        /// Files written and readable.
        kept: Vec<String>,
    },
}

fn describe_write_failure(failures: &[(String, String)], kept: &[String]) -> String {
    let f: Vec<String> = failures.iter().map(|(p, m)| format!("{p}: {m}")).collect();
    let k = if kept.is_empty() {
        "nothing".to_string()
    } else {
        kept.join(", ")
    };
    format!("could not write {} (kept: {k})", f.join("; "))
}

impl SimError {
    /// True for bad input (arguments, files, values): nothing was run. False for a failure
    /// while writing results.
    pub fn is_input(&self) -> bool {
        !matches!(self, SimError::Write { .. })
    }

    /// A write failure of one file.
    pub fn write(path: &Path, e: &std::io::Error) -> Self {
        SimError::Write {
            failures: vec![(path.display().to_string(), e.to_string())],
            kept: Vec::new(),
        }
    }
}

/// A min/max envelope of signals over fixed time buckets: what a plot needs to draw a trace
/// without aliasing (every extreme of every control step is kept, whatever the plot's width).
/// Stored flat (`width` values per bucket) so that filling it does not allocate once its
/// capacity is reserved.
#[derive(Clone, Debug, Default)]
pub struct Envelope {
    width: usize,
    t: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    open: bool,
}

impl Envelope {
    /// An empty envelope of `width` signals with room for `buckets` buckets.
    pub fn with_capacity(width: usize, buckets: usize) -> Self {
        Self {
            width,
            t: Vec::with_capacity(buckets),
            min: Vec::with_capacity(buckets * width),
            max: Vec::with_capacity(buckets * width),
            open: false,
        }
    }

    /// Adds a sample into the bucket that starts at `bucket_t` (a new bucket when it differs
    /// from the current one's start).
    #[inline]
    pub fn push(&mut self, bucket_t: f64, v: impl Iterator<Item = f64>) {
        let w = self.width;
        if self.open && self.t.last() == Some(&bucket_t) {
            let base = self.min.len() - w;
            for (i, x) in v.take(w).enumerate() {
                let (lo, hi) = (&mut self.min[base + i], &mut self.max[base + i]);
                *lo = lo.min(x);
                *hi = hi.max(x);
            }
        } else {
            self.open = true;
            self.t.push(bucket_t);
            let before = self.min.len();
            for x in v.take(w) {
                self.min.push(x);
                self.max.push(x);
            }
            // a short iterator still fills the bucket's row
            while self.min.len() < before + w {
                self.min.push(f64::NAN);
                self.max.push(f64::NAN);
            }
        }
    }

    /// Number of buckets.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True if there is no bucket.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Number of signals.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Start times of the buckets (s).
    pub fn times(&self) -> &[f64] {
        &self.t
    }

    /// `(min, max)` of signal `j` over bucket `b`.
    pub fn get(&self, b: usize, j: usize) -> (f64, f64) {
        (self.min[b * self.width + j], self.max[b * self.width + j])
    }

    /// Signal `j` as `(t, min, max)` columns.
    pub fn signal(&self, j: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let lo = (0..self.len()).map(|b| self.get(b, j).0).collect();
        let hi = (0..self.len()).map(|b| self.get(b, j).1).collect();
        (self.t.clone(), lo, hi)
    }
}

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
    fn with_capacity(dof: usize, rows: usize, adaptive: bool) -> Self {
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
    pub series_error: Option<String>,
    /// The motion at 100 Hz for the 3D replay (measured joints).
    pub motion: MotionTrack,
    /// The series at the record rate, when asked with [`RunControl::keep_series`].
    pub series_data: Option<SeriesData>,
}

/// Everything a run needs, shared by all controllers of a scenario.
pub struct Prepared<const N: usize> {
    /// The robot (the controllers' description).
    pub robot: Robot<N>,
    /// The checked reference.
    pub table: Arc<ReferenceTable<N>>,
    /// The plant (with its payload).
    pub plant: Plant<N>,
    /// The plant without payload (pick-and-place), if relevant.
    pub plant_unloaded: Option<Plant<N>>,
    /// The scenario.
    pub scenario: Scenario,
    /// The trajectory's period (s), if it is periodic.
    pub period: Option<f64>,
    /// Times (s) at which the payload is picked (`true`) or dropped (`false`).
    pub payload_events: Vec<(f64, bool)>,
}

/// What the reference table of a scenario depends on (robot, trajectory, control rate, number
/// of steps, trajectory checks and the torque limit they use), as a string: two scenarios with
/// the same key can share one table ([`Prepared::with_reference`]).
pub fn reference_key(sc: &Scenario) -> String {
    let mut checks = sc.checks;
    checks.torque_limit = checks.torque_limit.min(sc.actuators.torque_limit);
    serde_json::json!({
        "robot": sc.robot,
        "trajectory": sc.trajectory,
        "control_rate": sc.control_rate,
        "steps": sc.steps().max(1),
        "checks": checks,
    })
    .to_string()
}

/// How often the run loop looks at the stop flag (control steps): every 0.1 s of simulated
/// time at 10 kHz, about a millisecond of wall time.
pub const STOP_CHECK_EVERY: usize = 1000;

/// Resolves a path relative to the scenario's directory.
pub fn resolve(base: Option<&Path>, p: &str) -> PathBuf {
    crate::scenario::resolve_path(base, p)
}

/// Loads the scenario's robot: a built-in, an inline description, or a robot file (relative
/// to the scenario's directory).
pub fn load_robot(sc: &Scenario, base: Option<&Path>) -> Result<AnyRobot, SimError> {
    let desc = match &sc.robot {
        RobotSpec::Inline(d) => (**d).clone(),
        RobotSpec::Named(name) => match RobotDescription::builtin(name) {
            Some(d) => d,
            None => match sc.resolved(base)?.robot {
                RobotSpec::Inline(d) => *d,
                RobotSpec::Named(_) => unreachable!("resolved() inlines robot files"),
            },
        },
    };
    let origin = sc.robot.to_string();
    Ok(AnyRobot::from_description(desc).map_err(|e| e.in_file(&origin))?)
}

fn build_trajectory<const N: usize>(sc: &Scenario, base: Option<&Path>) -> Result<Box<dyn Trajectory<N>>, SimError> {
    Ok(match &sc.trajectory {
        TrajectoryConfig::T2 {
            a,
            b,
            c,
            z0,
            alpha_amp_deg,
            frequency_hz,
            ramp,
        } => Box::new(T2 {
            a: *a,
            b: *b,
            c: *c,
            z0: *z0,
            alpha_amp: alpha_amp_deg.to_radians(),
            omega: 2.0 * std::f64::consts::PI * frequency_hz,
            ramp: *ramp,
        }),
        TrajectoryConfig::PickAndPlace {
            centre,
            travel,
            height,
            turn_deg,
            travel_time,
            dwell,
        } => Box::new(PickAndPlace {
            centre: *centre,
            travel: *travel,
            height: *height,
            turn: turn_deg.to_radians(),
            travel_time: *travel_time,
            dwell: *dwell,
            ..PickAndPlace::default()
        }),
        TrajectoryConfig::Waypoints { times, poses } => {
            let ps = poses.iter().map(|p| Vector::<N>::from_column_slice(p)).collect();
            Box::new(Waypoints::new(times.clone(), ps).map_err(|e| SimError::Trajectory(e.to_string()))?)
        }
        TrajectoryConfig::Spline { times, poses } => {
            let ps = poses.iter().map(|p| Vector::<N>::from_column_slice(p)).collect();
            Box::new(Spline::new(times.clone(), ps).map_err(|e| SimError::Trajectory(e.to_string()))?)
        }
        TrajectoryConfig::Csv { path } => {
            let p = resolve(base, path);
            let text = std::fs::read_to_string(&p).map_err(|e| SimError::Read {
                path: p.display().to_string(),
                message: e.to_string(),
            })?;
            Box::new(parse_csv::<N>(&text, &p.display().to_string()).map_err(|e| SimError::Trajectory(e.to_string()))?)
        }
        TrajectoryConfig::Fourier {
            period,
            ramp,
            centre,
            sin,
            cos,
        } => {
            let pose = |key: String, v: &Vec<f64>| {
                if v.len() == N {
                    Ok(Vector::<N>::from_column_slice(v))
                } else {
                    Err(SimError::Trajectory(format!(
                        "{key} has {} values, the robot needs {N}",
                        v.len()
                    )))
                }
            };
            let list = |key: &str, vs: &[Vec<f64>]| -> Result<Vec<Vector<N>>, SimError> {
                vs.iter()
                    .enumerate()
                    .map(|(l, v)| pose(format!("trajectory.{key}[{l}] (harmonic {})", l + 1), v))
                    .collect()
            };
            let c = pose("trajectory.centre".into(), centre)?;
            let f = Fourier::new(c, *period, *ramp, list("sin", sin)?, list("cos", cos)?);
            Box::new(f.map_err(|e| SimError::Trajectory(e.to_string()))?)
        }
    })
}

impl<const N: usize> Prepared<N> {
    /// The tracking recorder of one run recorded every `record_every` control steps, as every
    /// loop on this scenario records it (the simulator, `pkm rt`, the plant server): the
    /// scenario's metric window (default the whole run) and steady window, and for an adaptive
    /// law the history of the `adapted` parameters ([`ControllerConfig::adapted`]; `None`
    /// without estimates), averaged over one trajectory period (1 s when the trajectory has
    /// none). The forward model starts from the reference's first pose.
    pub fn recorder(&self, adapted: Option<[bool; 4]>, record_every: u64) -> TrackingRecorder<N> {
        let sc = &self.scenario;
        TrackingRecorder::new(
            RecorderConfig::for_run(
                sc.metrics.window.map(|[a, b]| (a, b)).unwrap_or((0.0, sc.duration)),
                sc.metrics.steady_window.map(|[a, b]| (a, b)),
                record_every,
                self.table.steps as u64,
                adapted,
            )
            .with_period(self.period.unwrap_or(1.0)),
            self.table.sample(0).x,
        )
    }

    /// The scenario's simulated robot, at rest at the reference's first sample: the one place
    /// it is built, for every loop that drives it (the simulator, the plant server, the
    /// in-process plant, the FMU, Python's `Plant`). `delay_samples` overrides the scenario's
    /// computation delay (the plant server uses 0: over a network the delay is real). A
    /// setting out of range (a scenario changed after it was prepared) is the scenario's
    /// located error.
    pub fn sim_robot(&self, delay_samples: Option<usize>) -> Result<SimRobot<N>, crate::scenario::ScenarioError> {
        let sc = &self.scenario;
        let r0 = self.table.sample(0);
        let mut actuators = sc.actuators;
        if let Some(d) = delay_samples {
            actuators.delay_samples = d;
        }
        SimRobot::new(
            self.plant.clone(),
            self.plant_unloaded.clone(),
            r0.q,
            r0.x,
            self.table.ts,
            sc.sensors,
            actuators,
            sc.integrator,
            &sc.plant.disturbance,
            sc.seed,
        )
        .map_err(|e| sc.located(e))
    }

    /// Builds the plant and the checked reference table, and validates every controller.
    pub fn new(robot: Robot<N>, sc: &Scenario, base: Option<&Path>) -> Result<Self, SimError> {
        Self::with_reference(robot, sc, base, None)
    }

    /// As [`Prepared::new`], reusing `table` when given instead of building the reference
    /// table again: many runs of a study share one trajectory. The caller vouches that `table`
    /// was built for a scenario with the same [`reference_key`] as `sc` (the table is the part
    /// of the preparation that costs time and memory: 7.7 MB for T2 at 10 kHz).
    pub fn with_reference(
        robot: Robot<N>,
        sc: &Scenario,
        base: Option<&Path>,
        table: Option<Arc<ReferenceTable<N>>>,
    ) -> Result<Self, SimError> {
        // a scenario built in code gets the same checks as one read from a file
        sc.validate().map_err(|e| sc.located(e))?;
        let ts = 1.0 / sc.control_rate;
        for (label, c) in &sc.controllers {
            build(c, &robot, ts).map_err(|source| sc.controller_error(label, source))?;
        }
        sc.validate_for_dof(N)?;
        let model = sc.plant.model();
        let plant = Plant::new(&robot, &model)?;
        let traj = build_trajectory::<N>(sc, base)?;
        let plant_unloaded = if traj.carrying(0.0).is_some() {
            let mut m = model;
            m.payload = pkm_model::Payload::default();
            Some(Plant::new(&robot, &m)?)
        } else {
            None
        };
        let mut checks = sc.checks;
        checks.torque_limit = checks.torque_limit.min(sc.actuators.torque_limit);
        let steps = sc.steps().max(1);
        let table = match table {
            Some(t) => t,
            None => Arc::new(ReferenceTable::build(&robot, traj.as_ref(), ts, steps, &checks)?),
        };
        let mut payload_events = Vec::new();
        if plant_unloaded.is_some() {
            let mut prev = table.sample(0).carrying;
            for k in 1..steps {
                let c = table.sample(k).carrying;
                if c != prev {
                    payload_events.push((k as f64 * ts, c));
                    prev = c;
                }
            }
        }
        Ok(Self {
            robot,
            table,
            plant,
            plant_unloaded,
            scenario: sc.clone(),
            period: traj.periodicity().map(|(_, p)| p),
            payload_events,
        })
    }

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
    /// stop flag).
    pub fn run_with(
        &self,
        label: &str,
        config: &ControllerConfig,
        control: &RunControl,
    ) -> Result<RunResult, SimError> {
        let (series, progress, stop) = (control.series, control.progress, control.stop);
        let sc = &self.scenario;
        let ts = 1.0 / sc.control_rate;
        let steps = sc.steps();
        let mut ctrl = build(config, &self.robot, ts).map_err(|source| sc.controller_error(label, source))?;
        if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            return Ok(RunResult {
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
            });
        }
        let mut sim = self.sim_robot(None)?;
        let rec_every = sc.record_every();
        let bucket_every = ((sc.control_rate / 100.0).round() as usize).max(1);
        // the series rows are a subset of the record steps (or every step with full_rate), so
        // that the forward model is evaluated at the same steps whatever the series' rate
        let log_every = if sc.outputs.full_rate {
            1
        } else {
            rec_every * control.series_stride.max(1)
        };
        let adaptive = ctrl.estimates().is_some();
        // the metrics, the estimates' history and the forward model of the measured joints,
        // as every loop that runs a controller records them
        let mut rec = self.recorder(adaptive.then(|| config.adapted()), rec_every as u64);
        let mut writer = None;
        let mut series_error = None;
        if let Some(p) = series.filter(|_| sc.outputs.csv) {
            match SeriesWriter::create(p, csv_header::<N>(adaptive)) {
                Ok(w) => writer = Some(w),
                Err(e) => series_error = Some(e),
            }
        }
        let buckets = steps / bucket_every + 2;
        let mut plots = PlotData {
            slow_eq: Envelope::with_capacity(N, buckets),
            slow_theta: Envelope::with_capacity(if adaptive { 4 } else { 0 }, if adaptive { buckets } else { 0 }),
            ..PlotData::default()
        };
        let mut motion = MotionTrack::new(&self.robot, JointSource::Measured, steps / bucket_every + 1);
        let (z0, z1) = (sc.outputs.zoom[0], sc.outputs.zoom[1]);
        // the last (z1 − z0) seconds, for a run that ends before the zoom window does
        let ring_len = (((z1 - z0) * sc.metrics.record_rate).ceil() as usize + 1).min(1 << 22);
        let mut ring: VecDeque<(f64, Vector<N>, Vector<N>)> = VecDeque::with_capacity(ring_len);
        let recorded = steps / rec_every + 1;
        let mut kept = control
            .keep_series
            .then(|| SeriesData::with_capacity(N, recorded, adaptive));
        let mut torque = Vector::<N>::zeros();
        let mut status = RunStatus::Completed;
        let div = sc.metrics.divergence_joint_error;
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
            if let Err(e) = ctrl.step(t, &meas, &reference, &mut torque) {
                status = RunStatus::ControllerError {
                    t,
                    cause: e.to_string(),
                };
                break;
            }
            if torque.iter().any(|v| v.abs() > torque_limit) {
                sat.torque_steps += 1;
                sat.torque_first_s.get_or_insert(t);
            }
            let ctrl = &*ctrl;
            let observe = |sim: &SimRobot<N>, applied: &Vector<N>| -> ControlFlow<RunStatus> {
                rec.control_step(t, applied);
                if let Some((j, e)) = sim.joint_error_beyond(&rs.q, div) {
                    return ControlFlow::Break(RunStatus::Diverged {
                        t,
                        cause: format!("joint {} error {e:.4} rad exceeds {div} rad", j + 1),
                    });
                }
                let eq = meas.q - rs.q;
                let bucket_t = (k - k % bucket_every) as f64 * ts;
                plots.slow_eq.push(bucket_t, eq.iter().map(|v| v.to_degrees()));
                let theta = ctrl.estimates();
                if let Some(th) = &theta {
                    plots.slow_theta.push(bucket_t, th.iter().copied());
                }
                let record = k.is_multiple_of(rec_every);
                let log = writer.is_some() && k.is_multiple_of(log_every);
                if !(record || log || k.is_multiple_of(bucket_every)) {
                    return ControlFlow::Continue(());
                }
                let xm = match rec.measured_pose(&self.robot, &meas.q) {
                    Ok(x) => x,
                    Err(e) => {
                        return ControlFlow::Break(RunStatus::PlantFailure {
                            t,
                            cause: format!("forward model of the measured joints: {e}"),
                        })
                    }
                };
                let ex = xm - rs.x;
                let xt = sim.true_pose();
                let ext = xt - rs.x;
                if record {
                    if let Some(d) = kept.as_mut() {
                        d.t.push(t);
                        d.q_des.extend(rs.q.iter());
                        d.q.extend(meas.q.iter());
                        d.x_des.extend(rs.x.iter());
                        d.x.extend(xm.iter());
                        d.tau.extend(applied.iter());
                        if let (Some(v), Some(th)) = (d.theta.as_mut(), &theta) {
                            v.extend(th.iter());
                        }
                    }
                    rec.record_errors(t, &ex, Some(&ext), &eq, applied, theta);
                    let ex_disp = Vector::<N>::from_fn(|i, _| if i < 3 { ex[i] * 1e3 } else { ex[i].to_degrees() });
                    if t >= z0 - 1e-12 && t <= z1 + 1e-12 {
                        plots.zoom_t.push(t);
                        plots.zoom_ex.push(ex_disp.iter().copied().collect());
                        plots.zoom_tau.push(applied.iter().copied().collect());
                    } else if t < z0 {
                        if ring.len() == ring_len {
                            ring.pop_front();
                        }
                        ring.push_back((t, ex_disp, *applied));
                    }
                }
                if k.is_multiple_of(bucket_every) {
                    motion.push(t, &rs.x, Some(&xt), &xm, &meas.q, applied);
                }
                if log {
                    if let Some(w) = writer.as_mut() {
                        let sv = ctrl.sliding_variable();
                        w.row(|row| {
                            row.push(t);
                            for v in [&rs.q, &meas.q, &eq, &rs.x, &xm, &ex, applied] {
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
                ControlFlow::Continue(())
            };
            match sim.period(t, rs.carrying, &torque, observe) {
                Ok(PeriodEnd::Measured(m)) => meas = m,
                Ok(PeriodEnd::Stopped(s)) => {
                    status = s;
                    break;
                }
                Err(e) => {
                    status = RunStatus::PlantFailure {
                        t,
                        cause: e.to_string(),
                    };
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
        // the zoom window was not reached to its end: show the last seconds of the run instead
        if t_end < z1 - ts {
            let mut last: Vec<(f64, Vec<f64>, Vec<f64>)> = ring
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
        let steps_done = (k as u64).max(1) as f64;
        sat.torque_share = sat.torque_steps as f64 / steps_done;
        sat.speed_steps = sim.speed_violations;
        sat.speed_first_s = sim.first_speed_violation;
        sat.speed_share = sat.speed_steps as f64 / steps_done;
        if k == 0 {
            sat.torque_share = 0.0;
            sat.speed_share = 0.0;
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
}

fn csv_header<const N: usize>(adaptive: bool) -> String {
    let mut cols = vec!["t".to_string()];
    let pose = ["x", "y", "z", "alpha"];
    for p in ["qd", "q", "eq"] {
        for i in 1..=N {
            cols.push(format!("{p}{i}"));
        }
    }
    for p in ["Xd_", "X_", "eX_"] {
        for c in pose.iter().take(N) {
            cols.push(format!("{p}{c}"));
        }
    }
    for i in 1..=N {
        cols.push(format!("tau{i}"));
    }
    if adaptive {
        for n in PARAM_NAMES {
            cols.push(format!("theta_{n}"));
        }
    }
    for i in 1..=N {
        cols.push(format!("s{i}"));
    }
    cols.join(",")
}

/// Streams a run's series to its CSV file from a second thread: the run loop only copies
/// numbers into a batch; formatting (ryu, shortest round-trip decimals) and writing happen on
/// the writer thread. The file is written under a `.tmp` name and renamed at the end (to
/// `*.partial.csv` for a run that did not complete, or whose file could not be written
/// completely); no `.tmp` file is left behind.
struct SeriesWriter {
    tx: Option<std::sync::mpsc::SyncSender<Vec<f64>>>,
    handle: Option<std::thread::JoinHandle<std::io::Result<()>>>,
    batch: Vec<f64>,
    cols: usize,
    tmp: PathBuf,
    fin: PathBuf,
}

const BATCH_ROWS: usize = 2048;

impl SeriesWriter {
    fn create(path: &Path, header: String) -> Result<Self, String> {
        let tmp = path.with_extension("csv.tmp");
        let f = std::fs::File::create(&tmp).map_err(|e| {
            format!(
                "{}: {} (no series written)",
                tmp.display(),
                crate::scenario::io_words(&e)
            )
        })?;
        let cols = header.split(',').count();
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<f64>>(4);
        let handle = std::thread::spawn(move || -> std::io::Result<()> {
            let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
            w.write_all(header.as_bytes())?;
            w.write_all(b"\n")?;
            let mut buf = ryu::Buffer::new();
            for batch in rx {
                for row in batch.chunks(cols) {
                    for (i, v) in row.iter().enumerate() {
                        if i > 0 {
                            w.write_all(b",")?;
                        }
                        if v.is_finite() {
                            w.write_all(buf.format_finite(*v).as_bytes())?;
                        } else if !v.is_nan() {
                            w.write_all(if *v > 0.0 { b"inf" } else { b"-inf" })?;
                        }
                    }
                    w.write_all(b"\n")?;
                }
            }
            w.flush()
        });
        Ok(Self {
            tx: Some(tx),
            handle: Some(handle),
            batch: Vec::with_capacity(cols * BATCH_ROWS),
            cols,
            tmp,
            fin: path.to_path_buf(),
        })
    }

    /// Appends one row (`fill` pushes exactly one value per column; NaN = empty cell).
    #[inline]
    fn row(&mut self, fill: impl FnOnce(&mut Vec<f64>)) {
        let before = self.batch.len();
        fill(&mut self.batch);
        debug_assert_eq!(self.batch.len() - before, self.cols);
        if self.batch.len() >= self.cols * BATCH_ROWS {
            let full = std::mem::replace(&mut self.batch, Vec::with_capacity(self.cols * BATCH_ROWS));
            if let Some(tx) = &self.tx {
                // a send error means the writer thread stopped; `finish` reports its error
                let _ = tx.send(full);
            }
        }
    }

    /// Flushes, joins the writer and renames the file (`*.partial.csv` for an unfinished run
    /// or a failed write). The error says what failed, in words, and what was kept.
    fn finish(mut self, completed: bool) -> Result<PathBuf, String> {
        if let Some(tx) = self.tx.take() {
            let rest = std::mem::take(&mut self.batch);
            if !rest.is_empty() {
                let _ = tx.send(rest);
            }
        }
        let written = match self.handle.take().map(|h| h.join()) {
            Some(Ok(Ok(()))) | None => Ok(()),
            Some(Ok(Err(e))) => Err(crate::scenario::io_words(&e)),
            Some(Err(_)) => Err("the series writer thread stopped unexpectedly".to_string()),
        };
        let dest = if completed && written.is_ok() {
            self.fin.clone()
        } else {
            self.fin.with_extension("partial.csv")
        };
        let renamed = std::fs::rename(&self.tmp, &dest).map_err(|e| crate::scenario::io_words(&e));
        match (written, renamed) {
            (Ok(()), Ok(())) => Ok(dest),
            (Err(w), Ok(())) => Err(format!(
                "{}: {w} (kept the rows written before the failure in {})",
                self.fin.display(),
                dest.display()
            )),
            (w, Err(r)) => {
                let _ = std::fs::remove_file(&self.tmp);
                Err(format!(
                    "{}: {}{r} (no series kept)",
                    dest.display(),
                    w.err().map(|w| format!("{w}; then ")).unwrap_or_default()
                ))
            }
        }
    }
}
