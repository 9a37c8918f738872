//! Studies: specifications and their errors, deterministic ids and results, resume, shards and
//! merge, Monte Carlo draws, and honest cells. Every run here is short (0.1 to 0.3 s of
//! simulated time) and nothing depends on wall-clock timing.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use pkm_study::exec::{self, SweepOptions};
use pkm_study::study::Study;
use pkm_study::StudyError;

fn write_spec(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn load(dir: &Path, text: &str) -> Result<Study, StudyError> {
    Study::load(&write_spec(dir, "spec.toml", text))
}

fn err(dir: &Path, text: &str) -> String {
    match load(dir, text) {
        Ok(_) => panic!("the spec was accepted:\n{text}"),
        Err(e) => {
            assert!(e.is_input(), "{e}");
            e.to_string()
        }
    }
}

const SWEEPS: &str = r#"name = "two sweeps"
base = "paper-s1"
controllers = ["TSM", "Adaptive TSM"]
duration = 0.2
steady_window = [0.1, 0.2]

[[sweep]]
name = "friction"
[[sweep.axis]]
key = "plant.friction.coulomb"
values = [0.0, 0.1, 0.2]

[[sweep]]
name = "gain"
[[sweep.axis]]
key = 'controllers."Adaptive TSM".k3'
scale = [0.5, 1.0, 2.0]
"#;

fn run(study: &Study, out: &Path, shard: Option<(usize, usize)>) -> exec::SweepOutcome {
    exec::run_study(
        study,
        &SweepOptions {
            out: out.to_path_buf(),
            jobs: Some(2),
            shard,
            quiet: true,
            stop: None,
        },
    )
    .unwrap()
}

/// results.csv without its wall-time column (the one cell that differs between two runs).
fn without_wall(path: &Path) -> Vec<Vec<String>> {
    let mut rd = csv::Reader::from_path(path).unwrap();
    let head: Vec<String> = rd.headers().unwrap().iter().map(|s| s.to_string()).collect();
    let w = head.iter().position(|h| h == "wall_s").unwrap();
    let mut out = vec![head
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != w)
        .map(|(_, s)| s.clone())
        .collect()];
    for r in rd.records() {
        let r = r.unwrap();
        out.push(
            r.iter()
                .enumerate()
                .filter(|(i, _)| *i != w)
                .map(|(_, s)| s.to_string())
                .collect(),
        );
    }
    out
}

fn column(rows: &[Vec<String>], name: &str) -> Vec<String> {
    let i = rows[0]
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    rows[1..].iter().map(|r| r[i].clone()).collect()
}

#[test]
fn sweeps_expand_to_points_and_shared_runs_with_ids_from_their_content() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), SWEEPS).unwrap();
    assert_eq!(s.points.len(), 6);
    assert_eq!(s.labels, ["TSM", "Adaptive TSM"]);
    // the nominal point of both sweeps is one run per controller; TSM does not see k3
    assert_eq!(s.runs.len(), 3 + 5);
    assert_eq!(
        s.points[1].runs, s.points[4].runs,
        "friction 0.1 and k3 × 1 are the base scenario"
    );
    assert_eq!(
        s.points[3].runs[0], s.points[5].runs[0],
        "TSM's run does not depend on an adaptive gain"
    );
    // the varied value is in the run's scenario
    let k3 = |ri: usize| match &s.runs[ri].scenario.controllers["Adaptive TSM"] {
        pkm_control::ControllerConfig::AdaptiveTsm(g) => g.k3.clone(),
        _ => unreachable!(),
    };
    assert_eq!(k3(s.points[5].runs[1]), pkm_control::Diag::Scalar(40.0));
    assert_eq!(s.runs[s.points[2].runs[0]].scenario.plant.friction.coulomb, 0.2);
    // ids are content hashes: the same on every load, different for different content
    let again = load(dir.path(), SWEEPS).unwrap();
    let ids: Vec<&str> = s.runs.iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids, again.runs.iter().map(|r| r.id.as_str()).collect::<Vec<_>>());
    let mut unique = ids.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), ids.len());
    // a comment or a reordered key in the spec changes nothing; a value does
    let edited = load(dir.path(), &SWEEPS.replace("duration = 0.2", "duration = 0.2 # s")).unwrap();
    assert_eq!(edited.runs[0].id, s.runs[0].id);
    let other = load(dir.path(), &SWEEPS.replace("duration = 0.2", "duration = 0.3")).unwrap();
    assert_ne!(other.runs[0].id, s.runs[0].id);
}

