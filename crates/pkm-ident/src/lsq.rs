//! Weighted linear least squares for identification: row weights, column scaling, the SVD,
//! the numerical rank, named null directions and standard errors.
//!
//! Solves `min ‖W (A x − b)‖²` around a prior `x₀`: with `D = diag(1/‖W a_j‖)` the column
//! scaling (which makes the result independent of the parameters' units) and the SVD
//! `W A D = U Σ Vᵀ`, the directions with `σ_i ≤ tol · σ_max` are not determined by the data;
//! the solution keeps the prior along them (a truncated-SVD solution):
//!
//! ```text
//! x = x₀ + D Σ_{σ_i > tol σ_max} v_i (u_iᵀ W (b − A x₀)) / σ_i
//! ```
//!
//! A column at most [`ZERO_COLUMN`] times the largest column norm is round-off and counts as
//! zero. The residual variance is `s² = ‖W (A x − b)‖² / (m − r)` (`r` the numerical rank) and the
//! covariance of the estimate `s² D (Σ_kept v_i v_iᵀ / σ_i²) D`; its square-rooted diagonal
//! are the standard errors, meaningful when the weighted residuals are uncorrelated with
//! equal variance. The condition number reported is `σ_max / σ_min` of `W A D`.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// A weighted column whose norm is at most this fraction of the largest column norm is
/// round-off and counts as zero: `α̈` recomputed from a motion without rotation, or the
/// derivatives of a robot at rest (`1e-16` of a position differentiated twice at 1 kHz is
/// `1e-10` rad/s²). In SI units the columns of a real motion spread over three or four
/// orders of magnitude (`q̈`, `J`, `g cos q`, `q̇`), so nine leave a wide margin.
pub const ZERO_COLUMN: f64 = 1e-9;

/// A direction of parameter space the data do not determine.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NullDirection {
    /// `σ_i / σ_max` of the direction.
    pub ratio: f64,
    /// The unit right singular vector, in column-normalized coordinates.
    pub scaled: Vec<f64>,
    /// The same direction in the parameters' own units (`D v`), scaled so that its largest
    /// component is ±1: moving the parameters along it does not change the fit.
    pub physical: Vec<f64>,
}

/// The least-squares solution with its diagnostics.
#[derive(Clone, Debug, PartialEq)]
pub struct LsSolution {
    /// The estimate.
    pub x: DVector<f64>,
    /// Standard errors of the estimate (from the determined directions only).
    pub std_error: DVector<f64>,
    /// Singular values of the weighted, column-normalized matrix, descending.
    pub singular_values: Vec<f64>,
    /// `σ_max / σ_min` (infinite with a zero singular value).
    pub condition_number: f64,
    /// Number of determined directions.
    pub rank: usize,
    /// The undetermined directions, least determined first.
    pub null_directions: Vec<NullDirection>,
    /// Per parameter, the norm of its unit axis's component in the undetermined subspace
    /// (0: fully determined by the data, 1: not at all).
    pub undetermined: Vec<f64>,
    /// `s²`, the weighted residual variance.
    pub residual_variance: f64,
    /// Weighted residuals `W (b − A x)`.
    pub residual: DVector<f64>,
}

/// Inputs that cannot be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LsError {
    /// The sizes do not agree.
    #[error("least squares: A is {rows}×{cols}, b has {rhs} rows, {weights} weights, prior of {prior}")]
    Shape {
        /// Rows of A.
        rows: usize,
        /// Columns of A.
        cols: usize,
        /// Length of b.
        rhs: usize,
        /// Number of weights.
        weights: usize,
        /// Length of the prior.
        prior: usize,
    },
    /// Fewer equations than unknowns.
    #[error("least squares: {rows} equations for {cols} unknowns (allowed: at least as many equations)")]
    Underdetermined {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
    },
    /// A non-finite input.
    #[error("least squares: non-finite {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// Every singular value is zero.
    #[error("least squares: the regressor is zero, nothing can be identified")]
    Zero,
}

