//! `pkm tune`: the gains of one controller tuned by argmin's Nelder-Mead simplex over the
//! points of a study (one scenario, a grid of variants, or Monte Carlo draws: robust tuning by
//! the mean or the worst case).
//!
//! ```toml
//! [tune]
//! controller = "Adaptive TSM"          # a label of the base scenario
//! objective = "steady_rmse_c_mm"       # a results.csv column, or a weighted sum:
//! # objective = [{ metric = "rmse_c_mm", weight = 1.0 }, { metric = "torque_tv_Nm", weight = 1e-6 }]
//! aggregate = "mean"                   # over the study's points: "mean" or "worst"
//! budget = 200                         # runs (candidates × points)
//! initial_step = 0.15                  # the first simplex, as a fraction of each gain's range
//! tolerance = 1e-4                     # stop when the simplex' costs agree to this (relative)
//!
//! [[tune.gain]]
//! key = "k1"                           # relative to the controller's table ("xi.m_p", …)
//! low = 100.0
//! high = 10000.0
//! # start = 1000.0                     # default: the base scenario's value
//! # log = true                         # default: true when low > 0 (the search is in log space)
//!
//! [[tune.constraint]]
//! metric = "torque_share"              # any results.csv column, at every point
//! max = 0.01
//! ```
//!
//! The search runs in the unit box of each gain's range (logarithmic when `log`); a point
//! outside the box is evaluated at its projection onto the box, with a penalty for the
//! distance. A constraint adds `100 |J₀| Σ max(0, value / max − 1)` to the cost (`J₀` the
//! start's objective); a candidate with a run that does not complete costs 1e30 and is never
//! the result. The start is evaluated first (its objective scales the penalties), then the
//! first simplex's vertices in parallel; each candidate's
//! points run in parallel.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use pkm_model::markdown as md;
use rayon::prelude::*;
use toml_edit::DocumentMut;

use crate::charts::{self, Chart, Line};
use crate::columns::{Columns, Record};
use crate::edit::{self, KeyPath};
use crate::error::StudyError;
use crate::exec::{AnyPrep, SharedTable};
use crate::fmt::{fmt_num, sig4};
use crate::report::metric_label;
use crate::spec::Seg;
use crate::study::Study;

pub mod spec;
pub use spec::{Aggregate, ConstraintSpec, GainSpec, Objective, Term, TuneSpec};

/// The cost of a candidate with a run that did not complete.
pub const FAIL_COST: f64 = 1e30;

/// The tuned scenario's file name.
pub const TUNED_FILE: &str = "tuned.toml";

/// A tuning problem, checked.
pub struct Tuning<'a> {
    study: &'a Study,
    spec: TuneSpec,
    /// Index of the tuned controller in the study's labels.
    label: String,
    keys: Vec<KeyPath>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    log: Vec<bool>,
    start: Vec<f64>,
    /// The study's runs of the tuned controller, one per point.
    runs: Vec<usize>,
    terms: Vec<(String, f64)>,
}

/// Options of [`Tuning::run`].
#[derive(Clone, Debug, Default)]
pub struct TuneOptions {
    /// Output directory (new or empty).
    pub out: PathBuf,
    /// Parallel runs.
    pub jobs: Option<usize>,
    /// No progress bar.
    pub quiet: bool,
    /// Stop flag (Ctrl-C).
    pub stop: Option<Arc<AtomicBool>>,
}

/// What a tuning did.
#[derive(Clone, Debug, Default)]
pub struct TuneOutcome {
    /// Candidates evaluated.
    pub evaluations: usize,
    /// The best gains (natural units), in the spec's order.
    pub best: Vec<f64>,
    /// The best cost.
    pub best_cost: f64,
    /// Interrupted before the end.
    pub interrupted: bool,
    /// Why it stopped, in words.
    pub stopped: String,
    /// A one-paragraph summary for the terminal.
    pub summary: String,
    /// Files that could not be written.
    pub write_failures: Vec<(String, String)>,
}

/// One evaluated candidate.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// Order of evaluation (0 = the start).
    pub index: usize,
    /// What asked for it.
    pub source: &'static str,
    /// The gains (natural units).
    pub gains: Vec<f64>,
    /// The aggregated objective, if every point completed.
    pub objective: Option<f64>,
    /// The aggregated value of each constraint's column (worst point).
    pub constraints: Vec<Option<f64>>,
    /// The cost the optimiser saw.
    pub cost: f64,
    /// Runs that did not complete: `(point, status)`.
    pub failed: Vec<(usize, String)>,
    /// Each point's record.
    pub records: Vec<Record>,
}

