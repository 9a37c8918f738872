//! The study specification: a TOML file naming a base scenario and what varies.
//!
//! ```toml
//! name = "friction"
//! base = "paper-s1"                       # a built-in scenario or a file (relative to this one)
//! controllers = ["TSM", "Adaptive TSM"]   # labels or law names of the base's controllers
//! duration = 100.0                        # optional overrides of the base scenario
//! window = [0.0, 100.0]
//! steady_window = [80.0, 100.0]
//! replications = 1                        # seeds base.seed, base.seed + 1, …
//!
//! [[set]]                                 # fixed edits, applied to every run
//! key = "sensors.noise_std"
//! value = 0.0
//!
//! [[axis]]                                # axes form a grid
//! key = "plant.friction.coulomb"          # or keys = [...] varied together
//! values = [0.0, 0.1, 0.2]                # or range = { from, to, steps, log }, or scale = [...]
//!
//! [[sweep]]                               # or: several grids, one after the other
//! name = "delay"
//! [[sweep.axis]]
//! key = "actuators.delay_samples"
//! values = [0, 1, 2]
//!
//! [monte_carlo]                           # draws at every grid point
//! draws = 100
//! seed = 7
//! [[monte_carlo.vary]]
//! key = "plant.payload.mass"
//! distribution = "uniform"                # uniform {low, high}, normal {mean, std, min?, max?},
//! low = 0.0                               # log-uniform {low, high}; relative = true multiplies
//! high = 2.0                              # the base value
//!
//! [outputs]
//! summary = false                         # a summary.json per run (runs/ID.json)
//! series = false                          # the time series of every run (runs/ID-series.csv)
//! max_gb = 4.0                            # refuse a study that would write more
//!
//! [report]
//! metrics = ["rmse_c_mm", "steady_rmse_c_mm"]   # results.csv columns the report plots
//! compare = ["TSM", "Adaptive TSM"]             # improvement of the second over the first
//! ```
//!
//! Keys are parsed with `deny_unknown_fields`; errors name the file, the line and the key.

use serde::{Deserialize, Serialize};

/// A whole study specification (see the module documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySpec {
    /// Name (names the default output directory).
    pub name: String,
    /// One line about the study.
    #[serde(default)]
    pub description: String,
    /// The base scenario: a built-in name or a file, relative to the specification.
    pub base: String,
    /// The controllers to run (labels or law names of the base's controllers); all if empty.
    #[serde(default)]
    pub controllers: Vec<String>,
    /// Overrides the base's duration (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration: Option<f64>,
    /// Overrides the base's `metrics.window` (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<Vec<f64>>,
    /// Overrides the base's `metrics.steady_window` (s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steady_window: Option<Vec<f64>>,
    /// Replications of every point with the seeds `seed`, `seed + 1`, … (default 1).
    #[serde(default = "one")]
    pub replications: u32,
    /// Fixed edits applied to every run.
    #[serde(default)]
    pub set: Vec<SetSpec>,
    /// Axes of one grid.
    #[serde(default)]
    pub axis: Vec<AxisSpec>,
    /// Several grids, one after the other (instead of `axis`).
    #[serde(default)]
    pub sweep: Vec<SweepSpec>,
    /// Monte Carlo draws at every grid point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub monte_carlo: Option<MonteCarloSpec>,
    /// What is written besides `results.csv` and the report.
    #[serde(default)]
    pub outputs: OutputsSpec,
    /// What the report shows.
    #[serde(default)]
    pub report: ReportSpec,
    /// Gain tuning (`pkm tune`): which gains, the objective, the constraints, the budget.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tune: Option<crate::tune::spec::TuneSpec>,
}

fn one() -> u32 {
    1
}

/// A fixed edit: `key = value` in every run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetSpec {
    /// Dotted key path into the scenario.
    pub key: String,
    /// The value (any TOML value).
    pub value: toml::Value,
}

/// One axis of a grid: a key (or several varied together) and its values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisSpec {
    /// Dotted key path into the scenario.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key: Option<String>,
    /// Several keys set to the same value (or scaled by the same factor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keys: Option<Vec<String>>,
    /// The column and plot label (default: the key, with " (scale)" for a scale axis).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The values, as written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<toml::Value>>,
    /// `steps` values from `from` to `to` (both included), evenly or, with `log`, geometrically.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<RangeSpec>,
    /// Factors of the base value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<Vec<f64>>,
}

/// A range of numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeSpec {
    /// First value.
    pub from: f64,
    /// Last value.
    pub to: f64,
    /// Number of values (at least 2).
    pub steps: usize,
    /// Geometric spacing (both ends > 0).
    #[serde(default)]
    pub log: bool,
}

/// A named grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Name (a column of `results.csv`).
    pub name: String,
    /// Its axes.
    pub axis: Vec<AxisSpec>,
}

/// Monte Carlo draws.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    /// Number of draws (at every grid point, the same draws: common random numbers).
    pub draws: usize,
    /// Seed of the draws (ChaCha8; draw `d` uses stream `d`, so adding draws keeps the others).
    pub seed: u64,
    /// The random keys.
    pub vary: Vec<VarySpec>,
}