/// Solves `min ‖W (A x − b)‖²` with row weights `w`, keeping `prior` along the directions
/// whose singular value is at most `rank_tol · σ_max`.
pub fn solve(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    w: &DVector<f64>,
    prior: &DVector<f64>,
    rank_tol: f64,
) -> Result<LsSolution, LsError> {
    let (m, p) = a.shape();
    if b.len() != m || w.len() != m || prior.len() != p {
        return Err(LsError::Shape {
            rows: m,
            cols: p,
            rhs: b.len(),
            weights: w.len(),
            prior: prior.len(),
        });
    }
    if m < p || p == 0 {
        return Err(LsError::Underdetermined { rows: m, cols: p });
    }
    for (what, ok) in [
        ("regressor", a.iter().all(|v| v.is_finite())),
        ("torques", b.iter().all(|v| v.is_finite())),
        ("weights", w.iter().all(|v| v.is_finite() && *v >= 0.0)),
        ("prior", prior.iter().all(|v| v.is_finite())),
    ] {
        if !ok {
            return Err(LsError::NonFinite { what });
        }
    }
    let mut aw = a.clone();
    for (i, mut row) in aw.row_iter_mut().enumerate() {
        row *= w[i];
    }
    let bw = (b - a * prior).component_mul(w);
    let mut scale = vec![1.0; p];
    let mut zero_column = vec![false; p];
    let norms: Vec<f64> = (0..p).map(|j| aw.column(j).norm()).collect();
    let largest = norms.iter().fold(0.0f64, |m, v| m.max(*v));
    for j in 0..p {
        if norms[j] > ZERO_COLUMN * largest {
            scale[j] = norms[j];
            aw.column_mut(j).scale_mut(1.0 / norms[j]);
        } else {
            // round-off, not signal: a column that explains nothing
            aw.column_mut(j).fill(0.0);
            zero_column[j] = true;
        }
    }
    let svd = aw.clone().svd(true, true);
    let u = svd.u.as_ref().expect("requested");
    let vt = svd.v_t.as_ref().expect("requested");
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&i, &j| svd.singular_values[j].total_cmp(&svd.singular_values[i]));
    let sv: Vec<f64> = order.iter().map(|&i| svd.singular_values[i]).collect();
    let smax = sv[0];
    if !(smax > 0.0) {
        return Err(LsError::Zero);
    }
    let smin = *sv.last().expect("p ≥ 1");
    let condition_number = if smin > 0.0 { smax / smin } else { f64::INFINITY };
    let mut z = DVector::<f64>::zeros(p);
    let mut cov = DMatrix::<f64>::zeros(p, p);
    let mut undetermined = vec![0.0; p];
    let mut null_directions = Vec::new();
    let mut rank = 0;
    for (&i, &s) in order.iter().zip(sv.iter()) {
        let v: DVector<f64> = vt.row(i).transpose();
        if s > rank_tol * smax {
            rank += 1;
            let c = u.column(i).dot(&bw) / s;
            z += &v * c;
            cov += &v * v.transpose() / (s * s);
        } else {
            for j in 0..p {
                undetermined[j] += v[j] * v[j];
            }
            let phys: Vec<f64> = (0..p).map(|j| v[j] / scale[j]).collect();
            let big = phys
                .iter()
                .fold(0.0f64, |acc, x| if x.abs() > acc.abs() { *x } else { acc });
            null_directions.push(NullDirection {
                ratio: s / smax,
                scaled: v.iter().copied().collect(),
                physical: phys.iter().map(|x| x / big).collect(),
            });
        }
    }
    null_directions.reverse();
    // a zero column's unknown stays exactly at its prior (the SVD's other vectors have
    // round-off components on it)
    for j in 0..p {
        if zero_column[j] {
            z[j] = 0.0;
        }
    }
    let residual = &bw - &aw * &z;
    let dof = m - rank;
    let residual_variance = if dof > 0 {
        residual.norm_squared() / dof as f64
    } else {
        f64::NAN
    };
    let x = prior + DVector::from_iterator(p, (0..p).map(|j| z[j] / scale[j]));
    let std_error = DVector::from_iterator(p, (0..p).map(|j| (residual_variance * cov[(j, j)]).sqrt() / scale[j]));
    Ok(LsSolution {
        x,
        std_error,
        singular_values: sv,
        condition_number,
        rank,
        null_directions,
        undetermined: undetermined.iter().map(|v| v.sqrt()).collect(),
        residual_variance,
        residual,
    })
}

