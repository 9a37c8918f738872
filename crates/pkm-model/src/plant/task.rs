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
//! `σ_i k` times the z row of the same terms. Then one 4×4 Cholesky solve.

use crate::kinematics::PoseGeometry;
use crate::robot::Robot;
use crate::{Matrix, Vector};

use super::{tanh_fast, Plant, PlantError};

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
    /// `Ẋ` (the module's task-space equations). Returns `(Ẍ, q̇)`.
    #[inline]
    pub fn pose_acceleration_at(
        &self,
        geo: &PoseGeometry<N>,
        xd: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<(Vector<N>, Vector<N>), PlantError> {
        let r = &self.robot;
        let g = &r.lanes;
        let ad = Robot::<N>::alpha(xd);
        let z = [0.0f64; N];
        let f = &self.friction;
        let fric = f.viscous != 0.0 || f.coulomb != 0.0;
        let inv_vs = 1.0 / f.smoothing_velocity;
        let a_arm = self.arm_inertia;
        let c6 = self.forearm_mass / 6.0;
        let [dx, dy, dz] = &geo.d;
        let [ux, uy, uz] = &geo.db;
        let [ex, ey, ez] = &geo.arm;
        // per leg: β_i = −d_i / J_q,ii, q̇_i, the rate term β_i (here `rate`), the net torque
        let (mut bx, mut by, mut bz) = (z, z, z);
        let (mut qd, mut rate, mut w) = (z, z, z);
        for i in 0..N {
            let ijq = geo.inv_jq[i];
            bx[i] = -dx[i] * ijq;
            by[i] = -dy[i] * ijq;
            bz[i] = -dz[i] * ijq;
            let cdot = g.plate_rate(i, xd[0], xd[1], xd[2], ad);
            let d = [dx[i], dy[i], dz[i]];
            let qdi = -crate::leg::dot(&d, &cdot) * ijq;
            let db = [ux[i], uy[i], uz[i]];
            let ddb = [-ex[i], -ey[i], -ez[i]];
            let (dd, jqd) = crate::leg::rates(&d, &db, &ddb, &cdot, qdi);
            let beta = (crate::leg::dot(&dd, &cdot) + jqd * qdi) * ijq;
            let fr = if fric {
                f.viscous * qdi + f.coulomb * tanh_fast(qdi * inv_vs)
            } else {
                0.0
            };
            qd[i] = qdi;
            rate[i] = beta;
            w[i] = torque[i] - fr + disturbance[i] + self.arm_gravity * geo.cos_q[i] + a_arm * beta;
        }
        // right-hand side, per leg as 3-vectors ρ_i = β_i w_i + c (∂B_i rate_i + (B_i − A_i) q̇_i²)
        // (∂²B_i = −(B_i − A_i)), its α entry σ_i k ρ_i,z
        let mut rhs = -self.gx;
        let (mut sx, mut sy, mut sz, mut sa) = (0.0, 0.0, 0.0, 0.0);
        // Λ: S_i = g_i β_iᵀ + β_i g_iᵀ, g_i = (A/2) β_i + c ∂B_i
        let (mut lxx, mut lyx, mut lyy, mut lzx, mut lzy, mut lzz) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut lax, mut lay, mut laz, mut laa) = (0.0, 0.0, 0.0, 0.0);
        let half_a = 0.5 * a_arm;
        for i in 0..N {
            let q2 = qd[i] * qd[i];
            let px = bx[i] * w[i] + c6 * (ux[i] * rate[i] + ex[i] * q2);
            let py = by[i] * w[i] + c6 * (uy[i] * rate[i] + ey[i] * q2);
            let pz = bz[i] * w[i] + c6 * (uz[i] * rate[i] + ez[i] * q2);
            sx += px;
            sy += py;
            sz += pz;
            sa += g.sk[i] * pz;
            let gx = half_a * bx[i] + c6 * ux[i];
            let gy = half_a * by[i] + c6 * uy[i];
            let gz = half_a * bz[i] + c6 * uz[i];
            let s_xx = 2.0 * gx * bx[i];
            let s_yx = gy * bx[i] + by[i] * gx;
            let s_yy = 2.0 * gy * by[i];
            let s_zx = gz * bx[i] + bz[i] * gx;
            let s_zy = gz * by[i] + bz[i] * gy;
            let s_zz = 2.0 * gz * bz[i];
            lxx += s_xx;
            lyx += s_yx;
            lyy += s_yy;
            lzx += s_zx;
            lzy += s_zy;
            lzz += s_zz;
            let sk = g.sk[i];
            lax += sk * s_zx;
            lay += sk * s_zy;
            laz += sk * s_zz;
            laa += sk * sk * s_zz;
        }
        rhs[0] += sx;
        rhs[1] += sy;
        rhs[2] += sz;
        let mut lam: Matrix<N> = self.mx;
        lam[(0, 0)] += lxx;
        lam[(1, 0)] += lyx;
        lam[(1, 1)] += lyy;
        lam[(2, 0)] += lzx;
        lam[(2, 1)] += lzy;
        lam[(2, 2)] += lzz;
        if N == 4 {
            rhs[3] += sa;
            lam[(3, 0)] += lax;
            lam[(3, 1)] += lay;
            lam[(3, 2)] += laz;
            lam[(3, 3)] += laa;
        }
        let ch = nalgebra::Cholesky::new(lam).ok_or(PlantError::MassMatrix)?;
        let xdd = ch.solve(&rhs);
        if !xdd.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite { what: "acceleration" });
        }
        Ok((xdd, Vector::<N>::from(qd)))
    }
}
