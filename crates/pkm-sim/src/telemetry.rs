//! A hook for a run's telemetry (`pkm simulate --live` / `--record`): every control step, as
//! the simulator ran it, given to an observer that the caller supplies ([`Telemetry`]). The
//! simulator does not encode, serve or record anything itself (the `pkm-live` crate does);
//! without a [`Telemetry`] in [`crate::run::RunControl`] the loop does nothing more than
//! before. An observer may also set the controller's tunable gains at a step's boundary
//! ([`StepObserver::tune`]: `pkm simulate --tune`), as a real-time loop's tuning does.

use pkm_control::ControllerConfig;

use crate::scenario::Scenario;

/// One control step, as the simulator ran it, before the plant moves: the values the run's
/// CSV series holds at its rows, at every step. Vectors have one entry per joint (the
/// estimates one per parameter).
pub struct StepView<'a> {
    /// Control step index.
    pub cycle: u64,
    /// Its time `cycle · T_s` (s).
    pub t: f64,
    /// The measured joints the controller used (rad).
    pub q: &'a [f64],
    /// The true joints (rad).
    pub q_true: &'a [f64],
    /// Desired joints (rad).
    pub q_d: &'a [f64],
    /// Desired pose (m, m, m, rad).
    pub x_d: &'a [f64],
    /// The forward model of the measured joints, as the simulator computed it, at the steps it
    /// does (every record step, hence every row of the series, and every 10 ms); `None` at the
    /// others.
    pub x: Option<&'a [f64]>,
    /// The true pose (m, m, m, rad).
    pub x_true: &'a [f64],
    /// The torques applied (saturated) over the period (N·m).
    pub tau: &'a [f64],
    /// The controller's sliding variable (laws that have one).
    pub s: Option<&'a [f64]>,
    /// The controller's estimates (adaptive laws).
    pub theta: Option<&'a [f64]>,
}

/// The controller's tunable gains between two steps ([`StepObserver::tune`]): each one's
/// per-joint values, by its index among the law's tunable gains
/// ([`pkm_control::tunable::tunable_gains`]).
pub trait GainAccess {
    /// The law's tunable gains, in index order.
    fn names(&self) -> &'static [&'static str];
    /// The values of gain `index` (one per joint), to read or write; `None` past the last.
    fn gain(&mut self, index: usize) -> Option<&mut [f64]>;
}

/// Receives every step of one run.
pub trait StepObserver: Send {
    /// One step (called from the run's loop: what it does, the loop waits for).
    fn step(&mut self, v: &StepView<'_>);
    /// After the run's last step, with the number of steps done.
    fn finish(self: Box<Self>, steps: u64);
    /// Whether this observer changes the controller's gains while the run goes
    /// (`pkm simulate --tune`); then [`StepObserver::tune`] is called before every step.
    fn tunes(&self) -> bool {
        false
    }
    /// Before the controller's step `cycle`: may set its tunable gains (a value written must
    /// have been checked: [`pkm_control::tunable::TuningBounds::check`]).
    fn tune(&mut self, _cycle: u64, _gains: &mut dyn GainAccess) {}
}

/// What a run is, for its observer.
pub struct RunStart<'a> {
    /// The scenario (resolved).
    pub scenario: &'a Scenario,
    /// The controller's label.
    pub label: &'a str,
    /// Its configuration.
    pub config: &'a ControllerConfig,
    /// Degrees of freedom.
    pub dof: usize,
}

/// Makes the observers of a batch's runs (shared by the runs' threads).
pub trait Telemetry: Sync {
    /// The observer of the run `run`, or none.
    fn observer(&self, run: &RunStart<'_>) -> Option<Box<dyn StepObserver>>;
}
