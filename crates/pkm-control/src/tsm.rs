//! Non-singular continuous terminal sliding mode control (paper eq 17-20, after its
//! reference \[21\]) — the controller called "TSM" in the paper's experiments.
//!
//! ```text
//! s = e + β sig(ė)^γ,                        β > 0, 1 < γ < 2          (eq 17)
//! v = q̈_d − (1/(βγ)) sig(ė)^{2−γ}                                       (eq 20)
//! Γ = Y(q, q̇, v) Θ − K1 s − K2 sig(s)^ρ,     K1, K2 > 0, 0 < ρ < 1     (eq 19)
//! ```
//!
//! With the exact model, `ṡ = ė + βγ|ė|^{γ−1} ë` and the law gives
//! `ṡ = βγ |ė|^{γ−1} M⁻¹ (−K1 s − K2 sig(s)^ρ)`; on the surface `s = 0`, `e` reaches zero
//! within `t_r ≤ γ β^{1/γ} |e(0)|^{(γ−1)/γ} / (γ−1)` (eq 18). The reaching phase is
//! finite-time only when the factor `|ė|^{γ−1}` does not cancel the `sig(s)^ρ` term, i.e. for
//! `ρ < 2 − γ`: with Table II's `ρ = 0.75 = 2 − γ` the last approach to `s = 0` is only
//! exponential (measured in `tests/tsm_surfaces.rs`), with `ρ = 0.5` it is finite-time.
//!
//! Eq 17 as printed multiplies by `sign(e)`; the surface of reference \[21\] and the derivative
//! the paper states both need `sign(ė)`, which is what is implemented (docs/paper.md). All fractional
//! powers use `sig(x)^a = |x|^a sign(x)`, defined and finite for every real `x`. The model
//! (`Θ`, nominal by default) is evaluated at the measured state, forward model included.

use pkm_model::{Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

use crate::computed_torque::theta_or_nominal;
use crate::gains::{check, keys, sig, Bound, Diag};
use crate::measured::MeasuredPose;
use crate::{
    check_inputs, check_snapshot, emit, ConfigError, ControlError, Controller, JointState, Reference, Snapshot,
};

/// Gains of the non-singular TSM (defaults: the paper's Table II).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TsmGains {
    /// `β > 0` (s^γ / rad^{γ−1}): weight of the velocity term in `s`; Table II: 0.004.
    /// Larger β slows the sliding motion (`t_r` grows as β^{1/γ}).
    #[serde(deserialize_with = "keys::beta")]
    pub beta: Diag,
    /// `γ ∈ (1, 2)`: velocity exponent; Table II: 1.25.
    #[serde(deserialize_with = "keys::gamma")]
    pub gamma: f64,
    /// `ρ ∈ (0, 1)`: exponent of the finite-time reaching term; Table II: 0.75.
    #[serde(deserialize_with = "keys::rho")]
    pub rho: f64,
    /// `K1` (N·m/rad): linear feedback on `s`; Table II: 1000. Typical 100-5000.
    #[serde(deserialize_with = "keys::k1")]
    pub k1: Diag,
    /// `K2` (N·m/rad^ρ): finite-time reaching gain; Table II: 35. Typical 1-100.
    #[serde(deserialize_with = "keys::k2")]
    pub k2: Diag,
    /// Model parameters Θ (default: the robot's nominal Θ of §3).
    #[serde(deserialize_with = "keys::theta")]
    pub theta: Option<[f64; 4]>,
}

impl Default for TsmGains {
    fn default() -> Self {
        Self {
            beta: Diag::Scalar(0.004),
            gamma: 1.25,
            rho: 0.75,
            k1: Diag::Scalar(1000.0),
            k2: Diag::Scalar(35.0),
            theta: None,
        }
    }
}

/// Validated surface and reaching gains shared with [`crate::adaptive_tsm`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct Surface<const N: usize> {
    pub beta: Vector<N>,
    pub gamma: f64,
    pub rho: f64,
    pub k1: Vector<N>,
    pub k2: Vector<N>,
}

