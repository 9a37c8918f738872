//! The inverse geometric model: closed form, per leg, elbow-out branch (spec §2).
//!
//! `D_i = C_i − A_i`, `a_i = D_i·e_i`, `b_i = −D_i·e_z`, `K_i = (l² + ‖D_i‖² − L²)/(2l)`,
//! `q_i = atan2(b_i, a_i) − acos(K_i / √(a_i² + b_i²))`, evaluated through the leg primitive
//! `(r² cos q_i, r² sin q_i) = (a K + b w, b K − a w)`, `w = √(r² − K²)` (see `leg.rs`), so that
//! [`Robot::ik`] needs one `atan2` per leg and [`Robot::kinematics_at_pose`] and
//! [`Robot::pose_geometry`] none. A leg that cannot reach the pose is an error naming the leg,
//! whether the pose is too far or too close, and by how much.

use crate::error::{pad, KinematicsError, SingularityKind};
use crate::kinematics::KinState;
use crate::leg;
use crate::robot::Robot;
use crate::Vector;

/// The legs' geometry at one pose, one array lane per leg: what the task-space plant needs
/// from the inverse model, without `J` or any factorization (see [`Robot::pose_geometry`]).
///
/// The simulator computes it once at the end of each control period, takes the joint angles
/// from it ([`PoseGeometry::joint_angles`]) and hands the same value to the first RK4 stage of
/// the next period, which is evaluated at that very pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGeometry<const N: usize> {
    /// The pose `X`.
    pub x: Vector<N>,
    /// `r_i² cos q_i` and `r_i² sin q_i` (the unscaled elbow-out branch).
    pub(crate) cs_r2: [[f64; N]; 2],
    /// `cos q_i`.
    pub(crate) cos_q: [f64; N],
    /// `sin q_i`.
    pub(crate) sin_q: [f64; N],
    /// `d_i = C_i − B_i`, by coordinate.
    pub(crate) d: [[f64; N]; 3],
    /// `∂B_i/∂q_i`, by coordinate.
    pub(crate) db: [[f64; N]; 3],
    /// `B_i − A_i` (`= −∂²B_i/∂q_i²`), by coordinate.
    pub(crate) arm: [[f64; N]; 3],
    /// `1 / J_q,ii`.
    pub(crate) inv_jq: [f64; N],
}

impl<const N: usize> PoseGeometry<N> {
    /// The joint angles `q_i ∈ (−π, π]`, one `atan2` per leg, the same values as
    /// [`Robot::ik`] at this pose.
    #[inline]
    pub fn joint_angles(&self) -> Vector<N> {
        let mut q = Vector::<N>::zeros();
        for i in 0..N {
            q[i] = self.cs_r2[1][i].atan2(self.cs_r2[0][i]);
        }
        q
    }

    /// `cos q_i`.
    pub fn cos_q(&self) -> Vector<N> {
        Vector::<N>::from(self.cos_q)
    }

    /// `sin q_i`.
    pub fn sin_q(&self) -> Vector<N> {
        Vector::<N>::from(self.sin_q)
    }

    /// The diagonal of `J_q`.
    pub fn jq(&self) -> Vector<N> {
        Vector::<N>::from(self.inv_jq).map(|v| 1.0 / v)
    }
}

#[inline(always)]
fn check_finite<const N: usize>(x: &Vector<N>) -> Result<(), KinematicsError> {
    if x.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(KinematicsError::NonFinite { what: "pose X" })
    }
}

impl<const N: usize> Robot<N> {
    /// The loop-closure coefficients of every leg at pose `x`, or the first leg that cannot
    /// reach it.
    #[inline(always)]
    fn closures(&self, x: &Vector<N>) -> Result<[leg::Closure; N], KinematicsError> {
        let mut cl = [leg::Closure {
            a: 0.0,
            b: 0.0,
            k: 0.0,
            r2: 0.0,
        }; N];
        for i in 0..N {
            cl[i] = self.lanes.closure(i, &self.leg_offset(i, x));
        }
        for i in 0..N {
            if !cl[i].reachable() {
                return Err(self.unreachable(i, x));
            }
        }
        Ok(cl)
    }

