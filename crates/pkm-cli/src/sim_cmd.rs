//! `pkm reproduce`, `pkm simulate` and `pkm check`: the simulator's commands and how their
//! outcome becomes the exit status.

use std::path::{Path, PathBuf};

use pkm_sim::experiment::{
    any_interrupted, incomplete_runs, prepare_scenarios, PreparedBatch, RunOptions, ScenarioReport,
};
use pkm_sim::output::{self, write_atomic};
use pkm_sim::scenario;
use pkm_sim::telemetry::Telemetry;

#[allow(clippy::wildcard_imports)]
use crate::*;

/// Warns about runs that would write a lot.
pub(crate) fn warn_large_outputs(batch: &PreparedBatch) {
    for plan in batch.plan(false) {
        if plan.outputs.total_bytes > output::LARGE_OUTPUT_BYTES {
            eprintln!(
                "warning: {} will write about {} ({} series files); set outputs.csv = false or lower metrics.record_rate to write less (`pkm scenario check` lists the files)",
                plan.name,
                output::human_bytes(plan.outputs.total_bytes),
                plan.controllers.len()
            );
        }
    }
}

/// The exit status of finished runs: interrupted (130), runs that did not complete or files
/// that could not be written (1), or success; warnings about saturation on stderr.
pub(crate) fn report_status(reports: &[ScenarioReport], extra_failures: &[(String, String)]) -> Result<(), CliError> {
    for rep in reports {
        for r in &rep.results {
            for w in r.saturation.warnings() {
                eprintln!("warning: {} / {}: {w}", rep.scenario.name, r.label);
            }
            if let Some(e) = &r.series_error {
                eprintln!("error: {} / {}: time series: {e}", rep.scenario.name, r.label);
            }
        }
    }
    let mut write_failures: Vec<String> = Vec::new();
    for rep in reports {
        if !rep.write_failures.is_empty() {
            write_failures.push(format!(
                "could not write {} (kept in {}: {})",
                rep.write_failures
                    .iter()
                    .map(|(p, m)| format!("{p}: {m}"))
                    .collect::<Vec<_>>()
                    .join("; "),
                rep.dir.display(),
                output::kept_files(&rep.dir).join(", ")
            ));
        }
    }
    for (p, m) in extra_failures {
        write_failures.push(format!("could not write {p}: {m}"));
    }
    let series_failed = reports
        .iter()
        .any(|rep| rep.results.iter().any(|r| r.series_error.is_some()));
    let failed = incomplete_runs(reports);
    if any_interrupted(reports) {
        return Err(CliError::Interrupted(format!(
            "interrupted; the outputs of what ran are written:\n  {}",
            failed.join("\n  ")
        )));
    }
    if interrupted() {
        // the interrupt came after the last run had ended, while the outputs were written
        return Err(CliError::Interrupted(
            "interrupted after every run had ended; every output is written".into(),
        ));
    }
    let mut msgs = Vec::new();
    if !failed.is_empty() {
        msgs.push(format!(
            "{} run(s) did not complete:\n  {}",
            failed.len(),
            failed.join("\n  ")
        ));
    }
    msgs.extend(write_failures);
    if series_failed && msgs.is_empty() {
        msgs.push("some time series could not be written (see above)".into());
    }
    if msgs.is_empty() {
        Ok(())
    } else {
        Err(CliError::Failed(msgs.join("\n")))
    }
}

/// Applies `--replay` to a scenario's outputs.
pub(crate) fn set_replay(sc: &mut scenario::Scenario, replay: Option<&str>) -> Result<(), CliError> {
    if let Some(r) = replay {
        sc.outputs.replay = r
            .parse()
            .map_err(|e: String| CliError::Input(format!("--replay: {e}")))?;
    }
    Ok(())
}

/// The rate of `pkm reproduce`'s CSV series unless `--series-rate` says otherwise (Hz): 18
/// runs of 100 s at 50 Hz write about 60 MB of CSV, at the 1 kHz record rate 1.2 GB.
pub(crate) const REPRODUCE_SERIES_RATE_HZ: f64 = 50.0;

