//! # pkm-control
//!
//! Joint-space controllers for Delta-like parallel robots, written for a sampled loop at
//! 10 kHz: every [`Controller::step`] works on fixed-size values and allocates nothing.
//!
//! The paper's family (docs/controllers.md; the paper's reference in docs/paper.md):
//!
//! | name in configs | law | module |
//! |---|---|---|
//! | `standard-tsm` | standard terminal sliding mode, eq 14-16 | [`standard_tsm`] |
//! | `tsm` | non-singular continuous TSM, eq 17-20 (the experiments' "TSM") | [`tsm`] |
//! | `adaptive-tsm` | adaptive TSM on the desired trajectory, eq 21-22 | [`adaptive_tsm`] |
//!
//! and the baselines: `pd`, `pid` ([`pd`], [`pid`]), `computed-torque`
//! ([`computed_torque`]), `augmented-pd` ([`augmented_pd`]), `slotine-li` ([`slotine_li`]).
//! Each module is named after its law (`-` written `_`).
//!
//! A [`ControllerConfig`] (serde, `controller = "adaptive-tsm"` plus its gains) feeds the
//! factory [`build`]; the [`Controller`] trait is public for users' own laws. The laws' names
//! (written only there), their lists ([`LAW_NAMES`], [`ADAPTIVE_LAWS`]), each controller's
//! `LAW` constant, their default gains and the factory all come from one table (the `laws!`
//! invocation in this file): a new law is its module plus one row there, and a row in
//! docs/controllers.md for each of its gains (a test checks that every gain has one and words in
//! [`gains::meaning`]).
//!
//! ```
//! use pkm_control::{build, Controller, ControllerConfig, JointState, Reference};
//! use pkm_model::{Robot, RobotDescription, Vector};
//!
//! let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
//! let mut ctrl = build(&ControllerConfig::default_for("adaptive-tsm").unwrap(), &robot, 1e-4).unwrap();
//! let x_d = robot.home;
//! let q_d = robot.ik(&x_d).unwrap();
//! let reference = Reference::at_rest(q_d, x_d);
//! let measured = JointState { q: q_d + Vector::<4>::repeat(1e-3), qd: Vector::<4>::zeros() };
//! let mut torque = Vector::<4>::zeros();
//! ctrl.step(0.0, &measured, &reference, &mut torque).unwrap();
//! assert!(torque.iter().all(|t| t.is_finite()));
//! ```
#![deny(missing_docs)]

pub mod adaptive_tsm;
pub mod augmented_pd;
pub mod computed_torque;
pub mod filter;
pub mod gains;
mod measured;
pub mod pd;
pub mod pid;
pub mod slotine_li;
pub mod standard_tsm;
pub mod tsm;
pub mod tunable;

/// The non-singular TSM under its former module name; the module is now [`tsm`], after the
/// law's configuration name `"tsm"`.
#[deprecated(note = "the non-singular TSM's module is now `pkm_control::tsm`")]
pub mod ntsm {
    pub use crate::tsm::{NonsingularTsm, TsmGains};
}

use pkm_model::{KinematicsError, Regressor, Robot, Theta, Vector};
use serde::{Deserialize, Serialize};

pub use adaptive_tsm::{AdaptiveTsm, AdaptiveTsmGains};
pub use augmented_pd::{AugmentedPd, AugmentedPdGains};
pub use computed_torque::{ComputedTorque, ComputedTorqueGains};
pub use gains::{Diag, ParamMap};
pub use pd::{Pd, PdGains};
pub use pid::{Pid, PidGains};
pub use slotine_li::{SlotineLi, SlotineLiGains};
pub use standard_tsm::{StandardTsm, StandardTsmGains};
pub use tsm::{NonsingularTsm, TsmGains};
pub use tunable::{build_tunable, Tunable, TunableController, TuningSection};

/// The measured joint state handed to a controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointState<const N: usize> {
    /// Measured joint positions (rad).
    pub q: Vector<N>,
    /// Estimated joint velocities (rad/s).
    pub qd: Vector<N>,
}

