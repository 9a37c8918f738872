//! The running FMU, without C: an [`Instance`] holds the variables' values and, once
//! initialized, the model — a controller (reference table, velocity filter, control law) or
//! the simulated robot — and advances it one control period per [`Instance::do_step`]. The C
//! functions of [`crate::fmi`] are thin skins over these methods.
//!
//! One communication step is one control period, in the order of `pkm simulate`'s loop:
//!
//! - **controller**, step `k` (`t = k·T_s`): the measured joints (inputs) → the velocity filter
//!   (backward difference through a first-order low-pass, started at the first measurement)
//!   → the law with the reference's sample `k` → the commanded torques (outputs, held over the
//!   step);
//! - **plant**, step `k`: the torques (inputs) → the actuators (saturation, delay) → the plant
//!   integrated over `[t, t + T_s]` → the sensors sample the new state (outputs at `t + T_s`).
//!
//! A master that, within each step, sets the controller's inputs from the plant's outputs,
//! steps the controller, then sets the plant's inputs from the controller's outputs and steps
//! the plant (Gauss-Seidel) reproduces `pkm simulate` bit for bit.

use std::ops::ControlFlow;
use std::sync::Arc;

use pkm_control::filter::VelocityEstimator;
use pkm_control::{Controller, JointState};
use pkm_model::{AnyRobot, Robot, Vector};
use pkm_sim::robot::{PeriodEnd, SimRobot};
use pkm_traj::reference::ReferenceTable;

use crate::spec::{prepare, Causality, FmuKind, FmuSpec, Role, Signal, Target, Var};
use crate::FmuError;

/// The FMI state machine, as far as a co-simulation FMU without event mode has it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// After instantiation or reset: parameters and inputs may be set.
    Instantiated,
    /// Between `fmi3EnterInitializationMode` and `fmi3ExitInitializationMode`.
    Initialization,
    /// Stepping.
    Step,
    /// After `fmi3Terminate`.
    Terminated,
    /// After a call returned an error: only reset, terminate, free and reads are allowed.
    Failed,
}

struct CtrlModel<const N: usize> {
    law: Box<dyn Controller<N>>,
    table: Arc<ReferenceTable<N>>,
    filter: Option<VelocityEstimator<N>>,
    fc: f64,
    ts: f64,
    k: usize,
}

struct PlantModel<const N: usize> {
    sim: Box<SimRobot<N>>,
    table: Arc<ReferenceTable<N>>,
    k: usize,
    applied: Vector<N>,
}

enum Running {
    Ctrl3(CtrlModel<3>),
    Ctrl4(CtrlModel<4>),
    Plant3(PlantModel<3>),
    Plant4(PlantModel<4>),
}

/// One FMU instance.
pub struct Instance {
    spec: FmuSpec,
    vars: Vec<Var>,
    /// `vr → index into vars`, `u32::MAX` where no variable has that reference.
    by_vr: Vec<u32>,
    values: Vec<f64>,
    /// Indices of the inputs by joint, of the outputs by (signal, element).
    inputs: Vec<usize>,
    outputs: Vec<(Signal, usize, usize)>,
    n: usize,
    steps: usize,
    ts: f64,
    state: State,
    running: Option<Running>,
    /// The step the model is at (communication points are `k·T_s`).
    k: usize,
}

fn fail(msg: impl Into<String>) -> FmuError {
    FmuError::Usage(msg.into())
}

impl Instance {
    /// A new instance of `spec`, in the `Instantiated` state with every variable at its start
    /// value. Prepares the scenario once to learn the robot's joints and the reference's
    /// first sample.
    pub fn new(spec: FmuSpec) -> Result<Self, FmuError> {
        let robot = spec.robot()?;
        let ts = spec.ts();
        let (n, q0, adapts, slides, steps) = match &robot {
            AnyRobot::Three(r) => probe(&spec, (**r).clone(), ts)?,
            AnyRobot::Four(r) => probe(&spec, (**r).clone(), ts)?,
        };
        let vars = spec.variables(n, &q0, adapts, slides);
        let max_vr = vars.iter().map(|v| v.vr).max().unwrap_or(0) as usize;
        let mut by_vr = vec![u32::MAX; max_vr + 1];
        for (i, v) in vars.iter().enumerate() {
            by_vr[v.vr as usize] = i as u32;
        }
        let values = vars.iter().map(|v| v.start).collect();
        let inputs = (0..n)
            .map(|j| {
                vars.iter()
                    .position(|v| v.role == Role::Input(j))
                    .expect("every joint has an input")
            })
            .collect();
        let outputs = vars
            .iter()
            .enumerate()
            .filter_map(|(i, v)| match v.role {
                Role::Output(s, e) => Some((s, e, i)),
                _ => None,
            })
            .collect();
        Ok(Self {
            spec,
            vars,
            by_vr,
            values,
            inputs,
            outputs,
            n,
            steps,
            ts,
            state: State::Instantiated,
            running: None,
            k: 0,
        })
    }

