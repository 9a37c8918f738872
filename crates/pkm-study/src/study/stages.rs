//! The stages that expand a specification into a study, in the order [`Study::from_parts`]
//! calls them: the controllers, the fixed edits, the axes of each grid, the Monte Carlo keys,
//! what the report names, the values the distributions can produce, and the points with their
//! runs. Each stage checks what it builds and refuses it with an error located at the entry of
//! the specification that asked for it.
//!
//! [`Study::from_parts`]: super::Study

use std::collections::HashMap;

use pkm_model::AnyRobot;
use pkm_sim::scenario::{self, OutputConfig, Scenario};
use rand::SeedableRng;
use toml_edit::DocumentMut;

use super::checks::{dist_name, support, MAX_RUNS};
use super::plan::{run_id, Column, Group, Point, RunPlan};
use super::values::{axis_values, draw, AxisValues};
use crate::columns::{result_columns, FIXED_COLUMNS};
use crate::edit::{self, KeyPath};
use crate::error::{scenario_message, StudyError};
use crate::spec::{spec_err, AxisSpec, Distribution, Seg, StudySpec, VarySpec};

/// The specification's text and origin, to locate errors at its lines.
#[derive(Clone, Copy)]
pub(crate) struct Src<'a> {
    /// The specification's text.
    pub text: &'a str,
    /// Its origin (file name).
    pub origin: &'a str,
}

impl Src<'_> {
    /// An error at the entry `path` of the specification.
    fn err(&self, path: &[Seg], key: &str, message: impl Into<String>) -> StudyError {
        spec_err(self.text, self.origin, path, key, message)
    }

    /// A key path of the specification, parsed.
    fn key(&self, s: &str, path: &[Seg]) -> Result<KeyPath, StudyError> {
        KeyPath::parse(s).map_err(|m| self.err(path, s, m.to_string()))
    }
}

/// Which entry edits each scenario key: a key is set or varied by one entry only (the same key
/// may be an axis of several sweeps, which run one after the other).
#[derive(Default)]
pub(crate) struct Owners(HashMap<Vec<String>, String>);

impl Owners {
    /// Records that `what` edits `key`, or refuses a key edited twice.
    fn claim(&mut self, src: &Src, key: &KeyPath, what: String, path: &[Seg]) -> Result<(), StudyError> {
        if let Some(prev) = self.0.get(&key.segments) {
            return Err(twice(src, key, prev, &what, path));
        }
        self.0.insert(key.segments.clone(), what);
        Ok(())
    }

    /// As [`Owners::claim`] for an axis of grid `grid` (a sweep's name): an axis of an earlier
    /// sweep may vary the same key.
    fn claim_axis(&mut self, src: &Src, key: &KeyPath, grid: Option<&str>, path: &[Seg]) -> Result<(), StudyError> {
        let what = match grid {
            Some(n) => format!("an axis of sweep `{n}`"),
            None => "an axis".to_string(),
        };
        match self.0.get(&key.segments) {
            Some(prev)
                if prev.starts_with("an axis of sweep") && !prev.ends_with(&format!("`{}`", grid.unwrap_or_default())) => {}
            Some(prev) => return Err(twice(src, key, prev, &what, path)),
            None => {}
        }
        self.0.insert(key.segments.clone(), what);
        Ok(())
    }
}

fn twice(src: &Src, k: &KeyPath, prev: &str, what: &str, path: &[Seg]) -> StudyError {
    src.err(
        path,
        &k.text,
        format!("`{k}` is edited twice ({prev} and {what}); each key may be set or varied by one entry"),
    )
}

fn dotted_eq(k: &KeyPath, key: &str) -> bool {
    let refs: Vec<&str> = k.segments.iter().map(|s| s.as_str()).collect();
    pkm_sim::scenario::dotted(&refs) == key
}

/// The degrees of freedom of a robot.
pub(crate) fn dof_of(robot: &AnyRobot) -> usize {
    match robot {
        AnyRobot::Three(_) => 3,
        AnyRobot::Four(_) => 4,
    }
}

