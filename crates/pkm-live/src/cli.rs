//! The command-line options of a live session (`--live`, `--record`, …) and `pkm log`, for a
//! command to flatten into its own arguments.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Subcommand};
use std::sync::Arc;

use pkm_model::Robot;
use pkm_rt::tuning::TuningRx;
use pkm_rt::FrameSink;

pub use crate::tune::TuneContext;
use crate::tune::{start_tuning, SharedTuner};
use crate::{show, LiveConfig, LiveError, LiveSession, LiveSummary, RunInfo, DEFAULT_ADDR};

/// Online tuning options (`pkm rt`, `pkm simulate`).
#[derive(Args, Debug, Clone, Default)]
pub struct TuneArgs {
    /// Let live clients set the controller's tunable gains (Foxglove `setParameters`), within
    /// the scenario's `[tuning]` bounds, ramped, logged; needs --live.
    #[arg(long)]
    pub tune: bool,
    /// With --tune: where the parameter `/tuning/save` writes the current gains (a scenario
    /// file `pkm rt` and `pkm simulate` accept); also written at the end of the run.
    #[arg(long, value_name = "FILE")]
    pub tune_save: Option<PathBuf>,
}

impl TuneArgs {
    /// The options checked against the view's: `--tune` needs `--live`, `--tune-save` needs
    /// `--tune`.
    pub fn check(&self, view: &ViewArgs) -> Result<(), LiveError> {
        if (self.tune || self.tune_save.is_some()) && view.live.is_none() {
            return Err(LiveError::Input(
                "--tune: needs --live (the gains are set by live clients)".into(),
            ));
        }
        if self.tune_save.is_some() && !self.tune {
            return Err(LiveError::Input("--tune-save: needs --tune".into()));
        }
        Ok(())
    }

    /// With `--tune`: the tuner of `ctx` on `robot` at `rate_hz` (saving to `--tune-save`),
    /// shared with the live server, and the tuning ring's receiver for the loop.
    pub fn tuner<const N: usize>(
        &self,
        robot: &Robot<N>,
        rate_hz: u32,
        ctx: Option<TuneContext<'_>>,
    ) -> Result<(Option<TuningRx<N>>, Option<SharedTuner>), LiveError> {
        match (self.tune, ctx) {
            (true, Some(ctx)) => {
                let (rx, shared) = start_tuning(robot, rate_hz, ctx, self.tune_save.clone())?;
                Ok((Some(rx), Some(shared)))
            }
            (true, None) => Err(LiveError::Input("--tune: this run has no tunable controller".into())),
            _ => Ok((None, None)),
        }
    }
}

/// Live view, recording and tuning options of a real-time run (`pkm rt`).
#[derive(Args, Debug, Clone, Default)]
pub struct LiveArgs {
    /// Live view and recording.
    #[command(flatten)]
    pub view: ViewArgs,
    /// Online tuning.
    #[command(flatten)]
    pub tuning: TuneArgs,
}

/// Live view and recording options (`pkm rt`, `pkm simulate`, `pkm plant serve`).
#[derive(Args, Debug, Clone, Default)]
pub struct ViewArgs {
    /// Serve the run live over the Foxglove WebSocket protocol (Foxglove, PlotJuggler) on
    /// ADDR (default 127.0.0.1:8765; a non-loopback address needs --token).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR)]
    pub live: Option<String>,
    /// Frames per second sent to live clients (1 Hz to the control rate).
    #[arg(long, value_name = "HZ", default_value_t = 500.0)]
    pub live_rate: f64,
    /// The token live clients present (`ws://HOST:PORT/?token=TOKEN`); required off loopback.
    #[arg(long)]
    pub token: Option<String>,
    /// Before the run starts, wait up to SECONDS (at most 600) for a live client to subscribe.
    #[arg(long, value_name = "SECONDS")]
    pub live_wait: Option<f64>,
    /// Record every channel at the full rate to this MCAP file (zstd-compressed), with the
    /// scenario and the gains.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
}

/// `pkm simulate`'s live options: [`ViewArgs`], [`TuneArgs`] and the pace.
#[derive(Args, Debug, Clone, Default)]
pub struct SimViewArgs {
    /// Live view and recording.
    #[command(flatten)]
    pub view: ViewArgs,
    /// Online tuning.
    #[command(flatten)]
    pub tuning: TuneArgs,
    /// How fast the run goes with --live: simulated seconds per second of wall time (1: real
    /// time, the default with --live) or `max` (as fast as it runs; the default without).
    #[arg(long, value_name = "SPEED|max")]
    pub pace: Option<String>,
}

impl ViewArgs {
    /// Whether anything is asked for.
    pub fn enabled(&self) -> bool {
        self.live.is_some() || self.record.is_some()
    }

    /// The session's settings, recording to `record` (this run's file), lossless or not.
    pub fn config(&self, record: Option<PathBuf>, lossless: bool) -> LiveConfig {
        LiveConfig {
            live: self.live.clone(),
            token: self.token.clone(),
            live_rate_hz: self.live_rate,
            record,
            lossless,
            ..LiveConfig::default()
        }
    }

    /// `--live-wait`, checked.
    pub fn wait(&self) -> Result<Option<Duration>, LiveError> {
        match self.live_wait {
            None => Ok(None),
            Some(s) if s.is_finite() && (0.0..=600.0).contains(&s) && self.live.is_some() => {
                Ok(Some(Duration::from_secs_f64(s)))
            }
            Some(s) => Err(LiveError::Input(format!(
                "--live-wait {s}: allowed 0 to 600 s, with --live"
            ))),
        }
    }