    /// The variables.
    pub fn variables(&self) -> &[Var] {
        &self.vars
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.n
    }

    /// Number of control steps the FMU's reference serves.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The spec.
    pub fn spec(&self) -> &FmuSpec {
        &self.spec
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Marks the instance failed (after an error a master must reset or free it).
    pub fn set_failed(&mut self) {
        self.state = State::Failed;
    }

    fn index(&self, vr: u32) -> Result<usize, FmuError> {
        match self.by_vr.get(vr as usize) {
            Some(&i) if i != u32::MAX => Ok(i as usize),
            _ => Err(fail(format!(
                "value reference {vr} is not a Float64 variable of this FMU (see modelDescription.xml)"
            ))),
        }
    }

    /// Reads Float64 values. Allowed in every state but after termination of a failed
    /// instance's model (reads stay allowed: they help find out what happened).
    pub fn get(&mut self, vrs: &[u32], out: &mut [f64]) -> Result<(), FmuError> {
        if vrs.len() != out.len() {
            return Err(fail(format!(
                "fmi3GetFloat64: {} value references but room for {} values (this FMU has scalars only)",
                vrs.len(),
                out.len()
            )));
        }
        if self.state == State::Initialization && self.running.is_none() {
            // outputs computed at initialization (`calculated`) are asked for: build now
            self.build()?;
        }
        for (vr, o) in vrs.iter().zip(out.iter_mut()) {
            let i = self.index(*vr)?;
            *o = if self.vars[i].causality == Causality::Independent {
                self.k as f64 * self.ts
            } else {
                self.values[i]
            };
        }
        Ok(())
    }

    /// Sets Float64 values: inputs in any state but terminated, parameters (`fixed`) only
    /// before initialization ends; every value finite.
    pub fn set(&mut self, vrs: &[u32], vals: &[f64]) -> Result<(), FmuError> {
        if vrs.len() != vals.len() {
            return Err(fail(format!(
                "fmi3SetFloat64: {} value references but {} values (this FMU has scalars only)",
                vrs.len(),
                vals.len()
            )));
        }
        for (vr, x) in vrs.iter().zip(vals) {
            let i = self.index(*vr)?;
            let v = &self.vars[i];
            match v.causality {
                Causality::Input => {
                    if self.state == State::Terminated {
                        return Err(fail(format!("{}: the instance is terminated", v.name)));
                    }
                }
                Causality::Parameter => {
                    if !matches!(self.state, State::Instantiated | State::Initialization) {
                        return Err(fail(format!(
                            "{} is a fixed parameter: set it before fmi3ExitInitializationMode (now {:?})",
                            v.name, self.state
                        )));
                    }
                }
                Causality::Output | Causality::Independent => {
                    return Err(fail(format!(
                        "{} is an {}: it cannot be set",
                        v.name,
                        v.causality.as_str()
                    )));
                }
            }
            if !x.is_finite() {
                return Err(fail(format!("{} = {x}: a finite number is required", v.name)));
            }
        }
        for (vr, x) in vrs.iter().zip(vals) {
            let i = self.index(*vr)?;
            if self.vars[i].causality == Causality::Parameter && self.values[i] != *x {
                // the model is rebuilt with the new value
                self.running = None;
            }
            self.values[i] = *x;
        }
        Ok(())
    }

    /// `fmi3EnterInitializationMode`: the start time must be 0 (the reference starts there).
    pub fn enter_initialization(&mut self, start_time: f64, stop_time: Option<f64>) -> Result<(), FmuError> {
        if self.state != State::Instantiated {
            return Err(fail(format!("fmi3EnterInitializationMode in state {:?}", self.state)));
        }
        if start_time != 0.0 {
            return Err(fail(format!(
                "startTime = {start_time}: the scenario's reference starts at 0 s (use startTime = 0)"
            )));
        }
        if let Some(stop) = stop_time {
            let end = self.steps as f64 * self.ts;
            if stop.is_nan() || stop > end * (1.0 + 1e-12) {
                return Err(fail(format!(
                    "stopTime = {stop} s: the FMU's reference ends at {end} s (export it with a longer --duration)"
                )));
            }
        }
        self.state = State::Initialization;
        Ok(())
    }

    /// `fmi3ExitInitializationMode`: builds the model with the parameters' values.
    pub fn exit_initialization(&mut self) -> Result<(), FmuError> {
        if self.state != State::Initialization {
            return Err(fail(format!("fmi3ExitInitializationMode in state {:?}", self.state)));
        }
        if self.running.is_none() {
            self.build()?;
        }
        self.state = State::Step;
        Ok(())
    }

    /// Builds the model from the spec and the parameters' current values.
    fn build(&mut self) -> Result<(), FmuError> {
        let edits: Vec<(Target, &[crate::spec::Seg], f64)> = self
            .vars
            .iter()
            .zip(&self.values)
            .filter_map(|(v, x)| match &v.role {
                Role::Param(t, p) => Some((*t, p.as_slice(), *x)),
                _ => None,
            })
            .collect();
        let (sc, cfg) = self.spec.edited(&edits)?;
        let robot = pkm_sim::run::load_robot(&sc, None).map_err(|e| FmuError::Scenario(e.to_string()))?;
        let running = match (&self.spec.kind, robot) {
            (FmuKind::Controller { .. }, AnyRobot::Three(r)) => Running::Ctrl3(ctrl(*r, &sc, cfg.as_ref())?),
            (FmuKind::Controller { .. }, AnyRobot::Four(r)) => Running::Ctrl4(ctrl(*r, &sc, cfg.as_ref())?),
            (FmuKind::Plant, AnyRobot::Three(r)) => Running::Plant3(plant(*r, &sc)?),
            (FmuKind::Plant, AnyRobot::Four(r)) => Running::Plant4(plant(*r, &sc)?),
        };
        self.running = Some(running);
        self.k = 0;
        self.publish_initial();
        Ok(())
    }

    /// Outputs at initialization: the plant's first measurement; the controller's desired
    /// joints at `t = 0` (its torques stay at their start value 0 until the first step).
    fn publish_initial(&mut self) {
        let mut running = self.running.take();
        match running.as_mut() {
            Some(Running::Plant3(p)) => {
                let m = p.sim.measure();
                self.publish_plant(p, &m);
            }
            Some(Running::Plant4(p)) => {
                let m = p.sim.measure();
                self.publish_plant(p, &m);
            }
            Some(Running::Ctrl3(c)) => self.publish_desired(&c.table, 0),
            Some(Running::Ctrl4(c)) => self.publish_desired(&c.table, 0),
            None => {}
        }
        self.running = running;
    }

    fn publish_desired<const N: usize>(&mut self, table: &ReferenceTable<N>, k: usize) {
        let s = table.sample(k.min(self.steps.saturating_sub(1)));
        for &(sig, e, i) in &self.outputs {
            if sig == Signal::Desired {
                self.values[i] = s.q[e];
            }
        }
    }

    fn publish_plant<const N: usize>(&mut self, p: &PlantModel<N>, m: &JointState<N>) {
        let pose = p.sim.true_pose();
        for &(sig, e, i) in &self.outputs {
            self.values[i] = match sig {
                Signal::MeasuredJoint => m.q[e],
                Signal::MeasuredVelocity => m.qd[e],
                Signal::TrueJoint => p.sim.q[e],
                Signal::TruePose => pose[e],
                Signal::AppliedTorque => p.applied[e],
                _ => self.values[i],
            };
        }
    }

    /// `fmi3DoStep` from `t` over `h`: `h` must be the control period and `t` the model's
    /// current communication point.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), FmuError> {
        if self.state != State::Step {
            return Err(fail(format!(
                "fmi3DoStep in state {:?} (after fmi3ExitInitializationMode only)",
                self.state
            )));
        }
        if (h - self.ts).abs() > 1e-9 * self.ts {
            return Err(fail(format!(
                "communicationStepSize = {h} s: this FMU steps at its control period {} s only (fixedInternalStepSize)",
                self.ts
            )));
        }
        let expected = self.k as f64 * self.ts;
        if (t - expected).abs() > 1e-3 * self.ts {
            return Err(fail(format!(
                "currentCommunicationPoint = {t} s: the FMU is at {expected} s (step {}); steps cannot be skipped or repeated",
                self.k
            )));
        }
        if self.k >= self.steps {
            return Err(fail(format!(
                "t = {t} s: the FMU's reference ends at {} s (export it with a longer --duration)",
                self.steps as f64 * self.ts
            )));
        }
        let mut running = self.running.take();
        let r = match running.as_mut() {
            Some(Running::Ctrl3(c)) => self.step_ctrl(c),
            Some(Running::Ctrl4(c)) => self.step_ctrl(c),
            Some(Running::Plant3(p)) => self.step_plant(p),
            Some(Running::Plant4(p)) => self.step_plant(p),
            None => Err(fail("the model is not built")),
        };
        self.running = running;
        if r.is_ok() {
            self.k += 1;
        }
        r
    }

