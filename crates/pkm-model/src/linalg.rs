//! Small dense linear algebra on fixed-size matrices, generic over the size `N`.
//!
//! The mass matrices are solved with `nalgebra::Cholesky`, which works for a generic
//! `Const<N>` and never allocates. These routines stay here, each for a reason:
//!
//! * [`Lu`]: nalgebra's `LU` needs the bound `Const<N>: DimMin<Const<N>>`, which a generic
//!   `const N: usize` does not satisfy, so every function generic over the number of legs would
//!   have to carry it. This LU with partial pivoting (for `J_x`) needs no bound, stores its
//!   factors row-major in plain arrays and multiplies by the pivots' reciprocals, which makes a
//!   4×4 factorization, its determinant and its inverse cost tens of nanoseconds.
//! * [`Ldlt`] and [`solve_spd4_blocks`]: the task-space plant's solve, where the latency of the
//!   dependency chain is what a simulated step waits for (see each).
//! * [`symmetric_eigenvalues`] (cyclic Jacobi): nalgebra's `SymmetricEigen` and `SVD` need
//!   `DimSub<U1>` (and `DimMin`) bounds that a generic `Const<N>` does not satisfy either. The
//!   singular values and condition numbers of the singularity measures come from it.

use nalgebra::{SMatrix, SVector};

/// LU factorization `P A = L U` of an `N × N` matrix with partial pivoting.
///
/// Stored row-major in plain arrays (rows swap as whole arrays, loops over `0..N` index
/// without bounds checks), which is what makes a 4×4 factorization take tens of nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lu<const N: usize> {
    rows: [[f64; N]; N],
    perm: [usize; N],
    /// Smallest |pivot| met, a cheap singularity indicator.
    pub min_pivot: f64,
    /// Largest |pivot| met.
    pub max_pivot: f64,
    sign: f64,
    /// Reciprocals of the pivots: the solves multiply instead of dividing (a division costs
    /// several times a multiplication, and the back substitution is a dependency chain).
    inv_diag: [f64; N],
}

