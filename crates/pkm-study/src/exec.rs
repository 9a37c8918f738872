//! Running a study: the runs of a shard on a thread pool, one progress bar, results streamed as
//! they finish, resume from what a directory already holds, and the final `results.csv` and
//! report; merging shard directories into the directory a single machine would have written.
//!
//! A study directory holds:
//!
//! * `study.toml` (the specification as given), `base.toml` (the resolved base scenario) and
//!   `study.json` (name, hash, shard): enough to rebuild the study, for a resume or a merge;
//! * `runs.partial.csv` while the study runs: one line per finished run, flushed at once (a
//!   killed study loses at most the runs in flight);
//! * `results.csv` (written at the end, atomically, in the study's order), `report.md` and its
//!   figures; `runs/ID.json` and `runs/ID-series.csv` when asked for;
//! * `.pkm-study.lock`, locked while a study writes into the directory.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use pkm_model::AnyRobot;
use pkm_sim::experiment::ScenarioReport;
use pkm_sim::reference::ReferenceTable;
use pkm_sim::run::{Prepared, RunResult, SimError};
use rayon::prelude::*;

use crate::error::StudyError;
use crate::files::{lock_dir, write};
pub use crate::files::{BASE_FILE, LOCK_FILE, MANIFEST_FILE, RESULTS_FILE, SPEC_FILE, STREAM_FILE};
use crate::results::{self, Record, Stream};
use crate::study::Study;
pub use crate::studydir::study_of_dir;
use crate::studydir::{check_dir, finalize, has_run_files, write_description};

/// The directory a study writes into when none is given: `runs/sweep-NAME`, and
/// `runs/sweep-NAME-shard-I-of-N` for a shard (relative to the working directory; `NAME` is
/// the study's name as a file name).
pub fn default_dir(study: &Study, shard: Option<(usize, usize)>) -> PathBuf {
    let name = crate::files::slug(&study.spec.name);
    PathBuf::from("runs").join(match shard {
        Some((i, n)) => format!("sweep-{name}-shard-{i}-of-{n}"),
        None => format!("sweep-{name}"),
    })
}

/// Options of [`run_study`].
#[derive(Clone, Debug, Default)]
pub struct SweepOptions {
    /// The study directory (created if needed; an earlier run of the same study is resumed).
    pub out: PathBuf,
    /// Parallel runs (default: the available cores).
    pub jobs: Option<usize>,
    /// `(i, n)`: run shard `i` of `n` (1-based).
    pub shard: Option<(usize, usize)>,
    /// No progress bar.
    pub quiet: bool,
    /// When set, the runs in flight stop within a fraction of a second and what finished is
    /// written.
    pub stop: Option<Arc<AtomicBool>>,
}

/// What a study run did.
#[derive(Clone, Debug, Default)]
pub struct SweepOutcome {
    /// The study directory.
    pub dir: PathBuf,
    /// Runs of this shard (all runs without `--shard`).
    pub runs: usize,
    /// Of those, already done by an earlier run of the study (resumed).
    pub resumed: usize,
    /// Of those, run now.
    pub ran: usize,
    /// Runs per final status.
    pub statuses: Vec<(String, usize)>,
    /// True if the study was interrupted before all its runs were done.
    pub interrupted: bool,
    /// Files that could not be written: `(path, OS error in words)`.
    pub write_failures: Vec<(String, String)>,
    /// CPU-seconds of the run loops done now (sum of their wall times).
    pub run_seconds: f64,
}

/// A reference table shared by the runs that need the same one.
#[derive(Clone)]
pub(crate) enum SharedTable {
    Three(Arc<ReferenceTable<3>>),
    Four(Arc<ReferenceTable<4>>),
}

/// A prepared run.
pub(crate) enum AnyPrep {
    Three(Box<Prepared<3>>),
    Four(Box<Prepared<4>>),
}

