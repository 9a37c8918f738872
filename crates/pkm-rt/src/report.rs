//! The run's report: timing telemetry, deadline misses, link counters, the stop cause, the
//! RT setup and the tracking metrics, as JSON (`--out FILE.json`) and as a text summary.

use pkm_model::Robot;
use pkm_traj::metrics::Metrics;
use pkm_traj::recorder::{RecorderConfig, TrackingRecorder};
use serde::{Deserialize, Serialize};

use crate::histogram::HistogramSummary;
use crate::interface::LinkStats;
use crate::rt_setup::{RtEnvironment, RtItem};
use crate::runner::{Record, RunOutcome, RunStatus};
use crate::wait::WaitChoice;

/// Tracking metrics as the controller sees them: the paper's criteria from the measured
/// joints and their forward model (as `pkm simulate` computes them), over a window; the
/// estimates of an adaptive law. The true-state errors are the plant's to report
/// (`pkm plant serve --json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingReport {
    /// The requested window `[start, end]` (s); `None` for the records of the whole run.
    #[serde(default)]
    pub window_s: Option<[f64; 2]>,
    /// The part of the window the run covered, `[start, min(end, t_end)]` (s): shorter than
    /// the window for a run that stopped inside it.
    #[serde(default)]
    pub span_s: Option<[f64; 2]>,
    /// Recorded samples.
    pub samples: u64,
    /// Record rate (Hz).
    pub record_rate_hz: f64,
    /// RMSE_q (deg).
    pub rmse_q_deg: f64,
    /// Max joint error (deg).
    pub max_q_deg: f64,
    /// RMSE_c (mm).
    pub rmse_c_mm: f64,
    /// Max Cartesian position error (mm).
    pub max_c_mm: f64,
    /// RMSE_r (deg), 4-DOF robots.
    pub rmse_r_deg: f64,
    /// Max rotation error (deg).
    pub max_r_deg: f64,
    /// E_τ (N·m) over the recorded samples.
    pub e_tau: f64,
    /// Max |τ| (N·m).
    pub max_tau: f64,
    /// Torque total variation over every cycle in the window (N·m).
    pub torque_tv: f64,
}

impl TrackingReport {
    /// The controller's part of `m` (every field but the true-state errors).
    pub fn from_metrics(m: &Metrics, record_rate_hz: f64) -> Self {
        TrackingReport {
            window_s: m.window[1].is_finite().then_some(m.window),
            span_s: Some(m.span),
            samples: m.samples,
            record_rate_hz,
            rmse_q_deg: m.rmse_q_deg,
            max_q_deg: m.max_q_deg,
            rmse_c_mm: m.rmse_c_mm,
            max_c_mm: m.max_c_mm,
            rmse_r_deg: m.rmse_r_deg,
            max_r_deg: m.max_r_deg,
            e_tau: m.e_tau,
            max_tau: m.max_tau,
            torque_tv: m.torque_tv,
        }
    }
}

/// Computes the tracking metrics of a run from its records, after it (every record in one
/// window; the torque total variation of every cycle is `torque_tv`). A run with
/// [`crate::Runner::with_tracking`] has the metrics of the simulator's recorder in
/// [`RunOutcome::metrics`] instead (windows, estimates).
pub fn tracking<const N: usize>(
    robot: &Robot<N>,
    records: &[Record<N>],
    rate_hz: u32,
    record_every: u64,
    torque_tv: f64,
) -> Option<TrackingReport> {
    let x0 = records.first().map(|r| r.x_d).unwrap_or(robot.home);
    let cfg = RecorderConfig::for_run((0.0, f64::INFINITY), None, 1, records.len() as u64, None);
    let mut rec = TrackingRecorder::<N>::new(cfg, x0);
    let ts = 1.0 / rate_hz as f64;
    for r in records {
        // a pose the forward model cannot place (after a fault) is left out
        let _ = rec.record(robot, r.cycle as f64 * ts, &r.q, &r.q_d, &r.x_d, None, &r.tau, None);
    }
    let t_end = records.last().map(|r| (r.cycle + 1) as f64 * ts).unwrap_or(0.0);
    let m = rec.finish(t_end).metrics?;
    Some(TrackingReport {
        torque_tv,
        ..TrackingReport::from_metrics(&m, rate_hz as f64 / record_every.max(1) as f64)
    })
}

/// The stop, if any.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    /// `completed` or `safe-stop`.
    pub status: String,
    /// Stop cause kind (`watchdog`, `position-limit`, …).
    pub cause_kind: Option<String>,
    /// Stop cause, in words.
    pub cause: Option<String>,
    /// Control time of the stop (s).
    pub t_s: Option<f64>,
    /// Cycle of the stop.
    pub cycle: Option<u64>,
    /// Wall-clock time since the loop started (s).
    pub wall_s: Option<f64>,
    /// The safe torque sent after the stop (N·m).
    pub safe_torque: Vec<f64>,
}

