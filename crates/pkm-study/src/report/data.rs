//! The numbers of a report, apart from how they are written: which metrics and which pair
//! of controllers it shows, a metric's label, the paired improvement of two runs, and the
//! aggregate of a cell.

use std::collections::BTreeMap;

use crate::columns::Columns;
use crate::fmt::sig4;
use crate::results::Row;
use crate::study::Study;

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

pub(crate) struct Agg {
    values: Vec<f64>,
    total: usize,
    statuses: BTreeMap<String, usize>,
}

impl Agg {
    pub(crate) fn new() -> Self {
        Self {
            values: Vec::new(),
            total: 0,
            statuses: BTreeMap::new(),
        }
    }

    pub(crate) fn push(&mut self, cols: &Columns, r: &Row, metric: &str) {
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

    pub(crate) fn mean(&self) -> Option<f64> {
        (!self.values.is_empty()).then(|| self.values.iter().sum::<f64>() / self.values.len() as f64)
    }

    pub(crate) fn range(&self) -> Option<(f64, f64)> {
        let lo = self.values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self.values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo <= hi).then_some((lo, hi))
    }

    pub(crate) fn cell(&self) -> String {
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

/// The paired improvements of `b` over `a` on `metric`, point by point, over the rows `keep`
/// takes.
pub(crate) fn paired(
    cols: &Columns,
    rows: &[&Row],
    a: usize,
    b: usize,
    metric: &str,
    keep: impl Fn(&Row) -> bool,
) -> Vec<f64> {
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