/// What the CSV series of a command are: none, or at a rate (`None`: the record rate).
#[derive(Clone, Copy, Debug)]
pub(crate) struct SeriesChoice {
    pub(crate) write: bool,
    pub(crate) rate_hz: Option<f64>,
}

/// Applies `--series-rate` (checked by the library: a divisor of each scenario's record rate).
pub(crate) fn set_series(batch: &mut PreparedBatch, series: SeriesChoice) -> Result<(), CliError> {
    batch
        .set_series_rate(series.rate_hz)
        .map_err(|e| CliError::Input(format!("--series-rate: {e}")))
}

pub(crate) fn reproduce(
    out: Option<PathBuf>,
    duration: Option<f64>,
    controllers: Vec<String>,
    quiet: bool,
    replay: Option<&str>,
    series: SeriesChoice,
) -> Result<(), CliError> {
    let names = ["paper-s1", "paper-s2"];
    let mut items = Vec::new();
    for name in names {
        let (mut sc, base) = scenario::load(name).map_err(|e| CliError::Input(e.to_string()))?;
        set_replay(&mut sc, replay)?;
        sc.outputs.csv &= series.write;
        items.push((sc, base, PathBuf::from(name)));
    }
    let opts = RunOptions {
        controllers,
        duration,
        quiet,
        stop: Some(stop_flag()),
        keep_series: false,
    };
    // everything is checked before the output directory is made
    let mut batch = prepare_scenarios(&items, &opts).map_err(sim_err)?;
    set_series(&mut batch, series)?;
    if interrupted() {
        return Err(interrupted_before_start());
    }
    warn_large_outputs(&batch);
    let root = match out {
        Some(o) => o,
        None => output::new_run_dir(Path::new("runs"), "reproduce").map_err(sim_err)?,
    };
    let _claim = output::claim_run_dir(&root).map_err(sim_err)?;
    for (i, name) in names.iter().enumerate() {
        batch.set_dir(i, root.join(name));
    }
    let reports = batch.run().map_err(sim_err)?;
    let mut md = String::from("# pkm reproduce: the paper's Tables III and IV\n\n");
    md.push_str("Table III is scenario paper-s1 (nominal), Table IV is paper-s2 (0.5 kg payload). Each scenario's directory holds its report with the figures (the paper's Fig. 3-5 for paper-s1, Fig. 6-8 for paper-s2), the CSV series and summary.json.\n\n");
    md.push_str(&match (series.write, series.rate_hz) {
        (false, _) => "No CSV series were written (`--no-series`).\n\n".to_string(),
        (true, Some(hz)) => format!("The CSV series `series-LABEL.csv` hold a row every {} ms ({hz} Hz); the metrics, tables, plots and replays use every sample of the 1 kHz record (`--series-rate 1000` writes them all).\n\n", 1e3 / hz),
        (true, None) => "The CSV series `series-LABEL.csv` hold every recorded sample (the record rate).\n\n".to_string(),
    });
    for (rep, table) in reports.iter().zip(["Table III", "Table IV"]) {
        let t = rep.tables_markdown();
        out!("{table} ({}):\n", rep.scenario.name);
        out!("{t}");
        md.push_str(&format!(
            "## {table}\n\n{t}\n{}[full report]({}/report.md)\n\n",
            rep.paper_comparison_markdown(),
            rep.scenario.name
        ));
    }
    let mut extra = Vec::new();
    let report = root.join("report.md");
    if let Err(pkm_sim::run::SimError::Write { failures, .. }) = write_atomic(&report, md.as_bytes()) {
        extra.extend(failures);
    }
    for rep in &reports {
        let wall: f64 = rep.results.iter().map(|r| r.wall_s).sum();
        eprintln!(
            "{}: {} runs, {:.2} s of run loops in total",
            rep.scenario.name,
            rep.results.len(),
            wall
        );
    }
    out!("report: {}", report.display());
    report_status(&reports, &extra)
}

