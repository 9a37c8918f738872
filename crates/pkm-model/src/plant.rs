//! The high-fidelity plant: the simulated robot's dynamics (spec §4).
//!
//! Deliberately richer than the controllers' model:
//!
//! * rear arms: `I_act + I_ra` about the actuator axis, centre of mass at `r_ra`;
//! * forearms: uniform slender rods of mass `m_fa` from `B_i` to `C_i` with their exact
//!   rotational inertia. With `v_B = A_B q̇`, `v_C = A_C q̇`, the rod's generalized inertial
//!   force is `m_fa [A_Bᵀ (a_B/3 + a_C/6) + A_Cᵀ (a_B/6 + a_C/3)]`, its weight acts at its
//!   midpoint;
//! * plate part A (plus the payload) at `P`, part B at `P + (h0 + kα) e_z`, the tool shaft
//!   (plus the payload's inertia) rotating with α;
//! * actuator friction `Γ_f = f_v q̇ + f_c tanh(q̇ / v_s)`, an additive disturbance `Γ_d`, and
//!   every inertial parameter scaled or offset from the nominal one.
//!
//! Since `A_B` has one non-zero column (`∂B_i/∂q_i`, in column `i`) and `A_C = E_i J` with the
//! constant `E_i = [1₃ | σ_i k e_z]`, the rod terms fold into a constant task-space mass matrix
//! plus a rank-two coupling per leg:
//!
//! ```text
//! M_t = diag(I_act + I_ra + m_fa l²/3) + Jᵀ M_X J + (m_fa/6) Σ_i (e_i w_iᵀ + w_i e_iᵀ),
//!   w_i = Jᵀ E_iᵀ ∂B_i/∂q_i,
//! M_X = (m_A + m_pl) diag(1,1,1,0) + m_B E_Bᵀ E_B + (I_p + I_pl) e₄e₄ᵀ + (m_fa/3) Σ_i E_iᵀ E_i,
//! h_t = Jᵀ M_X J̇q̇ + (m_fa/6) Σ_i [e_i (∂B_i·E_i J̇q̇) + Jᵀ E_iᵀ ∂²B_i q̇_i²] + ∂V/∂q,
//! ```
//!
//! where `∂V/∂q_i = −(m_ra r_ra + m_fa l/2) g cos q_i + [Jᵀ ∂V/∂X]_i`. The equations of motion
//! are `M_t q̈ + h_t = Γ − Γ_f + Γ_d`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::KinematicsError;
use crate::kinematics::KinState;
use crate::linalg::Cholesky;
use crate::robot::{Inertia, Robot, GRAVITY};
use crate::{Matrix, Vector};

/// `tanh`, returning ±1 without calling libm where `tanh` already rounds to ±1 in f64
/// (|x| ≥ 19.1 gives 1 − tanh|x| < 2⁻⁵³). Bit-identical to `f64::tanh` for every input.
#[inline(always)]
fn tanh_fast(x: f64) -> f64 {
    if x >= 19.1 {
        1.0
    } else if x <= -19.1 {
        -1.0
    } else {
        x.tanh()
    }
}

/// `value = nominal · scale + offset`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Adjust {
    /// Multiplicative factor (1 = nominal).
    #[serde(default = "one")]
    pub scale: f64,
    /// Additive offset, in the parameter's unit.
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for Adjust {
    fn default() -> Self {
        Self {
            scale: 1.0,
            offset: 0.0,
        }
    }
}

impl Adjust {
    fn apply(&self, v: f64) -> f64 {
        v * self.scale + self.offset
    }
}

/// Deviations of the plant's inertial parameters from the robot description.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InertiaAdjust {
    /// Rotor inertia.
    pub actuator_inertia: Adjust,
    /// Rear-arm mass.
    pub rear_arm_mass: Adjust,
    /// Rear-arm centre-of-mass distance.
    pub rear_arm_com: Adjust,
    /// Rear-arm inertia.
    pub rear_arm_inertia: Adjust,
    /// Forearm mass.
    pub forearm_mass: Adjust,
    /// Plate part A mass.
    pub plate_a_mass: Adjust,
    /// Plate part B mass.
    pub plate_b_mass: Adjust,
    /// Tool-shaft inertia.
    pub tool_inertia: Adjust,
}

/// A payload fixed to the tool, riding on plate part A.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Payload {
    /// Mass (kg).
    pub mass: f64,
    /// Inertia about the tool axis (kg·m²); 0 for a point mass on the axis.
    pub inertia: f64,
}

