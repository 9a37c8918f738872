//! `pkm tune`: the gains of one controller tuned by argmin's Nelder-Mead simplex over the
//! points of a study (one scenario, a grid of variants, or Monte Carlo draws: robust tuning by
//! the mean or the worst case).
//!
//! ```toml
//! [tune]
//! controller = "Adaptive TSM"          # a label of the base scenario
//! objective = "steady_rmse_c_mm"       # a results.csv column, or a weighted sum:
//! # objective = [{ metric = "rmse_c_mm", weight = 1.0 }, { metric = "torque_tv_Nm", weight = 1e-6 }]
//! aggregate = "mean"                   # over the study's points: "mean" or "worst"
//! budget = 200                         # runs (candidates × points)
//! initial_step = 0.15                  # the first simplex, as a fraction of each gain's range
//! tolerance = 1e-4                     # stop when the simplex' costs agree to this (relative)
//!
//! [[tune.gain]]
//! key = "k1"                           # relative to the controller's table ("xi.m_p", …)
//! low = 100.0
//! high = 10000.0
//! # start = 1000.0                     # default: the base scenario's value
//! # log = true                         # default: true when low > 0 (the search is in log space)
//!
//! [[tune.constraint]]
//! metric = "torque_share"              # any results.csv column, at every point
//! max = 0.01
//! ```
//!
//! The search runs in the unit box of each gain's range (logarithmic when `log`); a point
//! outside the box is evaluated at its projection onto the box, with a penalty for the
//! distance. A constraint adds `100 |J₀| Σ max(0, value / max − 1)` to the cost (`J₀` the
//! start's objective); a candidate with a run that does not complete costs 1e30 and is never
//! the result. The start is evaluated first (its objective scales the penalties), then the
//! first simplex's vertices in parallel; each candidate's
//! points run in parallel.

use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

use argmin::core::{Executor, State};
use argmin::solver::neldermead::NelderMead;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::error::StudyError;
use crate::exec::AnyPrep;
use crate::fmt::sig4;
use crate::spec::Seg;

mod eval;
mod outputs;
mod problem;
pub mod spec;

use eval::Ctx;
use problem::{best_of, objective_text};
pub use problem::{default_dir_stem, Evaluation, TuneOptions, TuneOutcome, Tuning, FAIL_COST, TUNED_FILE};
pub use spec::{Aggregate, ConstraintSpec, GainSpec, Objective, Term, TuneSpec};

