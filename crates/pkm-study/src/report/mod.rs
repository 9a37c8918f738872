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

use crate::charts::{self, Chart};
use crate::columns::Columns;
use crate::files::slug;
use crate::fmt::{plain, sig4};
use crate::results::Row;
use crate::study::Study;

mod data;
mod groups;
mod page;

use data::paired;
pub use data::{compare_pair, metric_label, paired_improvement, report_metrics};
use groups::group;
use page::{stats_cells, varied, Ctx, Out};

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
