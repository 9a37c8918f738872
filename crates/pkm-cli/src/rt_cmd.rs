//! `pkm plant serve` and `pkm rt`: the simulated robot as a real-time UDP plant, and the
//! real-time control loop against it (or against the in-process simulation).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::{Args, Subcommand, ValueEnum};
use pkm_control::{build, ControllerConfig};
use pkm_model::{AnyRobot, Robot, Vector};
use pkm_rt::rt_setup::{self, RtItem, RtRequest};
use pkm_rt::{
    report, BrakeMode, Limits, MonotonicClock, OverrunAction, OverrunPolicy, PlantServer, RobotInterface, RtReport,
    RunStatus, Runner, RunnerConfig, SafeTorque, ServerConfig, SimPlant, Supervisor, UdpClient, UdpClientConfig,
};
use pkm_sim::run::{load_robot, Prepared};
use pkm_sim::scenario::{self, Scenario};

use crate::CliError;

/// `pkm plant …`.
#[derive(Subcommand, Debug)]
pub enum PlantCmd {
    /// Serve a scenario's simulated robot over UDP, advancing in real time, answering each
    /// command with a measurement (protocol: docs/protocol.md).
    Serve(ServeArgs),
}

/// Brake behaviour of the plant when commands stop arriving.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BrakeArg {
    /// Zero torque (the robot falls under gravity).
    Zero,
    /// Damping torque −D q̇ (see --damping).
    Damping,
    /// Holding brakes: joints locked.
    Hold,
}

/// Options of the real-time setup, shared by both commands.
#[derive(Args, Debug, Clone)]
pub struct RtSetupArgs {
    /// Skip the real-time setup entirely (no memory lock, no SCHED_FIFO, no affinity, default
    /// timer slack).
    #[arg(long)]
    pub no_rt: bool,
    /// SCHED_FIFO priority (1-99).
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub priority: i32,
    /// CPU to pin the loop to (default: the last allowed CPU for `rt`, the first for `plant
    /// serve`).
    #[arg(long)]
    pub cpu: Option<usize>,
}

impl RtSetupArgs {
    fn request(&self, default_cpu_last: bool) -> RtRequest {
        if self.no_rt {
            return RtRequest::none();
        }
        let cpus = rt_setup::environment().cpus;
        let cpu = self.cpu.or_else(|| {
            if default_cpu_last {
                cpus.last().copied()
            } else {
                cpus.first().copied()
            }
        });
        RtRequest {
            lock_memory: true,
            fifo_priority: Some(self.priority),
            cpu,
            timer_slack_ns: Some(1),
        }
    }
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
    /// What the plant does when commands stop arriving (or the session ends).
    #[arg(long, value_enum, default_value = "zero")]
    pub brake: BrakeArg,
    /// Damping gain of `--brake damping` (N·m·s/rad).
    #[arg(long, default_value_t = 2.0)]
    pub damping: f64,
    /// Plant rate (Hz); default the scenario's control_rate.
    #[arg(long)]
    pub rate: Option<u32>,
    /// Brake after this long without a valid command (ms).
    #[arg(long, default_value_t = 10.0)]
    pub command_timeout_ms: f64,
    /// Commands computed from a measurement older than this are stale: not applied (ms).
    #[arg(long, default_value_t = 10.0)]
    pub stale_ms: f64,
    /// Exit when the first session ends (controller STOP or command timeout).
    #[arg(long)]
    pub once: bool,
    /// Exit after this many seconds in any case.
    #[arg(long)]
    pub max_run: Option<f64>,
    /// Print the final counters as JSON on stdout.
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
}

/// Overrun action after the grace period.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum OverrunArg {
    /// Count the misses and carry on.
    Continue,
    /// Stop safely after --max-misses consecutive misses.
    Stop,
}

/// Safe-stop torque.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SafeArg {
    /// Zero torque.
    Zero,
    /// Damping torque −D q̇ on the last fresh measurement (see --damping).
    Damping,
}

