//! PID control with anti-windup.
//!
//! ```text
//! Γ = −K_p e − K_i z − K_d ė,    z_{k+1} = z_k + T_s e_k   (z: integral of e)
//! ```
//!
//! Anti-windup, per joint: (1) the integral action `K_i z` is clamped to `±integral_limit`
//! (N·m); (2) conditional integration: when the unclamped command exceeds `±torque_limit` and
//! the error would push it further out, `z` is not updated. The integral used at step `k` is
//! the one accumulated up to step `k−1` (explicit update after the output).

use pkm_model::{Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

use crate::gains::{check, keys, Bound, Diag};
use crate::{
    check_inputs, check_snapshot, emit, ConfigError, ControlError, Controller, JointState, Reference, Snapshot,
};

/// PID gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain `K_p` (N·m/rad); default 2000.
    #[serde(deserialize_with = "keys::kp")]
    pub kp: Diag,
    /// Integral gain `K_i` (N·m/(rad·s)); default 20000 (integral corner K_i/K_p = 10 s⁻¹).
    #[serde(deserialize_with = "keys::ki")]
    pub ki: Diag,
    /// Derivative gain `K_d` (N·m·s/rad); default 20.
    #[serde(deserialize_with = "keys::kd")]
    pub kd: Diag,
    /// Clamp of the integral action `|K_i z|` (N·m); default 5.
    #[serde(deserialize_with = "keys::integral_limit")]
    pub integral_limit: Diag,
    /// Torque level beyond which integration stops (N·m); default 127 (the actuators' peak).
    #[serde(deserialize_with = "keys::torque_limit")]
    pub torque_limit: f64,
}

impl Default for PidGains {
    fn default() -> Self {
        Self {
            kp: Diag::Scalar(2000.0),
            ki: Diag::Scalar(20000.0),
            kd: Diag::Scalar(20.0),
            integral_limit: Diag::Scalar(5.0),
            torque_limit: 127.0,
        }
    }
}

/// The PID law.
#[derive(Clone, Debug)]
pub struct Pid<const N: usize> {
    kp: Vector<N>,
    ki: Vector<N>,
    kd: Vector<N>,
    ilim: Vector<N>,
    tlim: f64,
    ts: f64,
    z: Vector<N>,
    steps: u64,
}

impl<const N: usize> Pid<N> {
    /// The tunable gain `name` ([`crate::tunable`]), to be set between two steps.
    pub(crate) fn tunable_mut(&mut self, name: &str) -> Option<&mut Vector<N>> {
        match name {
            "kp" => Some(&mut self.kp),
            "ki" => Some(&mut self.ki),
            "kd" => Some(&mut self.kd),
            _ => None,
        }
    }

    /// Validates the gains and builds the law for sample time `ts` (s).
    pub fn new(_robot: &Robot<N>, g: &PidGains, ts: f64) -> Result<Self, ConfigError> {
        Ok(Self {
            kp: g.kp.to_vector("kp", Bound::NonNegative)?,
            ki: g.ki.to_vector("ki", Bound::NonNegative)?,
            kd: g.kd.to_vector("kd", Bound::NonNegative)?,
            ilim: g.integral_limit.to_vector("integral_limit", Bound::NonNegative)?,
            tlim: check("torque_limit", g.torque_limit, Bound::Positive)?,
            ts,
            z: Vector::<N>::zeros(),
            steps: 0,
        })
    }

    /// The integral state `z` (rad·s).
    pub fn integral(&self) -> Vector<N> {
        self.z
    }
}

impl<const N: usize> Controller<N> for Pid<N> {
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
        let mut tau = Vector::<N>::zeros();
        for i in 0..N {
            let integral = (self.ki[i] * self.z[i]).clamp(-self.ilim[i], self.ilim[i]);
            let u = -self.kp[i] * e[i] - integral - self.kd[i] * ed[i];
            tau[i] = u;
            // conditional integration: skip when saturated and e pushes further out
            let saturated_out = (u > self.tlim && -e[i] > 0.0) || (u < -self.tlim && -e[i] < 0.0);
            if !saturated_out {
                let znew = self.z[i] + self.ts * e[i];
                // keep z itself bounded where K_i z is clamped
                self.z[i] = if self.ki[i] > 0.0 {
                    let zmax = self.ilim[i] / self.ki[i];
                    znew.clamp(-zmax, zmax)
                } else {
                    znew
                };
            }
        }
        self.steps += 1;
        emit(Self::LAW, tau, torque)
    }

    fn reset(&mut self) {
        self.z = Vector::<N>::zeros();
        self.steps = 0;
    }

    fn snapshot(&self) -> Snapshot<N> {
        Snapshot {
            law: Self::LAW,
            steps: self.steps,
            integral: self.z,
            theta: Theta::zeros(),
            x_guess: None,
            warm_start: None,
        }
    }

    fn restore(&mut self, s: &Snapshot<N>) -> Result<(), ControlError> {
        check_snapshot(Self::LAW, s)?;
        self.z = s.integral;
        self.steps = s.steps;
        Ok(())
    }
}
