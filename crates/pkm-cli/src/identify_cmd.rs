//! `pkm identify`: the robot's dynamic parameters from a log of joint positions and torques.
//!
//! The library (`pkm-ident`) does the work on text and numbers; this file reads the log and
//! the run's `scenario.toml` beside it (robot, actuator timing, and the simulated plant to
//! compare with), and writes the outputs: `identified.toml` (a scenario snippet for TSM),
//! `identification.json`, `report.md` and the fit plots.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use pkm_ident::report::{self, Comparison, ReportContext};
use pkm_ident::{
    identify, parse_log, plant_signals, preprocess, FrictionModel, IdentError, Identification, Preprocessing, Settings,
};
use pkm_model::{AnyRobot, Robot, Vector};
use pkm_sim::output::{claim_run_dir, new_run_dir, write_atomic};
use pkm_sim::plots::{save, Panel};
use pkm_sim::run::Prepared;
use pkm_sim::scenario::{self, Scenario};

use crate::CliError;

/// Friction identified along with Θ.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FrictionArg {
    /// Θ only.
    None,
    /// Viscous friction per actuator.
    Viscous,
    /// Viscous and Coulomb friction per actuator (the simulated robot's model, docs/model.md §4).
    ViscousCoulomb,
}

/// Arguments of `pkm identify`.
#[derive(Args, Debug)]
pub struct IdentifyArgs {
    /// The log: a CSV with a header naming at least `t`, `q1`..`qN` (rad) and `tau1`..`tauN`
    /// (N·m) at a fixed rate, e.g. a `series-LABEL.csv` of `pkm simulate`.
    pub log: PathBuf,
    /// Robot: veloce, delta or a robot TOML file (default: the robot of the `scenario.toml`
    /// beside the log, else veloce).
    #[arg(long)]
    pub robot: Option<String>,
    /// Output directory (default runs/identify-UNIXTIME); must not exist or be empty.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Cut-off of the zero-phase low-pass on positions and torques (Hz).
    #[arg(long, default_value_t = 20.0)]
    pub cutoff: f64,
    /// Butterworth order of one filter pass (the zero-phase filter has twice it).
    #[arg(long, default_value_t = 4)]
    pub order: usize,
    /// Keep every M-th sample after filtering (default: rate / (2.5 × cut-off)).
    #[arg(long)]
    pub decimate: Option<usize>,
    /// Mean delay from a logged torque to its effect (s), (d + ½)/control rate for a
    /// command applied d periods late and held (default: from the scenario.toml beside the
    /// log, else 0).
    #[arg(long)]
    pub torque_delay: Option<f64>,
    /// Time dropped at each end of the log (s) (default 3 / cut-off).
    #[arg(long)]
    pub trim: Option<f64>,
    /// Use only the samples in START,END (s).
    #[arg(long, value_name = "START,END")]
    pub window: Option<String>,
    /// Friction identified per actuator.
    #[arg(long, value_enum, default_value_t = FrictionArg::ViscousCoulomb)]
    pub friction: FrictionArg,
    /// Smoothing velocity of the Coulomb model tanh(q̇ / v_s) (rad/s).
    #[arg(long, default_value_t = 1e-3)]
    pub coulomb_smoothing: f64,
    /// Fraction of the log, at its end, held out for the cross-validation (0 to 0.9).
    #[arg(long, default_value_t = 0.25)]
    pub holdout: f64,
    /// Relative singular value at or below which a direction counts as undetermined.
    #[arg(long, default_value_t = 1e-4)]
    pub rank_tol: f64,
    /// Ordinary instead of weighted least squares.
    #[arg(long)]
    pub unweighted: bool,
    /// Identify a constant torque offset per joint (a sensor's or drive's bias) too. Without
    /// it, offsets are still looked for and reported, and the snippet is marked unusable.
    #[arg(long)]
    pub offsets: bool,
    /// Print identification.json on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Do not draw the fit plots.
    #[arg(long)]
    pub no_plots: bool,
}

fn input(e: impl std::fmt::Display) -> CliError {
    CliError::Input(e.to_string())
}

/// The command-line flag behind a setting of the library.
fn flag(key: &str) -> &str {
    match key {
        "cutoff_hz" => "--cutoff",
        "order" => "--order",
        "decimate" => "--decimate",
        "torque_delay_s" => "--torque-delay",
        "trim_s" => "--trim",
        "window" => "--window",
        "holdout" => "--holdout",
        "rank_tol" => "--rank-tol",
        "offsets" => "--offsets",
        "coulomb_smoothing" => "--coulomb-smoothing",
        other => other,
    }
}

fn ident_err(e: IdentError) -> CliError {
    match e {
        IdentError::Setting { key, value, allowed } => {
            CliError::Input(format!("{}: {value} (allowed: {allowed})", flag(key)))
        }
        other => CliError::Input(other.to_string()),
    }
}