impl AnyPrep {
    pub(crate) fn prepare(sc: &pkm_sim::scenario::Scenario, table: Option<&SharedTable>) -> Result<Self, SimError> {
        Ok(match pkm_sim::run::load_robot(sc, None)? {
            AnyRobot::Three(r) => {
                let t = match table {
                    Some(SharedTable::Three(t)) => Some(t.clone()),
                    _ => None,
                };
                AnyPrep::Three(Box::new(Prepared::with_reference(*r, sc, None, t)?))
            }
            AnyRobot::Four(r) => {
                let t = match table {
                    Some(SharedTable::Four(t)) => Some(t.clone()),
                    _ => None,
                };
                AnyPrep::Four(Box::new(Prepared::with_reference(*r, sc, None, t)?))
            }
        })
    }

    pub(crate) fn table(&self) -> SharedTable {
        match self {
            AnyPrep::Three(p) => SharedTable::Three(p.table.clone()),
            AnyPrep::Four(p) => SharedTable::Four(p.table.clone()),
        }
    }

    pub(crate) fn run(
        &self,
        label: &str,
        series: Option<&Path>,
        progress: &(dyn Fn(u64) + Sync),
        stop: Option<&AtomicBool>,
    ) -> Result<RunResult, SimError> {
        match self {
            AnyPrep::Three(p) => {
                let c = &p.scenario.controllers[label];
                p.run_until(label, c, series, progress, stop)
            }
            AnyPrep::Four(p) => {
                let c = &p.scenario.controllers[label];
                p.run_until(label, c, series, progress, stop)
            }
        }
    }

    fn plant_theta(&self) -> [f64; 4] {
        let th = match self {
            AnyPrep::Three(p) => p.plant.equivalent_theta(),
            AnyPrep::Four(p) => p.plant.equivalent_theta(),
        };
        [th[0], th[1], th[2], th[3]]
    }

    fn nominal_theta(&self) -> [f64; 4] {
        let th = match self {
            AnyPrep::Three(p) => p.robot.theta_nominal,
            AnyPrep::Four(p) => p.robot.theta_nominal,
        };
        [th[0], th[1], th[2], th[3]]
    }

    fn dof(&self) -> usize {
        match self {
            AnyPrep::Three(_) => 3,
            AnyPrep::Four(_) => 4,
        }
    }
}

/// At most this many distinct reference tables are kept for the whole study (T2 at 10 kHz:
/// 7.7 MB each); a study with more distinct trajectories builds each run's table in the run.
const MAX_SHARED_TABLES: usize = 8;

/// Prepares every run of `selected` once (the checks that need the robot and the trajectory:
/// reachability, singularities, limits, every gain), in parallel, and keeps the reference
/// tables the runs can share. A failure is reported at the spec line of the point's entry.
pub(crate) fn check_runs(
    study: &Study,
    selected: &[usize],
    stop: Option<&AtomicBool>,
) -> Result<HashMap<String, SharedTable>, StudyError> {
    let stopped = || stop.is_some_and(|s| s.load(Ordering::Relaxed));
    let mut groups: HashMap<String, Vec<usize>> = HashMap::new();
    let mut order: Vec<String> = Vec::new();
    for &ri in selected {
        let key = pkm_sim::run::reference_key(&study.runs[ri].scenario);
        if !groups.contains_key(&key) {
            order.push(key.clone());
        }
        groups.entry(key).or_default().push(ri);
    }
    let keep = order.len() <= MAX_SHARED_TABLES;
    let checked: Vec<Result<(String, SharedTable), StudyError>> = order
        .par_iter()
        .map(|key| {
            let members = &groups[key];
            if stopped() {
                return Err(StudyError::Interrupted);
            }
            let first = AnyPrep::prepare(&study.runs[members[0]].scenario, None)
                .map_err(|e| locate_run_error(study, members[0], e))?;
            let table = first.table();
            drop(first);
            for &ri in &members[1..] {
                if stopped() {
                    return Err(StudyError::Interrupted);
                }
                AnyPrep::prepare(&study.runs[ri].scenario, Some(&table)).map_err(|e| locate_run_error(study, ri, e))?;
            }
            Ok((key.clone(), table))
        })
        .collect();
    if stopped() {
        return Err(StudyError::Interrupted);
    }
    let mut out = HashMap::new();
    for c in checked {
        let (k, t) = c?;
        if keep {
            out.insert(k, t);
        }
    }
    Ok(out)
}

