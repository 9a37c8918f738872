//! A study directory: the files that describe its study (`study.toml`, `base.toml`,
//! `study.json`), the check that a directory is fresh or holds this very study, the per-run
//! files, and the final `results.csv` and report.

use std::collections::HashMap;
use std::path::Path;

use crate::error::StudyError;
use crate::files::{write, BASE_FILE, LOCK_FILE, MANIFEST_FILE, RESULTS_FILE, SPEC_FILE};
use crate::results::{self, Record};
use crate::study::{Study, StudyManifest};

/// Reads a directory's manifest, if it has one.
pub fn read_manifest(dir: &Path) -> Result<Option<StudyManifest>, StudyError> {
    let p = dir.join(MANIFEST_FILE);
    match std::fs::read_to_string(&p) {
        Ok(t) => serde_json::from_str(&t).map(Some).map_err(|e| StudyError::Read {
            path: p.display().to_string(),
            message: format!("not a study manifest: {e}"),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(StudyError::Read {
            path: p.display().to_string(),
            message: pkm_sim::scenario::io_words(&e),
        }),
    }
}

/// Checks that `dir` is fresh or holds this very study (and shard), so that it can be resumed.
pub(crate) fn check_dir(study: &Study, dir: &Path, shard: Option<(usize, usize)>) -> Result<(), StudyError> {
    if let Some(m) = read_manifest(dir)? {
        if m.hash != study.hash {
            return Err(StudyError::Options(format!(
                "{}: holds another study (`{}`, hash {}); a study is resumed only into its own directory: choose another --out",
                dir.display(),
                m.name,
                &m.hash[..12.min(m.hash.len())]
            )));
        }
        let want = shard.map(|(i, n)| [i, n]);
        if m.shard != want {
            let say = |s: Option<[usize; 2]>| match s {
                Some([i, n]) => format!("shard {i}/{n}"),
                None => "the whole study".to_string(),
            };
            return Err(StudyError::Options(format!(
                "{}: holds {} of this study, not {}: choose another --out",
                dir.display(),
                say(m.shard),
                say(want)
            )));
        }
        return Ok(());
    }
    let entries: Vec<_> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.file_name() != LOCK_FILE)
                .collect()
        })
        .unwrap_or_default();
    if !entries.is_empty() {
        return Err(StudyError::Options(format!(
            "{}: exists, is not empty and holds no study; choose another --out",
            dir.display()
        )));
    }
    Ok(())
}

/// Writes the files that describe the study into its directory.
pub(crate) fn write_description(study: &Study, dir: &Path, shard: Option<(usize, usize)>) -> Vec<(String, String)> {
    let mut failures = Vec::new();
    write(&dir.join(SPEC_FILE), study.spec_text.as_bytes(), &mut failures);
    write(&dir.join(BASE_FILE), study.base_text.as_bytes(), &mut failures);
    let m = serde_json::to_string_pretty(&study.manifest(shard)).expect("a manifest serializes") + "\n";
    write(&dir.join(MANIFEST_FILE), m.as_bytes(), &mut failures);
    failures
}

/// Rebuilds the study a directory holds (from `study.toml` and `base.toml`).
pub fn study_of_dir(dir: &Path) -> Result<(Study, StudyManifest), StudyError> {
    let m = read_manifest(dir)?.ok_or_else(|| StudyError::Read {
        path: dir.display().to_string(),
        message: format!("no {MANIFEST_FILE}: not a study directory"),
    })?;
    let read = |f: &str| {
        std::fs::read_to_string(dir.join(f)).map_err(|e| StudyError::Read {
            path: dir.join(f).display().to_string(),
            message: pkm_sim::scenario::io_words(&e),
        })
    };
    let study = Study::from_texts(&read(SPEC_FILE)?, &m.origin, &read(BASE_FILE)?)?;
    if study.hash != m.hash {
        return Err(StudyError::Read {
            path: dir.display().to_string(),
            message: "its study.toml and base.toml do not give the study its manifest names (edited by hand?)".into(),
        });
    }
    Ok((study, m))
}

/// The files of a finished run in the study directory's `runs/` (by its record's status):
/// `ID.json` with `outputs.summary`; with `outputs.series`, `ID-series.csv` for a completed run
/// and `ID-series.partial.csv` for one that stopped early (diverged, failed).
pub fn run_files(study: &Study, id: &str, rec: &Record) -> Vec<String> {
    let mut f = Vec::new();
    if study.spec.outputs.summary {
        f.push(format!("{id}.json"));
    }
    if study.spec.outputs.series {
        f.push(if rec.get(2).is_some_and(|s| s == "completed") {
            format!("{id}-series.csv")
        } else {
            format!("{id}-series.partial.csv")
        });
    }
    f
}

pub(crate) fn has_run_files(study: &Study, dir: &Path, id: &str, rec: &Record) -> bool {
    run_files(study, id, rec)
        .iter()
        .all(|f| dir.join("runs").join(f).is_file())
}

/// Writes `results.csv` (the study's order, atomically) and the report of the records known.
pub fn finalize(study: &Study, store: &HashMap<String, Record>, dir: &Path) -> Vec<(String, String)> {
    let mut failures = Vec::new();
    let rows = results::rows(study, store);
    write(
        &dir.join(RESULTS_FILE),
        &results::csv_bytes(study, &rows),
        &mut failures,
    );
    failures.extend(crate::report::write_report(study, &rows, dir));
    failures
}
