//! `pkm plant serve`: the simulated robot as a UDP plant, in real time or in lockstep.

use std::io::Write;
use std::path::Path;

use clap::{Args, Subcommand, ValueEnum};
use pkm_model::{AnyRobot, Robot};
use pkm_plant::{BrakeMode, PlantServer, ServerConfig};
use pkm_rt::config as rtconfig;
use pkm_rt::rt_setup;
use pkm_rt::wait::WaitMode;
use pkm_sim::run::{load_robot, Prepared};
use pkm_sim::scenario::Scenario;

use super::common::{apply_rate, input, load, option_error, print_rt_items, RtSetupArgs};
use crate::CliError;

/// `pkm plant …`.
#[derive(Subcommand, Debug)]
pub enum PlantCmd {
    /// Serve a scenario's simulated robot over UDP, in real time or in lockstep, answering
    /// each command with a measurement (protocol: docs/protocol.md).
    Serve(ServeArgs),
}

/// Brake behaviour of the plant when commands stop arriving or the session ends.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BrakeArg {
    /// Zero torque: the arms fall under gravity (motors without brakes) until the simulation
    /// cannot go on.
    Zero,
    /// Damping torque −D q̇ (see --damping): the arms sink.
    Damping,
    /// Holding brakes: joints locked where they are, as the robot's drives do when disabled.
    Hold,
}

/// `pkm plant serve`.
#[derive(Args, Debug)]
pub struct ServeArgs {
    /// Scenario: a built-in name or a TOML file (robot, plant, sensors, initial pose).
    #[arg(long)]
    pub scenario: String,
    /// Address to listen on (port 0: any free port; the chosen one is printed).
    #[arg(long, default_value = "127.0.0.1:5500")]
    pub bind: String,
    /// Lockstep: no clock; the plant advances exactly one period per applied command (with
    /// the scenario's computation delay, as `pkm simulate`). For `pkm rt --lockstep`.
    #[arg(long)]
    pub lockstep: bool,
    /// What the plant does when commands stop arriving (or the session ends).
    #[arg(long, value_enum, default_value = "hold")]
    pub brake: BrakeArg,
    /// Damping gain of `--brake damping` (N·m·s/rad).
    #[arg(long, default_value_t = 2.0)]
    pub damping: f64,
    /// Plant rate (Hz); default the scenario's control_rate.
    #[arg(long)]
    pub rate: Option<u32>,
    /// End the session after this long without a valid command (ms); default 10 (real time:
    /// then the brake engages) or 1000 (lockstep).
    #[arg(long)]
    pub command_timeout_ms: Option<f64>,
    /// Commands computed from a measurement older than this are stale: answered with the
    /// STALE flag, not applied (ms).
    #[arg(long, default_value_t = 10.0)]
    pub stale_ms: f64,
    /// Exit when the first session ends (controller STOP or command timeout).
    #[arg(long)]
    pub once: bool,
    /// Exit after this many seconds in any case.
    #[arg(long)]
    pub max_run: Option<f64>,
    /// Print the final counters and the session reports as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Fault injection: drop every N-th reply.
    #[arg(long, default_value_t = 0)]
    pub drop_every: u64,
    /// Fault injection: delay every N-th reply by --delay-us.
    #[arg(long, default_value_t = 0)]
    pub delay_every: u64,
    /// Delay of the delayed replies (µs).
    #[arg(long, default_value_t = 0.0)]
    pub delay_us: f64,
    /// Real-time setup.
    #[command(flatten)]
    pub rt: RtSetupArgs,
    /// Live view and recording of the plant's true state (docs/live.md).
    #[command(flatten)]
    pub view: pkm_live::cli::ViewArgs,
}

// ---------------------------------------------------------------- plant serve

/// `pkm plant …`.
pub fn plant(cmd: &PlantCmd) -> Result<(), CliError> {
    match cmd {
        PlantCmd::Serve(a) => serve(a),
    }
}

