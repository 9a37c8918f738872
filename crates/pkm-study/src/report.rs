//! `report.md` of a study, built from its rows only (so that a merge of shards writes the same
//! report as a single machine): per sweep, each metric against its axis (one line per
//! controller, the spread of the draws as a band), two axes as heat maps, Monte Carlo
//! distributions as box plots, the improvement of one controller over another as a
//! distribution, the best and worst cases, and the runs that did not complete.
//!
//! Numbers come from completed runs only; an improvement is computed only between two completed
//! runs of the same point over the same span.

use std::collections::BTreeMap;
use std::path::Path;

use pkm_model::markdown::cell;

use crate::charts::{self, quantile, Chart, Line};
use crate::columns::Columns;
use crate::files::slug;
use crate::fmt::{plain, sig4};
use crate::results::Row;
use crate::study::{Group, Study};

/// The metrics a report shows: the spec's, or RMSE_c over the metric window (and the steady
/// window, if the study has one) and the settle time of each adapted parameter.
pub fn report_metrics(study: &Study, rows: &[Row]) -> Vec<String> {
    if !study.spec.report.metrics.is_empty() {
        return study.spec.report.metrics.clone();
    }
    let cols = Columns::new(study.dof);
    let mut m = vec!["rmse_c_mm".to_string()];
    // the steady window, when some run recorded samples in it
    if rows.iter().any(|r| cols.num(r.record, "steady_rmse_c_mm").is_some()) {
        m.push("steady_rmse_c_mm".into());
    }
    for p in pkm_model::PARAM_NAMES {
        let c = format!("settle_{p}_s");
        if rows.iter().any(|r| cols.num(r.record, &c).is_some()) {
            m.push(c);
        }
    }
    m
}

/// The pair compared (`improvement of b over a`): the spec's, or the first TSM and the first
/// adaptive TSM.
pub fn compare_pair(study: &Study) -> Option<(usize, usize)> {
    let find = |l: &str| study.labels.iter().position(|x| x == l);
    if study.spec.report.compare.len() == 2 {
        return Some((
            find(&study.spec.report.compare[0])?,
            find(&study.spec.report.compare[1])?,
        ));
    }
    let law = |w: &str| study.laws.iter().position(|l| l == w);
    Some((law("tsm")?, law("adaptive-tsm")?))
}

/// A metric's label in words.
pub fn metric_label(m: &str) -> String {
    let (steady, base) = match m.strip_prefix("steady_") {
        Some(b) => (true, b),
        None => (false, m),
    };
    let unit = |u: &str| match u {
        "mm" => " [mm]",
        "deg" => " [deg]",
        "Nm" => " [N·m]",
        "s" => " [s]",
        "pct" => " [%]",
        _ => "",
    };
    let (name, u) = match base.rsplit_once('_') {
        Some((n, u)) if matches!(u, "mm" | "deg" | "Nm" | "s" | "pct") => (n, unit(u)),
        _ => (base, ""),
    };
    for p in pkm_model::PARAM_NAMES {
        if name == format!("settle_{p}") {
            return format!("settle time of {p}{u}");
        }
        if name == format!("ripple_{p}") {
            return format!("ripple of {p}{u}");
        }
        if base == format!("final_{p}") {
            return format!("final {p}");
        }
    }
    let pretty = match name {
        "rmse_c" => "RMSE_c".to_string(),
        "rmse_r" => "RMSE_r".to_string(),
        "rmse_q" => "RMSE_q".to_string(),
        "e_tau" => "E_τ".to_string(),
        "torque_tv" => "torque TV".to_string(),
        "max_tau" => "max |τ|".to_string(),
        other => other.replace('_', " "),
    };
    format!("{pretty}{u}{}", if steady { " (steady window)" } else { "" })
}

/// The span columns of a metric, when it is one of a window.
fn span_columns(metric: &str) -> Option<(&'static str, &'static str)> {
    let windowed = ["rmse", "e_tau", "max_", "torque_tv", "samples"];
    let base = metric.strip_prefix("steady_").unwrap_or(metric);
    if !windowed.iter().any(|w| base.starts_with(w)) {
        return None;
    }
    Some(if metric.starts_with("steady_") {
        ("steady_span_start_s", "steady_span_end_s")
    } else {
        ("span_start_s", "span_end_s")
    })
}

