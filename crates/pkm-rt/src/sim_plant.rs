//! The simulated robot of `pkm-sim` behind [`RobotInterface`], in-process: one control
//! period of the plant per command, the same sequence as the simulator (measure, command,
//! advance), so that a lockstep run against it reproduces `pkm simulate` bit for bit. When the
//! loop skips cycles (overruns) the plant still advances through them with the last torque
//! held, as a real robot would. (Needs the `sim` feature.)

use std::sync::Arc;
use std::time::Duration;

use pkm_model::Vector;
use pkm_sim::robot::SimRobot;
use pkm_sim::run::Prepared;
use pkm_sim::scenario::ScenarioError;
use pkm_traj::reference::ReferenceTable;

use crate::interface::{Command, Measurement, RobotError, RobotInterface};

/// A fresh simulated robot for a prepared scenario, at rest at the reference's first sample.
/// `delay_samples` overrides the scenario's computation delay (the plant server uses 0: over
/// a network the delay is real). A setting out of range (a scenario changed after it was
/// prepared) is the scenario's located error.
pub fn new_sim_robot<const N: usize>(
    p: &Prepared<N>,
    delay_samples: Option<usize>,
) -> Result<SimRobot<N>, ScenarioError> {
    let sc = &p.scenario;
    let r0 = p.table.sample(0);
    let mut actuators = sc.actuators;
    if let Some(d) = delay_samples {
        actuators.delay_samples = d;
    }
    SimRobot::new(
        p.plant.clone(),
        p.plant_unloaded.clone(),
        r0.q,
        r0.x,
        p.table.ts,
        sc.sensors,
        actuators,
        sc.integrator,
        &sc.plant.disturbance,
        sc.seed,
    )
    .map_err(|e| sc.located(e))
}

/// The in-process simulated plant.
pub struct SimPlant<const N: usize> {
    sim: SimRobot<N>,
    table: Arc<ReferenceTable<N>>,
    ts: f64,
    /// Plant sample index: the state is at `step · T_s`.
    step: u64,
    /// Step at which the current sample was measured.
    measured: Option<u64>,
    held: Vector<N>,
}

impl<const N: usize> SimPlant<N> {
    /// The scenario's simulated robot (sensors, actuators, delay as configured); a setting out
    /// of range is the scenario's located error.
    pub fn new(p: &Prepared<N>) -> Result<Self, ScenarioError> {
        Ok(Self {
            sim: new_sim_robot(p, None)?,
            table: p.table.clone(),
            ts: p.table.ts,
            step: 0,
            measured: None,
            held: Vector::<N>::zeros(),
        })
    }

    /// The simulated robot (true state, speed-limit counters).
    pub fn sim(&self) -> &SimRobot<N> {
        &self.sim
    }

    #[inline]
    fn advance_one(&mut self, torque: &Vector<N>) -> Result<(), RobotError> {
        if self.measured != Some(self.step) {
            self.sim.measure();
        }
        let k = self.step as usize;
        self.sim.set_carrying(self.table.sample(k).carrying);
        self.sim.command(torque);
        let t = self.step as f64 * self.ts;
        self.sim.advance(t).map_err(|error| RobotError::Plant { t, error })?;
        self.step += 1;
        Ok(())
    }
}

impl<const N: usize> RobotInterface<N> for SimPlant<N> {
    fn describe(&self) -> String {
        "in-process simulation".into()
    }

    fn start(&mut self, _timeout: Duration) -> Result<Measurement<N>, RobotError> {
        self.measured = Some(0);
        Ok(Measurement::new(self.sim.measure(), 0))
    }

    #[inline]
    fn read(&mut self, cycle: u64) -> Result<Option<Measurement<N>>, RobotError> {
        while self.step < cycle {
            let held = self.held;
            self.advance_one(&held)?;
        }
        if self.measured == Some(self.step) {
            return Ok(None);
        }
        let m = self.sim.measure();
        self.measured = Some(self.step);
        Ok(Some(Measurement::new(m, self.step)))
    }

    #[inline]
    fn write(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        self.held = cmd.torque;
        self.advance_one(&cmd.torque)
    }

    fn stop(&mut self, cmd: &Command<N>) -> Result<(), RobotError> {
        self.held = cmd.torque;
        Ok(())
    }
}
