//! Identification of the nominal model's parameters Θ (and, optionally, actuator friction)
//! from the regressor's signals.
//!
//! The model is the controllers' (docs/model.md §3) plus friction per actuator `i`:
//!
//! ```text
//! τ_i = [Y(q, q̇, q̈) Θ]_i + f_v,i q̇_i + f_c,i tanh(q̇_i / v_s)
//! ```
//!
//! linear in `(Θ, f_v, f_c)`. Stacking it over the samples (sample-major, joint-minor rows)
//! gives `A x = b`, solved by [`crate::lsq::solve`] in two steps: ordinary least squares,
//! then weighted least squares with each joint's rows weighted by the inverse of that joint's
//! residual standard deviation from the first step (the joints' torques differ in noise and
//! model error). The prior along undetermined directions is the robot description's nominal
//! Θ and zero friction. For a 3-leg robot the tool inertia `I_p` has no column (it does not
//! exist) and stays 0.
//!
//! The last `holdout` fraction of the samples (in time) is not used by the fit: the
//! identified model predicts its torques, and the prediction error (RMSE per joint) is the
//! cross-validation figure. The nominal model (no friction) predicts the same samples for
//! comparison.
//!
//! The nominal model's structure is fixed: the share ρ of the translating mass carried by
//! plate part B, and the forearms split in two point masses. A robot whose ρ differs (a
//! payload on part A changes it) or whose forearms' rotational inertia matters is fitted by
//! the Θ that best explains its torques in the least-squares sense, which differs from its
//! physical "equivalent" Θ (`pkm_model::Plant::equivalent_theta`) by a structural bias.

use nalgebra::{DMatrix, DVector};
use pkm_model::{Robot, Theta, Vector, PARAM_NAMES, PARAM_UNITS};
use serde::{Deserialize, Serialize};

use crate::lsq::NullDirection;
use crate::signals::Signals;
use crate::IdentError;

/// Which actuator friction is identified along with Θ.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum FrictionModel {
    /// None (Θ only).
    None,
    /// Viscous `f_v,i q̇_i` per actuator.
    Viscous,
    /// Viscous plus Coulomb `f_c,i tanh(q̇_i / v_s)` per actuator (the simulated robot's model, docs/model.md §4; the
    /// smoothing velocity `v_s` is [`crate::Preprocessing::coulomb_smoothing`], since the
    /// Coulomb regressor is formed and filtered with the signals).
    ViscousCoulomb,
}

/// Identification settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// Friction identified per actuator; default viscous + Coulomb.
    pub friction: FrictionModel,
    /// Fraction of the samples, at the end of the log, held out for cross-validation
    /// (0 to 0.9); default 0.25. With 0 every sample is fitted and nothing is validated.
    pub holdout: f64,
    /// Relative singular value (of the weighted, column-normalized regressor) at or below
    /// which a direction counts as not determined by the data; default 1e-4.
    pub rank_tol: f64,
    /// Weight each joint by the inverse of its residual standard deviation; default true.
    pub weighted: bool,
    /// Identify a constant torque offset per joint (`tau0_i`, N·m: a current sensor's or a
    /// drive's bias) along with the rest; default false. Without it, a fit with the offsets is
    /// still made to detect them ([`Identification::detected_offsets`]).
    pub offsets: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            friction: FrictionModel::ViscousCoulomb,
            holdout: 0.25,
            rank_tol: 1e-4,
            weighted: true,
            offsets: false,
        }
    }
}

impl Settings {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), IdentError> {
        let bad = |key, value: f64, allowed: &str| IdentError::Setting {
            key,
            value: value.to_string(),
            allowed: allowed.to_string(),
        };
        if !(self.holdout.is_finite() && (0.0..=0.9).contains(&self.holdout)) {
            return Err(bad("holdout", self.holdout, "a fraction from 0 to 0.9"));
        }
        if !(self.rank_tol.is_finite() && self.rank_tol > 0.0 && self.rank_tol < 1.0) {
            return Err(bad("rank_tol", self.rank_tol, "a value in the open interval (0, 1)"));
        }
        Ok(())
    }
}

