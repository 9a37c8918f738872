//! The joint reference table: a trajectory turned, before the run, into `q_d, q̇_d, q̈_d, X_d`
//! and `Y_d = Y(q_d, q̇_d, q̈_d)` at the control rate, checked sample by sample.
//!
//! A periodic trajectory whose period is a whole number of samples is stored as its start-up
//! part plus one period, and indexed modulo the period: T2 at 10 kHz is 3 s of samples
//! (≈ 7.7 MB for Veloce) whatever the run length. Other trajectories store every sample.
//!
//! Checks, in order, each failure naming the time, the pose and the leg or joint: reachability
//! (inverse geometric model), serial and parallel singularity measures against thresholds,
//! joint speed against the actuator limit, and the nominal model's torque `Y_d Θ` against the
//! torque limit.

use pkm_control::Reference;
use pkm_model::{KinematicsError, Regressor, Robot, Vector};
use serde::{Deserialize, Serialize};

use crate::trajectory::Trajectory;

/// Limits and thresholds applied to every sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryChecks {
    /// Minimum serial-singularity measure `min |J_q,ii| / (l L)`; default 0.05.
    pub serial_min: f64,
    /// Minimum parallel-singularity measure (inverse condition of the scaled `J_x`);
    /// default 0.01.
    pub parallel_min: f64,
    /// Joint speed limit (rad/s); default 550 rpm.
    pub speed_limit: f64,
    /// Torque limit for the nominal feed-forward (N·m); default 127.
    pub torque_limit: f64,
    /// Require poses inside the robot's working box; default true.
    pub workspace: bool,
}

impl Default for TrajectoryChecks {
    fn default() -> Self {
        Self {
            serial_min: 0.05,
            parallel_min: 0.01,
            speed_limit: 550.0 * 2.0 * std::f64::consts::PI / 60.0,
            torque_limit: 127.0,
            workspace: true,
        }
    }
}

/// Why a trajectory was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// The table's own settings are unusable (a sample period that is not a finite positive
    /// number, no step to serve).
    #[error("reference table: invalid `{what}`: {value} (allowed: {allowed})")]
    Settings {
        /// The setting.
        what: &'static str,
        /// Its value.
        value: String,
        /// What is allowed.
        allowed: &'static str,
    },
    /// A pose is not reachable.
    #[error("trajectory rejected at t = {t:.4} s: {source}")]
    Unreachable {
        /// Time of the sample.
        t: f64,
        /// The kinematic error (names the leg and the pose).
        source: KinematicsError,
    },
    /// A pose leaves the working box.
    #[error("trajectory rejected at t = {t:.4} s: X = {x:?} leaves the working box on coordinate {coord}")]
    OutsideWorkspace {
        /// Time.
        t: f64,
        /// Pose.
        x: Vec<f64>,
        /// Coordinate index.
        coord: usize,
    },
    /// Too close to a singularity.
    #[error("trajectory rejected at t = {t:.4} s: X = {x:?} is too close to a {kind} singularity (measure {measure:.3e} < {threshold:.3e}{leg})")]
    Singular {
        /// Time.
        t: f64,
        /// Pose.
        x: Vec<f64>,
        /// "serial" or "parallel".
        kind: &'static str,
        /// The measure.
        measure: f64,
        /// The threshold.
        threshold: f64,
        /// Which leg (serial), as text.
        leg: String,
    },
    /// A limit is exceeded.
    #[error("trajectory rejected at t = {t:.4} s: X = {x:?}: joint {} needs {what} {value:.3} beyond the limit {limit:.3}", joint + 1)]
    Limit {
        /// Time.
        t: f64,
        /// Pose.
        x: Vec<f64>,
        /// 0-based joint.
        joint: usize,
        /// "speed (rad/s)" or "torque (N·m)".
        what: &'static str,
        /// Value.
        value: f64,
        /// Limit.
        limit: f64,
    },
}

/// One stored sample.
#[derive(Clone, Copy, Debug)]
pub struct RefSample<const N: usize> {
    /// Desired joints.
    pub q: Vector<N>,
    /// Desired joint velocities.
    pub qd: Vector<N>,
    /// Desired joint accelerations.
    pub qdd: Vector<N>,
    /// Desired pose.
    pub x: Vector<N>,
    /// `Y(q_d, q̇_d, q̈_d)`.
    pub yd: Regressor<N>,
    /// Payload carried at this sample (pick-and-place).
    pub carrying: bool,
}

/// The precomputed, checked reference.
#[derive(Clone, Debug)]
pub struct ReferenceTable<const N: usize> {
    samples: Vec<RefSample<N>>,
    /// Index where the periodic part starts (with `period` samples), if periodic.
    periodic: Option<(usize, usize)>,
    /// Control period (s).
    pub ts: f64,
    /// Number of control steps the table serves.
    pub steps: usize,
}