/// Actuator friction `Γ_f,i = f_v q̇_i + f_c tanh(q̇_i / v_s)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Friction {
    /// Viscous coefficient `f_v` (N·m·s/rad); default 0.05.
    pub viscous: f64,
    /// Coulomb level `f_c` (N·m); default 0.10.
    pub coulomb: f64,
    /// Smoothing velocity `v_s` of the tanh (rad/s); default 1e-3.
    pub smoothing_velocity: f64,
}

impl Default for Friction {
    fn default() -> Self {
        Self {
            viscous: 0.05,
            coulomb: 0.10,
            smoothing_velocity: 1e-3,
        }
    }
}

impl Friction {
    /// No friction at all.
    pub const NONE: Self = Self {
        viscous: 0.0,
        coulomb: 0.0,
        smoothing_velocity: 1e-3,
    };
}

/// What makes the plant differ from the description.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Inertial parameter deviations.
    pub mismatch: InertiaAdjust,
    /// Payload on the tool.
    pub payload: Payload,
    /// Actuator friction.
    pub friction: Friction,
}

impl PlantConfig {
    /// The exact model: no mismatch, no payload, no friction.
    pub fn ideal() -> Self {
        Self {
            mismatch: InertiaAdjust::default(),
            payload: Payload::default(),
            friction: Friction::NONE,
        }
    }
}

/// Plant evaluation failures.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A kinematic failure (forward model, singularity).
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// The mass matrix lost positive definiteness (degenerate configuration).
    #[error("plant mass matrix is not positive definite")]
    MassMatrix,
    /// Non-finite state or input.
    #[error("non-finite {what}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
    },
}

/// The simulated robot's dynamics, precomputed for one configuration of deviations.
#[derive(Clone, Debug)]
pub struct Plant<const N: usize> {
    /// The robot (geometry shared with the controllers).
    pub robot: Robot<N>,
    /// The plant's inertial parameters after the mismatch.
    pub inertia: Inertia,
    /// Payload.
    pub payload: Payload,
    /// Friction.
    pub friction: Friction,
    arm_inertia: f64,
    arm_gravity: f64,
    mx: Matrix<N>,
    gx: Vector<N>,
    rod: f64,
    lanes: LegLanes<N>,
}

/// Leg constants laid out one array per quantity (one lane per leg), so that the per-leg
/// work of [`Plant::pose_acceleration_lanes`] is plain element-wise loops the compiler vectorizes.
#[derive(Clone, Copy, Debug)]
struct LegLanes<const N: usize> {
    cx: [f64; N],
    cy: [f64; N],
    cz: [f64; N],
    px: [f64; N],
    py: [f64; N],
    pz: [f64; N],
    ex: [f64; N],
    ey: [f64; N],
    sk: [f64; N],
    lift: [f64; N],
}

impl<const N: usize> LegLanes<N> {
    fn new(r: &Robot<N>) -> Self {
        let f = |g: &dyn Fn(&crate::Leg) -> f64| {
            let mut a = [0.0; N];
            for i in 0..N {
                a[i] = g(&r.legs[i]);
            }
            a
        };
        Self {
            cx: f(&|l| l.attach.x),
            cy: f(&|l| l.attach.y),
            cz: f(&|l| l.attach.z),
            px: f(&|l| l.pivot.x),
            py: f(&|l| l.pivot.y),
            pz: f(&|l| l.pivot.z),
            ex: f(&|l| l.dir.x),
            ey: f(&|l| l.dir.y),
            sk: f(&|l| l.sigma * r.k),
            lift: f(&|l| l.sigma * r.h0),
        }
    }
}

/// The plant's terms at one state.
#[derive(Clone, Copy, Debug)]
pub struct PlantTerms<const N: usize> {
    /// Mass matrix `M_t(q)`.
    pub m: Matrix<N>,
    /// Bias `h_t(q, q̇)` (velocity products and gravity).
    pub h: Vector<N>,
}