/// The unknowns: Θ's entries that exist for the robot, then friction per joint.
#[derive(Clone, Debug, PartialEq)]
pub struct Columns {
    /// Name of each unknown (`m_p`, …, `f_v1`, `f_c1`, …).
    pub names: Vec<String>,
    /// Unit of each unknown.
    pub units: Vec<&'static str>,
    /// Column of each Θ entry, if identified.
    pub theta: [Option<usize>; 4],
    /// Column of each joint's viscous coefficient.
    pub viscous: Vec<usize>,
    /// Column of each joint's Coulomb level.
    pub coulomb: Vec<usize>,
    /// Column of each joint's torque offset, if identified.
    pub offsets: Vec<usize>,
}

impl Columns {
    /// The unknowns for an `dof`-joint robot and a friction model.
    pub fn new(dof: usize, friction: FrictionModel) -> Self {
        Self::with_offsets(dof, friction, false)
    }

    /// The unknowns for an `dof`-joint robot and a friction model, with a torque offset per
    /// joint (`tau0_1` …, last) if `offsets`.
    pub fn with_offsets(dof: usize, friction: FrictionModel, offsets: bool) -> Self {
        let mut c = Self {
            names: Vec::new(),
            units: Vec::new(),
            theta: [None; 4],
            viscous: Vec::new(),
            coulomb: Vec::new(),
            offsets: Vec::new(),
        };
        for j in 0..4 {
            if dof == 3 && j == 1 {
                continue;
            }
            c.theta[j] = Some(c.names.len());
            c.names.push(PARAM_NAMES[j].to_string());
            c.units.push(PARAM_UNITS[j]);
        }
        let (visc, coul) = match friction {
            FrictionModel::None => (false, false),
            FrictionModel::Viscous => (true, false),
            FrictionModel::ViscousCoulomb => (true, true),
        };
        for i in 1..=dof {
            if visc {
                c.viscous.push(c.names.len());
                c.names.push(format!("f_v{i}"));
                c.units.push("N·m·s/rad");
            }
            if coul {
                c.coulomb.push(c.names.len());
                c.names.push(format!("f_c{i}"));
                c.units.push("N·m");
            }
        }
        if offsets {
            for i in 1..=dof {
                c.offsets.push(c.names.len());
                c.names.push(format!("tau0_{i}"));
                c.units.push("N·m");
            }
        }
        c
    }

    /// Number of unknowns.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True without unknowns (never, Θ always has some).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}

/// The stacked regressor `A` (rows `k N + i`: sample `k`, joint `i`) and torques `b` of
/// the signals, for the unknowns of [`Columns::new`]. The pose of each sample comes from the
/// forward geometric model of the filtered positions, warm-started from the previous one.
pub fn regressor_matrix<const N: usize>(
    robot: &Robot<N>,
    sig: &Signals<N>,
    friction: FrictionModel,
) -> Result<(DMatrix<f64>, DVector<f64>), IdentError> {
    regressor_matrix_of(robot, sig, &Columns::new(N, friction))
}

/// [`regressor_matrix`] for any set of unknowns (a torque offset's column is 1 on its joint's
/// rows).
pub fn regressor_matrix_of<const N: usize>(
    robot: &Robot<N>,
    sig: &Signals<N>,
    cols: &Columns,
) -> Result<(DMatrix<f64>, DVector<f64>), IdentError> {
    let n = sig.len();
    let mut a = DMatrix::<f64>::zeros(n * N, cols.len());
    let mut b = DVector::<f64>::zeros(n * N);
    let mut prev: Option<pkm_model::KinState<N>> = None;
    for k in 0..n {
        let guess = match &prev {
            Some(kin) => robot.predict_pose(kin, &sig.q[k]),
            None => robot.fk_cold(&sig.q[k]).map(|s| s.x).unwrap_or(robot.home),
        };
        let kin = robot
            .fk_kinematics(&sig.q[k], &guess)
            .map_err(|source| IdentError::Kinematics {
                origin: sig.origin.clone(),
                line: sig.lines[k],
                t: sig.t[k],
                source,
            })?;
        prev = Some(kin);
        let y = robot.regressor(&kin, &sig.qd[k], &sig.qdd[k]);
        for i in 0..N {
            let r = k * N + i;
            for j in 0..4 {
                if let Some(c) = cols.theta[j] {
                    a[(r, c)] = y[(i, j)];
                }
            }
            let v = sig.qd[k][i];
            if let Some(&c) = cols.viscous.get(i) {
                a[(r, c)] = v;
            }
            if let Some(&c) = cols.coulomb.get(i) {
                a[(r, c)] = sig.coulomb[k][i];
            }
            if let Some(&c) = cols.offsets.get(i) {
                a[(r, c)] = 1.0;
            }
            b[r] = sig.tau[k][i];
        }
    }
    Ok((a, b))
}

/// One identified unknown.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Estimate {
    /// Name (`m_p`, `I_p`, `I_a`, `m_a_r_Ga`, `f_vI`, `f_cI`).
    pub name: String,
    /// Unit.
    pub unit: String,
    /// The estimate.
    pub value: f64,
    /// Its standard error (from the determined directions).
    pub std_error: f64,
    /// The prior kept along undetermined directions (nominal Θ, zero friction).
    pub prior: f64,
    /// Share of this unknown's axis the data leave undetermined (0 = fully determined).
    pub undetermined: f64,
    /// How much the log excites this unknown, in normalised units (see [`Excitation`]).
    pub excitation: Excitation,
    /// Whether the log determines this unknown: identifiable, excited, a standard error at
    /// most [`MAX_RELATIVE_STD_ERROR`] of the estimate, and a physical value.
    pub determined: bool,
    /// Why it is not determined (one phrase), `None` when it is.
    pub why_not: Option<String>,
}

