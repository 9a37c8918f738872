//! `results.csv`: one row per point × controller, with the point's varied values and the run's
//! outcome. Units are in the column names (`_mm`, `_deg`, `_Nm`, `_s`, `_pct`; shares are
//! fractions of the control steps).
//!
//! A cell holds a number only when it is a result: a run that did not complete has its status
//! and empty metric, estimate and saturation cells; a window without samples is empty; the wall
//! time (`wall_s`, the last column) is the only cell that differs between two runs of the same
//! study. Numbers are written in their shortest round-trip form, so that a row read back and
//! written again is the same bytes.

use std::collections::HashMap;
use std::path::Path;

use pkm_sim::metrics::Metrics;
use pkm_sim::run::RunResult;

pub use crate::columns::Record;
use crate::columns::{metric_names, result_columns, FIXED_COLUMNS};
use crate::error::StudyError;
use crate::fmt::fmt_num;
use crate::study::Study;

fn metric_cells(m: &Option<Metrics>, dof: usize) -> Vec<String> {
    let n = metric_names(dof, "").len();
    let Some(m) = m else {
        return vec![String::new(); n];
    };
    let rot = |v: f64| if dof == 4 { fmt_num(v) } else { String::new() };
    let mut v = vec![
        fmt_num(m.span[0]),
        fmt_num(m.span[1]),
        m.samples.to_string(),
        fmt_num(m.rmse_c_mm),
        rot(m.rmse_r_deg),
        fmt_num(m.rmse_q_deg),
        fmt_num(m.rmse_q_per_joint_deg),
    ];
    for j in 0..dof {
        v.push(m.rmse_q_joint_deg.get(j).map(|x| fmt_num(*x)).unwrap_or_default());
    }
    v.extend([
        fmt_num(m.e_tau),
        fmt_num(m.rmse_c_true_mm),
        rot(m.rmse_r_true_deg),
        fmt_num(m.max_c_mm),
        rot(m.max_r_deg),
        fmt_num(m.max_q_deg),
        fmt_num(m.max_tau),
        fmt_num(m.torque_tv),
    ]);
    v
}

/// The status name of a run (`completed`, `diverged`, …).
pub fn status_name(r: &RunResult) -> &'static str {
    use pkm_sim::run::RunStatus::*;
    match r.status {
        Completed => "completed",
        Diverged { .. } => "diverged",
        PlantFailure { .. } => "plant-failure",
        ControllerError { .. } => "controller-error",
        Interrupted { .. } => "interrupted",
        NotStarted => "not-started",
    }
}

/// The outcome of a run as a record.
pub fn record(r: &RunResult, dof: usize) -> Record {
    let done = r.status.is_completed();
    let mut v = vec![
        r.label.clone(),
        r.law.clone(),
        status_name(r).to_string(),
        r.status.describe(),
        fmt_num(r.t_end),
    ];
    let none: Option<Metrics> = None;
    v.extend(metric_cells(if done { &r.metrics } else { &none }, dof));
    v.extend(metric_cells(if done { &r.steady } else { &none }, dof));
    for j in 0..4 {
        let est = r
            .estimates
            .as_ref()
            .filter(|e| done && e.adapted.get(j).copied().unwrap_or(false));
        match est {
            Some(e) => {
                v.push(fmt_num(e.final_value[j]));
                v.push(e.settle_s[j].map(fmt_num).unwrap_or_default());
                v.push(e.ripple_pct[j].map(fmt_num).unwrap_or_default());
            }
            None => v.extend([String::new(), String::new(), String::new()]),
        }
    }
    let s = &r.saturation;
    if done {
        v.extend([
            fmt_num(s.torque_share),
            s.torque_first_s.map(fmt_num).unwrap_or_default(),
            fmt_num(s.speed_share),
            s.speed_first_s.map(fmt_num).unwrap_or_default(),
        ]);
    } else {
        v.extend([String::new(), String::new(), String::new(), String::new()]);
    }
    v.push(fmt_num(r.wall_s));
    v
}

/// True if a record is a finished result (not an interrupted or unstarted run, which a later
/// run of the study does again).
pub fn is_final(rec: &Record) -> bool {
    !matches!(
        rec.get(2).map(|s| s.as_str()),
        Some("interrupted") | Some("not-started") | None
    )
}

/// The header of `results.csv`.
pub fn header(study: &Study) -> Vec<String> {
    let mut h: Vec<String> = FIXED_COLUMNS.iter().map(|s| s.to_string()).collect();
    h.extend(study.columns.iter().map(|c| c.name.clone()));
    h.push("id".into());
    h.extend(result_columns(study.dof));
    h
}

/// One row of `results.csv`: a point, a controller, and the outcome of its run.
#[derive(Clone, Debug)]
pub struct Row<'a> {
    /// The point.
    pub point: &'a crate::study::Point,
    /// The controller's index in [`Study::labels`].
    pub controller: usize,
    /// The run.
    pub run: &'a crate::study::RunPlan,
    /// The outcome.
    pub record: &'a Record,
}

