//! Adaptive terminal sliding mode control (paper eq 21-22) — the paper's contribution.
//!
//! ```text
//! s = e + β sig(ė)^γ                                                      (eq 17)
//! Γ = Y(q_d, q̇_d, q̈_d) Θ̂ − K1 s − K2 sig(s)^ρ                           (eq 21)
//! dΘ̂/dt = −Ξ Y(q_d, q̇_d, q̈_d)ᵀ (K3 s + K4 sig(s)^ρ)                      (eq 22)
//! ```
//!
//! The regressor runs on the **desired** trajectory only, so it can be computed ahead of time
//! (pass it in [`Reference::yd`](crate::Reference)); when it is absent the law computes
//! `Y_d` itself from `(q_d, X_d, q̇_d, q̈_d)` — kinematics at the desired pose, no forward model.
//!
//! **Discrete-time update** (part of the law as implemented): at sample `k`, the torque uses
//! the current estimate, then the estimate is advanced by explicit Euler and projected:
//!
//! ```text
//! Γ_k = Y_d,k Θ̂_k − K1 s_k − K2 sig(s_k)^ρ
//! Θ̂_{k+1} = Π[ Θ̂_k − T_s Ξ Y_d,kᵀ (K3 s_k + K4 sig(s_k)^ρ) ]
//! ```
//!
//! `Π` clamps each adapted entry to its optional bounds `[lower, upper]` (none by default).
//! Only the parameters with a rate in `Ξ` adapt; the others stay at their nominal values.
//! Paper's choice (Table II, and the defaults): `m_p` and `I_a` adapt from zero with
//! `Ξ = diag(1.5, 0.015)`.

use pkm_model::{Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

use crate::gains::{keys, Adaptation, Bound, Diag, ParamMap};
use crate::tsm::Surface;
use crate::{
    check_inputs, check_snapshot, emit, ConfigError, ControlError, Controller, JointState, Reference, Snapshot,
};

/// Gains of the adaptive TSM (defaults: the paper's Table II).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptiveTsmGains {
    /// `β > 0` of the surface `s = e + β sig(ė)^γ`; Table II: 0.004.
    #[serde(deserialize_with = "keys::beta")]
    pub beta: Diag,
    /// `γ ∈ (1, 2)`; Table II: 1.25.
    #[serde(deserialize_with = "keys::gamma")]
    pub gamma: f64,
    /// `ρ ∈ (0, 1)`; Table II: 0.75.
    #[serde(deserialize_with = "keys::rho")]
    pub rho: f64,
    /// `K1` (N·m/rad); Table II: 1000.
    #[serde(deserialize_with = "keys::k1")]
    pub k1: Diag,
    /// `K2` (N·m/rad^ρ); Table II: 35.
    #[serde(deserialize_with = "keys::k2")]
    pub k2: Diag,
    /// `K3` (N·m/rad) in the adaptation law; Table II: 20.
    #[serde(deserialize_with = "keys::k3")]
    pub k3: Diag,
    /// `K4` (N·m/rad^ρ) in the adaptation law; Table II: 1.
    #[serde(deserialize_with = "keys::k4")]
    pub k4: Diag,
    /// `Ξ`, the adaptation rate per parameter; the adapted subset is the parameters listed.
    /// Table II: `m_p = 1.5`, `I_a = 0.015`.
    #[serde(deserialize_with = "keys::xi")]
    pub xi: ParamMap<f64>,
    /// Initial estimates `Θ̂(0)`; default 0 for adapted parameters (the paper's experiments).
    #[serde(deserialize_with = "keys::initial")]
    pub initial: ParamMap<f64>,
    /// Optional projection bounds `[lower, upper]` per parameter.
    #[serde(deserialize_with = "keys::bounds")]
    pub bounds: ParamMap<[f64; 2]>,
}

