//! The figures of a scenario with many runs: one distinct colour per run, the same in every
//! figure and in the replay; legends that name every run drawn and sit beside the data; small
//! multiples for the joint errors; the paper's figure numbers on a paper run.

use pkm_sim::experiment::{run_scenarios, RunOptions, ScenarioReport};
use pkm_sim::plots::{run_color, scenario_figures, KeyStyle, Layout};
use pkm_sim::scenario;

/// paper-s1 with its 9 controllers, 0.3 s, figures and replay written.
fn nine_runs(dir: &std::path::Path) -> ScenarioReport {
    let (mut sc, _) = scenario::load("paper-s1").unwrap();
    sc.duration = 0.3;
    sc.outputs.zoom = [0.1, 0.3];
    sc.outputs.csv = false;
    let opts = RunOptions {
        quiet: true,
        ..RunOptions::default()
    };
    run_scenarios(&[(sc, None, dir.join("run"))], &opts).unwrap().remove(0)
}

struct Drawn {
    stem: String,
    title: String,
    legend: Vec<pkm_sim::plots::LegendEntry>,
    grid_rows: Option<usize>,
    panels: usize,
}

fn figures(rep: &ScenarioReport) -> Vec<Drawn> {
    let mut v = Vec::new();
    scenario_figures(rep, |stem, fig| {
        v.push(Drawn {
            stem: stem.to_string(),
            title: fig.title.clone(),
            legend: fig.legend(),
            grid_rows: match &fig.layout {
                Layout::Grid { rows, .. } => Some(rows.len()),
                Layout::Stack => None,
            },
            panels: fig.panels.len(),
        })
    });
    v
}