/// How much a log excites an unknown, in normalised units: what the verdict "determined" and the
/// refusal of a log without excitation rest on.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Excitation {
    /// A parameter of Θ: the RMS torque its column carries at the robot description's value,
    /// relative to the RMS measured torque over the fitted samples (a share; at least
    /// [`MIN_EXCITATION`] to count as excited).
    Torque {
        /// The share.
        share: f64,
    },
    /// A friction coefficient of joint `i`: the share of the fitted samples where the joint
    /// moves faster than [`MOVING_SPEED`] (at least [`MIN_MOVING_SHARE`] to count as excited).
    Motion {
        /// The share.
        share: f64,
    },
    /// A torque offset: always excited (its column is 1).
    Constant,
}

impl Excitation {
    /// The share (1 for a constant).
    pub fn share(&self) -> f64 {
        match self {
            Excitation::Torque { share } | Excitation::Motion { share } => *share,
            Excitation::Constant => 1.0,
        }
    }
}

impl Excitation {
    /// Whether it is enough to determine the unknown.
    pub fn is_excited(&self) -> bool {
        match self {
            Excitation::Torque { share } => *share >= MIN_EXCITATION,
            Excitation::Motion { share } => *share >= MIN_MOVING_SHARE,
            Excitation::Constant => true,
        }
    }

    /// In words, e.g. "carries 0.012 % of the torque".
    pub fn describe(&self) -> String {
        match self {
            Excitation::Torque { share } => format!(
                "carries {} % of the torque",
                crate::digits::significant(100.0 * share, 2)
            ),
            Excitation::Motion { share } => format!(
                "the joint moves (faster than {MOVING_SPEED} rad/s) on {:.0} % of the samples",
                100.0 * share
            ),
            Excitation::Constant => "a constant".into(),
        }
    }
}

/// A parameter of Θ is excited when its column, at the robot description's value, carries at
/// least this share of the RMS measured torque (0.1 %).
pub const MIN_EXCITATION: f64 = 1e-3;
/// A joint counts as moving faster than this (rad/s).
pub const MOVING_SPEED: f64 = 0.01;
/// A joint's friction is excited when the joint moves on at least this share of the samples.
pub const MIN_MOVING_SHARE: f64 = 0.1;
/// An estimate whose standard error exceeds this share of its magnitude is not determined.
pub const MAX_RELATIVE_STD_ERROR: f64 = 0.5;
/// A torque offset is reported (detected) when it exceeds this many standard errors, these
/// corrected for the residuals' correlation (`√((1+r)/(1−r))`) …
pub const OFFSET_SIGMAS: f64 = 4.0;
/// … and this share of its joint's RMS torque.
pub const OFFSET_SHARE: f64 = 0.02;

impl Estimate {
    /// Whether the data determine this unknown's axis (less than 10 % of it undetermined):
    /// necessary, not sufficient, for [`Estimate::determined`].
    pub fn identifiable(&self) -> bool {
        self.undetermined < 0.1
    }

