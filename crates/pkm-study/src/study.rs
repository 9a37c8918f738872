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

use std::collections::HashMap;
use std::path::Path;

use pkm_model::AnyRobot;
use pkm_sim::scenario::{self, OutputConfig, Scenario, ScenarioError};
use rand::SeedableRng;
use rand_distr::Distribution as _;
use serde::{Deserialize, Serialize};
use toml_edit::DocumentMut;

use crate::columns::FIXED_COLUMNS;
use crate::edit::{self, KeyPath};
use crate::error::StudyError;
use crate::spec::{AxisSpec, Distribution, Seg, StudySpec, VarySpec};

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
    /// Index in [`Study::runs`] of each controller's run, in [`Study::labels`] order.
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

/// A grid: its name and its axes (indices into [`Study::columns`]), with each axis' values.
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

/// Values of one axis: per value, the value of each key, and the cell shown.
struct AxisValues {
    per_value: Vec<(Vec<toml::Value>, String, Option<f64>)>,
}

fn spec_err(study_text: &str, origin: &str, path: &[Seg], key: &str, message: impl Into<String>) -> StudyError {
    StudyError::spec(origin, crate::spec::line_of(study_text, path), key, message)
}

/// A scenario error's key and its message without a file and line (those of a generated
/// scenario's text, not of the specification).
pub(crate) fn scenario_message(e: &ScenarioError) -> (Option<String>, String) {
    match e {
        ScenarioError::Invalid {
            key, value, allowed, ..
        } => (
            Some(key.clone()),
            format!("invalid value for `{key}`: {value} (allowed: {allowed})"),
        ),
        ScenarioError::Parse { message, .. } => (None, message.clone()),
        other => (None, other.to_string()),
    }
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

    fn from_parts(spec: StudySpec, text: &str, origin: &str, base_text: &str) -> Result<Study, StudyError> {
        let err = |path: &[Seg], key: &str, msg: String| spec_err(text, origin, path, key, msg);
        check_spec_values(&spec, text, origin)?;
        let point_count = check_counts(&spec, text, origin)?;
        let base = scenario::load_str(base_text, &format!("{origin}: base {}", spec.base))?;
        let robot = pkm_sim::run::load_robot(&base, None)?;
        let dof = match &robot {
            AnyRobot::Three(_) => 3,
            AnyRobot::Four(_) => 4,
        };
        // the controllers
        let mut labels = Vec::new();
        for (i, want) in spec.controllers.iter().enumerate() {
            let hit: Vec<&String> = base
                .controllers
                .iter()
                .filter(|(l, c)| *l == want || c.law() == want.as_str())
                .map(|(l, _)| l)
                .collect();
            if hit.is_empty() {
                let known: Vec<String> = base
                    .controllers
                    .iter()
                    .map(|(l, c)| format!("{l} ({})", c.law()))
                    .collect();
                return Err(err(
                    &[Seg::Key("controllers"), Seg::Index(i)],
                    "controllers",
                    format!(
                        "`{want}` is not a controller of the base scenario (it has: {})",
                        known.join(", ")
                    ),
                ));
            }
            for l in hit {
                if !labels.contains(l) {
                    labels.push(l.clone());
                }
            }
        }
        if labels.is_empty() {
            labels = base.controllers.keys().cloned().collect();
        }
        // keep the base's order
        labels.sort_by_key(|l| base.controllers.get_index_of(l));
        let run_count = point_count.saturating_mul(labels.len() as u64);
        if run_count > MAX_RUNS {
            return Err(err(
                &[Seg::Key("controllers")],
                "controllers",
                format!(
                    "the study has {run_count} runs ({point_count} points × {} controllers), more than the limit of {MAX_RUNS} runs of a study; run fewer controllers or points",
                    labels.len()
                ),
            ));
        }
        let laws: Vec<String> = labels.iter().map(|l| base.controllers[l].law().to_string()).collect();

        let base_doc: DocumentMut = base_text
            .parse()
            .map_err(|e: toml_edit::TomlError| StudyError::Options(format!("base scenario: {e}")))?;

        // fixed edits: `set` entries and the overrides; a key is edited by one entry only (the
        // same key may be an axis of several sweeps, which run one after the other)
        let mut fixed: Vec<(KeyPath, toml::Value, Vec<Seg>)> = Vec::new();
        let mut owner: HashMap<Vec<String>, String> = HashMap::new();
        let twice = |k: &KeyPath, prev: &str, what: &str, path: &[Seg]| {
            err(
                path,
                &k.text,
                format!("`{k}` is edited twice ({prev} and {what}); each key may be set or varied by one entry"),
            )
        };
        let parse_key = |s: &str, path: &[Seg]| KeyPath::parse(s).map_err(|m| err(path, s, m.to_string()));
        for (i, s) in spec.set.iter().enumerate() {
            let p = [Seg::Key("set"), Seg::Index(i), Seg::Key("key")];
            let k = parse_key(&s.key, &p)?;
            let what = format!("set[{}]", i + 1);
            if let Some(prev) = owner.get(&k.segments) {
                return Err(twice(&k, prev, &what, &p));
            }
            owner.insert(k.segments.clone(), what);
            fixed.push((k, s.value.clone(), p.to_vec()));
        }
        let window_value = |w: &[f64]| toml::Value::Array(w.iter().map(|v| toml::Value::Float(*v)).collect());
        for (name, key, v) in [
            ("duration", "duration", spec.duration.map(toml::Value::Float)),
            ("window", "metrics.window", spec.window.as_deref().map(window_value)),
            (
                "steady_window",
                "metrics.steady_window",
                spec.steady_window.as_deref().map(window_value),
            ),
        ] {
            if let Some(v) = v {
                let p = vec![Seg::Key(name)];
                let k = KeyPath::parse(key).expect("a valid key");
                let what = format!("`{name}`");
                if let Some(prev) = owner.get(&k.segments) {
                    return Err(twice(&k, prev, &what, &p));
                }
                owner.insert(k.segments.clone(), what);
                fixed.push((k, v, p));
            }
        }
        let mut fixed_doc = base_doc.clone();
        for (k, v, p) in &fixed {
            edit::set(&mut fixed_doc, k, v).map_err(|m| err(p, &k.text, m.to_string()))?;
        }
        // check the fixed edits alone, located at their own lines
        if let Err(e) = scenario::load_str(&fixed_doc.to_string(), origin) {
            let (key, msg) = scenario_message(&e);
            let at = key
                .as_deref()
                .and_then(|key| fixed.iter().find(|(k, _, _)| k.text == key || dotted_eq(k, key)))
                .or(fixed.first());
            return Err(match at {
                Some((k, _, p)) => err(p, &k.text, msg),
                None => StudyError::from(e),
            });
        }

        // the axes of each group
        let mut columns: Vec<Column> = Vec::new();
        let mut groups: Vec<Group> = Vec::new();
        let mut group_values: Vec<Vec<AxisValues>> = Vec::new();
        let grids: Vec<(Option<String>, &[AxisSpec], Vec<Seg>)> = if spec.sweep.is_empty() {
            vec![(None, &spec.axis[..], vec![])]
        } else {
            spec.sweep
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    (
                        Some(s.name.clone()),
                        &s.axis[..],
                        vec![Seg::Key("sweep"), Seg::Index(i)],
                    )
                })
                .collect()
        };
        for (gi, (gname, axes, prefix)) in grids.iter().enumerate() {
            let mut g = Group {
                name: gname.clone(),
                axes: Vec::new(),
                cells: Vec::new(),
                numbers: Vec::new(),
            };
            let mut vals = Vec::new();
            for (ai, ax) in axes.iter().enumerate() {
                let mut p = prefix.clone();
                p.extend([Seg::Key("axis"), Seg::Index(ai)]);
                let keys_text: Vec<String> = match (&ax.key, &ax.keys) {
                    (Some(k), None) => vec![k.clone()],
                    (None, Some(ks)) if !ks.is_empty() => ks.clone(),
                    _ => {
                        return Err(err(
                            &p,
                            "axis",
                            "an axis needs `key` (one key) or `keys` (several keys varied together), not both".into(),
                        ))
                    }
                };
                let mut keys = Vec::new();
                for k in &keys_text {
                    let mut kp = p.clone();
                    kp.push(Seg::Key(if ax.key.is_some() { "key" } else { "keys" }));
                    let key = parse_key(k, &kp)?;
                    let what = match gname {
                        Some(n) => format!("an axis of sweep `{n}`"),
                        None => "an axis".to_string(),
                    };
                    match owner.get(&key.segments) {
                        // an axis of an earlier sweep: fine, the sweeps run one after the other
                        Some(prev)
                            if prev.starts_with("an axis of sweep")
                                && !prev.ends_with(&format!("`{}`", gname.clone().unwrap_or_default())) => {}
                        Some(prev) => return Err(twice(&key, prev, &what, &kp)),
                        None => {}
                    }
                    owner.insert(key.segments.clone(), what);
                    keys.push(key);
                }
                let mut key_path = p.clone();
                key_path.push(Seg::Key(if ax.key.is_some() { "key" } else { "keys" }));
                let av = axis_values(ax, &keys, &fixed_doc).map_err(|m| {
                    let at = if m.starts_with("an axis needs") || m.starts_with("`values`") || m.starts_with("`range`")
                    {
                        &p
                    } else {
                        &key_path
                    };
                    err(at, &keys[0].text, m)
                })?;
                let name = ax.name.clone().unwrap_or_else(|| {
                    let k = keys_text.join(", ");
                    if ax.scale.is_some() {
                        format!("{k} (scale)")
                    } else {
                        k
                    }
                });
                let mut kp = p.clone();
                kp.push(Seg::Key(if ax.key.is_some() { "key" } else { "keys" }));
                let line = crate::spec::line_of(text, &kp);
                let col = match columns.iter().position(|c| c.name == name && !c.drawn) {
                    // the same axis name in several sweeps is one column
                    Some(ci) if columns[ci].keys == keys => ci,
                    Some(_) => {
                        return Err(err(
                            &p,
                            &name,
                            format!("two axes are named `{name}` with different keys; give one another `name`"),
                        ))
                    }
                    None => {
                        columns.push(Column {
                            name: name.clone(),
                            keys: keys.clone(),
                            sweep: gname.as_ref().map(|_| gi),
                            drawn: false,
                            line,
                        });
                        columns.len() - 1
                    }
                };
                g.axes.push(col);
                g.cells.push(av.per_value.iter().map(|(_, c, _)| c.clone()).collect());
                g.numbers.push(av.per_value.iter().map(|(_, _, n)| *n).collect());
                vals.push(av);
            }
            groups.push(g);
            group_values.push(vals);
        }
        // Monte Carlo keys
        let mut drawn: Vec<(KeyPath, &VarySpec, Option<f64>, usize)> = Vec::new();
        if let Some(mc) = &spec.monte_carlo {
            for (i, v) in mc.vary.iter().enumerate() {
                let p = [
                    Seg::Key("monte_carlo"),
                    Seg::Key("vary"),
                    Seg::Index(i),
                    Seg::Key("key"),
                ];
                let key = parse_key(&v.key, &p)?;
                let what = format!("monte_carlo.vary[{}]", i + 1);
                if let Some(prev) = owner.get(&key.segments) {
                    return Err(twice(&key, prev, &what, &p));
                }
                owner.insert(key.segments.clone(), what);
                let base_value = edit::get_number(&fixed_doc, &key);
                if v.relative && base_value.is_none() {
                    return Err(err(
                        &p,
                        &key.text,
                        format!("`relative = true` needs a number at `{key}` in the base scenario"),
                    ));
                }
                let name = v.name.clone().unwrap_or_else(|| key.text.clone());
                columns.push(Column {
                    name,
                    keys: vec![key.clone()],
                    sweep: None,
                    drawn: true,
                    line: crate::spec::line_of(text, &p),
                });
                drawn.push((key, v, base_value, columns.len() - 1));
            }
        }
        // what the report shows must exist
        let numeric: Vec<String> = crate::columns::result_columns(dof)
            .into_iter()
            .filter(|c| !["label", "law", "status", "status_detail"].contains(&c.as_str()))
            .collect();
        for (i, m) in spec.report.metrics.iter().enumerate() {
            if !numeric.contains(m) {
                return Err(err(
                    &[Seg::Key("report"), Seg::Key("metrics"), Seg::Index(i)],
                    "report.metrics",
                    format!(
                        "`{m}` is not a numeric column of results.csv (for example rmse_c_mm, steady_rmse_c_mm, rmse_q_deg, torque_tv_Nm, settle_m_p_s; docs/studies.md lists them)"
                    ),
                ));
            }
        }
        for (i, l) in spec.report.compare.iter().enumerate() {
            if !labels.contains(l) {
                return Err(err(
                    &[Seg::Key("report"), Seg::Key("compare"), Seg::Index(i)],
                    "report.compare",
                    format!(
                        "`{l}` is not a controller of the study (it runs: {})",
                        labels.join(", ")
                    ),
                ));
            }
        }
        for c in &columns {
            if FIXED_COLUMNS.contains(&c.name.as_str()) || crate::columns::result_columns(dof).contains(&c.name) {
                return Err(StudyError::spec(
                    origin,
                    c.line,
                    &c.name,
                    format!(
                        "the column name `{}` is taken by a fixed column of results.csv; give the entry a `name`",
                        c.name
                    ),
                ));
            }
        }
        let check_robot = |sc: &Scenario| -> Result<(), (Option<String>, String)> {
            sc.validate_for_dof(dof).map_err(|e| scenario_message(&e))?;
            let ts = 1.0 / sc.control_rate;
            for l in &labels {
                let Some(c) = sc.controllers.get(l) else {
                    return Err((None, format!("the controller `{l}` is gone")));
                };
                let r = match &robot {
                    AnyRobot::Three(r) => pkm_control::build(c, r, ts).map(|_| ()),
                    AnyRobot::Four(r) => pkm_control::build(c, r, ts).map(|_| ()),
                };
                if let Err(e) = r {
                    let located = sc.controller_error(l, e);
                    return Err(match located {
                        pkm_sim::run::SimError::Scenario(se) => scenario_message(&se),
                        other => (None, other.to_string()),
                    });
                }
            }
            Ok(())
        };
        // distributions: every value they can produce must be a valid scenario value
        for (di, (key, v, base_value, _)) in drawn.iter().enumerate() {
            let p = [
                Seg::Key("monte_carlo"),
                Seg::Key("vary"),
                Seg::Index(di),
                Seg::Key("distribution"),
            ];
            let (lo, hi) = support(v);
            // a typical value first (the key itself is checked with it), then the support's ends
            let typical = match v.distribution {
                Distribution::Normal => v.mean.unwrap_or(0.0),
                _ => v.low.unwrap_or(0.0),
            };
            for end in [typical, lo, hi] {
                let x = if v.relative {
                    end * base_value.unwrap_or(1.0)
                } else {
                    end
                };
                let mut doc = fixed_doc.clone();
                edit::set(&mut doc, key, &toml::Value::Float(x)).map_err(|m| err(&p, &key.text, m.to_string()))?;
                let unbounded = end.is_infinite() || end.abs() >= 1e300;
                let checked = scenario::load_str(&doc.to_string(), origin)
                    .map_err(|e| scenario_message(&e))
                    .and_then(|sc| check_robot(&sc));
                if let Err((None, msg)) = &checked {
                    // not a value out of range: the key itself (unknown, or not a number)
                    let at = [
                        Seg::Key("monte_carlo"),
                        Seg::Key("vary"),
                        Seg::Index(di),
                        Seg::Key("key"),
                    ];
                    return Err(err(
                        &at,
                        &key.text,
                        format!("`{key}` cannot be drawn: {msg} (a Monte Carlo key takes a floating-point number; vary an integer or a text with an axis of `values`)"),
                    ));
                }
                if let Err((_, msg)) = checked {
                    let allowed = msg
                        .rsplit_once("(allowed: ")
                        .map(|(_, a)| format!("allowed: {}", a.trim_end_matches(')')))
                        .unwrap_or(msg.clone());
                    let what = if unbounded {
                        format!(
                            "can produce unbounded values ({}), which `{key}` does not take ({allowed}); truncate it with `min` / `max`",
                            if end < 0.0 { "−∞" } else { "+∞" }
                        )
                    } else {
                        format!("can produce {x}, which is not a valid value: {msg}")
                    };
                    return Err(err(
                        &p,
                        &key.text,
                        format!("the {} distribution of `{key}` {what}", dist_name(v.distribution)),
                    ));
                }
            }
        }

        // the points
        let replications = spec.replications.max(1);
        let draws = spec.monte_carlo.as_ref().map(|m| m.draws);
        let mut points: Vec<Point> = Vec::new();
        let mut runs: Vec<RunPlan> = Vec::new();
        let mut by_id: HashMap<String, usize> = HashMap::new();
        for (gi, g) in groups.iter().enumerate() {
            let sizes: Vec<usize> = g.cells.iter().map(|c| c.len()).collect();
            let combos: usize = sizes.iter().product();
            for combo in 0..combos.max(1) {
                // first axis varies slowest
                let mut grid = vec![0; sizes.len()];
                let mut rest = combo;
                for a in (0..sizes.len()).rev() {
                    grid[a] = rest % sizes[a];
                    rest /= sizes[a];
                }
                let mut doc = fixed_doc.clone();
                let mut cells = vec![String::new(); columns.len()];
                let mut numbers = vec![None; columns.len()];
                for (a, &vi) in grid.iter().enumerate() {
                    let col = g.axes[a];
                    let (vals, cell, num) = &group_values[gi][a].per_value[vi];
                    for (k, v) in columns[col].keys.iter().zip(vals) {
                        edit::set(&mut doc, k, v)
                            .map_err(|m| StudyError::spec(origin, columns[col].line, &k.text, m.to_string()))?;
                    }
                    cells[col] = cell.clone();
                    numbers[col] = *num;
                }
                for d in 0..draws.unwrap_or(1) {
                    let mut doc = doc.clone();
                    let mut cells = cells.clone();
                    let mut numbers = numbers.clone();
                    if let Some(mc) = &spec.monte_carlo {
                        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mc.seed);
                        rng.set_stream(d as u64);
                        for (di, (key, v, base_value, col)) in drawn.iter().enumerate() {
                            let x = draw(v, &mut rng).map_err(|m| {
                                err(
                                    &[Seg::Key("monte_carlo"), Seg::Key("vary"), Seg::Index(di)],
                                    &key.text,
                                    m,
                                )
                            })?;
                            let x = if v.relative { x * base_value.unwrap_or(1.0) } else { x };
                            edit::set(&mut doc, key, &toml::Value::Float(x))
                                .map_err(|m| StudyError::spec(origin, columns[*col].line, &key.text, m.to_string()))?;
                            cells[*col] = crate::fmt::fmt_num(x);
                            numbers[*col] = Some(x);
                        }
                    }
                    for r in 0..replications {
                        let mut doc = doc.clone();
                        let seed = base.seed.wrapping_add(r as u64);
                        if r > 0 {
                            doc["seed"] = toml_edit::value(seed as i64);
                        }
                        let index = points.len();
                        let describe = || {
                            let mut parts: Vec<String> = columns
                                .iter()
                                .zip(&cells)
                                .filter(|(_, c)| !c.is_empty())
                                .map(|(col, c)| format!("{} = {c}", col.name))
                                .collect();
                            if r > 0 {
                                parts.push(format!("seed = {seed}"));
                            }
                            format!(
                                "point {index}{}",
                                if parts.is_empty() {
                                    String::new()
                                } else {
                                    format!(" ({})", parts.join(", "))
                                }
                            )
                        };
                        let locate = |key: Option<&str>| -> Option<usize> {
                            key.and_then(|key| {
                                columns
                                    .iter()
                                    .zip(&cells)
                                    .find(|(c, cell)| {
                                        !cell.is_empty() && c.keys.iter().any(|k| k.text == key || dotted_eq(k, key))
                                    })
                                    .and_then(|(c, _)| c.line)
                            })
                            .or_else(|| g.axes.first().and_then(|&c| columns[c].line))
                            .or_else(|| drawn.first().and_then(|d| columns[d.3].line))
                        };
                        let sc = match scenario::load_str(&doc.to_string(), origin) {
                            Ok(sc) => sc,
                            Err(e) => {
                                let (key, msg) = scenario_message(&e);
                                return Err(StudyError::spec(
                                    origin,
                                    locate(key.as_deref()),
                                    key.as_deref().unwrap_or("axis"),
                                    format!("{}: {msg}", describe()),
                                ));
                            }
                        };
                        if let Err((key, msg)) = check_robot(&sc) {
                            return Err(StudyError::spec(
                                origin,
                                locate(key.as_deref()),
                                key.as_deref().unwrap_or("axis"),
                                format!("{}: {msg}", describe()),
                            ));
                        }
                        let mut point_runs = Vec::with_capacity(labels.len());
                        for l in &labels {
                            let mut one = sc.clone();
                            one.controllers.retain(|k, _| k == l);
                            one.outputs = OutputConfig {
                                csv: spec.outputs.series,
                                plots: false,
                                replay: pkm_sim::replay::ReplayFormat::None,
                                ..OutputConfig::default()
                            };
                            let id = run_id(&one);
                            let ri = match by_id.get(&id) {
                                Some(&ri) => ri,
                                None => {
                                    runs.push(RunPlan {
                                        id: id.clone(),
                                        label: l.clone(),
                                        law: one.controllers[l].law().to_string(),
                                        scenario: one,
                                        points: Vec::new(),
                                    });
                                    by_id.insert(id, runs.len() - 1);
                                    runs.len() - 1
                                }
                            };
                            if !runs[ri].points.contains(&index) {
                                runs[ri].points.push(index);
                            }
                            point_runs.push(ri);
                        }
                        points.push(Point {
                            index,
                            sweep: g.name.clone(),
                            group: gi,
                            grid: grid.clone(),
                            draw: draws.map(|_| d),
                            replication: r,
                            seed,
                            cells: cells.clone(),
                            numbers: numbers.clone(),
                            runs: point_runs,
                        });
                    }
                }
            }
        }
        if points.is_empty() || runs.is_empty() {
            return Err(StudyError::spec(
                origin,
                None,
                "axis",
                "an empty study: no point to run",
            ));
        }
        let hash = {
            use sha2::{Digest, Sha256};
            let mut h = Sha256::new();
            h.update(serde_json::to_string(&spec).unwrap_or_default().as_bytes());
            h.update(b"\n");
            h.update(base_text.as_bytes());
            h.finalize().iter().map(|b| format!("{b:02x}")).collect::<String>()
        };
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
            points,
            runs,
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

