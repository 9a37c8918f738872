//! The values an axis takes (`values`, `range`, `scale`) and the numbers a Monte Carlo key
//! draws.

use rand_distr::Distribution as _;
use toml_edit::DocumentMut;

use crate::edit::{self, KeyPath};
use crate::spec::{AxisSpec, Distribution, VarySpec};

/// Values of one axis: per value, the value of each key, and the cell shown.
pub(crate) struct AxisValues {
    /// Per value: the value of each key, the cell shown and its number.
    pub(crate) per_value: Vec<(Vec<toml::Value>, String, Option<f64>)>,
}

/// One draw of a Monte Carlo key (a truncated normal is drawn again until it falls inside).
pub(crate) fn draw(v: &VarySpec, rng: &mut rand_chacha::ChaCha8Rng) -> Result<f64, String> {
    Ok(match v.distribution {
        Distribution::Uniform => {
            let (a, b) = (v.low.unwrap_or(0.0), v.high.unwrap_or(0.0));
            rand_distr::Uniform::new_inclusive(a, b).sample(rng)
        }
        Distribution::LogUniform => {
            let (a, b) = (v.low.unwrap_or(1.0).ln(), v.high.unwrap_or(1.0).ln());
            rand_distr::Uniform::new_inclusive(a, b).sample(rng).exp()
        }
        Distribution::Normal => {
            let n = rand_distr::Normal::new(v.mean.unwrap_or(0.0), v.std.unwrap_or(1.0)).map_err(|e| e.to_string())?;
            let (lo, hi) = (v.min.unwrap_or(f64::NEG_INFINITY), v.max.unwrap_or(f64::INFINITY));
            let mut tries = 0;
            loop {
                let x = n.sample(rng);
                if x >= lo && x <= hi {
                    break x;
                }
                tries += 1;
                if tries > 100_000 {
                    return Err(format!(
                        "the truncation [{lo}, {hi}] keeps almost nothing of the normal ({}, {})",
                        v.mean.unwrap_or(0.0),
                        v.std.unwrap_or(1.0)
                    ));
                }
            }
        }
    })
}

/// The values of an axis for its keys (`doc`: the base with the fixed edits, for `scale`).
pub(crate) fn axis_values(ax: &AxisSpec, keys: &[KeyPath], doc: &DocumentMut) -> Result<AxisValues, String> {
    let given = [ax.values.is_some(), ax.range.is_some(), ax.scale.is_some()]
        .iter()
        .filter(|b| **b)
        .count();
    if given != 1 {
        return Err("an axis needs exactly one of `values` (a list), `range` ({ from, to, steps, log }) or `scale` (factors of the base value)".into());
    }
    let mut per_value = Vec::new();
    if let Some(vals) = &ax.values {
        if vals.is_empty() {
            return Err("`values` is empty: an axis needs at least one value".into());
        }
        for v in vals {
            per_value.push((vec![v.clone(); keys.len()], edit::cell(v), edit::number(v)));
        }
    } else if let Some(r) = &ax.range {
        if r.steps < 2 || !r.from.is_finite() || !r.to.is_finite() {
            return Err(format!(
                "`range` = {{ from = {}, to = {}, steps = {} }}: needs finite ends and at least 2 steps",
                r.from, r.to, r.steps
            ));
        }
        if r.log && !(r.from > 0.0 && r.to > 0.0) {
            return Err(format!(
                "`range` with `log = true` needs both ends > 0 (got {}, {})",
                r.from, r.to
            ));
        }
        for i in 0..r.steps {
            let f = i as f64 / (r.steps - 1) as f64;
            let x = if i + 1 == r.steps {
                r.to
            } else if r.log {
                (r.from.ln() + f * (r.to.ln() - r.from.ln())).exp()
            } else {
                r.from + f * (r.to - r.from)
            };
            // 12 significant digits: 1000, not 999.9999999999998
            let x: f64 = format!("{x:.11e}").parse().unwrap_or(x);
            per_value.push((vec![toml::Value::Float(x); keys.len()], crate::fmt::fmt_num(x), Some(x)));
        }
    } else if let Some(factors) = &ax.scale {
        if factors.is_empty() || factors.iter().any(|f| !f.is_finite()) {
            return Err("`scale` needs at least one finite factor".into());
        }
        let mut bases = Vec::new();
        for k in keys {
            match edit::get_number(doc, k) {
                Some(b) => bases.push(b),
                None => {
                    let why = match edit::get(doc, k) {
                        Some(_) => "it is not a number".to_string(),
                        None => {
                            let mut probe = doc.clone();
                            match edit::set(&mut probe, k, &toml::Value::Float(0.0)) {
                                Err(m) => m.to_string(),
                                Ok(()) => "it is not there".to_string(),
                            }
                        }
                    };
                    return Err(format!("`scale` needs a number at `{k}` in the base scenario: {why}"));
                }
            }
        }
        for f in factors {
            per_value.push((
                bases.iter().map(|b| toml::Value::Float(b * f)).collect(),
                crate::fmt::fmt_num(*f),
                Some(*f),
            ));
        }
    }
    Ok(AxisValues { per_value })
}