/// `pkm rt`.
#[derive(Args, Debug)]
pub struct RtArgs {
    /// Scenario: a built-in name or a TOML file (robot, trajectory, controllers).
    #[arg(long)]
    pub scenario: String,
    /// Controller: a label or law name of the scenario, or a law name (default gains).
    #[arg(long)]
    pub controller: String,
    /// The robot: `sim` (in-process simulation) or `udp://HOST:PORT` (`pkm plant serve`).
    #[arg(long, default_value = "sim")]
    pub plant: String,
    /// Loop rate (Hz); default the scenario's control_rate (10000 for the built-ins).
    #[arg(long)]
    pub rate: Option<u32>,
    /// Run length (s); default the scenario's duration.
    #[arg(long)]
    pub duration: Option<f64>,
    /// JSON report (default runs/rt-SCENARIO-UNIXTIME.json).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the report as JSON on stdout (the summary then goes to stderr).
    #[arg(long)]
    pub json: bool,
    /// Fail unless every real-time setup item is applied.
    #[arg(long)]
    pub require_rt: bool,
    /// Real-time setup.
    #[command(flatten)]
    pub rt: RtSetupArgs,
    /// Busy-wait the last microseconds before each deadline (0: sleep only).
    #[arg(long, default_value_t = 0.0)]
    pub spin_us: f64,
    /// What to do after the grace period when cycles overrun.
    #[arg(long, value_enum, default_value = "stop")]
    pub overrun: OverrunArg,
    /// Consecutive misses that stop the loop with `--overrun stop`.
    #[arg(long, default_value_t = 10)]
    pub max_misses: u32,
    /// Start-up grace period (s): misses are counted, not acted on; timing statistics start
    /// after it.
    #[arg(long, default_value_t = 0.2)]
    pub grace: f64,
    /// Watchdog: executed periods in a row without a fresh measurement before a safe stop
    /// (100 = 10 ms at 10 kHz).
    #[arg(long, default_value_t = 100)]
    pub watchdog: u32,
    /// UDP: a measurement answering a command more than this many commands old is stale.
    #[arg(long, default_value_t = 10)]
    pub stale_after: u32,
    /// UDP: how long each write waits for the answer (µs); default half a period.
    #[arg(long)]
    pub reply_wait_us: Option<f64>,
    /// Torque after a safe stop.
    #[arg(long, value_enum, default_value = "damping")]
    pub safe_stop: SafeArg,
    /// Damping gain of `--safe-stop damping` (N·m·s/rad).
    #[arg(long, default_value_t = 2.0)]
    pub damping: f64,
    /// How long the safe torque is sent before the session ends (s).
    #[arg(long, default_value_t = 0.05)]
    pub stop_hold: f64,
    /// Torque limit (N·m); default the scenario's actuator torque limit.
    #[arg(long)]
    pub torque_limit: Option<f64>,
    /// Torque-rate limit (N·m/s); default the whole torque limit in 0.1 ms (1.27e6 N·m/s for
    /// 127 N·m): trips on violent jumps only (a blown-up or bang-bang law); set it tighter for
    /// your drives.
    #[arg(long)]
    pub torque_rate_limit: Option<f64>,
    /// Joint speed limit (rad/s); default the scenario's actuator speed limit.
    #[arg(long)]
    pub velocity_limit: Option<f64>,
    /// Joint position window: the reference's range widened by this much (rad).
    #[arg(long, default_value_t = 0.3)]
    pub position_margin: f64,
    /// Joint tracking error limit (rad); default the scenario's divergence threshold.
    #[arg(long)]
    pub tracking_limit: Option<f64>,
    /// How long to wait for the plant's first answer (s).
    #[arg(long, default_value_t = 2.0)]
    pub connect_timeout: f64,
    /// Only the final summary.
    #[arg(long)]
    pub quiet: bool,
}

fn input(e: impl std::fmt::Display) -> CliError {
    CliError::Input(e.to_string())
}

fn load(spec: &str) -> Result<(Scenario, Option<PathBuf>), CliError> {
    scenario::load(spec).map_err(input)
}

fn apply_rate(sc: &mut Scenario, rate: Option<u32>, duration: Option<f64>) -> Result<(), CliError> {
    if let Some(r) = rate {
        if r == 0 || r > 100_000 {
            return Err(CliError::Input(format!("--rate {r}: allowed 1 to 100000 Hz")));
        }
        sc.control_rate = r as f64;
        sc.metrics.record_rate = sc.metrics.record_rate.min(r as f64);
    }
    if let Some(d) = duration {
        sc.duration = d;
    }
    sc.validate()
        .map_err(|e| CliError::Input(format!("{}: {} (allowed: {})", e.key, e.value, e.allowed)))?;
    let r = sc.control_rate;
    if r.fract() != 0.0 || r < 1.0 {
        return Err(CliError::Input(format!(
            "control_rate {r} Hz: the real-time loop needs a whole number of Hz (use --rate)"
        )));
    }
    Ok(())
}

