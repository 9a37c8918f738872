//! Standard terminal sliding mode control (paper eq 14-16, after its reference \[19\]).
//!
//! ```text
//! s = ė + β sig(e)^r,                       0 < r < 1   (r = q/p, p > q odd)
//! v = q̈_d − β r |e|^{r−1} ė − (ρ_s + η) sign(s)
//! Γ = Y(q, q̇, v) Θ = M(q) v + C(q, q̇) q̇ + G(q)
//! ```
//!
//! With the exact model, `ṡ = ë + β r |e|^{r−1} ė = −(ρ_s + η) sign(s)`, so
//! `(1/2) d/dt sᵀs ≤ −η |s|` whenever the uncertainty is bounded by `ρ_s` (in acceleration
//! units). The paper prints the exponent as `p/q` and garbles the signs of eq 16; the form
//! above is the one that makes the reaching condition hold (docs/paper.md, "Where the paper is ambiguous").
//!
//! **The singularity.** `|e|^{r−1}` is unbounded as `e → 0` while `ė ≠ 0`: this is the flaw
//! that motivates the non-singular surface of [`crate::tsm`]. Here it is guarded: `|e|` is
//! floored at `e_floor` (rad) inside that term only, which bounds the gain at
//! `β r e_floor^{r−1}`. The law is also discontinuous (`sign(s)`), so it chatters; it exists
//! to show both effects, not as a recommended controller.

use pkm_model::{Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

use crate::computed_torque::theta_or_nominal;
use crate::gains::{check, keys, sig, sign, Bound, Diag};
use crate::measured::MeasuredPose;
use crate::{
    check_inputs, check_snapshot, emit, ConfigError, ControlError, Controller, JointState, Reference, Snapshot,
};

/// Standard-TSM gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StandardTsmGains {
    /// `β` (rad^{1−r}/s): surface slope; default 10.
    #[serde(deserialize_with = "keys::beta")]
    pub beta: Diag,
    /// `r = q/p ∈ (0, 1)`; default 5/7.
    #[serde(deserialize_with = "keys::r")]
    pub r: f64,
    /// `ρ_s` (rad/s²): bound on the uncertainty in acceleration units; default 20 (2 lost
    /// tracking on the friction plant with a 0.5 kg payload; see `docs/controllers.md`).
    #[serde(deserialize_with = "keys::rho_s")]
    pub rho_s: Diag,
    /// `η > 0` (rad/s²): reaching margin; default 3.
    #[serde(deserialize_with = "keys::eta")]
    pub eta: Diag,
    /// Floor on `|e|` in the singular term (rad); default 1e-5.
    #[serde(deserialize_with = "keys::e_floor")]
    pub e_floor: f64,
    /// Model parameters Θ (default: nominal).
    #[serde(deserialize_with = "keys::theta")]
    pub theta: Option<[f64; 4]>,
}

impl Default for StandardTsmGains {
    fn default() -> Self {
        Self {
            beta: Diag::Scalar(10.0),
            r: 5.0 / 7.0,
            rho_s: Diag::Scalar(20.0),
            eta: Diag::Scalar(3.0),
            e_floor: 1e-5,
            theta: None,
        }
    }
}

/// The standard TSM law.
#[derive(Clone, Debug)]
pub struct StandardTsm<const N: usize> {
    robot: Robot<N>,
    beta: Vector<N>,
    r: f64,
    switch: Vector<N>,
    e_floor: f64,
    theta: Theta,
    pose: MeasuredPose<N>,
    s: Vector<N>,
    steps: u64,
}

impl<const N: usize> StandardTsm<N> {
    /// Validates the gains and builds the law.
    pub fn new(robot: &Robot<N>, g: &StandardTsmGains) -> Result<Self, ConfigError> {
        let rho_s = g.rho_s.to_vector::<N>("rho_s", Bound::NonNegative)?;
        let eta = g.eta.to_vector::<N>("eta", Bound::Positive)?;
        Ok(Self {
            robot: robot.clone(),
            beta: g.beta.to_vector("beta", Bound::Positive)?,
            r: check("r", g.r, Bound::Open(0.0, 1.0))?,
            switch: rho_s + eta,
            e_floor: check("e_floor", g.e_floor, Bound::Positive)?,
            theta: theta_or_nominal(&g.theta, robot)?,
            pose: MeasuredPose::default(),
            s: Vector::<N>::zeros(),
            steps: 0,
        })
    }
}

impl<const N: usize> Controller<N> for StandardTsm<N> {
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
        let s = ed + self.beta.component_mul(&sig(&e, self.r));
        let gain = e.map(|v| v.abs().max(self.e_floor).powf(self.r - 1.0));
        let v =
            r.qdd - (self.beta * self.r).component_mul(&gain).component_mul(&ed) - self.switch.component_mul(&sign(&s));
        let kin = self.pose.kinematics(&self.robot, &m.q, &r.x)?;
        let jdqd = self.robot.jdot_qd(&kin, &m.qd);
        let tau = self.robot.inverse_dynamics_with(&kin, &jdqd, &v, &self.theta);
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