    fn input<const N: usize>(&self) -> Vector<N> {
        let mut v = Vector::<N>::zeros();
        for j in 0..N {
            v[j] = self.values[self.inputs[j]];
        }
        v
    }

    fn step_ctrl<const N: usize>(&mut self, c: &mut CtrlModel<N>) -> Result<(), FmuError> {
        let q = self.input::<N>();
        let filter = c.filter.get_or_insert_with(|| VelocityEstimator::new(q, c.ts, c.fc));
        let qd = filter.update(&q);
        let k = c.k;
        let reference = c.table.reference(k);
        let mut tau = Vector::<N>::zeros();
        let t = k as f64 * c.ts;
        c.law
            .step(t, &JointState { q, qd }, &reference, &mut tau)
            .map_err(|e| FmuError::Run(format!("controller at t = {t:.4} s: {e}")))?;
        c.k += 1;
        let s = c.law.sliding_variable();
        let th = c.law.estimates();
        for &(sig, e, i) in &self.outputs {
            match sig {
                Signal::Torque => self.values[i] = tau[e],
                Signal::Sliding => self.values[i] = s.map_or(0.0, |s| s[e]),
                Signal::Estimate => self.values[i] = th.map_or(0.0, |th| th[e]),
                Signal::Desired => self.values[i] = reference.q[e],
                _ => {}
            }
        }
        Ok(())
    }