/// One sample of the reference trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference<const N: usize> {
    /// Desired joint positions `q_d` (rad).
    pub q: Vector<N>,
    /// Desired joint velocities `q̇_d` (rad/s).
    pub qd: Vector<N>,
    /// Desired joint accelerations `q̈_d` (rad/s²).
    pub qdd: Vector<N>,
    /// Desired pose `X_d` (consistent with `q_d`), used by laws that evaluate the model on
    /// the desired trajectory and as the first guess of the forward model.
    pub x: Vector<N>,
    /// `Y(q_d, q̇_d, q̈_d)` precomputed off-line, if available (adaptive TSM uses it).
    pub yd: Option<Regressor<N>>,
}

impl<const N: usize> Reference<N> {
    /// A reference holding still at `(q_d, X_d)`.
    pub fn at_rest(q: Vector<N>, x: Vector<N>) -> Self {
        Self {
            q,
            qd: Vector::<N>::zeros(),
            qdd: Vector::<N>::zeros(),
            x,
            yd: None,
        }
    }
}

/// Errors of a control step. `Copy`, so a real-time loop can carry it without allocating.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// An input was NaN or infinite.
    #[error("non-finite input: {what}")]
    NonFiniteInput {
        /// Which input.
        what: &'static str,
    },
    /// The law produced a non-finite torque (the command was not written).
    #[error("non-finite torque computed by {law}")]
    NonFiniteOutput {
        /// The law.
        law: &'static str,
    },
    /// The model could not be evaluated at the measured state (forward model failure).
    #[error("model evaluation failed: {0}")]
    Kinematics(#[from] KinematicsError),
    /// A snapshot from another law was given to `restore`.
    #[error("snapshot of `{found}` cannot be restored into `{expected}`")]
    WrongSnapshot {
        /// This controller's law.
        expected: &'static str,
        /// The snapshot's law.
        found: &'static str,
    },
}

/// A configuration error: names the field, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A gain is outside its allowed range.
    #[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
    Invalid {
        /// Field name (dotted for nested values, `[i]` for a joint).
        field: String,
        /// The value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The TOML text of a configuration is not one (a syntax error, an unknown law, a gain of
    /// the wrong type): its line within the text when known, and the parser's words.
    #[error("controller configuration{}: {message}", line.map(|l| format!(" (line {l})")).unwrap_or_default())]
    Toml {
        /// 1-based line of the text where the error is, when the parser knows it.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// An unknown controller name.
    #[error("unknown controller `{name}` (allowed: {allowed})")]
    UnknownLaw {
        /// The name given.
        name: String,
        /// Known names.
        allowed: &'static str,
    },
}

/// The internal state of a controller, for pause / inspect / resume.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snapshot<const N: usize> {
    /// The law that produced it.
    pub law: &'static str,
    /// Steps taken since the last reset.
    pub steps: u64,
    /// Integrator state (PID), zero otherwise.
    pub integral: Vector<N>,
    /// Adaptive estimates Θ̂ (adaptive laws), the fixed Θ otherwise.
    pub theta: Theta,
    /// Last forward-model solution at the measured state (warm start), if any.
    pub x_guess: Option<Vector<N>>,
    /// The full kinematic state behind the warm start (so a restored run is bit-identical).
    pub warm_start: Option<pkm_model::KinState<N>>,
}

/// A joint-space control law for a sampled loop.
///
/// The runner owns time, I/O and safety; a controller only maps a measurement and a reference
/// to a torque. Implementations must not allocate in [`Controller::step`].
pub trait Controller<const N: usize>: Send {
    /// The law's configuration name (`"adaptive-tsm"`, …).
    fn law(&self) -> &'static str;

    /// Computes the torque command for sample time `t` (s). On error `torque` is left as it
    /// was and the caller decides (the simulator and the real-time runner stop safely).
    fn step(
        &mut self,
        t: f64,
        measured: &JointState<N>,
        reference: &Reference<N>,
        torque: &mut Vector<N>,
    ) -> Result<(), ControlError>;

    /// Back to the initial state (integrators cleared, estimates at their initial values).
    fn reset(&mut self);

    /// The internal state.
    fn snapshot(&self) -> Snapshot<N>;