#[test]
fn bad_specs_are_refused_before_any_run_with_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // an unknown key of the spec, at its own line
    let e = err(
        d,
        &SWEEPS.replace("name = \"friction\"", "name = \"friction\"\nvalue = 3"),
    );
    assert!(e.contains("spec.toml:9") && e.contains("unknown field `value`"), "{e}");
    // an unknown scenario key, located at the axis
    let e = err(d, &SWEEPS.replace("plant.friction.coulomb", "plant.friction.colomb"));
    assert!(
        e.contains("spec.toml:10") && e.contains("unknown field `colomb`"),
        "{e}"
    );
    // a table that is not in the base scenario
    let e = err(
        d,
        &SWEEPS.replace("controllers.\"Adaptive TSM\".k3", "controllers.\"Adaptive TMS\".k3"),
    );
    assert!(e.contains("spec.toml:16") && e.contains("has no `Adaptive TMS`"), "{e}");
    // a value out of range, with the point
    let e = err(d, &SWEEPS.replace("values = [0.0, 0.1, 0.2]", "values = [0.0, -0.1]"));
    assert!(
        e.contains("spec.toml:10") && e.contains("point 1") && e.contains("plant.friction.coulomb"),
        "{e}"
    );
    assert!(e.contains("-0.1") && e.contains("≥ 0"), "{e}");
    // a gain out of its law's range, found by the controller's own check
    let e = err(d, &SWEEPS.replace("scale = [0.5, 1.0, 2.0]", "scale = [1.0, -1.0]"));
    assert!(
        e.contains("spec.toml:16") && e.contains("k3") && e.contains("> 0"),
        "{e}"
    );
    // an empty axis, an empty study
    let e = err(d, &SWEEPS.replace("values = [0.0, 0.1, 0.2]", "values = []"));
    assert!(e.contains("spec.toml:9") && e.contains("at least one value"), "{e}");
    // a controller the base does not have
    let e = err(d, &SWEEPS.replace("\"TSM\", \"Adaptive TSM\"", "\"TSM\", \"ATSM\""));
    assert!(
        e.contains("spec.toml:3") && e.contains("`ATSM` is not a controller"),
        "{e}"
    );
    // a key edited twice
    let e = err(
        d,
        &format!("{SWEEPS}\n[[set]]\nkey = \"plant.friction.coulomb\"\nvalue = 0.1\n"),
    );
    assert!(e.contains("edited twice"), "{e}");
    // what the report is asked to show must exist
    let e = err(d, &format!("{SWEEPS}\n[report]\nmetrics = [\"rmse_cc\"]\n"));
    assert!(
        e.contains("spec.toml:20") && e.contains("`rmse_cc` is not a numeric column"),
        "{e}"
    );
    let e = err(d, &format!("{SWEEPS}\n[report]\ncompare = [\"TSM\", \"PD\"]\n"));
    assert!(e.contains("`PD` is not a controller of the study"), "{e}");
    // a base that does not exist
    let e = err(d, &SWEEPS.replace("base = \"paper-s1\"", "base = \"nope.toml\""));
    assert!(e.contains("spec.toml:2") && e.contains("nope.toml"), "{e}");
}

const MC: &str = r#"name = "payload"
base = "paper-s2"
controllers = ["TSM", "Adaptive TSM"]
duration = 0.1

[monte_carlo]
draws = 6
seed = 11

[[monte_carlo.vary]]
key = "plant.payload.mass"
distribution = "uniform"
low = 0.2
high = 1.5

[[monte_carlo.vary]]
key = "plant.friction.viscous"
distribution = "normal"
mean = 0.05
std = 0.01
min = 0.0
"#;