impl Tuning<'_> {
    /// Runs the tuning into `opts.out`.
    pub fn run(&self, opts: &TuneOptions) -> Result<TuneOutcome, StudyError> {
        let jobs = crate::exec::jobs(opts.jobs)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .build()
            .map_err(|e| StudyError::Options(format!("--jobs {jobs}: {e}")))?;
        // every point is checked (and its reference table kept) before anything runs
        let tables = pool.install(|| crate::exec::check_runs(self.study, &self.runs, opts.stop.as_deref()))?;
        self.check_box(&tables)?;
        let claim = claim_dir(&opts.out)?;
        let pb = self.progress_bar(opts.quiet);
        let ctx = Ctx {
            t: self,
            tables: &tables,
            pool: &pool,
            stop: opts.stop.as_deref(),
            log: Mutex::new(Vec::new()),
            cache: Mutex::new(HashMap::new()),
            runs_done: AtomicU64::new(0),
            pb: &pb,
            j0: Mutex::new(None),
            out_of_budget: AtomicBool::new(false),
        };
        // the start, then the first simplex, in parallel
        let u0 = self.unit_of(&self.start);
        let n = u0.len();
        let mut simplex = vec![u0.clone()];
        for i in 0..n {
            let mut v = u0.clone();
            let step = self.spec.initial_step;
            v[i] = if v[i] + step <= 1.0 { v[i] + step } else { v[i] - step };
            simplex.push(v);
        }
        let start_eval = ctx.evaluate_many(&simplex[..1], "start");
        let mut stopped = String::new();
        let mut interrupted = false;
        match start_eval.first().and_then(|e| e.as_ref().ok()) {
            Some(e) if e.objective.is_some() => {
                *ctx.j0.lock().unwrap_or_else(|p| p.into_inner()) = e.objective;
            }
            Some(e) => {
                let why = e
                    .failed
                    .iter()
                    .map(|(p, s)| format!("point {p}: {s}"))
                    .collect::<Vec<_>>()
                    .join("; ");
                return Err(StudyError::spec(
                    &self.study.origin,
                    crate::spec::line_of(&self.study.spec_text, &[Seg::Key("tune"), Seg::Key("gain")]),
                    "tune.gain",
                    format!(
                        "the start {:?} has no objective value ({}): tuning needs a start whose runs complete",
                        self.start,
                        if why.is_empty() {
                            "a window without samples".to_string()
                        } else {
                            why
                        }
                    ),
                ));
            }
            None => interrupted = true,
        }
        if !interrupted {
            let rest = ctx.evaluate_many(&simplex[1..], "simplex");
            if rest.iter().any(|r| r.is_err()) {
                interrupted = true;
            }
        }
        if !interrupted {
            let solver = NelderMead::new(simplex)
                .with_sd_tolerance(self.spec.tolerance * ctx.j0().abs().max(1e-300))
                .map_err(|e| StudyError::Options(format!("Nelder-Mead: {e}")))?;
            let res = Executor::new(&ctx, solver).configure(|s| s.max_iters(100_000)).run();
            match res {
                Ok(r) => {
                    stopped = match r.state().get_termination_status() {
                        argmin::core::TerminationStatus::Terminated(reason) => format!("{reason}"),
                        other => format!("{other:?}"),
                    };
                }
                Err(_) if ctx.out_of_budget.load(Ordering::Relaxed) => {
                    stopped = format!("the run budget ({} runs) is spent", self.spec.budget);
                }
                Err(e) => {
                    if opts.stop.as_deref().is_some_and(|s| s.load(Ordering::Relaxed)) {
                        interrupted = true;
                    } else {
                        stopped = format!("the optimiser stopped: {e}");
                    }
                }
            }
        }
        if interrupted {
            stopped = "interrupted".into();
        }
        pb.finish_and_clear();
        let log = ctx.log.into_inner().unwrap_or_else(|p| p.into_inner());
        let failures = self.write_outputs(&opts.out, &log, &stopped);
        // the lock's file goes with the lock: the directory holds the tuning's files only
        let _ = std::fs::remove_file(opts.out.join(crate::files::LOCK_FILE));
        drop(claim);
        let best = best_of(&log);
        let (best_gains, best_cost) = best.map(|e| (e.gains.clone(), e.cost)).unwrap_or_default();
        let summary = self.summary(&log, best, &stopped);
        Ok(TuneOutcome {
            evaluations: log.len(),
            best: best_gains,
            best_cost,
            interrupted,
            stopped,
            summary,
            write_failures: failures,
        })
    }

    /// The start and the bounds of the box must give valid gains at every point.
    fn check_box(&self, tables: &HashMap<String, crate::exec::SharedTable>) -> Result<(), StudyError> {
        for g in [self.start.clone(), self.lo.clone(), self.hi.clone()] {
            for &ri in &self.runs {
                let sc = self.scenario(ri, &g)?;
                AnyPrep::prepare(&sc, tables.get(&pkm_sim::run::reference_key(&sc))).map_err(|e| {
                    StudyError::spec(
                        &self.study.origin,
                        crate::spec::line_of(&self.study.spec_text, &[Seg::Key("tune"), Seg::Key("gain")]),
                        "tune.gain",
                        format!("gains {g:?}: {}", crate::exec::unlocated(&e)),
                    )
                })?;
            }
        }
        Ok(())
    }

    /// The progress bar of the run budget (hidden with `quiet`).
    fn progress_bar(&self, quiet: bool) -> ProgressBar {
        let total_runs = self.spec.budget as u64;
        let pb = ProgressBar::with_draw_target(
            Some(total_runs),
            if quiet {
                ProgressDrawTarget::hidden()
            } else {
                ProgressDrawTarget::stderr()
            },
        );
        pb.set_style(
            ProgressStyle::with_template("{prefix} {msg} [{bar:30}] {pos}/{len} runs {elapsed_precise} ETA {eta}")
                .expect("template")
                .progress_chars("=> "),
        );
        pb.set_prefix(format!("tune {}", self.label));
        pb
    }

    /// The outcome in one line: evaluations, runs, why it stopped, the best gains.
    fn summary(&self, log: &[Evaluation], best: Option<&Evaluation>, stopped: &str) -> String {
        match best {
            Some(b) => format!(
                "{} evaluations ({} runs); {stopped}; best {}: {} (start: {})",
                log.len(),
                log.len() * self.runs.len(),
                self.keys
                    .iter()
                    .zip(&b.gains)
                    .map(|(k, g)| format!("{k} = {}", sig4(*g)))
                    .collect::<Vec<_>>()
                    .join(", "),
                objective_text(b),
                log.first().map(objective_text).unwrap_or_default()
            ),
            None => format!("{} evaluations; {stopped}; no candidate completed", log.len()),
        }
    }
}

/// Claims a tuning's output directory: it is created if needed and locked (an advisory lock,
/// released when the process ends, even by `kill -9`), and it must hold nothing else. A
/// directory left by a killed tuning holds only the lock's file, which is not locked: it is
/// taken again; one a live tuning writes into is refused.
fn claim_dir(dir: &Path) -> Result<crate::files::DirLock, StudyError> {
    if dir.exists() && !dir.is_dir() {
        return Err(StudyError::Options(format!(
            "{}: exists and is not a directory; choose another --out",
            dir.display()
        )));
    }
    let lock = crate::files::lock_dir(dir).map_err(|e| match e {
        StudyError::Options(m) if m.contains("another study is writing") => StudyError::Options(format!(
            "{}: another tuning or study is writing into this directory; wait for it or choose another --out",
            dir.display()
        )),
        other => other,
    })?;
    let others = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.file_name() != crate::files::LOCK_FILE)
                .count()
        })
        .unwrap_or(0);
    if others > 0 {
        return Err(StudyError::Options(format!(
            "{}: exists and is not empty; choose another --out (a tuning never writes over other files)",
            dir.display()
        )));
    }
    Ok(lock)
}
