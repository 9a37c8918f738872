//! `pkm simulate --live` / `--record`: the simulator's steps ([`pkm_sim::telemetry`]) as
//! frames, served and recorded as a loop's are, with the true state on a channel of its own
//! (`/pkm/truth`).
//!
//! A simulation is not a real-time loop: its frames are never dropped (the run waits for the
//! pump when the ring is full), so a recording holds every control step. With `--live` the
//! run is paced (by default at real time, a viewer can follow it; [`Pace`]); a recording
//! alone runs as fast as it can. The timing channel has what a simulation has: lateness,
//! period and compute 0, no round trip, the state `running`, the counters 0.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use pkm_model::{Robot, Theta, Vector};
use pkm_rt::Frame;
use pkm_sim::telemetry::{RunStart, StepObserver, StepView, Telemetry};
use serde_json::json;

use crate::channels::{arr, to_bytes, Encoded, Encoder, SIM_CHANNELS};
use crate::ring::{ring, Sink, Source};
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

/// The observer of one run: pushes its frames (waiting for room), paces the run.
struct SimObserver<const N: usize> {
    sink: Sink<SimFrame<N>>,
    pace: Pace,
    start: Option<Instant>,
}

impl<const N: usize> StepObserver for SimObserver<N> {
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

/// The live sessions of a `pkm simulate` (one per run), handed to the runs as observers.
pub struct SimTelemetry {
    dof: usize,
    observers: Mutex<BTreeMap<String, Box<dyn StepObserver>>>,
    sessions: Vec<(String, LiveSession)>,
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
    /// Starts one session per run (`runs`: the controller's label, the run's description and
    /// its settings: where to serve, what to record), on `robot` (the forward model of the
    /// measured joints where the simulator did not compute it). Every ring is lossless.
    pub fn start<const N: usize>(
        robot: &Robot<N>,
        runs: Vec<(String, RunInfo, LiveConfig)>,
        pace: Pace,
    ) -> Result<Self, LiveError> {
        let mut observers: BTreeMap<String, Box<dyn StepObserver>> = BTreeMap::new();
        let mut sessions = Vec::new();
        for (label, info, cfg) in runs {
            let (mut sink, source) = ring::<SimFrame<N>>(cfg.ring);
            sink.set_lossless(true);
            let rate = info.rate_hz.max(1);
            let feed = SimFeed {
                source,
                enc: Encoder::new(robot.clone()),
                period_ns: 1_000_000_000 / rate as u64,
            };
            let session = LiveSession::start_feed(&cfg, &SIM_CHANNELS, N, &info, feed, None)?;
            observers.insert(
                label.clone(),
                Box::new(SimObserver {
                    sink,
                    pace,
                    start: None,
                }),
            );
            sessions.push((label, session));
        }
        Ok(Self {
            dof: N,
            observers: Mutex::new(observers),
            sessions,
        })
    }

    /// The sessions (label, session), e.g. for their addresses.
    pub fn sessions(&self) -> &[(String, LiveSession)] {
        &self.sessions
    }

    /// After the runs: ends every session (a run that did not start has no frame), completes
    /// the recordings; the summaries by label.
    pub fn finish(self) -> Result<Vec<(String, LiveSummary)>, LiveError> {
        // observers of runs that never started: their sinks go, their pumps end
        drop(self.observers);
        let mut out = Vec::new();
        let mut first_error = None;
        for (label, s) in self.sessions {
            match s.finish() {
                Ok(sum) => out.push((label, sum)),
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(out),
        }
    }
}
