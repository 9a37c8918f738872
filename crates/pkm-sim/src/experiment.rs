//! Running whole scenarios: every (scenario, controller) pair in parallel on a rayon pool,
//! with one progress bar per run, then the outputs of [`crate::output`].
//!
//! Everything that can be checked before a run is checked first ([`prepare_scenarios`]:
//! options, scenario values, robot, trajectory, controllers), so that bad input leaves no run
//! directory behind; then the run directories are claimed and the runs start
//! ([`PreparedBatch::run`]). A stop flag (set by Ctrl-C in the command line) ends every run
//! within a fraction of a second; what they recorded is still written.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use pkm_control::ControllerConfig;
use pkm_model::AnyRobot;
use rayon::prelude::*;

use crate::output;
pub use crate::report::{position_sensitivity, PositionSensitivity, ScenarioReport};
use crate::run::{load_robot, Prepared, RunControl, RunResult, SimError};
use crate::scenario::Scenario;
use crate::telemetry::Telemetry;

enum AnyPrepared {
    Three(Box<Prepared<3>>),
    Four(Box<Prepared<4>>),
}

impl AnyPrepared {
    fn run(&self, label: &str, c: &ControllerConfig, control: &RunControl) -> Result<RunResult, SimError> {
        match self {
            AnyPrepared::Three(p) => p.run_with(label, c, control),
            AnyPrepared::Four(p) => p.run_with(label, c, control),
        }
    }

    fn dof(&self) -> usize {
        match self {
            AnyPrepared::Three(_) => 3,
            AnyPrepared::Four(_) => 4,
        }
    }

    fn plant_theta(&self) -> [f64; 4] {
        let th = match self {
            AnyPrepared::Three(p) => p.plant.equivalent_theta(),
            AnyPrepared::Four(p) => p.plant.equivalent_theta(),
        };
        [th[0], th[1], th[2], th[3]]
    }

    fn nominal_theta(&self) -> [f64; 4] {
        let th = match self {
            AnyPrepared::Three(p) => p.robot.theta_nominal,
            AnyPrepared::Four(p) => p.robot.theta_nominal,
        };
        [th[0], th[1], th[2], th[3]]
    }

    fn position_sensitivity(&self) -> Option<PositionSensitivity> {
        match self {
            AnyPrepared::Three(p) => position_sensitivity(&p.robot, &p.table),
            AnyPrepared::Four(p) => position_sensitivity(&p.robot, &p.table),
        }
    }

    fn payload_events(&self) -> Vec<(f64, bool)> {
        match self {
            AnyPrepared::Three(p) => p.payload_events.clone(),
            AnyPrepared::Four(p) => p.payload_events.clone(),
        }
    }
}

/// Options of a batch of scenario runs.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Only these controller labels or law names (all if empty).
    pub controllers: Vec<String>,
    /// Override of the duration (s).
    pub duration: Option<f64>,
    /// Hide progress bars.
    pub quiet: bool,
    /// When set to true, every run stops within a fraction of a second with status
    /// "interrupted"; what was recorded is written.
    pub stop: Option<Arc<AtomicBool>>,
    /// Keep each run's series in memory ([`RunResult::series_data`]).
    pub keep_series: bool,
}

/// Scenarios checked and prepared, ready to run (nothing written yet).
pub struct PreparedBatch {
    items: Vec<(Scenario, f64, AnyPrepared, PathBuf)>,
    opts: RunOptions,
    /// One recorded sample in this many goes to each scenario's CSV series.
    series_strides: Vec<usize>,
}

/// What a scenario's run will be, before it runs (`pkm scenario check`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct ScenarioPlan {
    /// Scenario name.
    pub name: String,
    /// Robot.
    pub robot: String,
    /// Degrees of freedom.
    pub dof: usize,
    /// Duration (s).
    pub duration_s: f64,
    /// Control rate (Hz).
    pub control_rate_hz: f64,
    /// Control steps per run.
    pub steps: u64,
    /// Samples recorded per run for the metrics (at `metrics.record_rate`).
    pub recorded_samples: u64,
    /// `(label, law)` of each controller.
    pub controllers: Vec<(String, String)>,
    /// The run directory.
    pub dir: PathBuf,
    /// The files the run writes, with their estimated sizes.
    pub outputs: output::OutputEstimate,
    /// Measured cost of one closed-loop step per controller (µs), from a short trial run, if
    /// it was made.
    pub step_cost_us: Vec<Option<f64>>,
}

