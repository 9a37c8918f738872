//! Slotine-Li adaptive control, the classical reference for adaptive manipulator control.
//!
//! ```text
//! q̇_r = q̇_d − Λ e,   q̈_r = q̈_d − Λ ė,   s = ė + Λ e
//! Γ = Y(q, q̇, q̇_r, q̈_r) Θ̂ − K_D s
//! dΘ̂/dt = −Γ_a Y(q, q̇, q̇_r, q̈_r)ᵀ s
//! ```
//!
//! `Y(q, q̇, q̇_r, q̈_r) Θ = M(q) q̈_r + C(q, q̇) q̇_r + G(q)`; with `C = Jᵀ M_p J̇`, `Ṁ − 2C` is
//! skew-symmetric, the property the law's Lyapunov proof needs. The regressor is evaluated at
//! the measured state (forward model included). Discrete update, explicit Euler after the
//! output: `Θ̂_{k+1} = Π(Θ̂_k − T_s Γ_a Y_kᵀ s_k)`, `Π` the projection on the optional bounds.
//! Parameters without a rate keep their nominal value.

use pkm_model::{Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

use crate::gains::{keys, Adaptation, Bound, Diag, ParamMap};
use crate::measured::MeasuredPose;
use crate::{
    check_inputs, check_snapshot, emit, ConfigError, ControlError, Controller, JointState, Reference, Snapshot,
};

/// Slotine-Li gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SlotineLiKeys")]
pub struct SlotineLiGains {
    /// `Λ` (1/s): bandwidth of the sliding surface `s = ė + Λ e`; default 50.
    pub lambda: Diag,
    /// `K_D` (N·m·s/rad); default 20 (so `K_D Λ` = 1000 N·m/rad of position feedback).
    pub kd: Diag,
    /// Adaptation gains `Γ_a` per parameter (units of Θ² / (N·m·rad)); adapted set = those
    /// given. Default: `m_p` 5.0 and `I_a` 0.05, the paper's choice of adapted parameters.
    /// (Configured as `xi` before; `xi` is the adaptive TSM's `Ξ`.)
    pub gamma_a: ParamMap<f64>,
    /// Initial estimates (default 0 for adapted parameters, as the paper's experiments).
    pub initial: ParamMap<f64>,
    /// Optional projection bounds `[lower, upper]` per parameter.
    pub bounds: ParamMap<[f64; 2]>,
}

/// What a scenario may write for Slotine-Li: the gains, and the former name `xi` of `gamma_a`,
/// which is rejected with a message naming both.
#[derive(Deserialize)]
#[serde(default, deny_unknown_fields)]
struct SlotineLiKeys {
    #[serde(deserialize_with = "keys::lambda")]
    lambda: Diag,
    #[serde(deserialize_with = "keys::kd")]
    kd: Diag,
    #[serde(deserialize_with = "keys::gamma_a")]
    gamma_a: ParamMap<f64>,
    #[serde(deserialize_with = "keys::initial")]
    initial: ParamMap<f64>,
    #[serde(deserialize_with = "keys::bounds")]
    bounds: ParamMap<[f64; 2]>,
    xi: Option<serde::de::IgnoredAny>,
}

impl Default for SlotineLiKeys {
    fn default() -> Self {
        let g = SlotineLiGains::default();
        Self {
            lambda: g.lambda,
            kd: g.kd,
            gamma_a: g.gamma_a,
            initial: g.initial,
            bounds: g.bounds,
            xi: None,
        }
    }
}

impl TryFrom<SlotineLiKeys> for SlotineLiGains {
    type Error = String;

    fn try_from(k: SlotineLiKeys) -> Result<Self, String> {
        if k.xi.is_some() {
            return Err(
                "`xi` is not a Slotine-Li gain any more: its adaptation gain Γ_a is now `gamma_a` \
                        (rename the key; `xi` is the adaptive TSM's Ξ)"
                    .into(),
            );
        }
        Ok(Self {
            lambda: k.lambda,
            kd: k.kd,
            gamma_a: k.gamma_a,
            initial: k.initial,
            bounds: k.bounds,
        })
    }
}

impl Default for SlotineLiGains {
    fn default() -> Self {
        Self {
            lambda: Diag::Scalar(50.0),
            kd: Diag::Scalar(20.0),
            gamma_a: ParamMap {
                m_p: Some(5.0),
                i_a: Some(0.05),
                ..Default::default()
            },
            initial: ParamMap::default(),
            bounds: ParamMap::default(),
        }
    }
}

/// The Slotine-Li law.
#[derive(Clone, Debug)]
pub struct SlotineLi<const N: usize> {
    robot: Robot<N>,
    lambda: Vector<N>,
    kd: Vector<N>,
    adapt: Adaptation,
    theta: Theta,
    ts: f64,
    pose: MeasuredPose<N>,
    s: Vector<N>,
    steps: u64,
}

impl<const N: usize> SlotineLi<N> {
    /// Validates the gains and builds the law for sample time `ts` (s).
    pub fn new(robot: &Robot<N>, g: &SlotineLiGains, ts: f64) -> Result<Self, ConfigError> {
        let adapt = Adaptation::from_maps(
            Self::LAW,
            "gamma_a",
            &g.gamma_a,
            &g.initial,
            &g.bounds,
            &robot.theta_nominal,
        )?;
        Ok(Self {
            robot: robot.clone(),
            lambda: g.lambda.to_vector("lambda", Bound::Positive)?,
            kd: g.kd.to_vector("kd", Bound::Positive)?,
            theta: adapt.initial,
            adapt,
            ts,
            pose: MeasuredPose::default(),
            s: Vector::<N>::zeros(),
            steps: 0,
        })
    }
}

impl<const N: usize> Controller<N> for SlotineLi<N> {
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
        let qd_r = r.qd - self.lambda.component_mul(&e);
        let qdd_r = r.qdd - self.lambda.component_mul(&ed);
        let s = ed + self.lambda.component_mul(&e);
        let kin = self.pose.kinematics(&self.robot, &m.q, &r.x)?;
        let xdd_r = kin.j * qdd_r + self.robot.jdot_mul(&kin, &m.qd, &qd_r);
        let y = self.robot.regressor_task(&kin, &xdd_r, &qdd_r);
        let tau = y * self.theta - self.kd.component_mul(&s);
        emit(Self::LAW, tau, torque)?;
        let delta = -(y.tr_mul(&s)).component_mul(&self.adapt.rate) * self.ts;
        self.adapt.update(&mut self.theta, &delta);
        self.s = s;
        self.steps += 1;
        Ok(())
    }

    fn reset(&mut self) {
        self.theta = self.adapt.initial;
        self.pose = MeasuredPose::default();
        self.s = Vector::<N>::zeros();
        self.steps = 0;
    }

    fn snapshot(&self) -> Snapshot<N> {
        self.pose.snapshot(Self::LAW, self.steps, self.theta)
    }

    fn restore(&mut self, s: &Snapshot<N>) -> Result<(), ControlError> {
        check_snapshot(Self::LAW, s)?;
        self.theta = s.theta;
        self.steps = s.steps;
        self.pose = MeasuredPose::restored(s.x_guess, s.warm_start);
        Ok(())
    }

    fn estimates(&self) -> Option<Theta> {
        Some(self.theta)
    }

    fn sliding_variable(&self) -> Option<Vector<N>> {
        Some(self.s)
    }
}
