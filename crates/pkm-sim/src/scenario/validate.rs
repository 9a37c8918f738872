//! The checks of a scenario's values that serde's types cannot make, located in its file.

use crate::invalid::{inv, inv_path, Invalid};
use crate::scenario::types::{Scenario, ScenarioError, TrajectoryConfig, MAX_LABEL_SLUG};

impl Scenario {
    /// Checks the values that serde's types cannot (everything that does not need the robot;
    /// see [`Scenario::validate_for_dof`] for the rest).
    pub fn validate(&self) -> Result<(), Invalid> {
        pos("duration", self.duration)?;
        pos("control_rate", self.control_rate)?;
        if let Err(pkm_control::ConfigError::Invalid { field, value, allowed }) = self.tuning.validate() {
            return Err(inv(&format!("tuning.{field}"), value, &allowed));
        }
        if self.duration * self.control_rate > 1e9 {
            return Err(inv(
                "duration",
                self.duration,
                "at most 1e9 control steps (duration × control_rate)",
            ));
        }
        if self.steps() == 0 {
            return Err(inv(
                "duration",
                self.duration,
                &format!(
                    "at least one control period, {} s at control_rate = {} Hz",
                    1.0 / self.control_rate,
                    self.control_rate
                ),
            ));
        }
        self.sensors.validate()?;
        self.actuators.validate()?;
        self.integrator.validate()?;
        nonneg("checks.serial_min", self.checks.serial_min)?;
        nonneg("checks.parallel_min", self.checks.parallel_min)?;
        pos("checks.speed_limit", self.checks.speed_limit)?;
        pos("checks.torque_limit", self.checks.torque_limit)?;
        pos("metrics.record_rate", self.metrics.record_rate)?;
        if self.metrics.record_rate > self.control_rate {
            return Err(inv(
                "metrics.record_rate",
                self.metrics.record_rate,
                "at most control_rate",
            ));
        }
        pos("metrics.divergence_joint_error", self.metrics.divergence_joint_error)?;
        window("metrics.window", self.metrics.window)?;
        window("metrics.steady_window", self.metrics.steady_window)?;
        let [z0, z1] = self.outputs.zoom;
        if !(z0.is_finite() && z1.is_finite() && z0 >= 0.0 && z1 > z0) {
            return Err(inv(
                "outputs.zoom",
                format!("[{z0}, {z1}]"),
                "[start, end] with 0 ≤ start < end, finite (s)",
            ));
        }
        nonneg("plant.payload.mass", self.plant.payload.mass)?;
        nonneg("plant.payload.inertia", self.plant.payload.inertia)?;
        nonneg("plant.friction.viscous", self.plant.friction.viscous)?;
        nonneg("plant.friction.coulomb", self.plant.friction.coulomb)?;
        pos(
            "plant.friction.smoothing_velocity",
            self.plant.friction.smoothing_velocity,
        )?;
        self.plant.disturbance.validate(None)?;
        self.validate_trajectory()?;
        self.validate_labels()
    }

