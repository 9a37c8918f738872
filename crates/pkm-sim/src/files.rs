//! The files of a run: claiming a run directory, naming a new one, atomic writes (a temporary
//! file renamed into place, so that nothing is ever half-written) and what a failed write kept.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::SimError;
use crate::invalid::io_words;

/// The name of the claim file inside a run directory being written.
pub const CLAIM_FILE: &str = ".pkm-run-in-progress";

/// A claimed run directory; the claim file is removed when this is dropped (the directory
/// then holds the finished run and is refused by later claims, being non-empty).
#[derive(Debug)]
pub struct RunDirClaim {
    file: PathBuf,
}

impl Drop for RunDirClaim {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.file);
    }
}

fn options_err(dir: &Path, what: &str) -> SimError {
    SimError::RunDir {
        dir: dir.to_path_buf(),
        reason: what.to_string(),
    }
}

/// Claims `dir` for a run: creates it (and its parents) if needed, refuses it if it holds
/// anything, and creates the claim file exclusively, so that of two runs given the same
/// directory only one proceeds.
pub fn claim_run_dir(dir: &Path) -> Result<RunDirClaim, SimError> {
    if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .map_err(|e| options_err(parent, &format!("cannot create: {}", io_words(&e))))?;
    }
    match std::fs::create_dir(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            if !dir.is_dir() {
                return Err(options_err(dir, "exists and is not a directory"));
            }
            let entries: Vec<_> = std::fs::read_dir(dir)
                .map_err(|e| options_err(dir, &io_words(&e)))?
                .filter_map(|e| e.ok())
                .collect();
            if entries.iter().any(|e| e.file_name() == CLAIM_FILE) {
                return Err(options_err(
                    dir,
                    "another run is writing into this directory; choose another --out",
                ));
            }
            if !entries.is_empty() {
                return Err(options_err(
                    dir,
                    "the run directory exists and is not empty; choose another --out (runs are never overwritten)",
                ));
            }
        }
        Err(e) => return Err(options_err(dir, &format!("cannot create: {}", io_words(&e)))),
    }
    let file = dir.join(CLAIM_FILE);
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&file) {
        Ok(mut f) => {
            let _ = writeln!(f, "pid {}", std::process::id());
            Ok(RunDirClaim { file })
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(options_err(
            dir,
            "another run is writing into this directory; choose another --out",
        )),
        Err(e) => Err(options_err(dir, &format!("cannot write into it: {}", io_words(&e)))),
    }
}

/// `YYYYMMDD-HHMMSS` (UTC) of a Unix time.
pub fn utc_stamp(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let rem = unix_s % 86_400;
    // civil date from days since 1970-01-01 (proleptic Gregorian calendar)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

/// A run directory under `parent` named `STEM-YYYYMMDD-HHMMSS` (UTC), with `-2`, `-3`, …
/// appended when that name is taken, so that a default output directory never collides.
/// The directory is created empty (a claim with [`claim_run_dir`] follows).
pub fn new_run_dir(parent: &Path, stem: &str) -> Result<PathBuf, SimError> {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let base = format!("{stem}-{}", utc_stamp(now));
    std::fs::create_dir_all(parent).map_err(|e| options_err(parent, &format!("cannot create: {}", io_words(&e))))?;
    for n in 1..10_000 {
        let name = if n == 1 { base.clone() } else { format!("{base}-{n}") };
        let dir = parent.join(name);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(options_err(&dir, &format!("cannot create: {}", io_words(&e)))),
        }
    }
    Err(options_err(parent, "no free run directory name"))
}

/// Writes `bytes` to `path` atomically (temporary file in the same directory, then rename).
/// On failure the temporary file is removed and the error is the OS error in words.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SimError> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("out")
    ));
    let r = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    r.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        SimError::Write {
            failures: vec![(path.display().to_string(), io_words(&e))],
            kept: Vec::new(),
        }
    })
}

/// The files in `dir` (names, sorted): what a failed write kept.
pub fn kept_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n != CLAIM_FILE && !n.ends_with(".tmp"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}
