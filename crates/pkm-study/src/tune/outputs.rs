//! The files of a tuning: `evaluations.csv`, the convergence chart, `report.md`, `tune.json`
//! and the tuned scenario.

use std::path::Path;

use pkm_model::markdown as md;
use toml_edit::DocumentMut;

use super::problem::*;
use super::spec::*;
use crate::charts::{self, Chart, Line};
use crate::columns::Columns;
use crate::edit;
use crate::error::StudyError;
use crate::fmt::{fmt_num, sig4};
use crate::report::metric_label;

impl Tuning<'_> {
    pub(super) fn write_outputs(&self, dir: &Path, log: &[Evaluation], stopped: &str) -> Vec<(String, String)> {
        let mut failures = Vec::new();
        let write = |p: &Path, b: &[u8], f: &mut Vec<(String, String)>| {
            if let Err(e) = pkm_sim::output::write_atomic(p, b) {
                f.extend(crate::error::write_failures(e));
            }
        };
        write(&dir.join("evaluations.csv"), &self.evaluations_csv(log), &mut failures);
        let best = best_of(log);
        // the tuned scenario: the base scenario's own text with the tuned gains
        if let Some(b) = best {
            match self.tuned_text(b, log.first()) {
                Ok(t) => write(&dir.join(TUNED_FILE), t.as_bytes(), &mut failures),
                Err(e) => failures.push((dir.join(TUNED_FILE).display().to_string(), e.to_string())),
            }
        }
        let fig = self.convergence_chart(dir, log, &mut failures);
        let md = self.report_markdown(log, best, stopped, fig);
        write(&dir.join("report.md"), md.as_bytes(), &mut failures);
        write(
            &dir.join("tune.json"),
            &self.tune_json(log, best, stopped),
            &mut failures,
        );
        failures
    }

    /// `evaluations.csv`: one row per evaluation (gains, objective, cost, constraints, runs not
    /// completed).
    fn evaluations_csv(&self, log: &[Evaluation]) -> Vec<u8> {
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
        w.into_inner().unwrap_or_default()
    }

    /// The convergence chart (each feasible candidate and the best so far); its PNG's name.
    fn convergence_chart(
        &self,
        dir: &Path,
        log: &[Evaluation],
        failures: &mut Vec<(String, String)>,
    ) -> Option<String> {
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
        charts::save(
            dir,
            "convergence",
            &format!("tune {}: objective per evaluation", self.label),
            &Chart::Lines {
                x_label: "evaluation".into(),
                y_label: self.objective_label(),
                log_x: false,
                lines: vec![best_line, each],
            },
            failures,
        )
    }

    /// `report.md`: the objective, the method, the gains before and after, and per point the
    /// metrics before and after.
    fn report_markdown(
        &self,
        log: &[Evaluation],
        best: Option<&Evaluation>,
        stopped: &str,
        fig: Option<String>,
    ) -> String {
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
            md.push_str(&self.before_after_markdown(s, b));
        } else {
            md.push_str("No candidate completed every run: nothing to report.\n\n");
        }
        if let Some(f) = fig {
            md.push_str(&format!("![convergence]({f})\n\n"));
        }
        md.push_str(&format!(
            "Every evaluation is in `evaluations.csv`; the tuned scenario is `{TUNED_FILE}` (run it with `pkm simulate {TUNED_FILE}`).\n"
        ));
        md
    }

    /// The gains and, per point, the metrics at the start `s` and tuned `b`.
    fn before_after_markdown(&self, s: &Evaluation, b: &Evaluation) -> String {
        let cols = Columns::new(self.study.dof);
        let mut md = String::new();
        md.push_str(&md::header(["gain", "range", "start", "tuned"]));
        for (i, k) in self.keys.iter().enumerate() {
            md.push_str(&md::row([
                format!("`{k}`"),
                format!("[{}, {}]", sig4(self.lo[i]), sig4(self.hi[i])),
                sig4(s.gains[i]),
                format!("**{}**", sig4(b.gains[i])),
            ]));
        }
        md.push_str(
            "\nBefore and after, per point (completed runs only; a run that did not complete shows its status):\n\n",
        );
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
        md
    }

    /// `tune.json`: the start, the tuned gains and how the tuning stopped.
    fn tune_json(&self, log: &[Evaluation], best: Option<&Evaluation>, stopped: &str) -> Vec<u8> {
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
        (serde_json::to_string_pretty(&j).unwrap_or_default() + "\n").into_bytes()
    }

    /// The base scenario's text (its own file, comments kept) with the tuned gains.
    pub(super) fn tuned_text(&self, best: &Evaluation, start: Option<&Evaluation>) -> Result<String, StudyError> {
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
    /// Comment lines saying under which conditions the tuned objective holds: the study's
    /// settings, which the tuned scenario (the base's own text) does not carry.
    pub(super) fn conditions_header(&self) -> String {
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
