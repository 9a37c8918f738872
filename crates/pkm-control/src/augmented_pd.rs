//! Augmented PD control (PD plus a model-based feed-forward on the desired motion).
//!
//! ```text
//! Γ = M(q) q̈_d + C(q, q̇) q̇_d + G(q) − K_p e − K_d ė
//! ```
//!
//! With `C = Jᵀ M_p J̇` this is `Y(q, q̇; q̇_d, q̈_d) Θ − K_p e − K_d ė`, where the regressor
//! takes `Ẍ_r = J q̈_d + J̇(q, q̇) q̇_d`; the model is evaluated at the measured state.

use pkm_model::{Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

use crate::computed_torque::theta_or_nominal;
use crate::gains::{keys, Bound, Diag};
use crate::measured::MeasuredPose;
use crate::{
    check_inputs, check_snapshot, emit, ConfigError, ControlError, Controller, JointState, Reference, Snapshot,
};

/// Augmented-PD gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentedPdGains {
    /// Proportional gain `K_p` (N·m/rad); default 2000.
    #[serde(deserialize_with = "keys::kp")]
    pub kp: Diag,
    /// Derivative gain `K_d` (N·m·s/rad); default 20.
    #[serde(deserialize_with = "keys::kd")]
    pub kd: Diag,
    /// Model parameters Θ (default: nominal).
    #[serde(deserialize_with = "keys::theta")]
    pub theta: Option<[f64; 4]>,
}

impl Default for AugmentedPdGains {
    fn default() -> Self {
        Self {
            kp: Diag::Scalar(2000.0),
            kd: Diag::Scalar(20.0),
            theta: None,
        }
    }
}

/// The augmented-PD law.
#[derive(Clone, Debug)]
pub struct AugmentedPd<const N: usize> {
    robot: Robot<N>,
    kp: Vector<N>,
    kd: Vector<N>,
    theta: Theta,
    pose: MeasuredPose<N>,
    steps: u64,
}

impl<const N: usize> AugmentedPd<N> {
    /// Validates the gains and builds the law.
    pub fn new(robot: &Robot<N>, g: &AugmentedPdGains) -> Result<Self, ConfigError> {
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

impl<const N: usize> Controller<N> for AugmentedPd<N> {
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
        let jd_qdd = self.robot.jdot_mul(&kin, &m.qd, &r.qd);
        let ff = self.robot.inverse_dynamics_with(&kin, &jd_qdd, &r.qdd, &self.theta);
        let tau = ff - self.kp.component_mul(&e) - self.kd.component_mul(&ed);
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
