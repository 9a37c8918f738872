//! The joint-space route: `M_t(q)`, `h_t(q, q̇)`, the forward and inverse dynamics in `q`,
//! the pose-space dynamics through `J`, the energies and the equivalent nominal parameters.
//!
//! This is the plant written the way its derivation reads (see the module doc of
//! [`plant`](super)); the task-space route of `task.rs` is checked against it.

use crate::kinematics::inverse::lanes;
use crate::kinematics::KinState;
use crate::leg::{self, pack};
use crate::robot::{Robot, GRAVITY};
use crate::Vector;

use super::{Plant, PlantError, PlantTerms};

impl<const N: usize> Plant<N> {
    /// `M_t(q)` and `h_t(q, q̇)`, given the kinematic state and `J̇ q̇`.
    #[inline]
    pub fn terms_with(&self, kin: &KinState<N>, qd: &Vector<N>, jdot_qd: &Vector<N>) -> PlantTerms<N> {
        let r = &self.robot;
        let mut m = kin.j.tr_mul(&(self.mx * kin.j));
        let mut h = kin.j.tr_mul(&(self.mx * jdot_qd + self.gx));
        let c6 = self.forearm_mass / 6.0;
        for i in 0..N {
            m[(i, i)] += self.arm_inertia;
            h[i] -= self.arm_gravity * kin.cos_q[i];
            if self.forearm_mass == 0.0 {
                continue;
            }
            let arm = r.leg_arm(i, kin.cos_q[i], kin.sin_q[i]);
            let sk = r.leg(i).sk;
            // w_i = Jᵀ E_iᵀ ∂B_i (E_iᵀ v is the J_x-row shape [v, σ_i k v_z])
            let w = kin.j.tr_mul(&Vector::<N>::from(leg::jx_row::<N>(&arm.rate, sk))) * c6;
            for c in 0..N {
                m[(i, c)] += w[c];
                m[(c, i)] += w[c];
            }
            h[i] += c6 * leg::dot(&arm.rate, &r.leg_plate_rate(i, jdot_qd));
            let ddb = Vector::<N>::from(leg::jx_row::<N>(&arm.curvature(), sk));
            h += kin.j.tr_mul(&ddb) * (c6 * qd[i] * qd[i]);
        }
        PlantTerms { m, h }
    }

    /// `M_t(q)` and `h_t(q, q̇)`.
    #[inline]
    pub fn terms(&self, kin: &KinState<N>, qd: &Vector<N>) -> PlantTerms<N> {
        let jdqd = self.robot.jdot_qd(kin, qd);
        self.terms_with(kin, qd, &jdqd)
    }

    /// Friction torque `Γ_f(q̇)`.
    #[inline]
    pub fn friction_torque(&self, qd: &Vector<N>) -> Vector<N> {
        lanes(self.friction_lanes(pack(qd.as_slice())))
    }

    /// Inverse dynamics of the plant: `M_t q̈ + h_t + Γ_f(q̇)`, the torque that produces `q̈`.
    pub fn inverse_dynamics(&self, kin: &KinState<N>, qd: &Vector<N>, qdd: &Vector<N>) -> Vector<N> {
        let t = self.terms(kin, qd);
        t.m * qdd + t.h + self.friction_torque(qd)
    }

    /// Forward dynamics `q̈ = M_t⁻¹ (Γ − Γ_f + Γ_d − h_t)` at a known kinematic state.
    #[inline]
    pub fn acceleration(
        &self,
        kin: &KinState<N>,
        qd: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<Vector<N>, PlantError> {
        let jdqd = self.robot.jdot_qd(kin, qd);
        self.solve_joint_acceleration(kin, qd, &jdqd, torque, disturbance)
    }

    /// `q̈ = M_t⁻¹ (Γ − Γ_f + Γ_d − h_t)` given `J̇ q̇`: the one joint-space solve behind
    /// [`Plant::acceleration`] and [`Plant::pose_dynamics`].
    #[inline(always)]
    fn solve_joint_acceleration(
        &self,
        kin: &KinState<N>,
        qd: &Vector<N>,
        jdqd: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<Vector<N>, PlantError> {
        let t = self.terms_with(kin, qd, jdqd);
        let rhs = torque - self.friction_torque(qd) + disturbance - t.h;
        let ch = nalgebra::Cholesky::new(t.m).ok_or(PlantError::MassMatrix)?;
        let qdd = ch.solve(&rhs);
        if !qdd.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite {
                what: "joint acceleration",
            });
        }
        Ok(qdd)
    }

