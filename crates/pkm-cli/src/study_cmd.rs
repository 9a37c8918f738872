//! `pkm sweep`, `pkm sweep merge` and `pkm tune`: studies over scenarios (see
//! `docs/studies.md`). The work is done by `pkm-study`; this module maps options and outcomes
//! to the command line's conventions (one-line errors, exit codes 2 / 1 / 130).

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use pkm_study::exec::{self, SweepOptions};
use pkm_study::study::Study;
use pkm_study::StudyError;

use crate::CliError;

/// `pkm sweep`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    cmd: Option<SweepCmd>,
    /// The study specification (TOML).
    #[arg(required = true)]
    spec: Option<PathBuf>,
    /// The study directory (default: runs/sweep-NAME, or runs/sweep-NAME-shard-I-of-N); a
    /// directory holding an earlier run of the same study is resumed.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Parallel runs (default: the available cores; at most 256, or the cores if there are
    /// more).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run shard I of N (1 ≤ I ≤ N): every N-th run from the I-th; merge the shards with
    /// `pkm sweep merge`.
    #[arg(long)]
    shard: Option<String>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Check everything (the specification, every point, every run's preparation, the
    /// outputs' size) and print what the study would run, without running it.
    #[arg(long)]
    check: bool,
}

#[derive(Subcommand, Debug)]
enum SweepCmd {
    /// Merge shard directories of one study into the results and report a single machine
    /// would have written.
    Merge {
        /// The shard directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// The merged study directory (new, empty, or an earlier merge of the same study).
        #[arg(long)]
        out: PathBuf,
    },
}

