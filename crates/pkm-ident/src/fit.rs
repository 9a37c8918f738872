//! The fit: weighted least squares of the regressor against the measured torques, the
//! excitation check, the search for torque offsets, the estimates with their verdicts.

use nalgebra::{DMatrix, DVector};
use pkm_model::{Plant, Robot, Vector, PARAM_NAMES};

use crate::identify::{
    regressor_matrix_of, Columns, DetectedOffset, Estimate, Excitation, FitSeries, FitStats, Identification, Settings,
    Unidentifiable, MOVING_SPEED, OFFSET_SHARE, OFFSET_SIGMAS,
};
use crate::lsq;
use crate::signals::Signals;
use crate::IdentError;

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
/// description's value, carries less than [`MIN_EXCITATION`](crate::identify::MIN_EXCITATION) of the measured torque: a robot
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
    let n_est = estimation_samples::<N>(n, p, settings)?;
    let rows = n_est * N;
    let a_est = a.rows(0, rows).into_owned();
    let b_est = b.rows(0, rows).into_owned();
    let mut prior = DVector::<f64>::zeros(p);
    for j in 0..4 {
        if let Some(c) = cols.theta[j] {
            prior[c] = robot.theta_nominal[j];
        }
    }
    let (excitation, joint_rms_torque) = excitation_of(robot, sig, &cols, &a_est, &b_est, n_est)?;
    let (sol, joint_std, joint_weights) = two_step::<N>(&a_est, &b_est, &prior, settings)?;
    let residual_autocorrelation = autocorrelation::<N>(&sol.residual, n_est);
    // offsets: identified, or looked for in a fit with them
    let (detected_offsets, theta_with_offsets, offsets_of_that_fit, offset_sensitive) = if settings.offsets {
        (Vec::new(), None, None, Vec::new())
    } else {
        offset_search(
            robot,
            &cols,
            &sol,
            &a_est,
            &b_est,
            &prior,
            &joint_rms_torque,
            n_est,
            settings,
        )?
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
    let estimates = estimates_of(&cols, &sol, &prior, &excitation, &joint_rms_torque);
    let unusable_because = unusable_because(&estimates, &detected_offsets);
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

/// The excitation of each unknown (the share of the measured torque its column carries at the
/// description's value, or the share of the samples a joint moves), and each joint's RMS
/// torque; a log whose accelerations do not show is refused.
fn excitation_of<const N: usize>(
    robot: &Robot<N>,
    sig: &Signals<N>,
    cols: &Columns,
    a_est: &DMatrix<f64>,
    b_est: &DVector<f64>,
    n_est: usize,
) -> Result<(Vec<Excitation>, Vec<f64>), IdentError> {
    let p = cols.len();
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
    Ok((excitation, joint_rms_torque))
}

/// What a fit with torque offsets finds when they were not asked for: the offsets it detects,
/// its Θ and offsets, and the parameters that move by more than their uncertainty (and 10 %).
type OffsetSearch = (
    Vec<DetectedOffset>,
    Option<[f64; 4]>,
    Option<Vec<f64>>,
    Vec<(String, f64)>,
);

/// Looks for torque offsets in a fit with them (`sol` is the fit without).
#[allow(clippy::too_many_arguments)]
fn offset_search<const N: usize>(
    robot: &Robot<N>,
    cols: &Columns,
    sol: &lsq::LsSolution,
    a_est: &DMatrix<f64>,
    b_est: &DVector<f64>,
    prior: &DVector<f64>,
    joint_rms_torque: &[f64],
    n_est: usize,
    settings: &Settings,
) -> Result<OffsetSearch, IdentError> {
    let p = cols.len();
    let rows = n_est * N;
    let ext = Columns::with_offsets(N, settings.friction, true);
    let q = ext.len();
    let mut a_ext = DMatrix::<f64>::zeros(rows, q);
    a_ext.columns_mut(0, p).copy_from(a_est);
    for r in 0..rows {
        a_ext[(r, ext.offsets[r % N])] = 1.0;
    }
    let mut prior_ext = DVector::<f64>::zeros(q);
    prior_ext.rows_mut(0, p).copy_from(prior);
    let (with, _, _) = two_step::<N>(&a_ext, b_est, &prior_ext, settings)?;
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
            (determined && v.abs() > OFFSET_SIGMAS * se * inflation && share > OFFSET_SHARE).then_some(DetectedOffset {
                joint: i + 1,
                value: v,
                std_error: se,
                share,
            })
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
    Ok((found, Some(theta), Some(offs), sensitive))
}

/// Each unknown's estimate with its verdict (determined, or why not).
fn estimates_of(
    cols: &Columns,
    sol: &lsq::LsSolution,
    prior: &DVector<f64>,
    excitation: &[Excitation],
    joint_rms_torque: &[f64],
) -> Vec<Estimate> {
    let p = cols.len();
    (0..p)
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
        .collect()
}

/// Why the identification cannot be used as a model, in words (empty when it can).
fn unusable_because(estimates: &[Estimate], detected_offsets: &[DetectedOffset]) -> Vec<String> {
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
    unusable_because
}

/// How many of the `n` samples the fit uses (the rest are held out for validation), refused
/// when too few for `p` unknowns.
fn estimation_samples<const N: usize>(n: usize, p: usize, settings: &Settings) -> Result<usize, IdentError> {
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
    Ok(n_est)
}