/// The simulated run the log came from, if `scenario.toml` lies beside it.
struct Source {
    scenario: Scenario,
    dir: PathBuf,
    file: PathBuf,
}

fn source_scenario(log: &Path) -> Option<Source> {
    let dir = log.parent()?.to_path_buf();
    let file = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&file).ok()?;
    match scenario::load_str(&text, &file.display().to_string()) {
        Ok(scenario) => Some(Source { scenario, dir, file }),
        Err(e) => {
            eprintln!("warning: {} is not used: {e}", file.display());
            None
        }
    }
}

fn parse_window(s: &str) -> Result<[f64; 2], CliError> {
    let v: Vec<&str> = s.split(',').map(|x| x.trim()).collect();
    let nums: Option<Vec<f64>> = v.iter().map(|x| x.parse::<f64>().ok()).collect();
    match nums.as_deref() {
        Some([a, b]) => Ok([*a, *b]),
        _ => Err(CliError::Input(format!(
            "--window {s}: allowed: START,END, two numbers in seconds"
        ))),
    }
}

/// Runs `pkm identify`.
pub fn run(args: &IdentifyArgs) -> Result<(), CliError> {
    let text = std::fs::read_to_string(&args.log)
        .map_err(|e| CliError::Input(format!("{}: cannot read the log: {e}", args.log.display())))?;
    let source = source_scenario(&args.log);
    let robot = match (&args.robot, &source) {
        (Some(r), _) => pkm_sim::robot_file::load(r).map_err(input)?,
        (None, Some(s)) => pkm_sim::run::load_robot(&s.scenario, Some(&s.dir)).map_err(input)?,
        (None, None) => pkm_sim::robot_file::load("veloce").map_err(input)?,
    };
    let (torque_delay, delay_note) = match (args.torque_delay, &source) {
        (Some(d), _) => (d, "given by --torque-delay.".to_string()),
        (None, Some(s)) => {
            let d = s.scenario.actuators.delay_samples;
            let rate = s.scenario.control_rate;
            (
                (d as f64 + 0.5) / rate,
                format!(
                    "(d + ½)/f_c with the computation delay d = {d} sample(s) and the zero-order hold at the control rate f_c = {rate} Hz of {}.",
                    s.file.display()
                ),
            )
        }
        (None, None) => (
            0.0,
            "none (no --torque-delay and no scenario.toml beside the log): the torque is taken to act at its time stamp.".to_string(),
        ),
    };
    let pre = Preprocessing {
        cutoff_hz: args.cutoff,
        order: args.order,
        decimate: args.decimate,
        torque_delay_s: torque_delay,
        trim_s: args.trim,
        window: args.window.as_deref().map(parse_window).transpose()?,
        coulomb_smoothing: args.coulomb_smoothing,
    };
    let settings = Settings {
        friction: match args.friction {
            FrictionArg::None => FrictionModel::None,
            FrictionArg::Viscous => FrictionModel::Viscous,
            FrictionArg::ViscousCoulomb => FrictionModel::ViscousCoulomb,
        },
        holdout: args.holdout,
        rank_tol: args.rank_tol,
        weighted: !args.unweighted,
        offsets: args.offsets,
    };
    settings.validate().map_err(ident_err)?;
    let origin = args.log.display().to_string();
    match robot {
        AnyRobot::Three(r) => identify_n(&r, &text, &origin, &pre, &settings, source.as_ref(), &delay_note, args),
        AnyRobot::Four(r) => identify_n(&r, &text, &origin, &pre, &settings, source.as_ref(), &delay_note, args),
    }
}

/// What the simulated run's plant is, for the report: its equivalent Θ (with the scenario's
/// friction), and the nominal model's best fit to it along the run's reference motion at the
/// kept samples' times, identified with the same settings (the structural limit).
fn comparisons<const N: usize>(
    robot: &Robot<N>,
    source: &Source,
    times: &[f64],
    log_rate_hz: f64,
    pre: &Preprocessing,
    settings: &Settings,
) -> Vec<Comparison> {
    let mut sc = source.scenario.clone();
    // the reference at the log's rate is all the comparison needs
    sc.control_rate = log_rate_hz;
    sc.metrics.record_rate = sc.metrics.record_rate.min(log_rate_hz);
    let prepared = match pkm_sim::run::load_robot(&sc, Some(&source.dir)) {
        Ok(AnyRobot::Three(r)) if N == 3 => Prepared::<3>::new(*r, &sc, Some(&source.dir))
            .map(|p| comparisons_of(&p, robot, &sc, times, pre.coulomb_smoothing, settings)),
        Ok(AnyRobot::Four(r)) if N == 4 => Prepared::<4>::new(*r, &sc, Some(&source.dir))
            .map(|p| comparisons_of(&p, robot, &sc, times, pre.coulomb_smoothing, settings)),
        _ => return Vec::new(),
    };
    match prepared {
        Ok(c) => c,
        Err(e) => {
            eprintln!(
                "warning: no comparison with the simulated plant of {}: {e}",
                source.file.display()
            );
            Vec::new()
        }
    }
}