    /// Restores a state taken by [`Controller::snapshot`] of the same law.
    fn restore(&mut self, snapshot: &Snapshot<N>) -> Result<(), ControlError>;

    /// Current parameter estimates, for adaptive laws.
    fn estimates(&self) -> Option<Theta> {
        None
    }

    /// The last sliding variable `s`, for laws that have one.
    fn sliding_variable(&self) -> Option<Vector<N>> {
        None
    }
}

/// The one table of the laws: for each, its variant in [`ControllerConfig`], its gains type,
/// its controller type, its configuration name (written here only), whether it adapts Θ̂ and
/// how the factory builds it. Everything else — the serde names, [`LAW_NAMES`],
/// [`ADAPTIVE_LAWS`], each controller's `LAW` constant, [`ControllerConfig::law`],
/// [`ControllerConfig::is_adaptive`], [`ControllerConfig::default_for`], [`build`] — is
/// generated from it.
macro_rules! laws {
    ($( $(#[$doc:meta])* $variant:ident($gains:ty) => $ctrl:ident = $name:literal, adaptive: $adaptive:literal, |$r:ident, $g:ident, $ts:ident| $make:expr; )*) => {
        /// All laws with their gains; the serde form used in scenario files:
        /// `controller = "adaptive-tsm"` followed by the law's gain fields (all optional, defaults
        /// from the paper's Table II where it applies).
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "controller")]
        pub enum ControllerConfig {
            $( $(#[$doc])* #[serde(rename = $name)] $variant($gains), )*
        }

        /// The configuration names of the laws, in a fixed order.
        pub const LAW_NAMES: [&str; [$($name),*].len()] = [$($name),*];

        /// The configuration names of the laws that adapt estimates Θ̂ (their runs record
        /// them), in [`LAW_NAMES`]' order.
        pub const ADAPTIVE_LAWS: [&str; 0 $(+ $adaptive as usize)*] = {
            let all = [$(($name, $adaptive)),*];
            let mut out = [""; 0 $(+ $adaptive as usize)*];
            let (mut i, mut k) = (0, 0);
            while i < all.len() {
                if all[i].1 {
                    out[k] = all[i].0;
                    k += 1;
                }
                i += 1;
            }
            out
        };

        $(
            impl<const N: usize> $ctrl<N> {
                /// The law's configuration name, from the law table.
                pub const LAW: &'static str = $name;
            }
        )*

        impl ControllerConfig {
            /// The law's configuration name.
            pub fn law(&self) -> &'static str {
                match self {
                    $( Self::$variant(_) => $name, )*
                }
            }

            /// Whether the law adapts estimates Θ̂ (its runs record them).
            pub fn is_adaptive(&self) -> bool {
                match self {
                    $( Self::$variant(_) => $adaptive, )*
                }
            }

            /// The default gains of a law, by configuration name.
            pub fn default_for(name: &str) -> Result<Self, ConfigError> {
                match name {
                    $( $name => Ok(Self::$variant(<$gains>::default())), )*
                    other => Err(ConfigError::UnknownLaw {
                        name: other.to_string(),
                        allowed: law_list(),
                    }),
                }
            }
        }

        /// The factory: a boxed controller for `robot`, sampled every `ts` seconds.
        pub fn build<const N: usize>(
            config: &ControllerConfig,
            robot: &Robot<N>,
            ts: f64,
        ) -> Result<Box<dyn Controller<N>>, ConfigError> {
            check_ts(ts)?;
            Ok(match config {
                $( ControllerConfig::$variant($g) => {
                    let ($r, $ts) = (robot, ts);
                    let _ = $ts;
                    Box::new($make?)
                } )*
            })
        }
    };
}

laws! {
    /// Proportional-derivative.
    Pd(PdGains) => Pd = "pd", adaptive: false, |r, g, ts| Pd::new(r, g);
    /// PID with anti-windup.
    Pid(PidGains) => Pid = "pid", adaptive: false, |r, g, ts| Pid::new(r, g, ts);
    /// Computed torque (inverse dynamics at the measured state).
    ComputedTorque(ComputedTorqueGains) => ComputedTorque = "computed-torque", adaptive: false, |r, g, ts| ComputedTorque::new(r, g);
    /// Augmented PD (feed-forward on the desired trajectory, model at the measured state).
    AugmentedPd(AugmentedPdGains) => AugmentedPd = "augmented-pd", adaptive: false, |r, g, ts| AugmentedPd::new(r, g);
    /// Slotine-Li adaptive.
    SlotineLi(SlotineLiGains) => SlotineLi = "slotine-li", adaptive: true, |r, g, ts| SlotineLi::new(r, g, ts);
    /// Standard TSM, eq 14-16.
    StandardTsm(StandardTsmGains) => StandardTsm = "standard-tsm", adaptive: false, |r, g, ts| StandardTsm::new(r, g);
    /// Non-singular continuous TSM, eq 17-20 (the experiments' "TSM").
    Tsm(TsmGains) => NonsingularTsm = "tsm", adaptive: false, |r, g, ts| NonsingularTsm::new(r, g);
    /// Adaptive TSM, eq 21-22.
    AdaptiveTsm(AdaptiveTsmGains) => AdaptiveTsm = "adaptive-tsm", adaptive: true, |r, g, ts| AdaptiveTsm::new(r, g, ts);
}

/// `LAW_NAMES` as one comma-separated list, for messages.
fn law_list() -> &'static str {
    static LIST: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| LAW_NAMES.join(", "));
    &LIST
}