    /// Forward dynamics from `(q, q̇)`, solving the forward geometric model from `x_guess`.
    /// Returns `(q̈, X)`.
    #[inline]
    pub fn forward_dynamics(
        &self,
        q: &Vector<N>,
        qd: &Vector<N>,
        x_guess: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<(Vector<N>, Vector<N>), PlantError> {
        self.forward_dynamics_kin(q, qd, x_guess, torque, disturbance)
            .map(|(qdd, kin)| (qdd, kin.x))
    }

    /// Forward dynamics from `(q, q̇)` returning `q̈` and the kinematic state (for the next
    /// warm start, see [`Robot::predict_pose`]).
    #[inline]
    pub fn forward_dynamics_kin(
        &self,
        q: &Vector<N>,
        qd: &Vector<N>,
        x_guess: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<(Vector<N>, KinState<N>), PlantError> {
        if !qd.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite { what: "joint velocity" });
        }
        if !torque.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite { what: "torque" });
        }
        let kin = self.robot.fk_kinematics(q, x_guess)?;
        let qdd = self.acceleration(&kin, qd, torque, disturbance)?;
        Ok((qdd, kin))
    }

    /// The dynamics in pose coordinates, for integrating `(X, Ẋ)`: the loop closure is solved
    /// by the closed-form inverse model (exact, no iteration), `q̇ = −J_q⁻¹ J_x Ẋ`, `q̈` from
    /// the joint-space equations of motion, and `Ẍ = J q̈ + J̇ q̇`. Returns `(Ẍ, q̈, q̇)`.
    #[inline]
    pub fn pose_dynamics(
        &self,
        x: &Vector<N>,
        xd: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<(Vector<N>, Vector<N>, Vector<N>), PlantError> {
        if !xd.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite { what: "pose velocity" });
        }
        if !torque.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite { what: "torque" });
        }
        let kin = self.robot.kinematics_at_pose(x, false)?;
        let qd = self.robot.joint_velocity(&kin, xd);
        let jdqd = self.robot.jdot_qd_with(&kin, xd, &qd);
        let qdd = self.solve_joint_acceleration(&kin, &qd, &jdqd, torque, disturbance)?;
        let xdd = kin.j * qdd + jdqd;
        if !xdd.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite { what: "acceleration" });
        }
        Ok((xdd, qdd, qd))
    }

    /// Kinetic energy `½ q̇ᵀ M_t q̇` (J).
    pub fn kinetic_energy(&self, kin: &KinState<N>, qd: &Vector<N>) -> f64 {
        let t = self.terms_with(kin, qd, &Vector::<N>::zeros());
        0.5 * qd.dot(&(t.m * qd))
    }

    /// Potential energy (J), zero with every mass at z = 0.
    pub fn potential_energy(&self, kin: &KinState<N>) -> f64 {
        let r = &self.robot;
        let mut v = 0.0;
        for i in 0..N {
            let az = r.legs[i].pivot.z;
            v += self.inertia.rear_arm_mass * GRAVITY * (az - self.inertia.rear_arm_com * kin.sin_q[i]);
            let bz = az - r.l * kin.sin_q[i];
            let cz = r.plate_point(i, &kin.x).z;
            v += self.forearm_mass * GRAVITY * 0.5 * (bz + cz);
        }
        let z = kin.x[2];
        let alpha = Robot::<N>::alpha(&kin.x);
        v += GRAVITY * (self.inertia.plate_a_mass + self.payload.mass) * z;
        v += GRAVITY * self.inertia.plate_b_mass * (z + r.h0 + r.k * alpha);
        v
    }

    /// The plant's parameters expressed as the nominal model's Θ (what an ideal estimator
    /// would converge to if the plant had the nominal structure): the translating mass with
    /// half-forearms, tool inertia, arm inertia with half-forearms, arm first moment.
    pub fn equivalent_theta(&self) -> crate::Theta {
        let i = &self.inertia;
        let l = self.robot.l;
        crate::Theta::new(
            i.plate_a_mass + i.plate_b_mass + self.payload.mass + N as f64 * i.forearm_mass / 2.0,
            if N == 4 {
                i.tool_inertia + self.payload.inertia
            } else {
                0.0
            },
            i.actuator_inertia + i.rear_arm_inertia + i.forearm_mass / 2.0 * l * l,
            i.rear_arm_mass * i.rear_arm_com + i.forearm_mass / 2.0 * l,
        )
    }
}