fn comparisons_of<const M: usize, const N: usize>(
    p: &Prepared<M>,
    robot: &Robot<N>,
    sc: &Scenario,
    times: &[f64],
    coulomb_smoothing: f64,
    settings: &Settings,
) -> Vec<Comparison> {
    let f = &sc.plant.friction;
    let mut out = vec![Comparison {
        label: "plant (equivalent)".into(),
        theta: p.plant.equivalent_theta().into(),
        viscous: vec![f.viscous; M],
        coulomb: vec![f.coulomb; M],
    }];
    if M != N || p.plant_unloaded.is_some() {
        // a payload that comes and goes has no single best fit
        return out;
    }
    let motion: Vec<(f64, Vector<N>, Vector<N>, Vector<N>, Vector<N>)> = times
        .iter()
        .map(|&t| {
            let r = p.table.sample((t * sc.control_rate).round().max(0.0) as usize);
            let v = |x: &Vector<M>| Vector::<N>::from_iterator(x.iter().copied());
            (t, v(&r.q), v(&r.qd), v(&r.qdd), v(&r.x))
        })
        .collect();
    let plant = match pkm_model::Plant::<N>::new(robot, &sc.plant.model()) {
        Ok(pl) => pl,
        Err(_) => return out,
    };
    let sig = plant_signals(&plant, &motion, coulomb_smoothing);
    if let Ok(best) = identify(robot, &sig, settings) {
        out.push(Comparison {
            label: "best fit to the plant".into(),
            theta: best.theta,
            viscous: best.viscous.unwrap_or_default(),
            coulomb: best.coulomb.unwrap_or_default(),
        });
    }
    out
}

fn identify_n<const N: usize>(
    robot: &Robot<N>,
    text: &str,
    origin: &str,
    pre: &Preprocessing,
    settings: &Settings,
    source: Option<&Source>,
    delay_note: &str,
    args: &IdentifyArgs,
) -> Result<(), CliError> {
    let log = parse_log::<N>(text, origin).map_err(input)?;
    let sig = preprocess(&log, pre).map_err(ident_err)?;
    let id = identify(robot, &sig, settings).map_err(ident_err)?;
    let ctx = ReportContext {
        log: origin.to_string(),
        robot: robot.name().to_string(),
        log_samples: log.len(),
        log_rate_hz: log.rate_hz(),
        log_span: [log.t[0], *log.t.last().expect("≥ 2 samples")],
        kept_samples: sig.len(),
        decimation: sig.decimation,
        preprocessing: pre.clone(),
        settings: settings.clone(),
        torque_delay_note: delay_note.to_string(),
        comparisons: source
            .map(|src| comparisons(robot, src, &sig.t, log.rate_hz(), pre, settings))
            .unwrap_or_default(),
    };
    let dir = match &args.out {
        Some(d) => d.clone(),
        None => new_run_dir(Path::new("runs"), "identify").map_err(crate::sim_err)?,
    };
    let _claim = claim_run_dir(&dir).map_err(crate::sim_err)?;
    let figures = if args.no_plots {
        Vec::new()
    } else {
        fit_plots(&dir, &id).map_err(crate::sim_err)?
    };
    let snippet = report::snippet_toml(&id, &ctx);
    write_atomic(&dir.join("identified.toml"), snippet.as_bytes()).map_err(crate::sim_err)?;
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "pkm_version": env!("CARGO_PKG_VERSION"),
        "context": ctx,
        "identification": id,
    }))
    .map_err(input)?;
    write_atomic(&dir.join("identification.json"), json.as_bytes()).map_err(crate::sim_err)?;
    let md = report::markdown(&id, &ctx, &figures);
    write_atomic(&dir.join("report.md"), md.as_bytes()).map_err(crate::sim_err)?;
    for u in &id.unidentifiable {
        eprintln!(
            "warning: not identifiable from this log: {} (kept at the nominal values along it)",
            u.describe()
        );
    }
    for w in id.physical_warnings() {
        eprintln!("warning: {w}");
    }
    for w in id.offset_warnings() {
        eprintln!("warning: {w}");
    }
    if !id.usable {
        eprintln!(
            "warning: Θ is not usable by a model-based law ({}): {} is commented out",
            id.unusable_because.join("; "),
            dir.join("identified.toml").display()
        );
    }
    if args.json {
        out!("{json}");
    } else {
        print_summary(&id, &ctx);
        if id.usable {
            out!("snippet: {}", dir.join("identified.toml").display());
        } else {
            out!(
                "snippet: {} (NOT USABLE, commented out: {})",
                dir.join("identified.toml").display(),
                id.unusable_because.join("; ")
            );
        }
        out!("report: {}", dir.join("report.md").display());
    }
    Ok(())
}