    fn step_plant<const N: usize>(&mut self, p: &mut PlantModel<N>) -> Result<(), FmuError> {
        let tau = self.input::<N>();
        let k = p.k;
        let t = k as f64 * self.ts;
        let mut applied = p.applied;
        let end = p
            .sim
            .period(t, p.table.sample(k).carrying, &tau, |_, a| {
                applied = *a;
                ControlFlow::<std::convert::Infallible>::Continue(())
            })
            .map_err(|e| FmuError::Run(format!("plant failure at t = {t:.4} s: {e}")))?;
        p.applied = applied;
        p.k += 1;
        let m = match end {
            PeriodEnd::Measured(m) => m,
            PeriodEnd::Stopped(never) => match never {},
        };
        self.publish_plant(p, &m);
        Ok(())
    }

    /// `fmi3Terminate`.
    pub fn terminate(&mut self) -> Result<(), FmuError> {
        match self.state {
            State::Step | State::Failed | State::Initialization => {
                self.state = State::Terminated;
                Ok(())
            }
            s => Err(fail(format!("fmi3Terminate in state {s:?}"))),
        }
    }

    /// `fmi3Reset`: back to the instantiated state, every variable at its start value.
    pub fn reset(&mut self) {
        self.values = self.vars.iter().map(|v| v.start).collect();
        self.running = None;
        self.k = 0;
        self.state = State::Instantiated;
    }
}

type Probe = (usize, Vec<f64>, bool, bool, usize);

fn probe<const N: usize>(spec: &FmuSpec, robot: Robot<N>, ts: f64) -> Result<Probe, FmuError> {
    let p = prepare(robot, &spec.scenario)?;
    let q0 = p.table.sample(0).q.as_slice().to_vec();
    let (adapts, slides) = match spec.controller_config() {
        Some(cfg) => {
            let law = pkm_control::build(cfg, &p.robot, ts).map_err(|e| FmuError::Scenario(e.to_string()))?;
            (law.estimates().is_some(), law.sliding_variable().is_some())
        }
        None => (false, false),
    };
    Ok((N, q0, adapts, slides, p.table.steps))
}

fn ctrl<const N: usize>(
    robot: Robot<N>,
    sc: &pkm_sim::scenario::Scenario,
    cfg: Option<&pkm_control::ControllerConfig>,
) -> Result<CtrlModel<N>, FmuError> {
    let cfg = cfg.ok_or_else(|| fail("no controller configuration"))?;
    let ts = 1.0 / sc.control_rate;
    let p = prepare(robot, sc)?;
    let law = pkm_control::build(cfg, &p.robot, ts).map_err(|e| FmuError::Parameter(e.to_string()))?;
    Ok(CtrlModel {
        law,
        table: p.table.clone(),
        filter: None,
        fc: sc.sensors.velocity_cutoff_hz,
        ts,
        k: 0,
    })
}

fn plant<const N: usize>(robot: Robot<N>, sc: &pkm_sim::scenario::Scenario) -> Result<PlantModel<N>, FmuError> {
    let p = prepare(robot, sc)?;
    let sim = p.sim_robot(None).map_err(|e| FmuError::Parameter(e.to_string()))?;
    Ok(PlantModel {
        sim: Box::new(sim),
        table: p.table.clone(),
        k: 0,
        applied: Vector::<N>::zeros(),
    })
}