/// A key drawn from a distribution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VarySpec {
    /// Dotted key path into the scenario.
    pub key: String,
    /// The column and plot label (default: the key).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// `uniform`, `normal` or `log-uniform`.
    pub distribution: Distribution,
    /// Lower end (uniform, log-uniform).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub low: Option<f64>,
    /// Upper end (uniform, log-uniform).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high: Option<f64>,
    /// Mean (normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    /// Standard deviation (normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std: Option<f64>,
    /// Truncation below (normal): draws below are drawn again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// Truncation above (normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    /// The drawn number multiplies the base value instead of replacing it.
    #[serde(default)]
    pub relative: bool,
}

/// Distributions of a Monte Carlo key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Distribution {
    /// Uniform on `[low, high]`.
    Uniform,
    /// Normal `(mean, std)`, optionally truncated to `[min, max]`.
    Normal,
    /// `exp` of a uniform on `[ln low, ln high]`.
    LogUniform,
}

/// Extra outputs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputsSpec {
    /// A `summary.json` per run, in `runs/ID.json`; default false.
    pub summary: bool,
    /// The time series of every run, in `runs/ID-series.csv`; default false.
    pub series: bool,
    /// The study is refused before it starts if it would write more (GB); default 4.
    pub max_gb: f64,
}

impl Default for OutputsSpec {
    fn default() -> Self {
        Self {
            summary: false,
            series: false,
            max_gb: 4.0,
        }
    }
}

/// What the report shows.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReportSpec {
    /// `results.csv` columns to plot (default: `rmse_c_mm`, and `steady_rmse_c_mm` with a
    /// steady window, and the settle times of the adapted parameters).
    pub metrics: Vec<String>,
    /// Two controller labels: the improvement of the second over the first (default: the
    /// first TSM and the first adaptive TSM, if the study has both).
    pub compare: Vec<String>,
}

/// One segment of a path into the specification's TOML, to find an entry's line.
#[derive(Clone, Copy, Debug)]
pub enum Seg<'a> {
    /// A key.
    Key(&'a str),
    /// An entry of an array of tables.
    Index(usize),
}

/// The 1-based line of an entry of a TOML text (a key of a table, an entry of an array of
/// tables), or of the deepest part of the path that exists.
pub fn line_of(text: &str, path: &[Seg]) -> Option<usize> {
    enum Node<'a> {
        Item(&'a toml_edit::Item),
        Table(&'a toml_edit::Table),
    }
    let doc = text.parse::<toml_edit::ImDocument<String>>().ok()?;
    let mut node = Node::Item(doc.as_item());
    let mut span: Option<std::ops::Range<usize>> = None;
    for seg in path {
        match *seg {
            Seg::Key(k) => {
                let tbl: Option<&dyn toml_edit::TableLike> = match node {
                    Node::Item(it) => it.as_table_like(),
                    Node::Table(t) => Some(t),
                };
                let Some((key, it)) = tbl.and_then(|t| t.get_key_value(k)) else {
                    break;
                };
                span = key.span().or_else(|| it.span()).or(span);
                node = Node::Item(it);
            }
            Seg::Index(i) => {
                let Node::Item(it) = node else { break };
                if let Some(t) = it.as_array_of_tables().and_then(|a| a.get(i)) {
                    // an entry is located by its header, or its first key
                    let first = t.iter().next().and_then(|(k, _)| t.key(k)).and_then(|k| k.span());
                    span = t.span().or(first).or(span);
                    node = Node::Table(t);
                } else if let Some(v) = it.as_array().and_then(|a| a.get(i)) {
                    span = v.span().or(span);
                    break;
                } else {
                    break;
                }
            }
        }
    }
    span.map(|s| line_at(text, s.start))
}

/// A specification error located at the line of `path` in the specification's text.
pub(crate) fn spec_err(
    text: &str,
    origin: &str,
    path: &[Seg],
    key: &str,
    message: impl Into<String>,
) -> crate::error::StudyError {
    crate::error::StudyError::spec(origin, line_of(text, path), key, message)
}

fn line_at(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_of_arrays_of_tables_are_located_by_line() {
        let text = "name = \"x\"\nbase = \"paper-s1\"\n\n[[sweep]]\nname = \"a\"\n[[sweep.axis]]\nkey = \"k1\"\nvalues = [1]\n\n[[sweep]]\nname = \"b\"\n[[sweep.axis]]\nkey = \"k2\"\n\nvalues = [2]\n";
        assert_eq!(line_of(text, &[Seg::Key("base")]), Some(2));
        assert_eq!(
            line_of(text, &[Seg::Key("sweep"), Seg::Index(1), Seg::Key("name")]),
            Some(11)
        );
        assert_eq!(
            line_of(
                text,
                &[
                    Seg::Key("sweep"),
                    Seg::Index(1),
                    Seg::Key("axis"),
                    Seg::Index(0),
                    Seg::Key("values")
                ]
            ),
            Some(15)
        );
        assert_eq!(
            line_of(
                text,
                &[
                    Seg::Key("sweep"),
                    Seg::Index(0),
                    Seg::Key("axis"),
                    Seg::Index(0),
                    Seg::Key("key")
                ]
            ),
            Some(7)
        );
    }
}