impl<const N: usize> ReferenceTable<N> {
    /// Builds and checks the table for `steps` control samples at period `ts`.
    pub fn build(
        robot: &Robot<N>,
        traj: &dyn Trajectory<N>,
        ts: f64,
        steps: usize,
        checks: &TrajectoryChecks,
    ) -> Result<Self, ReferenceError> {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(ReferenceError::Settings {
                what: "ts",
                value: ts.to_string(),
                allowed: "a finite sample period > 0 (s)",
            });
        }
        if steps == 0 {
            return Err(ReferenceError::Settings {
                what: "steps",
                value: "0".into(),
                allowed: "at least 1",
            });
        }
        let mut periodic = None;
        let mut stored = steps;
        if let Some((t0, period)) = traj.periodicity() {
            let ps = period / ts;
            let start = (t0 / ts).ceil() as usize;
            if (ps - ps.round()).abs() < 1e-6 && ps.round() >= 1.0 {
                let ps = ps.round() as usize;
                if start + ps < steps {
                    periodic = Some((start, ps));
                    stored = start + ps;
                }
            }
        }
        let mut samples = Vec::with_capacity(stored);
        for k in 0..stored {
            let t = k as f64 * ts;
            let (x, xd, xdd) = traj.sample(t);
            samples.push(Self::check_sample(
                robot,
                t,
                &x,
                &xd,
                &xdd,
                checks,
                traj.carrying(t).unwrap_or(true),
            )?);
        }
        Ok(Self {
            samples,
            periodic,
            ts,
            steps,
        })
    }

    fn check_sample(
        robot: &Robot<N>,
        t: f64,
        x: &Vector<N>,
        xd: &Vector<N>,
        xdd: &Vector<N>,
        checks: &TrajectoryChecks,
        carrying: bool,
    ) -> Result<RefSample<N>, ReferenceError> {
        let xs = || x.iter().copied().collect::<Vec<f64>>();
        if checks.workspace {
            for i in 0..N {
                if x[i] < robot.workspace_min[i] - 1e-9 || x[i] > robot.workspace_max[i] + 1e-9 {
                    return Err(ReferenceError::OutsideWorkspace { t, x: xs(), coord: i });
                }
            }
        }
        let (kin, qd, qdd) = robot
            .inverse_models(x, xd, xdd)
            .map_err(|source| ReferenceError::Unreachable { t, source })?;
        // serial measure per leg (cheap), parallel via the scaled J_x condition number
        for i in 0..N {
            let m = kin.jq[i].abs() / (robot.l * robot.big_l);
            if m < checks.serial_min {
                return Err(ReferenceError::Singular {
                    t,
                    x: xs(),
                    kind: "serial",
                    measure: m,
                    threshold: checks.serial_min,
                    leg: format!(", leg {}", i + 1),
                });
            }
        }
        let parallel = robot.parallel_measure(&kin);
        if parallel < checks.parallel_min {
            return Err(ReferenceError::Singular {
                t,
                x: xs(),
                kind: "parallel",
                measure: parallel,
                threshold: checks.parallel_min,
                leg: String::new(),
            });
        }
        for i in 0..N {
            if qd[i].abs() > checks.speed_limit {
                return Err(ReferenceError::Limit {
                    t,
                    x: xs(),
                    joint: i,
                    what: "speed (rad/s)",
                    value: qd[i],
                    limit: checks.speed_limit,
                });
            }
        }
        let yd = robot.regressor_task(&kin, xdd, &qdd);
        let tau = yd * robot.theta_nominal;
        for i in 0..N {
            if !tau[i].is_finite() || tau[i].abs() > checks.torque_limit {
                return Err(ReferenceError::Limit {
                    t,
                    x: xs(),
                    joint: i,
                    what: "torque (N·m)",
                    value: tau[i],
                    limit: checks.torque_limit,
                });
            }
        }
        Ok(RefSample {
            q: kin.q,
            qd,
            qdd,
            x: *x,
            yd,
            carrying,
        })
    }

    /// Sample `k` (0 ≤ k < steps).
    #[inline(always)]
    pub fn sample(&self, k: usize) -> &RefSample<N> {
        let idx = match self.periodic {
            Some((start, p)) if k >= start + p => start + (k - start) % p,
            _ => k.min(self.samples.len() - 1),
        };
        &self.samples[idx]
    }

    /// Sample `k` as a controller reference (with the precomputed `Y_d`).
    #[inline(always)]
    pub fn reference(&self, k: usize) -> Reference<N> {
        let s = self.sample(k);
        Reference {
            q: s.q,
            qd: s.qd,
            qdd: s.qdd,
            x: s.x,
            yd: Some(s.yd),
        }
    }

    /// Number of stored samples (memory footprint ≈ this × `size_of::<RefSample<N>>()`).
    pub fn stored(&self) -> usize {
        self.samples.len()
    }

    /// Whether the table is stored as start-up + one period.
    pub fn is_periodic(&self) -> bool {
        self.periodic.is_some()
    }
}