fn serve(a: &ServeArgs) -> Result<(), CliError> {
    let (mut sc, base) = load(&a.scenario)?;
    apply_rate(&mut sc, a.rate, None)?;
    match load_robot(&sc, base.as_deref()).map_err(input)? {
        AnyRobot::Three(r) => serve_n::<3>(*r, &sc, base.as_deref(), a),
        AnyRobot::Four(r) => serve_n::<4>(*r, &sc, base.as_deref(), a),
    }
}

const SERVE_OPTIONS: &[(&str, &str)] = &[
    ("rate_hz", "--rate"),
    ("command_timeout_ns", "--command-timeout-ms"),
    ("stale_ns", "--stale-ms"),
    ("brake", "--damping"),
    ("delay_ns", "--delay-us"),
    ("max_run_s", "--max-run"),
    ("wait", "--wait"),
];

/// Starts `--live` / `--record` of the plant server when asked for (lossless in lockstep;
/// real time: a full ring drops and counts).
fn start_view<const N: usize>(
    server: &mut PlantServer<'_, N>,
    sc: &Scenario,
    rate: u32,
    a: &ServeArgs,
) -> Result<Option<pkm_live::LiveSession>, CliError> {
    a.view.wait().map_err(super::live_error)?;
    if !a.view.enabled() {
        return Ok(None);
    }
    let info = pkm_live::RunInfo {
        scenario: sc.name.clone(),
        scenario_toml: pkm_live::scenario_toml(sc),
        controller: "none (the plant server: its client is the controller)".into(),
        law: "none".into(),
        gains: serde_json::Value::Null,
        rate_hz: rate,
        plant: format!("plant server udp://{}", server.local_addr()),
    };
    let cfg = a.view.config(a.view.record.clone(), a.lockstep);
    let (obs, session) = pkm_live::plant::start::<N>(&cfg, &info, a.lockstep).map_err(super::live_error)?;
    server.set_observer(Box::new(obs));
    a.view
        .announce(&session, Some(&format!("plant {}, its true state", sc.name)), false)
        .map_err(super::live_error)?;
    Ok(Some(session))
}

/// Ends the session of `--live` / `--record` (if any) and prints its summary.
fn finish_view(live: Option<pkm_live::LiveSession>) -> Result<Option<pkm_live::LiveSummary>, CliError> {
    let live = live
        .map(pkm_live::LiveSession::finish)
        .transpose()
        .map_err(super::live_error)?;
    if let Some(s) = &live {
        eprintln!("plant: {s}");
    }
    Ok(live)
}