impl Default for AdaptiveTsmGains {
    fn default() -> Self {
        Self {
            beta: Diag::Scalar(0.004),
            gamma: 1.25,
            rho: 0.75,
            k1: Diag::Scalar(1000.0),
            k2: Diag::Scalar(35.0),
            k3: Diag::Scalar(20.0),
            k4: Diag::Scalar(1.0),
            xi: ParamMap {
                m_p: Some(1.5),
                i_a: Some(0.015),
                ..Default::default()
            },
            initial: ParamMap::default(),
            bounds: ParamMap::default(),
        }
    }
}

/// The adaptive TSM law.
#[derive(Clone, Debug)]
pub struct AdaptiveTsm<const N: usize> {
    robot: Robot<N>,
    surf: Surface<N>,
    k3: Vector<N>,
    k4: Vector<N>,
    adapt: Adaptation,
    theta: Theta,
    ts: f64,
    s: Vector<N>,
    steps: u64,
}

impl<const N: usize> AdaptiveTsm<N> {
    /// The tunable gain `name` ([`crate::tunable`]), to be set between two steps.
    pub(crate) fn tunable_mut(&mut self, name: &str) -> Option<&mut Vector<N>> {
        match name {
            "k1" => Some(&mut self.surf.k1),
            "k2" => Some(&mut self.surf.k2),
            "k3" => Some(&mut self.k3),
            "k4" => Some(&mut self.k4),
            _ => None,
        }
    }

    /// Validates the gains and builds the law for sample time `ts` (s).
    pub fn new(robot: &Robot<N>, g: &AdaptiveTsmGains, ts: f64) -> Result<Self, ConfigError> {
        let surf = Surface::new(&g.beta, g.gamma, g.rho, &g.k1, &g.k2)?;
        let adapt = Adaptation::from_maps(Self::LAW, "xi", &g.xi, &g.initial, &g.bounds, &robot.theta_nominal)?;
        Ok(Self {
            robot: robot.clone(),
            surf,
            k3: g.k3.to_vector("k3", Bound::Positive)?,
            k4: g.k4.to_vector("k4", Bound::Positive)?,
            theta: adapt.initial,
            adapt,
            ts,
            s: Vector::<N>::zeros(),
            steps: 0,
        })
    }

    /// Which parameters adapt (Θ order).
    pub fn adapted(&self) -> [bool; 4] {
        [0, 1, 2, 3].map(|j| self.adapt.rate[j] != 0.0)
    }
}

impl<const N: usize> Controller<N> for AdaptiveTsm<N> {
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
        let yd = match &r.yd {
            Some(y) => *y,
            None => {
                let kin = self.robot.kinematics(&r.q, &r.x);
                let jdqd = self.robot.jdot_qd(&kin, &r.qd);
                self.robot.regressor_with(&kin, &jdqd, &r.qdd)
            }
        };
        let e = m.q - r.q;
        let ed = m.qd - r.qd;
        let s = self.surf.s(&e, &ed);
        let ss = self.surf.sig_s(&s);
        let tau = yd * self.theta - self.surf.k1.component_mul(&s) - self.surf.k2.component_mul(&ss);
        emit(Self::LAW, tau, torque)?;
        let w = self.k3.component_mul(&s) + self.k4.component_mul(&ss);
        let delta = -(yd.tr_mul(&w)).component_mul(&self.adapt.rate) * self.ts;
        self.adapt.update(&mut self.theta, &delta);
        self.s = s;
        self.steps += 1;
        Ok(())
    }

    fn reset(&mut self) {
        self.theta = self.adapt.initial;
        self.s = Vector::<N>::zeros();
        self.steps = 0;
    }

    fn snapshot(&self) -> Snapshot<N> {
        Snapshot {
            law: Self::LAW,
            steps: self.steps,
            integral: Vector::<N>::zeros(),
            theta: self.theta,
            x_guess: None,
            warm_start: None,
        }
    }

    fn restore(&mut self, s: &Snapshot<N>) -> Result<(), ControlError> {
        check_snapshot(Self::LAW, s)?;
        self.theta = s.theta;
        self.steps = s.steps;
        Ok(())
    }

    fn estimates(&self) -> Option<Theta> {
        Some(self.theta)
    }

    fn sliding_variable(&self) -> Option<Vector<N>> {
        Some(self.s)
    }
}
