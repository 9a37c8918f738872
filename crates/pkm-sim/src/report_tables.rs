//! The report's main tables in Markdown: the paper's layout (TSM beside adaptive TSM), every
//! controller, the runs' notes.

use pkm_model::markdown as md;

use crate::metrics::{improvement, Metrics};
use crate::report::ScenarioReport;
use crate::run::RunResult;

/// A published row: who, RMSE_c (mm), RMSE_q (deg).
pub(crate) type PaperRow = (&'static str, f64, f64);

/// The paper's RMSE_c (mm) and RMSE_q (deg) of TSM and adaptive TSM, per table (docs/paper.md, "The paper's figures").
pub(crate) const PAPER_ROWS: [(&str, [PaperRow; 2]); 2] = [
    ("Table III", [("TSM", 0.2096, 0.0190), ("adaptive TSM", 0.0652, 0.0079)]),
    ("Table IV", [("TSM", 0.1640, 0.0173), ("adaptive TSM", 0.0669, 0.0080)]),
];

/// The published Tables III and IV, as printed in the paper: per metric row of [`ROWS`]
/// (RMSE_c [mm], RMSE_r [deg], RMSE_q [deg], E_τ [N·m]) the values of TSM and adaptive TSM and
/// the improvement (%) the paper prints (Table IV's RMSE_r improvement, 9.49 %, is not the one
/// its two values give, 8.67 %: the printed one is kept).
pub(crate) const PAPER_TABLES: [(&str, [[f64; 3]; 4]); 2] = [
    (
        "Table III",
        [
            [0.2096, 0.0652, 68.89],
            [0.0211, 0.0173, 18.01],
            [0.0190, 0.0079, 58.42],
            [4.2731e5, 4.0539e5, 5.13],
        ],
    ),
    (
        "Table IV",
        [
            [0.1640, 0.0669, 59.21],
            [0.0173, 0.0158, 9.49],
            [0.0173, 0.0080, 53.76],
            [4.2249e5, 4.2139e5, 0.26],
        ],
    ),
];

/// The paper's figure numbers of a paper table's scenario: Cartesian errors, torques,
/// estimates (the mapping of docs/simulation.md).
pub(crate) const PAPER_FIGURES: [(&str, [u32; 3]); 2] = [("Table III", [3, 4, 5]), ("Table IV", [6, 7, 8])];

/// A metric row of the tables: name, getter, format.
pub(crate) type Row = (&'static str, fn(&Metrics) -> f64, fn(f64) -> String);

pub(crate) const ROWS: [Row; 4] = [
    ("RMSE_c [mm]", |m| m.rmse_c_mm, |v| format!("{v:.4}")),
    ("RMSE_r [deg]", |m| m.rmse_r_deg, |v| format!("{v:.4}")),
    ("RMSE_q [deg]", |m| m.rmse_q_deg, |v| format!("{v:.4}")),
    ("E_τ [N·m]", |m| m.e_tau, |v| format!("{v:.4e}")),
];

pub(crate) fn fmt_s(t: f64) -> String {
    // seconds as written in a scenario: no trailing zeros
    let s = format!("{t:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// Tolerance (s) when comparing a window with what a run covered: one record period is
/// enough, half a millisecond is used.
pub(crate) const SPAN_TOL: f64 = 5e-4;

impl ScenarioReport {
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
        s.push_str(&self.paper_layout_markdown());
        s.push_str(&self.all_controllers_markdown());
        s.push_str(&self.run_notes_markdown());
        s.push_str(&self.ablation_markdown());
        s.push_str(&self.consistency_markdown());
        s
    }

    /// TSM beside adaptive TSM with the improvement, over the metric window and the steady
    /// window, when the scenario runs both (empty otherwise).
    fn paper_layout_markdown(&self) -> String {
        let mut s = String::new();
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
                s.push_str(&format!("{title}:\n\n"));
                s.push_str(&md::header(["", &a.label, &b.label, "Improvement"]));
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
                    s.push_str(&md::row([
                        name.to_string(),
                        cell(ma, a),
                        cell(mb, b),
                        imp.unwrap_or_else(|| "—".into()),
                    ]));
                }
                s.push('\n');
            }
        }
        s
    }

    /// Every controller's metrics, status and saturation shares.
    fn all_controllers_markdown(&self) -> String {
        let mut s = String::new();
        s.push_str("All controllers (Cartesian errors from the forward model of the measured joints; \"true\" from the simulated state; shares of the control steps with a command beyond the torque limit and a joint beyond the speed limit):\n\n");
        s.push_str(&md::header([
            "controller",
            "status",
            "RMSE_c [mm]",
            "RMSE_r [deg]",
            "RMSE_q [deg]",
            "E_τ [N·m]",
            "RMSE_c true [mm]",
            "max e_c [mm]",
            "max |τ| [N·m]",
            "torque TV [N·m]",
            "at τ limit",
            "over speed limit",
        ]));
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
            let mut line = vec![format!("{} (`{}`)", r.label, r.law), r.status.short()];
            line.extend(cells);
            line.push(share(r.saturation.torque_share, r.saturation.torque_steps));
            line.push(share(r.saturation.speed_share, r.saturation.speed_steps));
            s.push_str(&md::row(line));
        }
        s.push('\n');
        if partial_note {
            s.push_str("\\* over the part of the window the run covered before it stopped (see its status): not comparable with a completed run.\n\n");
        }
        s
    }

    /// The runs' warnings (saturation, series not written) and their estimates in words.
    fn run_notes_markdown(&self) -> String {
        let mut s = String::new();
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

/// The improvement cell between two runs' metrics: a percentage only between two completed
/// runs over the same span, "—" otherwise.
pub(crate) fn improvement_cell(
    a: &RunResult,
    ma: &Option<Metrics>,
    b: &RunResult,
    mb: &Option<Metrics>,
    get: fn(&Metrics) -> f64,
) -> String {
    match (ma, mb) {
        (Some(x), Some(y))
            if a.status.is_completed()
                && b.status.is_completed()
                && (x.span[0] - y.span[0]).abs() <= SPAN_TOL
                && (x.span[1] - y.span[1]).abs() <= SPAN_TOL =>
        {
            improvement(get(x), get(y)).map(|v| format!("{v:.2} %"))
        }
        _ => None,
    }
    .unwrap_or_else(|| "—".into())
}