/// Stage 1: the controllers the study runs (labels or law names of the base's controllers,
/// all when none is named), in the base's order, with their laws; refused when the study
/// would have more than [`MAX_RUNS`] runs.
pub(crate) fn select_controllers(
    src: &Src,
    spec: &StudySpec,
    base: &Scenario,
    point_count: u64,
) -> Result<(Vec<String>, Vec<String>), StudyError> {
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
            return Err(src.err(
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
        return Err(src.err(
            &[Seg::Key("controllers")],
            "controllers",
            format!(
                "the study has {run_count} runs ({point_count} points × {} controllers), more than the limit of {MAX_RUNS} runs of a study; run fewer controllers or points",
                labels.len()
            ),
        ));
    }
    let laws = labels.iter().map(|l| base.controllers[l].law().to_string()).collect();
    Ok((labels, laws))
}

/// A fixed edit: the key, its value, and the specification entry that asks for it.
pub(crate) type Fixed = (KeyPath, toml::Value, Vec<Seg<'static>>);

/// Stage 2: the fixed edits (`[[set]]` entries, then `duration`, `window`, `steady_window`)
/// applied to the base, and the edited base checked as a scenario, an error located at the
/// edit that caused it.
pub(crate) fn fixed_edits(
    src: &Src,
    spec: &StudySpec,
    base_doc: &DocumentMut,
    owners: &mut Owners,
) -> Result<(Vec<Fixed>, DocumentMut), StudyError> {
    let mut fixed: Vec<Fixed> = Vec::new();
    for (i, s) in spec.set.iter().enumerate() {
        let p = [Seg::Key("set"), Seg::Index(i), Seg::Key("key")];
        let k = src.key(&s.key, &p)?;
        owners.claim(src, &k, format!("set[{}]", i + 1), &p)?;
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
            owners.claim(src, &k, format!("`{name}`"), &p)?;
            fixed.push((k, v, p));
        }
    }
    let mut fixed_doc = base_doc.clone();
    for (k, v, p) in &fixed {
        edit::set(&mut fixed_doc, k, v).map_err(|m| src.err(p, &k.text, m.to_string()))?;
    }
    // check the fixed edits alone, located at their own lines
    if let Err(e) = scenario::load_str(&fixed_doc.to_string(), src.origin) {
        let (key, msg) = scenario_message(&e);
        let at = key
            .as_deref()
            .and_then(|key| fixed.iter().find(|(k, _, _)| k.text == key || dotted_eq(k, key)))
            .or(fixed.first());
        return Err(match at {
            Some((k, _, p)) => src.err(p, &k.text, msg),
            None => StudyError::from(e),
        });
    }
    Ok((fixed, fixed_doc))
}

/// The grids of a specification: the top-level one, or one per sweep (name, axes, the
/// specification path of the sweep).
fn grids(spec: &StudySpec) -> Vec<(Option<String>, &[AxisSpec], Vec<Seg<'static>>)> {
    if spec.sweep.is_empty() {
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
    }
}

/// The axes of every grid: their columns, the groups, and each axis' values.
pub(crate) struct Axes {
    /// The varied columns (the Monte Carlo keys are added after).
    pub columns: Vec<Column>,
    /// One group per grid.
    pub groups: Vec<Group>,
    /// Per group, per axis, its values.
    pub values: Vec<Vec<AxisValues>>,
}

/// Stage 3: the axes of each grid, their keys parsed and owned, their values made (a `scale`
/// from the fixed-edited base), and one column per axis name (the same name in several sweeps
/// is one column, if it names the same keys).
pub(crate) fn grid_axes(
    src: &Src,
    spec: &StudySpec,
    fixed_doc: &DocumentMut,
    owners: &mut Owners,
) -> Result<Axes, StudyError> {
    let mut out = Axes {
        columns: Vec::new(),
        groups: Vec::new(),
        values: Vec::new(),
    };
    for (gi, (gname, axes, prefix)) in grids(spec).iter().enumerate() {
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
                    return Err(src.err(
                        &p,
                        "axis",
                        "an axis needs `key` (one key) or `keys` (several keys varied together), not both",
                    ))
                }
            };
            let mut key_path = p.clone();
            key_path.push(Seg::Key(if ax.key.is_some() { "key" } else { "keys" }));
            let mut keys = Vec::new();
            for k in &keys_text {
                let key = src.key(k, &key_path)?;
                owners.claim_axis(src, &key, gname.as_deref(), &key_path)?;
                keys.push(key);
            }
            let av = axis_values(ax, &keys, fixed_doc).map_err(|m| {
                let at = if m.starts_with("an axis needs") || m.starts_with("`values`") || m.starts_with("`range`") {
                    &p
                } else {
                    &key_path
                };
                src.err(at, &keys[0].text, m)
            })?;
            let name = ax.name.clone().unwrap_or_else(|| {
                let k = keys_text.join(", ");
                if ax.scale.is_some() {
                    format!("{k} (scale)")
                } else {
                    k
                }
            });
            let line = crate::spec::line_of(src.text, &key_path);
            let col = match out.columns.iter().position(|c| c.name == name && !c.drawn) {
                // the same axis name in several sweeps is one column
                Some(ci) if out.columns[ci].keys == keys => ci,
                Some(_) => {
                    return Err(src.err(
                        &p,
                        &name,
                        format!("two axes are named `{name}` with different keys; give one another `name`"),
                    ))
                }
                None => {
                    out.columns.push(Column {
                        name: name.clone(),
                        keys: keys.clone(),
                        sweep: gname.as_ref().map(|_| gi),
                        drawn: false,
                        line,
                    });
                    out.columns.len() - 1
                }
            };
            g.axes.push(col);
            g.cells.push(av.per_value.iter().map(|(_, c, _)| c.clone()).collect());
            g.numbers.push(av.per_value.iter().map(|(_, _, n)| *n).collect());
            vals.push(av);
        }
        out.groups.push(g);
        out.values.push(vals);
    }
    Ok(out)
}

