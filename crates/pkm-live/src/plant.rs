//! `pkm plant serve --live` / `--record`: the plant server's periods
//! ([`pkm_plant::server_observer`]) — its true state and its timing — served and recorded on
//! channels of their own ([`PLANT_CHANNELS`]).
//!
//! The plant server is a real-time process: its observer copies the period into a wait-free
//! ring and goes on; a full ring drops the period and counts it (`dropped_frames` on
//! `/plant/timing`, and the summary). In lockstep (no clock, no deadline) the ring is lossless
//! instead, so that a recording holds every period.

use pkm_plant::{PlantTick, TickObserver};
use serde_json::json;

use crate::channels::{arr, to_bytes, Encoded, PLANT_CHANNELS};
use crate::ring::{ring, Sink, Source};
use crate::{Feed, LiveConfig, LiveError, LiveSession, RunInfo};

/// A period and the frames dropped before it.
type Entry<const N: usize> = (PlantTick<N>, u64);

struct PlantFeed<const N: usize> {
    source: Source<Entry<N>>,
    period_ns: u64,
}

impl<const N: usize> Feed for PlantFeed<N> {
    type Frame = Entry<N>;
    fn pop(&mut self) -> Option<Entry<N>> {
        self.source.pop()
    }
    fn cycle(f: &Entry<N>) -> u64 {
        f.0.cycle
    }
    fn encode(&mut self, (f, dropped): &Entry<N>) -> Encoded {
        let state = json!({
            "cycle": f.cycle, "t": f.t,
            "session": format!("{:08x}", f.session), "tick": f.tick,
            "mode": if f.braking { "braking" } else { "active" },
            "q": arr(&f.q), "qd": arr(&f.qd), "x": arr(&f.x), "tau": arr(&f.tau),
        });
        let timing = json!({
            "cycle": f.cycle, "t": f.t,
            "lateness_us": f.lateness_ns as f64 / 1e3,
            "period_us": f.period_ns as f64 / 1e3,
            "step_us": f.step_ns as f64 / 1e3,
            "dropped_frames": dropped,
        });
        Encoded {
            cycle: f.cycle,
            log_time_ns: f.cycle.saturating_mul(self.period_ns),
            payloads: vec![to_bytes(&state), to_bytes(&timing)],
        }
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

/// The plant server's observer: one copy into the ring per period, nothing else.
pub struct PlantObserver<const N: usize> {
    sink: Sink<Entry<N>>,
}

impl<const N: usize> TickObserver<N> for PlantObserver<N> {
    #[inline]
    fn tick(&mut self, t: &PlantTick<N>) {
        let dropped = self.sink.dropped();
        self.sink.push((*t, dropped));
    }
}

/// Starts the session of a plant server at `info.rate_hz` with `n` joints: the observer for
/// [`pkm_plant::PlantServer::set_observer`] and the session. `lockstep`: the ring is lossless.
pub fn start<const N: usize>(
    cfg: &LiveConfig,
    info: &RunInfo,
    lockstep: bool,
) -> Result<(PlantObserver<N>, LiveSession), LiveError> {
    let (mut sink, source) = ring::<Entry<N>>(cfg.ring);
    sink.set_lossless(lockstep);
    let feed = PlantFeed {
        source,
        period_ns: 1_000_000_000 / info.rate_hz.max(1) as u64,
    };
    let session = LiveSession::start_feed(cfg, &PLANT_CHANNELS, N, info, feed, None)?;
    Ok((PlantObserver { sink }, session))
}