impl Row<'_> {
    /// The cells of the row, in [`header`] order.
    pub fn cells(&self) -> Vec<String> {
        let p = self.point;
        let mut v = vec![
            p.index.to_string(),
            p.sweep.clone().unwrap_or_default(),
            p.draw.map(|d| d.to_string()).unwrap_or_default(),
            p.replication.to_string(),
            p.seed.to_string(),
        ];
        v.extend(p.cells.iter().cloned());
        v.push(self.run.id.clone());
        v.extend(self.record.iter().cloned());
        v
    }
}

/// The rows of a study for which a record is known, in the study's order (point, then
/// controller).
pub fn rows<'a>(study: &'a Study, store: &'a HashMap<String, Record>) -> Vec<Row<'a>> {
    let mut out = Vec::new();
    for p in &study.points {
        for (ci, &ri) in p.runs.iter().enumerate() {
            let run = &study.runs[ri];
            if let Some(rec) = store.get(&run.id) {
                out.push(Row {
                    point: p,
                    controller: ci,
                    run,
                    record: rec,
                });
            }
        }
    }
    out
}

/// The bytes of `results.csv` for the given rows.
pub fn csv_bytes(study: &Study, rows: &[Row]) -> Vec<u8> {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    w.write_record(header(study)).expect("writing to memory");
    for r in rows {
        w.write_record(r.cells()).expect("writing to memory");
    }
    w.into_inner().expect("writing to memory")
}

/// The records of a CSV file with an `id` column and the result columns (`results.csv`, or the
/// stream file of a study in progress), by id. Columns are found by name; a record with the
/// wrong number of fields (a line cut short by a killed process) is skipped. A missing file is
/// an empty set.
pub fn read_records(path: &Path, dof: usize) -> Result<HashMap<String, Record>, StudyError> {
    let mut out = HashMap::new();
    let text = match std::fs::read(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => {
            return Err(StudyError::Read {
                path: path.display().to_string(),
                message: pkm_sim::scenario::io_words(&e),
            })
        }
    };
    let mut rd = csv::ReaderBuilder::new().flexible(true).from_reader(&text[..]);
    let head: Vec<String> = match rd.headers() {
        Ok(h) => h.iter().map(|s| s.to_string()).collect(),
        Err(_) => return Ok(out),
    };
    let Some(id_col) = head.iter().position(|h| h == "id") else {
        return Err(StudyError::Read {
            path: path.display().to_string(),
            message: "no `id` column: not a study's results".into(),
        });
    };
    let cols = result_columns(dof);
    let index: Vec<Option<usize>> = cols.iter().map(|c| head.iter().position(|h| h == c)).collect();
    for rec in rd.records() {
        let Ok(rec) = rec else { continue };
        if rec.len() != head.len() {
            continue;
        }
        let r: Record = index
            .iter()
            .map(|i| i.and_then(|i| rec.get(i)).unwrap_or("").to_string())
            .collect();
        if is_final(&r) {
            out.insert(rec[id_col].to_string(), r);
        }
    }
    Ok(out)
}

/// Appends records to the stream file (`runs.partial.csv`) as runs finish: one flushed line
/// per run, so that a killed study loses at most the runs in flight.
pub struct Stream {
    w: csv::Writer<std::fs::File>,
}

impl Stream {
    /// Opens (or creates, with its header) the stream file; a last line cut short by a killed
    /// process is cut off first.
    pub fn open(path: &Path, dof: usize) -> Result<Self, StudyError> {
        let werr = |e: std::io::Error| StudyError::Write {
            failures: vec![(path.display().to_string(), pkm_sim::scenario::io_words(&e))],
        };
        let existing = std::fs::read(path).ok();
        let fresh = existing.as_ref().is_none_or(|b| b.is_empty());
        if let Some(bytes) = &existing {
            if !bytes.is_empty() && !bytes.ends_with(b"\n") {
                let keep = bytes.iter().rposition(|&b| b == b'\n').map(|i| i + 1).unwrap_or(0);
                let f = std::fs::OpenOptions::new().write(true).open(path).map_err(werr)?;
                f.set_len(keep as u64).map_err(werr)?;
            }
        }
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(werr)?;
        let fresh = fresh || f.metadata().map(|m| m.len() == 0).unwrap_or(true);
        let mut w = csv::WriterBuilder::new()
            .terminator(csv::Terminator::Any(b'\n'))
            .from_writer(f);
        if fresh {
            let mut h = vec!["id".to_string()];
            h.extend(result_columns(dof));
            w.write_record(&h).map_err(|e| csv_err(path, e))?;
            w.flush().map_err(werr)?;
        }
        Ok(Self { w })
    }

    /// Appends one run's record and flushes it.
    pub fn push(&mut self, id: &str, rec: &Record) -> Result<(), std::io::Error> {
        let mut row = Vec::with_capacity(rec.len() + 1);
        row.push(id);
        row.extend(rec.iter().map(|s| s.as_str()));
        self.w.write_record(&row).map_err(std::io::Error::other)?;
        self.w.flush()
    }
}

fn csv_err(path: &Path, e: csv::Error) -> StudyError {
    StudyError::Write {
        failures: vec![(path.display().to_string(), e.to_string())],
    }
}

/// The number in a cell of a record, by column name.
pub fn value(rec: &Record, dof: usize, column: &str) -> Option<f64> {
    let i = result_columns(dof).iter().position(|c| c == column)?;
    rec.get(i).and_then(|s| s.parse::<f64>().ok())
}
