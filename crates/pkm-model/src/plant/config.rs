//! What makes the plant differ from the robot description, and building the plant from it.

use serde::{Deserialize, Serialize};

use crate::error::KinematicsError;
use crate::robot::{Inertia, Robot, GRAVITY};
use crate::{Matrix, Vector};

use super::Plant;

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
            forearm_mass: m_fa,
            inertia,
            payload: config.payload,
            friction: config.friction,
        })
    }
}