    /// Prints where `session` serves (`what`: the run, if said; `tunable`: whether clients may
    /// set its gains), and waits for a subscriber with `--live-wait`.
    pub fn announce(&self, session: &LiveSession, what: Option<&str>, tunable: bool) -> Result<(), LiveError> {
        if let Some(a) = session.address() {
            eprintln!(
                "live: ws://{a}/ (Foxglove WebSocket, {} Hz{}{}){}{}",
                self.live_rate,
                if self.token.is_some() { ", token required" } else { "" },
                if tunable { ", gains tunable" } else { "" },
                what.map(|w| format!(": {w}")).unwrap_or_default(),
                if session.serves_page() {
                    format!("; the live page: http://{a}/")
                } else {
                    String::new()
                }
            );
        }
        if let Some(w) = self.wait()? {
            if !session.wait_for_subscriber(w) {
                eprintln!(
                    "live: no client subscribed within {} s; starting anyway",
                    w.as_secs_f64()
                );
            }
        }
        Ok(())
    }
}

impl SimViewArgs {
    /// `--pace`, checked: its value, or the default (real time with `--live`, else as fast
    /// as it runs).
    pub fn pace(&self) -> Result<crate::sim::Pace, LiveError> {
        match &self.pace {
            None if self.view.live.is_some() => Ok(crate::sim::Pace::Speed(1.0)),
            None => Ok(crate::sim::Pace::Max),
            Some(p) => p.parse().map_err(|e: String| LiveError::Input(format!("--pace {e}"))),
        }
    }

    /// The recording of each run when `runs` runs are recorded: `--record FILE` itself for
    /// one run; for several, `FILE` with the run's label (as a file name) before its
    /// extension (`runs/s1.mcap` → `runs/s1-adaptive-tsm.mcap`).
    pub fn record_path(&self, label_slug: &str, runs: usize) -> Option<PathBuf> {
        let f = self.view.record.as_ref()?;
        if runs <= 1 {
            return Some(f.clone());
        }
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let name = match f.extension() {
            Some(e) => format!("{stem}-{label_slug}.{}", e.to_string_lossy()),
            None => format!("{stem}-{label_slug}"),
        };
        Some(f.with_file_name(name))
    }
}

/// A started live session: the frames' sink for the loop, the session, and with `--tune` the
/// tuning ring's receiver for the loop.
pub struct Started<const N: usize> {
    /// For [`pkm_rt::Runner::with_frames`].
    pub frames: FrameSink<N>,
    /// The session (end it with [`finish`]).
    pub session: LiveSession,
    /// For [`pkm_rt::Runner::new_tunable`], with `--tune`.
    pub tuning: Option<TuningRx<N>>,
    /// The tuner, with `--tune`.
    pub tuner: Option<SharedTuner>,
}

impl LiveArgs {
    /// Whether anything is asked for.
    pub fn enabled(&self) -> bool {
        self.view.enabled()
    }

    /// Starts the session when asked for (`None` otherwise): prints where it serves, and waits
    /// for a subscriber with `--live-wait`. A `lockstep` run records every frame (the loop
    /// waits for the recorder; no deadline is kept anyway). `page` is the live page served at
    /// the address (`pkm_sim::live_page::live_page_html`).
    pub fn start<const N: usize>(
        &self,
        robot: &Robot<N>,
        info: &RunInfo,
        lockstep: bool,
        tune: Option<TuneContext<'_>>,
        page: Option<Arc<[u8]>>,
    ) -> Result<Option<Started<N>>, LiveError> {
        self.tuning.check(&self.view)?;
        if !self.enabled() {
            return Ok(None);
        }
        let (tuning, tuner) = self.tuning.tuner(robot, info.rate_hz, tune)?;
        self.view.wait()?;
        let cfg = LiveConfig {
            page,
            ..self.view.config(self.view.record.clone(), lockstep)
        };
        let (sink, session) = LiveSession::start_tuned(&cfg, robot, info, tuner.clone())?;
        self.view.announce(&session, None, self.tuning.tune)?;
        Ok(Some(Started {
            frames: sink,
            session,
            tuning,
            tuner,
        }))
    }
}

/// Ends a session started by [`LiveArgs::start`] (if any) and prints its summary on stderr;
/// with `--tune-save`, writes the gains at the end.
pub fn finish(
    session: Option<LiveSession>,
    tuner: Option<&SharedTuner>,
    save: bool,
) -> Result<Option<LiveSummary>, LiveError> {
    let Some(s) = session else { return Ok(None) };
    let summary = s.finish()?;
    eprintln!("{summary}");
    if let (Some(t), true) = (tuner, save) {
        let p = t
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .save()
            .map_err(|e| LiveError::Record(format!("--tune-save: {e}")))?;
        eprintln!("tuning: the gains at the end saved to {}", p.display());
    }
    Ok(Some(summary))
}

/// `pkm log …`.
#[derive(Subcommand, Debug)]
pub enum LogCmd {
    /// What an MCAP recording holds: channels, message counts, time span, the run and its
    /// gains, attachments.
    Show {
        /// The recording.
        file: PathBuf,
        /// As JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Runs a `pkm log` command; returns what to print.
pub fn log(cmd: &LogCmd) -> Result<String, LiveError> {
    match cmd {
        LogCmd::Show { file, json } => {
            let s = show(file)?;
            if *json {
                serde_json::to_string_pretty(&s).map_err(|e| LiveError::Input(e.to_string()))
            } else {
                Ok(s.to_string().trim_end().to_string())
            }
        }
    }
}
