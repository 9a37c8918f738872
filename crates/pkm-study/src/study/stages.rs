//! The stages that read a specification against its base scenario, in the order
//! [`Study::from_parts`] calls them: the controllers, the fixed edits, the axes of each grid,
//! the Monte Carlo keys, and what the report names ([`super::expand`] has the later stages:
//! the values the distributions can produce, and the points with their runs). Each stage checks what it builds and refuses it with an error located at the entry of
//! the specification that asked for it.
//!
//! [`Study::from_parts`]: super::Study

use std::collections::HashMap;

use pkm_model::AnyRobot;
use pkm_sim::scenario::{self, Scenario};
use toml_edit::DocumentMut;

use super::checks::MAX_RUNS;
use super::plan::{Column, Group};
use super::values::{axis_values, AxisValues};
use crate::columns::{result_columns, FIXED_COLUMNS};
use crate::edit::{self, KeyPath};
use crate::error::{scenario_message, StudyError};
use crate::spec::{spec_err, AxisSpec, Seg, StudySpec, VarySpec};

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
    pub(crate) fn err(&self, path: &[Seg], key: &str, message: impl Into<String>) -> StudyError {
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
                if prev.starts_with("an axis of sweep")
                    && !prev.ends_with(&format!("`{}`", grid.unwrap_or_default())) => {}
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

pub(crate) fn dotted_eq(k: &KeyPath, key: &str) -> bool {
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

/// The specification path of a `[[monte_carlo.vary]]` entry's key `last`.
pub(crate) fn vary_path(i: usize, last: &'static str) -> [Seg<'static>; 4] {
    [Seg::Key("monte_carlo"), Seg::Key("vary"), Seg::Index(i), Seg::Key(last)]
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) const SRC: Src = Src {
        text: "",
        origin: "t.toml",
    };

    /// paper-s1 resolved, as a study sees its base: the scenario and its TOML document.
    pub(crate) fn base() -> (Scenario, DocumentMut) {
        let (b, dir) = scenario::load("paper-s1").unwrap();
        let text = b.resolved(dir.as_deref()).unwrap().to_toml();
        (scenario::load_str(&text, "base").unwrap(), text.parse().unwrap())
    }

    pub(crate) fn spec(extra: &str) -> StudySpec {
        toml::from_str(&format!("name = \"t\"\nbase = \"paper-s1\"\n{extra}")).unwrap()
    }

    fn src(text: &str) -> Src<'_> {
        Src { text, origin: "t.toml" }
    }

    #[test]
    fn controllers_are_picked_by_label_or_law_in_the_base_order_within_the_run_limit() {
        let (b, _) = base();
        let s = spec("controllers = [\"Adaptive TSM\", \"tsm\"]");
        let (labels, laws) = select_controllers(&SRC, &s, &b, 1).unwrap();
        assert_eq!(labels, ["TSM", "Adaptive TSM"]);
        assert_eq!(laws, ["tsm", "adaptive-tsm"]);
        let (all, _) = select_controllers(&SRC, &spec(""), &b, 1).unwrap();
        assert_eq!(all.len(), b.controllers.len());
        let text = "name = \"t\"\nbase = \"paper-s1\"\ncontrollers = [\"TSM\",\n \"Nope\"]\n";
        let e = select_controllers(&src(text), &toml::from_str(text).unwrap(), &b, 1).unwrap_err();
        assert!(e.to_string().starts_with("t.toml:4: `Nope` is not a controller"), "{e}");
        let e = select_controllers(&SRC, &s, &b, MAX_RUNS / 2 + 1).unwrap_err();
        assert!(e.to_string().contains("more than the limit of"), "{e}");
    }

    #[test]
    fn fixed_edits_are_applied_owned_once_and_checked_at_their_line() {
        let (_, doc) = base();
        let s = spec("duration = 0.5\n[[set]]\nkey = \"sensors.noise_std\"\nvalue = 1e-6\n");
        let mut owners = Owners::default();
        let (fixed, edited) = fixed_edits(&SRC, &s, &doc, &mut owners).unwrap();
        assert_eq!(fixed.len(), 2);
        assert_eq!(
            edit::get_number(&edited, &KeyPath::parse("duration").unwrap()),
            Some(0.5)
        );
        assert_eq!(
            edit::get_number(&edited, &KeyPath::parse("sensors.noise_std").unwrap()),
            Some(1e-6)
        );
        // a key owned already (here by `duration`) cannot be an axis
        let again = owners.claim_axis(&SRC, &KeyPath::parse("duration").unwrap(), None, &[]);
        assert!(again
            .unwrap_err()
            .to_string()
            .contains("edited twice (`duration` and an axis)"));
        let text = "name = \"t\"\nbase = \"paper-s1\"\n[[set]]\nkey = \"sensors.noise_std\"\nvalue = -1.0\n";
        let e = fixed_edits(&src(text), &toml::from_str(text).unwrap(), &doc, &mut Owners::default()).unwrap_err();
        assert!(e.to_string().starts_with("t.toml:4: "), "{e}");
        assert!(e.to_string().contains("allowed"), "{e}");
    }

    #[test]
    fn one_axis_name_in_several_sweeps_is_one_column_and_a_scale_multiplies_the_base() {
        let (_, doc) = base();
        let mut sweep = String::new();
        for n in ["a", "b"] {
            sweep.push_str(&format!(
                "[[sweep]]\nname = \"{n}\"\n[[sweep.axis]]\nkey = \"plant.friction.viscous\"\nname = \"f\"\nscale = [0.5, 2.0]\n"
            ));
        }
        let s = spec(&sweep);
        let axes = grid_axes(&SRC, &s, &doc, &mut Owners::default()).unwrap();
        assert_eq!(axes.columns.len(), 1, "one column for both sweeps");
        assert_eq!(axes.groups.len(), 2);
        assert_eq!(axes.groups[1].axes, [0]);
        let base_value = edit::get_number(&doc, &KeyPath::parse("plant.friction.viscous").unwrap()).unwrap();
        let (vals, cell, num) = &axes.values[0][0].per_value[1];
        assert_eq!(vals[0], toml::Value::Float(base_value * 2.0));
        assert_eq!((cell.as_str(), *num), ("2", Some(2.0)));
        // the same key twice in one grid is refused
        let s = spec("[[axis]]\nkey = \"sensors.noise_std\"\nvalues = [0.0]\n[[axis]]\nkey = \"sensors.noise_std\"\nvalues = [1e-6]\n");
        let e = grid_axes(&SRC, &s, &doc, &mut Owners::default()).err().unwrap();
        assert!(e.to_string().contains("edited twice (an axis and an axis)"), "{e}");
    }

    #[test]
    fn drawn_keys_get_columns_after_the_axes_and_a_relative_one_needs_a_number() {
        let (_, doc) = base();
        let mc = "[monte_carlo]\ndraws = 2\nseed = 1\n[[monte_carlo.vary]]\nkey = \"plant.payload.mass\"\ndistribution = \"uniform\"\nlow = 0.0\nhigh = 1.0\n";
        let s = spec(mc);
        let mut columns = vec![Column {
            name: "x".into(),
            keys: vec![],
            sweep: None,
            drawn: false,
            line: None,
        }];
        let d = drawn_keys(&SRC, &s, &doc, &mut Owners::default(), &mut columns).unwrap();
        assert_eq!((d.len(), d[0].column), (1, 1));
        assert!(columns[1].drawn && columns[1].name == "plant.payload.mass");
        let s = spec(
            &mc.replace("high = 1.0", "high = 1.0\nrelative = true")
                .replace("plant.payload.mass", "name"),
        );
        let e = drawn_keys(&SRC, &s, &doc, &mut Owners::default(), &mut Vec::new())
            .err()
            .unwrap();
        assert!(
            e.to_string().contains("`relative = true` needs a number at `name`"),
            "{e}"
        );
    }

    #[test]
    fn the_report_names_only_numeric_columns_and_running_controllers() {
        let labels = ["TSM".to_string()];
        let col = |name: &str| Column {
            name: name.into(),
            keys: vec![],
            sweep: None,
            drawn: false,
            line: Some(7),
        };
        let ok = spec("[report]\nmetrics = [\"rmse_c_mm\"]\ncompare = []\n");
        check_report(&SRC, &ok, &labels, 4, &[col("mass")]).unwrap();
        let bad = spec("[report]\nmetrics = [\"status\"]\n");
        assert!(check_report(&SRC, &bad, &labels, 4, &[]).is_err());
        let bad = spec("[report]\ncompare = [\"TSM\", \"PD\"]\n");
        let e = check_report(&SRC, &bad, &labels, 4, &[]).unwrap_err();
        assert!(e.to_string().contains("`PD` is not a controller of the study"), "{e}");
        let e = check_report(&SRC, &ok, &labels, 4, &[col("seed")]).unwrap_err();
        assert!(e.to_string().starts_with("t.toml:7: the column name `seed`"), "{e}");
    }
}