    /// The trajectory's values.
    fn validate_trajectory(&self) -> Result<(), Invalid> {
        match &self.trajectory {
            TrajectoryConfig::T2 {
                a,
                b,
                c,
                z0,
                alpha_amp_deg,
                frequency_hz,
                ramp,
            } => {
                for (k, v) in [
                    ("a", a),
                    ("b", b),
                    ("c", c),
                    ("z0", z0),
                    ("alpha_amp_deg", alpha_amp_deg),
                ] {
                    if !v.is_finite() {
                        return Err(inv(&format!("trajectory.{k}"), v, "a finite value"));
                    }
                }
                pos("trajectory.frequency_hz", *frequency_hz)?;
                nonneg("trajectory.ramp", *ramp)?;
            }
            TrajectoryConfig::PickAndPlace {
                centre,
                travel,
                height,
                turn_deg,
                travel_time,
                dwell,
            } => {
                if let Some(i) = centre.iter().position(|v| !v.is_finite()) {
                    return Err(inv(
                        &format!("trajectory.centre[{}]", i + 1),
                        centre[i],
                        "finite values (m)",
                    ));
                }
                for (k, v) in [("travel", travel), ("height", height), ("turn_deg", turn_deg)] {
                    if !v.is_finite() {
                        return Err(inv(&format!("trajectory.{k}"), v, "a finite value"));
                    }
                }
                pos("trajectory.travel_time", *travel_time)?;
                nonneg("trajectory.dwell", *dwell)?;
            }
            TrajectoryConfig::Waypoints { times, poses } | TrajectoryConfig::Spline { times, poses } => {
                if times.len() != poses.len() || times.len() < 2 {
                    return Err(inv(
                        "trajectory.times",
                        format!("{} times, {} poses", times.len(), poses.len()),
                        "at least 2, one pose per time",
                    ));
                }
                if let Some(i) = poses.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
                    return Err(inv(
                        &format!("trajectory.poses[{}]", i + 1),
                        format!("{:?}", poses[i]),
                        "finite values (m, rad)",
                    ));
                }
            }
            TrajectoryConfig::Csv { .. } => {}
            TrajectoryConfig::Fourier { period, ramp, .. } => {
                pos("trajectory.period", *period)?;
                nonneg("trajectory.ramp", *ramp)?;
            }
        }
        Ok(())
    }

    /// The controllers' labels: at least one, each naming its files distinctly.
    fn validate_labels(&self) -> Result<(), Invalid> {
        if self.controllers.is_empty() {
            return Err(inv("controllers", "none", "at least one [controllers.LABEL] table"));
        }
        let mut slugs: Vec<(String, &str)> = Vec::new();
        for label in self.controllers.keys() {
            let slug = crate::naming::slug(label);
            let path = ["controllers", label.as_str()];
            if slug.is_empty() {
                return Err(inv_path(
                    &path,
                    format!("`{label}`"),
                    "a label with at least one letter or digit (it names the run's files)",
                ));
            }
            if slug.len() > MAX_LABEL_SLUG {
                return Err(inv_path(
                    &path,
                    format!("`{label}` ({} characters as a file name)", slug.len()),
                    &format!(
                        "a label of at most {MAX_LABEL_SLUG} letters, digits and separators (it names the run's files)"
                    ),
                ));
            }
            if let Some((_, other)) = slugs.iter().find(|(s, _)| *s == slug) {
                return Err(inv_path(
                    &path,
                    format!("`{label}`"),
                    &format!("a label whose file name differs from that of `{other}` (both give `series-{slug}.csv`)"),
                ));
            }
            slugs.push((slug, label));
        }
        Ok(())
    }

    /// The checks that need the robot's number of degrees of freedom `n`: lengths of the
    /// disturbance vectors and of the trajectory's poses.
    pub fn validate_for_dof(&self, n: usize) -> Result<(), ScenarioError> {
        let check = || -> Result<(), Invalid> {
            self.plant.disturbance.validate(Some(n))?;
            if let TrajectoryConfig::Waypoints { poses, .. } | TrajectoryConfig::Spline { poses, .. } = &self.trajectory
            {
                if let Some(i) = poses.iter().position(|p| p.len() != n) {
                    return Err(inv(
                        &format!("trajectory.poses[{}]", i + 1),
                        format!("{:?} ({} values)", poses[i], poses[i].len()),
                        &format!("{n} values per pose for this robot"),
                    ));
                }
            }
            Ok(())
        };
        check().map_err(|e| self.located(e))
    }

    /// An [`Invalid`] located in this scenario's source (file and line).
    pub fn located(&self, e: Invalid) -> ScenarioError {
        let path: Vec<&str> = e.path.iter().map(|s| s.as_str()).collect();
        ScenarioError::Invalid {
            file: self.source.origin().to_string(),
            line: self.source.line_of(&path),
            key: e.key,
            value: e.value,
            allowed: e.allowed,
        }
    }

    /// A controller configuration error, located at its key in this scenario's source.
    pub fn controller_error(&self, label: &str, e: pkm_control::ConfigError) -> ScenarioError {
        let (field, value, allowed) = e.into_parts();
        let mut path = vec!["controllers", label];
        path.extend(field.split('.'));
        self.located(inv_path(&path, value, &allowed))
    }

    /// The scenario's `[tuning]` bounds for `config` (a live run's `--tune`), an error located
    /// at its key in this scenario's source (`tuning.gains.k1`).
    pub fn tuning_bounds<const N: usize>(
        &self,
        config: &pkm_control::ControllerConfig,
    ) -> Result<pkm_control::tunable::TuningBounds<N>, ScenarioError> {
        self.tuning.bounds::<N>(config).map_err(|e| {
            let (field, value, allowed) = e.into_parts();
            let mut path = vec!["tuning"];
            path.extend(field.split('.'));
            self.located(inv_path(&path, value, &allowed))
        })
    }
}

/// `v` finite and > 0.
fn pos(k: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(inv(k, v, "a finite value > 0"))
    }
}

/// `v` finite and ≥ 0.
fn nonneg(k: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(inv(k, v, "a finite value ≥ 0"))
    }
}

/// A time window `[start, end]`, if given: finite, 0 ≤ start < end.
fn window(k: &str, w: Option<[f64; 2]>) -> Result<(), Invalid> {
    match w {
        Some([a, b]) if !(a.is_finite() && b.is_finite() && a >= 0.0 && b > a) => Err(inv(
            k,
            format!("[{a}, {b}]"),
            "[start, end] with 0 ≤ start < end, finite (s)",
        )),
        _ => Ok(()),
    }
}