/// A Monte Carlo key: its path, its entry, its value in the base (for `relative`), and its
/// column.
pub(crate) struct Drawn<'s> {
    /// The key.
    pub key: KeyPath,
    /// Its `[[monte_carlo.vary]]` entry.
    pub vary: &'s VarySpec,
    /// The number at the key in the fixed-edited base, if it is one.
    pub base_value: Option<f64>,
    /// Its index in the columns.
    pub column: usize,
}

fn vary_path(i: usize, last: &'static str) -> [Seg<'static>; 4] {
    [
        Seg::Key("monte_carlo"),
        Seg::Key("vary"),
        Seg::Index(i),
        Seg::Key(last),
    ]
}

/// Stage 4: the Monte Carlo keys, owned, each with a column of its own (after the axes').
pub(crate) fn drawn_keys<'s>(
    src: &Src,
    spec: &'s StudySpec,
    fixed_doc: &DocumentMut,
    owners: &mut Owners,
    columns: &mut Vec<Column>,
) -> Result<Vec<Drawn<'s>>, StudyError> {
    let mut drawn = Vec::new();
    let Some(mc) = &spec.monte_carlo else {
        return Ok(drawn);
    };
    for (i, v) in mc.vary.iter().enumerate() {
        let p = vary_path(i, "key");
        let key = src.key(&v.key, &p)?;
        owners.claim(src, &key, format!("monte_carlo.vary[{}]", i + 1), &p)?;
        let base_value = edit::get_number(fixed_doc, &key);
        if v.relative && base_value.is_none() {
            return Err(src.err(
                &p,
                &key.text,
                format!("`relative = true` needs a number at `{key}` in the base scenario"),
            ));
        }
        columns.push(Column {
            name: v.name.clone().unwrap_or_else(|| key.text.clone()),
            keys: vec![key.clone()],
            sweep: None,
            drawn: true,
            line: crate::spec::line_of(src.text, &p),
        });
        drawn.push(Drawn {
            key,
            vary: v,
            base_value,
            column: columns.len() - 1,
        });
    }
    Ok(drawn)
}

