//! The results of one scenario ([`ScenarioReport`]) and their tables in Markdown: the
//! comparison with the paper, the ablation and the consistency checks. Written to files by
//! [`crate::output`]; drawn by [`crate::plots`].

use std::path::PathBuf;

use pkm_control::ControllerConfig;
use pkm_model::markdown as md;

use crate::metrics::{improvement, Metrics};
use crate::naming::slug;
use crate::run::RunResult;
use crate::scenario::Scenario;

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
    /// The controllers' nominal Θ (the robot description's), for the ablation table.
    pub nominal_theta: [f64; 4],
    /// How joint errors map to plate position errors along the reference and over the
    /// working box (the consistency bound of RMSE_c against RMSE_q).
    pub position_sensitivity: Option<PositionSensitivity>,
}

/// The largest singular value `σ̄` of `∂p/∂q` (the plate position `p = (x, y, z)` against the
/// joints: the first three rows of `J`), in m/rad. To first order `e_c = (∂p/∂q) e_q`, so over
/// any set of samples `RMSE_c ≤ σ̄ · RMSE_q` (eq 23 and eq 25, in consistent units).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PositionSensitivity {
    /// `max σ̄` over the reference samples (m/rad).
    pub along_reference: f64,
    /// The time (s) of that maximum.
    pub along_reference_t: f64,
    /// `max σ̄` over a grid of the robot's working box, 11 points per coordinate (m/rad): a
    /// bound for any trajectory inside the box.
    pub over_box: Option<f64>,
}

/// Degrees per radian over millimetres per metre: `RMSE_c [mm] / RMSE_q [deg] ≤ σ̄ · MM_PER_DEG`.
const MM_PER_DEG: f64 = 1e3 * std::f64::consts::PI / 180.0;

fn sigma_max_position<const N: usize>(j: &pkm_model::Matrix<N>) -> f64 {
    let jp = j.fixed_view::<3, N>(0, 0);
    let jjt: nalgebra::Matrix3<f64> = jp * jp.transpose();
    jjt.symmetric_eigenvalues().max().max(0.0).sqrt()
}

/// [`PositionSensitivity`] of a robot along a reference table (at most 50,000 of its stored
/// samples, evenly spaced) and over its working box. `None` for a robot with fewer than three
/// coordinates.
pub fn position_sensitivity<const N: usize>(
    robot: &pkm_model::Robot<N>,
    table: &crate::reference::ReferenceTable<N>,
) -> Option<PositionSensitivity> {
    if N < 3 || table.stored() == 0 {
        return None;
    }
    let stride = table.stored().div_ceil(50_000).max(1);
    let (mut best, mut best_t) = (0.0f64, 0.0);
    for k in (0..table.stored()).step_by(stride) {
        let r = table.sample(k);
        let kin = robot.kinematics(&r.q, &r.x);
        let sv = sigma_max_position(&kin.j);
        if sv > best {
            best = sv;
            best_t = k as f64 * table.ts;
        }
    }
    const GRID: usize = 11;
    let mut over_box: Option<f64> = None;
    let total = GRID.pow(N as u32);
    for idx in 0..total {
        let mut rest = idx;
        let x = pkm_model::Vector::<N>::from_fn(|i, _| {
            let g = rest % GRID;
            rest /= GRID;
            let (lo, hi) = (robot.workspace_min[i], robot.workspace_max[i]);
            lo + (hi - lo) * g as f64 / (GRID - 1) as f64
        });
        if let Ok(kin) = robot.kinematics_at_pose(&x, false) {
            let sv = sigma_max_position(&kin.j);
            over_box = Some(over_box.map_or(sv, |b| b.max(sv)));
        }
    }
    Some(PositionSensitivity {
        along_reference: best,
        along_reference_t: best_t,
        over_box,
    })
}

/// A published row: who, RMSE_c (mm), RMSE_q (deg).
type PaperRow = (&'static str, f64, f64);

/// The paper's RMSE_c (mm) and RMSE_q (deg) of TSM and adaptive TSM, per table (docs/paper.md, "The paper's figures").
const PAPER_ROWS: [(&str, [PaperRow; 2]); 2] = [
    ("Table III", [("TSM", 0.2096, 0.0190), ("adaptive TSM", 0.0652, 0.0079)]),
    ("Table IV", [("TSM", 0.1640, 0.0173), ("adaptive TSM", 0.0669, 0.0080)]),
];

/// The published Tables III and IV, as printed in the paper: per metric row of [`ROWS`]
/// (RMSE_c [mm], RMSE_r [deg], RMSE_q [deg], E_τ [N·m]) the values of TSM and adaptive TSM and
/// the improvement (%) the paper prints (Table IV's RMSE_r improvement, 9.49 %, is not the one
/// its two values give, 8.67 %: the printed one is kept).
const PAPER_TABLES: [(&str, [[f64; 3]; 4]); 2] = [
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
const PAPER_FIGURES: [(&str, [u32; 3]); 2] = [("Table III", [3, 4, 5]), ("Table IV", [6, 7, 8])];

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
        s.push_str(&self.ablation_markdown());
        s.push_str(&self.consistency_markdown());
        s
    }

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
        let names = pkm_model::PARAM_NAMES;
        // (pinned: adaptation off, initial estimate in words, order for the table)
        let describe = |g: &pkm_control::AdaptiveTsmGains| {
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
        };
        let mut rows: Vec<(&RunResult, String, String, usize)> = variants
            .iter()
            .map(|(r, g)| {
                let (a, st, o) = describe(g);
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
        let imp =
            |a: &RunResult, ma: &Option<Metrics>, b: &RunResult, mb: &Option<Metrics>, get: fn(&Metrics) -> f64| {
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
                    imp(a, &a.metrics, b, &b.metrics, rmse_c)
                );
                if let Some([x, y]) = steady {
                    l.push_str(&format!(
                        ", {} over [{}, {}] s",
                        imp(a, &a.steady, b, &b.steady, rmse_c),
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

    /// The consistency of RMSE_c with RMSE_q: the bound `RMSE_c ≤ σ̄ RMSE_q` (see
    /// [`PositionSensitivity`]) beside the ratio of each completed run and, for a scenario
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
