//! `pkm simulate --live` / `--record`: the simulator's steps ([`pkm_sim::telemetry`]) as
//! frames, served and recorded as a loop's are, with the true state on a channel of its own
//! (`/pkm/truth`).
//!
//! A simulation is not a real-time loop: its frames are never dropped (the run waits for the
//! pump when the ring is full), so a recording holds every control step. With `--live` the
//! run is paced (by default at real time, a viewer can follow it; [`Pace`]); a recording
//! alone runs as fast as it can. The timing channel has what a simulation has: lateness,
//! period and compute 0, no round trip, the state `running`, the counters 0.
//!
//! With `--tune` a client sets the controller's tunable gains as in a real-time run
//! ([`crate::tune`]): the same checks, the same ring, the same ramp, applied at the boundary of
//! the step the audit log names ([`StepObserver::tune`]), so that a simulation tuned live
//! equals, to the last bit, one whose change is scheduled at that step.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use pkm_control::tunable::Tunable;
use pkm_model::{Robot, Theta, Vector};
use pkm_rt::tuning::{TuningRx, MAX_TUNABLE};
use pkm_rt::Frame;
use pkm_sim::telemetry::{GainAccess, RunStart, StepObserver, StepView, Telemetry};
use serde_json::json;

use crate::channels::{arr, to_bytes, Encoded, Encoder, SIM_CHANNELS};
use crate::ring::{ring, Sink, Source};
use crate::tune::{start_tuning, SharedTuner, TuneContext};
use crate::{Feed, LiveConfig, LiveError, LiveSession, LiveSummary, RunInfo};

/// How fast a simulation with a live view runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// As fast as it can.
    Max,
    /// This many simulated seconds per second of wall time (1: real time).
    Speed(f64),
}

impl std::str::FromStr for Pace {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "max" {
            return Ok(Pace::Max);
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 && v <= 1000.0 => Ok(Pace::Speed(v)),
            _ => Err(format!(
                "{s}: allowed `max` (as fast as it runs) or a speed above 0 up to 1000 (simulated seconds per second; 1: real time)"
            )),
        }
    }
}

/// One simulated step: the loop's frame, the simulator's measured pose where it computed it,
/// the true joints and pose.
#[derive(Clone, Copy, Debug)]
pub struct SimFrame<const N: usize> {
    /// The loop's values (timing 0, the counters 0).
    pub base: Frame<N>,
    /// The simulator's forward model of the measured joints, at the steps it computes it.
    pub x: Option<Vector<N>>,
    /// True joints (rad).
    pub q_true: Vector<N>,
    /// True pose (m, m, m, rad).
    pub x_true: Vector<N>,
}

impl<const N: usize> SimFrame<N> {
    /// The frame of a step.
    pub fn of(v: &StepView<'_>) -> Self {
        let vec = |s: &[f64]| Vector::<N>::from_fn(|i, _| s.get(i).copied().unwrap_or(f64::NAN));
        let base = Frame {
            cycle: v.cycle,
            t: v.t,
            q: vec(v.q),
            q_d: vec(v.q_d),
            x_d: vec(v.x_d),
            tau: vec(v.tau),
            s: v.s.map_or(Vector::<N>::repeat(f64::NAN), vec),
            theta: v.theta.map_or(Theta::repeat(f64::NAN), |t| {
                Theta::from_fn(|i, _| t.get(i).copied().unwrap_or(f64::NAN))
            }),
            ..Frame::empty()
        };
        Self {
            base,
            x: v.x.map(vec),
            q_true: vec(v.q_true),
            x_true: vec(v.x_true),
        }
    }
}

struct SimFeed<const N: usize> {
    source: Source<SimFrame<N>>,
    enc: Encoder<N>,
    period_ns: u64,
}

