//! The task-space route: `Ẍ` from `(X, Ẋ)` without `J` or any factorization of `J_x`, one
//! array lane per leg — the form the simulator integrates.
//!
//! Same physics as the joint-space route ([`Plant::pose_dynamics`]), rewritten with
//! `B = J⁻¹ = −J_q⁻¹ J_x` (a row scaling of `J_x`): `q̈ = B (Ẍ − J̇ q̇)` turns
//! `M_t q̈ + h_t = Γ_net` into `Λ Ẍ = Bᵀ (…)`, and since `J B = 1`,
//!
//! ```text
//! Λ = Bᵀ M_t B = M_X + Σ_i [A b_i b_iᵀ + c (b_i u_iᵀ + u_i b_iᵀ)]
//! Λ Ẍ = Σ_i [b_i (Γ_net,i + g_a cos q_i + A β_i) + c (u_i β_i − E_iᵀ ∂²B_i q̇_i²)] − g_X
//! ```
//!
//! with `b_i = Bᵀ e_i = −E_iᵀ d_i / J_q,ii` (row `i` of `B`), `u_i = E_iᵀ ∂B_i/∂q_i`,
//! `A = I_act + I_ra + m_fa l²/3`, `c = m_fa/6`, `β = B J̇ q̇ = J_q⁻¹ (J̇_x Ẋ + J̇_q q̇)` (the
//! legs' rate primitive), `q̇_i = b_i·Ẋ = −d_i·Ċ_i / J_q,ii`, `g_a` the arm gravity coefficient
//! and `g_X` the task-space gravity.
//!
//! **Structure.** Every per-leg pose-space vector here is `E_iᵀ v` for a 3-vector `v`, with
//! `E_i = [1₃ | σ_i k e_z]`: its α entry is `σ_i k v_z`. So each leg adds
//! `E_iᵀ S_i E_i` to `Λ`, with the 3×3 `S_i = g_i β_iᵀ + β_i g_iᵀ`, `β_i = −d_i / J_q,ii`,
//! `g_i = (A/2) β_i + c ∂B_i/∂q_i`: six lane sums for the `(x, y, z)` block, and the α row is
//! `σ_i k` times the z row of the same terms. Then one solve of `Λ Ẍ = rhs`: by 2×2 blocks for
//! four legs ([`crate::linalg::solve_spd4_blocks`]), `L D Lᵀ` for three ([`Ldlt`]).

use crate::lanes::F64x4;

use crate::kinematics::inverse::lanes;
use crate::kinematics::PoseGeometry;
use crate::leg::{self, pack};
use crate::linalg::{solve_spd4_blocks, Ldlt};
use crate::robot::Robot;
use crate::{Matrix, Vector};

use super::{Plant, PlantError};

