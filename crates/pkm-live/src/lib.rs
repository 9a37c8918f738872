//! # pkm-live
//!
//! Live experiments: a running loop's telemetry frames ([`pkm_rt::frames`]) served over the
//! Foxglove WebSocket protocol (Foxglove and PlotJuggler connect and plot every channel) and
//! recorded as one MCAP file, all off the real-time thread.
//!
//! [`LiveSession::start`] makes the frame ring (give its sink to
//! [`pkm_rt::Runner::with_frames`]) and two threads:
//!
//! * the *pump* reads every frame, adds the forward model of the measured joints, encodes the
//!   channels ([`channels`]) and writes each frame to the recording ([`record`]), and passes
//!   one frame per decimation interval (default 500 Hz) to the server through a bounded queue
//!   (a full queue drops and counts);
//! * the *server* ([`server`]) speaks the protocol to its clients.
//!
//! The loop only copies a frame into the ring (or drops and counts it when the ring is full):
//! a slow pump, a hostile client or a full disk never makes it wait. [`LiveSession::finish`],
//! after the run, drains the ring, completes the recording and closes the clients.
//!
//! The server binds `127.0.0.1` unless told otherwise; an address that is not a loopback one
//! needs a token ([`LiveConfig::token`]) that clients present as `?token=` in the URL or as an
//! `Authorization: Bearer` header.

use std::net::{SocketAddr, TcpListener, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pkm_model::Robot;
use pkm_rt::frames::{frame_ring, FrameSink, FrameSource};
use serde::Serialize;

pub mod channels;
pub mod cli;
pub mod plant;
pub mod record;
pub mod ring;
pub mod server;
pub mod sim;
pub mod tune;

pub use record::{show, RecordingSummary, RunInfo};
pub use server::{Disconnects, Parameter, ServerLimits, ServerStats};
pub use tune::{GainChangeEntry, SharedTuner, TuneHandler, Tuner, TuningSummary};

/// The default address of the live server.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Errors of a live session.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// A setting that is not allowed (the message names it, its value and what is allowed).
    #[error("{0}")]
    Input(String),
    /// The server could not start.
    #[error("{0}")]
    Server(String),
    /// The recording could not be written.
    #[error("recording: {0}")]
    Record(String),
}

/// What to serve and record.
#[derive(Clone, Debug)]
pub struct LiveConfig {
    /// Serve on this address (`HOST:PORT`; port 0 picks a free one), or not at all.
    pub live: Option<String>,
    /// Token clients must present; required when `live` is not a loopback address.
    pub token: Option<String>,
    /// Frames per second sent to clients (1 Hz up to the control rate; default 500).
    pub live_rate_hz: f64,
    /// Record every frame to this MCAP file.
    pub record: Option<PathBuf>,
    /// Frames the ring holds (the pump's slack; default 65 536, 6.5 s at 10 kHz).
    pub ring: usize,
    /// What a client may do.
    pub limits: ServerLimits,
    /// The loop waits for room in the ring instead of dropping frames (lockstep runs only:
    /// see [`FrameSink::set_lossless`]).
    pub lossless: bool,
    /// The live page (an HTML document, `pkm_sim::live_page`), served to plain HTTP
    /// requests for `/` at the live address; none: such requests get 404.
    pub page: Option<Arc<[u8]>>,
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            live: None,
            token: None,
            live_rate_hz: 500.0,
            record: None,
            ring: 1 << 16,
            limits: ServerLimits::default(),
            lossless: false,
            page: None,
        }
    }
}

impl LiveConfig {
    /// Checks the settings against the control rate: the address resolves, a non-loopback
    /// one has a token, the live rate is within 1 Hz and the control rate, the ring holds at
    /// least 16 frames.
    pub fn validate(&self, control_rate: u32) -> Result<Option<SocketAddr>, LiveError> {
        if !(self.live_rate_hz.is_finite() && self.live_rate_hz >= 1.0 && self.live_rate_hz <= control_rate as f64) {
            return Err(LiveError::Input(format!(
                "--live-rate {}: allowed 1 to {control_rate} Hz (the control rate)",
                self.live_rate_hz
            )));
        }
        if self.ring < 16 {
            return Err(LiveError::Input(format!("ring {}: allowed ≥ 16 frames", self.ring)));
        }
        if let Some(t) = &self.token {
            if t.len() < 8 || !t.chars().all(|c| c.is_ascii_alphanumeric() || "-_.~".contains(c)) {
                return Err(LiveError::Input(
                    "--token: allowed 8 or more characters among A-Z a-z 0-9 - _ . ~".to_string(),
                ));
            }
        }
        let Some(a) = &self.live else { return Ok(None) };
        let addr = a
            .to_socket_addrs()
            .ok()
            .and_then(|mut it| it.next())
            .ok_or_else(|| LiveError::Input(format!("--live {a}: allowed HOST:PORT, e.g. {DEFAULT_ADDR}")))?;
        if !addr.ip().is_loopback() && self.token.is_none() {
            return Err(LiveError::Input(format!(
                "--live {a}: not a loopback address, so a --token is required (clients present it)"
            )));
        }
        Ok(Some(addr))
    }
}