impl ScenarioPlan {
    /// Estimated run time (s) of all controllers one after the other (CPU time).
    pub fn cpu_time_s(&self) -> Option<f64> {
        self.step_cost_us
            .iter()
            .map(|c| c.map(|us| us * 1e-6 * self.steps as f64))
            .sum()
    }
}

impl PreparedBatch {
    /// The prepared scenarios (resolved, options applied) and their run directories.
    pub fn scenarios(&self) -> impl Iterator<Item = (&Scenario, &Path)> {
        self.items.iter().map(|(s, _, _, d)| (s, d.as_path()))
    }

    /// Sets the run directory of scenario `i` (in the order given to [`prepare_scenarios`]).
    pub fn set_dir(&mut self, i: usize, dir: PathBuf) {
        if let Some(item) = self.items.get_mut(i) {
            item.3 = dir;
        }
    }

    /// Writes the CSV series at `rate_hz` instead of the record rate (`None`: the record rate,
    /// every recorded sample): a row every `record_rate / rate_hz` recorded samples. The
    /// metrics, plots and replays use every recorded sample regardless, so the results do not
    /// change. The rate must divide every scenario's `metrics.record_rate` (1000 Hz in the
    /// built-ins: 500, 200, 100, 50, … Hz); a scenario with `outputs.full_rate` keeps every
    /// control step.
    pub fn set_series_rate(&mut self, rate_hz: Option<f64>) -> Result<(), SimError> {
        let mut strides = Vec::with_capacity(self.items.len());
        for (sc, _, _, _) in &self.items {
            let Some(hz) = rate_hz else {
                strides.push(1);
                continue;
            };
            let record = sc.metrics.record_rate;
            let ratio = record / hz;
            let stride = ratio.round();
            if !(hz.is_finite() && hz > 0.0 && stride >= 1.0 && (ratio - stride).abs() <= 1e-9 * ratio) {
                return Err(SimError::SeriesRate {
                    hz,
                    scenario: sc.name.clone(),
                    record,
                });
            }
            strides.push(stride as usize);
        }
        self.series_strides = strides;
        Ok(())
    }

    /// What each scenario's run will be. With `trial`, every controller runs 1 s of simulated
    /// time (10,000 steps at 10 kHz, no file written) to measure its step cost.
    pub fn plan(&self, trial: bool) -> Vec<ScenarioPlan> {
        self.items
            .iter()
            .enumerate()
            .map(|(i, (sc, _, p, dir))| {
                let step_cost_us = sc
                    .controllers
                    .iter()
                    .map(|(label, c)| {
                        if !trial {
                            return None;
                        }
                        let flag = AtomicBool::new(false);
                        let progress = |k: u64| {
                            if k >= 10_000 {
                                flag.store(true, std::sync::atomic::Ordering::Relaxed);
                            }
                        };
                        let control = RunControl {
                            progress: &progress,
                            stop: Some(&flag),
                            ..RunControl::default()
                        };
                        let r = p.run(label, c, &control).ok()?;
                        (r.steps > 0).then(|| 1e6 * r.wall_s / r.steps as f64)
                    })
                    .collect();
                ScenarioPlan {
                    name: sc.name.clone(),
                    robot: sc.robot.to_string(),
                    dof: p.dof(),
                    duration_s: sc.duration,
                    control_rate_hz: sc.control_rate,
                    steps: sc.steps() as u64,
                    recorded_samples: (sc.steps() as u64).div_ceil(sc.record_every() as u64),
                    controllers: sc
                        .controllers
                        .iter()
                        .map(|(l, c)| (l.clone(), c.law().to_string()))
                        .collect(),
                    dir: dir.clone(),
                    outputs: output::estimate_outputs_with_stride(sc, p.dof(), self.stride(i)),
                    step_cost_us,
                }
            })
            .collect()
    }