fn serve_n<const N: usize>(robot: Robot<N>, sc: &Scenario, base: Option<&Path>, a: &ServeArgs) -> Result<(), CliError> {
    let rate = rtconfig::whole_rate("control_rate", sc.control_rate).map_err(input)?;
    let timeout_ms = a.command_timeout_ms.unwrap_or(if a.lockstep { 1000.0 } else { 10.0 });
    let wait_request = a.rt.wait_request(0.0)?;
    let cfg = ServerConfig {
        bind: a.bind.clone(),
        rate_hz: rate,
        brake: match a.brake {
            BrakeArg::Zero => BrakeMode::Zero,
            BrakeArg::Damping => BrakeMode::Damping { gain: a.damping },
            BrakeArg::Hold => BrakeMode::Hold,
        },
        command_timeout_ns: rtconfig::to_ns("--command-timeout-ms", timeout_ms, 1e6, false).map_err(input)?,
        stale_ns: rtconfig::to_ns("--stale-ms", a.stale_ms, 1e6, false).map_err(input)?,
        drop_every: a.drop_every,
        delay_every: a.delay_every,
        delay_ns: rtconfig::to_ns("--delay-us", a.delay_us, 1e3, true).map_err(input)?,
        once: a.once,
        max_run_s: a.max_run,
        lockstep: a.lockstep,
        wait: WaitMode::Sleep,
    };
    cfg.validate().map_err(|e| option_error(e, SERVE_OPTIONS))?;
    let prepared = Prepared::<N>::new(robot, sc, base).map_err(input)?;
    let brake = cfg.brake.describe();
    let period_ns = 1_000_000_000 / rate as u64;

    // the socket first (a busy port is bad input), then the RT setup, the calibration and
    // the choice of the wait mode on the serving thread
    let mut server = PlantServer::bind(&prepared, cfg).map_err(input)?;
    let live = start_view::<N>(&mut server, sc, rate, a)?;
    let (_, items, choice) = a.rt.apply(false, a.lockstep, period_ns, wait_request)?;
    if let Some(c) = &choice {
        server.set_wait(c.mode).map_err(|e| option_error(e, SERVE_OPTIONS))?;
    }
    pkm_rt::install_stop_signals();
    print_rt_items(&items, choice.as_ref(), a.lockstep, "plant");
    let addr = server.local_addr();
    if a.json {
        // stdout is the JSON document only
        eprintln!("listening on udp://{addr}");
    } else {
        out!("listening on udp://{addr}");
        let _ = std::io::stdout().flush();
    }
    eprintln!(
        "plant: {} ({}) at {} Hz, {}; brake behaviour: {brake}; command timeout {timeout_ms} ms; Ctrl-C to stop",
        sc.name,
        sc.robot,
        sc.control_rate,
        if a.lockstep {
            "lockstep (one period per command)"
        } else {
            "real time"
        }
    );
    let t0 = pkm_rt::monotonic_ns();
    let mut log = |m: &str| eprintln!("[plant +{:.3} s] {m}", (pkm_rt::monotonic_ns() - t0) as f64 * 1e-9);
    let summary = server.run(&mut log);
    rt_setup::relax();
    drop(server);
    let live = finish_view(live)?;
    eprintln!(
        "plant: {} sessions, {} ticks ({} late, {} resyncs), {} datagrams received, {} commands applied, {} replies ({} dropped, {} delayed by fault injection), {} brake events, {} faults, {} falls after the brake; rejected: {}",
        summary.sessions,
        summary.ticks,
        summary.late_ticks,
        summary.resyncs,
        summary.received,
        summary.applied,
        summary.replies,
        summary.dropped,
        summary.delayed,
        summary.brake_events,
        summary.faults,
        summary.falls_after_brake,
        summary.rejected.describe()
    );
    if !a.lockstep {
        eprintln!("plant: tick lateness {}", summary.tick_lateness.line());
    }
    if let Some(b) = &summary.spin_budget {
        eprintln!(
            "plant: spin margin {:.0} µs, down to {:.0} µs to stay in the real-time budget (highest running share {:.0} %)",
            b.margin_us,
            b.min_margin_us,
            100.0 * b.max_running_share
        );
    }
    for s in &summary.session_reports {
        let tracking = match &s.metrics {
            Some(m) => format!(
                "RMSE_q {:.4} deg, RMSE_c {:.4} mm (true {:.4} mm) over {} samples",
                m.rmse_q_deg, m.rmse_c_mm, m.rmse_c_true_mm, m.samples
            ),
            None => "tracking n/a (no sample recorded)".to_string(),
        };
        eprintln!(
            "plant: session {} ({}): {} ticks, {} commands applied, {}; {}{}",
            s.session,
            s.client,
            s.ticks,
            s.applied,
            s.end,
            tracking,
            s.diverged_at_s
                .map(|t| format!("; diverged at t = {t:.4} s"))
                .unwrap_or_default()
        );
    }
    if a.json {
        out!(
            "{}",
            serde_json::to_string(&serde_json::json!({ "plant_server": summary, "wait": choice, "live": live }))
                .map_err(|e| CliError::Failed(format!("the plant summary could not be written as JSON: {e}")))?
        );
    }
    Ok(())
}