/// A simulator error in words, without the file and line of the generated scenario it came
/// from (the specification's line is given by the caller).
pub(crate) fn unlocated(e: &SimError) -> String {
    match e {
        SimError::Scenario(se) => crate::error::scenario_message(se).1,
        other => other.to_string(),
    }
}

/// A preparation error of a run, located at the spec entry that varies its point.
fn locate_run_error(study: &Study, ri: usize, e: SimError) -> StudyError {
    let run = &study.runs[ri];
    let p = &study.points[run.points[0]];
    let varied: Vec<String> = study
        .columns
        .iter()
        .zip(&p.cells)
        .filter(|(_, c)| !c.is_empty())
        .map(|(col, c)| format!("{} = {c}", col.name))
        .collect();
    let (key, msg) = match &e {
        SimError::Scenario(se) => crate::error::scenario_message(se),
        other => (None, other.to_string()),
    };
    let line = key
        .as_deref()
        .and_then(|k| {
            study
                .columns
                .iter()
                .zip(&p.cells)
                .find(|(c, cell)| !cell.is_empty() && c.keys.iter().any(|kp| kp.text == k))
                .and_then(|(c, _)| c.line)
        })
        .or_else(|| {
            study
                .columns
                .iter()
                .zip(&p.cells)
                .find(|(_, cell)| !cell.is_empty())
                .and_then(|(c, _)| c.line)
        });
    StudyError::spec(
        &study.origin,
        line,
        key.as_deref().unwrap_or("base"),
        format!(
            "point {}{}, {}: {msg}",
            p.index,
            if varied.is_empty() {
                String::new()
            } else {
                format!(" ({})", varied.join(", "))
            },
            run.label
        ),
    )
}

/// Bytes per `results.csv` cell, measured on the shipped studies: about 12.
const CSV_CELL_BYTES: u64 = 12;
/// A per-run `summary.json` (no time series): about 12 kB.
const SUMMARY_BYTES: u64 = 12_000;
/// The report and its figures: about 3 MB.
const REPORT_BYTES: u64 = 3_000_000;

/// What the runs `selected` will write, and where the bytes go.
pub fn estimate_bytes(study: &Study, selected: &[usize]) -> (u64, String) {
    let rows: u64 = selected.iter().map(|&ri| study.runs[ri].points.len() as u64).sum();
    let cols = results::header(study).len() as u64;
    let csv = rows * cols * CSV_CELL_BYTES * 2; // the stream file and results.csv
    let mut total = csv + REPORT_BYTES;
    let mut parts = vec![format!("results: {}", pkm_sim::output::human_bytes(csv))];
    if study.spec.outputs.summary {
        let s = selected.len() as u64 * SUMMARY_BYTES;
        total += s;
        parts.push(format!("summaries: {}", pkm_sim::output::human_bytes(s)));
    }
    if study.spec.outputs.series {
        let s: u64 = selected
            .iter()
            .map(|&ri| {
                let sc = &study.runs[ri].scenario;
                pkm_sim::output::estimate_outputs(sc, study.dof)
                    .files
                    .iter()
                    .filter(|(f, _)| f.starts_with("series-"))
                    .map(|(_, b)| *b)
                    .sum::<u64>()
            })
            .sum();
        total += s;
        parts.push(format!(
            "{} series files: {}",
            selected.len(),
            pkm_sim::output::human_bytes(s)
        ));
    }
    (total, parts.join(", "))
}

/// What a study (or a shard) will run and write, checked completely (every run prepared) but
/// not run.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Points of the study.
    pub points: usize,
    /// Runs of the shard (all runs without a shard).
    pub runs: usize,
    /// Control steps of those runs.
    pub steps: u64,
    /// Estimated bytes written, and where they go.
    pub bytes: (u64, String),
    /// Distinct reference tables (trajectories) the runs need.
    pub tables: usize,
}

/// The most parallel runs a study or a tuning takes: `--jobs` above this (or above the
/// machine's cores, if it has more) is refused. Every job is a thread with its own run's
/// memory; more threads than this only make a machine thrash.
pub const MAX_JOBS: usize = 256;

