//! Online tuning: the gains each law lets a running loop change, and the bounds a scenario
//! puts on them.
//!
//! A law declares its tunable gains ([`tunable_gains`]): diagonal gains (one value per joint)
//! whose change between two steps is safe to make, i.e. that enter the law only as a factor of
//! the current step's terms. The surfaces' exponents (`γ`, `ρ`), `β` (it sets the surface
//! itself), the adaptation rates and the model parameters are not tunable.
//!
//! | law | tunable gains |
//! | --- | --- |
//! | `pd` | `kp`, `kd` |
//! | `pid` | `kp`, `ki`, `kd` |
//! | `tsm` | `k1`, `k2` |
//! | `adaptive-tsm` | `k1`, `k2`, `k3`, `k4` |
//! | the others | none |
//!
//! A change is checked off the loop twice ([`TuningBounds::check`]): by the law's own
//! validation (the configuration with the new value must build, [`with_gain`]) and by the
//! scenario's `[tuning]` bounds ([`TuningSection`]: an allowed range per gain, a largest
//! step, a ramp time). The loop then only copies values: [`Tunable::gain_mut`] gives the
//! gain's per-joint vector to be written between two steps, without allocating.
//!
//! ```
//! use pkm_control::tunable::{build_tunable, with_gain, TuningSection};
//! use pkm_control::{ControllerConfig, Diag};
//! use pkm_model::{Robot, RobotDescription, Vector};
//!
//! let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
//! let config = ControllerConfig::default_for("tsm").unwrap();
//! let bounds = TuningSection::default().bounds::<4>(&config).unwrap();
//! // K1 = 1000 by default: the default range is [500, 2000], the largest step 250
//! let k1 = bounds.check(&config, &robot, "k1", &Diag::Scalar(1200.0)).unwrap();
//! assert_eq!(k1.value, Vector::<4>::repeat(1200.0));
//! assert!(bounds.check(&config, &robot, "k1", &Diag::Scalar(1300.0)).is_err()); // a step of 300
//! assert!(bounds.check(&config, &robot, "gamma", &Diag::Scalar(1.5)).is_err()); // not tunable
//! let mut ctrl = build_tunable(&config, &robot, 1e-4).unwrap();
//! *ctrl.gain_mut(0).unwrap() = k1.value;
//! # let _ = with_gain(&config, "k1", &Diag::Scalar(1200.0));
//! ```

use std::collections::BTreeMap;

use pkm_model::{Robot, Vector};
use serde::{Deserialize, Serialize};

use crate::{build, AdaptiveTsm, ConfigError, Controller, ControllerConfig, Diag, NonsingularTsm, Pd, Pid, Snapshot};

/// The tunable gains of a law, by configuration name (none for an unknown name).
pub fn tunable_gains(law: &str) -> &'static [&'static str] {
    match law {
        "pd" => &["kp", "kd"],
        "pid" => &["kp", "ki", "kd"],
        "tsm" => &["k1", "k2"],
        "adaptive-tsm" => &["k1", "k2", "k3", "k4"],
        _ => &[],
    }
}

/// A controller whose declared gains can be set between two steps.
pub trait Tunable<const N: usize> {
    /// The tunable gains, in index order (as [`tunable_gains`] of the law).
    fn tunable(&self) -> &'static [&'static str];

    /// The per-joint values of tunable gain `index`, to read or write between two steps
    /// (allocation-free; the value written must have been checked: [`TuningBounds::check`]).
    fn gain_mut(&mut self, index: usize) -> Option<&mut Vector<N>>;
}

/// A [`Controller`] that is also [`Tunable`] (every type that is both).
pub trait TunableController<const N: usize>: Controller<N> + Tunable<N> {}

impl<const N: usize, T: Controller<N> + Tunable<N>> TunableController<N> for T {}

