//! A tuning problem, checked: the gains, their ranges and starts, the objective and its
//! terms, the runs of the tuned controller, and what an evaluation of a candidate holds.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use toml_edit::DocumentMut;

use super::spec::*;
use crate::columns::{Columns, Record};
use crate::edit::{self, KeyPath};
use crate::error::StudyError;
use crate::fmt::{fmt_num, sig4};
use crate::report::metric_label;
use crate::spec::Seg;
use crate::study::Study;

/// The cost of a candidate with a run that did not complete.
pub const FAIL_COST: f64 = 1e30;

/// The tuned scenario's file name.
pub const TUNED_FILE: &str = "tuned.toml";

/// A tuning problem, checked.
pub struct Tuning<'a> {
    pub(super) study: &'a Study,
    pub(super) spec: TuneSpec,
    /// Index of the tuned controller in the study's labels.
    pub(super) label: String,
    pub(super) keys: Vec<KeyPath>,
    pub(super) lo: Vec<f64>,
    pub(super) hi: Vec<f64>,
    pub(super) log: Vec<bool>,
    pub(super) start: Vec<f64>,
    /// The study's runs of the tuned controller, one per point.
    pub(super) runs: Vec<usize>,
    pub(super) terms: Vec<(String, f64)>,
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
            check_not_set_by_the_study(study, &key, &p, &err)?;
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
        let terms = check_objective(study, &spec, &err)?;
        let runs = tuned_runs(study, ci, &spec, &err)?;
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

    pub(super) fn unit_of(&self, g: &[f64]) -> Vec<f64> {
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
    pub(super) fn scenario(&self, ri: usize, gains: &[f64]) -> Result<pkm_sim::scenario::Scenario, StudyError> {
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

    pub(super) fn objective_label(&self) -> String {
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

    pub(super) fn feasible(&self, e: &Evaluation) -> bool {
        self.spec
            .constraint
            .iter()
            .zip(&e.constraints)
            .all(|(c, v)| v.is_some_and(|v| v <= c.max))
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

pub(super) fn objective_text(e: &Evaluation) -> String {
    match e.objective {
        Some(o) => sig4(o),
        None => "n/a (a run did not complete)".into(),
    }
}

pub(super) fn best_of(log: &[Evaluation]) -> Option<&Evaluation> {
    log.iter()
        .filter(|e| e.cost < FAIL_COST)
        .min_by(|a, b| a.cost.total_cmp(&b.cost).then(a.index.cmp(&b.index)))
}

/// The located error of a `[tune]` key: (path in the specification, key, message).
type SpecErr<'e> = &'e dyn Fn(&[Seg], &str, String) -> StudyError;

/// A tuned gain `key` (given at `p`) is neither set by a `[[set]]` of the study nor varied by
/// an axis or a draw: the tuning would override them.
fn check_not_set_by_the_study(study: &Study, key: &KeyPath, p: &[Seg], err: SpecErr) -> Result<(), StudyError> {
    let text = &study.spec_text;
    // the study must not set or vary what the tuning sets (it would be overridden)
    let overlaps = |other: &[String]| {
        let n = other.len().min(key.segments.len());
        other[..n] == key.segments[..n]
    };
    let gain_line = crate::spec::line_of(text, p);
    for (si, st) in study.spec.set.iter().enumerate() {
        if let Ok(k) = KeyPath::parse(&st.key) {
            if overlaps(&k.segments) {
                let at = crate::spec::line_of(text, &[Seg::Key("set"), Seg::Index(si), Seg::Key("key")]);
                return Err(err(
                    p,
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
                p,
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
    Ok(())
}

/// The objective's terms (metric, weight) and the constraints: numeric results.csv columns
/// with finite weights and limits > 0.
fn check_objective(study: &Study, spec: &TuneSpec, err: SpecErr) -> Result<Vec<(String, f64)>, StudyError> {
    let terms: Vec<(String, f64)> = match &spec.objective {
        Objective::Metric(m) => vec![(m.clone(), 1.0)],
        Objective::Sum(t) => t.iter().map(|t| (t.metric.clone(), t.weight)).collect(),
    };
    let cols = Columns::new(study.dof);
    let known = |m: &str| cols.get(m).is_some() && !["label", "law", "status", "status_detail", "wall_s"].contains(&m);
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
    Ok(terms)
}

/// The runs a candidate is evaluated on: one per distinct scenario of the tuned controller
/// (its index `ci`; points that share a run are evaluated once); the budget must cover the
/// start and the first simplex on them.
fn tuned_runs(study: &Study, ci: usize, spec: &TuneSpec, err: SpecErr) -> Result<Vec<usize>, StudyError> {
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
    Ok(runs)
}