impl<const N: usize> Plant<N> {
    /// `Ẍ` and `q̇` from `(X, Ẋ)` in task space: [`Robot::pose_geometry`] at `x`, then
    /// [`Plant::pose_acceleration_at`].
    #[inline]
    pub fn pose_acceleration_lanes(
        &self,
        x: &Vector<N>,
        xd: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<(Vector<N>, Vector<N>), PlantError> {
        let geo = self.robot.pose_geometry(x)?;
        self.pose_acceleration_at(&geo, xd, torque, disturbance)
    }

    /// `Ẍ` and `q̇` from the legs' geometry at a pose (see [`PoseGeometry`]) and the pose rate
    /// `Ẋ` (the module's task-space equations), all legs at once. Returns `(Ẍ, q̇)`.
    #[inline(always)]
    pub fn pose_acceleration_at(
        &self,
        geo: &PoseGeometry<N>,
        xd: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<(Vector<N>, Vector<N>), PlantError> {
        let g = &self.robot.lanes.packed;
        let sp = F64x4::splat;
        let (d, db, arm, ijq) = (&geo.d, &geo.db, &geo.arm, geo.inv_jq);
        // β_i = −d_i / J_q,ii (row i of B = J⁻¹ is E_iᵀ β_i)
        let b = [-d[0] * ijq, -d[1] * ijq, -d[2] * ijq];
        // q̇_i = b_i·Ẋ = −d_i·Ċ_i / J_q,ii, and the leg's rate term (J̇_x Ẋ + J̇_q q̇)_i / J_q,ii
        let cdot = g.plate_rate(sp(xd[0]), sp(xd[1]), sp(xd[2]), sp(Robot::<N>::alpha(xd)));
        let qd = -leg::dot(d, &cdot) * ijq;
        let ddb = [-arm[0], -arm[1], -arm[2]];
        let (dd, jqd) = leg::rates(d, db, &ddb, &cdot, qd);
        let rate = (leg::dot(&dd, &cdot) + jqd * qd) * ijq;
        let a_arm = sp(self.arm_inertia);
        let w = pack(torque.as_slice()) - self.friction_lanes(qd)
            + pack(disturbance.as_slice())
            + sp(self.arm_gravity) * geo.cos_q
            + a_arm * rate;
        // right-hand side: per leg ρ_i = β_i w_i + c (∂B_i rate_i + (B_i − A_i) q̇_i²)
        // (∂²B_i = −(B_i − A_i)); its α entry is σ_i k ρ_i,z
        let c6 = sp(self.forearm_mass / 6.0);
        let q2 = qd * qd;
        let rho: [F64x4; 3] = std::array::from_fn(|k| b[k] * w + c6 * (db[k] * rate + arm[k] * q2));
        // Λ: S_i = g_i β_iᵀ + β_i g_iᵀ, g_i = (A/2) β_i + c ∂B_i
        let half_a = sp(0.5 * self.arm_inertia);
        let gv: [F64x4; 3] = std::array::from_fn(|k| half_a * b[k] + c6 * db[k]);
        let two = sp(2.0);
        let s_xx = two * gv[0] * b[0];
        let s_yx = gv[1] * b[0] + b[1] * gv[0];
        let s_yy = two * gv[1] * b[1];
        let s_zx = gv[2] * b[0] + b[2] * gv[0];
        let s_zy = gv[2] * b[1] + b[2] * gv[1];
        let s_zz = two * gv[2] * b[2];
        let sum = |v: F64x4| -> f64 {
            let a = v.to_array();
            let mut s = a[0];
            for x in &a[1..N] {
                s += x;
            }
            s
        };
        let mut rhs = -self.gx;
        rhs[0] += sum(rho[0]);
        rhs[1] += sum(rho[1]);
        rhs[2] += sum(rho[2]);
        let mut lam: Matrix<N> = self.mx;
        lam[(0, 0)] += sum(s_xx);
        lam[(1, 0)] += sum(s_yx);
        lam[(1, 1)] += sum(s_yy);
        lam[(2, 0)] += sum(s_zx);
        lam[(2, 1)] += sum(s_zy);
        lam[(2, 2)] += sum(s_zz);
        if N == 4 {
            let sk = g.sk;
            rhs[3] += sum(sk * rho[2]);
            lam[(3, 0)] += sum(sk * s_zx);
            lam[(3, 1)] += sum(sk * s_zy);
            lam[(3, 2)] += sum(sk * s_zz);
            lam[(3, 3)] += sum(sk * sk * s_zz);
        }
        let xdd = if N == 4 {
            solve_spd4_blocks(&lam, &rhs)
        } else {
            Ldlt::new(&lam).map(|f| f.solve(&rhs))
        }
        .ok_or(PlantError::MassMatrix)?;
        if !xdd.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite { what: "acceleration" });
        }
        Ok((xdd, lanes(qd)))
    }

    /// Friction `f_v q̇ + f_c tanh(q̇ / v_s)` of every leg (both routes: the joint-space one
    /// packs its `q̇` in lanes): [`F64x4::tanh`], or ±1 without it when every joint is fast
    /// enough for `tanh` to round to ±1 (`|q̇ / v_s| ≥ 19.1`; the same bits either way).
    #[inline(always)]
    pub(super) fn friction_lanes(&self, qd: F64x4) -> F64x4 {
        let f = &self.friction;
        if f.viscous == 0.0 && f.coulomb == 0.0 {
            return F64x4::ZERO;
        }
        let t = qd * F64x4::splat(1.0 / f.smoothing_velocity);
        // every lane saturated (|t| ≥ 19.1, never a NaN): ±1 without a branch per lane
        let th = if t.0.iter().all(|v| v.abs() >= 19.1) {
            t.map(|v| if v >= 0.0 { 1.0 } else { -1.0 })
        } else {
            t.tanh()
        };
        F64x4::splat(f.viscous) * qd + F64x4::splat(f.coulomb) * th
    }
}