    /// Claims each run directory, runs every controller of every scenario on one parallel
    /// pool and writes each scenario's outputs into its directory. A write that fails does not
    /// lose the others: see [`ScenarioReport::write_failures`].
    pub fn run(self) -> Result<Vec<ScenarioReport>, SimError> {
        self.run_observed(None)
    }

    /// [`PreparedBatch::run`], every step of every run given to `telemetry`'s observers
    /// ([`crate::telemetry`]).
    pub fn run_observed(self, telemetry: Option<&dyn Telemetry>) -> Result<Vec<ScenarioReport>, SimError> {
        let mut claims = Vec::new();
        for (_, _, _, dir) in &self.items {
            claims.push(output::claim_run_dir(dir)?);
        }
        let mut reports = self.execute(true, telemetry)?;
        for rep in &mut reports {
            rep.write_failures = output::write_scenario_outputs(rep);
        }
        drop(claims);
        Ok(reports)
    }

    /// Runs every controller of every scenario like [`PreparedBatch::run`], but writes
    /// nothing: no run directory, no CSV series, no outputs (what the Python package's
    /// `simulate` does; ask for the series in memory with [`RunOptions::keep_series`]).
    pub fn run_in_memory(self) -> Result<Vec<ScenarioReport>, SimError> {
        self.execute(false, None)
    }

    fn stride(&self, i: usize) -> usize {
        self.series_strides.get(i).copied().unwrap_or(1)
    }

    fn execute(&self, write: bool, telemetry: Option<&dyn Telemetry>) -> Result<Vec<ScenarioReport>, SimError> {
        let mp = MultiProgress::with_draw_target(if self.opts.quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        });
        let style = ProgressStyle::with_template("{prefix:<34} [{bar:30}] {percent:>3}% {elapsed_precise} ETA {eta}")
            .expect("template")
            .progress_chars("=> ");
        let mut jobs = Vec::new();
        for (si, (sc, _, _, dir)) in self.items.iter().enumerate() {
            for (label, c) in &sc.controllers {
                let pb = mp.add(ProgressBar::new(sc.steps() as u64));
                pb.set_style(style.clone());
                pb.set_prefix(format!("{} / {}", sc.name, label));
                let series = if write && sc.outputs.csv {
                    Some(dir.join(format!("series-{}.csv", output::slug(label))))
                } else {
                    None
                };
                jobs.push((si, label.clone(), c.clone(), series, pb));
            }
        }
        type Done = (usize, usize, Result<RunResult, SimError>);
        let results: Mutex<Vec<Done>> = Mutex::new(Vec::new());
        let stop = self.opts.stop.as_deref();
        jobs.par_iter()
            .enumerate()
            .for_each(|(ji, (si, label, c, series, pb))| {
                let prog = |k: u64| pb.set_position(k);
                let control = RunControl {
                    series: series.as_deref(),
                    progress: &prog,
                    stop,
                    keep_series: self.opts.keep_series,
                    series_stride: self.stride(*si),
                    telemetry,
                };
                let r = self.items[*si].2.run(label, c, &control);
                pb.finish();
                results.lock().unwrap_or_else(|p| p.into_inner()).push((*si, ji, r));
            });
        let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
        results.sort_by_key(|(si, ji, _)| (*si, *ji));
        let mut reports: Vec<ScenarioReport> = self
            .items
            .iter()
            .map(|(sc, file_duration, p, dir)| ScenarioReport {
                scenario: sc.clone(),
                file_duration: *file_duration,
                dir: dir.clone(),
                results: Vec::new(),
                dof: p.dof(),
                plant_theta: p.plant_theta(),
                payload_events: p.payload_events(),
                write_failures: Vec::new(),
                nominal_theta: p.nominal_theta(),
                position_sensitivity: p.position_sensitivity(),
            })
            .collect();
        for (si, _, r) in results {
            reports[si].results.push(r?);
        }
        Ok(reports)
    }
}

fn prepare(sc: &Scenario, base: Option<&Path>) -> Result<AnyPrepared, SimError> {
    Ok(match load_robot(sc, base)? {
        AnyRobot::Three(r) => AnyPrepared::Three(Box::new(Prepared::new(*r, sc, base)?)),
        AnyRobot::Four(r) => AnyPrepared::Four(Box::new(Prepared::new(*r, sc, base)?)),
    })
}