impl<'a> Tuning<'a> {
    /// Checks the `[tune]` table against the study (gains exist and are numbers, bounds,
    /// start, objective and constraint columns, budget).
    pub fn new(study: &'a Study) -> Result<Self, StudyError> {
        let Some(spec) = study.spec.tune.clone() else {
            return Err(StudyError::spec(&study.origin, None, "tune", "no [tune] table"));
        };
        let text = &study.spec_text;
        let origin = &study.origin;
        let err =
            |path: &[Seg], key: &str, msg: String| StudyError::spec(origin, crate::spec::line_of(text, path), key, msg);
        let Some(ci) = study.labels.iter().position(|l| *l == spec.controller) else {
            return Err(err(
                &[Seg::Key("tune"), Seg::Key("controller")],
                "tune.controller",
                format!(
                    "`{}` is not a controller of the study (it runs: {})",
                    spec.controller,
                    study.labels.join(", ")
                ),
            ));
        };
        if spec.gain.is_empty() {
            return Err(err(
                &[Seg::Key("tune")],
                "tune.gain",
                "no [[tune.gain]]: nothing to tune".into(),
            ));
        }
        let base_doc: DocumentMut = study.base_text.parse().expect("the base scenario parses");
        let (mut keys, mut lo, mut hi, mut log, mut start) = (vec![], vec![], vec![], vec![], vec![]);
        for (i, g) in spec.gain.iter().enumerate() {
            let at = |k: &'static str| [Seg::Key("tune"), Seg::Key("gain"), Seg::Index(i), Seg::Key(k)];
            let p = at("key");
            let rel = KeyPath::parse(&g.key).map_err(|m| err(&p, &g.key, m.to_string()))?;
            let key = KeyPath::under(&["controllers", &spec.controller], &rel);
            if keys.contains(&key) {
                return Err(err(&p, &key.text, format!("`{key}` is tuned twice")));
            }
            // the study must not set or vary what the tuning sets (it would be overridden)
            let overlaps = |other: &[String]| {
                let n = other.len().min(key.segments.len());
                other[..n] == key.segments[..n]
            };
            let gain_line = crate::spec::line_of(text, &p);
            for (si, st) in study.spec.set.iter().enumerate() {
                if let Ok(k) = KeyPath::parse(&st.key) {
                    if overlaps(&k.segments) {
                        let at = crate::spec::line_of(text, &[Seg::Key("set"), Seg::Index(si), Seg::Key("key")]);
                        return Err(err(
                            &p,
                            &key.text,
                            format!(
                                "`{key}` is tuned here and set by [[set]] `{}`{}: a tuned gain cannot also be set or varied by the study (the tuning would override it); remove one of them",
                                st.key,
                                at.map(|l| format!(" (line {l})")).unwrap_or_default()
                            ),
                        ));
                    }
                }
            }
            for c in &study.columns {
                if let Some(k) = c.keys.iter().find(|k| overlaps(&k.segments)) {
                    return Err(err(
                        &p,
                        &key.text,
                        format!(
                            "`{key}` is tuned here and {} `{}`{}: a tuned gain cannot also be set or varied by the study (the tuning would override it); remove one of them",
                            if c.drawn { "drawn by [[monte_carlo.vary]]" } else { "varied by the axis" },
                            k.text,
                            c.line.filter(|l| Some(*l) != gain_line).map(|l| format!(" (line {l})")).unwrap_or_default()
                        ),
                    ));
                }
            }
            let base = edit::get_number(&base_doc, &key);
            if !(g.low.is_finite() && g.high.is_finite() && g.low < g.high) {
                return Err(err(
                    &at("low"),
                    &key.text,
                    format!("bounds [{}, {}]: finite, low < high", g.low, g.high),
                ));
            }
            let lg = g.log.unwrap_or(g.low > 0.0);
            if lg && g.low <= 0.0 {
                return Err(err(
                    &at("log"),
                    &key.text,
                    format!("`log = true` needs low > 0 (got {})", g.low),
                ));
            }
            let s = match (g.start, base) {
                (Some(s), _) => s,
                (None, Some(b)) => b,
                (None, None) => {
                    return Err(err(
                        &p,
                        &key.text,
                        format!(
                            "`{key}` is not a number in the base scenario (a per-joint gain, or absent): give `start`"
                        ),
                    ))
                }
            };
            if !(s >= g.low && s <= g.high) {
                return Err(err(
                    &if g.start.is_some() { at("start") } else { at("low") },
                    &key.text,
                    format!("the start {s} is outside [{}, {}]", g.low, g.high),
                ));
            }
            keys.push(key);
            lo.push(g.low);
            hi.push(g.high);
            log.push(lg);
            start.push(s);
        }
        let terms: Vec<(String, f64)> = match &spec.objective {
            Objective::Metric(m) => vec![(m.clone(), 1.0)],
            Objective::Sum(t) => t.iter().map(|t| (t.metric.clone(), t.weight)).collect(),
        };
        let cols = Columns::new(study.dof);
        let known =
            |m: &str| cols.get(m).is_some() && !["label", "law", "status", "status_detail", "wall_s"].contains(&m);
        if terms.is_empty() {
            return Err(err(
                &[Seg::Key("tune"), Seg::Key("objective")],
                "tune.objective",
                "an empty objective".into(),
            ));
        }
        for (m, w) in &terms {
            if !known(m) || !w.is_finite() {
                return Err(err(
                    &[Seg::Key("tune"), Seg::Key("objective")],
                    "tune.objective",
                    format!("`{m}` (weight {w}): not a numeric results.csv column with a finite weight (for example rmse_c_mm, steady_rmse_c_mm, torque_tv_Nm, settle_m_p_s)"),
                ));
            }
        }
        for (i, c) in spec.constraint.iter().enumerate() {
            if known(&c.metric) && c.max.is_finite() && c.max <= 0.0 {
                return Err(err(
                    &[Seg::Key("tune"), Seg::Key("constraint"), Seg::Index(i), Seg::Key("max")],
                    "tune.constraint.max",
                    format!(
                        "`{}` ≤ {}: a limit must be > 0 (the penalty is relative to it); to ask for (nearly) none, give a small positive limit such as 1e-6",
                        c.metric, c.max
                    ),
                ));
            }
            if !known(&c.metric) || !c.max.is_finite() {
                return Err(err(
                    &[Seg::Key("tune"), Seg::Key("constraint"), Seg::Index(i)],
                    "tune.constraint",
                    format!(
                        "`{}` ≤ {}: not a numeric results.csv column with a finite limit",
                        c.metric, c.max
                    ),
                ));
            }
        }
        // one run per distinct scenario of the tuned controller (points that share a run are
        // evaluated once)
        let mut runs: Vec<usize> = Vec::new();
        for p in &study.points {
            if !runs.contains(&p.runs[ci]) {
                runs.push(p.runs[ci]);
            }
        }
        let need = (spec.gain.len() + 2) * runs.len();
        if spec.budget < need {
            return Err(err(
                &[Seg::Key("tune"), Seg::Key("budget")],
                "tune.budget",
                format!(
                    "`budget` = {} runs: at least {need} (the start and the first simplex of {} gains at {} point(s))",
                    spec.budget,
                    spec.gain.len(),
                    runs.len()
                ),
            ));
        }
        let step_ok = spec.initial_step > 0.0 && spec.initial_step <= 0.5;
        if !step_ok || spec.tolerance.is_nan() || spec.tolerance < 0.0 {
            return Err(err(
                &[Seg::Key("tune")],
                "tune.initial_step",
                format!(
                    "`initial_step` = {} (allowed: (0, 0.5]), `tolerance` = {} (allowed: ≥ 0)",
                    spec.initial_step, spec.tolerance
                ),
            ));
        }
        Ok(Self {
            study,
            label: spec.controller.clone(),
            spec,
            keys,
            lo,
            hi,
            log,
            start,
            runs,
            terms,
        })
    }

