//! The section of a report for one group (a sweep, the grid, or the draws), by the number of
//! its axes: distributions, a metric against an axis, heat maps, or a table of the grid.

use pkm_model::markdown::cell;

use super::data::{metric_label, paired, Agg};
use super::page::{imp_cell, stats_cells, Ctx, GroupRows, Out};
use crate::charts::{self, Chart, Line};
use crate::files::slug;
use crate::results::Row;
use crate::study::Group;

/// One group (a sweep, the grid, or the draws): its heading, its axes and its tables and
/// figures by the number of its axes, and the metrics no run of it has.
pub(crate) fn group(c: &Ctx, gi: usize, g: &Group, out: &mut Out) {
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
        let mut table = axis_table_head(study, col, &shown, pair, m);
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

/// The head of a one-axis table of metric `m`: the axis, the `shown` controllers and the
/// improvement of a `pair` when there is one.
fn axis_table_head(
    study: &crate::study::Study,
    col: usize,
    shown: &[usize],
    pair: Option<(usize, usize)>,
    m: &str,
) -> String {
    let mut table = format!(
        "{} against `{}`:\n\n| {} |",
        metric_label(m),
        study.columns[col].name,
        cell(&study.columns[col].name)
    );
    let mut rule = String::from("|---|");
    for &ci in shown {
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
    table
}
