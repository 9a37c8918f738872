//! # pkm-sim
//!
//! The simulated robot and the experiments: trajectories ([`trajectory`]), the checked joint
//! reference table ([`reference`](mod@reference)) and the metrics ([`metrics`]) — these three
//! live in `pkm-traj`, shared with the real-time runner — the high-fidelity plant behind sensors and actuators
//! ([`robot`]), robot description files ([`robot_file`]: the model layer reads no files),
//! scenarios as TOML ([`scenario`]), closed-loop runs with their outcomes
//! ([`run`]), and the outputs — CSV series, `summary.json`,
//! `tables.md`, plots and `report.md` ([`output`], [`plots`]), and the 3D replay
//! `replay.html` ([`replay`]); the robot model's answers as data, shared by `pkm model` and the
//! Python package ([`model_report`]).
//!
//! ```no_run
//! let (scenario, base) = pkm_sim::scenario::load("paper-s1").unwrap();
//! let report = pkm_sim::experiment::run_scenario(&scenario, base.as_deref(), None, std::path::Path::new("runs/demo"), false).unwrap();
//! println!("{}", report.tables_markdown());
//! ```
#![deny(missing_docs)]

mod cadence;
pub mod envelope;
pub mod error;
pub mod experiment;
pub mod files;
pub mod invalid;
mod kept;
pub mod live_page;
pub mod model_report;
pub mod motion;
pub mod naming;
pub mod output;
pub mod palette;
pub mod plots;
pub mod prepare;
pub mod replay;
pub mod report;
mod report_paper;
mod report_tables;
pub mod robot;
pub mod robot_file;
pub mod run;
pub mod scenario;
pub mod scene;
pub mod series;
pub mod status;
pub mod telemetry;

// Shared with the real-time runner; re-exported at their historical paths.
pub use pkm_traj::{metrics, reference, trajectory};