#[test]
fn every_run_has_its_own_colour_in_every_figure_and_in_the_replay() {
    // distinct colours, far beyond the 9 runs of the paper's scenarios
    let colors: Vec<_> = (0..40).map(run_color).collect();
    for i in 0..colors.len() {
        for j in i + 1..colors.len() {
            assert_ne!(colors[i], colors[j], "runs {i} and {j} share a colour");
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let rep = nine_runs(dir.path());
    assert_eq!(rep.results.len(), 9);
    let color_of = |label: &str| run_color(rep.results.iter().position(|r| r.label == label).unwrap());
    let figs = figures(&rep);
    for f in &figs {
        for e in f.legend.iter().filter(|e| e.style != KeyStyle::Dashed) {
            assert_eq!(
                e.color,
                color_of(&e.label),
                "{}: {} is not drawn in its colour",
                f.stem,
                e.label
            );
        }
    }
    // the replay carries the same colours
    let page = std::fs::read_to_string(rep.dir.join("replay.html")).unwrap();
    let header = pkm_sim::replay::read_embedded(&page).unwrap().header;
    for (i, r) in header.runs.iter().enumerate() {
        let c = run_color(i);
        assert_eq!(r.color, format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2), "{}", r.label);
    }
}

#[test]
fn legends_name_every_run_drawn_and_the_joint_errors_are_small_multiples() {
    let dir = tempfile::tempdir().unwrap();
    let rep = nine_runs(dir.path());
    let figs = figures(&rep);
    let labels: Vec<&str> = rep.results.iter().map(|r| r.label.as_str()).collect();
    let get = |stem: &str| {
        figs.iter()
            .find(|f| f.stem == stem)
            .unwrap_or_else(|| panic!("no {stem}"))
    };
    // the joint errors: one row per run (its name in its colour is the legend), one column per joint
    let eq = get("joint-errors");
    assert_eq!(eq.grid_rows, Some(9));
    assert_eq!(eq.panels, 9 * rep.dof);
    let names: Vec<&str> = eq.legend.iter().map(|e| e.label.as_str()).collect();
    assert_eq!(names, labels);
    // the zoom figures: the paper's two controllers, each once
    for stem in ["cartesian-errors", "torques"] {
        let names: Vec<&str> = get(stem).legend.iter().map(|e| e.label.as_str()).collect();
        assert_eq!(names, ["TSM", "Adaptive TSM"], "{stem}");
    }
    // the estimates: the run, and one entry per reference line (m_p and I_a)
    let est = get("estimates-adaptive-tsm");
    let names: Vec<&str> = est.legend.iter().map(|e| e.label.as_str()).collect();
    assert_eq!(names.len(), 1 + est.panels, "{names:?}");
    assert_eq!(names[0], "Adaptive TSM");
    assert!(
        names[1..].iter().all(|n| n.starts_with("plant's equivalent ")),
        "{names:?}"
    );
    assert!(
        names.iter().any(|n| n.contains("I_a")),
        "the I_a reference line has no entry: {names:?}"
    );
}

/// `(x, text)` of every `<text>` element of an SVG, and the largest x of its data lines.
fn svg_texts(svg: &str) -> Vec<(f64, String)> {
    let mut out = Vec::new();
    for part in svg.split("<text").skip(1) {
        let x = part
            .split("x=\"")
            .nth(1)
            .and_then(|s| s.split('"').next())
            .and_then(|s| s.parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        let text = part
            .split('>')
            .nth(1)
            .and_then(|s| s.split("</text").next())
            .unwrap_or("");
        let text = text
            .trim()
            .replace("&apos;", "'")
            .replace("&#39;", "'")
            .replace("&quot;", "\"")
            .replace("&lt;", "<")
            .replace("&gt;", ">")
            .replace("&amp;", "&");
        out.push((x, text));
    }
    out
}

#[test]
fn legends_are_drawn_beside_the_panels_never_over_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let rep = nine_runs(dir.path());
    for stem in ["cartesian-errors", "torques", "estimates-adaptive-tsm"] {
        let svg = std::fs::read_to_string(rep.dir.join(format!("{stem}.svg"))).unwrap();
        let figs = figures(&rep);
        let legend = &figs.iter().find(|f| f.stem == stem).unwrap().legend;
        let texts = svg_texts(&svg);
        // the panels' data: every polyline point left of the legend column
        let data_right = svg
            .split("<polyline")
            .skip(1)
            .filter_map(|p| p.split("points=\"").nth(1).and_then(|s| s.split('"').next()))
            // the legend's keys are 2-point lines; data lines have many points
            .filter(|pts| pts.split_whitespace().count() > 2)
            .flat_map(|pts| {
                pts.split_whitespace()
                    .filter_map(|xy| xy.split(',').next()?.parse::<f64>().ok())
                    .collect::<Vec<_>>()
            })
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(data_right.is_finite(), "{stem}: no data line in the SVG");
        for e in legend {
            let label = &e.label;
            let (x, _) = texts
                .iter()
                .find(|(_, t)| t == label)
                .unwrap_or_else(|| panic!("{stem}: legend entry {label:?} not drawn"));
            assert!(
                *x > data_right,
                "{stem}: legend entry {label:?} at x = {x} is over the data (which reaches x = {data_right})"
            );
        }
    }
}

#[test]
fn a_paper_run_numbers_the_figures_it_reproduces() {
    let dir = tempfile::tempdir().unwrap();
    let mut rep = nine_runs(dir.path());
    // a shortened run (`--duration` under the file's 100 s) reproduces no figure of the paper
    rep.file_duration = 100.0;
    assert!(figures(&rep).iter().all(|f| !f.title.starts_with("Fig.")));
    // as if run for its whole duration
    rep.file_duration = rep.scenario.duration;
    let figs = figures(&rep);
    let title = |stem: &str| figs.iter().find(|f| f.stem == stem).unwrap().title.clone();
    assert!(title("cartesian-errors").starts_with("Fig. 3 — paper-s1: Cartesian tracking errors"));
    assert!(title("torques").starts_with("Fig. 4 — paper-s1: control inputs"));
    assert!(title("estimates-adaptive-tsm").starts_with("Fig. 5 — "));
    // the ablation's variant and the all-controllers figure are not the paper's
    assert!(
        !title("estimates-adaptive-tsm-from-nominal").starts_with("Fig."),
        "{figs:?}",
        figs = figs.iter().map(|f| &f.stem).collect::<Vec<_>>()
    );
    assert!(!title("joint-errors").starts_with("Fig."));
    rep.scenario.paper = Some("Table IV".into());
    let figs = figures(&rep);
    assert!(figs.iter().any(|f| f.title.starts_with("Fig. 6 — ")));
    assert!(figs.iter().any(|f| f.title.starts_with("Fig. 8 — ")));
}