impl<const N: usize> Surface<N> {
    pub fn new(beta: &Diag, gamma: f64, rho: f64, k1: &Diag, k2: &Diag) -> Result<Self, ConfigError> {
        Ok(Self {
            beta: beta.to_vector("beta", Bound::Positive)?,
            gamma: check("gamma", gamma, Bound::Open(1.0, 2.0))?,
            rho: check("rho", rho, Bound::Open(0.0, 1.0))?,
            k1: k1.to_vector("k1", Bound::Positive)?,
            k2: k2.to_vector("k2", Bound::Positive)?,
        })
    }

    /// `s = e + β sig(ė)^γ`.
    #[inline(always)]
    pub fn s(&self, e: &Vector<N>, ed: &Vector<N>) -> Vector<N> {
        e + self.beta.component_mul(&sig(ed, self.gamma))
    }

    /// `sig(s)^ρ`.
    #[inline(always)]
    pub fn sig_s(&self, s: &Vector<N>) -> Vector<N> {
        sig(s, self.rho)
    }

    /// The bound of eq 18 on the time to reach `e = 0` on the surface, for one joint.
    pub fn convergence_time_bound(&self, joint: usize, e0: f64) -> f64 {
        let g = self.gamma;
        g * self.beta[joint].powf(1.0 / g) / (g - 1.0) * e0.abs().powf((g - 1.0) / g)
    }
}

/// The non-singular TSM law.
#[derive(Clone, Debug)]
pub struct NonsingularTsm<const N: usize> {
    robot: Robot<N>,
    surf: Surface<N>,
    inv_bg: Vector<N>,
    theta: Theta,
    pose: MeasuredPose<N>,
    s: Vector<N>,
    steps: u64,
}

impl<const N: usize> NonsingularTsm<N> {
    /// The tunable gain `name` ([`crate::tunable`]), to be set between two steps.
    pub(crate) fn tunable_mut(&mut self, name: &str) -> Option<&mut Vector<N>> {
        match name {
            "k1" => Some(&mut self.surf.k1),
            "k2" => Some(&mut self.surf.k2),
            _ => None,
        }
    }

    /// Validates the gains and builds the law.
    pub fn new(robot: &Robot<N>, g: &TsmGains) -> Result<Self, ConfigError> {
        let surf = Surface::<N>::new(&g.beta, g.gamma, g.rho, &g.k1, &g.k2)?;
        Ok(Self {
            robot: robot.clone(),
            inv_bg: surf.beta.map(|b| 1.0 / (b * surf.gamma)),
            surf,
            theta: theta_or_nominal(&g.theta, robot)?,
            pose: MeasuredPose::default(),
            s: Vector::<N>::zeros(),
            steps: 0,
        })
    }

    /// The eq 18 bound on the convergence time of joint `joint` from error `e0` on the surface.
    pub fn convergence_time_bound(&self, joint: usize, e0: f64) -> f64 {
        self.surf.convergence_time_bound(joint, e0)
    }
}

impl<const N: usize> Controller<N> for NonsingularTsm<N> {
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
        let s = self.surf.s(&e, &ed);
        let v = r.qdd - self.inv_bg.component_mul(&sig(&ed, 2.0 - self.surf.gamma));
        let kin = self.pose.kinematics(&self.robot, &m.q, &r.x)?;
        let jdqd = self.robot.jdot_qd(&kin, &m.qd);
        let model = self.robot.inverse_dynamics_with(&kin, &jdqd, &v, &self.theta);
        let tau = model - self.surf.k1.component_mul(&s) - self.surf.k2.component_mul(&self.surf.sig_s(&s));
        self.s = s;
        self.steps += 1;
        emit(Self::LAW, tau, torque)
    }

    fn reset(&mut self) {
        self.pose = MeasuredPose::default();
        self.s = Vector::<N>::zeros();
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

    fn sliding_variable(&self) -> Option<Vector<N>> {
        Some(self.s)
    }
}

/// The standard TSM's types under this module, their path before the module was named after
/// the law `"tsm"` (they live in [`crate::standard_tsm`]).
#[doc(hidden)]
pub use crate::standard_tsm::{StandardTsm, StandardTsmGains};