    /// Gains (natural units) of a point of the unit box.
    pub fn gains_of(&self, u: &[f64]) -> Vec<f64> {
        u.iter()
            .enumerate()
            .map(|(i, &x)| {
                let x = x.clamp(0.0, 1.0);
                if self.log[i] {
                    (self.lo[i].ln() + x * (self.hi[i].ln() - self.lo[i].ln())).exp()
                } else {
                    self.lo[i] + x * (self.hi[i] - self.lo[i])
                }
            })
            .collect()
    }

    fn unit_of(&self, g: &[f64]) -> Vec<f64> {
        g.iter()
            .enumerate()
            .map(|(i, &x)| {
                if self.log[i] {
                    (x.ln() - self.lo[i].ln()) / (self.hi[i].ln() - self.lo[i].ln())
                } else {
                    (x - self.lo[i]) / (self.hi[i] - self.lo[i])
                }
            })
            .collect()
    }

    /// The scenario of the tuned controller at study point `pi` with `gains`.
    fn scenario(&self, ri: usize, gains: &[f64]) -> Result<pkm_sim::scenario::Scenario, StudyError> {
        let run = &self.study.runs[ri];
        let mut doc: DocumentMut = run.scenario.to_toml().parse().expect("a scenario's TOML parses");
        for (k, g) in self.keys.iter().zip(gains) {
            edit::set(&mut doc, k, &toml::Value::Float(*g))
                .map_err(|m| StudyError::spec(&self.study.origin, None, &k.text, m.to_string()))?;
        }
        let mut sc = pkm_sim::scenario::load_str(&doc.to_string(), &self.study.origin).map_err(|e| {
            let (key, msg) = crate::error::scenario_message(&e);
            StudyError::spec(
                &self.study.origin,
                crate::spec::line_of(&self.study.spec_text, &[Seg::Key("tune"), Seg::Key("gain")]),
                key.as_deref().unwrap_or("tune.gain"),
                format!(
                    "gains {}: {msg}",
                    self.keys
                        .iter()
                        .zip(gains)
                        .map(|(k, g)| format!("{k} = {}", fmt_num(*g)))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })?;
        sc.outputs = run.scenario.outputs.clone();
        Ok(sc)
    }

    /// Runs the tuning into `opts.out`.
    pub fn run(&self, opts: &TuneOptions) -> Result<TuneOutcome, StudyError> {
        let jobs = crate::exec::jobs(opts.jobs)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .build()
            .map_err(|e| StudyError::Options(format!("--jobs {jobs}: {e}")))?;
        // every point is checked (and its reference table kept) before anything runs
        let tables = pool.install(|| crate::exec::check_runs(self.study, &self.runs, opts.stop.as_deref()))?;
        // the start and the bounds of the box must give valid gains
        for g in [self.start.clone(), self.lo.clone(), self.hi.clone()] {
            for &ri in &self.runs {
                let sc = self.scenario(ri, &g)?;
                AnyPrep::prepare(&sc, tables.get(&pkm_sim::run::reference_key(&sc))).map_err(|e| {
                    StudyError::spec(
                        &self.study.origin,
                        crate::spec::line_of(&self.study.spec_text, &[Seg::Key("tune"), Seg::Key("gain")]),
                        "tune.gain",
                        format!("gains {g:?}: {}", crate::exec::unlocated(&e)),
                    )
                })?;
            }
        }
        let claim = claim_dir(&opts.out)?;
        let total_runs = self.spec.budget as u64;
        let pb = ProgressBar::with_draw_target(
            Some(total_runs),
            if opts.quiet {
                ProgressDrawTarget::hidden()
            } else {
                ProgressDrawTarget::stderr()
            },
        );
        pb.set_style(
            ProgressStyle::with_template("{prefix} {msg} [{bar:30}] {pos}/{len} runs {elapsed_precise} ETA {eta}")
                .expect("template")
                .progress_chars("=> "),
        );
        pb.set_prefix(format!("tune {}", self.label));
        let ctx = Ctx {
            t: self,
            tables: &tables,
            pool: &pool,
            stop: opts.stop.as_deref(),
            log: Mutex::new(Vec::new()),
            cache: Mutex::new(HashMap::new()),
            runs_done: AtomicU64::new(0),
            pb: &pb,
            j0: Mutex::new(None),
            out_of_budget: AtomicBool::new(false),
        };
        // the start, then the first simplex, in parallel
        let u0 = self.unit_of(&self.start);
        let n = u0.len();
        let mut simplex = vec![u0.clone()];
        for i in 0..n {
            let mut v = u0.clone();
            let step = self.spec.initial_step;
            v[i] = if v[i] + step <= 1.0 { v[i] + step } else { v[i] - step };
            simplex.push(v);
        }
        let start_eval = ctx.evaluate_many(&simplex[..1], "start");
        let mut stopped = String::new();
        let mut interrupted = false;
        match start_eval.first().and_then(|e| e.as_ref().ok()) {
            Some(e) if e.objective.is_some() => {
                *ctx.j0.lock().unwrap_or_else(|p| p.into_inner()) = e.objective;
            }
            Some(e) => {
                let why = e
                    .failed
                    .iter()
                    .map(|(p, s)| format!("point {p}: {s}"))
                    .collect::<Vec<_>>()
                    .join("; ");
                return Err(StudyError::spec(
                    &self.study.origin,
                    crate::spec::line_of(&self.study.spec_text, &[Seg::Key("tune"), Seg::Key("gain")]),
                    "tune.gain",
                    format!(
                        "the start {:?} has no objective value ({}): tuning needs a start whose runs complete",
                        self.start,
                        if why.is_empty() {
                            "a window without samples".to_string()
                        } else {
                            why
                        }
                    ),
                ));
            }
            None => interrupted = true,
        }
        if !interrupted {
            let rest = ctx.evaluate_many(&simplex[1..], "simplex");
            if rest.iter().any(|r| r.is_err()) {
                interrupted = true;
            }
        }
        if !interrupted {
            let solver = NelderMead::new(simplex)
                .with_sd_tolerance(self.spec.tolerance * ctx.j0().abs().max(1e-300))
                .map_err(|e| StudyError::Options(format!("Nelder-Mead: {e}")))?;
            let res = Executor::new(&ctx, solver).configure(|s| s.max_iters(100_000)).run();
            match res {
                Ok(r) => {
                    stopped = match r.state().get_termination_status() {
                        argmin::core::TerminationStatus::Terminated(reason) => format!("{reason}"),
                        other => format!("{other:?}"),
                    };
                }
                Err(_) if ctx.out_of_budget.load(Ordering::Relaxed) => {
                    stopped = format!("the run budget ({} runs) is spent", self.spec.budget);
                }
                Err(e) => {
                    if opts.stop.as_deref().is_some_and(|s| s.load(Ordering::Relaxed)) {
                        interrupted = true;
                    } else {
                        stopped = format!("the optimiser stopped: {e}");
                    }
                }
            }
        }
        if interrupted {
            stopped = "interrupted".into();
        }
        pb.finish_and_clear();
        let log = ctx.log.into_inner().unwrap_or_else(|p| p.into_inner());
        let failures = self.write_outputs(&opts.out, &log, &stopped);
        // the lock's file goes with the lock: the directory holds the tuning's files only
        let _ = std::fs::remove_file(opts.out.join(crate::files::LOCK_FILE));
        drop(claim);
        let best = best_of(&log);
        let (best_gains, best_cost) = best.map(|e| (e.gains.clone(), e.cost)).unwrap_or_default();
        let summary = match best {
            Some(b) => format!(
                "{} evaluations ({} runs); {stopped}; best {}: {} (start: {})",
                log.len(),
                log.len() * self.runs.len(),
                self.keys
                    .iter()
                    .zip(&b.gains)
                    .map(|(k, g)| format!("{k} = {}", sig4(*g)))
                    .collect::<Vec<_>>()
                    .join(", "),
                objective_text(b),
                log.first().map(objective_text).unwrap_or_default()
            ),
            None => format!("{} evaluations; {stopped}; no candidate completed", log.len()),
        };
        Ok(TuneOutcome {
            evaluations: log.len(),
            best: best_gains,
            best_cost,
            interrupted,
            stopped,
            summary,
            write_failures: failures,
        })
    }

    fn write_outputs(&self, dir: &Path, log: &[Evaluation], stopped: &str) -> Vec<(String, String)> {
        let mut failures = Vec::new();
        let write = |p: &Path, b: &[u8], f: &mut Vec<(String, String)>| {
            if let Err(e) = pkm_sim::output::write_atomic(p, b) {
                f.extend(crate::error::write_failures(e));
            }
        };
        let cols = Columns::new(self.study.dof);
        // evaluations.csv
        let mut w = csv::WriterBuilder::new()
            .terminator(csv::Terminator::Any(b'\n'))
            .from_writer(Vec::new());
        let mut head = vec!["evaluation".to_string(), "source".into()];
        head.extend(self.keys.iter().map(|k| k.text.clone()));
        head.extend(["objective".into(), "cost".into(), "feasible".into()]);
        head.extend(
            self.spec
                .constraint
                .iter()
                .map(|c| format!("{} (worst point)", c.metric)),
        );
        head.push("runs_not_completed".into());
        let _ = w.write_record(&head);
        for e in log {
            let mut r = vec![e.index.to_string(), e.source.to_string()];
            r.extend(e.gains.iter().map(|g| fmt_num(*g)));
            r.push(e.objective.map(fmt_num).unwrap_or_default());
            r.push(if e.cost >= FAIL_COST {
                String::new()
            } else {
                fmt_num(e.cost)
            });
            r.push(self.feasible(e).to_string());
            r.extend(e.constraints.iter().map(|c| c.map(fmt_num).unwrap_or_default()));
            r.push(
                e.failed
                    .iter()
                    .map(|(p, s)| format!("point {p}: {s}"))
                    .collect::<Vec<_>>()
                    .join("; "),
            );
            let _ = w.write_record(&r);
        }
        let bytes = w.into_inner().unwrap_or_default();
        write(&dir.join("evaluations.csv"), &bytes, &mut failures);
        let best = best_of(log);
        // the tuned scenario: the base scenario's own text with the tuned gains
        if let Some(b) = best {
            match self.tuned_text(b, log.first()) {
                Ok(t) => write(&dir.join(TUNED_FILE), t.as_bytes(), &mut failures),
                Err(e) => failures.push((dir.join(TUNED_FILE).display().to_string(), e.to_string())),
            }
        }
        // the convergence plot
        let mut each = Line {
            name: "each candidate (completed, within the constraints)".into(),
            points: Vec::new(),
        };
        let mut best_line = Line {
            name: "best so far".into(),
            points: Vec::new(),
        };
        let mut best_so_far = f64::INFINITY;
        for e in log {
            if e.cost < FAIL_COST && self.feasible(e) {
                if let Some(o) = e.objective {
                    each.points.push((e.index as f64, o, o, o));
                    best_so_far = best_so_far.min(o);
                }
            }
            if best_so_far.is_finite() {
                best_line
                    .points
                    .push((e.index as f64, best_so_far, best_so_far, best_so_far));
            }
        }
        let fig = charts::save(
            dir,
            "convergence",
            &format!("tune {}: objective per evaluation", self.label),
            &Chart::Lines {
                x_label: "evaluation".into(),
                y_label: self.objective_label(),
                log_x: false,
                lines: vec![best_line, each],
            },
            &mut failures,
        );
        // report.md with the before/after table
        let mut md = format!(
            "# Tuning: {} of `{}`\n\n{}\n\nObjective: {} ({} over {} point(s)); {}; Nelder-Mead (argmin) in the unit box of the gains' ranges ({}), {} evaluations of at most {} runs; stopped: {stopped}.\n\n",
            self.study.spec.name,
            self.label,
            self.study.spec.description,
            self.objective_label(),
            match self.spec.aggregate {
                Aggregate::Mean => "mean",
                Aggregate::Worst => "worst case",
            },
            self.runs.len(),
            if self.spec.constraint.is_empty() {
                "no constraint".to_string()
            } else {
                format!(
                    "subject to {}",
                    self.spec
                        .constraint
                        .iter()
                        .map(|c| format!("{} ≤ {} at every point", c.metric, sig4(c.max)))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            },
            self.log
                .iter()
                .zip(&self.keys)
                .map(|(l, k)| format!("{k}: {}", if *l { "log" } else { "linear" }))
                .collect::<Vec<_>>()
                .join(", "),
            log.len(),
            self.spec.budget
        );
        if let (Some(b), Some(s)) = (best, log.first()) {
            md.push_str(&md::header(["gain", "range", "start", "tuned"]));
            for (i, k) in self.keys.iter().enumerate() {
                md.push_str(&md::row([
                    format!("`{k}`"),
                    format!("[{}, {}]", sig4(self.lo[i]), sig4(self.hi[i])),
                    sig4(s.gains[i]),
                    format!("**{}**", sig4(b.gains[i])),
                ]));
            }
            md.push_str("\nBefore and after, per point (completed runs only; a run that did not complete shows its status):\n\n");
            let mut shown: Vec<String> = self.terms.iter().map(|(m, _)| m.clone()).collect();
            for c in &self.spec.constraint {
                if !shown.contains(&c.metric) {
                    shown.push(c.metric.clone());
                }
            }
            for m in [
                "rmse_c_mm",
                "steady_rmse_c_mm",
                "torque_share",
                "max_tau_Nm",
                "torque_tv_Nm",
            ] {
                if !shown.iter().any(|x| x == m) && cols.get(m).is_some() {
                    shown.push(m.to_string());
                }
            }
            md.push_str(&md::header(["point", "varied", "metric", "start", "tuned", "change"]));
            for (k, &ri) in self.runs.iter().enumerate() {
                let p = &self.study.points[self.study.runs[ri].points[0]];
                let varied: Vec<String> = self
                    .study
                    .columns
                    .iter()
                    .zip(&p.cells)
                    .filter(|(_, c)| !c.is_empty())
                    .map(|(c, v)| format!("{} = {v}", c.name))
                    .collect();
                let varied = if varied.is_empty() {
                    "base".to_string()
                } else {
                    varied.join(", ")
                };
                for m in &shown {
                    let cell = |e: &Evaluation| {
                        let rec = &e.records[k];
                        if cols.text(rec, "status") != "completed" {
                            cols.text(rec, "status").to_string()
                        } else {
                            cols.num(rec, m).map(sig4).unwrap_or_else(|| "n/a".into())
                        }
                    };
                    let change = match (cols.num(&s.records[k], m), cols.num(&b.records[k], m)) {
                        (Some(x), Some(y)) if x != 0.0 => format!("{:+.1} %", 100.0 * (y - x) / x.abs()),
                        _ => "—".into(),
                    };
                    md.push_str(&md::row([
                        p.index.to_string(),
                        varied.clone(),
                        metric_label(m),
                        cell(s),
                        cell(b),
                        change,
                    ]));
                }
            }
            md.push_str(&format!(
                "\nObjective: {} at the start, **{}** tuned.\n\n",
                objective_text(s),
                objective_text(b)
            ));
        } else {
            md.push_str("No candidate completed every run: nothing to report.\n\n");
        }
        if let Some(f) = fig {
            md.push_str(&format!("![convergence]({f})\n\n"));
        }
        md.push_str(&format!(
            "Every evaluation is in `evaluations.csv`; the tuned scenario is `{TUNED_FILE}` (run it with `pkm simulate {TUNED_FILE}`).\n"
        ));
        write(&dir.join("report.md"), md.as_bytes(), &mut failures);
        let j = serde_json::json!({
            "study": self.study.spec.name,
            "controller": self.label,
            "gains": self.keys.iter().map(|k| k.text.clone()).collect::<Vec<_>>(),
            "start": log.first().map(|e| e.gains.clone()),
            "tuned": best.map(|e| e.gains.clone()),
            "objective_start": log.first().and_then(|e| e.objective),
            "objective_tuned": best.and_then(|e| e.objective),
            "evaluations": log.len(),
            "runs": log.len() * self.runs.len(),
            "stopped": stopped,
        });
        write(
            &dir.join("tune.json"),
            (serde_json::to_string_pretty(&j).unwrap_or_default() + "\n").as_bytes(),
            &mut failures,
        );
        failures
    }

    fn objective_label(&self) -> String {
        self.terms
            .iter()
            .map(|(m, w)| {
                if *w == 1.0 {
                    metric_label(m)
                } else {
                    format!("{} × {}", sig4(*w), metric_label(m))
                }
            })
            .collect::<Vec<_>>()
            .join(" + ")
    }

    fn feasible(&self, e: &Evaluation) -> bool {
        self.spec
            .constraint
            .iter()
            .zip(&e.constraints)
            .all(|(c, v)| v.is_some_and(|v| v <= c.max))
    }

    /// The base scenario's text (its own file, comments kept) with the tuned gains.
    fn tuned_text(&self, best: &Evaluation, start: Option<&Evaluation>) -> Result<String, StudyError> {
        let spec_dir = Path::new(&self.study.origin).parent();
        let text = match pkm_sim::scenario::builtin_text(&self.study.spec.base) {
            Some(t) => t.to_string(),
            None => {
                let p = pkm_sim::scenario::resolve_path(spec_dir, &self.study.spec.base);
                std::fs::read_to_string(&p).map_err(|e| StudyError::Read {
                    path: p.display().to_string(),
                    message: pkm_sim::scenario::io_words(&e),
                })?
            }
        };
        let mut doc: DocumentMut = text
            .parse()
            .map_err(|e: toml_edit::TomlError| StudyError::Options(format!("base scenario: {e}")))?;
        for (k, g) in self.keys.iter().zip(&best.gains) {
            edit::set(&mut doc, k, &toml::Value::Float(*g)).map_err(|e| StudyError::Options(e.to_string()))?;
        }
        let name = doc
            .get("name")
            .and_then(|v| v.as_str())
            .unwrap_or("scenario")
            .to_string();
        doc["name"] = toml_edit::value(format!("{name}-tuned"));
        let header = format!(
            "# Tuned by `pkm tune {}`: {} of `{}` ({}: {} at the start, {} tuned, over the study's points).\n",
            self.study.origin,
            self.keys
                .iter()
                .zip(&best.gains)
                .map(|(k, g)| format!("{} = {}", k, fmt_num(*g)))
                .collect::<Vec<_>>()
                .join(", "),
            self.label,
            self.objective_label(),
            start.map(objective_text).unwrap_or_default(),
            objective_text(best)
        );
        let out = format!("{header}{}{doc}", self.conditions_header());
        // the result must be a valid scenario
        pkm_sim::scenario::load_str(&out, TUNED_FILE)?;
        Ok(out)
    }
}

impl Tuning<'_> {
    /// Comment lines saying under which conditions the tuned objective holds: the study's
    /// settings, which the tuned scenario (the base's own text) does not carry.
    fn conditions_header(&self) -> String {
        let spec = &self.study.spec;
        let mut fixed: Vec<String> = Vec::new();
        if let Some(d) = spec.duration {
            fixed.push(format!("duration = {}", fmt_num(d)));
        }
        for (name, w) in [
            ("metrics.window", &spec.window),
            ("metrics.steady_window", &spec.steady_window),
        ] {
            if let Some(w) = w {
                fixed.push(format!(
                    "{name} = [{}]",
                    w.iter().map(|v| fmt_num(*v)).collect::<Vec<_>>().join(", ")
                ));
            }
        }
        for st in &spec.set {
            fixed.push(format!("{} = {}", st.key, st.value));
        }
        let varied: Vec<String> = self
            .study
            .columns
            .iter()
            .map(|c| format!("{}{}", c.name, if c.drawn { " (drawn)" } else { "" }))
            .collect();
        let mut h = format!(
            "# That objective is the {} over {} point(s) of the study{}, with the study's settings{}.\n",
            match self.spec.aggregate {
                Aggregate::Mean => "mean",
                Aggregate::Worst => "worst value",
            },
            self.runs.len(),
            if varied.is_empty() {
                String::new()
            } else {
                format!(" (varying {})", varied.join(", "))
            },
            if fixed.is_empty() {
                String::new()
            } else {
                format!(": {}", fixed.join("; "))
            }
        );
        if !fixed.is_empty() || !varied.is_empty() || self.study.spec.replications > 1 {
            h.push_str("# This file is the base scenario with the tuned gains only: it does not carry those settings, and\n# `pkm simulate` of it gives the base scenario's numbers, not that objective.\n");
        }
        h
    }
}

/// The default output directory of a tuning: `runs/tune-NAME-YYYYMMDD-HHMMSS` (UTC), `NAME`
/// the study's name as a file name, without a second `tune-` when the name starts with it.
pub fn default_dir_stem(study: &Study) -> String {
    let name = crate::files::slug(&study.spec.name);
    if name == "tune" || name.starts_with("tune-") {
        name
    } else {
        format!("tune-{name}")
    }
}

/// Claims a tuning's output directory: it is created if needed and locked (an advisory lock,
/// released when the process ends, even by `kill -9`), and it must hold nothing else. A
/// directory left by a killed tuning holds only the lock's file, which is not locked: it is
/// taken again; one a live tuning writes into is refused.
fn claim_dir(dir: &Path) -> Result<crate::files::DirLock, StudyError> {
    if dir.exists() && !dir.is_dir() {
        return Err(StudyError::Options(format!(
            "{}: exists and is not a directory; choose another --out",
            dir.display()
        )));
    }
    let lock = crate::files::lock_dir(dir).map_err(|e| match e {
        StudyError::Options(m) if m.contains("another study is writing") => StudyError::Options(format!(
            "{}: another tuning or study is writing into this directory; wait for it or choose another --out",
            dir.display()
        )),
        other => other,
    })?;
    let others = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.file_name() != crate::files::LOCK_FILE)
                .count()
        })
        .unwrap_or(0);
    if others > 0 {
        return Err(StudyError::Options(format!(
            "{}: exists and is not empty; choose another --out (a tuning never writes over other files)",
            dir.display()
        )));
    }
    Ok(lock)
}