/// The condition number `σ_max / σ_min` of `A` with its columns scaled to unit norm (zero
/// columns, as in [`solve`], count as a zero singular value): the identifiability of the
/// parameters behind `A`, independent of their units.
pub fn scaled_condition_number(a: &DMatrix<f64>) -> f64 {
    let mut s = a.clone();
    let mut zero = false;
    let largest = (0..s.ncols()).map(|j| s.column(j).norm()).fold(0.0f64, f64::max);
    for j in 0..s.ncols() {
        let n = s.column(j).norm();
        if n > ZERO_COLUMN * largest {
            s.column_mut(j).scale_mut(1.0 / n);
        } else {
            zero = true;
        }
    }
    if zero {
        return f64::INFINITY;
    }
    let sv = s.singular_values();
    let (mx, mn) = sv
        .iter()
        .fold((0.0f64, f64::INFINITY), |(a, b), &v| (a.max(v), b.min(v)));
    if mn > 0.0 {
        mx / mn
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem() -> (DMatrix<f64>, DVector<f64>) {
        // 3 parameters of very different magnitudes, 40 equations
        let a = DMatrix::from_fn(40, 3, |i, j| {
            let t = i as f64 * 0.1;
            match j {
                0 => t.sin(),
                1 => 1e3 * (2.0 * t).cos(),
                _ => 1e-2 * (1.0 + t * t),
            }
        });
        let x = DVector::from_vec(vec![1.5, -2e-4, 30.0]);
        let b = &a * &x;
        (a, b)
    }

    #[test]
    fn exact_data_are_recovered_whatever_the_weights_and_the_prior() {
        let (a, b) = problem();
        let w = DVector::from_fn(40, |i, _| 1.0 + (i % 3) as f64);
        for prior in [DVector::zeros(3), DVector::from_vec(vec![7.0, 1.0, -3.0])] {
            let s = solve(&a, &b, &w, &prior, 1e-8).unwrap();
            assert!((s.x[0] - 1.5).abs() < 1e-10 * 1.5, "{}", s.x);
            assert!((s.x[1] + 2e-4).abs() < 1e-10 * 2e-4);
            assert!((s.x[2] - 30.0).abs() < 1e-10 * 30.0);
            assert_eq!(s.rank, 3);
            assert!(s.null_directions.is_empty());
            assert!(s.std_error.iter().all(|e| *e < 1e-9), "{}", s.std_error);
            assert!(s.condition_number.is_finite() && s.condition_number >= 1.0);
        }
    }

    #[test]
    fn standard_errors_match_the_textbook_formula_for_unit_weights() {
        let (a, mut b) = problem();
        for i in 0..40 {
            b[i] += 0.01 * ((i * 7919) % 13) as f64 - 0.06;
        }
        let s = solve(&a, &b, &DVector::repeat(40, 1.0), &DVector::zeros(3), 1e-10).unwrap();
        // reference: the unscaled SVD, (AᵀA)⁻¹ = V Σ⁻² Vᵀ
        let svd = a.clone().svd(true, true);
        let x = svd.solve(&b, 0.0).unwrap();
        let v = svd.v_t.as_ref().unwrap().transpose();
        let inv = &v * DMatrix::from_diagonal(&svd.singular_values.map(|s| 1.0 / (s * s))) * v.transpose();
        let r = &b - &a * &x;
        let s2 = r.norm_squared() / 37.0;
        for j in 0..3 {
            assert!(
                (s.x[j] - x[j]).abs() < 1e-9 * (1e-3 + x[j].abs()),
                "{j}: {} vs {}",
                s.x[j],
                x[j]
            );
            let se = (s2 * inv[(j, j)]).sqrt();
            assert!(
                (s.std_error[j] - se).abs() < 1e-6 * se,
                "{j}: {} vs {se}",
                s.std_error[j]
            );
        }
        assert!((s.residual_variance - s2).abs() < 1e-9 * s2);
    }

    #[test]
    fn a_rank_deficiency_is_named_and_the_prior_kept_along_it() {
        // column 2 = 2 × column 0: only x0 + 2 x2 is determined
        let (mut a, _) = problem();
        let c0 = a.column(0).clone_owned();
        a.set_column(2, &(c0 * 2.0));
        let truth = DVector::from_vec(vec![1.0, 3e-4, 0.5]);
        let b = &a * &truth;
        let prior = DVector::from_vec(vec![0.2, 0.0, 0.1]);
        let s = solve(&a, &b, &DVector::repeat(40, 1.0), &prior, 1e-8).unwrap();
        assert_eq!(s.rank, 2);
        assert_eq!(s.null_directions.len(), 1);
        let d = &s.null_directions[0].physical;
        // the undetermined direction is (2, 0, −1) up to scale, largest component ±1
        assert!(
            (d[0].abs() - 1.0).abs() < 1e-9 && d[1].abs() < 1e-9 && (d[2] + 0.5 * d[0]).abs() < 1e-9,
            "{d:?}"
        );
        assert!(s.undetermined[1] < 1e-9 && s.undetermined[0] > 0.5 && s.undetermined[2] > 0.3);
        // the fit is exact, the determined combination is right, x1 is recovered
        assert!((s.x[0] + 2.0 * s.x[2] - 2.0).abs() < 1e-9);
        assert!((s.x[1] - 3e-4).abs() < 1e-15);
        // and along the null direction the prior is kept: x − prior ⟂ (2, 0, −1) in scaled terms
        let v = &s.null_directions[0].scaled;
        let sc = [a.column(0).norm(), a.column(1).norm(), a.column(2).norm()];
        let dz: f64 = (0..3).map(|j| (s.x[j] - prior[j]) * sc[j] * v[j]).sum();
        assert!(dz.abs() < 1e-9, "{dz}");
        assert!(s.condition_number > 1e12);
        // a zero column is a null direction on that parameter alone
        let mut z = a.clone();
        z.set_column(1, &DVector::zeros(40));
        let s = solve(&z, &b, &DVector::repeat(40, 1.0), &prior, 1e-8).unwrap();
        assert!(s
            .null_directions
            .iter()
            .any(|n| (n.physical[1].abs() - 1.0).abs() < 1e-12));
        assert_eq!(scaled_condition_number(&z), f64::INFINITY);
    }

    #[test]
    fn bad_shapes_and_values_are_errors() {
        let (a, b) = problem();
        let w = DVector::repeat(40, 1.0);
        assert!(matches!(
            solve(&a, &b, &DVector::repeat(3, 1.0), &DVector::zeros(3), 1e-8),
            Err(LsError::Shape { .. })
        ));
        let small = DMatrix::from_element(2, 3, 1.0);
        assert!(matches!(
            solve(
                &small,
                &DVector::zeros(2),
                &DVector::repeat(2, 1.0),
                &DVector::zeros(3),
                1e-8
            ),
            Err(LsError::Underdetermined { rows: 2, cols: 3 })
        ));
        let mut bn = b.clone();
        bn[3] = f64::NAN;
        assert!(matches!(
            solve(&a, &bn, &w, &DVector::zeros(3), 1e-8),
            Err(LsError::NonFinite { what: "torques" })
        ));
        assert!(matches!(
            solve(&DMatrix::zeros(40, 3), &b, &w, &DVector::zeros(3), 1e-8),
            Err(LsError::Zero)
        ));
    }
}
