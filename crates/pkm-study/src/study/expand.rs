//! The later stages of [`Study::from_parts`]: the values the distributions can produce,
//! checked against the robot and its controllers, and the points of the study with their
//! runs. Each stage checks what it builds and refuses it with an error located at the entry
//! of the specification that asked for it.
//!
//! [`Study::from_parts`]: super::Study

use std::collections::HashMap;

use pkm_model::AnyRobot;
use pkm_sim::scenario::{self, OutputConfig, Scenario};
use rand::SeedableRng;
use toml_edit::DocumentMut;

use super::checks::{dist_name, support};
use super::plan::{run_id, Group, Point, RunPlan};
use super::stages::{dotted_eq, vary_path, Axes, Drawn, Src};
use super::values::draw;
use crate::edit;
use crate::error::{scenario_message, StudyError};
use crate::spec::{Distribution, Seg, StudySpec};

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
                return Err(scenario_message(&sc.controller_error(l, e)));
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
                        edit::set(&mut at.doc, k, v).map_err(|m| {
                            StudyError::spec(self.src.origin, columns[col].line, &k.text, m.to_string())
                        })?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edit::KeyPath;
    use crate::spec::VarySpec;
    use crate::study::stages::tests::{base, spec, SRC};
    use crate::study::stages::{dof_of, grid_axes, Owners};

    #[test]
    fn a_distribution_is_checked_at_both_ends_of_its_support() {
        let (b, doc) = base();
        let robot = pkm_sim::run::load_robot(&b, None).unwrap();
        let labels = vec!["TSM".to_string()];
        let r = Robot {
            robot: &robot,
            dof: dof_of(&robot),
            labels: &labels,
        };
        let vary =
            |text: &str| -> VarySpec { toml::from_str(&format!("key = \"sensors.noise_std\"\n{text}")).unwrap() };
        let fine = vary("distribution = \"uniform\"\nlow = 0.0\nhigh = 1e-6");
        check_distributions(&SRC, &[drawn(&fine)], &doc, &r).unwrap();
        let unbounded = vary("distribution = \"normal\"\nmean = 0.0\nstd = 1e-6");
        let e = check_distributions(&SRC, &[drawn(&unbounded)], &doc, &r).unwrap_err();
        assert!(e.to_string().contains("can produce unbounded values (−∞)"), "{e}");
        let negative = vary("distribution = \"uniform\"\nlow = -1.0\nhigh = 1.0");
        let e = check_distributions(&SRC, &[drawn(&negative)], &doc, &r).unwrap_err();
        assert!(
            e.to_string().contains("can produce -1, which is not a valid value"),
            "{e}"
        );
    }

    fn drawn(v: &VarySpec) -> Drawn<'_> {
        Drawn {
            key: KeyPath::parse("sensors.noise_std").unwrap(),
            vary: v,
            base_value: None,
            column: 0,
        }
    }

    #[test]
    fn the_first_axis_varies_slowest() {
        let all: Vec<Vec<usize>> = (0..6).map(|c| grid_index(c, &[2, 3])).collect();
        assert_eq!(all, [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]]);
        assert_eq!(grid_index(0, &[]), Vec::<usize>::new());
    }

    #[test]
    fn points_share_runs_of_equal_content_and_replications_take_the_next_seeds() {
        let (b, doc) = base();
        let robot = pkm_sim::run::load_robot(&b, None).unwrap();
        let labels = vec!["TSM".to_string(), "Adaptive TSM".to_string()];
        let r = Robot {
            robot: &robot,
            dof: dof_of(&robot),
            labels: &labels,
        };
        // an axis TSM does not depend on: TSM runs once for both points
        let s = spec("replications = 2\nduration = 0.1\n[[axis]]\nkey = 'controllers.\"Adaptive TSM\".k3'\nvalues = [10.0, 20.0]\n");
        let axes = grid_axes(&SRC, &s, &doc, &mut Owners::default()).unwrap();
        let e = Expansion {
            src: SRC,
            spec: &s,
            base_seed: b.seed,
            axes: &axes,
            drawn: &[],
            fixed_doc: &doc,
            robot: &r,
        }
        .points()
        .unwrap();
        assert_eq!(e.points.len(), 4, "2 values × 2 replications");
        assert_eq!(e.points[1].seed, b.seed + 1);
        assert_eq!(e.points[2].cells[0], "20");
        // TSM: one run per seed, shared by both values; adaptive TSM: one per point
        assert_eq!(e.points[0].runs[0], e.points[2].runs[0]);
        assert_ne!(e.points[0].runs[0], e.points[1].runs[0]);
        assert_eq!(e.runs.len(), 2 + 4);
        assert_eq!(e.runs[e.points[0].runs[0]].points, [0, 2]);
        assert!(e.runs.iter().all(|r| r.scenario.controllers.len() == 1));
        assert_ne!(study_hash(&s, "a"), study_hash(&s, "b"));
    }
}
