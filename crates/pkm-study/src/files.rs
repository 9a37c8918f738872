//! The files of a study or tuning directory: their names, the directory lock, atomic writes
//! and copies, and the file-name-safe form of a name.

use std::path::Path;

use crate::error::StudyError;

/// A file-name-safe version of a name (as the simulator names run files).
pub fn slug(s: &str) -> String {
    pkm_sim::output::slug(s)
}

/// The files that describe a study in its directory.
pub const SPEC_FILE: &str = "study.toml";
/// The resolved base scenario.
pub const BASE_FILE: &str = "base.toml";
/// The manifest.
pub const MANIFEST_FILE: &str = "study.json";
/// The stream of finished runs while a study runs.
pub const STREAM_FILE: &str = "runs.partial.csv";
/// The results.
pub const RESULTS_FILE: &str = "results.csv";
/// The lock file.
pub const LOCK_FILE: &str = ".pkm-study.lock";

/// Holds the directory's lock while a study writes into it.
pub struct DirLock {
    _file: std::fs::File,
}

/// Creates `dir` if needed and locks it (an advisory lock, released when the process ends,
/// even if it is killed): two studies never write into one directory at once.
pub fn lock_dir(dir: &Path) -> Result<DirLock, StudyError> {
    std::fs::create_dir_all(dir).map_err(|e| {
        StudyError::Options(format!(
            "{}: cannot create: {}",
            dir.display(),
            pkm_sim::scenario::io_words(&e)
        ))
    })?;
    let path = dir.join(LOCK_FILE);
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| {
            StudyError::Options(format!(
                "{}: cannot write into it: {}",
                dir.display(),
                pkm_sim::scenario::io_words(&e)
            ))
        })?;
    match f.try_lock() {
        Ok(()) => Ok(DirLock { _file: f }),
        Err(std::fs::TryLockError::WouldBlock) => Err(StudyError::Options(format!(
            "{}: another study is writing into this directory; wait for it or choose another --out",
            dir.display()
        ))),
        Err(std::fs::TryLockError::Error(e)) => Err(StudyError::Options(format!(
            "{}: cannot lock: {}",
            dir.display(),
            pkm_sim::scenario::io_words(&e)
        ))),
    }
}

/// Writes `bytes` to `path` atomically (a temporary file, then a rename); a failure is
/// added to `failures`.
pub(crate) fn write(path: &Path, bytes: &[u8], failures: &mut Vec<(String, String)>) {
    if let Err(e) = pkm_sim::output::write_atomic(path, bytes) {
        failures.extend(crate::error::write_failures(e));
    }
}

/// Copies `from` to `to` through a temporary file and a rename (a copy cut short is never
/// taken for the file).
pub(crate) fn copy_atomic(from: &Path, to: &Path) -> std::io::Result<()> {
    let tmp = to.with_extension("merge.tmp");
    let r = std::fs::copy(from, &tmp).and_then(|_| std::fs::rename(&tmp, to));
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_is_locked_once_and_writes_are_whole() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("study");
        let lock = lock_dir(&d).unwrap();
        assert!(d.join(LOCK_FILE).is_file());
        let again = lock_dir(&d).err().expect("a second lock is refused");
        assert!(again.to_string().contains("another study is writing"), "{again}");
        drop(lock);
        assert!(lock_dir(&d).is_ok(), "released with its holder");
        let mut failures = Vec::new();
        write(&d.join("a.txt"), b"abc", &mut failures);
        assert!(failures.is_empty());
        copy_atomic(&d.join("a.txt"), &d.join("b.txt")).unwrap();
        assert_eq!(std::fs::read(d.join("b.txt")).unwrap(), b"abc");
        assert!(!d.join("b.merge.tmp").exists());
        write(&d.join("no-such-dir").join("c.txt"), b"x", &mut failures);
        assert_eq!(failures.len(), 1, "{failures:?}");
        assert_eq!(slug("Adaptive TSM"), pkm_sim::output::slug("Adaptive TSM"));
    }
}
