//! A run's series file: its CSV header and the writer thread that streams the rows.

use std::io::Write;
use std::path::{Path, PathBuf};

use pkm_model::PARAM_NAMES;

use crate::invalid::io_words;

/// Why a run's series file was not written, or not completely (the run's result stands; the
/// report says what was kept). The OS reasons are in words (`io_words`).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SeriesError {
    /// The file could not be created: nothing was written.
    #[error("{tmp}: {reason} (no series written)")]
    Create {
        /// The temporary file.
        tmp: String,
        /// The OS error in words.
        reason: String,
    },
    /// Writing failed part way: the rows before the failure are kept under `kept`.
    #[error("{file}: {reason} (kept the rows written before the failure in {kept})")]
    Write {
        /// The series file.
        file: String,
        /// The OS error in words.
        reason: String,
        /// Where the rows written are.
        kept: String,
    },
    /// The file could not be renamed to its name: nothing is kept.
    #[error("{dest}: {}{reason} (no series kept)", write.as_ref().map(|w| format!("{w}; then ")).unwrap_or_default())]
    Rename {
        /// The name it was to have.
        dest: String,
        /// The write error before it, if any.
        write: Option<String>,
        /// The OS error of the rename, in words.
        reason: String,
    },
}

pub(crate) fn csv_header<const N: usize>(adaptive: bool) -> String {
    let mut cols = vec!["t".to_string()];
    let pose = ["x", "y", "z", "alpha"];
    for p in ["qd", "q", "eq"] {
        for i in 1..=N {
            cols.push(format!("{p}{i}"));
        }
    }
    for p in ["Xd_", "X_", "eX_"] {
        for c in pose.iter().take(N) {
            cols.push(format!("{p}{c}"));
        }
    }
    for i in 1..=N {
        cols.push(format!("tau{i}"));
    }
    if adaptive {
        for n in PARAM_NAMES {
            cols.push(format!("theta_{n}"));
        }
    }
    for i in 1..=N {
        cols.push(format!("s{i}"));
    }
    cols.join(",")
}

/// Streams a run's series to its CSV file from a second thread: the run loop only copies
/// numbers into a batch; formatting (ryu, shortest round-trip decimals) and writing happen on
/// the writer thread. The file is written under a `.tmp` name and renamed at the end (to
/// `*.partial.csv` for a run that did not complete, or whose file could not be written
/// completely); no `.tmp` file is left behind.
pub(crate) struct SeriesWriter {
    tx: Option<std::sync::mpsc::SyncSender<Vec<f64>>>,
    handle: Option<std::thread::JoinHandle<std::io::Result<()>>>,
    batch: Vec<f64>,
    cols: usize,
    tmp: PathBuf,
    fin: PathBuf,
}

const BATCH_ROWS: usize = 2048;

impl SeriesWriter {
    pub(crate) fn create(path: &Path, header: String) -> Result<Self, SeriesError> {
        let tmp = path.with_extension("csv.tmp");
        let f = std::fs::File::create(&tmp).map_err(|e| SeriesError::Create {
            tmp: tmp.display().to_string(),
            reason: io_words(&e),
        })?;
        let cols = header.split(',').count();
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<f64>>(4);
        let handle = std::thread::spawn(move || -> std::io::Result<()> {
            let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
            w.write_all(header.as_bytes())?;
            w.write_all(b"\n")?;
            let mut buf = ryu::Buffer::new();
            for batch in rx {
                for row in batch.chunks(cols) {
                    for (i, v) in row.iter().enumerate() {
                        if i > 0 {
                            w.write_all(b",")?;
                        }
                        if v.is_finite() {
                            w.write_all(buf.format_finite(*v).as_bytes())?;
                        } else if !v.is_nan() {
                            w.write_all(if *v > 0.0 { b"inf" } else { b"-inf" })?;
                        }
                    }
                    w.write_all(b"\n")?;
                }
            }
            w.flush()
        });
        Ok(Self {
            tx: Some(tx),
            handle: Some(handle),
            batch: Vec::with_capacity(cols * BATCH_ROWS),
            cols,
            tmp,
            fin: path.to_path_buf(),
        })
    }

    /// Appends one row (`fill` pushes exactly one value per column; NaN = empty cell).
    #[inline]
    pub(crate) fn row(&mut self, fill: impl FnOnce(&mut Vec<f64>)) {
        let before = self.batch.len();
        fill(&mut self.batch);
        debug_assert_eq!(self.batch.len() - before, self.cols);
        if self.batch.len() >= self.cols * BATCH_ROWS {
            let full = std::mem::replace(&mut self.batch, Vec::with_capacity(self.cols * BATCH_ROWS));
            if let Some(tx) = &self.tx {
                // a send error means the writer thread stopped; `finish` reports its error
                let _ = tx.send(full);
            }
        }
    }

    /// Flushes, joins the writer and renames the file (`*.partial.csv` for an unfinished run
    /// or a failed write). The error says what failed, in words, and what was kept.
    pub(crate) fn finish(mut self, completed: bool) -> Result<PathBuf, SeriesError> {
        if let Some(tx) = self.tx.take() {
            let rest = std::mem::take(&mut self.batch);
            if !rest.is_empty() {
                let _ = tx.send(rest);
            }
        }
        let written = match self.handle.take().map(|h| h.join()) {
            Some(Ok(Ok(()))) | None => Ok(()),
            Some(Ok(Err(e))) => Err(io_words(&e)),
            Some(Err(_)) => Err("the series writer thread stopped unexpectedly".to_string()),
        };
        let dest = if completed && written.is_ok() {
            self.fin.clone()
        } else {
            self.fin.with_extension("partial.csv")
        };
        let renamed = std::fs::rename(&self.tmp, &dest).map_err(|e| io_words(&e));
        match (written, renamed) {
            (Ok(()), Ok(())) => Ok(dest),
            (Err(w), Ok(())) => Err(SeriesError::Write {
                file: self.fin.display().to_string(),
                reason: w,
                kept: dest.display().to_string(),
            }),
            (w, Err(r)) => {
                let _ = std::fs::remove_file(&self.tmp);
                Err(SeriesError::Rename {
                    dest: dest.display().to_string(),
                    write: w.err(),
                    reason: r,
                })
            }
        }
    }
}