/// The parallel runs for `--jobs` (`None`: the available cores), or why the value is refused.
pub fn jobs(requested: Option<usize>) -> Result<usize, StudyError> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let limit = MAX_JOBS.max(cores);
    match requested {
        None => Ok(cores),
        Some(0) => Err(StudyError::Options("--jobs 0: at least 1".into())),
        Some(j) if j > limit => Err(StudyError::Options(format!(
            "--jobs {j}: at most {limit} parallel runs (this machine has {cores} core{})",
            if cores == 1 { "" } else { "s" }
        ))),
        Some(j) => Ok(j),
    }
}

fn check_shard(shard: Option<(usize, usize)>) -> Result<(), StudyError> {
    if let Some((i, n)) = shard {
        if n == 0 || i == 0 || i > n {
            return Err(StudyError::Options(format!(
                "--shard {i}/{n}: expected I/N with 1 ≤ I ≤ N"
            )));
        }
    }
    Ok(())
}

/// The estimate of what the runs `selected` write, refused above `outputs.max_gb`.
fn check_size(study: &Study, selected: &[usize]) -> Result<(u64, String), StudyError> {
    let (bytes, detail) = estimate_bytes(study, selected);
    let limit = (study.spec.outputs.max_gb * 1e9) as u64;
    if bytes > limit {
        return Err(StudyError::TooLarge {
            estimate_bytes: bytes,
            limit_bytes: limit,
            detail,
        });
    }
    Ok((bytes, detail))
}

/// Checks a study as [`run_study`] does before it runs anything (the shard, `jobs`, the size
/// of the outputs against `outputs.max_gb`, every run's preparation), and says what it would
/// do.
pub fn plan(study: &Study, shard: Option<(usize, usize)>, jobs_requested: Option<usize>) -> Result<Plan, StudyError> {
    check_shard(shard)?;
    jobs(jobs_requested)?;
    let selected = study.shard_runs(shard);
    let bytes = check_size(study, &selected)?;
    let tables = check_runs(study, &selected, None)?;
    let distinct: std::collections::HashSet<String> = selected
        .iter()
        .map(|&ri| pkm_sim::run::reference_key(&study.runs[ri].scenario))
        .collect();
    drop(tables);
    Ok(Plan {
        points: study.points.len(),
        runs: selected.len(),
        steps: selected.iter().map(|&ri| study.runs[ri].scenario.steps() as u64).sum(),
        bytes,
        tables: distinct.len(),
    })
}

