//! Running whole scenarios: every (scenario, controller) pair in parallel on a rayon pool,
//! with one progress bar per run, then the outputs of [`crate::output`].

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use pkm_control::ControllerConfig;
use pkm_model::AnyRobot;
use rayon::prelude::*;

use crate::metrics::improvement;
use crate::output;
use crate::run::{load_robot, Prepared, RunResult, SimError};
use crate::scenario::Scenario;

enum AnyPrepared {
    Three(Box<Prepared<3>>),
    Four(Box<Prepared<4>>),
}

impl AnyPrepared {
    fn run(
        &self,
        label: &str,
        c: &ControllerConfig,
        series: Option<&Path>,
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<RunResult, SimError> {
        match self {
            AnyPrepared::Three(p) => p.run(label, c, series, progress),
            AnyPrepared::Four(p) => p.run(label, c, series, progress),
        }
    }
}

/// The results of one scenario.
#[derive(Debug)]
pub struct ScenarioReport {
    /// The resolved scenario.
    pub scenario: Scenario,
    /// Its run directory.
    pub dir: PathBuf,
    /// One result per controller, in the scenario's order.
    pub results: Vec<RunResult>,
    /// Number of degrees of freedom of the robot.
    pub dof: usize,
}

impl ScenarioReport {
    /// True if every run completed.
    pub fn all_completed(&self) -> bool {
        self.results.iter().all(|r| r.status.is_completed())
    }

    fn find(&self, law: &str) -> Option<&RunResult> {
        self.results.iter().find(|r| r.law == law)
    }

    /// The tables in the paper's layout (TSM, adaptive TSM, improvement), then every
    /// controller as extra rows, in Markdown.
    pub fn tables_markdown(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "### {} — {}\n\n",
            self.scenario.name, self.scenario.description
        ));
        type Getter = fn(&crate::metrics::Metrics) -> f64;
        let rows: [(&str, Getter, &str); 4] = [
            ("RMSE_c [mm]", |m| m.rmse_c_mm, "{:.4}"),
            ("RMSE_r [deg]", |m| m.rmse_r_deg, "{:.4}"),
            ("RMSE_q [deg]", |m| m.rmse_q_deg, "{:.4}"),
            ("E_τ [N·m]", |m| m.e_tau, "{:.4e}"),
        ];
        let fmt = |v: f64, f: &str| {
            if f == "{:.4e}" {
                format!("{v:.4e}")
            } else {
                format!("{v:.4}")
            }
        };
        if let (Some(a), Some(b)) = (self.find("tsm"), self.find("adaptive-tsm")) {
            let whole = self
                .scenario
                .metrics
                .window
                .map(|[x, y]| format!("[{x}, {y}] s"))
                .unwrap_or_else(|| format!("the whole run, [0, {}] s", self.scenario.duration));
            let mut windows = vec![(format!("Over {whole} (the paper's tables):"), &a.metrics, &b.metrics)];
            if let (Some(sa), Some(sb), Some([x, y])) = (&a.steady, &b.steady, self.scenario.metrics.steady_window) {
                windows.push((format!("Over [{x}, {y}] s, after the adaptation transient:"), sa, sb));
            }
            for (title, ma, mb) in windows {
                s.push_str(&format!(
                    "{title}\n\n| | {} | {} | Improvement |\n|---|---|---|---|\n",
                    a.label, b.label
                ));
                for (name, get, f) in rows.iter() {
                    if self.dof == 3 && name.starts_with("RMSE_r") {
                        continue;
                    }
                    let (x, y) = (get(ma), get(mb));
                    s.push_str(&format!(
                        "| {name} | {} | {} | {:.2} % |\n",
                        fmt(x, f),
                        fmt(y, f),
                        improvement(x, y)
                    ));
                }
                s.push('\n');
            }
        }
        s.push_str("All controllers (Cartesian errors from the forward model of the measured joints; \"true\" from the simulated state):\n\n");
        s.push_str("| controller | status | RMSE_c [mm] | RMSE_r [deg] | RMSE_q [deg] | E_τ [N·m] | RMSE_c true [mm] | max e_c [mm] | max |τ| [N·m] | torque TV [N·m] |\n|---|---|---|---|---|---|---|---|---|---|\n");
        for r in &self.results {
            let m = &r.metrics;
            s.push_str(&format!(
                "| {} (`{}`) | {} | {:.4} | {:.4} | {:.4} | {:.4e} | {:.4} | {:.4} | {:.3} | {:.4e} |\n",
                r.label,
                r.law,
                if r.status.is_completed() {
                    "completed".to_string()
                } else {
                    r.status.describe()
                },
                m.rmse_c_mm,
                m.rmse_r_deg,
                m.rmse_q_deg,
                m.e_tau,
                m.rmse_c_true_mm,
                m.max_c_mm,
                m.max_tau,
                m.torque_tv
            ));
        }
        s.push('\n');
        for r in &self.results {
            if let (Some(fin), Some(settle)) = (&r.metrics.theta_final, &r.metrics.theta_settle_s) {
                let parts: Vec<String> = (0..4)
                    .filter_map(|j| {
                        settle[j].map(|t| {
                            format!(
                                "{} → {:.5} (within 5 % from t = {:.1} s)",
                                pkm_model::PARAM_NAMES[j],
                                fin[j],
                                t
                            )
                        })
                    })
                    .collect();
                s.push_str(&format!("- {} estimates: {}\n", r.label, parts.join("; ")));
            }
        }
        s
    }
}

