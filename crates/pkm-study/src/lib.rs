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
//! * [`exec`]: running a study (shards, resume, the progress bar); [`merge`]: merging shard
//!   directories; [`studydir`]: what a study directory holds;
//! * [`columns`], [`results`]: the `results.csv` columns and rows; [`report`], [`charts`]:
//!   `report.md` and its figures;
//! * [`tune`]: `pkm tune`;
//! * [`error`]: the errors; [`fmt`]: how numbers are written; [`files`]: file names, the
//!   directory lock and atomic writes.
//!
//! Data flows one way: a specification ([`spec`]) and dotted-key edits ([`edit`]) make a
//! [`study`]; [`exec`] runs it into records ([`results`]), from which [`studydir`] writes
//! `results.csv` and the [`report`]; [`merge`] and [`tune`] sit on top of them. No module
//! imports one that imports it back.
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
pub mod columns;
pub mod edit;
pub mod error;
pub mod exec;
pub mod files;
pub mod fmt;
pub mod merge;
pub mod report;
pub mod results;
pub mod spec;
pub mod study;
pub mod studydir;
pub mod tune;

pub use error::StudyError;