impl<const N: usize> Plant<N> {
    /// Builds the plant; deviations that make a mass or inertia negative are rejected.
    pub fn new(robot: &Robot<N>, config: &PlantConfig) -> Result<Self, crate::ModelError> {
        let a = &config.mismatch;
        let n = &robot.inertia;
        let inertia = Inertia {
            actuator_inertia: a.actuator_inertia.apply(n.actuator_inertia),
            rear_arm_mass: a.rear_arm_mass.apply(n.rear_arm_mass),
            rear_arm_com: a.rear_arm_com.apply(n.rear_arm_com),
            rear_arm_inertia: a.rear_arm_inertia.apply(n.rear_arm_inertia),
            forearm_mass: a.forearm_mass.apply(n.forearm_mass),
            plate_a_mass: a.plate_a_mass.apply(n.plate_a_mass),
            plate_b_mass: a.plate_b_mass.apply(n.plate_b_mass),
            tool_inertia: a.tool_inertia.apply(n.tool_inertia),
        };
        let checks = [
            ("mismatch.actuator_inertia", inertia.actuator_inertia),
            ("mismatch.rear_arm_mass", inertia.rear_arm_mass),
            ("mismatch.rear_arm_com", inertia.rear_arm_com),
            ("mismatch.rear_arm_inertia", inertia.rear_arm_inertia),
            ("mismatch.forearm_mass", inertia.forearm_mass),
            ("mismatch.plate_a_mass", inertia.plate_a_mass),
            ("mismatch.plate_b_mass", inertia.plate_b_mass),
            ("mismatch.tool_inertia", inertia.tool_inertia),
            ("payload.mass", config.payload.mass),
            ("payload.inertia", config.payload.inertia),
            ("friction.viscous", config.friction.viscous),
            ("friction.coulomb", config.friction.coulomb),
        ];
        for (field, v) in checks {
            if !(v.is_finite() && v >= 0.0) {
                return Err(crate::ModelError::invalid(
                    field,
                    v,
                    "a finite value ≥ 0 after scaling and offset",
                ));
            }
        }
        let vs = config.friction.smoothing_velocity;
        if !(vs.is_finite() && vs > 0.0) {
            return Err(crate::ModelError::invalid(
                "friction.smoothing_velocity",
                vs,
                "a finite value > 0 (rad/s)",
            ));
        }
        if inertia.actuator_inertia + inertia.rear_arm_inertia + inertia.forearm_mass <= 0.0 {
            return Err(crate::ModelError::invalid(
                "mismatch.actuator_inertia",
                inertia.actuator_inertia,
                "arms with some inertia",
            ));
        }
        let k = robot.k;
        let m_fa = inertia.forearm_mass;
        let m_a = inertia.plate_a_mass + config.payload.mass;
        let m_b = inertia.plate_b_mass;
        let mut mx = Matrix::<N>::zeros();
        for c in 0..3 {
            mx[(c, c)] = m_a + m_b;
        }
        let mut gx = Vector::<N>::zeros();
        gx[2] = GRAVITY * (m_a + m_b + N as f64 * m_fa / 2.0);
        if N == 4 {
            // part B: E_Bᵀ E_B = [[1₃, k e_z], [k e_zᵀ, k²]]
            mx[(2, 3)] += m_b * k;
            mx[(3, 2)] += m_b * k;
            mx[(3, 3)] += m_b * k * k + inertia.tool_inertia + config.payload.inertia;
            gx[3] = GRAVITY * m_b * k;
        }
        for leg in &robot.legs {
            let w = m_fa / 3.0;
            for c in 0..3 {
                mx[(c, c)] += w;
            }
            if N == 4 && leg.sigma != 0.0 {
                mx[(2, 3)] += w * k;
                mx[(3, 2)] += w * k;
                mx[(3, 3)] += w * k * k;
                gx[3] += GRAVITY * m_fa / 2.0 * k;
            }
        }
        let l = robot.l;
        Ok(Self {
            robot: robot.clone(),
            arm_inertia: inertia.actuator_inertia + inertia.rear_arm_inertia + m_fa * l * l / 3.0,
            arm_gravity: (inertia.rear_arm_mass * inertia.rear_arm_com + m_fa * l / 2.0) * GRAVITY,
            mx,
            gx,
            rod: m_fa,
            lanes: LegLanes::new(robot),
            inertia,
            payload: config.payload,
            friction: config.friction,
        })
    }

    /// `E_iᵀ v` for a 3-vector `v`.
    #[inline(always)]
    fn e_t(&self, i: usize, v: &Vector3<f64>) -> Vector<N> {
        let mut out = Vector::<N>::zeros();
        out[0] = v.x;
        out[1] = v.y;
        out[2] = v.z;
        if N == 4 {
            out[3] = self.robot.legs[i].sigma * self.robot.k * v.z;
        }
        out
    }

