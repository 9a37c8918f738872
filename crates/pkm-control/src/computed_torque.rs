//! Computed torque (inverse dynamics) control.
//!
//! ```text
//! Γ = M(q) (q̈_d − K_d ė − K_p e) + C(q, q̇) q̇ + G(q) = Y(q, q̇, a) Θ,   a = q̈_d − K_d ė − K_p e
//! ```
//!
//! The nominal model (paper eq 11-13) is evaluated at the measured state, which needs the
//! forward geometric model of the measured joints (warm-started Newton).

use pkm_model::{Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

use crate::gains::{keys, Bound, Diag};
use crate::measured::MeasuredPose;
use crate::{
    check_inputs, check_snapshot, emit, ConfigError, ControlError, Controller, JointState, Reference, Snapshot,
};

/// Computed-torque gains (the outer loop's, in acceleration units).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ComputedTorqueGains {
    /// Position gain `K_p` (1/s² — the square of the closed-loop bandwidth); default 10000
    /// (100 rad/s).
    #[serde(deserialize_with = "keys::kp")]
    pub kp: Diag,
    /// Velocity gain `K_d` (1/s); default 200 (critical damping for K_p = 10000).
    #[serde(deserialize_with = "keys::kd")]
    pub kd: Diag,
    /// Model parameters Θ (default: the robot's nominal values).
    #[serde(deserialize_with = "keys::theta")]
    pub theta: Option<[f64; 4]>,
}

impl Default for ComputedTorqueGains {
    fn default() -> Self {
        Self {
            kp: Diag::Scalar(10000.0),
            kd: Diag::Scalar(200.0),
            theta: None,
        }
    }
}

pub(crate) fn theta_or_nominal<const N: usize>(t: &Option<[f64; 4]>, robot: &Robot<N>) -> Result<Theta, ConfigError> {
    match t {
        None => Ok(robot.theta_nominal),
        Some(v) => {
            for (j, x) in v.iter().enumerate() {
                if !x.is_finite() {
                    return Err(ConfigError::Invalid {
                        field: "theta".into(),
                        value: format!("{x} for {}", pkm_model::PARAM_NAMES[j]),
                        allowed: "finite values (m_p, I_p, I_a, m_a_r_Ga)".into(),
                    });
                }
            }
            Ok(Theta::from(*v))
        }
    }
}

/// The computed-torque law.
#[derive(Clone, Debug)]
pub struct ComputedTorque<const N: usize> {
    robot: Robot<N>,
    kp: Vector<N>,
    kd: Vector<N>,
    theta: Theta,
    pose: MeasuredPose<N>,
    steps: u64,
}

impl<const N: usize> ComputedTorque<N> {
    /// Validates the gains and builds the law.
    pub fn new(robot: &Robot<N>, g: &ComputedTorqueGains) -> Result<Self, ConfigError> {
        Ok(Self {
            robot: robot.clone(),
            kp: g.kp.to_vector("kp", Bound::NonNegative)?,
            kd: g.kd.to_vector("kd", Bound::NonNegative)?,
            theta: theta_or_nominal(&g.theta, robot)?,
            pose: MeasuredPose::default(),
            steps: 0,
        })
    }
}

impl<const N: usize> Controller<N> for ComputedTorque<N> {
    fn law(&self) -> &'static str {
        Self::LAW
    }

    #[inline]
    fn step(
        &mut self,
        _t: f64,
        m: &JointState<N>,
        r: &Reference<N>,
        torque: &mut Vector<N>,
    ) -> Result<(), ControlError> {
        check_inputs(m, r)?;
        let e = m.q - r.q;
        let ed = m.qd - r.qd;
        let kin = self.pose.kinematics(&self.robot, &m.q, &r.x)?;
        let a = r.qdd - self.kd.component_mul(&ed) - self.kp.component_mul(&e);
        let jdqd = self.robot.jdot_qd(&kin, &m.qd);
        let tau = self.robot.inverse_dynamics_with(&kin, &jdqd, &a, &self.theta);
        self.steps += 1;
        emit(Self::LAW, tau, torque)
    }

    fn reset(&mut self) {
        self.pose = MeasuredPose::default();
        self.steps = 0;
    }

    fn snapshot(&self) -> Snapshot<N> {
        self.pose.snapshot(Self::LAW, self.steps, self.theta)
    }

    fn restore(&mut self, s: &Snapshot<N>) -> Result<(), ControlError> {
        check_snapshot(Self::LAW, s)?;
        self.steps = s.steps;
        self.pose = MeasuredPose::restored(s.x_guess, s.warm_start);
        Ok(())
    }
}