    /// The standard error relative to the estimate (%); infinite for a zero estimate.
    pub fn relative_std_error_percent(&self) -> f64 {
        if self.value == 0.0 {
            return if self.std_error == 0.0 { 0.0 } else { f64::INFINITY };
        }
        100.0 * self.std_error / self.value.abs()
    }

    /// Whether no physical robot can have this value (a mass or inertia ≤ 0, a negative
    /// friction coefficient or tool inertia, a negative `m_a r_Ga`).
    pub fn is_unphysical(&self) -> bool {
        match self.name.as_str() {
            "m_p" | "I_a" => !(self.value > 0.0),
            n if n.starts_with("tau0_") => false,
            _ => !(self.value >= 0.0),
        }
    }

    /// Sets [`Estimate::determined`] and [`Estimate::why_not`]; `zero_scale` is, for an unknown
    /// whose value may well be zero (a torque offset), the magnitude below which its standard
    /// error counts as small whatever the estimate.
    pub(crate) fn verdict(&mut self, zero_scale: f64) {
        let se_limit = MAX_RELATIVE_STD_ERROR * self.value.abs().max(zero_scale);
        self.why_not = if !self.identifiable() {
            Some(format!(
                "not identifiable from this log ({:.0} % of it along undetermined directions, kept at the nominal value there)",
                100.0 * self.undetermined
            ))
        } else if !self.excitation.is_excited() {
            Some(format!("not excited: {}", self.excitation.describe()))
        } else if !(self.std_error <= se_limit) {
            Some(format!(
                "standard error {:.0} % of the estimate (allowed: at most {:.0} %)",
                self.relative_std_error_percent(),
                100.0 * MAX_RELATIVE_STD_ERROR
            ))
        } else if self.is_unphysical() {
            Some("not physical".into())
        } else {
            None
        };
        self.determined = self.why_not.is_none();
    }
}

/// A torque offset the log shows although it was not identified: the fit with an offset per
/// joint found it significant. The estimates without it are biased.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectedOffset {
    /// The joint (1-based).
    pub joint: usize,
    /// The offset (N·m).
    pub value: f64,
    /// Its standard error (N·m), uncorrected for the residuals' correlation.
    pub std_error: f64,
    /// Its share of the joint's RMS torque.
    pub share: f64,
}

/// A direction of parameter space the log does not determine, in words.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Unidentifiable {
    /// `σ / σ_max` of the direction.
    pub ratio: f64,
    /// Its components in the unknowns' own units, the largest ±1 (only those above 1e-3).
    pub components: Vec<(String, f64)>,
}

impl Unidentifiable {
    pub(crate) fn new(d: &NullDirection, cols: &Columns) -> Self {
        Self {
            ratio: d.ratio,
            components: d
                .physical
                .iter()
                .enumerate()
                .filter(|(_, v)| v.abs() >= 1e-3)
                .map(|(j, v)| (cols.names[j].clone(), *v))
                .collect(),
        }
    }

    /// The direction as a signed combination, e.g. `I_p` or `m_p − 0.51 m_a_r_Ga`.
    pub fn describe(&self) -> String {
        let mut s = String::new();
        for (i, (name, v)) in self.components.iter().enumerate() {
            let mag = v.abs();
            let coef = if (mag - 1.0).abs() < 5e-4 {
                String::new()
            } else {
                format!("{mag:.3} ")
            };
            match (i, *v < 0.0) {
                (0, false) => s.push_str(&format!("{coef}{name}")),
                (0, true) => s.push_str(&format!("−{coef}{name}")),
                (_, false) => s.push_str(&format!(" + {coef}{name}")),
                (_, true) => s.push_str(&format!(" − {coef}{name}")),
            }
        }
        s
    }
}

/// Torque errors over a set of samples.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitStats {
    /// Number of samples.
    pub samples: usize,
    /// First time (s).
    pub t_start: f64,
    /// Last time (s).
    pub t_end: f64,
    /// RMSE per joint (N·m).
    pub rmse: Vec<f64>,
    /// RMS of the measured torque per joint (N·m).
    pub rms_torque: Vec<f64>,
    /// RMSE over all joints (N·m).
    pub rmse_all: f64,
    /// `rmse_all` relative to the RMS torque over all joints (%).
    pub relative_percent: f64,
}