macro_rules! tunable_law {
    ($($ty:ident = $law:literal),* $(,)?) => {
        $(
            impl<const N: usize> Tunable<N> for $ty<N> {
                fn tunable(&self) -> &'static [&'static str] {
                    tunable_gains($law)
                }
                fn gain_mut(&mut self, index: usize) -> Option<&mut Vector<N>> {
                    let name = *tunable_gains($law).get(index)?;
                    self.tunable_mut(name)
                }
            }
        )*
    };
}

tunable_law!(
    Pd = "pd",
    Pid = "pid",
    NonsingularTsm = "tsm",
    AdaptiveTsm = "adaptive-tsm"
);

/// A law without tunable gains, as a [`TunableController`] with none.
struct Fixed<const N: usize>(Box<dyn Controller<N>>);

impl<const N: usize> Controller<N> for Fixed<N> {
    fn law(&self) -> &'static str {
        self.0.law()
    }
    #[inline]
    fn step(
        &mut self,
        t: f64,
        measured: &crate::JointState<N>,
        reference: &crate::Reference<N>,
        torque: &mut Vector<N>,
    ) -> Result<(), crate::ControlError> {
        self.0.step(t, measured, reference, torque)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
    fn snapshot(&self) -> Snapshot<N> {
        self.0.snapshot()
    }
    fn restore(&mut self, snapshot: &Snapshot<N>) -> Result<(), crate::ControlError> {
        self.0.restore(snapshot)
    }
    fn estimates(&self) -> Option<pkm_model::Theta> {
        self.0.estimates()
    }
    fn sliding_variable(&self) -> Option<Vector<N>> {
        self.0.sliding_variable()
    }
}

impl<const N: usize> Tunable<N> for Fixed<N> {
    fn tunable(&self) -> &'static [&'static str] {
        &[]
    }
    fn gain_mut(&mut self, _index: usize) -> Option<&mut Vector<N>> {
        None
    }
}

/// The factory [`build`], as a [`TunableController`] (a law without tunable gains has none).
pub fn build_tunable<const N: usize>(
    config: &ControllerConfig,
    robot: &Robot<N>,
    ts: f64,
) -> Result<Box<dyn TunableController<N>>, ConfigError> {
    // the same checks as `build`, whichever law
    let plain = build(config, robot, ts)?;
    Ok(match config {
        ControllerConfig::Pd(g) => Box::new(Pd::new(robot, g)?),
        ControllerConfig::Pid(g) => Box::new(Pid::new(robot, g, ts)?),
        ControllerConfig::Tsm(g) => Box::new(NonsingularTsm::new(robot, g)?),
        ControllerConfig::AdaptiveTsm(g) => Box::new(AdaptiveTsm::new(robot, g, ts)?),
        _ => Box::new(Fixed(plain)),
    })
}

/// `config` with its gain `gain` set to `value`, checked by the law's own validation of a
/// configuration (serde's types, then [`ControllerConfig::validate`] on `robot`).
pub fn with_gain(config: &ControllerConfig, gain: &str, value: &Diag) -> Result<ControllerConfig, ConfigError> {
    let invalid = |allowed: String| ConfigError::Invalid {
        field: gain.to_string(),
        value: diag_text(value),
        allowed,
    };
    let mut v = serde_json::to_value(config).map_err(|e| invalid(e.to_string()))?;
    let obj = v
        .as_object_mut()
        .ok_or_else(|| invalid("a gain of the controller".into()))?;
    if gain == "controller" || !obj.contains_key(gain) {
        return Err(invalid(format!("a gain of `{}`", config.law())));
    }
    obj.insert(
        gain.to_string(),
        serde_json::to_value(value).map_err(|e| invalid(e.to_string()))?,
    );
    serde_json::from_value(v).map_err(|e| invalid(e.to_string()))
}

fn diag_text(d: &Diag) -> String {
    match d {
        Diag::Scalar(x) => format!("{x}"),
        Diag::PerJoint(v) => format!("{v:?}"),
    }
}

/// The default ramp time (s) of an accepted change.
pub const DEFAULT_RAMP_S: f64 = 0.1;
/// The longest ramp time allowed (s).
pub const MAX_RAMP_S: f64 = 10.0;

