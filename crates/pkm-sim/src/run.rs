//! Running a scenario: preparation (robot, plant, checked reference table), one closed-loop
//! run per controller, and the run's outcome as data.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use pkm_control::{build, ControllerConfig, Reference};
use pkm_model::{AnyRobot, Plant, Robot, Theta, Vector, PARAM_NAMES};
use serde::{Deserialize, Serialize};

use crate::metrics::{Metrics, MetricsAccumulator};
use crate::reference::{ReferenceError, ReferenceTable};
use crate::robot::SimRobot;
use crate::scenario::{Scenario, TrajectoryConfig};
use crate::trajectory::{parse_csv, PickAndPlace, Trajectory, Waypoints, T2};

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
        }
    }
}

/// Errors before any run starts.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The robot could not be loaded.
    #[error("robot: {0}")]
    Robot(#[from] pkm_model::ModelError),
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
    /// I/O.
    #[error("{path}: {message}")]
    Io {
        /// Path.
        path: String,
        /// Message.
        message: String,
    },
    /// Other.
    #[error("{0}")]
    Other(String),
}

/// Signals kept in memory for the plots (small: zoom window at the record rate, the rest at
/// 100 Hz).
#[derive(Clone, Debug, Default)]
pub struct PlotData {
    /// Times of the zoomed samples.
    pub zoom_t: Vec<f64>,
    /// Pose errors (measured) in the zoom window: mm for x, y, z; deg for α.
    pub zoom_ex: Vec<Vec<f64>>,
    /// Torques in the zoom window (N·m).
    pub zoom_tau: Vec<Vec<f64>>,
    /// Times of the 100 Hz samples.
    pub slow_t: Vec<f64>,
    /// Joint errors at 100 Hz (deg).
    pub slow_eq: Vec<Vec<f64>>,
    /// Estimates at 100 Hz (adaptive laws).
    pub slow_theta: Vec<Vec<f64>>,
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
    /// Metrics (over what ran).
    pub metrics: Metrics,
    /// The same metrics over the scenario's steady window, if it has one.
    pub steady: Option<Metrics>,
    /// Control steps done.
    pub steps: u64,
    /// Wall-clock time of the run loop (s).
    pub wall_s: f64,
    /// Samples with a joint over the speed limit, and the first time.
    pub speed_violations: (u64, Option<f64>),
    /// Plot signals.
    pub plots: PlotData,
    /// Time series file written, if any.
    pub series: Option<PathBuf>,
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
}

/// Resolves a path relative to the scenario's directory.
pub fn resolve(base: Option<&Path>, p: &str) -> PathBuf {
    let pb = PathBuf::from(p);
    match base {
        Some(b) if pb.is_relative() => b.join(pb),
        _ => pb,
    }
}

/// Loads the scenario's robot.
pub fn load_robot(sc: &Scenario, base: Option<&Path>) -> Result<AnyRobot, SimError> {
    let spec = if pkm_model::RobotDescription::builtin(&sc.robot).is_some() {
        sc.robot.clone()
    } else {
        resolve(base, &sc.robot).display().to_string()
    };
    Ok(crate::robot_file::load(&spec)?)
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
            let mut ps = Vec::new();
            for (i, p) in poses.iter().enumerate() {
                if p.len() != N {
                    return Err(SimError::Trajectory(format!(
                        "trajectory.poses[{i}] has {} values, the robot needs {N}",
                        p.len()
                    )));
                }
                ps.push(Vector::<N>::from_column_slice(p));
            }
            Box::new(Waypoints::new(times.clone(), ps).map_err(|e| SimError::Trajectory(e.to_string()))?)
        }
        TrajectoryConfig::Csv { path } => {
            let p = resolve(base, path);
            let text = std::fs::read_to_string(&p).map_err(|e| SimError::Io {
                path: p.display().to_string(),
                message: e.to_string(),
            })?;
            Box::new(parse_csv::<N>(&text, &p.display().to_string()).map_err(|e| SimError::Trajectory(e.to_string()))?)
        }
    })
}