impl<const N: usize> Feed for SimFeed<N> {
    type Frame = SimFrame<N>;
    fn pop(&mut self) -> Option<SimFrame<N>> {
        self.source.pop()
    }
    fn cycle(f: &SimFrame<N>) -> u64 {
        f.base.cycle
    }
    fn encode(&mut self, f: &SimFrame<N>) -> Encoded {
        let mut e = self.enc.encode_with_pose(&f.base, f.x, self.period_ns);
        let truth = json!({
            "cycle": f.base.cycle, "t": f.base.t,
            "q": arr(&f.q_true), "x": arr(&f.x_true),
            "e_q": arr(&(f.q_true - f.base.q_d)), "e_c": arr(&(f.x_true - f.base.x_d)),
        });
        e.payloads.push(to_bytes(&truth));
        e
    }
    fn dropped(&self) -> u64 {
        self.source.dropped()
    }
    fn abandoned(&self) -> bool {
        self.source.is_abandoned()
    }
    fn is_empty(&self) -> bool {
        self.source.is_empty()
    }
}

/// The simulator's gains as a [`Tunable`] for the tuning ring: copied in before the ring's
/// step, copied back after it (bit for bit; nothing allocates).
struct Copied<const N: usize> {
    names: &'static [&'static str],
    gains: [Option<Vector<N>>; MAX_TUNABLE],
}

impl<const N: usize> Copied<N> {
    fn load(access: &mut dyn GainAccess) -> Self {
        let mut gains = [None; MAX_TUNABLE];
        for (i, g) in gains.iter_mut().enumerate() {
            *g = access
                .gain(i)
                .filter(|v| v.len() == N)
                .map(|v| Vector::<N>::from_fn(|j, _| v[j]));
        }
        Self {
            names: access.names(),
            gains,
        }
    }

    fn store(&self, access: &mut dyn GainAccess) {
        for (i, g) in self.gains.iter().enumerate() {
            if let (Some(g), Some(v)) = (g, access.gain(i)) {
                v.copy_from_slice(g.as_slice());
            }
        }
    }
}

impl<const N: usize> Tunable<N> for Copied<N> {
    fn tunable(&self) -> &'static [&'static str] {
        self.names
    }
    fn gain_mut(&mut self, index: usize) -> Option<&mut Vector<N>> {
        self.gains.get_mut(index)?.as_mut()
    }
}

/// The observer of one run: pushes its frames (waiting for room), paces the run, and with
/// `--tune` takes the gain changes at each step's boundary.
struct SimObserver<const N: usize> {
    sink: Sink<SimFrame<N>>,
    pace: Pace,
    start: Option<Instant>,
    tuning: Option<TuningRx<N>>,
}

impl<const N: usize> StepObserver for SimObserver<N> {
    fn tunes(&self) -> bool {
        self.tuning.is_some()
    }

    fn tune(&mut self, cycle: u64, gains: &mut dyn GainAccess) {
        if let Some(rx) = self.tuning.as_mut() {
            let mut copied = Copied::<N>::load(gains);
            rx.apply(cycle, &mut copied);
            copied.store(gains);
        }
    }

    fn step(&mut self, v: &StepView<'_>) {
        self.sink.push(SimFrame::of(v));
        if let Pace::Speed(speed) = self.pace {
            let start = *self.start.get_or_insert_with(Instant::now);
            let due = Duration::from_secs_f64(v.t / speed);
            let now = start.elapsed();
            // sleep when a millisecond or more ahead (about 1000 sleeps per second)
            if due > now + Duration::from_millis(1) {
                std::thread::sleep(due - now);
            }
        }
    }

    fn finish(self: Box<Self>, _steps: u64) {
        // the sink is dropped: the pump reads what is left and sees the run is over
    }
}

/// One run of a `pkm simulate` to serve or record.
pub struct SimRun<'a> {
    /// The controller's label.
    pub label: String,
    /// What the run is.
    pub info: RunInfo,
    /// Where to serve, what to record.
    pub config: LiveConfig,
    /// With `--tune`: its controller and bounds (a run served live, alone).
    pub tune: Option<TuneContext<'a>>,
}

/// A run's session, and its tuner with `--tune`.
struct SimSession {
    label: String,
    session: LiveSession,
    tuner: Option<SharedTuner>,
}

