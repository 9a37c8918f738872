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
use pkm_model::{Plant, Robot, Theta, Vector, PARAM_NAMES, PARAM_UNITS};
use serde::{Deserialize, Serialize};

use crate::lsq::{self, NullDirection};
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
    fn verdict(&mut self, zero_scale: f64) {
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
    fn new(d: &NullDirection, cols: &Columns) -> Self {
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
    fn new<const N: usize>(t: &[f64], measured: &[Vector<N>], predicted: &[Vector<N>]) -> Self {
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

/// RMS of the entries of `v`, 0 for none.
fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut ss, mut n) = (0.0, 0usize);
    for x in v {
        ss += x * x;
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        (ss / n as f64).sqrt()
    }
}

/// The two-step (ordinary, then per-joint weighted) least squares on the fitted rows.
fn two_step<const N: usize>(
    a_est: &DMatrix<f64>,
    b_est: &DVector<f64>,
    prior: &DVector<f64>,
    settings: &Settings,
) -> Result<(lsq::LsSolution, Vec<f64>, Vec<f64>), IdentError> {
    let rows = a_est.nrows();
    let n_est = rows / N;
    let ones = DVector::<f64>::repeat(rows, 1.0);
    let first = lsq::solve(a_est, b_est, &ones, prior, settings.rank_tol)?;
    let mut joint_std = vec![0.0; N];
    for (r, v) in first.residual.iter().enumerate() {
        joint_std[r % N] += v * v;
    }
    for s in joint_std.iter_mut() {
        *s = (*s / n_est as f64).sqrt();
    }
    // weights 1/σ_i, scaled so that the largest is 1 (the solution does not depend on a
    // common factor; keeping the weighted torques at the torques' scale keeps round-off
    // there too)
    let floor = joint_std.iter().fold(0.0f64, |m, v| m.max(*v)) * 1e-6 + 1e-300;
    let smallest = joint_std.iter().fold(f64::INFINITY, |m, v| m.min(v.max(floor)));
    let joint_weights: Vec<f64> = if settings.weighted {
        joint_std.iter().map(|s| smallest / s.max(floor)).collect()
    } else {
        vec![1.0; N]
    };
    let w = DVector::from_fn(rows, |r, _| joint_weights[r % N]);
    let sol = lsq::solve(a_est, b_est, &w, prior, settings.rank_tol)?;
    Ok((sol, joint_std, joint_weights))
}

/// Lag-one autocorrelation of the residuals `(k N + i)`, per joint, averaged.
fn autocorrelation<const N: usize>(residual: &DVector<f64>, n_est: usize) -> f64 {
    let mut rho = 0.0;
    for i in 0..N {
        let r: Vec<f64> = (0..n_est).map(|k| residual[k * N + i]).collect();
        let den: f64 = r.iter().map(|v| v * v).sum();
        let num: f64 = r.windows(2).map(|w| w[0] * w[1]).sum();
        rho += if den > 0.0 { num / den } else { 0.0 };
    }
    rho / N as f64
}

/// Identifies Θ (and friction, and the torque offsets if asked) from the signals of a log of
/// `robot`.
///
/// A log that does not excite the dynamics — the actuator inertia's column, at the robot
/// description's value, carries less than [`MIN_EXCITATION`] of the measured torque: a robot
/// at rest, or one moving too gently for its accelerations to show — is refused
/// ([`IdentError::NotExcited`]), with the figures that say why.
pub fn identify<const N: usize>(
    robot: &Robot<N>,
    sig: &Signals<N>,
    settings: &Settings,
) -> Result<Identification, IdentError> {
    settings.validate()?;
    let cols = Columns::with_offsets(N, settings.friction, settings.offsets);
    let p = cols.len();
    let (a, b) = regressor_matrix_of(robot, sig, &cols)?;
    let n = sig.len();
    let n_est = if settings.holdout > 0.0 {
        ((1.0 - settings.holdout) * n as f64).round() as usize
    } else {
        n
    };
    let needed = (2 * (p + N)).div_ceil(N).max(4);
    if n_est < needed || (settings.holdout > 0.0 && n - n_est < 2) {
        return Err(IdentError::TooShort {
            samples: n,
            needed: if settings.holdout > 0.0 {
                (needed as f64 / (1.0 - settings.holdout)).ceil() as usize + 2
            } else {
                needed
            },
            what: format!(
                "kept samples for {p} unknowns with {:.0} % held out",
                100.0 * settings.holdout
            ),
        });
    }
    let rows = n_est * N;
    let a_est = a.rows(0, rows).into_owned();
    let b_est = b.rows(0, rows).into_owned();
    let mut prior = DVector::<f64>::zeros(p);
    for j in 0..4 {
        if let Some(c) = cols.theta[j] {
            prior[c] = robot.theta_nominal[j];
        }
    }
    // excitation, in normalised units
    let rms_torque = rms(b_est.iter().copied());
    let joint_rms_torque: Vec<f64> = (0..N).map(|i| rms((0..n_est).map(|k| b_est[k * N + i]))).collect();
    let mut excitation = vec![Excitation::Constant; p];
    for j in 0..4 {
        if let Some(c) = cols.theta[j] {
            let carried = robot.theta_nominal[j].abs() * rms(a_est.column(c).iter().copied());
            excitation[c] = Excitation::Torque {
                share: if rms_torque > 0.0 { carried / rms_torque } else { 0.0 },
            };
        }
    }
    for i in 0..N {
        let moving = (0..n_est).filter(|&k| sig.qd[k][i].abs() > MOVING_SPEED).count() as f64 / n_est as f64;
        for c in [cols.viscous.get(i), cols.coulomb.get(i)].into_iter().flatten() {
            excitation[*c] = Excitation::Motion { share: moving };
        }
    }
    let ia = cols.theta[2].expect("every robot has I_a");
    if !excitation[ia].is_excited() {
        let qdd_rms = rms((0..n_est).flat_map(|k| sig.qdd[k].iter().copied().collect::<Vec<_>>()));
        let qd_rms = rms((0..n_est).flat_map(|k| sig.qd[k].iter().copied().collect::<Vec<_>>()));
        return Err(IdentError::NotExcited {
            origin: sig.origin.clone(),
            why: if rms_torque > 0.0 {
                format!(
                    "the joints move at {qd_rms:.2e} rad/s and accelerate at {qdd_rms:.2e} rad/s² (RMS over the fitted samples): at the robot description's actuator inertia I_a = {} kg·m² the accelerations carry {:.2e} % of the measured torque (RMS {rms_torque:.3e} N·m)",
                    crate::digits::significant(robot.theta_nominal[2], 4),
                    100.0 * excitation[ia].share(),
                )
            } else {
                "every torque of the fitted samples is zero".to_string()
            },
        });
    }
    let (sol, joint_std, joint_weights) = two_step::<N>(&a_est, &b_est, &prior, settings)?;
    let residual_autocorrelation = autocorrelation::<N>(&sol.residual, n_est);
    // offsets: identified, or looked for in a fit with them
    let (detected_offsets, theta_with_offsets, offsets_of_that_fit, offset_sensitive) = if settings.offsets {
        (Vec::new(), None, None, Vec::new())
    } else {
        let ext = Columns::with_offsets(N, settings.friction, true);
        let q = ext.len();
        let mut a_ext = DMatrix::<f64>::zeros(rows, q);
        a_ext.columns_mut(0, p).copy_from(&a_est);
        for r in 0..rows {
            a_ext[(r, ext.offsets[r % N])] = 1.0;
        }
        let mut prior_ext = DVector::<f64>::zeros(q);
        prior_ext.rows_mut(0, p).copy_from(&prior);
        let (with, _, _) = two_step::<N>(&a_ext, &b_est, &prior_ext, settings)?;
        let r = autocorrelation::<N>(&with.residual, n_est).clamp(0.0, 0.999);
        let inflation = ((1.0 + r) / (1.0 - r)).sqrt();
        let found: Vec<DetectedOffset> = (0..N)
            .filter_map(|i| {
                let c = ext.offsets[i];
                let (v, se) = (with.x[c], with.std_error[c]);
                let share = if joint_rms_torque[i] > 0.0 {
                    v.abs() / joint_rms_torque[i]
                } else {
                    0.0
                };
                let determined = with.undetermined[c] < 0.1;
                (determined && v.abs() > OFFSET_SIGMAS * se * inflation && share > OFFSET_SHARE).then_some(
                    DetectedOffset {
                        joint: i + 1,
                        value: v,
                        std_error: se,
                        share,
                    },
                )
            })
            .collect();
        let mut t = robot.theta_nominal;
        for j in 0..4 {
            if let Some(c) = ext.theta[j] {
                t[j] = with.x[c];
            }
        }
        let theta: [f64; 4] = t.into();
        let mut sensitive = Vec::new();
        for j in 0..4 {
            if let (Some(c), Some(c0)) = (ext.theta[j], cols.theta[j]) {
                let (old, new) = (sol.x[c0], with.x[c]);
                let moved = (new - old).abs();
                if sol.undetermined[c0] < 0.1
                    && moved > OFFSET_SIGMAS * sol.std_error[c0] * inflation
                    && moved > 0.1 * old.abs()
                    && old != 0.0
                {
                    sensitive.push((PARAM_NAMES[j].to_string(), (new - old) / old.abs()));
                }
            }
        }
        let offs: Vec<f64> = ext.offsets.iter().map(|&c| with.x[c]).collect();
        (found, Some(theta), Some(offs), sensitive)
    };
    // predictions
    let pred = &a * &sol.x;
    let as_vectors =
        |v: &DVector<f64>| -> Vec<Vector<N>> { (0..n).map(|k| Vector::<N>::from_fn(|i, _| v[k * N + i])).collect() };
    let measured = as_vectors(&b);
    let identified = as_vectors(&pred);
    // the prior is the nominal model: the description's Θ, no friction, no offsets
    let nominal = as_vectors(&(&a * &prior));
    let estimation = FitStats::new(&sig.t[..n_est], &measured[..n_est], &identified[..n_est]);
    let (validation, validation_nominal) = if n_est < n {
        (
            Some(FitStats::new(&sig.t[n_est..], &measured[n_est..], &identified[n_est..])),
            Some(FitStats::new(&sig.t[n_est..], &measured[n_est..], &nominal[n_est..])),
        )
    } else {
        (None, None)
    };
    let mut theta = robot.theta_nominal;
    for j in 0..4 {
        if let Some(c) = cols.theta[j] {
            theta[j] = sol.x[c];
        }
    }
    let pick = |idx: &Vec<usize>| -> Option<Vec<f64>> {
        if idx.is_empty() {
            None
        } else {
            Some(idx.iter().map(|&c| sol.x[c]).collect())
        }
    };
    let smax = sol.singular_values[0];
    let series = FitSeries {
        t: sig.t.clone(),
        measured: (0..N).map(|i| measured.iter().map(|v| v[i]).collect()).collect(),
        identified: (0..N).map(|i| identified.iter().map(|v| v[i]).collect()).collect(),
        nominal: (0..N).map(|i| nominal.iter().map(|v| v[i]).collect()).collect(),
        split: n_est,
    };
    let estimates: Vec<Estimate> = (0..p)
        .map(|c| {
            let mut e = Estimate {
                name: cols.names[c].clone(),
                unit: cols.units[c].to_string(),
                value: sol.x[c],
                std_error: sol.std_error[c],
                prior: prior[c],
                undetermined: sol.undetermined[c],
                excitation: excitation[c].clone(),
                determined: false,
                why_not: None,
            };
            let zero_scale = match cols.offsets.iter().position(|&o| o == c) {
                Some(i) => OFFSET_SHARE * joint_rms_torque[i],
                None => 0.0,
            };
            e.verdict(zero_scale);
            e
        })
        .collect();
    let mut unusable_because: Vec<String> = estimates
        .iter()
        .filter(|e| !e.name.starts_with("f_") && !e.name.starts_with("tau0_"))
        .filter(|e| e.identifiable() && e.is_unphysical())
        .map(|e| {
            format!(
                "{} = {} {} is not physical: a model-based law given it would be unstable or saturate",
                e.name,
                crate::digits::significant(e.value, 4),
                e.unit
            )
        })
        .collect();
    if !detected_offsets.is_empty() {
        unusable_because.push(format!(
            "a torque offset on joint(s) {} biases the estimates: identify the offsets too (`--offsets`)",
            detected_offsets
                .iter()
                .map(|d| d.joint.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Ok(Identification {
        dof: N,
        estimates,
        theta: theta.into(),
        theta_nominal: robot.theta_nominal.into(),
        friction: settings.friction,
        viscous: pick(&cols.viscous),
        coulomb: pick(&cols.coulomb),
        offsets: pick(&cols.offsets),
        usable: unusable_because.is_empty(),
        unusable_because,
        detected_offsets,
        theta_with_offsets,
        offsets_of_that_fit,
        offset_sensitive,
        condition_number: sol.condition_number,
        singular_values: sol.singular_values.iter().map(|s| s / smax).collect(),
        rank: sol.rank,
        rank_tol: settings.rank_tol,
        unidentifiable: sol
            .null_directions
            .iter()
            .map(|d| Unidentifiable::new(d, &cols))
            .collect(),
        joint_residual_std: joint_std,
        joint_weights,
        residual_autocorrelation,
        estimation,
        validation,
        validation_nominal,
        series,
    })
}

/// The torques a plant needs to follow given motions, as signals: what an identification
/// from perfect measurements of that plant would see. Identifying from them gives the nominal
/// model's best fit to the plant along that motion — the structural limit that no log of the
/// same motion can beat, against which an identification from real (or simulated) data is
/// judged. `motion` holds `(t, q, q̇, q̈, X)` per sample; the torques are
/// [`Plant::inverse_dynamics`] (friction included); the Coulomb regressor is
/// `tanh(q̇ / coulomb_smoothing)`.
pub fn plant_signals<const N: usize>(
    plant: &Plant<N>,
    motion: &[(f64, Vector<N>, Vector<N>, Vector<N>, Vector<N>)],
    coulomb_smoothing: f64,
) -> Signals<N> {
    let mut s = Signals {
        origin: format!("the {} plant's inverse dynamics", plant.robot.name()),
        t: Vec::with_capacity(motion.len()),
        q: Vec::with_capacity(motion.len()),
        qd: Vec::with_capacity(motion.len()),
        qdd: Vec::with_capacity(motion.len()),
        tau: Vec::with_capacity(motion.len()),
        coulomb: Vec::with_capacity(motion.len()),
        lines: Vec::with_capacity(motion.len()),
        log_rate_hz: f64::NAN,
        decimation: 1,
    };
    for (k, (t, q, qd, qdd, x)) in motion.iter().enumerate() {
        let kin = plant.robot.kinematics(q, x);
        s.t.push(*t);
        s.q.push(*q);
        s.qd.push(*qd);
        s.qdd.push(*qdd);
        s.tau.push(plant.inverse_dynamics(&kin, qd, qdd));
        s.coulomb.push(qd.map(|v| (v / coulomb_smoothing).tanh()));
        s.lines.push(k + 1);
    }
    s
}