/// Timing quantities.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimingReport {
    /// Cycles at the start excluded from the statistics (grace period).
    pub grace_cycles: u64,
    /// Wake-up lateness after each absolute deadline.
    pub lateness: HistogramSummary,
    /// Wake-up to wake-up interval.
    pub period: HistogramSummary,
    /// Controller step.
    pub compute: HistogramSummary,
    /// Time in the robot interface's `read` + `write` (for UDP, `write` includes the bounded
    /// wait for the answer).
    pub plant_io: HistogramSummary,
    /// Command → measurement round trip (UDP only).
    pub round_trip: Option<HistogramSummary>,
    /// Wake-up to end of the cycle's work.
    pub cycle_busy: HistogramSummary,
    /// The spin margin's budget, with a spin margin under SCHED_FIFO.
    #[serde(default)]
    pub spin_budget: Option<SpinBudgetReport>,
}

/// How the [`crate::wait::SpinBudget`] handled the spin margin.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SpinBudgetReport {
    /// The margin chosen (µs).
    pub margin_us: f64,
    /// The smallest margin the budget used (µs).
    pub min_margin_us: f64,
    /// The highest running share of a 100 ms window.
    pub max_running_share: f64,
}

/// Deadline misses.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DeadlineReport {
    /// Cycles that ended after the next deadline, after the grace period.
    pub misses: u64,
    /// The same, during the grace period.
    pub misses_in_grace: u64,
    /// Longest run of consecutive misses.
    pub max_consecutive_misses: u32,
    /// Cycles skipped (whole periods lost).
    pub skipped_cycles: u64,
    /// First missing cycle's control time (s).
    pub first_miss_t_s: Option<f64>,
    /// The overrun policy.
    pub overrun_policy: String,
}

/// Measurement freshness.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FreshnessReport {
    /// Watchdog budget (periods).
    pub watchdog_periods: u32,
    /// Cycles without a fresh measurement.
    pub missing_cycles: u64,
    /// Longest run of them.
    pub max_missing_run: u64,
}

/// The whole report of `pkm rt`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RtReport {
    /// Scenario name.
    pub scenario: String,
    /// Controller label in the scenario (or the law name).
    pub controller: String,
    /// Law.
    pub law: String,
    /// Plant (`in-process simulation`, `udp://…`).
    pub plant: String,
    /// Loop rate (Hz).
    pub rate_hz: u32,
    /// Lockstep (no clock) or real time.
    #[serde(default)]
    pub lockstep: bool,
    /// How the loop waited, and why (real time).
    #[serde(default)]
    pub wait: Option<WaitChoice>,
    /// Requested duration (s).
    pub duration_s: f64,
    /// Cycles executed.
    pub cycles_run: u64,
    /// Cycle index reached (executed + skipped).
    pub last_cycle: u64,
    /// Wall-clock duration of the loop (s).
    pub elapsed_s: f64,
    /// How it ended.
    pub status: StatusReport,
    /// RT setup, item by item.
    pub rt_setup: Vec<RtItem>,
    /// Kernel and CPUs.
    pub environment: Option<RtEnvironment>,
    /// Timing.
    pub timing: TimingReport,
    /// Deadline misses.
    pub deadlines: DeadlineReport,
    /// Freshness of the measurements.
    pub measurements: FreshnessReport,
    /// Link counters (UDP).
    pub link: Option<LinkStats>,
    /// Tracking metrics over the scenario's metric window; `null` when no sample was recorded
    /// in it.
    pub tracking: Option<TrackingReport>,
    /// The same over the scenario's steady window, if it has one and it holds samples.
    #[serde(default)]
    pub tracking_steady: Option<TrackingReport>,
    /// How the adaptive estimates converged (adaptive laws): final value, running-mean settle
    /// time, ripple, as `pkm simulate` reports them.
    #[serde(default)]
    pub estimates: Option<pkm_traj::metrics::EstimateSummary>,
    /// The settings of the run (limits, safe torque, spin, …), free-form.
    pub settings: serde_json::Value,
    /// The 3D replay page of the recorded motion written beside the report (`pkm rt`), if any.
    #[serde(default)]
    pub replay: Option<String>,
}