impl FitStats {
    pub(crate) fn new<const N: usize>(t: &[f64], measured: &[Vector<N>], predicted: &[Vector<N>]) -> Self {
        let n = measured.len().max(1) as f64;
        let mut se = vec![0.0; N];
        let mut ss = vec![0.0; N];
        for (m, p) in measured.iter().zip(predicted) {
            for i in 0..N {
                se[i] += (m[i] - p[i]).powi(2);
                ss[i] += m[i] * m[i];
            }
        }
        let all_se: f64 = se.iter().sum();
        let all_ss: f64 = ss.iter().sum();
        Self {
            samples: measured.len(),
            t_start: t.first().copied().unwrap_or(f64::NAN),
            t_end: t.last().copied().unwrap_or(f64::NAN),
            rmse: se.iter().map(|v| (v / n).sqrt()).collect(),
            rms_torque: ss.iter().map(|v| (v / n).sqrt()).collect(),
            rmse_all: (all_se / (n * N as f64)).sqrt(),
            relative_percent: if all_ss > 0.0 {
                100.0 * (all_se / all_ss).sqrt()
            } else if all_se == 0.0 {
                0.0
            } else {
                f64::INFINITY
            },
        }
    }
}

/// Measured and predicted torques at every kept sample, for the fit plots.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FitSeries {
    /// Times (s).
    pub t: Vec<f64>,
    /// Measured (filtered, re-timed) torque per joint, `[joint][sample]`.
    pub measured: Vec<Vec<f64>>,
    /// Predicted by the identified model.
    pub identified: Vec<Vec<f64>>,
    /// Predicted by the nominal model (the robot description's Θ, no friction).
    pub nominal: Vec<Vec<f64>>,
    /// Index of the first held-out sample (= `t.len()` without hold-out).
    pub split: usize,
}

/// The outcome of an identification.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Identification {
    /// Number of joints.
    pub dof: usize,
    /// Every unknown, Θ's first.
    pub estimates: Vec<Estimate>,
    /// The identified Θ = (m_p, I_p, I_a, m_a_r_Ga), ready for the model-based laws (`tsm`'s
    /// `theta`); an entry without a column (I_p of a 3-leg robot) is the nominal value.
    pub theta: [f64; 4],
    /// The robot description's nominal Θ.
    pub theta_nominal: [f64; 4],
    /// The friction model.
    pub friction: FrictionModel,
    /// Viscous coefficients per joint (N·m·s/rad), if identified.
    pub viscous: Option<Vec<f64>>,
    /// Coulomb levels per joint (N·m), if identified.
    pub coulomb: Option<Vec<f64>>,
    /// Torque offsets per joint (N·m), if identified ([`Settings::offsets`]).
    pub offsets: Option<Vec<f64>>,
    /// Offsets not identified but significant in a fit with them: the estimates are biased
    /// (identify them with [`Settings::offsets`]). Empty when offsets are identified.
    pub detected_offsets: Vec<DetectedOffset>,
    /// Θ of the fit with an offset per joint, when offsets are not identified (how much they
    /// move the estimates).
    pub theta_with_offsets: Option<[f64; 4]>,
    /// The offsets of that fit (N·m).
    pub offsets_of_that_fit: Option<Vec<f64>>,
    /// The entries of Θ that the fit with offsets moves beyond four of their standard errors
    /// (inflated for the residuals' correlation) and 10 %: `(name, relative change)`. A log
    /// cannot tell a torque sensor's bias from what the model cannot represent (a payload on
    /// plate part A gives offsets too); the report says so.
    pub offset_sensitive: Vec<(String, f64)>,
    /// Whether Θ can be used by a model-based law: no Θ entry is unphysical and no undetected
    /// offset biases it ([`Identification::unusable_because`] says why not).
    pub usable: bool,
    /// Why Θ is not usable, one sentence each (empty when usable).
    pub unusable_because: Vec<String>,
    /// Condition number of the weighted, column-normalized regressor.
    pub condition_number: f64,
    /// Its singular values, descending, relative to the largest.
    pub singular_values: Vec<f64>,
    /// Number of determined directions.
    pub rank: usize,
    /// The settings' rank tolerance.
    pub rank_tol: f64,
    /// The directions the log does not determine (kept at the prior).
    pub unidentifiable: Vec<Unidentifiable>,
    /// Residual standard deviation per joint of the first (unweighted) fit (N·m).
    pub joint_residual_std: Vec<f64>,
    /// Weight of each joint's rows in the final fit (`1/σ_i`, scaled so that the largest is 1).
    pub joint_weights: Vec<f64>,
    /// Lag-one autocorrelation of the final residuals, averaged over the joints: near 0 the
    /// standard errors mean what they say; near 1 they are optimistic by about
    /// `√((1 + r)/(1 − r))`.
    pub residual_autocorrelation: f64,
    /// Torque errors on the fitted samples.
    pub estimation: FitStats,
    /// Torque prediction errors on the held-out samples.
    pub validation: Option<FitStats>,
    /// The nominal model's prediction errors on the held-out samples.
    pub validation_nominal: Option<FitStats>,
    /// The torques, for the plots.
    #[serde(skip)]
    pub series: FitSeries,
}

