//! # pkm-study
//!
//! Studies over pkm scenarios: parameter sweeps, Monte Carlo draws and replications over any
//! scenario key, run in parallel, streamed into a `results.csv`, resumable, split into shards
//! for several machines and merged back, with a report; and gain tuning with a Nelder-Mead
//! optimiser over the same machinery.
//!
//! * [`spec`]: the specification file (TOML) — base scenario, axes, sweeps, Monte Carlo keys;
//! * [`edit`]: dotted-path edits of a scenario (`controllers."Adaptive TSM".xi.m_p`);
//! * [`study`]: a study expanded into points and runs, every one checked before any runs;
//! * [`exec`]: running (shards, resume, the progress bar) and merging shard directories;
//! * [`results`]: the `results.csv` format; [`report`], [`charts`]: `report.md` and its figures;
//! * [`tune`]: `pkm tune`.
//!
//! ```no_run
//! use pkm_study::{exec, study::Study};
//! let study = Study::load(std::path::Path::new("studies/payload.toml")).unwrap();
//! let opts = exec::SweepOptions { out: "runs/payload".into(), ..Default::default() };
//! let outcome = exec::run_study(&study, &opts).unwrap();
//! println!("{} runs, {} resumed", outcome.runs, outcome.resumed);
//! ```
#![deny(missing_docs)]

pub mod charts;
pub mod edit;
pub mod error;
pub mod exec;
pub mod report;
pub mod results;
pub mod spec;
pub mod study;
pub mod tune;

pub use error::StudyError;