impl RtReport {
    /// Fills the run-dependent parts from an outcome.
    pub fn from_outcome<const N: usize>(
        out: &RunOutcome<N>,
        rate_hz: u32,
        grace_cycles: u64,
        watchdog_periods: u32,
        policy: String,
        tracking: Option<TrackingReport>,
    ) -> Self {
        let period = 1.0 / rate_hz as f64;
        let tel = &out.telemetry;
        let status = match &out.status {
            RunStatus::Completed => StatusReport {
                status: "completed".into(),
                safe_torque: out.stop_torque.iter().copied().collect(),
                ..Default::default()
            },
            RunStatus::Stopped(e) => StatusReport {
                status: "safe-stop".into(),
                cause_kind: Some(e.cause.kind().into()),
                cause: Some(e.cause.describe(period)),
                t_s: Some(e.t),
                cycle: Some(e.cycle),
                wall_s: Some(e.wall_s),
                safe_torque: out.stop_torque.iter().copied().collect(),
            },
        };
        Self {
            rate_hz,
            cycles_run: out.cycles_run,
            last_cycle: out.last_cycle,
            elapsed_s: out.elapsed_s,
            status,
            timing: TimingReport {
                grace_cycles,
                lateness: tel.lateness.summary(),
                period: tel.period.summary(),
                compute: tel.compute.summary(),
                plant_io: tel.io.summary(),
                round_trip: if tel.round_trip.count() > 0 {
                    Some(tel.round_trip.summary())
                } else {
                    None
                },
                cycle_busy: tel.busy.summary(),
                spin_budget: tel.spin_budget.map(|(m, min, share)| SpinBudgetReport {
                    margin_us: m as f64 / 1e3,
                    min_margin_us: min as f64 / 1e3,
                    max_running_share: share,
                }),
            },
            deadlines: DeadlineReport {
                misses: tel.misses,
                misses_in_grace: tel.grace_misses,
                max_consecutive_misses: tel.max_consecutive_misses,
                skipped_cycles: tel.skipped_cycles,
                first_miss_t_s: tel.first_miss_cycle.map(|c| c as f64 * period),
                overrun_policy: policy,
            },
            measurements: FreshnessReport {
                watchdog_periods,
                missing_cycles: tel.missing_measurements,
                max_missing_run: tel.max_missing_run,
            },
            link: out.link,
            tracking,
            estimates: out.estimates.clone(),
            ..Default::default()
        }
    }

    /// How a completed run went, in words: the cycles, and in real time how many of them
    /// missed their deadline (as a share of the timed cycles, after the grace) and how many
    /// periods were skipped: "completed with 0.62 % deadline misses: …".
    pub fn completed_words(&self) -> String {
        let d = &self.deadlines;
        let head = format!("{} cycles in {:.3} s", self.cycles_run, self.elapsed_s);
        if self.lockstep {
            return format!("completed: {head} (lockstep: no deadlines)");
        }
        if d.misses == 0 && d.skipped_cycles == 0 {
            return format!("completed: {head}, every deadline met after the grace");
        }
        let timed = self.cycles_run.saturating_sub(self.timing.grace_cycles).max(1);
        let share = 100.0 * d.misses as f64 / timed as f64;
        let share = if share > 0.0 && share < 0.01 {
            "< 0.01".to_string()
        } else {
            format!("{share:.2}")
        };
        let skipped = match d.skipped_cycles {
            0 => String::new(),
            n => format!(
                "; {n} periods were skipped after late cycles (the reference stays on the clock: the controller's command was held over them)"
            ),
        };
        format!(
            "completed with {share} % deadline misses: {head}; {} of the {timed} cycles after the grace ended after their next deadline{skipped}",
            d.misses
        )
    }

