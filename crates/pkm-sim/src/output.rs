//! Run directories and their files: `summary.json`, `timing.json`, `tables.md`, `report.md`,
//! `scenario.toml`, the series CSV files (written by the runs), the plots and the 3D replay
//! `replay.html` ([`crate::replay`]).
//!
//! * Every file is written to a temporary name and renamed, so a reader never sees half a
//!   file; a failed write removes its temporary file and is reported with the OS error in
//!   words, while the other files are still written.
//! * A run directory is claimed atomically ([`claim_run_dir`]): a fresh directory, or an
//!   existing empty one, on which a claim file is created exclusively; two runs into the same
//!   directory cannot both claim it, and an existing non-empty directory is refused.
//! * `scenario.toml` is the resolved, self-contained scenario (robot files inlined, CSV
//!   trajectories as samples): `pkm simulate RUN_DIR/scenario.toml` reproduces `summary.json`
//!   bit for bit from any working directory. Wall-clock figures are kept apart, in
//!   `timing.json`, so that `summary.json` depends only on the scenario.

use std::path::PathBuf;

use serde_json::json;

use crate::error::SimError;
pub use crate::files::{claim_run_dir, kept_files, new_run_dir, utc_stamp, write_atomic, RunDirClaim, CLAIM_FILE};
pub use crate::naming::slug;
use crate::plots;
use crate::replay::{write_replay, ReplayError, ReplayMeta, ReplayRun};
use crate::report::ScenarioReport;
use crate::scenario::ReplayFormat;

/// The summary of one scenario as JSON: the results only, no wall-clock figure (those are in
/// [`timing_json`]), so that a rerun of the same scenario gives the same bytes.
pub fn summary_json(rep: &ScenarioReport) -> serde_json::Value {
    let runs: Vec<serde_json::Value> = rep
        .results
        .iter()
        .map(|r| {
            json!({
                "label": r.label,
                "controller": r.law,
                "status": r.status,
                "status_text": r.status.describe(),
                "partial": !r.status.is_completed(),
                "steps": r.steps,
                "t_end_s": r.t_end,
                "metrics": r.metrics,
                "steady_metrics": r.steady,
                "estimates": r.estimates,
                "saturation": r.saturation,
                "warnings": r.saturation.warnings(),
                "series": r.series.as_ref().and_then(|p| p.file_name()).map(|f| f.to_string_lossy().to_string()),
                "series_error": r.series_error.as_ref().map(|e| e.to_string()),
            })
        })
        .collect();
    json!({
        "pkm_version": env!("CARGO_PKG_VERSION"),
        "scenario": rep.scenario.name,
        "scenario_hash": rep.scenario.hash(),
        "paper": rep.scenario.paper,
        "duration_s": rep.scenario.duration,
        "plant_theta": rep.plant_theta,
        "all_completed": rep.all_completed(),
        "interrupted": rep.interrupted(),
        "resolved_scenario": rep.scenario,
        "runs": runs,
    })
}

/// Wall-clock figures of a scenario's runs (they vary from run to run, unlike the summary).
pub fn timing_json(rep: &ScenarioReport) -> serde_json::Value {
    let runs: Vec<serde_json::Value> = rep
        .results
        .iter()
        .map(|r| {
            json!({
                "label": r.label,
                "steps": r.steps,
                "wall_time_s": r.wall_s,
                "simulated_s": r.t_end,
                "real_time_factor": if r.wall_s > 0.0 { r.t_end / r.wall_s } else { 0.0 },
            })
        })
        .collect();
    json!({
        "scenario": rep.scenario.name,
        "plant_period_code": if crate::robot::avx2_period() { "avx2" } else { "baseline" },
        "runs": runs,
    })
}

/// Writes summary, timing, tables, scenario, plots and report of a scenario into its
/// directory. Returns the files that could not be written (path, OS error in words); every
/// other file is written regardless.
pub fn write_scenario_outputs(rep: &ScenarioReport) -> Vec<(String, String)> {
    let dir = &rep.dir;
    let mut failures: Vec<(String, String)> = Vec::new();
    let note = |failures: &mut Vec<(String, String)>, r: Result<(), SimError>| {
        if let Err(SimError::Write { failures: f, .. }) = r {
            failures.extend(f);
        }
    };
    let summary = serde_json::to_string_pretty(&summary_json(rep)).expect("a summary always serializes");
    note(
        &mut failures,
        write_atomic(&dir.join("summary.json"), summary.as_bytes()),
    );
    let timing = serde_json::to_string_pretty(&timing_json(rep)).expect("timing always serializes");
    note(&mut failures, write_atomic(&dir.join("timing.json"), timing.as_bytes()));
    let tables = rep.tables_markdown();
    note(&mut failures, write_atomic(&dir.join("tables.md"), tables.as_bytes()));
    note(
        &mut failures,
        write_atomic(&dir.join("scenario.toml"), rep.scenario.to_toml().as_bytes()),
    );
    let (figures, plot_failures) = if rep.scenario.outputs.plots {
        plots::draw_all(rep)
    } else {
        (Vec::new(), Vec::new())
    };
    failures.extend(plot_failures);
    let replay = match write_scenario_replay(rep) {
        Ok(p) => p,
        Err(SimError::Write { failures: f, .. }) => {
            failures.extend(f);
            None
        }
        Err(e) => {
            failures.push((dir.join("replay.html").display().to_string(), e.to_string()));
            None
        }
    };
    let mut md = String::new();
    md.push_str(&format!(
        "# pkm run report: {}\n\n{}\n\n",
        rep.scenario.name, rep.scenario.description
    ));
    if replay.is_some() {
        md.push_str("3D replay of every run (opens in a browser, no network needed): [replay.html](replay.html)\n\n");
    }
    md.push_str(&format!(
        "pkm {} · scenario hash `{}` · {} s at {} Hz · seed {}\n\n",
        env!("CARGO_PKG_VERSION"),
        &rep.scenario.hash()[..16],
        rep.scenario.duration,
        rep.scenario.control_rate,
        rep.scenario.seed
    ));
    md.push_str(&tables);
    md.push('\n');
    md.push_str(&rep.paper_comparison_markdown());
    for r in &rep.results {
        if !r.status.is_completed() {
            md.push_str(&format!(
                "- **{}**: {}{}\n",
                r.label,
                r.status.describe(),
                if r.series.is_some() {
                    " (its series file is marked partial)"
                } else {
                    ""
                }
            ));
        }
    }
    md.push_str("\n## Figures\n\n");
    if figures.is_empty() && rep.scenario.outputs.plots {
        md.push_str("No figure could be drawn (see the errors the command printed).\n\n");
    }
    for (title, file) in &figures {
        match rep.paper_figure(file) {
            Some(fig) => md.push_str(&format!(
                "### {fig}: {title}\n\nThe paper's {fig}, reproduced.\n\n![{fig}: {title}]({file})\n\n"
            )),
            None => md.push_str(&format!("### {title}\n\n![{title}]({file})\n\n")),
        }
    }
    note(&mut failures, write_atomic(&dir.join("report.md"), md.as_bytes()));
    failures
}