impl ConfigError {
    /// The error as `(field, value, allowed)`, for an error located at a key of a file: the
    /// gain's field for a gain, `controller` for the law's name or a configuration that does
    /// not parse.
    pub fn into_parts(self) -> (String, String, String) {
        match self {
            Self::Invalid { field, value, allowed } => (field, value, allowed),
            Self::UnknownLaw { name, allowed } => ("controller".to_string(), name, allowed.to_string()),
            Self::Toml { message, .. } => (
                "controller".to_string(),
                message,
                "a controller configuration".to_string(),
            ),
        }
    }
}

impl ControllerConfig {
    /// A configuration from the TOML of a scenario's `[controllers.*]` table
    /// (`controller = "adaptive-tsm"` and the law's gains); the gains are not validated yet
    /// (see [`ControllerConfig::validate`]). With the `toml` feature.
    #[cfg(feature = "toml")]
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str::<Self>(text).map_err(|e| ConfigError::Toml {
            line: e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1),
            message: e.message().trim().to_string(),
        })
    }

    /// Validates the gains for an `N`-joint robot (what [`build`] checks first).
    pub fn validate<const N: usize>(&self, robot: &Robot<N>) -> Result<(), ConfigError> {
        build(self, robot, 1e-4).map(|_| ())
    }

    /// Which of Θ's parameters the law adapts (`Ξ` or `Γ_a` > 0), in Θ order; none for the
    /// laws that do not adapt.
    pub fn adapted(&self) -> [bool; 4] {
        let rates = match self {
            Self::AdaptiveTsm(g) => g.xi.as_array(),
            Self::SlotineLi(g) => g.gamma_a.as_array(),
            _ => return [false; 4],
        };
        rates.map(|v| v.is_some_and(|x| x > 0.0))
    }
}

fn check_ts(ts: f64) -> Result<(), ConfigError> {
    gains::check("sample_time", ts, gains::Bound::Positive).map(|_| ())
}

/// Checks that every entry of the inputs is finite.
///
/// The common case in one pass without a branch per entry: `x − x` is 0 for a finite `x` and
/// NaN for ±∞ and NaN, so the lanes' sums of these differences are finite exactly when every
/// input is (a sum of zeros cannot overflow). Only when they are not does the check look for
/// the input to name.
#[inline(always)]
#[allow(clippy::eq_op)] // `v - v` on purpose: 0 for a finite entry, NaN for ±∞ and NaN
pub(crate) fn check_inputs<const N: usize>(m: &JointState<N>, r: &Reference<N>) -> Result<(), ControlError> {
    let zero = |v: &Vector<N>| v - v;
    let mut acc = zero(&m.q) + zero(&m.qd) + zero(&r.q) + zero(&r.qd) + zero(&r.qdd) + zero(&r.x);
    if let Some(y) = &r.yd {
        for c in y.column_iter() {
            acc += c - c;
        }
    }
    if acc.iter().all(|x| x.is_finite()) {
        return Ok(());
    }
    name_non_finite_input(m, r)
}

