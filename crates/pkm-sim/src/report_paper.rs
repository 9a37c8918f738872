//! The report's comparisons in Markdown: with the paper's tables and figures, the ablation of
//! the TSM → adaptive TSM step, and the consistency of RMSE_c with RMSE_q.

use pkm_control::ControllerConfig;
use pkm_model::markdown as md;

use crate::metrics::{improvement, Metrics};
use crate::naming::slug;
use crate::report::ScenarioReport;
use crate::report::MM_PER_DEG;
use crate::report_tables::{fmt_s, improvement_cell, PAPER_FIGURES, PAPER_ROWS, PAPER_TABLES, ROWS, SPAN_TOL};
use crate::run::RunResult;

impl ScenarioReport {
    /// True if this is a paper scenario run as the paper ran it (its whole duration, a 4-DOF
    /// robot): only then are its results set beside the published table and its figures
    /// labelled with the paper's numbers.
    fn is_paper_run(&self) -> bool {
        self.scenario.paper.is_some() && !self.duration_overridden() && self.dof == 4
    }

    /// The paper's figure a figure file of this run reproduces (`"Fig. 3"`), if any: for a
    /// paper run, `cartesian-errors.png` and `torques.png` are the paper's error and torque
    /// figures, and the estimates of the adaptive TSM run in the tables its estimates figure.
    pub fn paper_figure(&self, file: &str) -> Option<String> {
        if !self.is_paper_run() {
            return None;
        }
        let table = self.scenario.paper.as_deref()?;
        let [errors, torques, estimates] = PAPER_FIGURES.iter().find(|(t, _)| *t == table)?.1;
        let stem = file.rsplit_once('.').map_or(file, |(s, _)| s);
        let adaptive = self
            .find("adaptive-tsm")
            .map(|r| format!("estimates-{}", slug(&r.label)));
        let n = match stem {
            "cartesian-errors" => errors,
            "torques" => torques,
            s if adaptive.as_deref() == Some(s) => estimates,
            _ => return None,
        };
        Some(format!("Fig. {n}"))
    }

    /// TSM and adaptive TSM beside the paper's published table (III or IV), with the
    /// differences, for a paper scenario run over its whole duration; for a shortened run a
    /// sentence saying why there is no comparison; empty for other scenarios.
    pub fn paper_comparison_markdown(&self) -> String {
        let Some(table) = self.scenario.paper.as_deref() else {
            return String::new();
        };
        let Some((_, published)) = PAPER_TABLES.iter().find(|(t, _)| *t == table) else {
            return String::new();
        };
        let mut s = format!("### Beside the paper's {table}\n\n");
        if !self.is_paper_run() {
            s.push_str(&format!(
                "No comparison: the paper's {table} is over the whole {} s run of a 4-DOF robot, and this run {}.\n\n",
                fmt_s(self.file_duration),
                if self.duration_overridden() {
                    format!("lasted {} s", fmt_s(self.scenario.duration))
                } else {
                    format!("is of a {}-DOF robot", self.dof)
                }
            ));
            return s;
        }
        let (Some(a), Some(b)) = (self.find("tsm"), self.find("adaptive-tsm")) else {
            s.push_str(
                "No comparison: the paper's table needs a TSM and an adaptive TSM run; this run has not both.\n\n",
            );
            return s;
        };
        let w = self.scenario.metrics.window.unwrap_or([0.0, self.scenario.duration]);
        s.push_str(&format!(
            "pkm's {} and {} over [{}, {}] s beside the published values; \"difference\" is pkm − paper, relative to the paper's value (for the improvement, in percentage points).\n\n",
            a.label,
            b.label,
            fmt_s(w[0]),
            fmt_s(w[1])
        ));
        s.push_str(&md::header([
            "",
            &a.label,
            "paper",
            "difference",
            &b.label,
            "paper",
            "difference",
            "Improvement",
            "paper",
            "difference",
        ]));
        let value = |r: &RunResult, get: fn(&Metrics) -> f64| -> Option<f64> {
            r.metrics
                .as_ref()
                .filter(|m| r.status.is_completed() && m.covers_window(SPAN_TOL))
                .map(get)
        };
        let shown = |r: &RunResult, v: Option<f64>, f: fn(f64) -> String| match v {
            Some(v) => f(v),
            None if !r.status.is_completed() => r.status.short(),
            None => "n/a".into(),
        };
        let rel = |v: Option<f64>, paper: f64| match v {
            Some(v) => format!("{:+.1} %", 100.0 * (v - paper) / paper),
            None => "—".into(),
        };
        for ((name, get, f), [pa, pb, pi]) in ROWS.iter().zip(published) {
            let (va, vb) = (value(a, *get), value(b, *get));
            let imp = match (va, vb) {
                (Some(x), Some(y)) => improvement(x, y),
                _ => None,
            };
            s.push_str(&md::row([
                name.to_string(),
                shown(a, va, *f),
                f(*pa),
                rel(va, *pa),
                shown(b, vb, *f),
                f(*pb),
                rel(vb, *pb),
                imp.map(|v| format!("{v:.2} %")).unwrap_or_else(|| "—".into()),
                format!("{pi:.2} %"),
                imp.map(|v| format!("{:+.2} pts", v - pi)).unwrap_or_else(|| "—".into()),
            ]));
        }
        s.push('\n');
        s
    }

