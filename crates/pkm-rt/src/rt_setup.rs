//! Real-time setup of the calling thread, attempted item by item: memory locking, SCHED_FIFO
//! priority, CPU affinity, timer slack. Each item is reported "applied" or "refused: reason";
//! the caller decides whether a refusal is fatal (`pkm rt --require-rt`).

use serde::{Deserialize, Serialize};

use crate::sys;

/// What to attempt.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RtRequest {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` and a prefaulted stack.
    pub lock_memory: bool,
    /// SCHED_FIFO at this priority (1-99).
    pub fifo_priority: Option<i32>,
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
    /// Timer slack (ns); the Linux default of 50 µs delays every timed wake-up of a normal
    /// thread by up to that much.
    pub timer_slack_ns: Option<u64>,
}

impl Default for RtRequest {
    /// Everything: memory lock, FIFO 80, the last allowed CPU, 1 ns slack.
    fn default() -> Self {
        Self {
            lock_memory: true,
            fifo_priority: Some(80),
            cpu: sys::allowed_cpus().last().copied(),
            timer_slack_ns: Some(1),
        }
    }
}

impl RtRequest {
    /// Nothing at all (`--no-rt`).
    pub fn none() -> Self {
        Self {
            lock_memory: false,
            fifo_priority: None,
            cpu: None,
            timer_slack_ns: None,
        }
    }
}

/// The outcome of one item.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RtItem {
    /// What was attempted.
    pub item: String,
    /// Whether it was applied.
    pub applied: bool,
    /// "applied (…)" or "refused: reason".
    pub detail: String,
}

impl RtItem {
    fn ok(item: String, detail: impl Into<String>) -> Self {
        let d = detail.into();
        Self {
            item,
            applied: true,
            detail: if d.is_empty() {
                "applied".into()
            } else {
                format!("applied ({d})")
            },
        }
    }

    fn refused(item: String, reason: impl Into<String>) -> Self {
        Self {
            item,
            applied: false,
            detail: format!("refused: {}", reason.into()),
        }
    }
}

fn os_reason(e: &std::io::Error) -> String {
    match e.raw_os_error() {
        Some(libc::EPERM) => "EPERM, operation not permitted".into(),
        Some(libc::ENOMEM) => "ENOMEM".into(),
        Some(libc::EINVAL) => "EINVAL, invalid argument".into(),
        _ => e.to_string(),
    }
}

/// Attempts every requested item on the calling thread, in order, and reports each.
pub fn apply(req: &RtRequest) -> Vec<RtItem> {
    let mut out = Vec::new();
    if req.lock_memory {
        let item = "memory lock (mlockall current+future)".to_string();
        match sys::lock_memory() {
            Ok(()) => {
                sys::prefault_stack(256 * 1024);
                out.push(RtItem::ok(item, "stack prefaulted 256 KiB"));
            }
            Err(e) => {
                let lim = sys::memlock_limit()
                    .map(|b| {
                        format!(
                            "RLIMIT_MEMLOCK {} KiB; raise it with `ulimit -l` or run as root",
                            b / 1024
                        )
                    })
                    .unwrap_or_default();
                out.push(RtItem::refused(
                    item,
                    format!("{} {lim}", os_reason(&e)).trim().to_string(),
                ));
            }
        }
    }
    if let Some(p) = req.fifo_priority {
        let item = format!("SCHED_FIFO priority {p}");
        match sys::set_fifo(p) {
            Ok(()) => {
                let throttle = std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us")
                    .ok()
                    .map(|s| format!("RT throttling: sched_rt_runtime_us = {}", s.trim()))
                    .unwrap_or_default();
                out.push(RtItem::ok(item, throttle));
            }
            Err(e) => {
                let hint = match sys::rtprio_limit() {
                    Some(l) => format!("; RLIMIT_RTPRIO is {l}: needs CAP_SYS_NICE or `ulimit -r {p}`"),
                    None => "; the container or kernel does not allow real-time policies".into(),
                };
                out.push(RtItem::refused(item, format!("{}{hint}", os_reason(&e))));
            }
        }
    }
    if let Some(c) = req.cpu {
        let item = format!("CPU affinity (CPU {c})");
        let allowed = sys::allowed_cpus();
        if !allowed.contains(&c) {
            out.push(RtItem::refused(
                item,
                format!("CPU {c} is not available (allowed: {allowed:?})"),
            ));
        } else {
            match sys::set_affinity(c) {
                Ok(()) => {
                    let iso = std::fs::read_to_string("/sys/devices/system/cpu/isolated")
                        .map(|s| s.trim().to_string())
                        .unwrap_or_default();
                    let note = if iso.is_empty() {
                        "not an isolated CPU: other tasks share it".to_string()
                    } else {
                        format!("isolated CPUs: {iso}")
                    };
                    out.push(RtItem::ok(item, note));
                }
                Err(e) => out.push(RtItem::refused(item, os_reason(&e))),
            }
        }
    }
    if let Some(ns) = req.timer_slack_ns {
        let item = format!("timer slack {ns} ns");
        let before = sys::timer_slack();
        match sys::set_timer_slack(ns) {
            Ok(()) => out.push(RtItem::ok(
                item,
                before.map(|b| format!("was {b} ns")).unwrap_or_default(),
            )),
            Err(e) => out.push(RtItem::refused(item, os_reason(&e))),
        }
    }
    out
}