/// The improvement (%) of `b` over `a` on `metric`, if both completed over the same span.
pub fn paired_improvement(cols: &Columns, a: &Row, b: &Row, metric: &str) -> Option<f64> {
    if cols.text(a.record, "status") != "completed" || cols.text(b.record, "status") != "completed" {
        return None;
    }
    match span_columns(metric) {
        Some((s0, s1)) => {
            for c in [s0, s1] {
                let (x, y) = (cols.num(a.record, c)?, cols.num(b.record, c)?);
                if (x - y).abs() > 5e-4 {
                    return None;
                }
            }
        }
        None => {
            if (cols.num(a.record, "t_end_s")? - cols.num(b.record, "t_end_s")?).abs() > 5e-4 {
                return None;
            }
        }
    }
    pkm_sim::metrics::improvement(cols.num(a.record, metric)?, cols.num(b.record, metric)?)
}

struct Agg {
    values: Vec<f64>,
    total: usize,
    statuses: BTreeMap<String, usize>,
}

impl Agg {
    fn new() -> Self {
        Self {
            values: Vec::new(),
            total: 0,
            statuses: BTreeMap::new(),
        }
    }

    fn push(&mut self, cols: &Columns, r: &Row, metric: &str) {
        self.total += 1;
        let st = cols.text(r.record, "status");
        if st == "completed" {
            if let Some(v) = cols.num(r.record, metric) {
                self.values.push(v);
            }
        } else {
            *self.statuses.entry(st.to_string()).or_default() += 1;
        }
    }

    fn mean(&self) -> Option<f64> {
        (!self.values.is_empty()).then(|| self.values.iter().sum::<f64>() / self.values.len() as f64)
    }

    fn range(&self) -> Option<(f64, f64)> {
        let lo = self.values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self.values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo <= hi).then_some((lo, hi))
    }

    fn cell(&self) -> String {
        let mut s = match (self.values.len(), self.mean(), self.range()) {
            (0, _, _) => String::new(),
            (1, Some(m), _) => sig4(m),
            (_, Some(m), Some((lo, hi))) => format!("{} [{}, {}]", sig4(m), sig4(lo), sig4(hi)),
            _ => String::new(),
        };
        if !self.statuses.is_empty() {
            let st: Vec<String> = self.statuses.iter().map(|(k, n)| format!("{n} {k}")).collect();
            if s.is_empty() {
                s = st.join(", ");
            } else {
                s.push_str(&format!(" ({})", st.join(", ")));
            }
        }
        if s.is_empty() {
            "n/a".into()
        } else {
            s
        }
    }
}

/// Writes `report.md` and its figures into `dir`; returns the files that could not be written.
pub fn write_report(study: &Study, rows: &[Row], dir: &Path) -> Vec<(String, String)> {
    let c = Ctx {
        study,
        rows,
        cols: Columns::new(study.dof),
        metrics: report_metrics(study, rows),
        pair: compare_pair(study),
        dir,
    };
    let mut out = Out {
        md: String::new(),
        failures: Vec::new(),
    };
    header(&c, &mut out);
    for (gi, g) in study.groups.iter().enumerate() {
        group(&c, gi, g, &mut out);
    }
    improvement(&c, &mut out);
    best_and_worst(&c, &mut out);
    incomplete(&c, &mut out);
    let Out { md, mut failures } = out;
    if let Err(e) = pkm_sim::output::write_atomic(&dir.join("report.md"), md.as_bytes()) {
        failures.extend(crate::error::write_failures(e));
    }
    failures
}

/// What every section of the report reads.
struct Ctx<'a> {
    study: &'a Study,
    rows: &'a [Row<'a>],
    cols: Columns,
    metrics: Vec<String>,
    pair: Option<(usize, usize)>,
    dir: &'a Path,
}