fn dotted_eq(k: &KeyPath, key: &str) -> bool {
    let refs: Vec<&str> = k.segments.iter().map(|s| s.as_str()).collect();
    pkm_sim::scenario::dotted(&refs) == key
}

/// The id of a run: the first 16 hex digits of the SHA-256 of its scenario, outputs excluded.
pub fn run_id(sc: &Scenario) -> String {
    let mut s = sc.clone();
    s.outputs = OutputConfig::default();
    s.hash()[..16].to_string()
}

fn dist_name(d: Distribution) -> &'static str {
    match d {
        Distribution::Uniform => "uniform",
        Distribution::Normal => "normal",
        Distribution::LogUniform => "log-uniform",
    }
}

/// The ends of a distribution's support (±1e300 for an unbounded side).
fn support(v: &VarySpec) -> (f64, f64) {
    match v.distribution {
        Distribution::Uniform | Distribution::LogUniform => (v.low.unwrap_or(0.0), v.high.unwrap_or(0.0)),
        Distribution::Normal => (v.min.unwrap_or(-1e300), v.max.unwrap_or(1e300)),
    }
}

fn draw(v: &VarySpec, rng: &mut rand_chacha::ChaCha8Rng) -> Result<f64, String> {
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

fn axis_values(ax: &AxisSpec, keys: &[KeyPath], doc: &DocumentMut) -> Result<AxisValues, String> {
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

/// The most points a study may have (grid points × Monte Carlo draws × replications, summed
/// over its sweeps), and the most values an axis may have: a larger study is refused before
/// anything is built, with its count. Every point is a scenario checked and kept in memory.
pub const MAX_POINTS: u64 = 50_000;

/// The most runs (points × controllers) a study may have.
pub const MAX_RUNS: u64 = 100_000;

/// The number of values an axis asks for, as written (before any is made).
fn axis_len(ax: &AxisSpec) -> u64 {
    [
        ax.values.as_ref().map_or(0, |v| v.len() as u64),
        ax.range.as_ref().map_or(0, |r| r.steps as u64),
        ax.scale.as_ref().map_or(0, |v| v.len() as u64),
    ]
    .into_iter()
    .max()
    .unwrap_or(0)
}

/// Counts the points of a specification from its numbers alone and refuses one above
/// [`MAX_POINTS`] (or an axis above it), located at the entry that makes it large.
fn check_counts(spec: &StudySpec, text: &str, origin: &str) -> Result<u64, StudyError> {
    let err = |path: &[Seg], key: &str, msg: String| spec_err(text, origin, path, key, msg);
    let grids: Vec<(Vec<Seg>, &[AxisSpec])> = if spec.sweep.is_empty() {
        vec![(vec![], &spec.axis[..])]
    } else {
        spec.sweep
            .iter()
            .enumerate()
            .map(|(i, s)| (vec![Seg::Key("sweep"), Seg::Index(i)], &s.axis[..]))
            .collect()
    };
    let mut grid_points: u128 = 0;
    let mut largest: (u64, Vec<Seg>) = (0, vec![Seg::Key("axis")]);
    for (prefix, axes) in &grids {
        let mut product: u128 = 1;
        for (ai, ax) in axes.iter().enumerate() {
            let n = axis_len(ax);
            let mut p = prefix.clone();
            p.extend([Seg::Key("axis"), Seg::Index(ai)]);
            if n > MAX_POINTS {
                return Err(err(
                    &p,
                    "axis",
                    format!("this axis has {n} values, more than the limit of {MAX_POINTS} values of an axis (and points of a study)"),
                ));
            }
            if n > largest.0 {
                largest = (n, p);
            }
            product = product.saturating_mul(n as u128);
        }
        grid_points = grid_points.saturating_add(product);
    }
    let draws = spec.monte_carlo.as_ref().map_or(1, |m| m.draws as u64);
    let reps = u64::from(spec.replications);
    let total = grid_points.saturating_mul(draws as u128).saturating_mul(reps as u128);
    if total > MAX_POINTS as u128 {
        let at: Vec<Seg> = if reps >= draws && reps as u128 >= grid_points {
            vec![Seg::Key("replications")]
        } else if draws as u128 >= grid_points {
            vec![Seg::Key("monte_carlo"), Seg::Key("draws")]
        } else {
            largest.1
        };
        return Err(err(
            &at,
            "points",
            format!(
                "the study has {total} points ({grid_points} grid point(s) × {draws} draw(s) × {reps} replication(s)), more than the limit of {MAX_POINTS} points of a study; split it into smaller studies"
            ),
        ));
    }
    Ok(total as u64)
}

/// A distribution parameter's name and value.
type Param<'a> = (&'a str, Option<f64>);

fn check_spec_values(spec: &StudySpec, text: &str, origin: &str) -> Result<(), StudyError> {
    let err = |path: &[Seg], key: &str, msg: String| spec_err(text, origin, path, key, msg);
    if crate::files::slug(&spec.name).is_empty() {
        return Err(err(
            &[Seg::Key("name")],
            "name",
            format!(
                "`name` = {:?}: needs at least one letter or digit (it names the output directory)",
                spec.name
            ),
        ));
    }
    if spec.replications == 0 {
        return Err(err(
            &[Seg::Key("replications")],
            "replications",
            "`replications` = 0: at least 1".into(),
        ));
    }
    if !spec.axis.is_empty() && !spec.sweep.is_empty() {
        return Err(err(
            &[Seg::Key("axis")],
            "axis",
            "top-level `[[axis]]` and `[[sweep]]` cannot be mixed: put the axes in a sweep".into(),
        ));
    }
    let mut names = Vec::new();
    for (i, s) in spec.sweep.iter().enumerate() {
        let p = [Seg::Key("sweep"), Seg::Index(i)];
        if s.name.trim().is_empty() || names.contains(&s.name) {
            return Err(err(
                &p,
                "sweep.name",
                format!("sweep name {:?}: each sweep needs a name of its own", s.name),
            ));
        }
        if s.axis.is_empty() {
            return Err(err(&p, "sweep.axis", format!("sweep `{}` has no axis", s.name)));
        }
        names.push(s.name.clone());
    }
    for (name, w) in [("window", &spec.window), ("steady_window", &spec.steady_window)] {
        if let Some(w) = w {
            if w.len() != 2 {
                return Err(err(
                    &[Seg::Key(name)],
                    name,
                    format!("`{name}` = {w:?}: expected [start, end] (2 numbers)"),
                ));
            }
        }
    }
    if let Some(mc) = &spec.monte_carlo {
        if mc.draws == 0 {
            return Err(err(
                &[Seg::Key("monte_carlo"), Seg::Key("draws")],
                "monte_carlo.draws",
                "`draws` = 0: at least 1".into(),
            ));
        }
        if mc.vary.is_empty() {
            return Err(err(
                &[Seg::Key("monte_carlo")],
                "monte_carlo.vary",
                "Monte Carlo draws need at least one `[[monte_carlo.vary]]` key".into(),
            ));
        }
        for (i, v) in mc.vary.iter().enumerate() {
            let p = [Seg::Key("monte_carlo"), Seg::Key("vary"), Seg::Index(i)];
            let name = dist_name(v.distribution);
            let (needs, forbids): (&[Param], &[Param]) = match v.distribution {
                Distribution::Uniform | Distribution::LogUniform => (
                    &[("low", v.low), ("high", v.high)],
                    &[("mean", v.mean), ("std", v.std), ("min", v.min), ("max", v.max)],
                ),
                Distribution::Normal => (&[("mean", v.mean), ("std", v.std)], &[("low", v.low), ("high", v.high)]),
            };
            for (k, x) in needs {
                match x {
                    None => {
                        return Err(err(
                            &p,
                            &v.key,
                            format!("the {name} distribution of `{}` needs `{k}`", v.key),
                        ))
                    }
                    Some(x) if !x.is_finite() => return Err(err(&p, &v.key, format!("`{k}` = {x}: a finite number"))),
                    _ => {}
                }
            }
            if let Some((k, _)) = forbids.iter().find(|(_, x)| x.is_some()) {
                return Err(err(
                    &p,
                    &v.key,
                    format!("`{k}` is not a parameter of the {name} distribution"),
                ));
            }
            match v.distribution {
                Distribution::Uniform if v.low >= v.high => {
                    return Err(err(
                        &p,
                        &v.key,
                        format!(
                            "uniform: `low` ({}) must be below `high` ({})",
                            v.low.unwrap_or(0.0),
                            v.high.unwrap_or(0.0)
                        ),
                    ))
                }
                Distribution::LogUniform if !(v.low.unwrap_or(0.0) > 0.0 && v.low < v.high) => {
                    return Err(err(
                        &p,
                        &v.key,
                        format!(
                            "log-uniform: needs 0 < low < high (got low = {}, high = {})",
                            v.low.unwrap_or(0.0),
                            v.high.unwrap_or(0.0)
                        ),
                    ))
                }
                Distribution::Normal => {
                    if v.std.is_none_or(|s| s <= 0.0 || s.is_nan()) {
                        return Err(err(
                            &p,
                            &v.key,
                            format!("normal: `std` = {} must be > 0", v.std.unwrap_or(0.0)),
                        ));
                    }
                    if let (Some(a), Some(b)) = (v.min, v.max) {
                        if a >= b || a.is_nan() || b.is_nan() {
                            return Err(err(
                                &p,
                                &v.key,
                                format!("normal: `min` ({a}) must be below `max` ({b})"),
                            ));
                        }
                    }
                }
                _ => {}
            }
        }
    }
    if !(spec.outputs.max_gb.is_finite() && spec.outputs.max_gb > 0.0) {
        return Err(err(
            &[Seg::Key("outputs"), Seg::Key("max_gb")],
            "outputs.max_gb",
            format!("`max_gb` = {}: a finite number > 0", spec.outputs.max_gb),
        ));
    }
    if !(spec.report.compare.is_empty() || spec.report.compare.len() == 2) {
        return Err(err(
            &[Seg::Key("report"), Seg::Key("compare")],
            "report.compare",
            format!(
                "`compare` = {:?}: two controller labels (the improvement of the second over the first)",
                spec.report.compare
            ),
        ));
    }
    Ok(())
}
