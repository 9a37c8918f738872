//! Preparing a scenario for its runs: the robot, the plant, the checked reference table and
//! the trajectory, built once and shared by every controller of the scenario.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use pkm_control::build;
use pkm_model::{AnyRobot, Plant, Robot, RobotDescription, Vector};

use crate::error::SimError;
use crate::reference::ReferenceTable;
use crate::robot::SimRobot;
use crate::scenario::{RobotSpec, Scenario, TrajectoryConfig};
use crate::trajectory::{parse_csv, Fourier, PickAndPlace, Spline, Trajectory, Waypoints, T2};
use pkm_traj::recorder::{RecorderConfig, TrackingRecorder};

/// Everything a run needs, shared by all controllers of a scenario.
pub struct Prepared<const N: usize> {
    /// The robot (the controllers' description).
    pub robot: Robot<N>,
    /// The checked reference.
    pub table: Arc<ReferenceTable<N>>,
    /// The plant (with its payload).
    pub plant: Plant<N>,
    /// The plant without payload (pick-and-place), if relevant.
    pub plant_unloaded: Option<Plant<N>>,
    /// The scenario.
    pub scenario: Scenario,
    /// The trajectory's period (s), if it is periodic.
    pub period: Option<f64>,
    /// Times (s) at which the payload is picked (`true`) or dropped (`false`).
    pub payload_events: Vec<(f64, bool)>,
}

/// What the reference table of a scenario depends on (robot, trajectory, control rate, number
/// of steps, trajectory checks and the torque limit they use), as a string: two scenarios with
/// the same key can share one table ([`Prepared::with_reference`]).
pub fn reference_key(sc: &Scenario) -> String {
    let mut checks = sc.checks;
    checks.torque_limit = checks.torque_limit.min(sc.actuators.torque_limit);
    serde_json::json!({
        "robot": sc.robot,
        "trajectory": sc.trajectory,
        "control_rate": sc.control_rate,
        "steps": sc.steps().max(1),
        "checks": checks,
    })
    .to_string()
}

/// Resolves a path relative to the scenario's directory.
pub fn resolve(base: Option<&Path>, p: &str) -> PathBuf {
    crate::scenario::resolve_path(base, p)
}

/// Loads the scenario's robot: a built-in, an inline description, or a robot file (relative
/// to the scenario's directory).
pub fn load_robot(sc: &Scenario, base: Option<&Path>) -> Result<AnyRobot, SimError> {
    let desc = match &sc.robot {
        RobotSpec::Inline(d) => (**d).clone(),
        RobotSpec::Named(name) => match RobotDescription::builtin(name) {
            Some(d) => d,
            None => match sc.resolved(base)?.robot {
                RobotSpec::Inline(d) => *d,
                RobotSpec::Named(_) => unreachable!("resolved() inlines robot files"),
            },
        },
    };
    let origin = sc.robot.to_string();
    Ok(AnyRobot::from_description(desc).map_err(|e| e.in_file(&origin))?)
}

fn build_trajectory<const N: usize>(sc: &Scenario, base: Option<&Path>) -> Result<Box<dyn Trajectory<N>>, SimError> {
    Ok(match &sc.trajectory {
        TrajectoryConfig::T2 {
            a,
            b,
            c,
            z0,
            alpha_amp_deg,
            frequency_hz,
            ramp,
        } => Box::new(T2 {
            a: *a,
            b: *b,
            c: *c,
            z0: *z0,
            alpha_amp: alpha_amp_deg.to_radians(),
            omega: 2.0 * std::f64::consts::PI * frequency_hz,
            ramp: *ramp,
        }),
        TrajectoryConfig::PickAndPlace {
            centre,
            travel,
            height,
            turn_deg,
            travel_time,
            dwell,
        } => Box::new(PickAndPlace {
            centre: *centre,
            travel: *travel,
            height: *height,
            turn: turn_deg.to_radians(),
            travel_time: *travel_time,
            dwell: *dwell,
            ..PickAndPlace::default()
        }),
        TrajectoryConfig::Waypoints { times, poses } => {
            let ps = poses.iter().map(|p| Vector::<N>::from_column_slice(p)).collect();
            Box::new(Waypoints::new(times.clone(), ps).map_err(SimError::Trajectory)?)
        }
        TrajectoryConfig::Spline { times, poses } => {
            let ps = poses.iter().map(|p| Vector::<N>::from_column_slice(p)).collect();
            Box::new(Spline::new(times.clone(), ps).map_err(SimError::Trajectory)?)
        }
        TrajectoryConfig::Csv { path } => {
            let p = resolve(base, path);
            let text = std::fs::read_to_string(&p).map_err(|source| SimError::Read {
                path: p.clone(),
                source,
            })?;
            Box::new(parse_csv::<N>(&text, &p.display().to_string()).map_err(SimError::Trajectory)?)
        }
        TrajectoryConfig::Fourier {
            period,
            ramp,
            centre,
            sin,
            cos,
        } => {
            let pose = |key: String, v: &Vec<f64>| {
                if v.len() == N {
                    Ok(Vector::<N>::from_column_slice(v))
                } else {
                    Err(SimError::PoseLength {
                        key,
                        got: v.len(),
                        need: N,
                    })
                }
            };
            let list = |key: &str, vs: &[Vec<f64>]| -> Result<Vec<Vector<N>>, SimError> {
                vs.iter()
                    .enumerate()
                    .map(|(l, v)| pose(format!("trajectory.{key}[{l}] (harmonic {})", l + 1), v))
                    .collect()
            };
            let c = pose("trajectory.centre".into(), centre)?;
            let f = Fourier::new(c, *period, *ramp, list("sin", sin)?, list("cos", cos)?);
            Box::new(f.map_err(SimError::Trajectory)?)
        }
    })
}