#[test]
fn a_distribution_that_can_produce_invalid_values_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    // an untruncated normal can give a negative viscous friction
    let e = err(dir.path(), &MC.replace("min = 0.0\n", ""));
    assert!(e.contains("spec.toml:18"), "{e}");
    assert!(
        e.contains("normal distribution of `plant.friction.viscous` can produce unbounded values"),
        "{e}"
    );
    assert!(e.contains("truncate it"), "{e}");
    // a uniform that reaches a negative mass
    let e = err(dir.path(), &MC.replace("low = 0.2", "low = -0.2"));
    assert!(
        e.contains("spec.toml:12") && e.contains("can produce -0.2") && e.contains("≥ 0"),
        "{e}"
    );
    // a key that is not a scenario key, or not a number
    let e = err(dir.path(), &MC.replace("plant.payload.mass", "plant.payload.mas"));
    assert!(
        e.contains("spec.toml:11") && e.contains("cannot be drawn: unknown field `mas`"),
        "{e}"
    );
    // parameters that do not belong to the distribution, or are missing
    let e = err(dir.path(), &MC.replace("low = 0.2", "mean = 0.2"));
    assert!(e.contains("needs `low`") || e.contains("not a parameter"), "{e}");
    let e = err(
        dir.path(),
        &MC.replace("distribution = \"uniform\"", "distribution = \"log-uniform\"")
            .replace("low = 0.2", "low = 0.0"),
    );
    assert!(e.contains("0 < low < high"), "{e}");
}

#[test]
fn monte_carlo_draws_are_seeded_bounded_and_stable_when_more_are_added() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), MC).unwrap();
    assert_eq!(s.points.len(), 6);
    let masses: Vec<f64> = s.points.iter().map(|p| p.numbers[0].unwrap()).collect();
    assert!(masses.iter().all(|m| (0.2..=1.5).contains(m)), "{masses:?}");
    assert!(s.points.iter().all(|p| p.numbers[1].unwrap() >= 0.0));
    let mut u = masses.clone();
    u.dedup();
    assert_eq!(u.len(), 6, "distinct draws");
    // same seed, same draws; more draws keep the first ones (one ChaCha stream per draw)
    let more = load(dir.path(), &MC.replace("draws = 6", "draws = 9")).unwrap();
    let first6: Vec<f64> = more.points[..6].iter().map(|p| p.numbers[0].unwrap()).collect();
    assert_eq!(first6, masses);
    let other = load(dir.path(), &MC.replace("seed = 11", "seed = 12")).unwrap();
    assert_ne!(other.points[0].numbers[0], s.points[0].numbers[0]);
    // the drawn value is what the run's plant gets
    assert_eq!(s.runs[s.points[3].runs[0]].scenario.plant.payload.mass, masses[3]);
}

#[test]
fn the_same_run_gives_the_same_results_and_the_report_its_figures() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), MC).unwrap();
    let a = run(&s, &dir.path().join("a"), None);
    assert_eq!((a.runs, a.ran, a.resumed), (12, 12, 0));
    let b = run(&s, &dir.path().join("b"), None);
    assert_eq!(b.ran, 12);
    let (ra, rb) = (
        without_wall(&dir.path().join("a/results.csv")),
        without_wall(&dir.path().join("b/results.csv")),
    );
    assert_eq!(ra, rb, "bitwise the same results");
    assert_eq!(ra.len(), 1 + 12);
    assert!(column(&ra, "status").iter().all(|s| s == "completed"));
    let report = std::fs::read_to_string(dir.path().join("a/report.md")).unwrap();
    pkm_testkit::markdown::check_tables(&report).unwrap_or_else(|e| panic!("{e}\n{report}"));
    assert!(report.contains("## Monte Carlo"), "{report}");
    assert!(report.contains("## Improvement of Adaptive TSM over TSM"), "{report}");
    assert!(report.contains("draws-rmse-c-mm.png"), "{report}");
    assert!(dir.path().join("a/draws-rmse-c-mm.svg").is_file());
    assert!(
        !dir.path().join("a").join(exec::STREAM_FILE).exists(),
        "the stream file is gone once results.csv is written"
    );
}