impl<const N: usize> Lu<N> {
    /// Factorizes `a`. Never fails: a zero pivot is kept, and [`Lu::is_singular`] reports it.
    #[inline]
    pub fn new(a: &SMatrix<f64, N, N>) -> Self {
        let mut rows = [[0.0; N]; N];
        for (r, row) in rows.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = a[(r, c)];
            }
        }
        let mut perm = [0usize; N];
        for (i, p) in perm.iter_mut().enumerate() {
            *p = i;
        }
        let mut sign = 1.0;
        let mut min_pivot = f64::INFINITY;
        let mut max_pivot: f64 = 0.0;
        let mut inv_diag = [0.0; N];
        for k in 0..N {
            let mut p = k;
            let mut best = rows[k][k].abs();
            for (r, row) in rows.iter().enumerate().skip(k + 1) {
                let v = row[k].abs();
                if v > best {
                    best = v;
                    p = r;
                }
            }
            if p != k {
                rows.swap(p, k);
                perm.swap(p, k);
                sign = -sign;
            }
            let piv = rows[k][k];
            min_pivot = min_pivot.min(piv.abs());
            max_pivot = max_pivot.max(piv.abs());
            let inv = 1.0 / piv;
            inv_diag[k] = inv;
            if piv == 0.0 {
                continue;
            }
            let pivot_row = rows[k];
            for row in rows.iter_mut().skip(k + 1) {
                let f = row[k] * inv;
                row[k] = f;
                for c in (k + 1)..N {
                    row[c] -= f * pivot_row[c];
                }
            }
        }
        Self {
            rows,
            perm,
            min_pivot,
            max_pivot,
            sign,
            inv_diag,
        }
    }

    /// True when a pivot is zero or not finite.
    #[inline]
    pub fn is_singular(&self) -> bool {
        !(self.min_pivot > 0.0 && self.min_pivot.is_finite() && self.max_pivot.is_finite())
    }

    /// Determinant of the factorized matrix.
    #[inline]
    pub fn determinant(&self) -> f64 {
        let mut d = self.sign;
        for k in 0..N {
            d *= self.rows[k][k];
        }
        d
    }

    #[inline(always)]
    fn forward_back(&self, mut x: [f64; N], start: usize) -> [f64; N] {
        for i in (start + 1)..N {
            let mut s = x[i];
            for j in start..i {
                s -= self.rows[i][j] * x[j];
            }
            x[i] = s;
        }
        for i in (0..N).rev() {
            let mut s = x[i];
            for j in (i + 1)..N {
                s -= self.rows[i][j] * x[j];
            }
            x[i] = s * self.inv_diag[i];
        }
        x
    }

    /// Solves `A x = b`.
    #[inline]
    pub fn solve(&self, b: &SVector<f64, N>) -> SVector<f64, N> {
        let mut x = [0.0; N];
        for i in 0..N {
            x[i] = b[self.perm[i]];
        }
        SVector::<f64, N>::from(self.forward_back(x, 0))
    }

    /// `A⁻¹`, one column per unit vector; the forward substitution of column `c` starts at
    /// the row where the permutation puts its 1, skipping the leading zeros.
    #[inline]
    pub fn inverse(&self) -> SMatrix<f64, N, N> {
        let mut inv = SMatrix::<f64, N, N>::zeros();
        for c in 0..N {
            let mut start = 0;
            while start < N && self.perm[start] != c {
                start += 1;
            }
            let mut x = [0.0; N];
            if start < N {
                x[start] = 1.0;
            }
            let col = self.forward_back(x, start.min(N.saturating_sub(1)));
            for r in 0..N {
                inv[(r, c)] = col[r];
            }
        }
        inv
    }

    /// Solves `A X = B` column by column.
    #[inline]
    pub fn solve_matrix<const C: usize>(&self, b: &SMatrix<f64, N, C>) -> SMatrix<f64, N, C> {
        let mut out = SMatrix::<f64, N, C>::zeros();
        for c in 0..C {
            let col = self.solve(&b.column(c).into_owned());
            out.set_column(c, &col);
        }
        out
    }

    /// Solves `Aᵀ x = b`.
    #[inline]
    pub fn solve_transpose(&self, b: &SVector<f64, N>) -> SVector<f64, N> {
        // Aᵀ = Uᵀ Lᵀ P: solve Uᵀ y = b, Lᵀ z = y, x = Pᵀ z.
        let mut y = [0.0; N];
        for i in 0..N {
            let mut s = b[i];
            for j in 0..i {
                s -= self.rows[j][i] * y[j];
            }
            y[i] = s * self.inv_diag[i];
        }
        for i in (0..N).rev() {
            let mut s = y[i];
            for j in (i + 1)..N {
                s -= self.rows[j][i] * y[j];
            }
            y[i] = s;
        }
        let mut x = SVector::<f64, N>::zeros();
        for i in 0..N {
            x[self.perm[i]] = y[i];
        }
        x
    }
}

/// A pivot (or a block's determinant) of a positive definite matrix: above 0 and finite
/// (false for NaN).
#[inline(always)]
fn positive_finite(v: f64) -> bool {
    v > 0.0 && v < f64::INFINITY
}

/// `A = L D Lᵀ` of a symmetric positive definite matrix, `L` unit lower triangular, with the
/// pivots' reciprocals kept: a solve is multiplications and additions only.
///
/// Why not `nalgebra::Cholesky` (which the joint-space routes use): the simulator's RK4 stages
/// wait for each other's `Ẍ`, so what a stage's solve costs is its latency, and
/// `nalgebra::Cholesky` has a square root and a division on the critical path of every column
/// and a division in every step of both substitutions (twelve divisions and four square roots
/// for 4×4). This factorization has four divisions and no square root; the task-space plant
/// uses it for three legs, and [`solve_spd4_blocks`] (two divisions) for four.
#[derive(Clone, Copy, Debug)]
pub struct Ldlt<const N: usize> {
    l: [[f64; N]; N],
    inv_d: [f64; N],
}