/// Stage 5: what the report names exists (its metrics are numeric columns of `results.csv`,
/// its compared controllers run in the study) and no varied column takes the name of a fixed
/// one.
pub(crate) fn check_report(
    src: &Src,
    spec: &StudySpec,
    labels: &[String],
    dof: usize,
    columns: &[Column],
) -> Result<(), StudyError> {
    let outcome = result_columns(dof);
    for (i, m) in spec.report.metrics.iter().enumerate() {
        let numeric = outcome.contains(m) && !["label", "law", "status", "status_detail"].contains(&m.as_str());
        if !numeric {
            return Err(src.err(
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
            return Err(src.err(
                &[Seg::Key("report"), Seg::Key("compare"), Seg::Index(i)],
                "report.compare",
                format!(
                    "`{l}` is not a controller of the study (it runs: {})",
                    labels.join(", ")
                ),
            ));
        }
    }
    for c in columns {
        if FIXED_COLUMNS.contains(&c.name.as_str()) || outcome.contains(&c.name) {
            return Err(StudyError::spec(
                src.origin,
                c.line,
                &c.name,
                format!(
                    "the column name `{}` is taken by a fixed column of results.csv; give the entry a `name`",
                    c.name
                ),
            ));
        }
    }
    Ok(())
}

/// The robot and the controllers every scenario of the study is checked against.
pub(crate) struct Robot<'a> {
    /// The base's robot.
    pub robot: &'a AnyRobot,
    /// Its degrees of freedom.
    pub dof: usize,
    /// The controllers the study runs.
    pub labels: &'a [String],
}

impl Robot<'_> {
    /// Checks a scenario for the robot and builds each controller; the error's scenario key
    /// (when known) and its message.
    fn check(&self, sc: &Scenario) -> Result<(), (Option<String>, String)> {
        sc.validate_for_dof(self.dof).map_err(|e| scenario_message(&e))?;
        let ts = 1.0 / sc.control_rate;
        for l in self.labels {
            let Some(c) = sc.controllers.get(l) else {
                return Err((None, format!("the controller `{l}` is gone")));
            };
            let r = match self.robot {
                AnyRobot::Three(r) => pkm_control::build(c, r, ts).map(|_| ()),
                AnyRobot::Four(r) => pkm_control::build(c, r, ts).map(|_| ()),
            };
            if let Err(e) = r {
                return Err(match sc.controller_error(l, e) {
                    pkm_sim::run::SimError::Scenario(se) => scenario_message(&se),
                    other => (None, other.to_string()),
                });
            }
        }
        Ok(())
    }
}

