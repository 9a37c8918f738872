//! The figures of a scenario: the paper's Fig. 3-8 and the whole-run envelopes.

use plotters::prelude::*;

use crate::palette::run_color;
use crate::plots::figure::{tick_label, Figure, Layout, Panel, Trace};
use crate::plots::save::save_figure;
use crate::report::ScenarioReport;
use crate::run::{Envelope, RunResult};

/// Merges the buckets of signal `j` of an envelope to at most `max` points (min of the mins,
/// max of the maxes): every extreme survives.
pub(crate) fn reduce(env: &Envelope, j: usize, max: usize, scale: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = env.len();
    let g = n.div_ceil(max.max(1)).max(1);
    let mut t = Vec::with_capacity(n / g + 1);
    let mut lo = Vec::with_capacity(n / g + 1);
    let mut hi = Vec::with_capacity(n / g + 1);
    let times = env.times();
    for start in (0..n).step_by(g) {
        let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in start..(start + g).min(n) {
            let (l, h) = env.get(k, j);
            a = a.min(l);
            b = b.max(h);
        }
        t.push(times[start]);
        lo.push(a * scale);
        hi.push(b * scale);
    }
    (t, lo, hi)
}

/// Points per whole-run trace: about two per pixel column of a 900 px figure.
const ENVELOPE_POINTS: usize = 1800;

fn band<'a>(r: &'a RunResult, color: RGBColor, env: &Envelope, j: usize) -> Trace<'a> {
    let (t, lo, hi) = reduce(env, j, ENVELOPE_POINTS, 1.0);
    Trace::Band {
        name: r.label.as_str(),
        color,
        t,
        lo,
        hi,
    }
}

/// `(title, file)` of each figure drawn, and `(path, error in words)` of each that failed.
pub type Figures = (Vec<(String, String)>, Vec<(String, String)>);

/// The numbers of the paper's figures a scenario reproduces (Cartesian errors, control
/// inputs, estimates): for the paper's scenarios run for their whole duration on a 4-DOF robot.
pub fn paper_figures(rep: &ScenarioReport) -> Option<[u32; 3]> {
    if rep.duration_overridden() || rep.dof != 4 {
        return None;
    }
    match rep.scenario.paper.as_deref()? {
        "Table III" => Some([3, 4, 5]),
        "Table IV" => Some([6, 7, 8]),
        _ => None,
    }
}

/// "Fig. N — " before the title of a figure that reproduces the paper's Fig. N.
fn numbered(fig: Option<u32>, title: String) -> String {
    match fig {
        Some(n) => format!("Fig. {n} — {title}"),
        None => title,
    }
}