impl<const N: usize> Prepared<N> {
    /// The tracking recorder of one run recorded every `record_every` control steps, as every
    /// loop on this scenario records it (the simulator, `pkm rt`, the plant server): the
    /// scenario's metric window (default the whole run) and steady window, and for an adaptive
    /// law the history of the `adapted` parameters ([`pkm_control::ControllerConfig::adapted`]; `None`
    /// without estimates), averaged over one trajectory period (1 s when the trajectory has
    /// none). The forward model starts from the reference's first pose.
    pub fn recorder(&self, adapted: Option<[bool; 4]>, record_every: u64) -> TrackingRecorder<N> {
        let sc = &self.scenario;
        TrackingRecorder::new(
            RecorderConfig::for_run(
                sc.metrics.window.map(|[a, b]| (a, b)).unwrap_or((0.0, sc.duration)),
                sc.metrics.steady_window.map(|[a, b]| (a, b)),
                record_every,
                self.table.steps as u64,
                adapted,
            )
            .with_period(self.period.unwrap_or(1.0)),
            self.table.sample(0).x,
        )
    }

    /// The scenario's simulated robot, at rest at the reference's first sample: the one place
    /// it is built, for every loop that drives it (the simulator, the plant server, the
    /// in-process plant, the FMU, Python's `Plant`). `delay_samples` overrides the scenario's
    /// computation delay (the plant server uses 0: over a network the delay is real). A
    /// setting out of range (a scenario changed after it was prepared) is the scenario's
    /// located error.
    pub fn sim_robot(&self, delay_samples: Option<usize>) -> Result<SimRobot<N>, crate::scenario::ScenarioError> {
        let sc = &self.scenario;
        let r0 = self.table.sample(0);
        let mut actuators = sc.actuators;
        if let Some(d) = delay_samples {
            actuators.delay_samples = d;
        }
        SimRobot::new(
            self.plant.clone(),
            self.plant_unloaded.clone(),
            r0.q,
            r0.x,
            self.table.ts,
            sc.sensors,
            actuators,
            sc.integrator,
            &sc.plant.disturbance,
            sc.seed,
        )
        .map_err(|e| sc.located(e))
    }

    /// Builds the plant and the checked reference table, and validates every controller.
    pub fn new(robot: Robot<N>, sc: &Scenario, base: Option<&Path>) -> Result<Self, SimError> {
        Self::with_reference(robot, sc, base, None)
    }

    /// As [`Prepared::new`], reusing `table` when given instead of building the reference
    /// table again: many runs of a study share one trajectory. The caller vouches that `table`
    /// was built for a scenario with the same [`reference_key`] as `sc` (the table is the part
    /// of the preparation that costs time and memory: 7.7 MB for T2 at 10 kHz).
    pub fn with_reference(
        robot: Robot<N>,
        sc: &Scenario,
        base: Option<&Path>,
        table: Option<Arc<ReferenceTable<N>>>,
    ) -> Result<Self, SimError> {
        // a scenario built in code gets the same checks as one read from a file
        sc.validate().map_err(|e| sc.located(e))?;
        let ts = 1.0 / sc.control_rate;
        for (label, c) in &sc.controllers {
            build(c, &robot, ts).map_err(|source| sc.controller_error(label, source))?;
        }
        sc.validate_for_dof(N)?;
        let model = sc.plant.model();
        let plant = Plant::new(&robot, &model)?;
        let traj = build_trajectory::<N>(sc, base)?;
        let plant_unloaded = if traj.carrying(0.0).is_some() {
            let mut m = model;
            m.payload = pkm_model::Payload::default();
            Some(Plant::new(&robot, &m)?)
        } else {
            None
        };
        let mut checks = sc.checks;
        checks.torque_limit = checks.torque_limit.min(sc.actuators.torque_limit);
        let steps = sc.steps().max(1);
        let table = match table {
            Some(t) => t,
            None => Arc::new(ReferenceTable::build(&robot, traj.as_ref(), ts, steps, &checks)?),
        };
        let mut payload_events = Vec::new();
        if plant_unloaded.is_some() {
            let mut prev = table.sample(0).carrying;
            for k in 1..steps {
                let c = table.sample(k).carrying;
                if c != prev {
                    payload_events.push((k as f64 * ts, c));
                    prev = c;
                }
            }
        }
        Ok(Self {
            robot,
            table,
            plant,
            plant_unloaded,
            scenario: sc.clone(),
            period: traj.periodicity().map(|(_, p)| p),
            payload_events,
        })
    }
}
