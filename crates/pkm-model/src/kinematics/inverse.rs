//! The inverse geometric model: closed form, per leg, elbow-out branch (docs/model.md §2.1).
//!
//! `D_i = C_i − A_i`, `a_i = D_i·e_i`, `b_i = −D_i·e_z`, `K_i = (l² + ‖D_i‖² − L²)/(2l)`,
//! `q_i = atan2(b_i, a_i) − acos(K_i / √(a_i² + b_i²))`, evaluated through the leg primitive
//! `(r² cos q_i, r² sin q_i) = (a K + b w, b K − a w)`, `w = √(r² − K²)` (see `leg.rs`), so that
//! [`Robot::ik`] needs one `atan2` per leg and [`Robot::kinematics_at_pose`] and
//! [`Robot::pose_geometry`] none. A leg that cannot reach the pose is an error naming the leg,
//! whether the pose is too far or too close, and by how much.

use crate::error::{pad, KinematicsError, SingularityKind};
use crate::kinematics::KinState;
use crate::lanes::F64x4;
use crate::leg;
use crate::robot::Robot;
use crate::Vector;

/// The legs' geometry at one pose, one SIMD lane per leg (`F64x4`; the unused lane of
/// a 3-leg robot repeats leg 1): what the task-space plant needs from the inverse model,
/// without `J` or any factorization (see [`Robot::pose_geometry`]).
///
/// The simulator computes it once at the end of each control period, takes the joint angles
/// from it ([`PoseGeometry::joint_angles`]) and hands the same value to the first RK4 stage of
/// the next period, which is evaluated at that very pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGeometry<const N: usize> {
    /// The pose `X`.
    pub x: Vector<N>,
    /// `r_i² cos q_i` and `r_i² sin q_i` (the unscaled elbow-out branch).
    pub(crate) cs_r2: [F64x4; 2],
    /// `cos q_i`.
    pub(crate) cos_q: F64x4,
    /// `d_i = C_i − B_i`, by coordinate.
    pub(crate) d: [F64x4; 3],
    /// `∂B_i/∂q_i`, by coordinate.
    pub(crate) db: [F64x4; 3],
    /// `B_i − A_i` (`= −∂²B_i/∂q_i²`), by coordinate.
    pub(crate) arm: [F64x4; 3],
    /// `1 / J_q,ii`.
    pub(crate) inv_jq: F64x4,
}

impl<const N: usize> PoseGeometry<N> {
    /// The joint angles `q_i ∈ (−π, π]`, all legs in one vectorized `atan2` (`F64x4::atan2`,
    /// within 1-2 ulp of the scalar one): the values of [`Robot::ik`] at this pose to the last
    /// bit or two (`ik` keeps libm's `atan2`, so that the reference trajectories do not change).
    #[inline(always)]
    pub fn joint_angles(&self) -> Vector<N> {
        lanes(self.cs_r2[1].atan2(self.cs_r2[0]))
    }

    /// `cos q_i`.
    pub fn cos_q(&self) -> Vector<N> {
        lanes(self.cos_q)
    }

    /// The diagonal of `J_q`.
    pub fn jq(&self) -> Vector<N> {
        lanes::<N>(self.inv_jq).map(|v| 1.0 / v)
    }
}

/// The first `N` lanes.
#[inline(always)]
pub(crate) fn lanes<const N: usize>(v: F64x4) -> Vector<N> {
    let a = v.to_array();
    Vector::<N>::from_fn(|i, _| a[i])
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
    fn closures(&self, x: &Vector<N>) -> Result<[leg::Closure<f64>; N], KinematicsError> {
        let mut cl = [leg::Closure {
            a: 0.0,
            b: 0.0,
            k: 0.0,
            r2: 0.0,
        }; N];
        for i in 0..N {
            cl[i] = self.leg_closure(i, x);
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
            let (c, s) = cl[i].cos_sin(cl[i].elbow_out());
            cos_q[i] = c;
            sin_q[i] = s;
            if with_q {
                q[i] = s.atan2(c);
            }
        }
        Ok(self.kinematics_cs(&q, x, &cos_q, &sin_q))
    }

    /// The legs' geometry at pose `x` in lane form (see [`PoseGeometry`]): the inverse model of
    /// every leg, `d_i`, `∂B_i/∂q_i`, `B_i − A_i` and `1/J_q,ii`, all legs at once. Fails when a
    /// leg cannot reach the pose or is at a serial singularity.
    #[inline]
    pub fn pose_geometry(&self, x: &Vector<N>) -> Result<PoseGeometry<N>, KinematicsError> {
        let z = F64x4::ZERO;
        let mut geo = PoseGeometry {
            x: *x,
            cs_r2: [z; 2],
            cos_q: z,
            d: [z; 3],
            db: [z; 3],
            arm: [z; 3],
            inv_jq: z,
        };
        self.pose_geometry_into(x, &mut geo)?;
        Ok(geo)
    }

    /// [`Robot::pose_geometry`] written into `geo` (no copy of the result). On an error `geo`
    /// holds no meaningful values.
    #[inline(always)]
    pub fn pose_geometry_into(&self, x: &Vector<N>, geo: &mut PoseGeometry<N>) -> Result<(), KinematicsError> {
        check_finite(x)?;
        let g = &self.lanes.packed;
        let (sp, z) = (F64x4::splat, F64x4::ZERO);
        let c = g.plate_point(sp(x[0]), sp(x[1]), sp(x[2]), sp(Self::alpha(x)));
        let cl = g.closure(&self.lanes, &g.offset(&c));
        if !leg::all_reach(cl.k, cl.r2) {
            let (k, r2) = (cl.k.to_array(), cl.r2.to_array());
            let i = (0..N).find(|&i| !leg::reaches(k[i], r2[i])).unwrap_or(0);
            return Err(self.unreachable(i, x));
        }
        let cs_r2 = cl.elbow_out();
        let (cos_q, sin_q) = cl.cos_sin(cs_r2);
        let arm = g.arm(self.l, cos_q, sin_q);
        let d = leg::forearm(&c, &arm);
        let jq = leg::jq(&d, &arm);
        // J_q,ii ≠ 0 and finite in every lane (the unused lanes repeat leg 1)
        if !(jq.ne(z) & jq.abs().lt(F64x4::splat(f64::INFINITY))).all() {
            return Err(KinematicsError::Singular {
                x: pad(x),
                dof: N,
                kind: SingularityKind::Serial,
            });
        }
        *geo = PoseGeometry {
            x: *x,
            cs_r2: [cs_r2.0, cs_r2.1],
            cos_q,
            d,
            db: arm.rate,
            arm: arm.offset,
            inv_jq: F64x4::ONE / jq,
        };
        Ok(())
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