fn objective_text(e: &Evaluation) -> String {
    match e.objective {
        Some(o) => sig4(o),
        None => "n/a (a run did not complete)".into(),
    }
}

fn best_of(log: &[Evaluation]) -> Option<&Evaluation> {
    log.iter()
        .filter(|e| e.cost < FAIL_COST)
        .min_by(|a, b| a.cost.total_cmp(&b.cost).then(a.index.cmp(&b.index)))
}

struct Ctx<'a, 'b> {
    t: &'b Tuning<'a>,
    tables: &'b HashMap<String, SharedTable>,
    pool: &'b rayon::ThreadPool,
    stop: Option<&'b AtomicBool>,
    log: Mutex<Vec<Evaluation>>,
    cache: Mutex<HashMap<Vec<u64>, f64>>,
    runs_done: AtomicU64,
    pb: &'b ProgressBar,
    j0: Mutex<Option<f64>>,
    out_of_budget: AtomicBool,
}

/// Why an evaluation did not happen.
#[derive(Debug)]
enum Skip {
    Interrupted,
    Budget,
}

impl Ctx<'_, '_> {
    fn j0(&self) -> f64 {
        self.j0.lock().unwrap_or_else(|p| p.into_inner()).unwrap_or(1.0)
    }

    /// The cost of a point of the unit box (cached by the gains it maps to).
    fn cost_of(&self, u: &[f64], source: &'static str) -> Result<f64, Skip> {
        let g = self.t.gains_of(u);
        let key: Vec<u64> = g.iter().map(|x| x.to_bits()).collect();
        let outside: f64 = u.iter().map(|x| (x - x.clamp(0.0, 1.0)).powi(2)).sum::<f64>().sqrt();
        let cached = self.cache.lock().unwrap_or_else(|p| p.into_inner()).get(&key).copied();
        let c = match cached {
            Some(c) => c,
            None => {
                let e = self.evaluate(&g, source)?;
                e.cost
            }
        };
        Ok(if outside > 0.0 && c < FAIL_COST {
            c + 10.0 * self.j0().abs().max(c.abs()) * outside
        } else {
            c
        })
    }