impl<const N: usize> Ldlt<N> {
    /// Factorizes `a` (only its lower triangle is read); `None` when a pivot is not positive
    /// and finite (`a` not numerically positive definite).
    #[inline(always)]
    pub fn new(a: &SMatrix<f64, N, N>) -> Option<Self> {
        let mut l = [[0.0; N]; N];
        let mut inv_d = [0.0; N];
        let mut d = [0.0; N];
        for j in 0..N {
            // l[j][k] holds L_jk d_k for k < j until row j is finished
            let mut djj = a[(j, j)];
            for k in 0..j {
                djj -= l[j][k] * l[j][k] * inv_d[k];
            }
            if !positive_finite(djj) {
                return None;
            }
            d[j] = djj;
            inv_d[j] = 1.0 / djj;
            for i in (j + 1)..N {
                let mut s = a[(i, j)];
                for k in 0..j {
                    s -= l[i][k] * l[j][k] * inv_d[k];
                }
                l[i][j] = s;
            }
        }
        // scale the columns: L_ij = (L_ij d_j) / d_j
        for j in 0..N {
            for i in (j + 1)..N {
                l[i][j] *= inv_d[j];
            }
        }
        let _ = d;
        Some(Self { l, inv_d })
    }

    /// Solves `A x = b`.
    #[inline(always)]
    pub fn solve(&self, b: &SVector<f64, N>) -> SVector<f64, N> {
        let mut x = [0.0; N];
        for i in 0..N {
            let mut s = b[i];
            for k in 0..i {
                s -= self.l[i][k] * x[k];
            }
            x[i] = s;
        }
        for i in 0..N {
            x[i] *= self.inv_d[i];
        }
        for i in (0..N).rev() {
            let mut s = x[i];
            for k in (i + 1)..N {
                s -= self.l[k][i] * x[k];
            }
            x[i] = s;
        }
        SVector::<f64, N>::from(x)
    }
}

/// Solves `A x = b` for a symmetric positive definite 4×4 `A` (only its lower triangle is
/// read) by 2×2 blocks: `A = [P Q; Qᵀ R]`, `P⁻¹` and the Schur complement
/// `S = R − Qᵀ P⁻¹ Q` inverted in closed form. Two divisions on the dependency chain where
/// [`Ldlt`] has four, and the rest in independent products; `None` when `det P` or `det S`
/// is not positive and finite (`A` not numerically positive definite).
///
/// Not the same rounding as [`Ldlt`]: the results agree to a few units in the last place for
/// well-conditioned matrices (the tests bound the residual and the difference over the
/// working space).
#[inline(always)]
pub fn solve_spd4_blocks<const N: usize>(a: &SMatrix<f64, N, N>, b: &SVector<f64, N>) -> Option<SVector<f64, N>> {
    debug_assert_eq!(N, 4);
    let (p00, p10, p11) = (a[(0, 0)], a[(1, 0)], a[(1, 1)]);
    // Q = A[0..2, 2..4], from the lower triangle
    let (q00, q01, q10, q11) = (a[(2, 0)], a[(3, 0)], a[(2, 1)], a[(3, 1)]);
    let (r00, r10, r11) = (a[(2, 2)], a[(3, 2)], a[(3, 3)]);
    let det_p = p00 * p11 - p10 * p10;
    if !positive_finite(det_p) {
        return None;
    }
    let ip = 1.0 / det_p;
    // W = P⁻¹ Q, y = P⁻¹ b_top
    let w00 = (p11 * q00 - p10 * q10) * ip;
    let w01 = (p11 * q01 - p10 * q11) * ip;
    let w10 = (p00 * q10 - p10 * q00) * ip;
    let w11 = (p00 * q11 - p10 * q01) * ip;
    let y0 = (p11 * b[0] - p10 * b[1]) * ip;
    let y1 = (p00 * b[1] - p10 * b[0]) * ip;
    // S = R − Qᵀ W (symmetric), the reduced right-hand side b_bottom − Qᵀ y
    let s00 = r00 - (q00 * w00 + q10 * w10);
    let s10 = r10 - (q01 * w00 + q11 * w10);
    let s11 = r11 - (q01 * w01 + q11 * w11);
    let c0 = b[2] - (q00 * y0 + q10 * y1);
    let c1 = b[3] - (q01 * y0 + q11 * y1);
    let det_s = s00 * s11 - s10 * s10;
    if !positive_finite(det_s) {
        return None;
    }
    let is = 1.0 / det_s;
    let x2 = (s11 * c0 - s10 * c1) * is;
    let x3 = (s00 * c1 - s10 * c0) * is;
    let mut x = SVector::<f64, N>::zeros();
    x[0] = y0 - (w00 * x2 + w01 * x3);
    x[1] = y1 - (w10 * x2 + w11 * x3);
    x[2] = x2;
    x[3] = x3;
    Some(x)
}

