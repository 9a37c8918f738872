//! # pkm-sim
//!
//! The simulated robot and the experiments: trajectories ([`trajectory`]), the checked joint
//! reference table ([`reference`](mod@reference)), the high-fidelity plant behind sensors and actuators
//! ([`robot`]), scenarios as TOML ([`scenario`]), closed-loop runs with their outcomes
//! ([`run`]), the paper's metrics ([`metrics`]), and the outputs — CSV series, `summary.json`,
//! `tables.md`, plots and `report.md` ([`output`], [`plots`]).
//!
//! ```no_run
//! let (scenario, base) = pkm_sim::scenario::load("paper-s1").unwrap();
//! let report = pkm_sim::experiment::run_scenario(&scenario, base.as_deref(), None, std::path::Path::new("runs/demo"), false).unwrap();
//! println!("{}", report.tables_markdown());
//! ```
#![deny(missing_docs)]

pub mod experiment;
pub mod metrics;
pub mod output;
pub mod plots;
pub mod reference;
pub mod robot;
pub mod run;
pub mod scenario;
pub mod trajectory;