/// Runs a study (or one shard of it) into `opts.out`, resuming what the directory already
/// holds, and writes `results.csv` and the report. Everything is checked before any run or any
/// file: the specification, every point as a scenario, every run's preparation, the shard and
/// the directory, the size of the outputs.
pub fn run_study(study: &Study, opts: &SweepOptions) -> Result<SweepOutcome, StudyError> {
    check_shard(opts.shard)?;
    let jobs = jobs(opts.jobs)?;
    let selected = study.shard_runs(opts.shard);
    check_size(study, &selected)?;
    let stop = opts.stop.as_deref();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| StudyError::Options(format!("--jobs {jobs}: {e}")))?;
    let tables = pool.install(|| check_runs(study, &selected, stop))?;
    let dir = opts.out.clone();
    let _lock = lock_dir(&dir)?;
    check_dir(study, &dir, opts.shard)?;
    let mut failures = write_description(study, &dir, opts.shard);
    if !failures.is_empty() {
        return Err(StudyError::Write { failures });
    }
    let store = done_runs(study, &dir, &selected)?;
    let todo: Vec<usize> = selected
        .iter()
        .copied()
        .filter(|&ri| !store.contains_key(&study.runs[ri].id))
        .collect();
    let resumed = selected.len() - todo.len();
    if study.spec.outputs.summary || study.spec.outputs.series {
        if let Err(e) = std::fs::create_dir_all(dir.join("runs")) {
            return Err(StudyError::Write {
                failures: vec![(dir.join("runs").display().to_string(), pkm_sim::scenario::io_words(&e))],
            });
        }
    }
    let running = Running {
        study,
        dir: &dir,
        tables: &tables,
        stop,
        pb: progress_bar(study, &todo, opts.quiet),
        todo: todo.len(),
        stream: Mutex::new(Stream::open(&dir.join(STREAM_FILE), study.dof)?),
        store: Mutex::new(store),
        interrupted_records: Mutex::new(HashMap::new()),
        stream_failures: Mutex::new(Vec::new()),
        done: AtomicUsize::new(0),
        steps_done: AtomicU64::new(0),
        run_seconds: Mutex::new(0.0f64),
    };
    running.pb.set_message(format!("0/{} runs", todo.len()));
    pool.install(|| todo.par_iter().for_each(|&ri| running.run_one(ri)));
    running.pb.finish_and_clear();
    let Running {
        stream,
        store,
        interrupted_records,
        stream_failures,
        done,
        run_seconds,
        ..
    } = running;
    drop(stream);
    let store = store.into_inner().unwrap_or_else(|p| p.into_inner());
    let interrupted = interrupted_records.into_inner().unwrap_or_else(|p| p.into_inner());
    let was_interrupted = stop.is_some_and(|s| s.load(Ordering::Relaxed))
        && selected.iter().any(|&ri| !store.contains_key(&study.runs[ri].id));
    failures.extend(stream_failures.into_inner().unwrap_or_else(|p| p.into_inner()));
    // the final files: finished runs, plus the interrupted ones (status only) for the record
    let mut all = store.clone();
    for (k, v) in interrupted {
        all.entry(k).or_insert(v);
    }
    failures.extend(finalize(study, &all, &dir));
    if failures.is_empty() && !was_interrupted {
        let _ = std::fs::remove_file(dir.join(STREAM_FILE));
    }
    Ok(SweepOutcome {
        dir,
        runs: selected.len(),
        resumed,
        ran: done.into_inner(),
        statuses: status_counts(study, &selected, &all),
        interrupted: was_interrupted,
        write_failures: failures,
        run_seconds: run_seconds.into_inner().unwrap_or_else(|p| p.into_inner()),
    })
}

/// The records of the runs of `selected` a directory already holds, finished: a run is done
/// when its row and all its files are there (a full disk, or a merge of directories without
/// them, leaves rows whose files are missing: those runs run again).
fn done_runs(study: &Study, dir: &Path, selected: &[usize]) -> Result<HashMap<String, Record>, StudyError> {
    let mut store: HashMap<String, Record> = results::read_records(&dir.join(RESULTS_FILE), study.dof)?;
    for (k, v) in results::read_records(&dir.join(STREAM_FILE), study.dof)? {
        store.insert(k, v);
    }
    store.retain(|id, rec| selected.iter().any(|&ri| study.runs[ri].id == *id) && has_run_files(study, dir, id, rec));
    Ok(store)
}

/// One progress bar for the runs `todo`: their control steps, the runs done in its message.
fn progress_bar(study: &Study, todo: &[usize], quiet: bool) -> ProgressBar {
    let total_steps: u64 = todo.iter().map(|&ri| study.runs[ri].scenario.steps() as u64).sum();
    let pb = ProgressBar::with_draw_target(
        Some(total_steps),
        if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        },
    );
    pb.set_style(
        ProgressStyle::with_template("{prefix} {msg:>13} [{bar:30}] {percent:>3}% {elapsed_precise} ETA {eta}")
            .expect("template")
            .progress_chars("=> "),
    );
    pb.set_prefix(study.spec.name.clone());
    pb
}

/// How many runs of `selected` have each status, in the order the statuses first appear.
fn status_counts(study: &Study, selected: &[usize], all: &HashMap<String, Record>) -> Vec<(String, usize)> {
    let mut statuses: Vec<(String, usize)> = Vec::new();
    for &ri in selected {
        if let Some(rec) = all.get(&study.runs[ri].id) {
            let s = rec[2].clone();
            match statuses.iter_mut().find(|(k, _)| *k == s) {
                Some((_, n)) => *n += 1,
                None => statuses.push((s, 1)),
            }
        }
    }
    statuses
}

