//! Velocities and accelerations (docs/model.md §2.3-2.4, eq 3-4).
//!
//! * Velocities: `J_x Ẋ + J_q q̇ = 0`, so `Ẋ = J q̇` and `q̇ = −J_q⁻¹ J_x Ẋ`.
//! * Accelerations: `Ẍ = J q̈ + J̇ q̇`, `J̇ q̇ = −J_x⁻¹ (J̇_x Ẋ + J̇_q q̇)`, and
//!   `q̈ = −J_q⁻¹ (J_x Ẍ + J̇_x Ẋ + J̇_q q̇)`; the full `J̇ = −J_x⁻¹ (J̇_x J + J̇_q)`.
//!
//! The per-leg terms (`ḋ_i`, `(J̇_x Ẋ)_i = ḋ_i·Ċ_i`, `J̇_q,ii`) are the leg's rate primitive
//! of `leg.rs`; since `J = −J_x⁻¹ J_q`, `−J_x⁻¹ v = J J_q⁻¹ v` turns every solve with `J_x`
//! into a product with `J` and a diagonal scaling.

use crate::kinematics::KinState;
use crate::leg;
use crate::robot::Robot;
use crate::{Matrix, Vector};

impl<const N: usize> Robot<N> {
    /// Forward velocity model `Ẋ = J q̇`.
    #[inline]
    pub fn pose_velocity(&self, kin: &KinState<N>, qd: &Vector<N>) -> Vector<N> {
        kin.j * qd
    }

    /// Inverse velocity model `q̇ = −J_q⁻¹ J_x Ẋ`.
    #[inline]
    pub fn joint_velocity(&self, kin: &KinState<N>, xd: &Vector<N>) -> Vector<N> {
        let t = kin.jx * xd;
        let mut qd = Vector::<N>::zeros();
        for i in 0..N {
            qd[i] = -t[i] / kin.jq[i];
        }
        qd
    }

    /// The rate terms of leg `i` at `kin`: `ḋ_i`, `J̇_q,ii` and `Ċ_i` for the pose rate `xd`.
    #[inline(always)]
    fn leg_rates_at(&self, kin: &KinState<N>, i: usize, xd: &Vector<N>, qd: f64) -> ([f64; 3], f64, [f64; 3]) {
        let arm = self.leg_arm(i, kin.cos_q[i], kin.sin_q[i]);
        let cdot = self.leg_plate_rate(i, xd);
        let d = [kin.d[i].x, kin.d[i].y, kin.d[i].z];
        let (dd, jqd) = leg::rates(&d, &arm.rate, &arm.curvature(), &cdot, qd);
        (dd, jqd, cdot)
    }

    /// The two velocity-product vectors `J̇_x Ẋ` and `J̇_q q̇` (per leg).
    #[inline(always)]
    fn velocity_products(&self, kin: &KinState<N>, xd: &Vector<N>, qd: &Vector<N>) -> (Vector<N>, Vector<N>) {
        let mut jxd_xd = Vector::<N>::zeros();
        let mut jqd_qd = Vector::<N>::zeros();
        for i in 0..N {
            let (dd, jqd, cdot) = self.leg_rates_at(kin, i, xd, qd[i]);
            jxd_xd[i] = leg::dot(&dd, &cdot);
            jqd_qd[i] = jqd * qd[i];
        }
        (jxd_xd, jqd_qd)
    }

    /// `J̇ q̇ = −J_x⁻¹ (J̇_x Ẋ + J̇_q q̇)`, with `Ẋ = J q̇`.
    #[inline]
    pub fn jdot_qd(&self, kin: &KinState<N>, qd: &Vector<N>) -> Vector<N> {
        let xd = kin.j * qd;
        self.jdot_qd_with(kin, &xd, qd)
    }

    /// `J̇ q̇` when `Ẋ` is already known.
    #[inline]
    pub fn jdot_qd_with(&self, kin: &KinState<N>, xd: &Vector<N>, qd: &Vector<N>) -> Vector<N> {
        let (a, b) = self.velocity_products(kin, xd, qd);
        // −J_x⁻¹ v = J J_q⁻¹ v (J = −J_x⁻¹ J_q): a product instead of two triangular solves
        kin.j * (a + b).component_div(&kin.jq)
    }

    /// The full matrix `J̇ = −J_x⁻¹ (J̇_x J + J̇_q)` (for the Coriolis matrix).
    pub fn jdot(&self, kin: &KinState<N>, qd: &Vector<N>) -> Matrix<N> {
        let xd = kin.j * qd;
        let mut jxd = Matrix::<N>::zeros();
        let mut jqd = Matrix::<N>::zeros();
        for i in 0..N {
            let (dd, jqd_i, _) = self.leg_rates_at(kin, i, &xd, qd[i]);
            let row = leg::jx_row::<N>(&dd, self.leg(i).sk);
            for c in 0..N {
                jxd[(i, c)] = row[c];
            }
            jqd[(i, i)] = jqd_i;
        }
        -kin.lu.solve_matrix(&(jxd * kin.j + jqd))
    }

    /// `J̇(q, q̇) v` for any joint-space vector `v`, without forming `J̇`
    /// (`= −J_x⁻¹ (J̇_x J v + J̇_q v)`); with `v = q̇` it is [`Robot::jdot_qd`]. Used by the
    /// Coriolis term `C(q, q̇) v` of augmented PD and Slotine-Li.
    #[inline]
    pub fn jdot_mul(&self, kin: &KinState<N>, qd: &Vector<N>, v: &Vector<N>) -> Vector<N> {
        let xd = kin.j * qd;
        let xv = kin.j * v;
        let mut rhs = Vector::<N>::zeros();
        for i in 0..N {
            let (dd, jqd, _) = self.leg_rates_at(kin, i, &xd, qd[i]);
            let cv = self.leg_plate_rate(i, &xv);
            rhs[i] = leg::dot(&dd, &cv) + jqd * v[i];
        }
        kin.j * rhs.component_div(&kin.jq)
    }

    /// Forward acceleration model `Ẍ = J q̈ + J̇ q̇`.
    #[inline]
    pub fn pose_acceleration(&self, kin: &KinState<N>, qd: &Vector<N>, qdd: &Vector<N>) -> Vector<N> {
        kin.j * qdd + self.jdot_qd(kin, qd)
    }

    /// Inverse acceleration model `q̈ = −J_q⁻¹ (J_x Ẍ + J̇_x Ẋ + J̇_q q̇)`.
    #[inline]
    pub fn joint_acceleration(&self, kin: &KinState<N>, xd: &Vector<N>, xdd: &Vector<N>, qd: &Vector<N>) -> Vector<N> {
        let (a, b) = self.velocity_products(kin, xd, qd);
        let t = kin.jx * xdd + a + b;
        let mut qdd = Vector::<N>::zeros();
        for i in 0..N {
            qdd[i] = -t[i] / kin.jq[i];
        }
        qdd
    }
}