    fn evaluate_many(&self, us: &[Vec<f64>], source: &'static str) -> Vec<Result<Evaluation, Skip>> {
        self.pool.install(|| {
            us.par_iter()
                .map(|u| self.evaluate(&self.t.gains_of(u), source))
                .collect()
        })
    }

    /// Runs every point with `gains`, in parallel.
    fn evaluate(&self, gains: &[f64], source: &'static str) -> Result<Evaluation, Skip> {
        let npts = self.t.runs.len() as u64;
        if self.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            return Err(Skip::Interrupted);
        }
        let before = self.runs_done.fetch_add(npts, Ordering::Relaxed);
        if before + npts > self.t.spec.budget as u64 {
            self.runs_done.fetch_sub(npts, Ordering::Relaxed);
            self.out_of_budget.store(true, Ordering::Relaxed);
            return Err(Skip::Budget);
        }
        let dof = self.t.study.dof;
        let recs: Vec<Result<Record, String>> = self.pool.install(|| {
            self.t
                .runs
                .par_iter()
                .map(|&ri| {
                    let sc = self.t.scenario(ri, gains).map_err(|e| e.to_string())?;
                    let p = AnyPrep::prepare(&sc, self.tables.get(&pkm_sim::run::reference_key(&sc)))
                        .map_err(|e| crate::exec::unlocated(&e))?;
                    let r = p
                        .run(&self.t.label, None, &|_| {}, self.stop)
                        .map_err(|e| e.to_string())?;
                    Ok(crate::results::record(&r, dof))
                })
                .collect()
        });
        self.pb.inc(npts);
        if recs
            .iter()
            .any(|r| r.as_ref().is_ok_and(|r| !crate::results::is_final(r)))
        {
            return Err(Skip::Interrupted);
        }
        let cols = Columns::new(dof);
        let width = crate::columns::result_columns(dof).len();
        let recs: Vec<Record> = recs
            .into_iter()
            .map(|r| {
                r.unwrap_or_else(|e| {
                    // a candidate the simulator refuses (gains out of a law's range): not a result
                    let mut rec = vec![String::new(); width];
                    rec[0] = self.t.label.clone();
                    rec[2] = "refused".into();
                    rec[3] = e;
                    rec
                })
            })
            .collect();
        let mut failed = Vec::new();
        let mut per_point: Vec<Option<f64>> = Vec::new();
        for (k, rec) in recs.iter().enumerate() {
            let st = cols.text(rec, "status");
            if st != "completed" {
                let point = self.t.study.runs[self.t.runs[k]].points[0];
                failed.push((point, cols.text(rec, "status_detail").to_string()));
                per_point.push(None);
                continue;
            }
            let v: Option<f64> = self.t.terms.iter().map(|(m, w)| cols.num(rec, m).map(|x| w * x)).sum();
            per_point.push(v);
        }
        let objective = if per_point.iter().all(|v| v.is_some()) {
            let v: Vec<f64> = per_point.iter().flatten().copied().collect();
            Some(match self.t.spec.aggregate {
                Aggregate::Mean => v.iter().sum::<f64>() / v.len() as f64,
                Aggregate::Worst => v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            })
        } else {
            None
        };
        let constraints: Vec<Option<f64>> = self
            .t
            .spec
            .constraint
            .iter()
            .map(|c| {
                let v: Vec<Option<f64>> = recs.iter().map(|r| cols.num(r, &c.metric)).collect();
                if v.iter().all(|x| x.is_some()) {
                    Some(v.iter().flatten().copied().fold(f64::NEG_INFINITY, f64::max))
                } else {
                    None
                }
            })
            .collect();
        let cost = match objective {
            Some(j) => {
                let j0 = self.j0.lock().unwrap_or_else(|p| p.into_inner()).unwrap_or(j);
                let viol: f64 = self
                    .t
                    .spec
                    .constraint
                    .iter()
                    .zip(&constraints)
                    .map(|(c, v)| match v {
                        Some(v) if c.max != 0.0 => (v / c.max - 1.0).max(0.0),
                        Some(v) => v.max(0.0),
                        None => 1.0,
                    })
                    .sum();
                j + 100.0 * j0.abs().max(1e-300) * viol
            }
            None => FAIL_COST,
        };
        let mut log = self.log.lock().unwrap_or_else(|p| p.into_inner());
        let e = Evaluation {
            index: log.len(),
            source,
            gains: gains.to_vec(),
            objective,
            constraints,
            cost,
            failed,
            records: recs,
        };
        log.push(e.clone());
        let best = log
            .iter()
            .filter(|e| e.cost < FAIL_COST)
            .map(|e| e.cost)
            .fold(f64::INFINITY, f64::min);
        drop(log);
        self.cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(gains.iter().map(|x| x.to_bits()).collect(), cost);
        if best.is_finite() {
            self.pb.set_message(format!("best {}", sig4(best)));
        }
        Ok(e)
    }
}

impl CostFunction for &Ctx<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Self::Param) -> Result<Self::Output, argmin::core::Error> {
        self.cost_of(u, "nelder-mead")
            .map_err(|s| argmin::core::Error::msg(format!("{s:?}")))
    }
}
