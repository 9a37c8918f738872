//! The checks of a specification made from its own numbers, before any scenario is built:
//! each value in range, and the size of the study within its limits.

use crate::error::StudyError;
use crate::spec::{spec_err, AxisSpec, Distribution, Seg, StudySpec, VarySpec};

/// The most points a study may have (grid points × Monte Carlo draws × replications, summed
/// over its sweeps), and the most values an axis may have: a larger study is refused before
/// anything is built, with its count. Every point is a scenario checked and kept in memory.
pub const MAX_POINTS: u64 = 50_000;

/// The most runs (points × controllers) a study may have.
pub const MAX_RUNS: u64 = 100_000;

/// The name of a distribution as written in a specification.
pub(crate) fn dist_name(d: Distribution) -> &'static str {
    match d {
        Distribution::Uniform => "uniform",
        Distribution::Normal => "normal",
        Distribution::LogUniform => "log-uniform",
    }
}

/// The ends of a distribution's support (±1e300 for an unbounded side).
pub(crate) fn support(v: &VarySpec) -> (f64, f64) {
    match v.distribution {
        Distribution::Uniform | Distribution::LogUniform => (v.low.unwrap_or(0.0), v.high.unwrap_or(0.0)),
        Distribution::Normal => (v.min.unwrap_or(-1e300), v.max.unwrap_or(1e300)),
    }
}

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
pub(crate) fn check_counts(spec: &StudySpec, text: &str, origin: &str) -> Result<u64, StudyError> {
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

pub(crate) fn check_spec_values(spec: &StudySpec, text: &str, origin: &str) -> Result<(), StudyError> {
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
            check_vary(v, &[Seg::Key("monte_carlo"), Seg::Key("vary"), Seg::Index(i)], &err)?;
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

/// One `[[monte_carlo.vary]]` (at `p`): its distribution's parameters, given, finite and
/// consistent.
fn check_vary(v: &VarySpec, p: &[Seg], err: &dyn Fn(&[Seg], &str, String) -> StudyError) -> Result<(), StudyError> {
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
                    p,
                    &v.key,
                    format!("the {name} distribution of `{}` needs `{k}`", v.key),
                ))
            }
            Some(x) if !x.is_finite() => return Err(err(p, &v.key, format!("`{k}` = {x}: a finite number"))),
            _ => {}
        }
    }
    if let Some((k, _)) = forbids.iter().find(|(_, x)| x.is_some()) {
        return Err(err(
            p,
            &v.key,
            format!("`{k}` is not a parameter of the {name} distribution"),
        ));
    }
    match v.distribution {
        Distribution::Uniform if v.low >= v.high => {
            return Err(err(
                p,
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
                p,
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
                    p,
                    &v.key,
                    format!("normal: `std` = {} must be > 0", v.std.unwrap_or(0.0)),
                ));
            }
            if let (Some(a), Some(b)) = (v.min, v.max) {
                if a >= b || a.is_nan() || b.is_nan() {
                    return Err(err(p, &v.key, format!("normal: `min` ({a}) must be below `max` ({b})")));
                }
            }
        }
        _ => {}
    }
    Ok(())
}
