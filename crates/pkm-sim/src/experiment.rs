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

use crate::metrics::{improvement, Metrics};
use crate::output;
use crate::run::{load_robot, Prepared, RunControl, RunResult, SimError};
use crate::scenario::Scenario;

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

    fn payload_events(&self) -> Vec<(f64, bool)> {
        match self {
            AnyPrepared::Three(p) => p.payload_events.clone(),
            AnyPrepared::Four(p) => p.payload_events.clone(),
        }
    }
}

/// The results of one scenario.
#[derive(Debug)]
pub struct ScenarioReport {
    /// The resolved scenario (self-contained: see [`Scenario::resolved`]), with the options
    /// applied (duration override, controller selection).
    pub scenario: Scenario,
    /// The scenario's duration as written in its file (differs from `scenario.duration` when
    /// `--duration` overrode it).
    pub file_duration: f64,
    /// Its run directory.
    pub dir: PathBuf,
    /// One result per controller, in the scenario's order.
    pub results: Vec<RunResult>,
    /// Number of degrees of freedom of the robot.
    pub dof: usize,
    /// The plant's parameters as the nominal model's Θ (what the estimates should approach).
    pub plant_theta: [f64; 4],
    /// Times (s) the payload is picked (`true`) or dropped (`false`), pick-and-place only.
    pub payload_events: Vec<(f64, bool)>,
    /// Files that could not be written: `(path, OS error in words)`.
    pub write_failures: Vec<(String, String)>,
}