fn print_rt_items(items: &[RtItem], who: &str) {
    if items.is_empty() {
        eprintln!("{who}: real-time setup skipped (--no-rt)");
        return;
    }
    eprintln!("{who}: real-time setup:");
    for i in items {
        eprintln!("  {:<40} {}", i.item, i.detail);
    }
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

fn serve_n<const N: usize>(robot: Robot<N>, sc: &Scenario, base: Option<&Path>, a: &ServeArgs) -> Result<(), CliError> {
    if !(a.command_timeout_ms > 0.0 && a.stale_ms > 0.0 && a.delay_us >= 0.0 && a.damping >= 0.0) {
        return Err(CliError::Input(
            "--command-timeout-ms and --stale-ms must be > 0, --delay-us and --damping ≥ 0".into(),
        ));
    }
    let prepared = Prepared::<N>::new(robot, sc, base).map_err(input)?;
    let cfg = ServerConfig {
        bind: a.bind.clone(),
        rate_hz: sc.control_rate as u32,
        brake: match a.brake {
            BrakeArg::Zero => BrakeMode::Zero,
            BrakeArg::Damping => BrakeMode::Damping { gain: a.damping },
            BrakeArg::Hold => BrakeMode::Hold,
        },
        command_timeout_ns: (a.command_timeout_ms * 1e6) as u64,
        stale_ns: (a.stale_ms * 1e6) as u64,
        drop_every: a.drop_every,
        delay_every: a.delay_every,
        delay_ns: (a.delay_us * 1e3) as u64,
        once: a.once,
        max_run_s: a.max_run,
    };
    let brake = cfg.brake.describe();
    let mut server =
        PlantServer::bind(&prepared, cfg).map_err(|e| CliError::Input(format!("--bind {}: {e}", a.bind)))?;
    pkm_rt::install_stop_signals();
    let items = rt_setup::apply(&a.rt.request(false));
    print_rt_items(&items, "plant");
    let addr = server.local_addr();
    println!("listening on udp://{addr}");
    let _ = std::io::stdout().flush();
    eprintln!(
        "plant: {} ({}) at {} Hz; brake behaviour: {brake}; command timeout {} ms; Ctrl-C to stop",
        sc.name, sc.robot, sc.control_rate, a.command_timeout_ms
    );
    let t0 = pkm_rt::monotonic_ns();
    let mut log = |m: &str| eprintln!("[plant +{:.3} s] {m}", (pkm_rt::monotonic_ns() - t0) as f64 * 1e-9);
    let summary = server.run(&mut log);
    rt_setup::relax();
    eprintln!(
        "plant: {} sessions, {} ticks ({} late, {} resyncs), {} datagrams received, {} commands applied, {} replies ({} dropped, {} delayed by fault injection), {} brake events, {} faults; rejected: {}",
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
        summary.rejected.describe()
    );
    eprintln!("plant: tick lateness {}", summary.tick_lateness.line());
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&serde_json::json!({ "plant_server": summary })).expect("serializable")
        );
    }
    Ok(())
}

// ---------------------------------------------------------------- rt

/// `pkm rt`.
pub fn rt(a: &RtArgs) -> Result<(), CliError> {
    let (mut sc, base) = load(&a.scenario)?;
    apply_rate(&mut sc, a.rate, a.duration)?;
    match load_robot(&sc, base.as_deref()).map_err(input)? {
        AnyRobot::Three(r) => rt_n::<3>(*r, &sc, base.as_deref(), a),
        AnyRobot::Four(r) => rt_n::<4>(*r, &sc, base.as_deref(), a),
    }
}

