//! The native half of `pkm.sweep`: load a study specification, run it (or one shard of it)
//! into a directory, merge shard directories. The Python half (`python/pkm/_sweep.py`) spreads
//! the shards over Dask workers.
//!
//! A study travels as three texts (`spec_text`, `origin`, `base_text`: the specification, its
//! name for error messages, the resolved self-contained base scenario), from which
//! `pkm_study::study::Study::from_texts` rebuilds exactly the same study on any machine — no
//! file of the client's is needed on a worker.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use pkm_study::exec::{self, SweepOptions};
use pkm_study::study::Study;
use pkm_study::StudyError;
use pyo3::prelude::*;
use serde_json::json;

use crate::convert::{guarded, input_err, json_to_py, run_err};
use crate::robot::looks_like_toml;
use crate::sim::run_detached;

fn study_err(e: StudyError) -> PyErr {
    if e.is_input() {
        input_err(e)
    } else {
        run_err(e)
    }
}

/// A study from a file path or TOML text (a text's relative `base` is resolved from the
/// working directory). A study with a `[tune]` table is refused, as `pkm sweep` refuses it.
fn load(spec: &str) -> Result<Study, PyErr> {
    let path = std::path::Path::new(spec);
    let study = if !looks_like_toml(spec) || path.is_file() {
        if !path.is_file() {
            return Err(input_err(format!(
                "{spec}: not a readable file (give a study file's path or its TOML text)"
            )));
        }
        Study::load(path)
    } else {
        Study::load_str(spec, "<study text>", None)
    }
    .map_err(study_err)?;
    if study.spec.tune.is_some() {
        return Err(input_err(format!(
            "{}: has a [tune] table: run it with `pkm tune`",
            study.origin
        )));
    }
    Ok(study)
}

/// Loads and checks a study specification (a file path or TOML text); returns what a worker
/// needs to rebuild it (``spec_text``, ``origin``, ``base_text``) and its size: ``name``,
/// ``hash``, ``points``, ``runs`` (distinct runs), ``controllers``, ``default_dir``.
#[pyfunction]
pub fn _study_load<'py>(py: Python<'py>, spec: &str) -> PyResult<Bound<'py, PyAny>> {
    guarded(|| {
        let study = load(spec)?;
        let j = json!({
            "spec_text": study.spec_text,
            "origin": study.origin,
            "base_text": study.base_text,
            "name": study.spec.name,
            "hash": study.hash,
            "points": study.points.len(),
            "runs": study.runs.len(),
            "controllers": study.labels,
            "default_dir": exec::default_dir(&study, None).display().to_string(),
        });
        json_to_py(py, &j)
    })
}

/// Runs a study (or shard ``(i, n)`` of it, 1-based) into ``out`` with ``jobs`` parallel runs
/// (default: the cores), resuming what ``out`` already holds, exactly as ``pkm sweep``: the
/// GIL is released; Ctrl-C stops the runs in flight and keeps what finished (then raises
/// ``KeyboardInterrupt``). Returns the outcome: ``dir``, ``runs``, ``resumed``, ``ran``,
/// ``statuses`` (runs per final status), ``run_seconds``. A file that could not be written
/// raises :class:`pkm.RunError` (what was written stays).
#[pyfunction]
#[pyo3(signature = (spec_text, origin, base_text, out, jobs=None, shard=None, quiet=true))]
#[allow(clippy::too_many_arguments)]
pub fn _sweep_run<'py>(
    py: Python<'py>,
    spec_text: &str,
    origin: &str,
    base_text: &str,
    out: PathBuf,
    jobs: Option<usize>,
    shard: Option<(usize, usize)>,
    quiet: bool,
) -> PyResult<Bound<'py, PyAny>> {
    guarded(|| {
        let study = Study::from_texts(spec_text, origin, base_text).map_err(study_err)?;
        let stop = Arc::new(AtomicBool::new(false));
        let opts = SweepOptions {
            out,
            jobs,
            shard,
            quiet,
            stop: Some(stop.clone()),
        };
        let o = run_detached(py, &stop, move || exec::run_study(&study, &opts))?.map_err(study_err)?;
        if !o.write_failures.is_empty() {
            return Err(run_err(StudyError::Write {
                failures: o.write_failures,
            }));
        }
        let statuses: serde_json::Map<String, serde_json::Value> =
            o.statuses.iter().map(|(s, n)| (s.clone(), json!(n))).collect();
        json_to_py(
            py,
            &json!({
                "dir": o.dir.display().to_string(),
                "runs": o.runs,
                "resumed": o.resumed,
                "ran": o.ran,
                "statuses": statuses,
                "interrupted": o.interrupted,
                "run_seconds": o.run_seconds,
            }),
        )
    })
}

/// Merges shard directories of one study into ``out`` (``pkm sweep merge``): the
/// ``results.csv`` and report one machine would have written. Returns ``runs`` (in the study),
/// ``found`` (in the shards) and ``shards``.
#[pyfunction]
pub fn _sweep_merge<'py>(py: Python<'py>, dirs: Vec<PathBuf>, out: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    guarded(|| {
        let m = py.detach(|| pkm_study::merge::merge(&dirs, &out)).map_err(study_err)?;
        if !m.write_failures.is_empty() {
            return Err(run_err(StudyError::Write {
                failures: m.write_failures,
            }));
        }
        json_to_py(py, &json!({ "runs": m.runs, "found": m.found, "shards": m.shards }))
    })
}

/// The names of the files a shard directory holds that a merge reads: the manifest, the
/// specification, the base scenario, the results and the stream of a shard in progress.
#[pyfunction]
pub fn _shard_files() -> Vec<&'static str> {
    vec![
        exec::MANIFEST_FILE,
        exec::SPEC_FILE,
        exec::BASE_FILE,
        exec::RESULTS_FILE,
        exec::STREAM_FILE,
    ]
}