    /// The ablation of the TSM → adaptive TSM comparison, when the scenario has TSM and at
    /// least two adaptive TSM variants: the paper's step changes three things at once (the
    /// model on the desired instead of the measured state, no `ė` term in the control, and
    /// the adaptation); an adaptive TSM whose estimates are held at the nominal Θ (its bounds
    /// pinned there) and one adapting from the nominal Θ separate them. Empty otherwise.
    pub fn ablation_markdown(&self) -> String {
        let Some(tsm) = self.find("tsm") else {
            return String::new();
        };
        let variants: Vec<(&RunResult, &pkm_control::AdaptiveTsmGains)> = self
            .results
            .iter()
            .filter_map(|r| match self.scenario.controllers.get(&r.label) {
                Some(ControllerConfig::AdaptiveTsm(g)) => Some((r, g)),
                _ => None,
            })
            .collect();
        if variants.len() < 2 {
            return String::new();
        }
        let nominal = self.nominal_theta;
        let mut rows: Vec<(&RunResult, String, String, usize)> = variants
            .iter()
            .map(|(r, g)| {
                let (a, st, o) = describe_variant(g, &nominal);
                (*r, a, st, o)
            })
            .collect();
        rows.sort_by_key(|(_, _, _, o)| *o);
        let steady = self.scenario.metrics.steady_window;
        let cell = |r: &RunResult, m: &Option<Metrics>, get: fn(&Metrics) -> f64| {
            if !r.status.is_completed() {
                r.status.short()
            } else {
                m.as_ref()
                    .map(|m| format!("{:.4}", get(m)))
                    .unwrap_or_else(|| "n/a".into())
            }
        };
        let rmse_c: fn(&Metrics) -> f64 = |m| m.rmse_c_mm;
        let rmse_q: fn(&Metrics) -> f64 = |m| m.rmse_q_deg;
        let tv: fn(&Metrics) -> f64 = |m| m.torque_tv;
        let mut s = String::from(
            "\nAblation of the TSM → adaptive TSM step (TSM evaluates the model at the measured state and has an ė term in v; adaptive TSM evaluates it on the desired trajectory, has no ė term, and adapts):\n\n",
        );
        let (w0, w1) = match self.scenario.metrics.window {
            Some([a, b]) => (a, b),
            None => (0.0, self.scenario.duration),
        };
        let whole = format!("[{}, {}] s", fmt_s(w0), fmt_s(w1));
        let mut head = vec![
            "controller".to_string(),
            "model evaluated at".into(),
            "ė term".into(),
            "adaptation".into(),
            "Θ̂(0)".into(),
            format!("RMSE_c {whole} [mm]"),
            format!("RMSE_q {whole} [deg]"),
        ];
        if let Some([a, b]) = steady {
            head.push(format!("RMSE_c [{}, {}] s [mm]", fmt_s(a), fmt_s(b)));
            head.push(format!("RMSE_q [{}, {}] s [deg]", fmt_s(a), fmt_s(b)));
        }
        head.push("torque TV [N·m]".into());
        s.push_str(&md::header(head));
        let line = |r: &RunResult, model: &str, ed: &str, ad: &str, st: &str| {
            let mut l = vec![
                r.label.clone(),
                model.to_string(),
                ed.to_string(),
                ad.to_string(),
                st.to_string(),
                cell(r, &r.metrics, rmse_c),
                cell(r, &r.metrics, rmse_q),
            ];
            if steady.is_some() {
                l.push(cell(r, &r.steady, rmse_c));
                l.push(cell(r, &r.steady, rmse_q));
            }
            l.push(if r.status.is_completed() {
                r.metrics
                    .as_ref()
                    .map(|m| format!("{:.4e}", tv(m)))
                    .unwrap_or_else(|| "n/a".into())
            } else {
                r.status.short()
            });
            md::row(l)
        };
        s.push_str(&line(tsm, "measured state", "yes", "none", "nominal Θ"));
        for (r, a, st, _) in &rows {
            s.push_str(&line(r, "desired trajectory", "no", a, st));
        }
        s.push('\n');
        s.push_str(&ablation_steps_markdown(tsm, &rows, &whole, steady));
        s
    }

