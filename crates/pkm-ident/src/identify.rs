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
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            friction: FrictionModel::ViscousCoulomb,
            holdout: 0.25,
            rank_tol: 1e-4,
            weighted: true,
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
}

impl Columns {
    /// The unknowns for an `dof`-joint robot and a friction model.
    pub fn new(dof: usize, friction: FrictionModel) -> Self {
        let mut c = Self {
            names: Vec::new(),
            units: Vec::new(),
            theta: [None; 4],
            viscous: Vec::new(),
            coulomb: Vec::new(),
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
    let cols = Columns::new(N, friction);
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
}

impl Estimate {
    /// Whether the data determine this unknown (less than 10 % of its axis undetermined).
    pub fn identifiable(&self) -> bool {
        self.undetermined < 0.1
    }

    /// The standard error relative to the estimate (%).
    pub fn relative_std_error_percent(&self) -> f64 {
        100.0 * self.std_error / self.value.abs()
    }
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
            relative_percent: 100.0 * (all_se / all_ss).sqrt(),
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
    /// cannot represent, or a log that does not excite the parameter. A model-based law can
    /// still use them (the torque prediction is what the fit optimizes), with care.
    pub fn physical_warnings(&self) -> Vec<String> {
        self.estimates
            .iter()
            .filter(|e| e.identifiable())
            .filter_map(|e| {
                let bad = match e.name.as_str() {
                    "m_p" | "I_a" => e.value <= 0.0,
                    _ => e.value < 0.0,
                };
                bad.then(|| {
                    format!(
                        "{} = {} {} is not physical (a {} cannot be {})",
                        e.name,
                        crate::report::significant(e.value, 4),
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
            })
            .collect()
    }
}

/// Identifies Θ (and friction) from the signals of a log of `robot`.
pub fn identify<const N: usize>(
    robot: &Robot<N>,
    sig: &Signals<N>,
    settings: &Settings,
) -> Result<Identification, IdentError> {
    settings.validate()?;
    let cols = Columns::new(N, settings.friction);
    let p = cols.len();
    let (a, b) = regressor_matrix(robot, sig, settings.friction)?;
    let n = sig.len();
    let n_est = if settings.holdout > 0.0 {
        ((1.0 - settings.holdout) * n as f64).round() as usize
    } else {
        n
    };
    let needed = (2 * p).div_ceil(N).max(4);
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
    let ones = DVector::<f64>::repeat(rows, 1.0);
    let first = lsq::solve(&a_est, &b_est, &ones, &prior, settings.rank_tol)?;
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
    let sol = lsq::solve(&a_est, &b_est, &w, &prior, settings.rank_tol)?;
    // predictions
    let pred = &a * &sol.x;
    let as_vectors =
        |v: &DVector<f64>| -> Vec<Vector<N>> { (0..n).map(|k| Vector::<N>::from_fn(|i, _| v[k * N + i])).collect() };
    let measured = as_vectors(&b);
    let identified = as_vectors(&pred);
    // the prior is the nominal model: the description's Θ, no friction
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
    // residual autocorrelation at lag one, per joint, averaged
    let mut rho = 0.0;
    for i in 0..N {
        let r: Vec<f64> = (0..n_est).map(|k| sol.residual[k * N + i]).collect();
        let den: f64 = r.iter().map(|v| v * v).sum();
        let num: f64 = r.windows(2).map(|w| w[0] * w[1]).sum();
        rho += if den > 0.0 { num / den } else { 0.0 };
    }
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
    Ok(Identification {
        dof: N,
        estimates: (0..p)
            .map(|c| Estimate {
                name: cols.names[c].clone(),
                unit: cols.units[c].to_string(),
                value: sol.x[c],
                std_error: sol.std_error[c],
                prior: prior[c],
                undetermined: sol.undetermined[c],
            })
            .collect(),
        theta: theta.into(),
        theta_nominal: robot.theta_nominal.into(),
        friction: settings.friction,
        viscous: pick(&cols.viscous),
        coulomb: pick(&cols.coulomb),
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
        residual_autocorrelation: rho / N as f64,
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
