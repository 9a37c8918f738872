//! Tuning where the answer is known: a one-gain problem whose best point a fine sweep finds.
//! PD's `kp` trades the joint error (falls with kp) against the torque total variation (grows
//! with kp); with quantization off both are smooth, so the weighted sum has one interior
//! minimum.

use std::path::Path;

use pkm_study::exec::{self, SweepOptions};
use pkm_study::study::Study;
use pkm_study::tune::{TuneOptions, Tuning, TUNED_FILE};

const BASE: &str = r#"name = "pd-kp"
base = "paper-s1"
controllers = ["PD"]
duration = 0.2

[[set]]
key = "sensors.quantize"
value = false
"#;

const TUNE: &str = r#"
[tune]
controller = "PD"
objective = [{ metric = "rmse_q_deg", weight = 1.0 }, { metric = "torque_tv_Nm", weight = 0.01 }]
budget = 60
tolerance = 1e-6

[[tune.gain]]
key = "kp"
low = 1000.0
high = 100000.0
"#;

fn objective(rmse_q: f64, tv: f64) -> f64 {
    rmse_q + 0.01 * tv
}

fn load(dir: &Path, name: &str, text: &str) -> Study {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    Study::load(&p).unwrap()
}

#[test]
fn the_tuned_gain_of_a_one_gain_problem_agrees_with_the_best_point_of_a_fine_sweep() {
    let dir = tempfile::tempdir().unwrap();
    // the fine sweep: 41 log-spaced values over the tuning range
    let sweep = format!(
        "{BASE}\n[[axis]]\nkey = \"controllers.PD.kp\"\nrange = {{ from = 1000.0, to = 100000.0, steps = 41, log = true }}\n"
    );
    let s = load(dir.path(), "sweep.toml", &sweep);
    let out = dir.path().join("sweep");
    exec::run_study(
        &s,
        &SweepOptions {
            out: out.clone(),
            jobs: Some(2),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap();
    let mut rd = csv::Reader::from_path(out.join("results.csv")).unwrap();
    let head: Vec<String> = rd.headers().unwrap().iter().map(|s| s.to_string()).collect();
    let col = |n: &str| head.iter().position(|h| h == n).unwrap();
    let (ck, cq, ct) = (col("controllers.PD.kp"), col("rmse_q_deg"), col("torque_tv_Nm"));
    let pts: Vec<(f64, f64)> = rd
        .records()
        .map(|r| {
            let r = r.unwrap();
            let f = |i: usize| r[i].parse::<f64>().unwrap();
            (f(ck), objective(f(cq), f(ct)))
        })
        .collect();
    assert_eq!(pts.len(), 41);
    let (best_i, &(best_kp, best_j)) = pts.iter().enumerate().min_by(|a, b| a.1 .1.total_cmp(&b.1 .1)).unwrap();
    // an interior minimum: the problem is a real trade-off
    assert!(best_i > 2 && best_i < 38, "minimum at the edge: {pts:?}");

    // the tuning, from the base scenario's kp (2000)
    let t = load(dir.path(), "tune.toml", &format!("{BASE}{TUNE}"));
    let problem = Tuning::new(&t).unwrap();
    let tuned_dir = dir.path().join("tuned");
    let o = problem
        .run(&TuneOptions {
            out: tuned_dir.clone(),
            jobs: Some(2),
            quiet: true,
            stop: None,
        })
        .unwrap();
    assert!(!o.interrupted);
    assert!(o.evaluations <= 60);
    let kp = o.best[0];
    // within one step of the sweep (a factor 10^(2/40)) of its best point, and at least as good
    let step = 10f64.powf(2.0 / 40.0);
    assert!(
        kp / best_kp < step * step && best_kp / kp < step * step,
        "tuned kp {kp}, sweep best {best_kp}"
    );
    assert!(
        o.best_cost <= best_j * (1.0 + 1e-3),
        "tuned {} vs sweep best {best_j}",
        o.best_cost
    );
    // its outputs: the tuned scenario runs, with the tuned gain and the file's comments kept
    let tuned = std::fs::read_to_string(tuned_dir.join(TUNED_FILE)).unwrap();
    assert!(tuned.starts_with("# Tuned by `pkm tune"), "{tuned}");
    assert!(
        tuned.contains("# Scenario 1 of the paper"),
        "the base's comments are kept"
    );
    // and it says under which settings the tuned objective holds (the study's, not its own)
    assert!(
        tuned.contains("duration = 0.2") && tuned.contains("sensors.quantize = false"),
        "{tuned}"
    );
    assert!(tuned.contains("does not carry those settings"), "{tuned}");
    assert!(!tuned_dir.join(exec::LOCK_FILE).exists(), "the lock's file is gone");
    let sc = pkm_sim::scenario::load_str(&tuned, "tuned.toml").unwrap();
    match &sc.controllers["PD"] {
        pkm_control::ControllerConfig::Pd(g) => assert_eq!(g.kp, pkm_control::Diag::Scalar(kp)),
        other => panic!("{other:?}"),
    }
    assert_eq!(sc.name, "paper-s1-tuned");
    let report = std::fs::read_to_string(tuned_dir.join("report.md")).unwrap();
    pkm_testkit::markdown::check_tables(&report).unwrap_or_else(|e| panic!("{e}\n{report}"));
    assert!(
        report.contains("| `controllers.PD.kp` | [1000, 1.000e5] | 2000 |"),
        "{report}"
    );
    assert!(tuned_dir.join("convergence.svg").is_file() && tuned_dir.join("evaluations.csv").is_file());
    let evals = csv::Reader::from_path(tuned_dir.join("evaluations.csv"))
        .unwrap()
        .records()
        .count();
    assert_eq!(evals, o.evaluations);
}

#[test]
fn bad_tuning_specs_are_refused_with_their_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = |from: &str, to: &str| {
        let t = load(dir.path(), "t.toml", &format!("{BASE}{TUNE}").replace(from, to));
        match Tuning::new(&t) {
            Ok(_) => panic!("accepted: {to}"),
            Err(e) => e.to_string(),
        }
    };
    let e = bad("budget = 60", "budget = 2");
    assert!(e.contains("t.toml:13") && e.contains("at least 3"), "{e}");
    let e = bad("\"rmse_q_deg\"", "\"rmse_q\"");
    assert!(e.contains("t.toml:12") && e.contains("`rmse_q`"), "{e}");
    let e = bad("controller = \"PD\"", "controller = \"PID\"");
    assert!(
        e.contains("t.toml:11") && e.contains("not a controller of the study"),
        "{e}"
    );
    let e = bad("low = 1000.0", "low = 5000.0");
    assert!(
        e.contains("t.toml:18") && e.contains("the start 2000 is outside"),
        "{e}"
    );
    let e = bad("key = \"kp\"", "key = \"kq\"");
    assert!(e.contains("kq") && e.contains("give `start`"), "{e}");
}

#[test]
fn a_tuning_refuses_what_it_would_ignore_and_cites_lines_the_spec_has() {
    let dir = tempfile::tempdir().unwrap();
    let spec = format!("{BASE}{TUNE}");
    let refuse = |text: &str| {
        let p = dir.path().join("t.toml");
        std::fs::write(&p, text).unwrap();
        let e = match Study::load(&p).and_then(|s| Tuning::new(&s).map(|_| ())) {
            Ok(()) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        };
        // every line cited is a line of the file
        let lines = text.lines().count();
        let cited: usize = e
            .strip_prefix(&format!("{}:", p.display()))
            .and_then(|r| r.split(':').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no line: {e}"));
        assert!(cited >= 1 && cited <= lines, "line {cited} of {lines}: {e}");
        (cited, e)
    };
    // a constraint with max ≤ 0 would have no effect
    for max in ["0.0", "-1.0"] {
        let (line, e) = refuse(&format!(
            "{spec}\n[[tune.constraint]]\nmetric = \"torque_share\"\nmax = {max}\n"
        ));
        assert!(e.contains("must be > 0"), "{e}");
        assert_eq!(line, spec.lines().count() + 4, "{e}");
    }
    // a [[set]] of the tuned gain, an axis on it, a draw of it
    let (line, e) = refuse(&spec.replace(
        "[[set]]",
        "[[set]]\nkey = \"controllers.PD.kp\"\nvalue = 5000.0\n\n[[set]]",
    ));
    assert!(e.contains("set by [[set]] `controllers.PD.kp` (line 7)"), "{e}");
    assert_eq!(line, 21, "at the gain: {e}");
    let (_, e) = refuse(&format!(
        "{spec}\n[[axis]]\nkey = \"controllers.PD.kp\"\nvalues = [2000.0, 3000.0]\n"
    ));
    assert!(e.contains("varied by the axis `controllers.PD.kp`"), "{e}");
    let (_, e) = refuse(&format!(
        "{spec}\n[monte_carlo]\ndraws = 2\nseed = 1\n[[monte_carlo.vary]]\nkey = \"controllers.PD.kp\"\ndistribution = \"uniform\"\nlow = 1000.0\nhigh = 3000.0\n"
    ));
    assert!(e.contains("drawn by [[monte_carlo.vary]]"), "{e}");
    // a bound the scenario refuses: located at the gain, not at a line of the generated scenario
    let text = spec.replace("low = 1000.0", "low = -5.0\nlog = false");
    let p = dir.path().join("neg.toml");
    std::fs::write(&p, &text).unwrap();
    let t = Study::load(&p).unwrap();
    let e = Tuning::new(&t)
        .unwrap()
        .run(&TuneOptions {
            out: dir.path().join("neg"),
            jobs: Some(1),
            quiet: true,
            stop: None,
        })
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with(&format!(
            "{}:16: gains [-5.0]: invalid value for `controllers.PD.kp`",
            p.display()
        )),
        "{e}"
    );
    assert!(!dir.path().join("neg").exists());
}

#[test]
fn a_directory_left_by_a_killed_tuning_is_taken_again_and_a_live_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let t = load(
        dir.path(),
        "tune.toml",
        &format!("{BASE}{TUNE}").replace("budget = 60", "budget = 3"),
    );
    let problem = Tuning::new(&t).unwrap();
    let out = dir.path().join("out");
    // what `kill -9` leaves: the lock's file, no longer locked by anyone
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join(exec::LOCK_FILE), "").unwrap();
    let opts = TuneOptions {
        out: out.clone(),
        jobs: Some(2),
        quiet: true,
        stop: None,
    };
    problem.run(&opts).unwrap();
    assert!(out.join(TUNED_FILE).is_file());
    // a directory a live writer holds is refused, in words
    let busy = dir.path().join("busy");
    let _held = pkm_study::files::lock_dir(&busy).unwrap();
    let e = problem
        .run(&TuneOptions {
            out: busy.clone(),
            ..opts.clone()
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("another tuning or study is writing"), "{e}");
    // a finished tuning is never written over
    let e = problem.run(&opts).unwrap_err().to_string();
    assert!(e.contains("not empty"), "{e}");
    // the default directory does not repeat `tune-`
    assert_eq!(pkm_study::tune::default_dir_stem(&t), "tune-pd-kp");
    let named = load(
        dir.path(),
        "tune2.toml",
        &format!("{BASE}{TUNE}").replace("name = \"pd-kp\"", "name = \"tune-pd-kp\""),
    );
    assert_eq!(pkm_study::tune::default_dir_stem(&named), "tune-pd-kp");
}
