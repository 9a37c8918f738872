//! PD control, the classical baseline of the paper's introduction.
//!
//! ```text
//! Γ = −K_p e − K_d ė  (+ G(q_d) if gravity compensation is on)
//! ```
//!
//! with `e = q − q_d`, `ė = q̇ − q̇_d`. Optional gravity compensation uses the nominal model on
//! the desired trajectory, so the law stays model-free at the measured state.

use pkm_model::{Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

use crate::gains::{keys, Bound, Diag};
use crate::{
    check_inputs, check_snapshot, emit, ConfigError, ControlError, Controller, JointState, Reference, Snapshot,
};

/// PD gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PdGains {
    /// Proportional gain `K_p` (N·m/rad). Typical 500-5000 on Veloce; default 2000.
    #[serde(deserialize_with = "keys::kp")]
    pub kp: Diag,
    /// Derivative gain `K_d` (N·m·s/rad). Typical 5-50; default 20 (limited by velocity noise).
    #[serde(deserialize_with = "keys::kd")]
    pub kd: Diag,
    /// Add the nominal gravity `G(q_d)` (default false: pure PD).
    #[serde(deserialize_with = "keys::gravity_compensation")]
    pub gravity_compensation: bool,
}

impl Default for PdGains {
    fn default() -> Self {
        Self {
            kp: Diag::Scalar(2000.0),
            kd: Diag::Scalar(20.0),
            gravity_compensation: false,
        }
    }
}

/// The PD law.
#[derive(Clone, Debug)]
pub struct Pd<const N: usize> {
    robot: Robot<N>,
    kp: Vector<N>,
    kd: Vector<N>,
    gravity: bool,
    steps: u64,
}

impl<const N: usize> Pd<N> {
    /// The tunable gain `name` ([`crate::tunable`]), to be set between two steps.
    pub(crate) fn tunable_mut(&mut self, name: &str) -> Option<&mut Vector<N>> {
        match name {
            "kp" => Some(&mut self.kp),
            "kd" => Some(&mut self.kd),
            _ => None,
        }
    }

    /// Validates the gains and builds the law.
    pub fn new(robot: &Robot<N>, g: &PdGains) -> Result<Self, ConfigError> {
        Ok(Self {
            robot: robot.clone(),
            kp: g.kp.to_vector("kp", Bound::NonNegative)?,
            kd: g.kd.to_vector("kd", Bound::NonNegative)?,
            gravity: g.gravity_compensation,
            steps: 0,
        })
    }
}

impl<const N: usize> Controller<N> for Pd<N> {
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
        let mut tau = -self.kp.component_mul(&e) - self.kd.component_mul(&ed);
        if self.gravity {
            let kin = self.robot.kinematics(&r.q, &r.x);
            tau += self.robot.gravity(&kin, &self.robot.theta_nominal);
        }
        self.steps += 1;
        emit(Self::LAW, tau, torque)
    }

    fn reset(&mut self) {
        self.steps = 0;
    }

    fn snapshot(&self) -> Snapshot<N> {
        Snapshot {
            law: Self::LAW,
            steps: self.steps,
            integral: Vector::<N>::zeros(),
            theta: Theta::zeros(),
            x_guess: None,
            warm_start: None,
        }
    }

    fn restore(&mut self, s: &Snapshot<N>) -> Result<(), ControlError> {
        check_snapshot(Self::LAW, s)?;
        self.steps = s.steps;
        Ok(())
    }
}