/// `pkm tune`.
#[derive(Args, Debug)]
pub struct TuneArgs {
    /// The tuning specification (a study specification with a `[tune]` table).
    spec: PathBuf,
    /// The output directory (default: runs/tune-NAME-YYYYMMDD-HHMMSS, UTC); must not exist or
    /// be empty.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Parallel runs (default: the available cores; at most 256, or the cores if there are
    /// more).
    #[arg(long)]
    jobs: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn study_err(e: StudyError) -> CliError {
    if matches!(e, StudyError::Interrupted) {
        CliError::Interrupted(e.to_string())
    } else if e.is_input() {
        CliError::Input(e.to_string())
    } else {
        CliError::Failed(e.to_string())
    }
}

fn parse_shard(s: &str) -> Result<(usize, usize), CliError> {
    let bad = || CliError::Input(format!("--shard {s}: expected I/N with 1 ≤ I ≤ N (for example 2/8)"));
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || i == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

/// `pkm sweep SPEC` and `pkm sweep merge DIR... --out OUT`.
pub fn sweep(args: SweepArgs) -> Result<(), CliError> {
    if let Some(SweepCmd::Merge { dirs, out }) = args.cmd {
        let m = pkm_study::merge::merge(&dirs, &out).map_err(study_err)?;
        out!(
            "merged {} shard(s): {} of {} runs; results: {}, report: {}",
            dirs.len(),
            m.found,
            m.runs,
            out.join(exec::RESULTS_FILE).display(),
            out.join("report.md").display()
        );
        if !m.write_failures.is_empty() {
            return Err(CliError::Failed(
                StudyError::Write {
                    failures: m.write_failures,
                }
                .to_string(),
            ));
        }
        if m.without_files > 0 {
            return Err(CliError::Failed(format!(
                "{} merged run(s) have no per-run files (runs/ID.json, runs/ID-series.csv) in the directories given; resume the merged directory (`pkm sweep SPEC --out {}`) to run them again",
                m.without_files,
                out.display()
            )));
        }
        if m.found < m.runs {
            return Err(CliError::Failed(format!(
                "{} of {} runs are missing (shards not run or not finished: {}); run them into their directories and merge again, or resume the merged directory",
                m.runs - m.found,
                m.runs,
                if m.shards.is_empty() {
                    "no shard manifest".to_string()
                } else {
                    format!(
                        "merged {}",
                        m.shards.iter().map(|[i, n]| format!("{i}/{n}")).collect::<Vec<_>>().join(", ")
                    )
                }
            )));
        }
        return Ok(());
    }
    let spec = args.spec.expect("clap requires SPEC without a subcommand");
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let study = Study::load(&spec).map_err(study_err)?;
    if study.spec.tune.is_some() {
        return Err(CliError::Input(format!(
            "{}: has a [tune] table: run it with `pkm tune {}`",
            spec.display(),
            spec.display()
        )));
    }
    if args.check {
        let p = exec::plan(&study, shard, args.jobs).map_err(study_err)?;
        out!(
            "{}: valid. {} points × {} controllers ({}); {} distinct runs{}, {} control steps, {} trajector{}; writes about {} ({})",
            study.spec.name,
            p.points,
            study.labels.len(),
            study.labels.join(", "),
            p.runs,
            shard.map(|(i, n)| format!(" in shard {i}/{n}")).unwrap_or_default(),
            p.steps,
            p.tables,
            if p.tables == 1 { "y" } else { "ies" },
            pkm_sim::output::human_bytes(p.bytes.0),
            p.bytes.1
        );
        return Ok(());
    }
    let out = args.out.unwrap_or_else(|| exec::default_dir(&study, shard));
    let opts = SweepOptions {
        out: out.clone(),
        jobs: args.jobs,
        shard,
        quiet: args.quiet,
        stop: Some(crate::stop_flag()),
    };
    let o = exec::run_study(&study, &opts).map_err(study_err)?;
    let statuses: Vec<String> = o.statuses.iter().map(|(s, n)| format!("{n} {s}")).collect();
    eprintln!(
        "{}: {} runs{}: {} already done, {} run now ({:.1} s of run loops); {}",
        study.spec.name,
        o.runs,
        shard.map(|(i, n)| format!(" in shard {i}/{n}")).unwrap_or_default(),
        o.resumed,
        o.ran,
        o.run_seconds,
        if statuses.is_empty() {
            "nothing finished".to_string()
        } else {
            statuses.join(", ")
        }
    );
    out!("results: {}", Path::new(&out).join(exec::RESULTS_FILE).display());
    out!("report: {}", Path::new(&out).join("report.md").display());
    if o.interrupted {
        return Err(CliError::Interrupted(format!(
            "interrupted; what finished is in {} (run the same command again to do the rest)",
            out.display()
        )));
    }
    if !o.write_failures.is_empty() {
        return Err(CliError::Failed(
            StudyError::Write {
                failures: o.write_failures,
            }
            .to_string(),
        ));
    }
    Ok(())
}

/// `pkm tune SPEC`.
pub fn tune(args: TuneArgs) -> Result<(), CliError> {
    let study = Study::load(&args.spec).map_err(study_err)?;
    let Some(_) = &study.spec.tune else {
        return Err(CliError::Input(format!(
            "{}: no [tune] table (which controller, which gains, the objective): see docs/studies.md",
            args.spec.display()
        )));
    };
    let problem = pkm_study::tune::Tuning::new(&study).map_err(study_err)?;
    exec::jobs(args.jobs).map_err(study_err)?;
    let out = match args.out {
        Some(o) => o,
        None => pkm_sim::output::new_run_dir(Path::new("runs"), &pkm_study::tune::default_dir_stem(&study))
            .map_err(|e| CliError::Input(e.to_string()))?,
    };
    let opts = pkm_study::tune::TuneOptions {
        out: out.clone(),
        jobs: args.jobs,
        quiet: args.quiet,
        stop: Some(crate::stop_flag()),
    };
    let o = problem.run(&opts).map_err(study_err)?;
    out!("{}", o.summary);
    out!("tuned scenario: {}", out.join(pkm_study::tune::TUNED_FILE).display());
    out!("report: {}", out.join("report.md").display());
    if o.interrupted {
        return Err(CliError::Interrupted(format!(
            "interrupted after {} evaluations; the best so far is written in {}",
            o.evaluations,
            out.display()
        )));
    }
    if !o.write_failures.is_empty() {
        return Err(CliError::Failed(
            StudyError::Write {
                failures: o.write_failures,
            }
            .to_string(),
        ));
    }
    Ok(())
}