/// Starts `--live` / `--record` of a simulation when asked for: one session per run (`--live`:
/// exactly one run), the recordings named as [`pkm_live::cli::SimViewArgs::record_path`] says.
fn start_view(
    batch: &PreparedBatch,
    base: Option<&Path>,
    v: &pkm_live::cli::SimViewArgs,
) -> Result<Option<pkm_live::sim::SimTelemetry>, CliError> {
    let live_error = crate::rt_cmd::live_error;
    let pace = v.pace().map_err(live_error)?;
    v.tuning.check(&v.view).map_err(live_error)?;
    if !v.view.enabled() {
        if v.pace.is_some() {
            return Err(CliError::Input("--pace: needs --live or --record".into()));
        }
        return v.view.wait().map(|_| None).map_err(live_error);
    }
    v.view.wait().map_err(live_error)?;
    let Some((sc, _)) = batch.scenarios().next() else {
        return Ok(None);
    };
    let n = sc.controllers.len();
    if v.view.live.is_some() && n != 1 {
        let labels: Vec<&str> = sc.controllers.keys().map(String::as_str).collect();
        return Err(CliError::Input(format!(
            "--live: shows one run, and {} has {n} ({}): choose one with --controller",
            sc.name,
            labels.join(", ")
        )));
    }
    let rate = sc.control_rate.round().max(1.0) as u32;
    let toml = pkm_live::scenario_toml(sc);
    let robot = pkm_sim::run::load_robot(sc, base).map_err(sim_err)?;
    let description = match &robot {
        pkm_model::AnyRobot::Three(r) => r.description.clone(),
        pkm_model::AnyRobot::Four(r) => r.description.clone(),
    };
    // with --tune (one run, served live): the scenario's [tuning] for its law, its errors
    // located in the file, and the scenario file `/tuning/save` writes
    let resolved = match v.tuning.tune {
        true => Some(sc.resolved(base).map_err(|e| CliError::Input(e.to_string()))?),
        false => None,
    };
    let runs = sc
        .controllers
        .iter()
        .map(|(label, c)| {
            let tune = match &resolved {
                Some(resolved) => {
                    match &robot {
                        pkm_model::AnyRobot::Three(_) => sc.tuning_bounds::<3>(c).map(|_| ()),
                        pkm_model::AnyRobot::Four(_) => sc.tuning_bounds::<4>(c).map(|_| ()),
                    }
                    .map_err(|e| CliError::Input(e.to_string()))?;
                    let (resolved, label) = (resolved.clone(), label.clone());
                    let saver: pkm_live::tune::Saver = Box::new(move |c: &pkm_control::ControllerConfig| {
                        let mut s = resolved.clone();
                        s.controllers.insert(label.clone(), c.clone());
                        Ok(s.to_toml())
                    });
                    Some(pkm_live::cli::TuneContext {
                        config: c,
                        section: &sc.tuning,
                        saver,
                    })
                }
                None => None,
            };
            let info = pkm_live::RunInfo {
                scenario: sc.name.clone(),
                scenario_toml: toml.clone(),
                controller: label.clone(),
                law: c.law().to_string(),
                gains: serde_json::to_value(c).unwrap_or_default(),
                rate_hz: rate,
                plant: "simulated (pkm simulate)".into(),
            };
            let record = v.record_path(&output::slug(label), n);
            let mut cfg = v.view.config(record, true);
            if cfg.live.is_some() {
                cfg.page = crate::rt_cmd::live_page(&info, &description);
            }
            Ok(pkm_live::sim::SimRun {
                label: label.clone(),
                info,
                config: cfg,
                tune,
            })
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    let t = match robot {
        pkm_model::AnyRobot::Three(r) => pkm_live::sim::SimTelemetry::start(&r, runs, pace, v.tuning.tune_save.clone()),
        pkm_model::AnyRobot::Four(r) => pkm_live::sim::SimTelemetry::start(&r, runs, pace, v.tuning.tune_save.clone()),
    }
    .map_err(live_error)?;
    for (label, s) in t.sessions() {
        let what = match pace {
            pkm_live::sim::Pace::Max => format!("{} / {label}, as fast as it runs", sc.name),
            pkm_live::sim::Pace::Speed(x) => format!("{} / {label}, at {x} × real time", sc.name),
        };
        v.view.announce(s, Some(&what), v.tuning.tune).map_err(live_error)?;
    }
    Ok(Some(t))
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn simulate(
    spec: &str,
    controllers: Vec<String>,
    duration: Option<f64>,
    out: Option<PathBuf>,
    json: bool,
    quiet: bool,
    replay: Option<&str>,
    series: SeriesChoice,
    view: &pkm_live::cli::SimViewArgs,
) -> Result<(), CliError> {
    let (mut sc, base) = scenario::load(spec).map_err(|e| CliError::Input(e.to_string()))?;
    set_replay(&mut sc, replay)?;
    sc.outputs.csv &= series.write;
    let name = sc.name.clone();
    let opts = RunOptions {
        controllers,
        duration,
        quiet,
        stop: Some(stop_flag()),
        keep_series: false,
    };
    let placeholder = out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&name));
    // everything is checked before the output directory is made
    let mut batch = prepare_scenarios(&[(sc, base.clone(), placeholder)], &opts).map_err(sim_err)?;
    set_series(&mut batch, series)?;
    let tele = start_view(&batch, base.as_deref(), view)?;
    if interrupted() {
        return Err(interrupted_before_start());
    }
    warn_large_outputs(&batch);
    let dir = match out {
        Some(o) => o,
        None => output::new_run_dir(Path::new("runs"), &output::slug(&name)).map_err(sim_err)?,
    };
    batch.set_dir(0, dir.clone());
    let reports = batch.run_observed(tele.as_ref().map(|t| t as &dyn Telemetry));
    let mut live_failure = None;
    let mut tuned = Vec::new();
    if let Some(t) = tele {
        let (sums, failure) = t.finish();
        live_failure = failure;
        for s in sums {
            eprintln!("{name} / {}: {}", s.label, s.summary);
            if let Some(p) = &s.saved {
                eprintln!("tuning: the gains at the end saved to {}", p.display());
            }
            if let Some(tu) = s.summary.tuning.filter(|t| t.enabled) {
                tuned.push((s.label, tu));
            }
        }
    }
    let reports = reports.map_err(sim_err)?;
    for (label, tu) in &tuned {
        if let Err(e) = write_tuning(&dir, label, tu) {
            live_failure.get_or_insert(pkm_live::LiveError::Record(e));
        }
    }
    let rep = &reports[0];
    if json {
        out!("{}", pkm_sim::output::summary_json(rep));
    } else {
        out!("{}", rep.tables_markdown());
        out!("report: {}", Path::new(&dir).join("report.md").display());
        let replay = Path::new(&dir).join("replay.html");
        if replay.exists() {
            out!("replay: {}", replay.display());
        }
    }
    report_status(&reports, &[])?;
    match live_failure {
        Some(e) => Err(CliError::Failed(format!("live: {e}"))),
        None => Ok(()),
    }
}

/// The audit of a run tuned live (`--tune`) beside its report: `tuning.json` (the ramp, the
/// bounds, every applied change and refused request, the gains at the end), and a section of
/// `report.md` that says the run's gains changed while it ran.
fn write_tuning(dir: &Path, label: &str, tu: &pkm_live::TuningSummary) -> Result<(), String> {
    let json = serde_json::to_string_pretty(tu).map_err(|e| e.to_string())? + "\n";
    let file = dir.join("tuning.json");
    write_atomic(&file, json.as_bytes()).map_err(|e| format!("{}: {e}", file.display()))?;
    let report = dir.join("report.md");
    let Ok(mut md) = std::fs::read_to_string(&report) else {
        return Ok(()); // no report was written (its failure is reported with the outputs')
    };
    md.push_str("\n## Gains tuned while the run went (`--tune`)\n\n");
    if tu.changes.is_empty() {
        md.push_str(&format!(
            "Live clients could set {label}'s gains; no change was applied: the figures above are of the scenario's gains. Every refused request is in [tuning.json](tuning.json).\n"
        ));
    } else {
        md.push_str(&format!(
            "{label}'s gains were changed by live clients: the figures above are of the run as it went, not of the scenario's gains alone. Every change, ramped over {} s, and every refused request are in [tuning.json](tuning.json).\n\n",
            tu.ramp_s
        ));
        md.push_str("| t (s) | cycle | gain | old | new | client |\n| --- | --- | --- | --- | --- | --- |\n");
        for c in &tu.changes {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                c.t_s, c.cycle, c.gain, c.old, c.new, c.client
            ));
        }
    }
    if !tu.refused.is_empty() || tu.refused_not_logged > 0 {
        md.push_str(&format!(
            "\n{} request(s) refused (in tuning.json, with the reasons).\n",
            tu.refused.len() as u64 + tu.refused_not_logged
        ));
    }
    write_atomic(&report, md.as_bytes()).map_err(|e| format!("{}: {e}", report.display()))
}

