//! A study expanded into its points and runs, checked before anything runs.
//!
//! The base scenario is resolved (self-contained: robot files inlined, CSV trajectories as
//! samples) and written out as TOML with every key, so that any key can be set or scaled. Each
//! point is that text with the study's edits applied by [`crate::edit::set`], parsed again by
//! the scenario loader (so every value is checked as a scenario value), and each controller at
//! each point is a **run**: the point's scenario restricted to that controller. A run's id is a
//! content hash of that scenario (outputs excluded, they do not change a result); runs with the
//! same content (the nominal point of several one-factor sweeps, TSM at points that only vary
//! an adaptation gain) are one run, shared by the points.

use std::path::Path;

use pkm_sim::scenario::{self, Scenario};
use serde::{Deserialize, Serialize};
use toml_edit::DocumentMut;

use crate::error::StudyError;
use crate::spec::{spec_err, Seg, StudySpec};
use checks::{check_counts, check_spec_values};
use expand::{Expansion, Robot};
use stages::{Owners, Src};

mod checks;
mod expand;
mod plan;
mod stages;
mod values;

pub use checks::{MAX_POINTS, MAX_RUNS};
pub use plan::{run_id, Column, Group, Point, RunPlan};

/// What is kept in a study directory to rebuild the study (for resume and merge).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StudyManifest {
    /// The study's name.
    pub name: String,
    /// Hash of the specification and the base scenario.
    pub hash: String,
    /// The specification's origin (its file name when it was run).
    pub origin: String,
    /// Runs in the whole study.
    pub runs: usize,
    /// Points in the whole study.
    pub points: usize,
    /// `[i, n]` for a shard (1-based), `None` for the whole study.
    pub shard: Option<[usize; 2]>,
    /// The pkm version that ran it.
    pub pkm_version: String,
}

/// A study, expanded and checked.
#[derive(Clone, Debug)]
pub struct Study {
    /// The specification.
    pub spec: StudySpec,
    /// Its text.
    pub spec_text: String,
    /// Its origin (file name), for error messages.
    pub origin: String,
    /// The resolved base scenario as TOML (self-contained).
    pub base_text: String,
    /// The base scenario.
    pub base: Scenario,
    /// The controllers the study runs, in the base's order.
    pub labels: Vec<String>,
    /// Their laws.
    pub laws: Vec<String>,
    /// The varied columns.
    pub columns: Vec<Column>,
    /// The axes of each group (sweep, or the one grid): their column indices.
    pub groups: Vec<Group>,
    /// Every point.
    pub points: Vec<Point>,
    /// Every distinct run, in the order the points first need them.
    pub runs: Vec<RunPlan>,
    /// Degrees of freedom of the robot.
    pub dof: usize,
    /// Hash of the specification and of the base scenario.
    pub hash: String,
}

