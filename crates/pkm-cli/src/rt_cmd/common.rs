//! What `pkm plant serve` and `pkm rt` share: the real-time setup's options, the scenario's
//! loading with `--rate` / `--duration`, and the wording of errors and of the setup.

use std::path::PathBuf;

use clap::Args;
use pkm_rt::config::{self as rtconfig, ConfigError};
use pkm_rt::rt_setup::{self, RtItem, RtRequest};
use pkm_rt::wait::{self, WaitChoice, WaitMode, WaitRequest};
use pkm_sim::scenario::{self, Scenario};

use crate::CliError;

/// Options of the real-time setup and of the waiting, shared by both commands.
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
    /// How to wait between periods: `auto` (measure this machine's wake-up lateness at
    /// start-up and choose), `sleep`, `spin=US` (sleep until US µs before each deadline, then
    /// busy-wait) or `poll` (busy-wait all the time).
    #[arg(long, default_value = "auto")]
    pub wait: String,
    /// Length of the start-up calibration of `--wait auto` (ms).
    #[arg(long, default_value_t = 200.0)]
    pub calibration_ms: f64,
}

impl RtSetupArgs {
    pub(crate) fn request(&self, default_cpu_last: bool) -> RtRequest {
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
        // lockstep too: it does not depend on timing, but SCHED_FIFO keeps other tasks from
        // taking the CPU of a busy-polling exchange (the kernel's RT throttling costs it 50 ms
        // a second; a normal thread loses far more to a busy machine)
        RtRequest {
            lock_memory: true,
            fifo_priority: Some(self.priority),
            cpu,
            timer_slack_ns: Some(1),
        }
    }

    pub(crate) fn wait_request(&self, spin_us: f64) -> Result<WaitRequest, CliError> {
        rtconfig::to_ns("--calibration-ms", self.calibration_ms, 1e6, false).map_err(input)?;
        if spin_us != 0.0 {
            let ns = rtconfig::to_ns("--spin-us", spin_us, 1e3, false).map_err(input)?;
            return Ok(WaitRequest::Forced(WaitMode::Spin { margin_ns: ns }));
        }
        WaitRequest::parse(&self.wait)
            .map_err(|e| CliError::Input(format!("--wait {}: allowed {}", self.wait, e.allowed)))
    }

    /// The RT setup, then (real time) the calibration and the choice of the wait mode; a
    /// busy-polling thread leaves SCHED_FIFO. Returns the items and the choice.
    pub(crate) fn apply(
        &self,
        default_cpu_last: bool,
        lockstep: bool,
        period_ns: u64,
        request: WaitRequest,
    ) -> Result<(RtRequest, Vec<RtItem>, Option<WaitChoice>), CliError> {
        let req = self.request(default_cpu_last);
        let mut items = rt_setup::apply(&req);
        if lockstep {
            return Ok((req, items, None));
        }
        let cal_ns = rtconfig::to_ns("--calibration-ms", self.calibration_ms, 1e6, false).map_err(input)?;
        let calibration = match request {
            WaitRequest::Auto => Some(wait::calibrate(period_ns, cal_ns)),
            WaitRequest::Forced(_) => None,
        };
        let fifo = items.iter().any(|i| i.applied && i.item.starts_with("SCHED_FIFO"));
        let choice = wait::choose(request, calibration, period_ns, fifo);
        if choice.mode == WaitMode::Poll {
            items.extend(rt_setup::relax_for_polling(&items));
        }
        Ok((req, items, Some(choice)))
    }
}

pub(crate) fn input(e: impl std::fmt::Display) -> CliError {
    CliError::Input(e.to_string())
}

/// A configuration error of the library, named by the option it came from.
pub(crate) fn option_error(e: ConfigError, options: &[(&str, &str)]) -> CliError {
    match options
        .iter()
        .find(|(f, _)| e.field == *f || e.field.starts_with(&format!("{f}.")))
    {
        Some((_, flag)) => CliError::Input(format!("{flag}: {e}")),
        None => CliError::Input(e.to_string()),
    }
}

pub(crate) fn load(spec: &str) -> Result<(Scenario, Option<PathBuf>), CliError> {
    scenario::load(spec).map_err(input)
}

pub(crate) fn apply_rate(sc: &mut Scenario, rate: Option<u32>, duration: Option<f64>) -> Result<u32, CliError> {
    if let Some(r) = rate {
        rtconfig::check_rate("--rate", r).map_err(input)?;
        sc.control_rate = r as f64;
        sc.metrics.record_rate = sc.metrics.record_rate.min(r as f64);
    }
    if let Some(d) = duration {
        sc.duration = d;
    }
    sc.validate()
        .map_err(|e| CliError::Input(format!("{}: {} (allowed: {})", e.key, e.value, e.allowed)))?;
    rtconfig::whole_rate("control_rate", sc.control_rate).map_err(|e| {
        CliError::Input(format!(
            "{e} (the real-time loop needs a whole number of Hz: use --rate)"
        ))
    })
}

pub(crate) fn print_rt_items(items: &[RtItem], choice: Option<&WaitChoice>, lockstep: bool, who: &str) {
    if items.is_empty() {
        eprintln!("{who}: real-time setup skipped (--no-rt)");
    } else {
        eprintln!("{who}: real-time setup:");
        for i in items {
            eprintln!("  {:<40} {}", i.item, i.detail);
        }
    }
    if lockstep {
        eprintln!("  {:<40} lockstep: no clock, no waiting for deadlines", "wait");
    }
    if let Some(c) = choice {
        if let Some(cal) = &c.calibration {
            eprintln!("  {:<40} {}", "calibration", cal.line());
        }
        eprintln!("  {:<40} {} ({}): {}", "wait", c.chosen, c.requested, c.reason);
    }
}
