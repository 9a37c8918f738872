//! The simulated robot of `pkm-sim` behind [`RobotInterface`], in-process: one control
//! period of the plant per command ([`SimRobot::period`], the simulator's own period), so that
//! a lockstep run against it reproduces `pkm simulate` bit for bit. When the loop skips cycles
//! (overruns) the plant still advances through them with the last torque held, as a real robot
//! would.

use std::convert::Infallible;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::Duration;

use pkm_control::JointState;
use pkm_model::Vector;
use pkm_rt::{Command, Measurement, RobotError, RobotInterface};
use pkm_sim::robot::{PeriodEnd, SimRobot};
use pkm_sim::run::Prepared;
use pkm_sim::scenario::ScenarioError;
use pkm_traj::reference::ReferenceTable;

/// The in-process simulated plant.
pub struct SimPlant<const N: usize> {
    sim: SimRobot<N>,
    table: Arc<ReferenceTable<N>>,
    ts: f64,
    /// Plant sample index: the state is at `step · T_s`.
    step: u64,
    /// The measurement of the current sample (taken at the end of the last period).
    meas: JointState<N>,
    /// Whether [`RobotInterface::read`] has handed `meas` out already.
    read: bool,
    held: Vector<N>,
}

impl<const N: usize> SimPlant<N> {
    /// The scenario's simulated robot (sensors, actuators, delay as configured); a setting out
    /// of range is the scenario's located error.
    pub fn new(p: &Prepared<N>) -> Result<Self, ScenarioError> {
        let mut sim = p.sim_robot(None)?;
        let meas = sim.measure();
        Ok(Self {
            sim,
            table: p.table.clone(),
            ts: p.table.ts,
            step: 0,
            meas,
            read: false,
            held: Vector::<N>::zeros(),
        })
    }

    /// The simulated robot (true state, speed-limit counters).
    pub fn sim(&self) -> &SimRobot<N> {
        &self.sim
    }

    #[inline]
    fn advance_one(&mut self, torque: &Vector<N>) -> Result<(), RobotError> {
        let t = self.step as f64 * self.ts;
        let carrying = self.table.sample(self.step as usize).carrying;
        let no_observer = |_: &SimRobot<N>, _: &Vector<N>| ControlFlow::<Infallible>::Continue(());
        match self.sim.period(t, carrying, torque, no_observer) {
            Ok(PeriodEnd::Measured(m)) => self.meas = m,
            Ok(PeriodEnd::Stopped(never)) => match never {},
            Err(error) => return Err(RobotError::Plant { t, error }),
        }
        self.step += 1;
        self.read = false;
        Ok(())
    }
}

impl<const N: usize> RobotInterface<N> for SimPlant<N> {
    fn describe(&self) -> String {
        "in-process simulation".into()
    }

    fn start(&mut self, _timeout: Duration) -> Result<Measurement<N>, RobotError> {
        self.read = true;
        Ok(Measurement::new(self.meas, self.step))
    }

    #[inline]
    fn read(&mut self, cycle: u64) -> Result<Option<Measurement<N>>, RobotError> {
        while self.step < cycle {
            let held = self.held;
            self.advance_one(&held)?;
        }
        if self.read {
            return Ok(None);
        }
        self.read = true;
        Ok(Some(Measurement::new(self.meas, self.step)))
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