fn print_summary(id: &Identification, ctx: &ReportContext) {
    out!(
        "{}: {} samples at {:.1} Hz, {} kept ({:.1} Hz); condition number {:.2}",
        ctx.log,
        ctx.log_samples,
        ctx.log_rate_hz,
        ctx.kept_samples,
        ctx.log_rate_hz / ctx.decimation as f64,
        id.condition_number
    );
    for e in &id.estimates {
        let cmp: Vec<String> = ctx
            .comparisons
            .iter()
            .filter_map(|c| {
                c.value(&e.name).map(|v| {
                    format!(
                        "{} {} ({})",
                        c.label,
                        report::significant(v, 6),
                        report::deviation(e.value, v, &e.unit)
                    )
                })
            })
            .collect();
        out!(
            "  {:<9} = {:>12} ± {:<9} {}{}{}",
            e.name,
            report::significant(e.value, 6),
            if e.identifiable() {
                report::significant(e.std_error, 2)
            } else {
                "—".into()
            },
            e.unit,
            match &e.why_not {
                None => String::new(),
                Some(w) => format!(" (not determined: {w})"),
            },
            if cmp.is_empty() {
                String::new()
            } else {
                format!("  vs {}", cmp.join(", "))
            }
        );
    }
    let r = id.residual_autocorrelation;
    if r > 0.5 {
        out!(
            "residuals correlated from sample to sample (lag-one autocorrelation {r:.2}): the standard errors are optimistic, by about {:.1}×",
            ((1.0 + r) / (1.0 - r).max(1e-12)).sqrt()
        );
    }
    if let (Some(v), Some(vn)) = (&id.validation, &id.validation_nominal) {
        out!(
            "held-out torque RMSE: {:.4} N·m ({:.2} % of the RMS torque); nominal model: {:.4} N·m ({:.2} %)",
            v.rmse_all,
            v.relative_percent,
            vn.rmse_all,
            vn.relative_percent
        );
    }
}

fn fit_plots(dir: &Path, id: &Identification) -> Result<Vec<(String, String)>, pkm_sim::run::SimError> {
    let s = &id.series;
    let mut out = Vec::new();
    let mut failures = Vec::new();
    let (fit_t, val_t) = s.t.split_at(s.split);
    let panels: Vec<Panel> = (0..id.dof)
        .map(|i| {
            Panel::lines(
                format!("τ{} [N·m]", i + 1),
                vec![
                    ("measured", fit_t, s.measured[i][..s.split].to_vec()),
                    ("identified model", fit_t, s.identified[i][..s.split].to_vec()),
                ],
            )
        })
        .collect();
    save(
        dir,
        "fit",
        "Torques on the fitted samples: measured vs identified model",
        &panels,
        &mut out,
        &mut failures,
    );
    if !val_t.is_empty() {
        let panels: Vec<Panel> = (0..id.dof)
            .map(|i| {
                Panel::lines(
                    format!("τ{} [N·m]", i + 1),
                    vec![
                        ("measured", val_t, s.measured[i][s.split..].to_vec()),
                        ("identified model", val_t, s.identified[i][s.split..].to_vec()),
                        ("nominal model", val_t, s.nominal[i][s.split..].to_vec()),
                    ],
                )
            })
            .collect();
        save(
            dir,
            "prediction",
            "Torques on the held-out samples: measured vs predicted",
            &panels,
            &mut out,
            &mut failures,
        );
        let panels: Vec<Panel> = (0..id.dof)
            .map(|i| {
                Panel::lines(
                    format!("Δτ{} [N·m]", i + 1),
                    vec![
                        (
                            "identified model",
                            val_t,
                            (s.split..s.t.len())
                                .map(|k| s.measured[i][k] - s.identified[i][k])
                                .collect(),
                        ),
                        (
                            "nominal model",
                            val_t,
                            (s.split..s.t.len())
                                .map(|k| s.measured[i][k] - s.nominal[i][k])
                                .collect(),
                        ),
                    ],
                )
            })
            .collect();
        save(
            dir,
            "prediction-error",
            "Torque prediction errors on the held-out samples (measured − predicted)",
            &panels,
            &mut out,
            &mut failures,
        );
    }
    if !failures.is_empty() {
        return Err(pkm_sim::run::SimError::Write {
            failures,
            kept: Vec::new(),
        });
    }
    Ok(out)
}
