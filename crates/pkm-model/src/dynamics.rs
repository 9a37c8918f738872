//! The nominal dynamic model used by the controllers (docs/model.md §3; paper eq 5-13).
//!
//! Under the paper's Assumptions 1-2 (no friction; each forearm's mass split into halves at its
//! ends):
//!
//! ```text
//! M(q) q̈ + C(q, q̇) q̇ + G(q) = Γ
//! M = I_a 1 + Jᵀ M_p J,   C = Jᵀ M_p J̇,   G = Jᵀ M_p g⃗ − m_a r_Ga g cos q
//! M_p = m_p S + I_p e₄e₄ᵀ,  S = [[1,0,0,0],[0,1,0,0],[0,0,1,ρk],[0,0,ρk,ρk²]]
//! ```
//!
//! with `g⃗ = (0, 0, g, 0)`; for a 3-leg robot `S = 1₃` and there is no `I_p`. The model is
//! linear in `Θ = (m_p, I_p, I_a, m_a r_Ga)` (eq 13): `Y(q, q̇, q̈) Θ = M q̈ + C q̇ + G` with
//! columns `Jᵀ S (Ẍ + g⃗)`, `Jᵀ e₄ (e₄ᵀ Ẍ)`, `q̈`, `−g cos q` and `Ẍ = J q̈ + J̇ q̇`.
//! For a 3-leg robot the `I_p` column is identically zero (the parameter vector keeps four
//! entries so that Veloce and Delta share one code path).

use crate::kinematics::KinState;
use crate::robot::{Robot, GRAVITY};
use crate::{Matrix, Regressor, Theta, Vector};

/// Names of the parameters, in the regressor's column order.
pub const PARAM_NAMES: [&str; 4] = ["m_p", "I_p", "I_a", "m_a_r_Ga"];
/// Units of the parameters, in the regressor's column order.
pub const PARAM_UNITS: [&str; 4] = ["kg", "kg·m²", "kg·m²", "kg·m"];

/// The nominal model's terms at one state.
#[derive(Clone, Copy, Debug)]
pub struct NominalTerms<const N: usize> {
    /// Mass matrix `M(q)`.
    pub m: Matrix<N>,
    /// Coriolis and centrifugal vector `C(q, q̇) q̇`.
    pub c_qd: Vector<N>,
    /// Gravity vector `G(q)`.
    pub g: Vector<N>,
    /// Regressor `Y(q, q̇, q̈)`.
    pub y: Regressor<N>,
    /// `J̇ q̇`.
    pub jdot_qd: Vector<N>,
}

impl<const N: usize> Robot<N> {
    /// `S v` for the nominal plate shape matrix `S` (identity for 3 legs).
    #[inline(always)]
    pub fn plate_shape_mul(&self, v: &Vector<N>) -> Vector<N> {
        let mut out = *v;
        if N == 4 {
            let rk = self.rho * self.k;
            out[2] = v[2] + rk * v[3];
            out[3] = rk * v[2] + rk * self.k * v[3];
        }
        out
    }

    /// The plate shape matrix `S`.
    pub fn plate_shape(&self) -> Matrix<N> {
        let mut s = Matrix::<N>::identity();
        if N == 4 {
            let rk = self.rho * self.k;
            s[(2, 3)] = rk;
            s[(3, 2)] = rk;
            s[(3, 3)] = rk * self.k;
        }
        s
    }

    /// Plate mass matrix `M_p = m_p S + I_p e₄e₄ᵀ` for parameters `theta`.
    pub fn plate_mass_matrix(&self, theta: &Theta) -> Matrix<N> {
        let mut mp = self.plate_shape() * theta[0];
        if N == 4 {
            mp[(3, 3)] += theta[1];
        }
        mp
    }

    /// Regressor from the kinematic state, `q̈`, and the pose acceleration `Ẍ`.
    ///
    /// This is the form to use on a desired trajectory, where `Ẍ_d` is known exactly:
    /// `Y(q_d, q̇_d, q̈_d)` with `Ẍ_d = J q̈_d + J̇ q̇_d`.
    #[inline]
    pub fn regressor_task(&self, kin: &KinState<N>, xdd: &Vector<N>, qdd: &Vector<N>) -> Regressor<N> {
        let mut a = *xdd;
        a[2] += GRAVITY;
        let col_mp = kin.j.tr_mul(&self.plate_shape_mul(&a));
        let mut y = Regressor::<N>::zeros();
        for i in 0..N {
            y[(i, 0)] = col_mp[i];
            y[(i, 1)] = if N == 4 { kin.j[(3, i)] * xdd[3] } else { 0.0 };
            y[(i, 2)] = qdd[i];
            y[(i, 3)] = -GRAVITY * kin.cos_q[i];
        }
        y
    }