impl Study {
    /// Reads a specification file, loads and resolves its base scenario, and expands it.
    pub fn load(path: &Path) -> Result<Study, StudyError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| StudyError::Read {
            path: origin.clone(),
            message: scenario::io_words(&e),
        })?;
        Self::load_str(&text, &origin, path.parent())
    }

    /// As [`Study::load`], from the specification's text; `dir` resolves a relative `base`.
    pub fn load_str(text: &str, origin: &str, dir: Option<&Path>) -> Result<Study, StudyError> {
        let spec: StudySpec = scenario::from_toml_located(text, origin)?;
        let (base, base_dir) = if scenario::builtin_text(&spec.base).is_some() {
            scenario::load(&spec.base)?
        } else {
            let p = scenario::resolve_path(dir, &spec.base);
            if !p.is_file() {
                return Err(spec_err(
                    text,
                    origin,
                    &[Seg::Key("base")],
                    "base",
                    format!(
                        "`base` = {}: not a built-in scenario ({}) and not a readable file",
                        spec.base,
                        scenario::builtin_names()
                    ),
                ));
            }
            scenario::load(&p.display().to_string())?
        };
        let resolved = base.resolved(base_dir.as_deref())?;
        Self::from_parts(spec, text, origin, &resolved.to_toml())
    }

    /// Rebuilds a study from the texts a study directory keeps (`study.toml`, `base.toml`).
    pub fn from_texts(spec_text: &str, origin: &str, base_text: &str) -> Result<Study, StudyError> {
        let spec: StudySpec = scenario::from_toml_located(spec_text, origin)?;
        Self::from_parts(spec, spec_text, origin, base_text)
    }

    /// Expands a parsed specification over its base scenario's text, stage by stage (each a
    /// function of [`stages`], tested on its own): the specification's own numbers, the
    /// controllers, the fixed edits, the axes, the Monte Carlo keys, what the report names,
    /// the distributions' values, and the points with their runs.
    fn from_parts(spec: StudySpec, text: &str, origin: &str, base_text: &str) -> Result<Study, StudyError> {
        let src = Src { text, origin };
        check_spec_values(&spec, text, origin)?;
        let point_count = check_counts(&spec, text, origin)?;
        let base = scenario::load_str(base_text, &format!("{origin}: base {}", spec.base))?;
        let robot = pkm_sim::run::load_robot(&base, None)?;
        let dof = stages::dof_of(&robot);
        let (labels, laws) = stages::select_controllers(&src, &spec, &base, point_count)?;
        let base_doc: DocumentMut = base_text
            .parse()
            .map_err(|e: toml_edit::TomlError| StudyError::Options(format!("base scenario: {e}")))?;
        let mut owners = Owners::default();
        let (_, fixed_doc) = stages::fixed_edits(&src, &spec, &base_doc, &mut owners)?;
        let mut axes = stages::grid_axes(&src, &spec, &fixed_doc, &mut owners)?;
        let drawn = stages::drawn_keys(&src, &spec, &fixed_doc, &mut owners, &mut axes.columns)?;
        stages::check_report(&src, &spec, &labels, dof, &axes.columns)?;
        let checker = Robot {
            robot: &robot,
            dof,
            labels: &labels,
        };
        expand::check_distributions(&src, &drawn, &fixed_doc, &checker)?;
        let expanded = Expansion {
            src,
            spec: &spec,
            base_seed: base.seed,
            axes: &axes,
            drawn: &drawn,
            fixed_doc: &fixed_doc,
            robot: &checker,
        }
        .points()?;
        drop(drawn);
        if expanded.points.is_empty() || expanded.runs.is_empty() {
            return Err(StudyError::spec(
                origin,
                None,
                "axis",
                "an empty study: no point to run",
            ));
        }
        let hash = expand::study_hash(&spec, base_text);
        let stages::Axes { columns, groups, .. } = axes;
        Ok(Study {
            spec,
            spec_text: text.to_string(),
            origin: origin.to_string(),
            base_text: base_text.to_string(),
            base,
            labels,
            laws,
            columns,
            groups,
            points: expanded.points,
            runs: expanded.runs,
            dof,
            hash,
        })
    }

    /// The manifest of this study (or of one of its shards).
    pub fn manifest(&self, shard: Option<(usize, usize)>) -> StudyManifest {
        StudyManifest {
            name: self.spec.name.clone(),
            hash: self.hash.clone(),
            origin: self.origin.clone(),
            runs: self.runs.len(),
            points: self.points.len(),
            shard: shard.map(|(i, n)| [i, n]),
            pkm_version: env!("CARGO_PKG_VERSION").to_string(),
        }
    }

    /// The runs of shard `i` of `n` (1-based): every `n`-th run from the `i`-th, in the
    /// study's order, so that the shards' run counts differ by at most one.
    pub fn shard_runs(&self, shard: Option<(usize, usize)>) -> Vec<usize> {
        match shard {
            None => (0..self.runs.len()).collect(),
            Some((i, n)) => (0..self.runs.len()).filter(|r| r % n == i - 1).collect(),
        }
    }
}
