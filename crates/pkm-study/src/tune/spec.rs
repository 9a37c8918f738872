//! The `[tune]` table of a specification: the controller, its gains and their ranges, the
//! objective, the constraints and the budget (the module documentation of [`crate::tune`]
//! shows one).

use serde::{Deserialize, Serialize};

/// The `[tune]` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneSpec {
    /// The controller to tune (a label of the base scenario).
    pub controller: String,
    /// The gains.
    pub gain: Vec<GainSpec>,
    /// A `results.csv` column, or a weighted sum of columns, to minimize.
    pub objective: Objective,
    /// How the points' objectives are combined: `mean` (default) or `worst`.
    #[serde(default)]
    pub aggregate: Aggregate,
    /// Upper limits on `results.csv` columns, at every point.
    #[serde(default)]
    pub constraint: Vec<ConstraintSpec>,
    /// The run budget: candidates × points.
    pub budget: usize,
    /// The first simplex' step, as a fraction of each gain's range; default 0.15.
    #[serde(default = "d_step")]
    pub initial_step: f64,
    /// Stop when the standard deviation of the simplex' costs falls below this fraction of
    /// the start's objective; default 1e-4.
    #[serde(default = "d_tol")]
    pub tolerance: f64,
}

fn d_step() -> f64 {
    0.15
}
fn d_tol() -> f64 {
    1e-4
}

/// One gain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainSpec {
    /// Dotted key relative to the controller's table (`k1`, `xi.m_p`).
    pub key: String,
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
    /// Start (default: the base scenario's value).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<f64>,
    /// Search in log space (default: when `low > 0`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log: Option<bool>,
}

/// The objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Objective {
    /// One column.
    Metric(String),
    /// `Σ weight × column`.
    Sum(Vec<Term>),
}

/// A term of a weighted objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Term {
    /// A `results.csv` column.
    pub metric: String,
    /// Its weight.
    pub weight: f64,
}

/// How the points are combined.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Aggregate {
    /// The mean over the points.
    #[default]
    Mean,
    /// The largest value over the points (robust tuning).
    Worst,
}

/// A constraint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSpec {
    /// A `results.csv` column.
    pub metric: String,
    /// Its upper limit, at every point.
    pub max: f64,
}