    /// The text summary printed on exit.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let t = &self.timing;
        s.push_str(&format!(
            "pkm rt: {} / {} ({}) on {} at {} Hz{}\n",
            self.scenario,
            self.controller,
            self.law,
            self.plant,
            self.rate_hz,
            if self.lockstep { ", lockstep" } else { "" }
        ));
        match self.status.status.as_str() {
            "completed" => s.push_str(&format!("  status     {}\n", self.completed_words())),
            _ => s.push_str(&format!(
                "  status     SAFE STOP at t = {:.4} s (cycle {}): {}\n",
                self.status.t_s.unwrap_or(0.0),
                self.status.cycle.unwrap_or(0),
                self.status.cause.clone().unwrap_or_default()
            )),
        }
        let applied = self.rt_setup.iter().filter(|i| i.applied).count();
        s.push_str(&format!(
            "  rt setup   {applied}/{} applied{}\n",
            self.rt_setup.len(),
            self.rt_setup
                .iter()
                .filter(|i| !i.applied)
                .map(|i| format!("; {}: {}", i.item, i.detail))
                .collect::<String>()
        ));
        if let Some(w) = &self.wait {
            s.push_str(&format!("  wait       {} ({}): {}\n", w.chosen, w.requested, w.reason));
        }
        if let Some(b) = &t.spin_budget {
            s.push_str(&format!(
                "  spin       margin {:.0} µs, down to {:.0} µs to stay in the real-time budget (highest running share {:.0} %)\n",
                b.margin_us,
                b.min_margin_us,
                100.0 * b.max_running_share
            ));
        }
        if self.lockstep {
            s.push_str(&format!("  exchange   {}\n", t.period.line()));
        } else {
            s.push_str(&format!("  lateness   {}\n", t.lateness.line()));
            s.push_str(&format!("  period     {}\n", t.period.line()));
        }
        s.push_str(&format!("  compute    {}\n", t.compute.line()));
        s.push_str(&format!("  plant i/o  {}\n", t.plant_io.line()));
        if let Some(r) = &t.round_trip {
            s.push_str(&format!("  round trip {}\n", r.line()));
        }
        let d = &self.deadlines;
        if !self.lockstep {
            s.push_str(&format!(
                "  deadlines  {} missed after the {}-cycle grace ({} during it), longest run {}, {} cycles skipped; policy: {}\n",
                d.misses, t.grace_cycles, d.misses_in_grace, d.max_consecutive_misses, d.skipped_cycles, d.overrun_policy
            ));
        }
        s.push_str(&format!(
            "  freshness  {} cycles without a fresh measurement (longest run {}; watchdog {} periods)\n",
            self.measurements.missing_cycles, self.measurements.max_missing_run, self.measurements.watchdog_periods
        ));
        if let Some(l) = &self.link {
            s.push_str(&format!(
                "  link       sent {}, received {}, accepted {}, late replies {}, not applied (stale) {}, socket errors {}; rejected: {}\n",
                l.sent,
                l.received,
                l.accepted,
                l.late_replies,
                l.stale_commands,
                l.link_errors,
                l.rejected.describe()
            ));
        }
        for (name, tr) in [
            ("tracking", self.tracking.as_ref()),
            ("steady", self.tracking_steady.as_ref()),
        ] {
            let Some(tr) = tr else {
                if name == "tracking" {
                    s.push_str(&format!("  {name:<10} n/a: no recorded sample in the window\n"));
                }
                continue;
            };
            let w = match (tr.window_s, tr.span_s) {
                (Some(w), Some(sp)) if sp != w => {
                    format!(
                        " in [{}, {}] s (the part of [{}, {}] s the run covered)",
                        sp[0], sp[1], w[0], w[1]
                    )
                }
                (Some([a, b]), _) => format!(" in [{a}, {b}] s"),
                _ => String::new(),
            };
            if tr.samples == 0 {
                s.push_str(&format!("  {name:<10} n/a: no recorded sample{w}\n"));
                continue;
            }
            s.push_str(&format!(
                "  {name:<10} RMSE_q {:.4} deg (max {:.4}), RMSE_c {:.4} mm (max {:.4}), RMSE_r {:.4} deg, E_τ {:.4e} N·m, max |τ| {:.3} N·m over {} samples{w}\n",
                tr.rmse_q_deg, tr.max_q_deg, tr.rmse_c_mm, tr.max_c_mm, tr.rmse_r_deg, tr.e_tau, tr.max_tau, tr.samples
            ));
        }
        if let Some(e) = &self.estimates {
            let v: Vec<String> = (0..e.final_value.len())
                .filter(|&j| e.adapted[j])
                .map(|j| {
                    let settle = e.settle_s[j]
                        .map(|t| format!("settled from t = {t:.1} s"))
                        .unwrap_or_else(|| "not settled".into());
                    format!("{} → {:.5} ({settle})", e.names[j], e.final_value[j])
                })
                .collect();
            s.push_str(&format!("  estimates  {}\n", v.join("; ")));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn completed(misses: u64, skipped: u64, lockstep: bool) -> RtReport {
        RtReport {
            lockstep,
            cycles_run: 100_000 - skipped,
            elapsed_s: 10.0,
            status: StatusReport {
                status: "completed".into(),
                ..Default::default()
            },
            timing: TimingReport {
                grace_cycles: 2_000,
                ..Default::default()
            },
            deadlines: DeadlineReport {
                misses,
                skipped_cycles: skipped,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    #[test]
    fn a_completed_run_says_how_many_deadlines_it_missed() {
        let r = completed(617, 160, false);
        let w = r.completed_words();
        assert!(
            w.starts_with("completed with 0.63 % deadline misses: 99840 cycles"),
            "{w}"
        );
        assert!(w.contains("617 of the 97840 cycles after the grace"), "{w}");
        assert!(w.contains("160 periods were skipped"), "{w}");
        assert!(r.summary().contains(&format!("  status     {w}\n")));
        let w = completed(0, 0, false).completed_words();
        assert!(w.contains("every deadline met"), "{w}");
        assert!(!w.contains("misses"), "{w}");
        let w = completed(0, 0, true).completed_words();
        assert!(w.contains("lockstep: no deadlines"), "{w}");
        assert!(completed(3, 0, false)
            .completed_words()
            .starts_with("completed with < 0.01 %"));
    }
}
