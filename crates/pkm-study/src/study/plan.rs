//! The parts of an expanded study: its varied columns, its grids, its points and its runs.

use pkm_sim::scenario::{OutputConfig, Scenario};

use crate::edit::KeyPath;

/// A varied column of `results.csv`.
#[derive(Clone, Debug)]
pub struct Column {
    /// The column name (the axis' `name`, or its key).
    pub name: String,
    /// The keys it sets.
    pub keys: Vec<KeyPath>,
    /// The sweep it belongs to (`None`: the top-level grid or a Monte Carlo key).
    pub sweep: Option<usize>,
    /// True for a Monte Carlo key.
    pub drawn: bool,
    /// The spec line of its entry.
    pub line: Option<usize>,
}

/// One point of the study: a scenario variant.
#[derive(Clone, Debug)]
pub struct Point {
    /// Index in the study (0-based, in the order of the spec).
    pub index: usize,
    /// The sweep's name, if the study has `[[sweep]]`s.
    pub sweep: Option<String>,
    /// The sweep's (or grid's) index.
    pub group: usize,
    /// Indices of the point's value on each axis of its group.
    pub grid: Vec<usize>,
    /// The Monte Carlo draw, if any.
    pub draw: Option<usize>,
    /// The replication (0-based).
    pub replication: u32,
    /// The scenario seed of this point.
    pub seed: u64,
    /// One cell per [`Column`] ("" where the point does not vary it).
    pub cells: Vec<String>,
    /// The numbers of those cells, where they are numbers.
    pub numbers: Vec<Option<f64>>,
    /// Index in [`Study::runs`](super::Study::runs) of each controller's run, in
    /// [`Study::labels`](super::Study::labels) order.
    pub runs: Vec<usize>,
}

/// One run: one controller on one scenario variant.
#[derive(Clone, Debug)]
pub struct RunPlan {
    /// Content hash of the scenario (16 hex digits).
    pub id: String,
    /// Controller label.
    pub label: String,
    /// Law name.
    pub law: String,
    /// The resolved scenario with this controller only.
    pub scenario: Scenario,
    /// The points that share this run.
    pub points: Vec<usize>,
}

/// A grid: its name and its axes (indices into [`Study::columns`](super::Study::columns)), with
/// each axis' values.
#[derive(Clone, Debug)]
pub struct Group {
    /// The sweep's name (`None` for the top-level grid).
    pub name: Option<String>,
    /// Column index of each axis.
    pub axes: Vec<usize>,
    /// Each axis' values as cells.
    pub cells: Vec<Vec<String>>,
    /// Each axis' values as numbers, where they are.
    pub numbers: Vec<Vec<Option<f64>>>,
}

/// The id of a run: the first 16 hex digits of the SHA-256 of its scenario, outputs excluded.
pub fn run_id(sc: &Scenario) -> String {
    let mut s = sc.clone();
    s.outputs = OutputConfig::default();
    s.hash()[..16].to_string()
}
