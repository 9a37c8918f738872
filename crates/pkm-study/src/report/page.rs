//! What every section of a report reads and writes, and the cells the sections share.

use std::path::Path;

use crate::charts::quantile;
use crate::columns::Columns;
use crate::fmt::sig4;
use crate::results::Row;
use crate::study::{Group, Study};

/// What every section of the report reads.
pub(crate) struct Ctx<'a> {
    pub(crate) study: &'a Study,
    pub(crate) rows: &'a [Row<'a>],
    pub(crate) cols: Columns,
    pub(crate) metrics: Vec<String>,
    pub(crate) pair: Option<(usize, usize)>,
    pub(crate) dir: &'a Path,
}

/// The report as it is written, and the figures that could not be.
pub(crate) struct Out {
    pub(crate) md: String,
    pub(crate) failures: Vec<(String, String)>,
}

/// The rows of one group, its name as a file stem.
pub(crate) struct GroupRows<'a, 'r> {
    pub(crate) g: &'a Group,
    pub(crate) rows: Vec<&'a Row<'r>>,
    pub(crate) name: String,
}

pub(crate) fn varied(study: &Study, r: &Row) -> String {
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

pub(crate) fn imp_cell(v: &[f64]) -> String {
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

pub(crate) fn stats_cells(v: &[f64]) -> String {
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