/// What a session did, at its end.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LiveSummary {
    /// The address served, if any.
    pub address: Option<String>,
    /// Frames the loop pushed that the pump read.
    pub frames: u64,
    /// Frames the loop dropped because the ring was full (they are missing from the
    /// recording too).
    pub frames_dropped_in_loop: u64,
    /// Frames passed to the server.
    pub frames_served: u64,
    /// Frames the server's queue could not take.
    pub frames_dropped_for_clients: u64,
    /// The recording, and the messages it holds.
    pub recording: Option<(String, u64)>,
    /// The server's counters.
    pub server: Option<ServerStats>,
    /// The tuning: bounds, the changes applied (time, cycle, gain, old, new, client), the
    /// refused requests, the gains at the end.
    /// (Written in a report as `settings.tuning`, beside `settings.live`.)
    #[serde(skip)]
    pub tuning: Option<TuningSummary>,
}

/// A live session: the pump and the server threads.
pub struct LiveSession {
    address: Option<SocketAddr>,
    done: Arc<AtomicBool>,
    subscribed: Arc<AtomicBool>,
    pump: Option<JoinHandle<Result<PumpStats, LiveError>>>,
    server: Option<JoinHandle<ServerStats>>,
    served_dropped: Arc<AtomicU64>,
    tuner: Option<SharedTuner>,
    page: bool,
}

struct PumpStats {
    frames: u64,
    served: u64,
    dropped_in_loop: u64,
    recording: Option<(String, u64)>,
}

/// A scenario (or any serializable configuration) as TOML, for the recording's attachment;
/// `None` if it cannot be written as TOML.
pub fn scenario_toml<T: Serialize>(scenario: &T) -> Option<String> {
    toml::to_string(scenario).ok()
}

/// The gains of a controller configuration as parameters `/gains/<field>`: every number or
/// array of numbers among its fields.
pub fn gain_parameters(gains: &serde_json::Value) -> Vec<Parameter> {
    let mut out = Vec::new();
    if let Some(obj) = gains.as_object() {
        for (k, v) in obj {
            let numeric = v.is_number()
                || v.as_array()
                    .is_some_and(|a| !a.is_empty() && a.iter().all(|x| x.is_number()));
            if numeric {
                out.push(Parameter {
                    name: format!("/gains/{k}"),
                    value: v.clone(),
                });
            }
        }
    }
    out
}

/// Where a pump's frames come from and how each becomes its channels' messages.
pub(crate) trait Feed: Send + 'static {
    /// The frame.
    type Frame;
    /// The oldest frame not read yet.
    fn pop(&mut self) -> Option<Self::Frame>;
    /// Its cycle (the decimation counts cycles).
    fn cycle(f: &Self::Frame) -> u64;
    /// Its messages.
    fn encode(&mut self, f: &Self::Frame) -> channels::Encoded;
    /// Frames the producer dropped.
    fn dropped(&self) -> u64;
    /// The producer is gone.
    fn abandoned(&self) -> bool;
    /// No frame is waiting.
    fn is_empty(&self) -> bool;
}

/// The loop's frames (`pkm rt`).
struct RtFeed<const N: usize> {
    source: FrameSource<N>,
    enc: channels::Encoder<N>,
    period_ns: u64,
}