impl Identification {
    /// The estimate of an unknown by name.
    pub fn estimate(&self, name: &str) -> Option<&Estimate> {
        self.estimates.iter().find(|e| e.name == name)
    }

    /// Θ as a vector.
    pub fn theta_vector(&self) -> Theta {
        Theta::from(self.theta)
    }

    /// Estimates no physical robot can have (a mass or inertia ≤ 0, a negative friction
    /// coefficient), one sentence each: the nominal model's best compromise for a robot it
    /// cannot represent, or a log that does not excite the parameter.
    pub fn physical_warnings(&self) -> Vec<String> {
        self.estimates
            .iter()
            .filter(|e| e.identifiable() && e.is_unphysical())
            .map(|e| {
                format!(
                    "{} = {} {} is not physical (a {} cannot be {})",
                    e.name,
                    crate::digits::significant(e.value, 4),
                    e.unit,
                    if e.name.starts_with("f_") {
                        "friction coefficient"
                    } else {
                        "mass or inertia"
                    },
                    if e.name == "m_p" || e.name == "I_a" {
                        "≤ 0"
                    } else {
                        "< 0"
                    }
                )
            })
            .collect()
    }

    /// The detected offsets in words, one sentence each; or, without a detected one, how much
    /// Θ depends on offsets when it does.
    pub fn offset_warnings(&self) -> Vec<String> {
        if self.detected_offsets.is_empty() && !self.offset_sensitive.is_empty() {
            let largest =
                self.offsets_of_that_fit
                    .iter()
                    .flatten()
                    .fold(0.0f64, |m, v| if v.abs() > m.abs() { *v } else { m });
            return vec![format!(
                "Θ depends on torque offsets: identified with a constant offset per joint (up to {} N·m here), {}; this log cannot tell a torque sensor's bias from what the model cannot represent (a payload on plate part A gives such offsets too): check the torques' zero, or compare with `--offsets`",
                crate::digits::significant(largest, 3),
                self.offset_sensitive
                    .iter()
                    .map(|(n, r)| format!("{n} moves {:+.0} %", 100.0 * r))
                    .collect::<Vec<_>>()
                    .join(", ")
            )];
        }
        self.detected_offsets
            .iter()
            .map(|d| {
                let shift = self
                    .theta_with_offsets
                    .map(|t| {
                        let moved: Vec<String> = (0..4)
                            .filter(|&j| self.theta[j] != 0.0 && self.estimates.iter().any(|e| e.name == PARAM_NAMES[j]))
                            .map(|j| {
                                format!(
                                    "{} {:+.0} %",
                                    PARAM_NAMES[j],
                                    100.0 * (t[j] - self.theta[j]) / self.theta[j].abs()
                                )
                            })
                            .collect();
                        format!(" (identified with the offsets, Θ moves: {})", moved.join(", "))
                    })
                    .unwrap_or_default();
                format!(
                    "joint {} has a constant torque offset of {} ± {} N·m ({:.1} % of its RMS torque) that the model without offsets cannot explain: the estimates are biased{shift}; identify the offsets too (`--offsets`)",
                    d.joint,
                    crate::digits::significant(d.value, 3),
                    crate::digits::significant(d.std_error, 2),
                    100.0 * d.share
                )
            })
            .collect()
    }
}