    /// `E_i u` for a pose-space vector `u`.
    #[inline(always)]
    fn e_mul(&self, i: usize, u: &Vector<N>) -> Vector3<f64> {
        let a = if N == 4 { u[3] } else { 0.0 };
        Vector3::new(u[0], u[1], u[2] + self.robot.legs[i].sigma * self.robot.k * a)
    }

    /// `M_t(q)` and `h_t(q, q̇)`, given the kinematic state and `J̇ q̇`.
    #[inline]
    pub fn terms_with(&self, kin: &KinState<N>, qd: &Vector<N>, jdot_qd: &Vector<N>) -> PlantTerms<N> {
        let r = &self.robot;
        let mut m = kin.j.tr_mul(&(self.mx * kin.j));
        let mut h = kin.j.tr_mul(&(self.mx * jdot_qd + self.gx));
        let c6 = self.rod / 6.0;
        for i in 0..N {
            m[(i, i)] += self.arm_inertia;
            h[i] -= self.arm_gravity * kin.cos_q[i];
            if self.rod == 0.0 {
                continue;
            }
            let db = kin.db[i];
            let w = kin.j.tr_mul(&self.e_t(i, &db)) * c6;
            for c in 0..N {
                m[(i, c)] += w[c];
                m[(c, i)] += w[c];
            }
            let leg = &r.legs[i];
            let ddb = -r.l * Vector3::new(kin.cos_q[i] * leg.dir.x, kin.cos_q[i] * leg.dir.y, -kin.sin_q[i]);
            h[i] += c6 * db.dot(&self.e_mul(i, jdot_qd));
            h += kin.j.tr_mul(&self.e_t(i, &ddb)) * (c6 * qd[i] * qd[i]);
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
        let f = &self.friction;
        if f.viscous == 0.0 && f.coulomb == 0.0 {
            return Vector::<N>::zeros();
        }
        let inv_vs = 1.0 / f.smoothing_velocity;
        qd.map(|v| f.viscous * v + f.coulomb * tanh_fast(v * inv_vs))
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
        let ch = Cholesky::new(&t.m).ok_or(PlantError::MassMatrix)?;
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

    /// `Ẍ` from `(X, Ẋ)` in task space, without forming `J` or factorizing `J_x` — the form
    /// the simulator integrates, with the per-leg work done lane-wise (one array entry per
    /// leg) so that it vectorizes. Same physics as [`Plant::pose_dynamics`], rewritten with
    /// `B = J⁻¹ = −J_q⁻¹ J_x` (a row scaling of `J_x`): with `b_i = Bᵀ e_i` (row `i` of `B`),
    /// `u_i = E_iᵀ ∂B_i/∂q_i`, `A = I_act + I_ra + m_fa l²/3`, `c = m_fa/6`,
    ///
    /// ```text
    /// Λ = Bᵀ M_t B = M_X + Σ_i [A b_i b_iᵀ + c (b_i u_iᵀ + u_i b_iᵀ)]
    /// Λ Ẍ = Σ_i [b_i (Γ_net,i + g_a cos q_i + A β_i) + c (u_i β_i − E_iᵀ ∂²B_i q̇_i²)] − g_X
    /// ```
    ///
    /// where `β = B J̇ q̇ = J_q⁻¹ (J̇_x Ẋ + J̇_q q̇)` is diagonal work, `q̇ = B Ẋ`, `g_a` the arm
    /// gravity coefficient and `g_X` the task-space gravity. Returns `(Ẍ, q̇)`.
    #[inline]
    pub fn pose_acceleration_lanes(
        &self,
        x: &Vector<N>,
        xd: &Vector<N>,
        torque: &Vector<N>,
        disturbance: &Vector<N>,
    ) -> Result<(Vector<N>, Vector<N>), PlantError> {
        let r = &self.robot;
        let g = &self.lanes;
        let l = r.l;
        let ll = r.big_l;
        let alpha = Robot::<N>::alpha(x);
        let ad = Robot::<N>::alpha(xd);
        let z = [0.0f64; N];
        // plate points C_i and D_i = C_i − A_i
        let (mut cx, mut cy, mut cz) = (z, z, z);
        let (mut a, mut b, mut kk, mut r2) = (z, z, z, z);
        let inv_2l = 0.5 / l;
        let c0 = l * l - ll * ll;
        for i in 0..N {
            cx[i] = x[0] + g.cx[i];
            cy[i] = x[1] + g.cy[i];
            cz[i] = x[2] + g.cz[i] + g.lift[i] + g.sk[i] * alpha;
            let dx = cx[i] - g.px[i];
            let dy = cy[i] - g.py[i];
            let dz = cz[i] - g.pz[i];
            a[i] = dx * g.ex[i] + dy * g.ey[i];
            b[i] = -dz;
            kk[i] = (c0 + dx * dx + dy * dy + dz * dz) * inv_2l;
            r2[i] = a[i] * a[i] + b[i] * b[i];
        }
        for i in 0..N {
            if !(kk[i] * kk[i] <= r2[i]) || r2[i] == 0.0 {
                return Err(PlantError::Kinematics(KinematicsError::Unreachable {
                    leg: i,
                    x: crate::error::pad(x),
                    dof: N,
                    excess: (kk[i].abs() - r2[i].sqrt()).abs(),
                }));
            }
        }
        let (mut cq, mut sq) = (z, z);
        for i in 0..N {
            let inv = 1.0 / r2[i];
            let w = (r2[i] - kk[i] * kk[i]).sqrt();
            cq[i] = (a[i] * kk[i] + b[i] * w) * inv;
            sq[i] = (b[i] * kk[i] - a[i] * w) * inv;
        }
        // d = C − B, ∂B/∂q, ∂²B/∂q², J_q
        let (mut dx, mut dy, mut dz) = (z, z, z);
        let (mut bx, mut by, mut bz) = (z, z, z);
        let (mut hx, mut hy, mut hz) = (z, z, z);
        let mut ijq = z;
        let mut jq = z;
        for i in 0..N {
            dx[i] = cx[i] - (g.px[i] + l * cq[i] * g.ex[i]);
            dy[i] = cy[i] - (g.py[i] + l * cq[i] * g.ey[i]);
            dz[i] = cz[i] - (g.pz[i] - l * sq[i]);
            bx[i] = -l * sq[i] * g.ex[i];
            by[i] = -l * sq[i] * g.ey[i];
            bz[i] = -l * cq[i];
            hx[i] = -l * cq[i] * g.ex[i];
            hy[i] = -l * cq[i] * g.ey[i];
            hz[i] = l * sq[i];
            jq[i] = -(dx[i] * bx[i] + dy[i] * by[i] + dz[i] * bz[i]);
            ijq[i] = 1.0 / jq[i];
        }
        for i in 0..N {
            if jq[i] == 0.0 || !jq[i].is_finite() {
                return Err(PlantError::Kinematics(KinematicsError::Singular {
                    x: crate::error::pad(x),
                    dof: N,
                    kind: crate::SingularityKind::Serial,
                }));
            }
        }
        // b_i = Bᵀ e_i, q̇ = B Ẋ, β = J_q⁻¹ (J̇_x Ẋ + J̇_q q̇)
        let (mut b0, mut b1, mut b2, mut b3) = (z, z, z, z);
        let mut qd = Vector::<N>::zeros();
        let mut beta = z;
        let mut w = z;
        let f = &self.friction;
        let fric = f.viscous != 0.0 || f.coulomb != 0.0;
        let inv_vs = 1.0 / f.smoothing_velocity;
        for i in 0..N {
            b0[i] = -dx[i] * ijq[i];
            b1[i] = -dy[i] * ijq[i];
            b2[i] = -dz[i] * ijq[i];
            b3[i] = -g.sk[i] * dz[i] * ijq[i];
            let czd = xd[2] + g.sk[i] * ad;
            let qdi = b0[i] * xd[0] + b1[i] * xd[1] + b2[i] * xd[2] + if N == 4 { b3[i] * xd[3] } else { 0.0 };
            qd[i] = qdi;
            let ddx = xd[0] - bx[i] * qdi;
            let ddy = xd[1] - by[i] * qdi;
            let ddz = czd - bz[i] * qdi;
            let v = ddx * xd[0] + ddy * xd[1] + ddz * czd
                - (ddx * bx[i] + ddy * by[i] + ddz * bz[i] + (dx[i] * hx[i] + dy[i] * hy[i] + dz[i] * hz[i]) * qdi)
                    * qdi;
            beta[i] = v * ijq[i];
            let fr = if fric {
                f.viscous * qdi + f.coulomb * tanh_fast(qdi * inv_vs)
            } else {
                0.0
            };
            w[i] = torque[i] - fr + disturbance[i] + self.arm_gravity * cq[i] + self.arm_inertia * beta[i];
        }
        let c6 = self.rod / 6.0;
        let a_arm = self.arm_inertia;
        // component r of b_i, u_i, E_iᵀ ∂²B_i
        let bs = [b0, b1, b2, b3];
        let us = [bx, by, bz, {
            let mut u3 = z;
            for i in 0..N {
                u3[i] = g.sk[i] * bz[i];
            }
            u3
        }];
        let hs = [hx, hy, hz, {
            let mut h3 = z;
            for i in 0..N {
                h3[i] = g.sk[i] * hz[i];
            }
            h3
        }];
        let mut lam = self.mx;
        let mut rhs = -self.gx;
        for rr in 0..N {
            let (br, ur, hr) = (&bs[rr], &us[rr], &hs[rr]);
            let mut acc = 0.0;
            for i in 0..N {
                acc += br[i] * w[i] + c6 * (ur[i] * beta[i] - hr[i] * qd[i] * qd[i]);
            }
            rhs[rr] += acc;
            for cc in 0..=rr {
                let (bc, uc) = (&bs[cc], &us[cc]);
                let mut s = 0.0;
                for i in 0..N {
                    s += a_arm * br[i] * bc[i] + c6 * (br[i] * uc[i] + ur[i] * bc[i]);
                }
                lam[(rr, cc)] += s;
            }
        }
        let ch = Cholesky::new(&lam).ok_or(PlantError::MassMatrix)?;
        let xdd = ch.solve(&rhs);
        if !xdd.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFinite { what: "acceleration" });
        }
        Ok((xdd, qd))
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
            v += self.rod * GRAVITY * 0.5 * (bz + cz);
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

#[cfg(test)]
mod tests {
    #[test]
    fn tanh_fast_is_bit_identical_to_tanh() {
        let mut x = -40.0f64;
        while x <= 40.0 {
            assert_eq!(super::tanh_fast(x).to_bits(), x.tanh().to_bits(), "x = {x}");
            x += 0.0137;
        }
        for x in [19.1, -19.1, 19.0999999, 1e300, -1e300, 0.0, -0.0] {
            assert_eq!(super::tanh_fast(x).to_bits(), x.tanh().to_bits(), "x = {x}");
        }
    }
}

#[cfg(test)]
mod lane_tests {
    use crate::{Plant, PlantConfig, Robot, RobotDescription, Vector};

    #[test]
    fn lane_form_matches_the_joint_space_route() {
        let r = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        for cfg in [PlantConfig::ideal(), PlantConfig::default()] {
            let p = Plant::new(&r, &cfg).unwrap();
            for (x, xd) in [
                (
                    Vector::<4>::new(0.05, -0.08, -0.55, 0.7),
                    Vector::<4>::new(0.1, 0.2, -0.05, 0.3),
                ),
                (
                    Vector::<4>::new(-0.12, 0.1, -0.59, -1.2),
                    Vector::<4>::new(-0.6, 0.4, 0.2, -2.0),
                ),
                (r.home, Vector::<4>::zeros()),
            ] {
                let tau = Vector::<4>::new(1.0, 0.5, 0.2, -0.3);
                let d = Vector::<4>::new(0.01, 0.0, -0.02, 0.0);
                let (a1, _, qd1) = p.pose_dynamics(&x, &xd, &tau, &d).unwrap();
                let (a2, qd2) = p.pose_acceleration_lanes(&x, &xd, &tau, &d).unwrap();
                assert!((a1 - a2).norm() < 1e-11 * (1.0 + a1.norm()), "{a1:?} vs {a2:?}");
                assert!((qd1 - qd2).norm() < 1e-13);
            }
        }
        let d = Robot::<3>::new(RobotDescription::delta()).unwrap();
        let p = Plant::new(&d, &PlantConfig::default()).unwrap();
        let x = Vector::<3>::new(0.02, -0.01, -0.25);
        let xd = Vector::<3>::new(0.1, 0.05, -0.1);
        let tau = Vector::<3>::new(0.1, 0.2, -0.1);
        let (a1, _, _) = p.pose_dynamics(&x, &xd, &tau, &Vector::<3>::zeros()).unwrap();
        let (a2, _) = p.pose_acceleration_lanes(&x, &xd, &tau, &Vector::<3>::zeros()).unwrap();
        assert!((a1 - a2).norm() < 1e-11 * (1.0 + a1.norm()));
    }
}