    /// The consistency of RMSE_c with RMSE_q: the bound `RMSE_c ≤ σ̄ RMSE_q` (see
    /// [`PositionSensitivity`](crate::report::PositionSensitivity)) beside the ratio of each completed run and, for a scenario
    /// that reproduces a paper table, of the paper's rows. Empty when the bound is unknown.
    pub fn consistency_markdown(&self) -> String {
        let Some(ps) = self.position_sensitivity else {
            return String::new();
        };
        let n = self.dof as f64;
        let bound_ref = ps.along_reference * MM_PER_DEG;
        let mut s = format!(
            "\nConsistency of RMSE_c with RMSE_q: to first order e_c = (∂p/∂q) e_q, so RMSE_c ≤ σ̄ · RMSE_q with σ̄ the largest singular value of ∂p/∂q (p the plate position). Along this reference σ̄ ≤ {:.4} m/rad (at t = {} s), so RMSE_c [mm] / RMSE_q [deg] ≤ **{bound_ref:.2}**",
            ps.along_reference,
            fmt_s(ps.along_reference_t)
        );
        if let Some(b) = ps.over_box {
            s.push_str(&format!(
                "; over the whole working box σ̄ ≤ {b:.4} m/rad, so any trajectory in it has a ratio ≤ **{:.2}**",
                b * MM_PER_DEG
            ));
        }
        s.push_str(&format!(
            ". With RMSE_q read per joint (eq 25 / √{}), the bounds are √{} times larger ({:.2}{}).\n\n",
            self.dof,
            self.dof,
            bound_ref * n.sqrt(),
            ps.over_box
                .map(|b| format!(", {:.2}", b * MM_PER_DEG * n.sqrt()))
                .unwrap_or_default()
        ));
        let mut head: Vec<String> = [
            "run",
            "RMSE_c [mm]",
            "RMSE_q eq 25 [deg]",
            "ratio",
            "RMSE_q per joint [deg]",
            "ratio",
        ]
        .map(String::from)
        .to_vec();
        head.extend((1..=self.dof).map(|j| format!("RMSE_q{j} [deg]")));
        s.push_str(&md::header(head));
        let blank = |first: Vec<String>| {
            let mut l = first;
            l.resize(6 + self.dof, String::new());
            md::row(l)
        };
        for r in &self.results {
            let Some(m) = r.metrics.as_ref().filter(|_| r.status.is_completed()) else {
                s.push_str(&blank(vec![
                    r.label.clone(),
                    if r.status.is_completed() {
                        "n/a".into()
                    } else {
                        r.status.short()
                    },
                ]));
                continue;
            };
            let ratio = |q: f64| {
                if q > 0.0 {
                    format!("{:.2}", m.rmse_c_mm / q)
                } else {
                    "—".into()
                }
            };
            let mut l = vec![
                r.label.clone(),
                format!("{:.4}", m.rmse_c_mm),
                format!("{:.4}", m.rmse_q_deg),
                ratio(m.rmse_q_deg),
                format!("{:.4}", m.rmse_q_per_joint_deg),
                ratio(m.rmse_q_per_joint_deg),
            ];
            l.extend(m.rmse_q_joint_deg.iter().map(|v| format!("{v:.4}")));
            s.push_str(&md::row(l));
        }
        let paper = self
            .scenario
            .paper
            .as_deref()
            .and_then(|p| PAPER_ROWS.iter().find(|(t, _)| *t == p))
            .filter(|_| self.dof == 4);
        if let Some((table, rows)) = paper {
            let bound = ps.over_box.unwrap_or(ps.along_reference) * MM_PER_DEG;
            for (who, c, q) in rows {
                s.push_str(&blank(vec![
                    format!("published {table}, {who}"),
                    format!("{c:.4}"),
                    format!("{q:.4}"),
                    format!("{:.2}", c / q),
                ]));
            }
            s.push('\n');
            let words: Vec<String> = rows
                .iter()
                .map(|(who, c, q)| {
                    let r = c / q;
                    let verdict = if r > bound * n.sqrt() {
                        "above both bounds"
                    } else if r > bound {
                        "above the eq-25 bound, within the per-joint one"
                    } else {
                        "within both bounds"
                    };
                    format!("{who} {r:.2} ({verdict})")
                })
                .collect();
            s.push_str(&format!(
                "The published {table} ratios: {}, against {bound:.2} for eq 25 and {:.2} per joint{}.\n",
                words.join(", "),
                bound * n.sqrt(),
                if ps.over_box.is_some() {
                    " (working-box bounds, which hold for any trajectory inside the box)"
                } else {
                    ""
                }
            ));
        }
        s
    }
}