impl<const N: usize> Feed for RtFeed<N> {
    type Frame = pkm_rt::Frame<N>;
    fn pop(&mut self) -> Option<Self::Frame> {
        self.source.pop()
    }
    fn cycle(f: &Self::Frame) -> u64 {
        f.cycle
    }
    fn encode(&mut self, f: &Self::Frame) -> channels::Encoded {
        self.enc.encode(f, self.period_ns)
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

/// The pump's thread: reads every frame, encodes it, records it, passes the decimated ones to
/// the server.
struct Pump<F: Feed> {
    feed: F,
    recorder: Option<record::Recorder>,
    tx: Option<SyncSender<Arc<channels::Encoded>>>,
    every: u64,
    done: Arc<AtomicBool>,
    served_dropped: Arc<AtomicU64>,
    tuner: Option<SharedTuner>,
}

impl<F: Feed> Pump<F> {
    fn run(self) -> Result<PumpStats, LiveError> {
        let Pump {
            mut feed,
            recorder,
            mut tx,
            every,
            done: d,
            served_dropped: sd,
            tuner: pump_tuner,
        } = self;
        let mut recorder = recorder;
        let mut stats = PumpStats {
            frames: 0,
            served: 0,
            dropped_in_loop: 0,
            recording: None,
        };
        let mut next_live = 0u64;
        let mut error = None;
        loop {
            let mut got = false;
            while let Some(f) = feed.pop() {
                got = true;
                stats.frames += 1;
                let cycle = F::cycle(&f);
                let serve = tx.is_some() && cycle >= next_live;
                if recorder.is_none() && !serve {
                    continue;
                }
                let e = Arc::new(feed.encode(&f));
                if let Some(r) = recorder.as_mut() {
                    if let Err(err) = r.write(&e) {
                        // the recording stops; the run and the live view go on
                        error = Some(err);
                        recorder = None;
                    }
                }
                if serve {
                    next_live = (cycle / every + 1) * every;
                    if let Some(t) = tx.as_mut() {
                        match t.try_send(e) {
                            Ok(()) => stats.served += 1,
                            Err(TrySendError::Full(_)) => {
                                sd.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(TrySendError::Disconnected(_)) => tx = None,
                        }
                    }
                }
            }
            if !got {
                if (d.load(Ordering::Acquire) || feed.abandoned()) && feed.is_empty() {
                    break;
                }
                std::thread::sleep(Duration::from_micros(500));
            }
        }
        stats.dropped_in_loop = feed.dropped();
        drop(tx);
        if let Some(mut r) = recorder {
            if let Some(t) = &pump_tuner {
                // the session took the loop's last acknowledgements before `done`
                let s = t.lock().unwrap_or_else(|e| e.into_inner()).summary();
                r.write_tuning(&s)?;
            }
            let path = r.path().display().to_string();
            let n = r.finish()?;
            stats.recording = Some((path, n));
        }
        match error {
            Some(e) => Err(e),
            None => Ok(stats),
        }
    }
}

impl LiveSession {
    /// Starts the session for a loop at `info.rate_hz` on `robot`: checks `cfg`, binds the
    /// server, creates the recording, and returns the sink the runner pushes frames into.
    pub fn start<const N: usize>(
        cfg: &LiveConfig,
        robot: &Robot<N>,
        info: &RunInfo,
    ) -> Result<(FrameSink<N>, LiveSession), LiveError> {
        Self::start_tuned(cfg, robot, info, None)
    }

    /// [`LiveSession::start`], the parameters served by `tuner` ([`tune`]): the gains a
    /// client may set with `--tune`; the changes it applied go into the recording (channel
    /// `/pkm/tuning`) and the summary.
    pub fn start_tuned<const N: usize>(
        cfg: &LiveConfig,
        robot: &Robot<N>,
        info: &RunInfo,
        tuner: Option<SharedTuner>,
    ) -> Result<(FrameSink<N>, LiveSession), LiveError> {
        let rate = info.rate_hz.max(1);
        let (mut sink, source) = frame_ring::<N>(cfg.ring);
        sink.set_lossless(cfg.lossless);
        let feed = RtFeed {
            source,
            enc: channels::Encoder::new(robot.clone()),
            period_ns: 1_000_000_000 / rate as u64,
        };
        let session = Self::start_feed(cfg, &channels::CHANNELS, N, info, feed, tuner)?;
        Ok((sink, session))
    }

    /// Starts a session on `feed`'s frames, served and recorded as `channels`.
    pub(crate) fn start_feed<F: Feed>(
        cfg: &LiveConfig,
        channel_set: &'static [channels::ChannelDef],
        n_joints: usize,
        info: &RunInfo,
        feed: F,
        tuner: Option<SharedTuner>,
    ) -> Result<LiveSession, LiveError> {
        let rate = info.rate_hz.max(1);
        let addr = cfg.validate(rate)?;
        let recorder = match &cfg.record {
            Some(p) => Some(record::Recorder::create_with(p, channel_set, n_joints, info)?),
            None => None,
        };
        let done = Arc::new(AtomicBool::new(false));
        let subscribed = Arc::new(AtomicBool::new(false));
        let served_dropped = Arc::new(AtomicU64::new(0));
        let every = ((rate as f64 / cfg.live_rate_hz).round() as u64).max(1);

        let (tx, server, address) = match addr {
            Some(a) => {
                let listener =
                    TcpListener::bind(a).map_err(|e| LiveError::Server(format!("--live {a}: cannot listen: {e}")))?;
                let local = listener
                    .local_addr()
                    .map_err(|e| LiveError::Server(format!("--live {a}: {e}")))?;
                let srv = server::Server::new(
                    listener,
                    cfg.token.clone(),
                    cfg.limits,
                    format!("pkm {} / {}", info.scenario, info.controller),
                    n_joints,
                    gain_parameters(&info.gains),
                )
                .map_err(|e| LiveError::Server(format!("--live {a}: {e}")))?
                .with_channels(channel_set);
                let srv = match &tuner {
                    Some(t) => srv.with_tuner(t.clone()),
                    None => srv,
                };
                let srv = match &cfg.page {
                    Some(p) => srv.with_page(p.clone()),
                    None => srv,
                };
                let (tx, rx) = sync_channel(4096);
                let s = subscribed.clone();
                let h = std::thread::Builder::new()
                    .name("pkm-live-server".into())
                    .spawn(move || srv.serve(rx, &s))
                    .map_err(|e| LiveError::Server(format!("cannot start the server thread: {e}")))?;
                (Some(tx), Some(h), Some(local))
            }
            None => (None, None, None),
        };

        let pump = Pump {
            feed,
            recorder,
            tx,
            every,
            done: done.clone(),
            served_dropped: served_dropped.clone(),
            tuner: tuner.clone(),
        };
        let pump = std::thread::Builder::new()
            .name("pkm-live-pump".into())
            .spawn(move || pump.run())
            .map_err(|e| LiveError::Server(format!("cannot start the pump thread: {e}")))?;
        Ok(LiveSession {
            address,
            done,
            subscribed,
            pump: Some(pump),
            server,
            served_dropped,
            tuner,
            page: cfg.page.is_some() && address.is_some(),
        })
    }

    /// Whether the server serves the live page at its address (`http://ADDRESS/`).
    pub fn serves_page(&self) -> bool {
        self.page
    }

    /// The address the server listens on (with the port it got).
    pub fn address(&self) -> Option<SocketAddr> {
        self.address
    }

    /// Waits until a client subscribed to a channel, at most `timeout`; whether one did.
    pub fn wait_for_subscriber(&self, timeout: Duration) -> bool {
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            if self.subscribed.load(Ordering::Acquire) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        self.subscribed.load(Ordering::Acquire)
    }

    /// After the run: drains the frames, completes the recording, sends the last frames and
    /// closes the clients.
    pub fn finish(mut self) -> Result<LiveSummary, LiveError> {
        // the loop is done: its acknowledgements are all in the ring
        if let Some(t) = &self.tuner {
            t.lock().unwrap_or_else(|e| e.into_inner()).poll();
        }
        self.done.store(true, Ordering::Release);
        let pump = self.pump.take().map(|h| {
            h.join()
                .unwrap_or_else(|_| Err(LiveError::Record("the pump thread panicked".into())))
        });
        let server = self.server.take().map(|h| h.join().unwrap_or_default());
        let p = pump.transpose()?;
        Ok(LiveSummary {
            address: self.address.map(|a| a.to_string()),
            frames: p.as_ref().map_or(0, |p| p.frames),
            frames_dropped_in_loop: p.as_ref().map_or(0, |p| p.dropped_in_loop),
            frames_served: p.as_ref().map_or(0, |p| p.served),
            frames_dropped_for_clients: self.served_dropped.load(Ordering::Relaxed),
            recording: p.and_then(|p| p.recording),
            server,
            tuning: self
                .tuner
                .as_ref()
                .map(|t| t.lock().unwrap_or_else(|e| e.into_inner()).summary()),
        })
    }
}

impl Drop for LiveSession {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Release);
    }
}

impl std::fmt::Display for LiveSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "live: {} frames read, {} dropped in the loop (ring full)",
            self.frames, self.frames_dropped_in_loop
        )?;
        if let Some(a) = &self.address {
            write!(
                f,
                "; served on ws://{a}: {} frames, {} dropped for clients",
                self.frames_served, self.frames_dropped_for_clients
            )?;
            if let Some(s) = &self.server {
                write!(f, ", {} client(s), {} messages sent", s.clients, s.messages_sent)?;
            }
        }
        if let Some((p, n)) = &self.recording {
            write!(f, "; recorded {n} messages to {p}")?;
        }
        if let Some(t) = &self.tuning {
            write!(
                f,
                "; tuning: {} change(s) applied, {} refused",
                t.changes.len(),
                t.refused.len()
            )?;
            for c in &t.changes {
                write!(
                    f,
                    "\n  t = {:.4} s (cycle {}): {} {} -> {} ({})",
                    c.t_s, c.cycle, c.gain, c.old, c.new, c.client
                )?;
            }
        }
        Ok(())
    }
}