/// The error of [`check_inputs`] when some input is not finite: which one.
#[cold]
#[inline(never)]
fn name_non_finite_input<const N: usize>(m: &JointState<N>, r: &Reference<N>) -> Result<(), ControlError> {
    let fin = |v: &Vector<N>| v.iter().all(|x| x.is_finite());
    if !fin(&m.q) {
        return Err(ControlError::NonFiniteInput { what: "measured q" });
    }
    if !fin(&m.qd) {
        return Err(ControlError::NonFiniteInput { what: "measured q̇" });
    }
    if !fin(&r.q) || !fin(&r.qd) || !fin(&r.qdd) || !fin(&r.x) {
        return Err(ControlError::NonFiniteInput { what: "reference" });
    }
    if let Some(y) = &r.yd {
        if !y.iter().all(|x| x.is_finite()) {
            return Err(ControlError::NonFiniteInput {
                what: "reference regressor Y_d",
            });
        }
    }
    Ok(())
}

/// Writes `tau` into `out` if finite.
#[inline(always)]
pub(crate) fn emit<const N: usize>(law: &'static str, tau: Vector<N>, out: &mut Vector<N>) -> Result<(), ControlError> {
    if tau.iter().all(|x| x.is_finite()) {
        *out = tau;
        Ok(())
    } else {
        Err(ControlError::NonFiniteOutput { law })
    }
}

/// Checks that a snapshot belongs to `law`.
pub(crate) fn check_snapshot<const N: usize>(law: &'static str, s: &Snapshot<N>) -> Result<(), ControlError> {
    if s.law == law {
        Ok(())
    } else {
        Err(ControlError::WrongSnapshot {
            expected: law,
            found: s.law,
        })
    }
}

#[cfg(test)]
mod input_check_tests {
    use super::{check_inputs, ControlError, JointState, Reference};
    use pkm_model::{Regressor, Vector};

    /// Every entry of every input, each of NaN, +∞ and −∞: the one-pass check refuses it and
    /// names the input; extreme finite values (the largest, the smallest subnormal, −0) pass.
    #[test]
    fn the_one_pass_check_refuses_every_non_finite_entry_and_names_its_input() {
        let m0 = JointState {
            q: Vector::<4>::new(0.1, -0.2, 0.3, -0.4),
            qd: Vector::<4>::new(f64::MAX, -f64::MAX, 5e-324, -0.0),
        };
        let r0 = Reference {
            q: Vector::<4>::repeat(1e300),
            qd: Vector::<4>::repeat(-1e-300),
            qdd: Vector::<4>::zeros(),
            x: Vector::<4>::new(0.0, 0.0, -0.5, 0.0),
            yd: Some(Regressor::<4>::from_fn(|i, j| (i * 4 + j) as f64 - 7.5)),
        };
        assert_eq!(check_inputs(&m0, &r0), Ok(()));
        assert_eq!(check_inputs(&m0, &Reference { yd: None, ..r0 }), Ok(()));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for i in 0..4 {
                for (field, what) in [
                    (0, "measured q"),
                    (1, "measured q̇"),
                    (2, "reference"),
                    (3, "reference"),
                    (4, "reference"),
                    (5, "reference"),
                ] {
                    let (mut m, mut r) = (m0, r0);
                    [&mut m.q, &mut m.qd, &mut r.q, &mut r.qd, &mut r.qdd, &mut r.x][field][i] = bad;
                    assert_eq!(
                        check_inputs(&m, &r),
                        Err(ControlError::NonFiniteInput { what }),
                        "{what}[{i}] = {bad}"
                    );
                }
                for j in 0..4 {
                    let mut r = r0;
                    if let Some(y) = r.yd.as_mut() {
                        y[(i, j)] = bad;
                    }
                    assert_eq!(
                        check_inputs(&m0, &r),
                        Err(ControlError::NonFiniteInput {
                            what: "reference regressor Y_d"
                        }),
                        "Y_d[{i}, {j}] = {bad}"
                    );
                }
            }
        }
    }
}