    /// Regressor `Y(q, q̇, q̈)` given `J̇ q̇` (from [`Robot::jdot_qd`]).
    #[inline]
    pub fn regressor_with(&self, kin: &KinState<N>, jdot_qd: &Vector<N>, qdd: &Vector<N>) -> Regressor<N> {
        let xdd = kin.j * qdd + jdot_qd;
        self.regressor_task(kin, &xdd, qdd)
    }

    /// Regressor `Y(q, q̇, q̈)` (paper eq 13).
    #[inline]
    pub fn regressor(&self, kin: &KinState<N>, qd: &Vector<N>, qdd: &Vector<N>) -> Regressor<N> {
        let jdqd = self.jdot_qd(kin, qd);
        self.regressor_with(kin, &jdqd, qdd)
    }

    /// `Y(q, q̇, q̈) Θ = M q̈ + C q̇ + G` evaluated directly (cheaper than forming `Y`).
    #[inline]
    pub fn inverse_dynamics_with(
        &self,
        kin: &KinState<N>,
        jdot_qd: &Vector<N>,
        qdd: &Vector<N>,
        theta: &Theta,
    ) -> Vector<N> {
        let mut a = kin.j * qdd + jdot_qd;
        let alpha_dd = if N == 4 { a[3] } else { 0.0 };
        a[2] += GRAVITY;
        let mut f = self.plate_shape_mul(&a) * theta[0];
        if N == 4 {
            f[3] += theta[1] * alpha_dd;
        }
        let mut tau = kin.j.tr_mul(&f);
        for i in 0..N {
            tau[i] += theta[2] * qdd[i] - theta[3] * GRAVITY * kin.cos_q[i];
        }
        tau
    }

    /// Mass matrix `M = I_a 1 + Jᵀ M_p J`.
    #[inline]
    pub fn mass_matrix(&self, kin: &KinState<N>, theta: &Theta) -> Matrix<N> {
        let mp = self.plate_mass_matrix(theta);
        let mut m = kin.j.tr_mul(&(mp * kin.j));
        for i in 0..N {
            m[(i, i)] += theta[2];
        }
        m
    }

    /// Gravity vector `G = Jᵀ M_p g⃗ − m_a r_Ga g cos q`.
    #[inline]
    pub fn gravity(&self, kin: &KinState<N>, theta: &Theta) -> Vector<N> {
        let mut gv = Vector::<N>::zeros();
        gv[2] = GRAVITY;
        let mut g = kin.j.tr_mul(&(self.plate_shape_mul(&gv) * theta[0]));
        for i in 0..N {
            g[i] -= theta[3] * GRAVITY * kin.cos_q[i];
        }
        g
    }

    /// Coriolis vector `C q̇ = Jᵀ M_p J̇ q̇` given `J̇ q̇`.
    #[inline]
    pub fn coriolis_qd(&self, kin: &KinState<N>, jdot_qd: &Vector<N>, theta: &Theta) -> Vector<N> {
        let mut f = self.plate_shape_mul(jdot_qd) * theta[0];
        if N == 4 {
            f[3] += theta[1] * jdot_qd[3];
        }
        kin.j.tr_mul(&f)
    }

    /// Coriolis matrix `C(q, q̇) = Jᵀ M_p J̇`; with it `Ṁ − 2C` is skew-symmetric.
    pub fn coriolis_matrix(&self, kin: &KinState<N>, qd: &Vector<N>, theta: &Theta) -> Matrix<N> {
        let jdot = self.jdot(kin, qd);
        kin.j.tr_mul(&(self.plate_mass_matrix(theta) * jdot))
    }

    /// All nominal terms at once: `M`, `C q̇`, `G`, `Y` (the set `pkm model dynamics` prints).
    #[inline]
    pub fn nominal_terms(&self, kin: &KinState<N>, qd: &Vector<N>, qdd: &Vector<N>, theta: &Theta) -> NominalTerms<N> {
        let jdot_qd = self.jdot_qd(kin, qd);
        NominalTerms {
            m: self.mass_matrix(kin, theta),
            c_qd: self.coriolis_qd(kin, &jdot_qd, theta),
            g: self.gravity(kin, theta),
            y: self.regressor_with(kin, &jdot_qd, qdd),
            jdot_qd,
        }
    }
}