    /// Inverse geometric model (closed form, elbow-out branch), `q_i ∈ (−π, π]`.
    #[inline]
    pub fn ik(&self, x: &Vector<N>) -> Result<Vector<N>, KinematicsError> {
        check_finite(x)?;
        let cl = self.closures(x)?;
        let mut q = Vector::<N>::zeros();
        for i in 0..N {
            let (c, s) = cl[i].elbow_out();
            q[i] = s.atan2(c);
        }
        Ok(q)
    }

    /// Kinematic state at pose `X` from the closed-form inverse model, without trigonometric
    /// calls for the sines and cosines: with `cos θ = a/r`, `sin θ = b/r`, `cos φ = K/r`,
    /// `sin φ = √(1 − (K/r)²)`, `q = θ − φ` gives `cos q` and `sin q` algebraically. `q` itself
    /// (one `atan2` per leg) is filled only if `with_q`; otherwise it is left as NaN.
    #[inline]
    pub fn kinematics_at_pose(&self, x: &Vector<N>, with_q: bool) -> Result<KinState<N>, KinematicsError> {
        check_finite(x)?;
        let cl = self.closures(x)?;
        let mut cos_q = Vector::<N>::zeros();
        let mut sin_q = Vector::<N>::zeros();
        let mut q = Vector::<N>::repeat(f64::NAN);
        for i in 0..N {
            let (c, s) = cl[i].cos_sin();
            cos_q[i] = c;
            sin_q[i] = s;
            if with_q {
                q[i] = s.atan2(c);
            }
        }
        Ok(self.kinematics_cs(&q, x, &cos_q, &sin_q))
    }

    /// The legs' geometry at pose `x` in lane form (see [`PoseGeometry`]): the inverse model of
    /// every leg, `d_i`, `∂B_i/∂q_i`, `B_i − A_i` and `1/J_q,ii`. Fails when a leg cannot reach
    /// the pose or is at a serial singularity.
    #[inline]
    pub fn pose_geometry(&self, x: &Vector<N>) -> Result<PoseGeometry<N>, KinematicsError> {
        check_finite(x)?;
        let g = &self.lanes;
        let cl = self.closures(x)?;
        let z = [0.0f64; N];
        let mut geo = PoseGeometry {
            x: *x,
            cs_r2: [z; 2],
            cos_q: z,
            sin_q: z,
            d: [z; 3],
            db: [z; 3],
            arm: [z; 3],
            inv_jq: z,
        };
        let mut jq = z;
        for i in 0..N {
            let (cr, sr) = cl[i].elbow_out();
            let inv = 1.0 / cl[i].r2;
            let (c, s) = (cr * inv, sr * inv);
            let arm = g.arm(i, c, s);
            let d = leg::forearm(&self.leg_plate_point(i, x), &arm);
            jq[i] = leg::jq(&d, &arm);
            geo.cs_r2[0][i] = cr;
            geo.cs_r2[1][i] = sr;
            geo.cos_q[i] = c;
            geo.sin_q[i] = s;
            for k in 0..3 {
                geo.d[k][i] = d[k];
                geo.db[k][i] = arm.rate[k];
                geo.arm[k][i] = arm.offset[k];
            }
            geo.inv_jq[i] = 1.0 / jq[i];
        }
        for i in 0..N {
            if !(jq[i] != 0.0 && jq[i].is_finite()) {
                return Err(KinematicsError::Singular {
                    x: pad(x),
                    dof: N,
                    kind: SingularityKind::Serial,
                });
            }
        }
        Ok(geo)
    }

    /// Inverse models in one call: `(q, q̇, q̈)` and the kinematic state from `(X, Ẋ, Ẍ)`.
    #[inline]
    pub fn inverse_models(
        &self,
        x: &Vector<N>,
        xd: &Vector<N>,
        xdd: &Vector<N>,
    ) -> Result<(KinState<N>, Vector<N>, Vector<N>), KinematicsError> {
        let q = self.ik(x)?;
        let kin = self.kinematics(&q, x);
        if kin.jq.iter().any(|v| *v == 0.0) {
            return Err(KinematicsError::Singular {
                x: pad(x),
                dof: N,
                kind: SingularityKind::Serial,
            });
        }
        let qd = self.joint_velocity(&kin, xd);
        let qdd = self.joint_acceleration(&kin, xd, xdd, &qd);
        Ok((kin, qd, qdd))
    }
}