/// Options of a batch of scenario runs.
pub struct RunOptions {
    /// Only these controller labels or law names (all if empty).
    pub controllers: Vec<String>,
    /// Override of the duration (s).
    pub duration: Option<f64>,
    /// Hide progress bars.
    pub quiet: bool,
}

fn prepare(sc: &Scenario, base: Option<&Path>) -> Result<(AnyPrepared, usize), SimError> {
    Ok(match load_robot(sc, base)? {
        AnyRobot::Three(r) => (AnyPrepared::Three(Box::new(Prepared::new(*r, sc, base)?)), 3),
        AnyRobot::Four(r) => (AnyPrepared::Four(Box::new(Prepared::new(*r, sc, base)?)), 4),
    })
}

/// Runs one scenario into `out` (a fresh directory).
pub fn run_scenario(
    sc: &Scenario,
    base: Option<&Path>,
    controllers: Option<&[String]>,
    out: &Path,
    quiet: bool,
) -> Result<ScenarioReport, SimError> {
    let opts = RunOptions {
        controllers: controllers.map(|c| c.to_vec()).unwrap_or_default(),
        duration: None,
        quiet,
    };
    let mut v = run_scenarios(&[(sc.clone(), base.map(|b| b.to_path_buf()), out.to_path_buf())], &opts)?;
    Ok(v.remove(0))
}

/// Runs several scenarios, all their controllers sharing one parallel pool, and writes each
/// scenario's outputs into its directory.
pub fn run_scenarios(
    items: &[(Scenario, Option<PathBuf>, PathBuf)],
    opts: &RunOptions,
) -> Result<Vec<ScenarioReport>, SimError> {
    let mut prepared = Vec::new();
    for (sc, base, dir) in items {
        let mut sc = sc.clone();
        if let Some(d) = opts.duration {
            sc.duration = d;
            sc.validate()
                .map_err(|e| SimError::Other(format!("--duration: {} (allowed: {})", e.value, e.allowed)))?;
        }
        if !opts.controllers.is_empty() {
            let wanted: Vec<&String> = opts.controllers.iter().collect();
            for w in &wanted {
                if !sc.controllers.iter().any(|(l, c)| l == *w || c.law() == w.as_str()) {
                    let known: Vec<String> = sc
                        .controllers
                        .iter()
                        .map(|(l, c)| format!("{l} ({})", c.law()))
                        .collect();
                    return Err(SimError::Other(format!(
                        "--controller {w}: not in scenario {} (it has: {})",
                        sc.name,
                        known.join(", ")
                    )));
                }
            }
            sc.controllers
                .retain(|l, c| wanted.iter().any(|w| *w == l || w.as_str() == c.law()));
        }
        output::create_run_dir(dir)?;
        let (p, dof) = prepare(&sc, base.as_deref())?;
        prepared.push((sc, p, dir.clone(), dof));
    }
    let mp = MultiProgress::with_draw_target(if opts.quiet {
        ProgressDrawTarget::hidden()
    } else {
        ProgressDrawTarget::stderr()
    });
    let style = ProgressStyle::with_template("{prefix:<34} [{bar:30}] {percent:>3}% {elapsed_precise} ETA {eta}")
        .expect("template")
        .progress_chars("=> ");
    let mut jobs = Vec::new();
    for (si, (sc, _, dir, _)) in prepared.iter().enumerate() {
        for (label, c) in &sc.controllers {
            let pb = mp.add(ProgressBar::new(sc.steps() as u64));
            pb.set_style(style.clone());
            pb.set_prefix(format!("{} / {}", sc.name, label));
            let series = if sc.outputs.csv {
                Some(dir.join(format!("series-{}.csv", output::slug(label))))
            } else {
                None
            };
            jobs.push((si, label.clone(), c.clone(), series, pb));
        }
    }
    type Done = (usize, usize, Result<RunResult, SimError>);
    let results: Mutex<Vec<Done>> = Mutex::new(Vec::new());
    jobs.par_iter()
        .enumerate()
        .for_each(|(ji, (si, label, c, series, pb))| {
            let prog = |k: u64| pb.set_position(k);
            let r = prepared[*si].1.run(label, c, series.as_deref(), &prog);
            pb.finish();
            results.lock().expect("no poisoning").push((*si, ji, r));
        });
    let mut results = results.into_inner().expect("no poisoning");
    results.sort_by_key(|(si, ji, _)| (*si, *ji));
    let mut reports: Vec<ScenarioReport> = prepared
        .iter()
        .map(|(sc, _, dir, dof)| ScenarioReport {
            scenario: sc.clone(),
            dir: dir.clone(),
            results: Vec::new(),
            dof: *dof,
        })
        .collect();
    for (si, _, r) in results {
        reports[si].results.push(r?);
    }
    for rep in &reports {
        output::write_scenario_outputs(rep)?;
    }
    Ok(reports)
}