/// The bounds of one tunable gain in a scenario's `[tuning.gains]` (each entry applies to
/// every joint; a missing one takes its default from the gain's starting value `g₀` of each
/// joint: `min = g₀ / 2`, `max = 2 g₀`, `max_step = g₀ / 4`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GainBounds {
    /// Smallest value allowed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// Largest value allowed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    /// Largest change of one request, from the gain's current value (per joint).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_step: Option<f64>,
}

/// A scenario's `[tuning]` section: what `pkm rt --tune` lets a client change.
///
/// ```toml
/// [tuning]
/// ramp_s = 0.05                                    # default 0.1 s
/// [tuning.gains]
/// k1 = { min = 500.0, max = 3000.0, max_step = 500.0 }
/// k2 = { max = 60.0 }                              # min and max_step: the defaults
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TuningSection {
    /// Time over which an accepted change is ramped, linearly, from the current value to the
    /// new one (s; 0 applies it at once; default [`DEFAULT_RAMP_S`], at most [`MAX_RAMP_S`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ramp_s: Option<f64>,
    /// Bounds per gain name.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub gains: BTreeMap<String, GainBounds>,
}

fn bad(field: String, value: impl std::fmt::Display, allowed: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field,
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

impl TuningSection {
    /// Whether nothing is set (the section is then not written).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The checks that need no controller: a ramp in `[0, 10]` s, finite bounds with
    /// `min ≤ max`, a step `> 0`. Fields are named from the section (`ramp_s`,
    /// `gains.k1.min`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if let Some(r) = self.ramp_s {
            if !(r.is_finite() && (0.0..=MAX_RAMP_S).contains(&r)) {
                return Err(bad("ramp_s".into(), r, format!("0 to {MAX_RAMP_S} s")));
            }
        }
        for (name, b) in &self.gains {
            for (k, v) in [("min", b.min), ("max", b.max)] {
                if let Some(v) = v {
                    if !v.is_finite() {
                        return Err(bad(format!("gains.{name}.{k}"), v, "a finite value"));
                    }
                }
            }
            if let (Some(lo), Some(hi)) = (b.min, b.max) {
                if lo > hi {
                    return Err(bad(format!("gains.{name}.max"), hi, format!("≥ min = {lo}")));
                }
            }
            if let Some(s) = b.max_step {
                if !(s.is_finite() && s > 0.0) {
                    return Err(bad(format!("gains.{name}.max_step"), s, "a finite value > 0"));
                }
            }
        }
        Ok(())
    }

    /// The bounds for `config`'s law: every gain named must be tunable in it, and its
    /// starting value must lie within its range. Fields are named from the section.
    pub fn bounds<const N: usize>(&self, config: &ControllerConfig) -> Result<TuningBounds<N>, ConfigError> {
        self.validate()?;
        let law = config.law();
        let names = tunable_gains(law);
        if let Some(other) = self.gains.keys().find(|k| !names.contains(&k.as_str())) {
            return Err(bad(
                format!("gains.{other}"),
                format!("`{other}`"),
                if names.is_empty() {
                    format!("no gain: `{law}` has no tunable gain")
                } else {
                    format!("a tunable gain of `{law}`: {}", names.join(", "))
                },
            ));
        }
        let v = serde_json::to_value(config).unwrap_or_default();
        let mut gains = Vec::with_capacity(names.len());
        for name in names {
            let diag: Diag = serde_json::from_value(v[*name].clone())
                .map_err(|e| bad(format!("controller.{name}"), &v[*name], e.to_string()))?;
            let start: Vector<N> = diag.to_vector(name, crate::gains::Bound::NonNegative)?;
            let b = self.gains.get(*name).cloned().unwrap_or_default();
            let min = b.min.map_or(start / 2.0, Vector::<N>::repeat);
            let max = b.max.map_or(start * 2.0, Vector::<N>::repeat);
            let max_step = b.max_step.map_or(start / 4.0, Vector::<N>::repeat);
            for j in 0..N {
                if start[j] < min[j] || start[j] > max[j] {
                    return Err(bad(
                        format!("gains.{name}"),
                        format!("starting value {} at joint {}", start[j], j + 1),
                        format!("a range [{}, {}] that holds the starting value", min[j], max[j]),
                    ));
                }
            }
            gains.push(GainRange {
                name,
                start,
                min,
                max,
                max_step,
            });
        }
        Ok(TuningBounds {
            law,
            ramp_s: self.ramp_s.unwrap_or(DEFAULT_RAMP_S),
            gains,
        })
    }
}