/// What the runs of a study share while they run on the pool.
struct Running<'a> {
    study: &'a Study,
    dir: &'a Path,
    tables: &'a HashMap<String, SharedTable>,
    stop: Option<&'a AtomicBool>,
    pb: ProgressBar,
    /// The number of runs to do.
    todo: usize,
    stream: Mutex<Stream>,
    /// Finished runs (with all their files).
    store: Mutex<HashMap<String, Record>>,
    /// Interrupted runs, and runs whose files could not all be written: in results.csv for
    /// the record, not done (a resume runs them again).
    interrupted_records: Mutex<HashMap<String, Record>>,
    stream_failures: Mutex<Vec<(String, String)>>,
    done: AtomicUsize,
    steps_done: AtomicU64,
    run_seconds: Mutex<f64>,
}

impl Running<'_> {
    /// Runs one run of the study and files its outcome: its record in the stream and the
    /// store, its summary and series in `runs/`, or its failure.
    fn run_one(&self, ri: usize) {
        let (study, dir, stop) = (self.study, self.dir, self.stop);
        let run = &study.runs[ri];
        let last = AtomicU64::new(0);
        let prog = |k: u64| {
            let prev = last.swap(k, Ordering::Relaxed);
            let now = self.steps_done.fetch_add(k.saturating_sub(prev), Ordering::Relaxed) + k.saturating_sub(prev);
            self.pb.set_position(now);
        };
        let key = pkm_sim::run::reference_key(&run.scenario);
        let prepared = AnyPrep::prepare(&run.scenario, self.tables.get(&key));
        let series = study
            .spec
            .outputs
            .series
            .then(|| dir.join("runs").join(format!("{}-series.csv", run.id)));
        let outcome = prepared.and_then(|p| {
            let r = p.run(&run.label, series.as_deref(), &prog, stop)?;
            Ok((p, r))
        });
        let (p, r) = match outcome {
            Ok(x) => x,
            Err(e) => {
                // checked before: a failure here is an output failure
                self.stream_failures
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push((run.id.clone(), e.to_string()));
                return;
            }
        };
        if matches!(r.status, pkm_sim::run::RunStatus::NotStarted) {
            return;
        }
        let rec = results::record(&r, study.dof);
        *self.run_seconds.lock().unwrap_or_else(|p| p.into_inner()) += r.wall_s;
        if r.status.is_interrupted() {
            self.interrupted_records
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .insert(run.id.clone(), rec);
            return;
        }
        let mut files_failed: Vec<(String, String)> = Vec::new();
        if let (Some(e), Some(path)) = (&r.series_error, &series) {
            let shown = path.display().to_string();
            let words = e.to_string();
            let msg = words.strip_prefix(&format!("{shown}: ")).unwrap_or(&words).to_string();
            files_failed.push((shown, msg));
        }
        let completed = r.status.is_completed();
        if study.spec.outputs.summary {
            let rep = ScenarioReport {
                scenario: run.scenario.clone(),
                file_duration: run.scenario.duration,
                dir: dir.join("runs"),
                dof: p.dof(),
                plant_theta: p.plant_theta(),
                payload_events: Vec::new(),
                write_failures: Vec::new(),
                nominal_theta: p.nominal_theta(),
                position_sensitivity: None,
                results: vec![r],
            };
            let mut j = pkm_sim::output::summary_json(&rep);
            j["run_id"] = serde_json::Value::String(run.id.clone());
            let text = serde_json::to_string_pretty(&j).expect("a summary serializes") + "\n";
            write(
                &dir.join("runs").join(format!("{}.json", run.id)),
                text.as_bytes(),
                &mut files_failed,
            );
        }
        if !files_failed.is_empty() {
            self.stream_failures
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .extend(files_failed);
            self.interrupted_records
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .insert(run.id.clone(), rec);
            return;
        }
        if completed && series.is_some() {
            // the rows of an earlier attempt that could not write its series
            let _ = std::fs::remove_file(dir.join("runs").join(format!("{}-series.partial.csv", run.id)));
        }
        if let Err(e) = self
            .stream
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(&run.id, &rec)
        {
            self.stream_failures.lock().unwrap_or_else(|p| p.into_inner()).push((
                dir.join(STREAM_FILE).display().to_string(),
                pkm_sim::scenario::io_words(&e),
            ));
        }
        self.store
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(run.id.clone(), rec);
        let n = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        self.pb.set_message(format!("{n}/{} runs", self.todo));
    }
}