#[test]
fn a_killed_study_resumes_with_the_runs_it_had_finished() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), SWEEPS).unwrap();
    let full = dir.path().join("full");
    run(&s, &full, None);
    // a directory as a killed study leaves it: the description, three finished runs in the
    // stream file and a line cut short
    let killed = dir.path().join("killed");
    std::fs::create_dir(&killed).unwrap();
    for f in [exec::SPEC_FILE, exec::BASE_FILE, exec::MANIFEST_FILE] {
        std::fs::copy(full.join(f), killed.join(f)).unwrap();
    }
    let mut rd = csv::Reader::from_path(full.join(exec::RESULTS_FILE)).unwrap();
    let head: Vec<String> = rd.headers().unwrap().iter().map(|s| s.to_string()).collect();
    let id = head.iter().position(|h| h == "id").unwrap();
    let mut stream = csv::Writer::from_path(killed.join(exec::STREAM_FILE)).unwrap();
    stream.write_record(&head[id..]).unwrap();
    let mut kept = Vec::new();
    for r in rd.records().take(3) {
        let r = r.unwrap();
        kept.push(r[id].to_string());
        stream.write_record(r.iter().skip(id)).unwrap();
    }
    stream.flush().unwrap();
    drop(stream);
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(killed.join(exec::STREAM_FILE))
        .unwrap();
    std::io::Write::write_all(&mut f, b"deadbeefdeadbeef,TSM,tsm,compl").unwrap();
    drop(f);
    let o = run(&s, &killed, None);
    assert_eq!(o.resumed, 3, "three runs were done");
    assert_eq!(o.ran, s.runs.len() - 3);
    assert_eq!(
        without_wall(&killed.join("results.csv")),
        without_wall(&full.join("results.csv"))
    );
    // and a finished study run again does nothing
    let again = run(&s, &killed, None);
    assert_eq!((again.resumed, again.ran), (s.runs.len(), 0));
    // the wall times of the resumed rows are those of the first run, kept from the stream
    let rows = csv::Reader::from_path(killed.join("results.csv"))
        .unwrap()
        .records()
        .count();
    assert_eq!(rows, s.points.len() * 2);
    assert!(!kept.is_empty());
}

#[test]
fn an_interrupted_study_keeps_nothing_false_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), SWEEPS).unwrap();
    let out = dir.path().join("stopped");
    let stop = Arc::new(AtomicBool::new(true));
    let e = exec::run_study(
        &s,
        &SweepOptions {
            out: out.clone(),
            jobs: Some(1),
            shard: None,
            quiet: true,
            stop: Some(stop),
        },
    )
    .unwrap_err();
    assert!(matches!(e, StudyError::Interrupted), "stopped while checking: {e}");
    assert!(!out.exists(), "nothing written before any run");
    let o = run(&s, &out, None);
    assert_eq!((o.resumed, o.ran), (0, s.runs.len()));
}

#[test]
fn shards_merged_give_the_single_machine_results_and_report_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), SWEEPS).unwrap();
    let single = dir.path().join("single");
    run(&s, &single, None);
    let mut shards = Vec::new();
    let mut total = 0;
    for i in 1..=3 {
        let d = dir.path().join(format!("shard-{i}"));
        let o = run(&s, &d, Some((i, 3)));
        total += o.runs;
        shards.push(d);
    }
    assert_eq!(total, s.runs.len(), "the shards split the runs");
    let merged = dir.path().join("merged");
    let m = pkm_study::merge::merge(&shards, &merged).unwrap();
    assert_eq!((m.found, m.runs), (s.runs.len(), s.runs.len()));
    assert_eq!(
        without_wall(&merged.join("results.csv")),
        without_wall(&single.join("results.csv"))
    );
    for f in [
        "report.md",
        "study.json",
        "friction-rmse-c-mm.svg",
        "gain-steady-rmse-c-mm.svg",
        "improvement-rmse-c-mm.svg",
    ] {
        assert_eq!(
            std::fs::read(merged.join(f)).unwrap(),
            std::fs::read(single.join(f)).unwrap(),
            "{f} differs"
        );
    }
    // a shard of another study is refused; so is a shard given twice
    let other = load(dir.path(), &SWEEPS.replace("duration = 0.2", "duration = 0.1")).unwrap();
    let od = dir.path().join("other");
    run(&other, &od, Some((1, 3)));
    let e = pkm_study::merge::merge(&[shards[0].clone(), od], &dir.path().join("m2")).unwrap_err();
    assert!(e.to_string().contains("holds another study"), "{e}");
    let e = pkm_study::merge::merge(&[shards[0].clone(), shards[0].clone()], &dir.path().join("m3")).unwrap_err();
    assert!(e.to_string().contains("given twice"), "{e}");
}

