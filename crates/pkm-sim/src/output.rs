//! Run directories and their files: `summary.json`, `tables.md`, `report.md`, the series CSV
//! files (written by the runs), the plots and the 3D replay `replay.html` ([`crate::replay`]). Every file is written to a temporary name and
//! renamed, so a reader never sees half a file; an existing non-empty run directory is refused.

use std::path::Path;

use serde_json::json;

use crate::experiment::ScenarioReport;
use crate::plots;
use crate::run::SimError;

fn io(path: &Path, e: std::io::Error) -> SimError {
    SimError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// A file-name-safe version of a label.
pub fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect::<String>()
        .split('-')
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join("-")
}

/// Creates a fresh run directory; refuses one that exists and is not empty.
pub fn create_run_dir(dir: &Path) -> Result<(), SimError> {
    if dir.exists() {
        let non_empty = std::fs::read_dir(dir).map_err(|e| io(dir, e))?.next().is_some();
        if non_empty {
            return Err(SimError::Io {
                path: dir.display().to_string(),
                message: "the run directory exists and is not empty; choose another --out (runs are never overwritten)"
                    .into(),
            });
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))
}

/// Writes `bytes` to `path` atomically (temporary file in the same directory, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SimError> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("out")
    ));
    std::fs::write(&tmp, bytes).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

/// The summary of one scenario as JSON.
pub fn summary_json(rep: &ScenarioReport) -> serde_json::Value {
    let runs: Vec<serde_json::Value> = rep
        .results
        .iter()
        .map(|r| {
            json!({
                "label": r.label,
                "controller": r.law,
                "status": r.status,
                "partial": !r.status.is_completed(),
                "steps": r.steps,
                "wall_time_s": r.wall_s,
                "speed_limit_violations": r.speed_violations.0,
                "first_speed_limit_violation_s": r.speed_violations.1,
                "metrics": r.metrics,
                "steady_metrics": r.steady,
                "series": r.series.as_ref().and_then(|p| p.file_name()).map(|f| f.to_string_lossy().to_string()),
            })
        })
        .collect();
    json!({
        "pkm_version": env!("CARGO_PKG_VERSION"),
        "scenario": rep.scenario.name,
        "scenario_hash": rep.scenario.hash(),
        "resolved_scenario": rep.scenario,
        "all_completed": rep.all_completed(),
        "runs": runs,
    })
}

/// Writes summary, tables, plots and report of a scenario into its directory.
pub fn write_scenario_outputs(rep: &ScenarioReport) -> Result<(), SimError> {
    let dir = &rep.dir;
    let summary = serde_json::to_string_pretty(&summary_json(rep)).map_err(|e| SimError::Other(e.to_string()))?;
    write_atomic(&dir.join("summary.json"), summary.as_bytes())?;
    let tables = rep.tables_markdown();
    write_atomic(&dir.join("tables.md"), tables.as_bytes())?;
    write_atomic(&dir.join("scenario.toml"), rep.scenario.to_toml().as_bytes())?;
    let figures = if rep.scenario.outputs.plots {
        plots::draw_all(rep)?
    } else {
        Vec::new()
    };
    let replay = crate::replay::write_scenario_replay(rep)?;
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
    for r in &rep.results {
        if !r.status.is_completed() {
            md.push_str(&format!(
                "- **{}**: {} (its series file is marked partial)\n",
                r.label,
                r.status.describe()
            ));
        }
        if r.speed_violations.0 > 0 {
            md.push_str(&format!(
                "- {}: joint speed above the actuator limit on {} samples (first at t = {:.3} s)\n",
                r.label,
                r.speed_violations.0,
                r.speed_violations.1.unwrap_or(0.0)
            ));
        }
    }
    md.push_str("\n## Figures\n\n");
    for (title, file) in &figures {
        md.push_str(&format!("### {title}\n\n![{title}]({file})\n\n"));
    }
    write_atomic(&dir.join("report.md"), md.as_bytes())
}