impl<const N: usize> Prepared<N> {
    /// Builds the plant and the checked reference table, and validates every controller.
    pub fn new(robot: Robot<N>, sc: &Scenario, base: Option<&Path>) -> Result<Self, SimError> {
        let ts = 1.0 / sc.control_rate;
        for (label, c) in &sc.controllers {
            build(c, &robot, ts).map_err(|source| SimError::Controller {
                label: label.clone(),
                source,
            })?;
        }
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
        let table = ReferenceTable::build(&robot, traj.as_ref(), ts, sc.steps().max(1), &checks)?;
        Ok(Self {
            robot,
            table: Arc::new(table),
            plant,
            plant_unloaded,
            scenario: sc.clone(),
        })
    }

    /// Runs one controller. `series` is the CSV path to write (atomically: a `.tmp` file renamed
    /// at the end; a run that does not complete is renamed to `*.partial.csv`). `progress`
    /// receives the number of steps done, every 10,000 steps.
    pub fn run(
        &self,
        label: &str,
        config: &ControllerConfig,
        series: Option<&Path>,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<RunResult, SimError> {
        let sc = &self.scenario;
        let ts = 1.0 / sc.control_rate;
        let steps = sc.steps();
        let mut ctrl = build(config, &self.robot, ts).map_err(|source| SimError::Controller {
            label: label.to_string(),
            source,
        })?;
        let r0 = self.table.sample(0);
        let mut sim = SimRobot::new(
            self.plant.clone(),
            self.plant_unloaded.clone(),
            r0.q,
            r0.x,
            ts,
            sc.sensors,
            sc.actuators,
            sc.integrator,
            &sc.plant.disturbance,
            sc.seed,
        );
        let window = sc.metrics.window.map(|[a, b]| (a, b)).unwrap_or((0.0, sc.duration));
        let mut acc = MetricsAccumulator::<N>::new(window);
        let mut steady = sc
            .metrics
            .steady_window
            .map(|[a, b]| MetricsAccumulator::<N>::new((a, b)));
        let rec_every = ((sc.control_rate / sc.metrics.record_rate).round() as usize).max(1);
        let slow_every = ((sc.control_rate / 100.0).round() as usize).max(1);
        let log_every = if sc.outputs.full_rate { 1 } else { rec_every };
        let adaptive = ctrl.estimates().is_some();
        let mut writer = match series {
            Some(p) if sc.outputs.csv => Some(SeriesWriter::create(p, csv_header::<N>(adaptive))?),
            _ => None,
        };
        let mut plots = PlotData::default();
        let mut theta_t: Vec<f64> = Vec::new();
        let mut theta_h: Vec<Theta> = Vec::new();
        let mut x_meas_guess = r0.x;
        let mut torque = Vector::<N>::zeros();
        let mut status = RunStatus::Completed;
        let (z0, z1) = (sc.outputs.zoom[0], sc.outputs.zoom[1]);
        let div = sc.metrics.divergence_joint_error;
        let start = Instant::now();
        let mut k = 0usize;
        while k < steps {
            let t = k as f64 * ts;
            let rs = self.table.sample(k);
            let reference = Reference {
                q: rs.q,
                qd: rs.qd,
                qdd: rs.qdd,
                x: rs.x,
                yd: Some(rs.yd),
            };
            sim.set_carrying(rs.carrying);
            let meas = sim.measure();
            if let Err(e) = ctrl.step(t, &meas, &reference, &mut torque) {
                status = RunStatus::ControllerError {
                    t,
                    cause: e.to_string(),
                };
                break;
            }
            let applied = sim.command(&torque);
            acc.control_step(t, &applied);
            if let Some(s) = steady.as_mut() {
                s.control_step(t, &applied);
            }
            let eq_true = sim.q - rs.q;
            if eq_true.amax() > div {
                let j = eq_true.iamax();
                status = RunStatus::Diverged {
                    t,
                    cause: format!("joint {} error {:.4} rad exceeds {div} rad", j + 1, eq_true[j]),
                };
                break;
            }
            let record = k.is_multiple_of(rec_every);
            let log = writer.is_some() && k.is_multiple_of(log_every);
            if record || log {
                let xm = match self.robot.fk(&meas.q, &x_meas_guess) {
                    Ok(s) => s.x,
                    Err(e) => {
                        status = RunStatus::PlantFailure {
                            t,
                            cause: format!("forward model of the measured joints: {e}"),
                        };
                        break;
                    }
                };
                x_meas_guess = xm;
                let ex = xm - rs.x;
                let xt = sim.true_pose();
                let ext = xt - rs.x;
                let eq = meas.q - rs.q;
                if record {
                    acc.record(t, &ex, &ext, &eq, &applied);
                    if let Some(s) = steady.as_mut() {
                        s.record(t, &ex, &ext, &eq, &applied);
                    }
                    if t >= z0 - 1e-12 && t <= z1 + 1e-12 {
                        plots.zoom_t.push(t);
                        plots.zoom_ex.push(
                            (0..N)
                                .map(|i| if i < 3 { ex[i] * 1e3 } else { ex[i].to_degrees() })
                                .collect(),
                        );
                        plots.zoom_tau.push(applied.iter().copied().collect());
                    }
                    if let Some(th) = ctrl.estimates() {
                        theta_t.push(t);
                        theta_h.push(th);
                    }
                }
                if k.is_multiple_of(slow_every) {
                    plots.slow_t.push(t);
                    plots.slow_eq.push(eq.iter().map(|v| v.to_degrees()).collect());
                    if let Some(th) = ctrl.estimates() {
                        plots.slow_theta.push(th.iter().copied().collect());
                    }
                }
                if log {
                    if let Some(w) = writer.as_mut() {
                        let theta = ctrl.estimates();
                        let sv = ctrl.sliding_variable();
                        w.row(|row| {
                            row.push(t);
                            for v in [&rs.q, &meas.q, &eq, &rs.x, &xm, &ex, &applied] {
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
            }
            if let Err(e) = sim.advance(t) {
                status = RunStatus::PlantFailure {
                    t,
                    cause: e.to_string(),
                };
                break;
            }
            k += 1;
            if k.is_multiple_of(10_000) {
                progress(k as u64);
            }
        }
        progress(k as u64);
        let wall_s = start.elapsed().as_secs_f64();
        let adapted = adapted_mask(config);
        let metrics = acc.finish(if adaptive {
            Some((&theta_t, &theta_h, adapted))
        } else {
            None
        });
        let mut series_path = None;
        if let Some(w) = writer {
            series_path = Some(w.finish(status.is_completed())?);
        }
        Ok(RunResult {
            label: label.to_string(),
            law: config.law().to_string(),
            status,
            metrics,
            steady: steady.map(|s| s.finish(None)),
            steps: k as u64,
            wall_s,
            speed_violations: (sim.speed_violations, sim.first_speed_violation),
            plots,
            series: series_path,
        })
    }
}

fn adapted_mask(c: &ControllerConfig) -> [bool; 4] {
    c.adapted()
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
/// the writer thread. The file is written under a `.tmp` name and renamed at the end.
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
    fn create(path: &Path, header: String) -> Result<Self, SimError> {
        let tmp = path.with_extension("csv.tmp");
        let f = std::fs::File::create(&tmp).map_err(|e| SimError::Io {
            path: tmp.display().to_string(),
            message: e.to_string(),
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

    /// Flushes, joins the writer and renames the file (`*.partial.csv` for an unfinished run).
    fn finish(mut self, completed: bool) -> Result<PathBuf, SimError> {
        if let Some(tx) = self.tx.take() {
            let rest = std::mem::take(&mut self.batch);
            if !rest.is_empty() {
                let _ = tx.send(rest);
            }
        }
        let io = |p: &Path, m: String| SimError::Io {
            path: p.display().to_string(),
            message: m,
        };
        match self.handle.take().map(|h| h.join()) {
            Some(Ok(Ok(()))) | None => {}
            Some(Ok(Err(e))) => return Err(io(&self.tmp, e.to_string())),
            Some(Err(_)) => return Err(io(&self.tmp, "the series writer thread panicked".into())),
        }
        let dest = if completed {
            self.fin.clone()
        } else {
            self.fin.with_extension("partial.csv")
        };
        std::fs::rename(&self.tmp, &dest).map_err(|e| io(&dest, e.to_string()))?;
        Ok(dest)
    }
}