/// Estimated sizes of the files a scenario's run writes.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct OutputEstimate {
    /// `(file name, estimated bytes)`.
    pub files: Vec<(String, u64)>,
    /// Sum of the estimates (bytes).
    pub total_bytes: u64,
}

/// Average bytes per CSV value (shortest round-trip decimals plus the separator), measured on
/// the paper scenarios' series: 17.9-20.8.
const CSV_BYTES_PER_VALUE: f64 = 21.0;
/// A report's plots, summary and tables, measured on the paper scenarios: about 5 MB.
const REPORT_BYTES: u64 = 5_000_000;
/// Above this, `pkm simulate` warns before writing: 2 GB.
pub const LARGE_OUTPUT_BYTES: u64 = 2_000_000_000;

/// What a scenario's run will write: the series CSV per controller (at the record rate, or
/// the control rate with `outputs.full_rate`) and the report files.
pub fn estimate_outputs(sc: &crate::scenario::Scenario, dof: usize) -> OutputEstimate {
    estimate_outputs_with_stride(sc, dof, 1)
}

/// [`estimate_outputs`] for series that keep one recorded sample in `series_stride`
/// ([`crate::run::RunControl::series_stride`]).
pub fn estimate_outputs_with_stride(
    sc: &crate::scenario::Scenario,
    dof: usize,
    series_stride: usize,
) -> OutputEstimate {
    let mut files = Vec::new();
    if sc.outputs.csv {
        let every = if sc.outputs.full_rate {
            1
        } else {
            sc.record_every() * series_stride.max(1)
        };
        let rows = (sc.steps() as u64).div_ceil(every as u64) + 1;
        for (label, c) in &sc.controllers {
            let adaptive = c.is_adaptive();
            let cols = 1 + 8 * dof + if adaptive { 4 } else { 0 };
            files.push((
                format!("series-{}.csv", slug(label)),
                (rows as f64 * cols as f64 * CSV_BYTES_PER_VALUE) as u64,
            ));
        }
    }
    files.push(("summary.json, tables.md, report.md, plots".into(), REPORT_BYTES));
    let total_bytes = files.iter().map(|(_, b)| b).sum();
    OutputEstimate { files, total_bytes }
}

/// Bytes in words: "876 MB", "4.2 GB".
pub fn human_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else if b >= 1e6 {
        format!("{:.0} MB", b / 1e6)
    } else if b >= 1e3 {
        format!("{:.0} kB", b / 1e3)
    } else {
        format!("{b:.0} B")
    }
}

/// Writes `replay.html` into the scenario's directory, unless its outputs say
/// `replay = "none"` or it has no run; returns the path written.
pub fn write_scenario_replay(rep: &ScenarioReport) -> Result<Option<PathBuf>, SimError> {
    let sc = &rep.scenario;
    let Some(first) = rep.results.first() else {
        return Ok(None);
    };
    if sc.outputs.replay == ReplayFormat::None {
        return Ok(None);
    }
    let source = format!(
        "pkm {} · scenario hash {} · {} s at {} Hz · seed {}",
        env!("CARGO_PKG_VERSION"),
        &sc.hash()[..16],
        sc.duration,
        sc.control_rate,
        sc.seed
    );
    let meta = ReplayMeta {
        title: &sc.name,
        description: &sc.description,
        source: &source,
    };
    let runs: Vec<ReplayRun> = rep
        .results
        .iter()
        .map(|r| ReplayRun {
            label: &r.label,
            law: &r.law,
            outcome: r.status.describe(),
            completed: r.status.is_completed(),
            metrics: r.metrics.as_ref(),
            motion: &r.motion,
        })
        .collect();
    let path = rep.dir.join("replay.html");
    write_replay(&path, &meta, first.motion.robot(), &runs).map_err(|e| match e {
        ReplayError::Io { path, message } => SimError::Write {
            failures: vec![(path, message)],
            kept: Vec::new(),
        },
        other => SimError::Write {
            failures: vec![(path.display().to_string(), other.to_string())],
            kept: Vec::new(),
        },
    })?;
    Ok(Some(path))
}