/// The live sessions of a `pkm simulate` (one per run), handed to the runs as observers.
pub struct SimTelemetry {
    dof: usize,
    observers: Mutex<BTreeMap<String, Box<dyn StepObserver>>>,
    sessions: Vec<SimSession>,
    save: bool,
}

/// What a run's session did: its summary, and where `--tune-save` wrote the gains at the end.
pub struct SimSummary {
    /// The run's label.
    pub label: String,
    /// The session's summary (with the tuning's audit log).
    pub summary: LiveSummary,
    /// The scenario file of the gains at the end (`--tune-save`).
    pub saved: Option<PathBuf>,
}

impl Telemetry for SimTelemetry {
    fn observer(&self, run: &RunStart<'_>) -> Option<Box<dyn StepObserver>> {
        if run.dof != self.dof {
            return None;
        }
        self.observers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(run.label)
    }
}

impl SimTelemetry {
    /// Starts one session per run, on `robot` (the forward model of the measured joints where
    /// the simulator did not compute it); the runs with a [`SimRun::tune`] tunable, their
    /// gains at the end saved to `tune_save` (`--tune-save`). Every ring is lossless.
    pub fn start<const N: usize>(
        robot: &Robot<N>,
        runs: Vec<SimRun<'_>>,
        pace: Pace,
        tune_save: Option<PathBuf>,
    ) -> Result<Self, LiveError> {
        let mut observers: BTreeMap<String, Box<dyn StepObserver>> = BTreeMap::new();
        let mut sessions = Vec::new();
        for run in runs {
            let (label, info, cfg) = (run.label, run.info, run.config);
            let (rx, tuner) = match run.tune {
                Some(ctx) => {
                    let (rx, tuner) = start_tuning(robot, info.rate_hz, ctx, tune_save.clone())?;
                    (Some(rx), Some(tuner))
                }
                None => (None, None),
            };
            let (mut sink, source) = ring::<SimFrame<N>>(cfg.ring);
            sink.set_lossless(true);
            let rate = info.rate_hz.max(1);
            let feed = SimFeed {
                source,
                enc: Encoder::new(robot.clone()),
                period_ns: 1_000_000_000 / rate as u64,
            };
            let session = LiveSession::start_feed(&cfg, &SIM_CHANNELS, N, &info, feed, tuner.clone())?;
            observers.insert(
                label.clone(),
                Box::new(SimObserver {
                    sink,
                    pace,
                    start: None,
                    tuning: rx,
                }),
            );
            sessions.push(SimSession { label, session, tuner });
        }
        Ok(Self {
            dof: N,
            observers: Mutex::new(observers),
            sessions,
            save: tune_save.is_some(),
        })
    }

    /// The sessions (label, session), e.g. for their addresses.
    pub fn sessions(&self) -> impl Iterator<Item = (&str, &LiveSession)> {
        self.sessions.iter().map(|s| (s.label.as_str(), &s.session))
    }

    /// After the runs: ends every session (a run that did not start has no frame), completes
    /// the recordings, writes the gains at the end with `--tune-save`; the summaries of the
    /// sessions that ended well, and the first failure (a recording not completed, the gains
    /// not saved), if any.
    pub fn finish(self) -> (Vec<SimSummary>, Option<LiveError>) {
        // observers of runs that never started: their sinks go, their pumps end
        drop(self.observers);
        let mut out = Vec::new();
        let mut first_error = None;
        for s in self.sessions {
            match s.session.finish() {
                Ok(summary) => {
                    let saved = match (&s.tuner, self.save) {
                        (Some(t), true) => match t.lock().unwrap_or_else(|e| e.into_inner()).save() {
                            Ok(p) => Some(p),
                            Err(e) => {
                                first_error.get_or_insert(LiveError::Record(format!("--tune-save: {e}")));
                                None
                            }
                        },
                        _ => None,
                    };
                    out.push(SimSummary {
                        label: s.label,
                        summary,
                        saved,
                    });
                }
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        (out, first_error)
    }
}