fn select_controller(sc: &Scenario, name: &str) -> Result<(String, ControllerConfig), CliError> {
    if let Some((l, c)) = sc.controllers.iter().find(|(l, _)| l.as_str() == name) {
        return Ok((l.clone(), c.clone()));
    }
    if let Some((l, c)) = sc.controllers.iter().find(|(_, c)| c.law() == name) {
        return Ok((l.clone(), c.clone()));
    }
    match ControllerConfig::default_for(name) {
        Ok(c) => Ok((name.to_string(), c)),
        Err(_) => {
            let known: Vec<String> = sc
                .controllers
                .iter()
                .map(|(l, c)| format!("{l} ({})", c.law()))
                .collect();
            Err(CliError::Input(format!(
                "--controller {name}: not in scenario {} (it has: {}) and not a law name ({})",
                sc.name,
                known.join(", "),
                pkm_control::LAW_NAMES.join(", ")
            )))
        }
    }
}

fn rt_n<const N: usize>(robot: Robot<N>, sc: &Scenario, base: Option<&Path>, a: &RtArgs) -> Result<(), CliError> {
    let rate = sc.control_rate as u32;
    let ts = 1.0 / rate as f64;
    let (label, config) = select_controller(sc, &a.controller)?;
    let nonneg = |n: &str, v: f64| {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(CliError::Input(format!("--{n} {v}: allowed a finite value ≥ 0")))
        }
    };
    nonneg("spin-us", a.spin_us)?;
    nonneg("grace", a.grace)?;
    nonneg("damping", a.damping)?;
    nonneg("stop-hold", a.stop_hold)?;
    nonneg("position-margin", a.position_margin)?;
    nonneg("connect-timeout", a.connect_timeout)?;
    if a.watchdog == 0 || a.max_misses == 0 {
        return Err(CliError::Input("--watchdog and --max-misses must be ≥ 1".into()));
    }
    let prepared = Prepared::<N>::new(robot, sc, base).map_err(input)?;
    let mut ctrl = build(&config, &prepared.robot, ts).map_err(|e| CliError::Input(format!("{label}: {e}")))?;
    let cycles = prepared.table.steps as u64;

    // limits
    let mut q_min = Vector::<N>::repeat(f64::INFINITY);
    let mut q_max = Vector::<N>::repeat(f64::NEG_INFINITY);
    for k in 0..prepared.table.steps {
        let q = prepared.table.sample(k).q;
        q_min = q_min.inf(&q);
        q_max = q_max.sup(&q);
    }
    let torque_max = a.torque_limit.unwrap_or(sc.actuators.torque_limit);
    let limits = Limits {
        q_min: q_min.add_scalar(-a.position_margin),
        q_max: q_max.add_scalar(a.position_margin),
        qd_max: a
            .velocity_limit
            .unwrap_or(sc.actuators.speed_limit_rpm * 2.0 * std::f64::consts::PI / 60.0),
        torque_max,
        torque_rate_max: a.torque_rate_limit.unwrap_or(torque_max / 1e-4),
        tracking_max: a.tracking_limit.unwrap_or(sc.metrics.divergence_joint_error),
    };
    for (n, v) in [
        ("torque-limit", limits.torque_max),
        ("torque-rate-limit", limits.torque_rate_max),
        ("velocity-limit", limits.qd_max),
        ("tracking-limit", limits.tracking_max),
    ] {
        if v.is_nan() || v <= 0.0 {
            return Err(CliError::Input(format!("--{n} {v}: allowed a value > 0")));
        }
    }
    let safe = match a.safe_stop {
        SafeArg::Zero => SafeTorque::Zero,
        SafeArg::Damping => SafeTorque::Damping { gain: a.damping },
    };
    let supervisor = Supervisor::new(limits, safe, ts);

    // the robot
    let period_ns = 1_000_000_000 / rate as u64;
    let reply_wait_ns = match a.reply_wait_us {
        Some(us) => {
            nonneg("reply-wait-us", us)?;
            (us * 1e3) as u64
        }
        None => period_ns / 2,
    };
    let robot_if: Box<dyn RobotInterface<N>> = if a.plant == "sim" {
        Box::new(SimPlant::new(&prepared))
    } else if let Some(hp) = a.plant.strip_prefix("udp://") {
        Box::new(
            UdpClient::<N>::connect(
                hp,
                UdpClientConfig {
                    reply_wait_ns,
                    stale_after: a.stale_after,
                },
            )
            .map_err(input)?,
        )
    } else {
        return Err(CliError::Input(format!(
            "--plant {}: allowed `sim` or `udp://HOST:PORT`",
            a.plant
        )));
    };
    let plant_name = robot_if.describe();

    let mut cfg = RunnerConfig::new(rate, cycles);
    cfg.spin_ns = (a.spin_us * 1e3) as u64;
    cfg.overrun = OverrunPolicy {
        grace_cycles: (a.grace * rate as f64).round() as u64,
        action: match a.overrun {
            OverrunArg::Continue => OverrunAction::Continue,
            OverrunArg::Stop => OverrunAction::Stop {
                consecutive: a.max_misses,
            },
        },
    };
    cfg.watchdog_periods = a.watchdog;
    cfg.stop_hold_cycles = (a.stop_hold * rate as f64).round() as u64;
    cfg.record_every = ((rate as f64 / sc.metrics.record_rate).round() as u64).max(1);
    cfg.start_timeout = Duration::from_secs_f64(a.connect_timeout);
    cfg.watch_signals = true;

    let out_path = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/rt-{}-{}.json", sc.name, crate::unix_time())));

    // real-time setup (the environment is read before it, so that it shows every CPU)
    let environment = rt_setup::environment();
    let request = a.rt.request(true);
    let items = rt_setup::apply(&request);
    if !a.quiet {
        print_rt_items(&items, "rt");
    }
    if a.require_rt {
        let refused: Vec<String> = items
            .iter()
            .filter(|i| !i.applied)
            .map(|i| format!("{}: {}", i.item, i.detail))
            .collect();
        if a.rt.no_rt {
            rt_setup::relax();
            return Err(CliError::Failed("--require-rt with --no-rt: nothing was set up".into()));
        }
        if !refused.is_empty() {
            rt_setup::relax();
            return Err(CliError::Failed(format!(
                "--require-rt: {} item(s) refused:\n  {}",
                refused.len(),
                refused.join("\n  ")
            )));
        }
    }
    pkm_rt::install_stop_signals();
    if !a.quiet {
        eprintln!(
            "rt: {} / {label} ({}) at {rate} Hz for {} s against {plant_name}; Ctrl-C stops safely",
            sc.name,
            config.law(),
            sc.duration
        );
    }

    let refs = prepared.table.clone();
    let mut runner = Runner::new(cfg, ctrl.as_mut(), robot_if, MonotonicClock, refs.as_ref(), supervisor);
    let outcome = runner.run();
    rt_setup::relax();
    let outcome = outcome.map_err(|e| CliError::Failed(format!("{plant_name}: {e}")))?;

    let tracking = report::tracking(
        &prepared.robot,
        &outcome.records,
        rate,
        cfg.record_every,
        outcome.torque_tv,
    );
    let mut rep = RtReport::from_outcome(
        &outcome,
        rate,
        cfg.overrun.grace_cycles,
        cfg.watchdog_periods,
        cfg.overrun.describe(),
        tracking,
    );
    rep.scenario = sc.name.clone();
    rep.controller = label.clone();
    rep.law = config.law().to_string();
    rep.plant = plant_name;
    rep.duration_s = sc.duration;
    rep.rt_setup = items;
    rep.environment = Some(environment);
    rep.settings = serde_json::json!({
        "spin_us": a.spin_us,
        "rt_requested": request,
        "limits": limits,
        "safe_torque": safe,
        "stop_hold_s": a.stop_hold,
        "reply_wait_us": reply_wait_ns as f64 / 1e3,
        "stale_after_commands": a.stale_after,
        "record_every_cycles": cfg.record_every,
    });
    let json = serde_json::to_string_pretty(&rep).expect("serializable");
    if let Some(dir) = out_path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| CliError::Input(format!("{}: {e}", dir.display())))?;
        }
    }
    pkm_sim::output::write_atomic(&out_path, json.as_bytes()).map_err(|e| CliError::Input(e.to_string()))?;
    let summary = rep.summary();
    if a.json {
        println!("{json}");
        eprint!("{summary}");
    } else {
        print!("{summary}");
    }
    eprintln!("report: {}", out_path.display());
    match &outcome.status {
        RunStatus::Completed => Ok(()),
        RunStatus::Stopped(e) => Err(CliError::Failed(format!(
            "safe stop at t = {:.4} s (cycle {}, {:.3} s after the start): {}",
            e.t,
            e.cycle,
            e.wall_s,
            e.cause.describe(ts)
        ))),
    }
}