/// A metric row of the tables: name, getter, format.
type Row = (&'static str, fn(&Metrics) -> f64, fn(f64) -> String);

const ROWS: [Row; 4] = [
    ("RMSE_c [mm]", |m| m.rmse_c_mm, |v| format!("{v:.4}")),
    ("RMSE_r [deg]", |m| m.rmse_r_deg, |v| format!("{v:.4}")),
    ("RMSE_q [deg]", |m| m.rmse_q_deg, |v| format!("{v:.4}")),
    ("E_τ [N·m]", |m| m.e_tau, |v| format!("{v:.4e}")),
];

fn fmt_s(t: f64) -> String {
    // seconds as written in a scenario: no trailing zeros
    let s = format!("{t:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// Tolerance (s) when comparing a window with what a run covered: one record period is
/// enough, half a millisecond is used.
const SPAN_TOL: f64 = 5e-4;

impl ScenarioReport {
    /// True if every run completed.
    pub fn all_completed(&self) -> bool {
        self.results.iter().all(|r| r.status.is_completed())
    }

    /// True if any run was interrupted.
    pub fn interrupted(&self) -> bool {
        self.results.iter().any(|r| r.status.is_interrupted())
    }

    /// True if `--duration` changed the scenario's duration.
    pub fn duration_overridden(&self) -> bool {
        self.scenario.duration != self.file_duration
    }

    fn find(&self, law: &str) -> Option<&RunResult> {
        self.results.iter().find(|r| r.law == law)
    }

    /// The scenario's heading: name, description, and what differs from what the description
    /// says (a duration override).
    fn heading(&self) -> String {
        let mut h = format!("### {}", self.scenario.name);
        if !self.scenario.description.is_empty() {
            h.push_str(&format!(" — {}", self.scenario.description));
        }
        if self.duration_overridden() {
            h.push_str(&format!(
                " [this run: {} s instead of the file's {} s]",
                fmt_s(self.scenario.duration),
                fmt_s(self.file_duration)
            ));
        }
        h
    }

    /// The tables in the paper's layout (TSM, adaptive TSM, improvement), then every
    /// controller as extra rows, in Markdown. Cells never look like a result that is not one:
    /// a run that did not complete shows what happened, an empty window "n/a", and an
    /// improvement is given only between two completed runs over the same span ("—" otherwise).
    pub fn tables_markdown(&self) -> String {
        let mut s = String::new();
        s.push_str(&self.heading());
        s.push_str("\n\n");
        let sc = &self.scenario;
        let rows: Vec<&Row> = ROWS
            .iter()
            .filter(|(name, _, _)| !(self.dof == 3 && name.starts_with("RMSE_r")))
            .collect();
        if let (Some(a), Some(b)) = (self.find("tsm"), self.find("adaptive-tsm")) {
            let whole = sc.metrics.window.unwrap_or([0.0, sc.duration]);
            let mut windows = vec![(false, whole, &a.metrics, &b.metrics)];
            if let Some(w) = sc.metrics.steady_window {
                windows.push((true, w, &a.steady, &b.steady));
            }
            let paper_run = sc.paper.is_some() && !self.duration_overridden();
            for (steady, [w0, w1], ma, mb) in windows {
                let span = |m: &Option<Metrics>| m.as_ref().map(|m| m.span);
                let covered = [span(ma), span(mb)];
                let full = |m: &Option<Metrics>, r: &RunResult| {
                    r.status.is_completed() && m.as_ref().is_some_and(|m| m.covers_window(SPAN_TOL))
                };
                // the span the completed runs actually covered, when shorter than the window
                let partial = covered
                    .iter()
                    .zip([a, b])
                    .filter(|(_, r)| r.status.is_completed())
                    .find_map(|(sp, _)| sp.filter(|sp| (sp[1] - w1).abs() > SPAN_TOL || (sp[0] - w0).abs() > SPAN_TOL));
                let name = if steady {
                    "the steady window"
                } else {
                    "the metric window"
                };
                let mut title = match partial {
                    Some(sp) => format!(
                        "Over [{}, {}] s ({name} [{}, {}] s, cut short by the end of the run)",
                        fmt_s(sp[0]),
                        fmt_s(sp[1]),
                        fmt_s(w0),
                        fmt_s(w1)
                    ),
                    None if sc.metrics.window.is_none() && !steady => {
                        format!("Over the whole run, [0, {}] s", fmt_s(w1))
                    }
                    None if steady => format!("Over [{}, {}] s", fmt_s(w0), fmt_s(w1)),
                    None => format!("Over [{}, {}] s ({name})", fmt_s(w0), fmt_s(w1)),
                };
                if steady && partial.is_none() {
                    title.push_str(if paper_run {
                        ", after the adaptation transient"
                    } else {
                        " (the steady window)"
                    });
                }
                if paper_run && !steady && full(ma, a) && full(mb, b) {
                    title.push_str(&format!(" (the paper's {})", sc.paper.as_deref().unwrap_or("tables")));
                }
                if ma.is_none() && mb.is_none() {
                    title.push_str(&format!(
                        ": no sample, the runs ended at t = {} s (n/a)",
                        fmt_s(a.t_end.max(b.t_end))
                    ));
                }
                s.push_str(&format!(
                    "{title}:\n\n| | {} | {} | Improvement |\n|---|---|---|---|\n",
                    a.label, b.label
                ));
                for (name, get, f) in &rows {
                    let cell = |m: &Option<Metrics>, r: &RunResult| {
                        if !r.status.is_completed() {
                            r.status.short()
                        } else {
                            m.as_ref().map(|m| f(get(m))).unwrap_or_else(|| "n/a".into())
                        }
                    };
                    let imp = match (ma, mb) {
                        (Some(x), Some(y))
                            if a.status.is_completed()
                                && b.status.is_completed()
                                && (x.span[0] - y.span[0]).abs() <= SPAN_TOL
                                && (x.span[1] - y.span[1]).abs() <= SPAN_TOL =>
                        {
                            improvement(get(x), get(y)).map(|v| format!("{v:.2} %"))
                        }
                        _ => None,
                    };
                    s.push_str(&format!(
                        "| {name} | {} | {} | {} |\n",
                        cell(ma, a),
                        cell(mb, b),
                        imp.unwrap_or_else(|| "—".into())
                    ));
                }
                s.push('\n');
            }
        }
        s.push_str("All controllers (Cartesian errors from the forward model of the measured joints; \"true\" from the simulated state; shares of the control steps with a command beyond the torque limit and a joint beyond the speed limit):\n\n");
        s.push_str("| controller | status | RMSE_c [mm] | RMSE_r [deg] | RMSE_q [deg] | E_τ [N·m] | RMSE_c true [mm] | max e_c [mm] | max |τ| [N·m] | torque TV [N·m] | at τ limit | over speed limit |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        let mut partial_note = false;
        for r in &self.results {
            let mark = if r.status.is_completed() { "" } else { " *" };
            let cells: Vec<String> = match &r.metrics {
                Some(m) => {
                    partial_note |= !r.status.is_completed();
                    vec![
                        format!("{:.4}{mark}", m.rmse_c_mm),
                        if self.dof == 3 {
                            "—".into()
                        } else {
                            format!("{:.4}{mark}", m.rmse_r_deg)
                        },
                        format!("{:.4}{mark}", m.rmse_q_deg),
                        format!("{:.4e}{mark}", m.e_tau),
                        format!("{:.4}{mark}", m.rmse_c_true_mm),
                        format!("{:.4}{mark}", m.max_c_mm),
                        format!("{:.3}{mark}", m.max_tau),
                        format!("{:.4e}{mark}", m.torque_tv),
                    ]
                }
                None => vec!["n/a".to_string(); 8],
            };
            let share = |v: f64, steps: u64| {
                if r.steps == 0 {
                    "n/a".to_string()
                } else if v > crate::run::SATURATION_WARNING {
                    format!("**{:.2} %** ⚠", 100.0 * v)
                } else if steps > 0 {
                    format!("{:.2} %", 100.0 * v)
                } else {
                    "0 %".to_string()
                }
            };
            s.push_str(&format!(
                "| {} (`{}`) | {} | {} | {} | {} |\n",
                r.label,
                r.law,
                r.status.short(),
                cells.join(" | "),
                share(r.saturation.torque_share, r.saturation.torque_steps),
                share(r.saturation.speed_share, r.saturation.speed_steps),
            ));
        }
        s.push('\n');
        if partial_note {
            s.push_str("\\* over the part of the window the run covered before it stopped (see its status): not comparable with a completed run.\n\n");
        }
        for r in &self.results {
            for w in r.saturation.warnings() {
                s.push_str(&format!("- ⚠ {}: {w}\n", r.label));
            }
            if let Some(e) = &r.series_error {
                s.push_str(&format!("- ⚠ {}: time series not written completely: {e}\n", r.label));
            }
        }
        for r in &self.results {
            let Some(est) = &r.estimates else { continue };
            let parts: Vec<String> = (0..4)
                .filter(|&j| est.adapted[j])
                .map(|j| {
                    let settled = match (est.settle_s[j], est.ripple_pct[j]) {
                        (Some(t), Some(band)) => {
                            format!("running mean within 5 % from t = {t:.1} s, then within ±{band:.1} %")
                        }
                        _ => "not settled by the end of the run".to_string(),
                    };
                    format!(
                        "{} → {:.5} ({settled}; plant: {:.5})",
                        est.names[j], est.final_value[j], self.plant_theta[j]
                    )
                })
                .collect();
            if !parts.is_empty() {
                s.push_str(&format!(
                    "- {} estimates (mean over the last {} s): {}\n",
                    r.label,
                    fmt_s(est.period_s),
                    parts.join("; ")
                ));
            }
        }
        s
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

    /// What each scenario's run will be. With `trial`, every controller runs 1 s of simulated
    /// time (10,000 steps at 10 kHz, no file written) to measure its step cost.
    pub fn plan(&self, trial: bool) -> Vec<ScenarioPlan> {
        self.items
            .iter()
            .map(|(sc, _, p, dir)| {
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
                    outputs: output::estimate_outputs(sc, p.dof()),
                    step_cost_us,
                }
            })
            .collect()
    }

    /// Claims each run directory, runs every controller of every scenario on one parallel
    /// pool and writes each scenario's outputs into its directory. A write that fails does not
    /// lose the others: see [`ScenarioReport::write_failures`].
    pub fn run(self) -> Result<Vec<ScenarioReport>, SimError> {
        let mut claims = Vec::new();
        for (_, _, _, dir) in &self.items {
            claims.push(output::claim_run_dir(dir)?);
        }
        let mut reports = self.execute(true)?;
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
        self.execute(false)
    }

    fn execute(&self, write: bool) -> Result<Vec<ScenarioReport>, SimError> {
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
                    SimError::Options(format!("--duration {d}: invalid value (allowed: {})", e.allowed))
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
                    return Err(SimError::Options(format!(
                        "--controller {w}: not in scenario {} (it has: {})",
                        sc.name,
                        known.join(", ")
                    )));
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