/// The resolved bounds of one tunable gain (per joint).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GainRange<const N: usize> {
    /// The gain.
    pub name: &'static str,
    /// Its starting value.
    pub start: Vector<N>,
    /// Smallest value allowed.
    pub min: Vector<N>,
    /// Largest value allowed.
    pub max: Vector<N>,
    /// Largest change of one request.
    pub max_step: Vector<N>,
}

/// The resolved `[tuning]` of a run: each tunable gain's range and step, the ramp.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TuningBounds<const N: usize> {
    /// The law.
    pub law: &'static str,
    /// The ramp time (s).
    pub ramp_s: f64,
    /// The tunable gains, in the law's index order.
    pub gains: Vec<GainRange<N>>,
}

/// An accepted change: which gain, its new per-joint value, and the configuration holding it.
#[derive(Clone, Debug, PartialEq)]
pub struct Accepted<const N: usize> {
    /// The gain's index among the law's tunable gains.
    pub index: usize,
    /// The new value.
    pub value: Vector<N>,
    /// The configuration with the new value (checked by the law).
    pub config: ControllerConfig,
}

impl<const N: usize> TuningBounds<N> {
    /// Checks setting `gain` of `current` (the configuration in force) to `value`: a tunable
    /// gain of the law, accepted by the law's validation, within the range, and no farther
    /// than the largest step from the current value. The error says why, in the gain's terms.
    pub fn check(
        &self,
        current: &ControllerConfig,
        robot: &Robot<N>,
        gain: &str,
        value: &Diag,
    ) -> Result<Accepted<N>, ConfigError> {
        let Some(index) = self.gains.iter().position(|g| g.name == gain) else {
            let names: Vec<&str> = self.gains.iter().map(|g| g.name).collect();
            return Err(bad(
                gain.to_string(),
                diag_text(value),
                if names.is_empty() {
                    format!("no gain: `{}` has no tunable gain", self.law)
                } else {
                    format!("a tunable gain of `{}`: {}", self.law, names.join(", "))
                },
            ));
        };
        let config = with_gain(current, gain, value)?;
        config.validate(robot)?;
        let r = &self.gains[index];
        let new: Vector<N> = value.to_vector(gain, crate::gains::Bound::NonNegative)?;
        let old: Vector<N> = serde_json::to_value(current)
            .ok()
            .and_then(|v| serde_json::from_value::<Diag>(v[gain].clone()).ok())
            .and_then(|d| d.to_vector::<N>(gain, crate::gains::Bound::NonNegative).ok())
            .unwrap_or(r.start);
        for j in 0..N {
            let at = if N > 1 {
                format!(" at joint {}", j + 1)
            } else {
                String::new()
            };
            if new[j] < r.min[j] || new[j] > r.max[j] {
                return Err(bad(
                    gain.to_string(),
                    format!("{}{at}", new[j]),
                    format!("{} to {} (the scenario's [tuning] range)", r.min[j], r.max[j]),
                ));
            }
            if (new[j] - old[j]).abs() > r.max_step[j] {
                return Err(bad(
                    gain.to_string(),
                    format!("{}{at}, a step of {} from {}", new[j], (new[j] - old[j]).abs(), old[j]),
                    format!("a step of at most {} (the scenario's [tuning] max_step)", r.max_step[j]),
                ));
            }
        }
        Ok(Accepted {
            index,
            value: new,
            config,
        })
    }
}
