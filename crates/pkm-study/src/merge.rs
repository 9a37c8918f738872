//! Merging shard directories of one study into the directory a single machine would have
//! written.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::StudyError;
use crate::files::{copy_atomic, lock_dir, MANIFEST_FILE, RESULTS_FILE, STREAM_FILE};
use crate::results::{self, Record};
use crate::studydir::{check_dir, finalize, has_run_files, read_manifest, run_files, study_of_dir, write_description};

/// What a merge did.
#[derive(Clone, Debug, Default)]
pub struct MergeOutcome {
    /// Runs in the study.
    pub runs: usize,
    /// Runs found (in the directories merged, and in `out` when it is an earlier merge).
    pub found: usize,
    /// Of those, runs whose per-run files (`runs/ID.json`, `runs/ID-series.csv`, when the
    /// study writes them) are in none of the directories: a resume of `out` runs them again.
    pub without_files: usize,
    /// Shards seen (`[i, n]`), in order.
    pub shards: Vec<[usize; 2]>,
    /// Files that could not be written.
    pub write_failures: Vec<(String, String)>,
}

/// Merges shard directories of one study into `out`: the `results.csv` and report a single
/// machine would have written (a directory that can itself be resumed to run what is missing).
///
/// `out` may be new, empty, or an earlier merge (or a whole-study directory) of the same
/// study: the runs it holds are kept, so that merging shards one at a time, or again after a
/// resume of `out`, never loses a run. The per-run files (`runs/ID.json`,
/// `runs/ID-series.csv`) of the merged runs are copied into `out/runs/`.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<MergeOutcome, StudyError> {
    if dirs.is_empty() {
        return Err(StudyError::Options("merge: no shard directory given".into()));
    }
    let (study, first) = study_of_dir(&dirs[0])?;
    let mut shards = Vec::new();
    let mut sources: Vec<PathBuf> = Vec::new();
    for d in dirs {
        let m = read_manifest(d)?.ok_or_else(|| StudyError::Read {
            path: d.display().to_string(),
            message: format!("no {MANIFEST_FILE}: not a study directory"),
        })?;
        if m.hash != first.hash {
            return Err(StudyError::Options(format!(
                "{}: holds another study (`{}`) than {} (`{}`): shards of one study only",
                d.display(),
                m.name,
                dirs[0].display(),
                first.name
            )));
        }
        if let Some(s) = m.shard {
            if shards.contains(&s) {
                return Err(StudyError::Options(format!(
                    "{}: shard {}/{} is given twice",
                    d.display(),
                    s[0],
                    s[1]
                )));
            }
            shards.push(s);
        }
        sources.push(d.clone());
    }
    shards.sort();
    let _lock = lock_dir(out)?;
    check_dir(&study, out, None)?;
    // `out` first: an earlier merge keeps what it holds (it passed check_dir: this study)
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    };
    let mut all_sources = vec![out.to_path_buf()];
    all_sources.extend(sources.into_iter().filter(|d| !same(d, out)));
    // each run from the first source that has its row and its files (else the first row)
    let mut store: HashMap<String, (Record, usize, bool)> = HashMap::new();
    for (si, d) in all_sources.iter().enumerate() {
        let mut recs = results::read_records(&d.join(RESULTS_FILE), study.dof)?;
        for (k, v) in results::read_records(&d.join(STREAM_FILE), study.dof)? {
            recs.insert(k, v);
        }
        for (k, v) in recs {
            if !study.runs.iter().any(|r| r.id == k) {
                continue;
            }
            let complete = has_run_files(&study, d, &k, &v);
            match store.get(&k) {
                Some((_, _, true)) => {}
                Some((_, _, false)) if !complete => {}
                _ => {
                    store.insert(k, (v, si, complete));
                }
            }
        }
    }
    let mut failures = write_description(&study, out, None);
    // the per-run files
    let mut ids: Vec<&String> = store.keys().collect();
    ids.sort();
    let mut made_runs_dir = false;
    for id in ids {
        let (rec, si, complete) = &store[id];
        if *si == 0 || !*complete {
            continue;
        }
        if !made_runs_dir {
            if let Err(e) = std::fs::create_dir_all(out.join("runs")) {
                failures.push((out.join("runs").display().to_string(), pkm_sim::scenario::io_words(&e)));
                break;
            }
            made_runs_dir = true;
        }
        for f in run_files(&study, id, rec) {
            let to = out.join("runs").join(&f);
            if let Err(e) = copy_atomic(&all_sources[*si].join("runs").join(&f), &to) {
                failures.push((to.display().to_string(), pkm_sim::scenario::io_words(&e)));
            }
        }
    }
    let without_files = store
        .iter()
        .filter(|(id, (rec, _, _))| !has_run_files(&study, out, id, rec))
        .count();
    let records: HashMap<String, Record> = store.into_iter().map(|(k, (v, _, _))| (k, v)).collect();
    failures.extend(finalize(&study, &records, out));
    if failures.is_empty() {
        // the stream of an earlier merge that was resumed and killed is in results.csv now
        let _ = std::fs::remove_file(out.join(STREAM_FILE));
    }
    Ok(MergeOutcome {
        runs: study.runs.len(),
        found: records.len(),
        without_files,
        shards,
        write_failures: failures,
    })
}