/// Undoes the scheduling policy (back to SCHED_OTHER), e.g. before writing reports.
pub fn relax() {
    let _ = sys::set_other();
}

/// For a thread that will busy-poll without ever sleeping ([`crate::WaitMode::Poll`]): back
/// to SCHED_OTHER, since the kernel's real-time throttling (`sched_rt_runtime_us`, 95 % by
/// default) would stop a SCHED_FIFO thread that never sleeps for 50 ms every second, and the
/// highest normal priority (nice −20), so that other normal tasks rarely take its CPU.
/// Returns the item to report, if SCHED_FIFO had been applied.
pub fn relax_for_polling(applied: &[RtItem]) -> Option<RtItem> {
    let fifo = applied.iter().any(|i| i.applied && i.item.starts_with("SCHED_FIFO"));
    if !fifo {
        return None;
    }
    let item = "SCHED_FIFO dropped for busy-polling".to_string();
    Some(match sys::set_other() {
        Ok(()) => {
            let nice = match sys::set_nice(-20) {
                Ok(()) => "SCHED_OTHER at nice -20".to_string(),
                Err(e) => format!("SCHED_OTHER (nice -20 refused: {})", os_reason(&e)),
            };
            RtItem::ok(
                item,
                format!(
                    "a real-time thread that never sleeps is throttled 50 ms per second; polling runs under {nice}"
                ),
            )
        }
        Err(e) => RtItem::refused(item, os_reason(&e)),
    })
}

/// Whether the kernel throttles real-time threads (`sched_rt_runtime_us` is not -1) and its
/// budget (µs per `sched_rt_period_us`).
pub fn rt_throttling() -> Option<(i64, i64)> {
    let read = |f: &str| {
        std::fs::read_to_string(f)
            .ok()
            .and_then(|s| s.trim().parse::<i64>().ok())
    };
    let runtime = read("/proc/sys/kernel/sched_rt_runtime_us")?;
    let period = read("/proc/sys/kernel/sched_rt_period_us")?;
    (runtime >= 0).then_some((runtime, period))
}

/// The environment that matters for timing: kernel, preemption model, isolated CPUs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RtEnvironment {
    /// `uname -srv`.
    pub kernel: String,
    /// PREEMPT_RT kernel (`/sys/kernel/realtime` is 1).
    pub preempt_rt: bool,
    /// Preemption model from the kernel version string (`PREEMPT_RT`, `PREEMPT_DYNAMIC`, …).
    pub preemption: String,
    /// CPUs this process may use.
    pub cpus: Vec<usize>,
    /// `/sys/devices/system/cpu/isolated`.
    pub isolated_cpus: String,
}

/// Reads the [`RtEnvironment`].
pub fn environment() -> RtEnvironment {
    let kernel = sys::uname();
    let preempt_rt = std::fs::read_to_string("/sys/kernel/realtime")
        .map(|s| s.trim() == "1")
        .unwrap_or(false);
    let preemption = ["PREEMPT_RT", "PREEMPT_DYNAMIC", "PREEMPT"]
        .iter()
        .find(|p| kernel.contains(*p))
        .map(|s| s.to_string())
        .unwrap_or_else(|| "none (voluntary or server)".into());
    RtEnvironment {
        kernel,
        preempt_rt,
        preemption,
        cpus: sys::allowed_cpus(),
        isolated_cpus: std::fs::read_to_string("/sys/devices/system/cpu/isolated")
            .map(|s| s.trim().to_string())
            .unwrap_or_default(),
    }
}