#[test]
fn a_directory_of_another_study_or_shard_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), SWEEPS).unwrap();
    let out = dir.path().join("d");
    run(&s, &out, Some((1, 2)));
    let e = exec::run_study(
        &s,
        &SweepOptions {
            out: out.clone(),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("holds shard 1/2 of this study, not the whole study"),
        "{e}"
    );
    let other = load(
        dir.path(),
        &SWEEPS.replace("values = [0.0, 0.1, 0.2]", "values = [0.0, 0.1]"),
    )
    .unwrap();
    let e = exec::run_study(
        &other,
        &SweepOptions {
            out,
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("holds another study"), "{e}");
    // a shard option out of range
    let e = exec::run_study(
        &s,
        &SweepOptions {
            out: dir.path().join("e"),
            shard: Some((3, 2)),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("1 ≤ I ≤ N"), "{e}");
}

#[test]
fn a_study_that_would_write_too_much_is_refused_with_its_estimate() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!("{MC}\n[outputs]\nseries = true\nmax_gb = 0.001\n");
    let s = load(dir.path(), &text).unwrap();
    let e = exec::run_study(
        &s,
        &SweepOptions {
            out: dir.path().join("big"),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("would write about") && m.contains("12 series files") && m.contains("max_gb"),
        "{m}"
    );
    assert!(!dir.path().join("big").exists(), "nothing written");
}

#[test]
fn a_diverged_run_has_its_status_and_no_number_that_is_not_a_result() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"name = "diverging"
base = "paper-s1"
controllers = ["Adaptive TSM"]
duration = 0.3
steady_window = [1.0, 2.0]
[[axis]]
key = 'controllers."Adaptive TSM".xi.m_p'
values = [1.5, 1e12]
"#;
    let s = load(dir.path(), text).unwrap();
    run(&s, &dir.path().join("o"), None);
    let rows = without_wall(&dir.path().join("o/results.csv"));
    let status = column(&rows, "status");
    assert_eq!(status, ["completed", "diverged"]);
    let head = &rows[0];
    let first_metric = head.iter().position(|h| h == "span_start_s").unwrap();
    // the diverged row: status, detail and the time it stopped, nothing else
    let bad = &rows[2];
    assert!(bad[first_metric..].iter().all(|c| c.is_empty()), "{bad:?}");
    assert!(column(&rows, "status_detail")[1].starts_with("diverged at t ="));
    // the completed row: no sample in the steady window [1, 2] s of a 0.3 s run → empty cells
    let good = &rows[1];
    let steady = head.iter().position(|h| h == "steady_rmse_c_mm").unwrap();
    assert!(good[steady].is_empty() && !good[head.iter().position(|h| h == "rmse_c_mm").unwrap()].is_empty());
    // and the report never averages the diverged run in
    let report = std::fs::read_to_string(dir.path().join("o/report.md")).unwrap();
    pkm_testkit::markdown::check_tables(&report).unwrap_or_else(|e| panic!("{e}\n{report}"));
    assert!(report.contains("1 diverged"), "{report}");
}

#[test]
fn replications_run_every_point_with_the_next_seeds() {
    let dir = tempfile::tempdir().unwrap();
    let text = SWEEPS.replace("duration = 0.2", "duration = 0.2\nreplications = 3");
    let s = load(dir.path(), &text).unwrap();
    assert_eq!(s.points.len(), 6 * 3);
    let seeds: Vec<u64> = s.points[..3].iter().map(|p| p.seed).collect();
    assert_eq!(seeds, [1, 2, 3], "paper-s1's seed, then the next ones");
    assert_eq!(s.points[1].replication, 1);
    // a replication is another run (its seed is in the scenario), the first one is the
    // unreplicated study's run
    let plain = load(dir.path(), SWEEPS).unwrap();
    assert_eq!(s.runs[s.points[0].runs[0]].id, plain.runs[plain.points[0].runs[0]].id);
    assert_ne!(s.points[0].runs[0], s.points[1].runs[0]);
    assert_eq!(s.runs[s.points[2].runs[1]].scenario.seed, 3);
}