/// Applies the options to each scenario, resolves it ([`Scenario::resolved`]), checks
/// everything that can be checked before running (values, robot, trajectory, every
/// controller's gains) and prepares the runs. Nothing is written.
pub fn prepare_scenarios(
    items: &[(Scenario, Option<PathBuf>, PathBuf)],
    opts: &RunOptions,
) -> Result<PreparedBatch, SimError> {
    let mut prepared = Vec::new();
    for (sc, base, dir) in items {
        let mut sc = sc.clone();
        let file_duration = sc.duration;
        if let Some(d) = opts.duration {
            sc.duration = d;
            if let Err(e) = sc.validate() {
                return Err(if e.key == "duration" {
                    SimError::Duration {
                        value: d,
                        allowed: e.allowed,
                    }
                } else {
                    SimError::Scenario(sc.located(e))
                });
            }
        }
        if !opts.controllers.is_empty() {
            for w in &opts.controllers {
                if !sc.controllers.iter().any(|(l, c)| l == w || c.law() == w.as_str()) {
                    let known: Vec<String> = sc
                        .controllers
                        .iter()
                        .map(|(l, c)| format!("{l} ({})", c.law()))
                        .collect();
                    return Err(SimError::NoSuchController {
                        name: w.clone(),
                        scenario: sc.name.clone(),
                        known,
                    });
                }
            }
            // every controller is checked, also those not selected: the file must be right
            let ts = 1.0 / sc.control_rate;
            match load_robot(&sc, base.as_deref())? {
                AnyRobot::Three(r) => check_controllers(&sc, &r, ts)?,
                AnyRobot::Four(r) => check_controllers(&sc, &r, ts)?,
            }
            sc.controllers
                .retain(|l, c| opts.controllers.iter().any(|w| w == l || w.as_str() == c.law()));
        }
        let resolved = sc.resolved(base.as_deref())?;
        let p = prepare(&resolved, base.as_deref())?;
        prepared.push((resolved, file_duration, p, dir.clone()));
    }
    Ok(PreparedBatch {
        items: prepared,
        opts: opts.clone(),
        series_strides: Vec::new(),
    })
}

fn check_controllers<const N: usize>(sc: &Scenario, robot: &pkm_model::Robot<N>, ts: f64) -> Result<(), SimError> {
    for (label, c) in &sc.controllers {
        pkm_control::build(c, robot, ts).map_err(|e| sc.controller_error(label, e))?;
    }
    Ok(())
}

/// Runs one scenario into `out` (a fresh directory).
pub fn run_scenario(
    sc: &Scenario,
    base: Option<&Path>,
    controllers: Option<&[String]>,
    out: &Path,
    quiet: bool,
) -> Result<ScenarioReport, SimError> {
    let opts = RunOptions {
        controllers: controllers.map(|c| c.to_vec()).unwrap_or_default(),
        quiet,
        ..RunOptions::default()
    };
    let mut v = run_scenarios(&[(sc.clone(), base.map(|b| b.to_path_buf()), out.to_path_buf())], &opts)?;
    Ok(v.remove(0))
}

/// Runs several scenarios, all their controllers sharing one parallel pool, and writes each
/// scenario's outputs into its directory: [`prepare_scenarios`] then [`PreparedBatch::run`].
pub fn run_scenarios(
    items: &[(Scenario, Option<PathBuf>, PathBuf)],
    opts: &RunOptions,
) -> Result<Vec<ScenarioReport>, SimError> {
    prepare_scenarios(items, opts)?.run()
}

/// One line per run that did not complete, for the end of a command's output.
pub fn incomplete_runs(reports: &[ScenarioReport]) -> Vec<String> {
    reports
        .iter()
        .flat_map(|r| {
            r.results
                .iter()
                .filter(|x| !x.status.is_completed())
                .map(move |x| format!("{} / {}: {}", r.scenario.name, x.label, x.status.describe()))
        })
        .collect()
}

/// True if some run of the reports was interrupted (`RunStatus::Interrupted`).
pub fn any_interrupted(reports: &[ScenarioReport]) -> bool {
    reports
        .iter()
        .any(|r| r.results.iter().any(|x| x.status.is_interrupted()))
}