/// Stage 6: every value a distribution can produce is a valid scenario value: a typical value
/// (which checks the key itself), then both ends of its support (an unbounded end must be
/// truncated where the key does not take every number).
pub(crate) fn check_distributions(
    src: &Src,
    drawn: &[Drawn],
    fixed_doc: &DocumentMut,
    robot: &Robot,
) -> Result<(), StudyError> {
    for (di, d) in drawn.iter().enumerate() {
        let (key, v) = (&d.key, d.vary);
        let p = vary_path(di, "distribution");
        let (lo, hi) = support(v);
        let typical = match v.distribution {
            Distribution::Normal => v.mean.unwrap_or(0.0),
            _ => v.low.unwrap_or(0.0),
        };
        for end in [typical, lo, hi] {
            let x = if v.relative {
                end * d.base_value.unwrap_or(1.0)
            } else {
                end
            };
            let mut doc = fixed_doc.clone();
            edit::set(&mut doc, key, &toml::Value::Float(x)).map_err(|m| src.err(&p, &key.text, m.to_string()))?;
            let unbounded = end.is_infinite() || end.abs() >= 1e300;
            let checked = scenario::load_str(&doc.to_string(), src.origin)
                .map_err(|e| scenario_message(&e))
                .and_then(|sc| robot.check(&sc));
            match checked {
                Ok(()) => {}
                // not a value out of range: the key itself (unknown, or not a number)
                Err((None, msg)) => {
                    return Err(src.err(
                        &vary_path(di, "key"),
                        &key.text,
                        format!("`{key}` cannot be drawn: {msg} (a Monte Carlo key takes a floating-point number; vary an integer or a text with an axis of `values`)"),
                    ))
                }
                Err((Some(_), msg)) => {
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
                    return Err(src.err(
                        &p,
                        &key.text,
                        format!("the {} distribution of `{key}` {what}", dist_name(v.distribution)),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// The index of combination `combo` on each axis of sizes `sizes`: the first axis varies
/// slowest.
pub(crate) fn grid_index(combo: usize, sizes: &[usize]) -> Vec<usize> {
    let mut grid = vec![0; sizes.len()];
    let mut rest = combo;
    for a in (0..sizes.len()).rev() {
        grid[a] = rest % sizes[a];
        rest /= sizes[a];
    }
    grid
}

/// A point's scenario text and its varied cells, as they are built.
#[derive(Clone)]
struct Variant {
    doc: DocumentMut,
    cells: Vec<String>,
    numbers: Vec<Option<f64>>,
}

/// Everything the points are made from.
pub(crate) struct Expansion<'a, 's> {
    /// The specification's source.
    pub src: Src<'a>,
    /// The specification.
    pub spec: &'s StudySpec,
    /// The base scenario's seed.
    pub base_seed: u64,
    /// The axes.
    pub axes: &'a Axes,
    /// The Monte Carlo keys.
    pub drawn: &'a [Drawn<'s>],
    /// The base with the fixed edits.
    pub fixed_doc: &'a DocumentMut,
    /// The robot the scenarios are checked against.
    pub robot: &'a Robot<'a>,
}

/// The points of a study and its distinct runs.
pub(crate) struct Expanded {
    /// Every point.
    pub points: Vec<Point>,
    /// Every distinct run, in the order the points first need them.
    pub runs: Vec<RunPlan>,
    by_id: HashMap<String, usize>,
}

impl Expansion<'_, '_> {
    /// Stage 7: every point (grid point × draw × replication, group after group), each a
    /// scenario checked against the robot and its controllers, and each controller at each
    /// point a run; runs with the same content are one run, shared by their points.
    pub(crate) fn points(&self) -> Result<Expanded, StudyError> {
        let mut out = Expanded {
            points: Vec::new(),
            runs: Vec::new(),
            by_id: HashMap::new(),
        };
        let columns = &self.axes.columns;
        for (gi, g) in self.axes.groups.iter().enumerate() {
            let sizes: Vec<usize> = g.cells.iter().map(|c| c.len()).collect();
            let combos: usize = sizes.iter().product();
            for combo in 0..combos.max(1) {
                let grid = grid_index(combo, &sizes);
                let mut at = Variant {
                    doc: self.fixed_doc.clone(),
                    cells: vec![String::new(); columns.len()],
                    numbers: vec![None; columns.len()],
                };
                for (a, &vi) in grid.iter().enumerate() {
                    let col = g.axes[a];
                    let (vals, cell, num) = &self.axes.values[gi][a].per_value[vi];
                    for (k, v) in columns[col].keys.iter().zip(vals) {
                        edit::set(&mut at.doc, k, v)
                            .map_err(|m| StudyError::spec(self.src.origin, columns[col].line, &k.text, m.to_string()))?;
                    }
                    at.cells[col] = cell.clone();
                    at.numbers[col] = *num;
                }
                let draws = self.spec.monte_carlo.as_ref().map(|m| m.draws);
                for d in 0..draws.unwrap_or(1) {
                    let drawn = self.with_draw(&at, d)?;
                    for r in 0..self.spec.replications.max(1) {
                        let index = out.points.len();
                        let seed = self.base_seed.wrapping_add(r as u64);
                        let sc = self.point_scenario(g, &drawn, index, r, seed)?;
                        let runs = out.add_runs(&sc, self.robot.labels, self.spec.outputs.series, index);
                        out.points.push(Point {
                            index,
                            sweep: g.name.clone(),
                            group: gi,
                            grid: grid.clone(),
                            draw: draws.map(|_| d),
                            replication: r,
                            seed,
                            cells: drawn.cells.clone(),
                            numbers: drawn.numbers.clone(),
                            runs,
                        });
                    }
                }
            }
        }
        Ok(out)
    }

    /// A variant with the Monte Carlo keys set to draw `d` (ChaCha8 seeded with the spec's
    /// seed, stream `d`: adding draws keeps the others).
    fn with_draw(&self, at: &Variant, d: usize) -> Result<Variant, StudyError> {
        let mut v = at.clone();
        let Some(mc) = &self.spec.monte_carlo else {
            return Ok(v);
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mc.seed);
        rng.set_stream(d as u64);
        let columns = &self.axes.columns;
        for (di, dk) in self.drawn.iter().enumerate() {
            let x = draw(dk.vary, &mut rng).map_err(|m| {
                self.src.err(
                    &[Seg::Key("monte_carlo"), Seg::Key("vary"), Seg::Index(di)],
                    &dk.key.text,
                    m,
                )
            })?;
            let x = if dk.vary.relative {
                x * dk.base_value.unwrap_or(1.0)
            } else {
                x
            };
            edit::set(&mut v.doc, &dk.key, &toml::Value::Float(x))
                .map_err(|m| StudyError::spec(self.src.origin, columns[dk.column].line, &dk.key.text, m.to_string()))?;
            v.cells[dk.column] = crate::fmt::fmt_num(x);
            v.numbers[dk.column] = Some(x);
        }
        Ok(v)
    }

    /// The scenario of point `index` (replication `r`, with `seed`), checked against the
    /// robot; an error names the point by its varied values and is located at the entry that
    /// varies the key at fault.
    fn point_scenario(&self, g: &Group, v: &Variant, index: usize, r: u32, seed: u64) -> Result<Scenario, StudyError> {
        let columns = &self.axes.columns;
        let mut doc = v.doc.clone();
        if r > 0 {
            doc["seed"] = toml_edit::value(seed as i64);
        }
        let describe = || {
            let mut parts: Vec<String> = columns
                .iter()
                .zip(&v.cells)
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
                    .zip(&v.cells)
                    .find(|(c, cell)| !cell.is_empty() && c.keys.iter().any(|k| k.text == key || dotted_eq(k, key)))
                    .and_then(|(c, _)| c.line)
            })
            .or_else(|| g.axes.first().and_then(|&c| columns[c].line))
            .or_else(|| self.drawn.first().and_then(|d| columns[d.column].line))
        };
        let fail = |(key, msg): (Option<String>, String)| {
            StudyError::spec(
                self.src.origin,
                locate(key.as_deref()),
                key.as_deref().unwrap_or("axis"),
                format!("{}: {msg}", describe()),
            )
        };
        let sc = scenario::load_str(&doc.to_string(), self.src.origin).map_err(|e| fail(scenario_message(&e)))?;
        self.robot.check(&sc).map_err(fail)?;
        Ok(sc)
    }
}

impl Expanded {
    /// The runs of point `index` (one per controller, in `labels` order), added to the
    /// study's runs unless a run with the same content is there already.
    fn add_runs(&mut self, sc: &Scenario, labels: &[String], series: bool, index: usize) -> Vec<usize> {
        let mut point_runs = Vec::with_capacity(labels.len());
        for l in labels {
            let mut one = sc.clone();
            one.controllers.retain(|k, _| k == l);
            one.outputs = OutputConfig {
                csv: series,
                plots: false,
                replay: pkm_sim::replay::ReplayFormat::None,
                ..OutputConfig::default()
            };
            let id = run_id(&one);
            let ri = match self.by_id.get(&id) {
                Some(&ri) => ri,
                None => {
                    self.runs.push(RunPlan {
                        id: id.clone(),
                        label: l.clone(),
                        law: one.controllers[l].law().to_string(),
                        scenario: one,
                        points: Vec::new(),
                    });
                    self.by_id.insert(id, self.runs.len() - 1);
                    self.runs.len() - 1
                }
            };
            if !self.runs[ri].points.contains(&index) {
                self.runs[ri].points.push(index);
            }
            point_runs.push(ri);
        }
        point_runs
    }
}

/// Stage 8: the study's hash, of its specification and of its base scenario's text.
pub(crate) fn study_hash(spec: &StudySpec, base_text: &str) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(serde_json::to_string(spec).unwrap_or_default().as_bytes());
    h.update(b"\n");
    h.update(base_text.as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect::<String>()
}