/// Every figure of a scenario, not yet drawn: Cartesian errors and control inputs of the
/// paper's two controllers on the zoom window, the estimates of each adaptive run, and the
/// joint errors of every run as small multiples. Each run has its colour
/// ([`run_color`] of its place in the scenario) in every figure.
pub fn scenario_figures(rep: &ScenarioReport, mut f: impl FnMut(&str, &Figure)) {
    let n = rep.dof;
    let name = &rep.scenario.name;
    let color_of = |r: &RunResult| color_of(rep, r);
    // The paper's figures compare TSM and adaptive TSM (the first run of each law: further
    // variants, such as the ablation's, are in the tables); other controllers go in their own.
    let paper: Vec<&RunResult> = ["tsm", "adaptive-tsm"]
        .iter()
        .filter_map(|law| rep.results.iter().find(|r| r.law == *law))
        .collect();
    let numbers = paper_figures(rep).filter(|_| paper.len() == 2);
    let main: Vec<&RunResult> = if paper.is_empty() {
        rep.results.iter().collect()
    } else {
        paper
    };
    let [z0, z1] = rep.scenario.outputs.zoom;
    let fallback = main.iter().find_map(|r| r.plots.zoom_fallback);
    let zoom_note = match fallback {
        Some([a, b]) => format!(
            ", last {} s of the run (it ended before the zoom window [{z0}, {z1}] s)",
            tick_label(b - a, 2)
        ),
        None => format!(", [{z0}, {z1}] s"),
    };
    let zoom_range = Some(fallback.map_or((z0, z1), |[a, b]| (a, b)));
    let events = &rep.payload_events;
    let labels = ["e_x [mm]", "e_y [mm]", "e_z [mm]", "e_α [deg]"];
    let zoom_panels = |label: &dyn Fn(usize) -> String, value: &dyn Fn(&RunResult, usize) -> Vec<f64>| -> Vec<Panel> {
        (0..n)
            .map(|i| {
                let mut p = Panel::new(
                    label(i),
                    main.iter()
                        .map(|r| Trace::Line {
                            name: r.label.as_str(),
                            color: color_of(r),
                            t: r.plots.zoom_t.as_slice(),
                            y: value(r, i),
                        })
                        .collect(),
                );
                p.vlines = events.clone();
                p
            })
            .collect()
    };
    let err_panels = zoom_panels(&|i| labels[i].to_string(), &|r, i| {
        r.plots.zoom_ex.iter().map(|v| v[i]).collect()
    });
    f(
        "cartesian-errors",
        &Figure {
            title: numbered(
                numbers.map(|x| x[0]),
                format!("{name}: Cartesian tracking errors (measured){zoom_note}"),
            ),
            panels: &err_panels,
            layout: Layout::Stack,
            x_range: zoom_range,
        },
    );
    let tau_panels = zoom_panels(&|i| format!("Γ{} [N·m]", i + 1), &|r, i| {
        r.plots.zoom_tau.iter().map(|v| v[i]).collect()
    });
    f(
        "torques",
        &Figure {
            title: numbered(numbers.map(|x| x[1]), format!("{name}: control inputs{zoom_note}")),
            panels: &tau_panels,
            layout: Layout::Stack,
            x_range: zoom_range,
        },
    );
    let whole = Some((0.0, rep.scenario.duration));
    let first_adaptive = main.iter().find(|r| r.law == "adaptive-tsm").map(|r| r.label.as_str());
    // the paper's estimates figure is that of the first adaptive TSM run
    let estimates_number = |r: &RunResult| {
        numbers
            .filter(|_| first_adaptive == Some(r.label.as_str()))
            .map(|x| x[2])
    };
    estimate_figures(rep, &estimates_number, &mut f);
    let eq_panels: Vec<Panel> = rep
        .results
        .iter()
        .flat_map(|r| (0..n).map(move |i| (r, i)))
        .map(|(r, i)| {
            Panel::new(
                format!("e_q{} [deg]", i + 1),
                vec![band(r, color_of(r), &r.plots.slow_eq, i)],
            )
        })
        .collect();
    f(
        "joint-errors",
        &Figure {
            title: format!("{name}: joint errors [deg], min/max of every control step per 10 ms"),
            panels: &eq_panels,
            layout: Layout::Grid {
                rows: rep.results.iter().map(|r| (r.label.clone(), color_of(r))).collect(),
                columns: (0..n).map(|i| format!("e_q{} [deg]", i + 1)).collect(),
            },
            x_range: whole,
        },
    );
}

/// Draws every figure of a scenario; returns `(title, file)` pairs for the report and the
/// files that could not be written.
pub fn draw_all(rep: &ScenarioReport) -> Figures {
    let mut out = Vec::new();
    let mut failures = Vec::new();
    scenario_figures(rep, |stem, fig| {
        save_figure(&rep.dir, stem, fig, &mut out, &mut failures)
    });
    (out, failures)
}

/// The colour of a run: that of its place in the scenario.
fn color_of(rep: &ScenarioReport, r: &RunResult) -> RGBColor {
    run_color(rep.results.iter().position(|x| std::ptr::eq(x, r)).unwrap_or(0))
}

/// The estimates of each adaptive run over the whole run (the parameters that moved), with the
/// plant's equivalent value of each; `number_of` gives a run's paper figure number.
fn estimate_figures(
    rep: &ScenarioReport,
    number_of: &dyn Fn(&RunResult) -> Option<u32>,
    f: &mut impl FnMut(&str, &Figure),
) {
    let name = &rep.scenario.name;
    let whole = Some((0.0, rep.scenario.duration));
    for r in rep.results.iter().filter(|r| !r.plots.slow_theta.is_empty()) {
        let env = &r.plots.slow_theta;
        let panels: Vec<Panel> = (0..4)
            .filter(|&j| {
                let first = env.get(0, j).0;
                (0..env.len()).any(|b| env.get(b, j) != (first, first))
            })
            .map(|j| {
                let (pname, unit) = (pkm_model::PARAM_NAMES[j], pkm_model::PARAM_UNITS[j]);
                let mut p = Panel::new(format!("{pname} [{unit}]"), vec![band(r, color_of(rep, r), env, j)]);
                p.hlines.push((
                    format!("plant's equivalent {pname} = {:.5} {unit}", rep.plant_theta[j]),
                    rep.plant_theta[j],
                ));
                p
            })
            .collect();
        if !panels.is_empty() {
            let stem = format!("estimates-{}", crate::naming::slug(&r.label));
            let number = number_of(r);
            f(
                &stem,
                &Figure {
                    title: numbered(number, format!("{name}: estimated parameters, {}", r.label)),
                    panels: &panels,
                    layout: Layout::Stack,
                    x_range: whole,
                },
            );
        }
    }
}