/// Eigenvalues of a symmetric matrix by cyclic Jacobi rotations, in ascending order.
///
/// Only the lower triangle's symmetric part is used. Allocation-free; converges to machine
/// precision in a handful of sweeps for the small sizes used here.
pub fn symmetric_eigenvalues<const N: usize>(a: &SMatrix<f64, N, N>) -> SVector<f64, N> {
    let mut m = (a + a.transpose()) * 0.5;
    for _sweep in 0..64 {
        let mut off = 0.0;
        for p in 0..N {
            for q in (p + 1)..N {
                off += m[(p, q)] * m[(p, q)];
            }
        }
        let scale = m.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        if off.sqrt() <= 1e-15 * scale.max(f64::MIN_POSITIVE) {
            break;
        }
        for p in 0..N {
            for q in (p + 1)..N {
                let apq = m[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                let theta = (m[(q, q)] - m[(p, p)]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..N {
                    let mkp = m[(k, p)];
                    let mkq = m[(k, q)];
                    m[(k, p)] = c * mkp - s * mkq;
                    m[(k, q)] = s * mkp + c * mkq;
                }
                for k in 0..N {
                    let mpk = m[(p, k)];
                    let mqk = m[(q, k)];
                    m[(p, k)] = c * mpk - s * mqk;
                    m[(q, k)] = s * mpk + c * mqk;
                }
            }
        }
    }
    let mut ev = SVector::<f64, N>::zeros();
    for i in 0..N {
        ev[i] = m[(i, i)];
    }
    // insertion sort, ascending
    for i in 1..N {
        let mut j = i;
        while j > 0 && ev[j - 1] > ev[j] {
            ev.swap_rows(j - 1, j);
            j -= 1;
        }
    }
    ev
}

/// Singular values of a square matrix, ascending (square roots of the eigenvalues of `AᵀA`).
pub fn singular_values<const N: usize>(a: &SMatrix<f64, N, N>) -> SVector<f64, N> {
    let ata = a.transpose() * a;
    symmetric_eigenvalues(&ata).map(|v| v.max(0.0).sqrt())
}

/// 2-norm condition number `σ_max / σ_min` (infinite for a singular matrix).
pub fn condition_number<const N: usize>(a: &SMatrix<f64, N, N>) -> f64 {
    let sv = singular_values(a);
    let smin = sv[0];
    let smax = sv[N - 1];
    if smin <= 0.0 || !smin.is_finite() {
        f64::INFINITY
    } else {
        smax / smin
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Vector4};

    fn sample() -> Matrix4<f64> {
        Matrix4::new(
            0.0, 2.0, 1.0, -1.0, 3.0, 1.0, 0.5, 2.0, -2.0, 0.3, 4.0, 1.0, 1.0, 1.0, 1.0, 5.0,
        )
    }

    #[test]
    fn lu_solves_and_matches_nalgebra_inverse() {
        let a = sample();
        let b = Vector4::new(1.0, -2.0, 0.5, 3.0);
        let lu = Lu::new(&a);
        let x = lu.solve(&b);
        assert!((a * x - b).norm() < 1e-12);
        let xt = lu.solve_transpose(&b);
        assert!((a.transpose() * xt - b).norm() < 1e-12);
        let det_ref = a.determinant();
        assert!((lu.determinant() - det_ref).abs() < 1e-10 * det_ref.abs());
        let inv = lu.solve_matrix(&Matrix4::identity());
        assert!(
            (lu.inverse() - inv).norm() < 1e-13,
            "inverse() agrees with solving for the identity"
        );
        assert!((inv * a - Matrix4::identity()).norm() < 1e-12);
    }

    #[test]
    fn lu_flags_singular() {
        let mut a = sample();
        let r0 = a.row(0).into_owned();
        a.set_row(3, &(r0 * 2.0));
        let lu = Lu::new(&a);
        assert!(lu.min_pivot < 1e-12 * lu.max_pivot);
    }

    #[test]
    fn ldlt_solves_spd_like_nalgebra_cholesky_and_rejects_indefinite() {
        let a = sample();
        let spd = a.transpose() * a + Matrix4::identity();
        let b = Vector4::new(1.0, 2.0, 3.0, 4.0);
        let x = Ldlt::new(&spd).expect("spd").solve(&b);
        assert!((spd * x - b).norm() < 1e-12 * b.norm());
        let x_ref = nalgebra::Cholesky::new(spd).unwrap().solve(&b);
        assert!((x - x_ref).norm() < 1e-13 * x_ref.norm());
        let mut ind = spd;
        ind[(2, 2)] = -1.0;
        assert!(Ldlt::new(&ind).is_none());
        let mut nan = spd;
        nan[(1, 1)] = f64::NAN;
        assert!(Ldlt::new(&nan).is_none());
    }

    /// The block solve of the plant against the factorization it replaced: SPD matrices of
    /// condition numbers up to about 10⁶, the same answer to the rounding the condition number
    /// allows, and a residual at the rounding level.
    #[test]
    fn block_solve_matches_ldlt_on_spd_matrices() {
        use proptest::prelude::*;
        let entry = -1.0..1.0f64;
        let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig::with_cases(4000));
        runner
            .run(
                &(
                    proptest::array::uniform16(entry.clone()),
                    proptest::array::uniform4(entry),
                    -6.0..0.0f64,
                ),
                |(m, b, shift)| {
                    let m = Matrix4::from_row_slice(&m);
                    let a = m.transpose() * m + Matrix4::identity() * 10f64.powf(shift);
                    let b = Vector4::from_row_slice(&b);
                    let x = solve_spd4_blocks(&a, &b).expect("positive definite");
                    let x_ref = Ldlt::new(&a).expect("positive definite").solve(&b);
                    let cond = condition_number(&a);
                    let scale = a.norm() * x.norm() + b.norm();
                    prop_assert!((a * x - b).norm() <= 1e-15 * cond * scale, "residual, cond {cond:e}");
                    prop_assert!(
                        (x - x_ref).norm() <= 1e-14 * cond * x_ref.norm(),
                        "against L D Lᵀ, cond {cond:e}"
                    );
                    Ok(())
                },
            )
            .unwrap();
    }

    #[test]
    fn block_solve_rejects_what_is_not_positive_definite() {
        let a = sample();
        let spd = a.transpose() * a + Matrix4::identity();
        let b = Vector4::new(1.0, 2.0, 3.0, 4.0);
        assert!(solve_spd4_blocks(&spd, &b).is_some());
        for (i, j, v) in [
            (0, 0, -1.0),
            (1, 1, 0.0),
            (2, 2, -30.0),
            (3, 3, f64::NAN),
            (3, 2, f64::INFINITY),
        ] {
            let mut bad = spd;
            bad[(i, j)] = v;
            assert!(solve_spd4_blocks(&bad, &b).is_none(), "({i}, {j}) = {v}");
            assert_eq!(
                Ldlt::new(&bad).is_none(),
                solve_spd4_blocks(&bad, &b).is_none(),
                "({i}, {j}) = {v}"
            );
        }
    }

    #[test]
    fn jacobi_eigenvalues_match_nalgebra() {
        let a = sample();
        let s = a.transpose() * a;
        let ours = symmetric_eigenvalues(&s);
        let mut theirs: Vec<f64> = s.symmetric_eigenvalues().iter().copied().collect();
        theirs.sort_by(|x, y| x.partial_cmp(y).unwrap());
        for i in 0..4 {
            assert!((ours[i] - theirs[i]).abs() < 1e-10 * theirs[3]);
        }
        let cond = condition_number(&a);
        let svd = a.svd(false, false).singular_values;
        let cref = svd.max() / svd.min();
        assert!((cond - cref).abs() < 1e-8 * cref);
    }
}