/// An adaptive-TSM variant of the ablation in words: its adaptation ("off (held by its
/// bounds)", "on (m_p, …)"), its initial estimate ("nominal Θ", "m_p = 0", …) and its place in
/// the table (pinned, from nominal, from zero, other).
fn describe_variant(g: &pkm_control::AdaptiveTsmGains, nominal: &[f64; 4]) -> (String, String, usize) {
    let names = pkm_model::PARAM_NAMES;
    let rate = g.xi.as_array();
    let init = g.initial.as_array();
    let bounds = g.bounds.as_array();
    let adapted: Vec<usize> = (0..4).filter(|&j| rate[j].is_some_and(|v| v > 0.0)).collect();
    let pinned = !adapted.is_empty() && adapted.iter().all(|&j| bounds[j].is_some_and(|[lo, hi]| lo == hi));
    let start: Vec<f64> = adapted.iter().map(|&j| init[j].unwrap_or(0.0)).collect();
    let is_nominal = adapted
        .iter()
        .zip(&start)
        .all(|(&j, v)| (v - nominal[j]).abs() <= 1e-6 * nominal[j].abs().max(1e-12));
    let is_zero = start.iter().all(|v| *v == 0.0);
    let list: Vec<&str> = adapted.iter().map(|&j| names[j]).collect();
    let start_words = if is_nominal {
        "nominal Θ".to_string()
    } else if is_zero {
        format!("{} = 0", list.join(" = "))
    } else {
        adapted
            .iter()
            .zip(&start)
            .map(|(&j, v)| format!("{} = {v}", names[j]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let adaptation = if pinned {
        "off (held by its bounds)".to_string()
    } else {
        format!("on ({})", list.join(", "))
    };
    let order = match (pinned, is_nominal, is_zero) {
        (true, _, _) => 0,
        (false, true, _) => 1,
        (false, _, true) => 2,
        _ => 3,
    };
    (adaptation, start_words, order)
}

/// What each step of the ablation changes, between consecutive rows of the canonical chain
/// (TSM → pinned → from nominal → from zero): the improvement in RMSE_c over the metric window
/// `whole` and the steady window.
fn ablation_steps_markdown(
    tsm: &RunResult,
    rows: &[(&RunResult, String, String, usize)],
    whole: &str,
    steady: Option<[f64; 2]>,
) -> String {
    let mut s = String::new();
    let rmse_c: fn(&Metrics) -> f64 = |m| m.rmse_c_mm;
    // what each step changes, between consecutive rows of the canonical chain
    let find = |o: usize| rows.iter().find(|(_, _, _, x)| *x == o).map(|(r, _, _, _)| *r);
    let mut steps: Vec<(&str, &RunResult, &RunResult)> = Vec::new();
    if let Some(off) = find(0) {
        steps.push(("model on the desired trajectory and no ė term", tsm, off));
        if let Some(nom) = find(1) {
            steps.push(("adaptation, from the nominal Θ", off, nom));
        }
    }
    if let (Some(nom), Some(zero)) = (find(1), find(2)) {
        steps.push(("starting the adaptation from zero instead of the nominal Θ", nom, zero));
    }
    if let Some(zero) = find(2) {
        steps.push(("all three at once (the paper's comparison)", tsm, zero));
    }
    if !steps.is_empty() {
        s.push_str("Improvement in RMSE_c of each step (positive: the step lowers the error; only between completed runs over the same span):\n\n");
        for (what, a, b) in steps {
            let mut l = format!(
                "- {what} ({} → {}): {} over {whole}",
                a.label,
                b.label,
                improvement_cell(a, &a.metrics, b, &b.metrics, rmse_c)
            );
            if let Some([x, y]) = steady {
                l.push_str(&format!(
                    ", {} over [{}, {}] s",
                    improvement_cell(a, &a.steady, b, &b.steady, rmse_c),
                    fmt_s(x),
                    fmt_s(y)
                ));
            }
            s.push_str(&l);
            s.push('\n');
        }
    }
    s
}