pub(crate) fn check(
    spec: &str,
    duration: Option<f64>,
    controllers: Vec<String>,
    no_trial: bool,
    json: bool,
) -> Result<(), CliError> {
    let (sc, base) = scenario::load(spec).map_err(|e| CliError::Input(e.to_string()))?;
    let name = sc.name.clone();
    let opts = RunOptions {
        controllers,
        duration,
        quiet: true,
        stop: None,
        keep_series: false,
    };
    let batch = prepare_scenarios(&[(sc, base, PathBuf::from("runs").join(&name))], &opts).map_err(sim_err)?;
    let plans = batch.plan(!no_trial);
    if json {
        out!("{}", serde_json::to_string_pretty(&plans).unwrap_or_default());
        return Ok(());
    }
    for p in &plans {
        out!("{}: valid.", p.name);
        out!(
            "  robot {} ({} DOF); {} s at {} Hz = {} control steps per run, {} recorded samples",
            p.robot,
            p.dof,
            p.duration_s,
            p.control_rate_hz,
            p.steps,
            p.recorded_samples
        );
        out!("  controllers:");
        for (i, (label, law)) in p.controllers.iter().enumerate() {
            let cost = match p.step_cost_us[i] {
                Some(us) => format!("{us:.2} µs per step, ≈ {:.1} s for the run", us * 1e-6 * p.steps as f64),
                None => "not timed".into(),
            };
            out!("    {label} ({law}): {cost}");
        }
        if let Some(cpu) = p.cpu_time_s() {
            let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
            let par = p.controllers.len().min(cores).max(1);
            out!(
                "  estimated run time: ≈ {:.1} s of CPU, ≈ {:.1} s on {par} core(s), plus writing the files (from a 1 s trial of each controller on this machine)",
                cpu,
                cpu / par as f64
            );
        }
        out!(
            "  outputs (estimated), in a new directory such as runs/{}-YYYYMMDD-HHMMSS:",
            output::slug(&p.name)
        );
        for (f, b) in &p.outputs.files {
            out!("    {f}: {}", output::human_bytes(*b));
        }
        out!("    total: {}", output::human_bytes(p.outputs.total_bytes));
        if p.outputs.total_bytes > output::LARGE_OUTPUT_BYTES {
            out!(
                "  warning: more than {}: set outputs.csv = false or lower metrics.record_rate to write less",
                output::human_bytes(output::LARGE_OUTPUT_BYTES)
            );
        }
    }
    Ok(())
}