/// The report as it is written, and the figures that could not be.
struct Out {
    md: String,
    failures: Vec<(String, String)>,
}

/// The rows of one group, its name as a file stem.
struct GroupRows<'a, 'r> {
    g: &'a Group,
    rows: Vec<&'a Row<'r>>,
    name: String,
}

/// One group (a sweep, the grid, or the draws): its heading, its axes and its tables and
/// figures by the number of its axes, and the metrics no run of it has.
fn group(c: &Ctx, gi: usize, g: &Group, out: &mut Out) {
    let (study, rows) = (c.study, c.rows);
    let md = &mut out.md;
    let grows: Vec<&Row> = rows.iter().filter(|r| r.point.group == gi).collect();
    let gname = g.name.clone().unwrap_or_else(|| {
        if g.axes.is_empty() {
            "draws".into()
        } else {
            "grid".into()
        }
    });
    let heading = match (&g.name, g.axes.len()) {
        (Some(n), _) => format!("## Sweep `{n}`"),
        (None, 0) if study.spec.monte_carlo.is_some() => "## Monte Carlo".to_string(),
        (None, 0) => "## The study's point".to_string(),
        (None, _) => "## The grid".to_string(),
    };
    md.push_str(&format!("{heading}\n\n"));
    let axis_names: Vec<&str> = g.axes.iter().map(|&c| study.columns[c].name.as_str()).collect();
    if !axis_names.is_empty() {
        md.push_str(&format!(
            "Axes: {}.\n\n",
            axis_names
                .iter()
                .map(|a| format!("`{a}`"))
                .collect::<Vec<_>>()
                .join(" × ")
        ));
    }

    let gr = GroupRows {
        g,
        rows: grows,
        name: gname,
    };
    let mut skipped: Vec<String> = Vec::new();
    match g.axes.len() {
        0 => draws(c, &gr, &mut skipped, out),
        1 => one_axis(c, &gr, &mut skipped, out),
        2 => two_axes(c, &gr, out),
        _ => more_axes(c, &gr, out),
    }
    let md = &mut out.md;
    if !skipped.is_empty() {
        md.push_str(&format!(
            "Not shown above, since no run here has a value of it: {} (a column of `results.csv`).\n\n",
            skipped
                .iter()
                .map(|m| format!("{} (`{m}`)", metric_label(m)))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
}

/// The title, the study's conditions and the status of its runs per controller.
fn header(c: &Ctx, out: &mut Out) {
    let study = c.study;
    let rows = c.rows;
    let cols = &c.cols;
    let md = &mut out.md;
    md.push_str(&format!("# Study: {}\n\n", study.spec.name));
    if !study.spec.description.is_empty() {
        md.push_str(&format!("{}\n\n", study.spec.description));
    }
    let sc0 = &study.runs[0].scenario;
    let window = sc0.metrics.window.unwrap_or([0.0, sc0.duration]);
    md.push_str(&format!(
        "pkm {} · study hash `{}` · base scenario `{}` · {} points × {} controllers, {} distinct runs · {} s at {} Hz · metric window [{}, {}] s{}\n\n",
        env!("CARGO_PKG_VERSION"),
        &study.hash[..16],
        study.spec.base,
        study.points.len(),
        study.labels.len(),
        study.runs.len(),
        plain(sc0.duration),
        plain(sc0.control_rate),
        plain(window[0]),
        plain(window[1]),
        sc0.metrics
            .steady_window
            .map(|[a, b]| format!(", steady window [{}, {}] s", plain(a), plain(b)))
            .unwrap_or_default()
    ));
    // status counts per controller
    let expected = study.points.len();
    md.push_str("| controller | rows | completed | other statuses | not run yet |\n|---|---|---|---|---|\n");
    for (ci, l) in study.labels.iter().enumerate() {
        let mine: Vec<&Row> = rows.iter().filter(|r| r.controller == ci).collect();
        let done = mine
            .iter()
            .filter(|r| cols.text(r.record, "status") == "completed")
            .count();
        let mut other: BTreeMap<&str, usize> = BTreeMap::new();
        for r in &mine {
            let s = cols.text(r.record, "status");
            if s != "completed" {
                *other.entry(s).or_default() += 1;
            }
        }
        let other: Vec<String> = other.iter().map(|(k, n)| format!("{n} {k}")).collect();
        md.push_str(&format!(
            "| {} (`{}`) | {} | {done} | {} | {} |\n",
            cell(l),
            study.laws[ci],
            mine.len(),
            if other.is_empty() {
                "—".into()
            } else {
                other.join(", ")
            },
            expected - mine.len()
        ));
    }
    md.push_str("\nCells: the value of a completed run, or the mean [min, max] over the draws and replications of a point; runs that did not complete are counted beside it and never averaged in. Improvements are given only between completed runs of the same point over the same span. Every number is in `results.csv`.\n\n");
}

/// A group without axes: the distribution of each metric over the draws per controller (a
/// table and box plots), and each metric against each drawn value.
fn draws(c: &Ctx, gr: &GroupRows, skipped: &mut Vec<String>, out: &mut Out) {
    let study = c.study;
    let cols = &c.cols;
    let metrics = c.metrics.clone();
    let dir = c.dir;
    let grows = gr.rows.clone();
    let gname = gr.name.as_str();
    let md = &mut out.md;
    let failures = &mut out.failures;
    // distributions
    for m in &metrics {
        let groups: Vec<(String, Vec<f64>)> = study
            .labels
            .iter()
            .enumerate()
            .map(|(ci, l)| {
                let v = grows
                    .iter()
                    .filter(|r| r.controller == ci && cols.text(r.record, "status") == "completed")
                    .filter_map(|r| cols.num(r.record, m))
                    .collect();
                (l.clone(), v)
            })
            .collect();
        if groups.iter().all(|(_, v)| v.is_empty()) {
            skipped.push(m.clone());
            continue;
        }
        md.push_str(&format!("{}:\n\n| controller | n | mean | std | min | 5 % | median | 95 % | max |\n|---|---|---|---|---|---|---|---|---|\n", metric_label(m)));
        for (l, v) in groups.iter().filter(|(_, v)| !v.is_empty()) {
            md.push_str(&format!("| {} | {} |\n", cell(l), stats_cells(v)));
        }
        md.push('\n');
        let stem = format!("{}-{}", slug(gname), slug(m));
        if let Some(f) = charts::save(
            dir,
            &stem,
            &format!("{}: {} over the draws", study.spec.name, metric_label(m)),
            &Chart::Boxes {
                y_label: metric_label(m),
                groups: groups.iter().filter(|(_, v)| !v.is_empty()).cloned().collect(),
            },
            failures,
        ) {
            md.push_str(&format!("![{}]({f})\n\n", metric_label(m)));
        }
        // and against each drawn value: where a controller gains or loses
        for (ci, col) in study.columns.iter().enumerate().filter(|(_, c)| c.drawn) {
            let lines: Vec<Line> = study
                .labels
                .iter()
                .enumerate()
                .map(|(k, l)| {
                    let mut pts: Vec<(f64, f64, f64, f64)> = grows
                        .iter()
                        .filter(|r| r.controller == k && cols.text(r.record, "status") == "completed")
                        .filter_map(|r| {
                            let x = r.point.numbers[ci]?;
                            let y = cols.num(r.record, m)?;
                            Some((x, y, y, y))
                        })
                        .collect();
                    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                    Line {
                        name: l.clone(),
                        points: pts,
                    }
                })
                .filter(|l| !l.points.is_empty())
                .collect();
            if lines.is_empty() {
                continue;
            }
            let stem = format!("{}-{}-by-{}", slug(gname), slug(m), slug(&col.name));
            if let Some(f) = charts::save(
                dir,
                &stem,
                &format!(
                    "{}: {} against {} (each draw)",
                    study.spec.name,
                    metric_label(m),
                    col.name
                ),
                &Chart::Lines {
                    x_label: col.name.clone(),
                    y_label: metric_label(m),
                    log_x: false,
                    lines,
                },
                failures,
            ) {
                md.push_str(&format!("![{} against {}]({f})\n\n", metric_label(m), col.name));
            }
        }
    }
}

/// A one-axis group: each metric against the axis, a table and a line per controller (the
/// spread over draws and replications as a band), and the improvement at each value.
fn one_axis(c: &Ctx, gr: &GroupRows, skipped: &mut Vec<String>, out: &mut Out) {
    let study = c.study;
    let cols = &c.cols;
    let metrics = c.metrics.clone();
    let pair = c.pair;
    let dir = c.dir;
    let g = gr.g;
    let grows = gr.rows.clone();
    let gname = gr.name.as_str();
    let md = &mut out.md;
    let failures = &mut out.failures;
    let col = g.axes[0];
    let n_values = g.cells[0].len();
    let numeric: Vec<Option<f64>> = g.numbers[0].clone();
    let all_numeric = numeric.iter().all(|x| x.is_some());
    for m in &metrics {
        // controllers that have no value of this metric anywhere (TSM has no settle
        // time) are left out of its table
        let shown: Vec<usize> = (0..study.labels.len())
            .filter(|&ci| {
                grows.iter().any(|r| {
                    r.controller == ci
                        && (cols.num(r.record, m).is_some() || cols.text(r.record, "status") != "completed")
                })
            })
            .collect();
        if shown.is_empty() {
            skipped.push(m.clone());
            continue;
        }
        let pair = pair.filter(|(a, b)| shown.contains(a) && shown.contains(b));
        let mut table = format!(
            "{} against `{}`:\n\n| {} |",
            metric_label(m),
            study.columns[col].name,
            cell(&study.columns[col].name)
        );
        let mut rule = String::from("|---|");
        for &ci in &shown {
            table.push_str(&format!(" {} |", cell(&study.labels[ci])));
            rule.push_str("---|");
        }
        if let Some((a, b)) = pair {
            table.push_str(&format!(
                " {} |",
                cell(&format!("{} over {}", study.labels[b], study.labels[a]))
            ));
            rule.push_str("---|");
        }
        table.push('\n');
        table.push_str(&rule);
        table.push('\n');
        let mut lines: Vec<Line> = study
            .labels
            .iter()
            .map(|l| Line {
                name: l.clone(),
                points: Vec::new(),
            })
            .collect();
        let mut any = false;
        for v in 0..n_values {
            table.push_str(&format!("| {} |", cell(&g.cells[0][v])));
            for &ci in &shown {
                let mut agg = Agg::new();
                for r in grows.iter().filter(|r| r.controller == ci && r.point.grid[0] == v) {
                    agg.push(cols, r, m);
                }
                table.push_str(&format!(" {} |", agg.cell()));
                if let (Some(mean), Some((lo, hi))) = (agg.mean(), agg.range()) {
                    let x = if all_numeric {
                        numeric[v].unwrap_or(v as f64)
                    } else {
                        v as f64
                    };
                    lines[ci].points.push((x, mean, lo, hi));
                    any = true;
                }
            }
            if let Some((a, b)) = pair {
                let imps = paired(cols, &grows, a, b, m, |r| r.point.grid[0] == v);
                table.push_str(&format!(" {} |", imp_cell(&imps)));
            }
            table.push('\n');
        }
        md.push_str(&table);
        md.push('\n');
        if any {
            let xs: Vec<f64> = numeric.iter().flatten().copied().collect();
            let log_x = all_numeric
                && xs.iter().all(|x| *x > 0.0)
                && xs.iter().copied().fold(0.0, f64::max) / xs.iter().copied().fold(f64::INFINITY, f64::min) >= 50.0;
            let x_label = if all_numeric {
                study.columns[col].name.clone()
            } else {
                format!("{} (index of the value)", study.columns[col].name)
            };
            let stem = format!("{}-{}", slug(gname), slug(m));
            lines.retain(|l| !l.points.is_empty());
            if let Some(f) = charts::save(
                dir,
                &stem,
                &format!(
                    "{}: {} against {}",
                    study.spec.name,
                    metric_label(m),
                    study.columns[col].name
                ),
                &Chart::Lines {
                    x_label,
                    y_label: metric_label(m),
                    log_x,
                    lines,
                },
                failures,
            ) {
                md.push_str(&format!("![{}]({f})\n\n", metric_label(m)));
            }
        }
    }
}

/// A two-axis group: each metric as a heat map per controller.
fn two_axes(c: &Ctx, gr: &GroupRows, out: &mut Out) {
    let study = c.study;
    let cols = &c.cols;
    let metrics = c.metrics.clone();
    let dir = c.dir;
    let g = gr.g;
    let grows = gr.rows.clone();
    let gname = gr.name.as_str();
    let md = &mut out.md;
    let failures = &mut out.failures;
    let (cx, cy) = (g.axes[1], g.axes[0]);
    for m in &metrics {
        for (ci, l) in study.labels.iter().enumerate() {
            let mut values = vec![vec![None; g.cells[1].len()]; g.cells[0].len()];
            let mut table = format!(
                "{} of {l}, `{}` (rows) × `{}` (columns):\n\n| |",
                metric_label(m),
                study.columns[cy].name,
                study.columns[cx].name
            );
            for c in &g.cells[1] {
                table.push_str(&format!(" {} |", cell(c)));
            }
            table.push_str(&format!("\n|---|{}\n", "---|".repeat(g.cells[1].len())));
            for (yi, ylab) in g.cells[0].iter().enumerate() {
                table.push_str(&format!("| {} |", cell(ylab)));
                for xi in 0..g.cells[1].len() {
                    let mut agg = Agg::new();
                    for r in grows
                        .iter()
                        .filter(|r| r.controller == ci && r.point.grid[0] == yi && r.point.grid[1] == xi)
                    {
                        agg.push(cols, r, m);
                    }
                    values[yi][xi] = agg.mean();
                    table.push_str(&format!(" {} |", agg.cell()));
                }
                table.push('\n');
            }
            md.push_str(&table);
            md.push('\n');
            if values.iter().flatten().any(|v| v.is_some()) {
                let stem = format!("{}-{}-{}", slug(gname), slug(m), slug(l));
                if let Some(f) = charts::save(
                    dir,
                    &stem,
                    &format!("{}: {}, {l}", study.spec.name, metric_label(m)),
                    &Chart::Heat {
                        x_label: study.columns[cx].name.clone(),
                        y_label: study.columns[cy].name.clone(),
                        x_ticks: g.cells[1].clone(),
                        y_ticks: g.cells[0].clone(),
                        values,
                    },
                    failures,
                ) {
                    md.push_str(&format!("![{} of {l}]({f})\n\n", metric_label(m)));
                }
            }
        }
    }
}

/// A group of three axes or more: each metric at each point of the grid, as a table.
fn more_axes(c: &Ctx, gr: &GroupRows, out: &mut Out) {
    let study = c.study;
    let cols = &c.cols;
    let metrics = c.metrics.clone();
    let g = gr.g;
    let grows = gr.rows.clone();
    let md = &mut out.md;
    for m in &metrics {
        md.push_str(&format!("{} at each point of the grid:\n\n|", metric_label(m)));
        for &c in &g.axes {
            md.push_str(&format!(" {} |", study.columns[c].name));
        }
        for l in &study.labels {
            md.push_str(&format!(" {l} |"));
        }
        md.push_str(&format!("\n|{}\n", "---|".repeat(g.axes.len() + study.labels.len())));
        let mut seen: Vec<Vec<usize>> = Vec::new();
        for r in &grows {
            if seen.contains(&r.point.grid) {
                continue;
            }
            seen.push(r.point.grid.clone());
            md.push('|');
            for (a, &vi) in r.point.grid.iter().enumerate() {
                md.push_str(&format!(" {} |", g.cells[a][vi]));
            }
            for ci in 0..study.labels.len() {
                let mut agg = Agg::new();
                for x in grows
                    .iter()
                    .filter(|x| x.controller == ci && x.point.grid == r.point.grid)
                {
                    agg.push(cols, x, m);
                }
                md.push_str(&format!(" {} |", agg.cell()));
            }
            md.push('\n');
        }
        md.push('\n');
    }
}

/// The improvement of the compared controller over the other, as a distribution.
fn improvement(c: &Ctx, out: &mut Out) {
    let study = c.study;
    let rows = c.rows;
    let cols = &c.cols;
    let metrics = c.metrics.clone();
    let pair = c.pair;
    let dir = c.dir;
    let md = &mut out.md;
    let failures = &mut out.failures;
    if let Some((a, b)) = pair {
        md.push_str(&format!(
            "## Improvement of {} over {}\n\nPer point, `100 (a − b) / a` with a = {}, b = {} (positive: {} has the lower value):\n\n| metric | points | mean | std | min | 5 % | median | 95 % | max | share > 0 |\n|---|---|---|---|---|---|---|---|---|---|\n",
            study.labels[b], study.labels[a], study.labels[a], study.labels[b], study.labels[b]
        ));
        let mut first: Option<(String, Vec<f64>)> = None;
        let mut not_paired: Vec<String> = Vec::new();
        for m in &metrics {
            let imps = paired(cols, &rows.iter().collect::<Vec<_>>(), a, b, m, |_| true);
            if imps.is_empty() {
                // a metric one of the two does not have (TSM has no settle time)
                not_paired.push(format!("{} (`{m}`)", metric_label(m)));
                continue;
            }
            let pos = imps.iter().filter(|v| **v > 0.0).count() as f64 / imps.len() as f64;
            md.push_str(&format!(
                "| {} | {} | {:.0} % |\n",
                cell(&metric_label(m)),
                stats_cells(&imps),
                100.0 * pos
            ));
            if first.is_none() && imps.len() > 1 {
                first = Some((m.clone(), imps));
            }
        }
        md.push('\n');
        if !not_paired.is_empty() {
            md.push_str(&format!(
                "Not compared, since no point has a value of it for both: {}.\n\n",
                not_paired.join(", ")
            ));
        }
        if let Some((m, imps)) = first {
            if let Some(f) = charts::save(
                dir,
                &format!("improvement-{}", slug(&m)),
                &format!(
                    "{}: improvement of {} over {} in {} (%)",
                    study.spec.name,
                    study.labels[b],
                    study.labels[a],
                    metric_label(&m)
                ),
                &Chart::Histogram {
                    x_label: format!("improvement in {} [%]", metric_label(&m)),
                    values: imps,
                },
                failures,
            ) {
                md.push_str(&format!("![improvement]({f})\n\n"));
            }
        }
    }
}

/// The best and worst cases of each controller on the first metric.
fn best_and_worst(c: &Ctx, out: &mut Out) {
    let study = c.study;
    let rows = c.rows;
    let cols = &c.cols;
    let metrics = c.metrics.clone();
    let md = &mut out.md;
    let m0 = &metrics[0];
    md.push_str(&format!("## Best and worst cases ({})\n\n", metric_label(m0)));
    for (ci, l) in study.labels.iter().enumerate() {
        let mut mine: Vec<(&Row, f64)> = rows
            .iter()
            .filter(|r| r.controller == ci && cols.text(r.record, "status") == "completed")
            .filter_map(|r| cols.num(r.record, m0).map(|v| (r, v)))
            .collect();
        if mine.is_empty() {
            continue;
        }
        mine.sort_by(|x, y| x.1.total_cmp(&y.1).then(x.0.point.index.cmp(&y.0.point.index)));
        // a run shared by several points is listed once
        let mut ids: Vec<&str> = Vec::new();
        mine.retain(|(r, _)| {
            if ids.contains(&r.run.id.as_str()) {
                false
            } else {
                ids.push(r.run.id.as_str());
                true
            }
        });
        md.push_str(&format!(
            "{l} (ranked from the lowest value):\n\n| rank | point | varied | {} | run id |\n|---|---|---|---|---|\n",
            cell(&metric_label(m0))
        ));
        // the five best and the five worst; a short list is ranked whole, best first
        let n = mine.len();
        let listed: Vec<(String, usize)> = if n <= 10 {
            (0..n)
                .map(|i| {
                    let label = match (i, n) {
                        (_, 1) => "only".to_string(),
                        (0, _) => "1 (best)".to_string(),
                        (i, n) if i + 1 == n => format!("{n} (worst)"),
                        (i, _) => format!("{}", i + 1),
                    };
                    (label, i)
                })
                .collect()
        } else {
            (0..5)
                .map(|i| (format!("best {}", i + 1), i))
                .chain((0..5).map(|i| (format!("worst {}", i + 1), n - 1 - i)))
                .collect()
        };
        for (label, i) in listed {
            let (r, v) = &mine[i];
            md.push_str(&format!(
                "| {label} | {} | {} | {} | `{}` |\n",
                r.point.index,
                cell(&varied(study, r)),
                sig4(*v),
                r.run.id
            ));
        }
        md.push('\n');
    }
}

/// The runs that did not complete (at most 50 listed).
fn incomplete(c: &Ctx, out: &mut Out) {
    let study = c.study;
    let rows = c.rows;
    let cols = &c.cols;
    let md = &mut out.md;
    let failed: Vec<&Row> = rows
        .iter()
        .filter(|r| cols.text(r.record, "status") != "completed")
        .collect();
    if !failed.is_empty() {
        md.push_str("## Runs that did not complete\n\n| point | controller | varied | status | run id |\n|---|---|---|---|---|\n");
        for r in failed.iter().take(50) {
            md.push_str(&format!(
                "| {} | {} | {} | {} | `{}` |\n",
                r.point.index,
                cell(&study.labels[r.controller]),
                cell(&varied(study, r)),
                cell(cols.text(r.record, "status_detail")),
                r.run.id
            ));
        }
        if failed.len() > 50 {
            md.push_str(&format!("\n… and {} more (see results.csv).\n", failed.len() - 50));
        }
        md.push('\n');
    }
}

fn varied(study: &Study, r: &Row) -> String {
    let mut parts: Vec<String> = study
        .columns
        .iter()
        .zip(r.point.cells.iter().zip(&r.point.numbers))
        .filter(|(_, (c, _))| !c.is_empty())
        .map(|(col, (c, n))| match n {
            Some(x) if col.drawn => format!("{} = {}", col.name, sig4(*x)),
            _ => format!("{} = {c}", col.name),
        })
        .collect();
    if r.point.replication > 0 {
        parts.push(format!("seed = {}", r.point.seed));
    }
    if parts.is_empty() {
        "base".into()
    } else {
        parts.join(", ")
    }
}

fn paired(cols: &Columns, rows: &[&Row], a: usize, b: usize, metric: &str, keep: impl Fn(&Row) -> bool) -> Vec<f64> {
    let mut by_point: BTreeMap<usize, (Option<&Row>, Option<&Row>)> = BTreeMap::new();
    for r in rows.iter().filter(|r| keep(r)) {
        let e = by_point.entry(r.point.index).or_default();
        if r.controller == a {
            e.0 = Some(r);
        } else if r.controller == b {
            e.1 = Some(r);
        }
    }
    by_point
        .values()
        .filter_map(|(x, y)| paired_improvement(cols, x.as_ref()?, y.as_ref()?, metric))
        .collect()
}

fn imp_cell(v: &[f64]) -> String {
    match v.len() {
        0 => "—".into(),
        1 => format!("{:.2} %", v[0]),
        _ => {
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            format!("{mean:.2} % [{lo:.2}, {hi:.2}]")
        }
    }
}

fn stats_cells(v: &[f64]) -> String {
    if v.is_empty() {
        return "0 | | | | | | | |".into();
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let std = if v.len() > 1 {
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    format!(
        "{} | {} | {} | {} | {} | {} | {} | {}",
        v.len(),
        sig4(mean),
        sig4(std),
        sig4(s[0]),
        sig4(quantile(&s, 0.05)),
        sig4(quantile(&s, 0.5)),
        sig4(quantile(&s, 0.95)),
        sig4(s[s.len() - 1])
    )
}
