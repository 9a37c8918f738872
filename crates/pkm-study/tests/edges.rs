//! The edges of studies: merging into an earlier merge, a full disk, huge studies, `--jobs`,
//! `--check` against the run's limits, interruption while checking, and what the report shows.
//! Every run here is short (0.1 s of simulated time) and nothing depends on wall-clock timing.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use pkm_study::exec::{self, SweepOptions};
use pkm_study::study::Study;
use pkm_study::StudyError;

fn load(dir: &Path, name: &str, text: &str) -> Result<Study, StudyError> {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    Study::load(&p)
}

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

/// The run ids of a results.csv.
fn ids(path: &Path) -> BTreeSet<String> {
    let mut rd = csv::Reader::from_path(path).unwrap();
    let id = rd.headers().unwrap().iter().position(|h| h == "id").unwrap();
    rd.records().map(|r| r.unwrap()[id].to_string()).collect()
}

fn rows(path: &Path) -> usize {
    csv::Reader::from_path(path).unwrap().records().count()
}

/// Ten runs of one controller, with a summary per run.
const TEN: &str = r#"name = "ten"
base = "paper-s1"
controllers = ["PD"]
duration = 0.1

[[axis]]
key = "plant.friction.coulomb"
range = { from = 0.0, to = 0.09, steps = 10 }

[outputs]
summary = true
"#;

fn summaries(dir: &Path) -> BTreeSet<String> {
    match std::fs::read_dir(dir.join("runs")) {
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().to_string())
            .filter(|n| n.ends_with(".json"))
            .map(|n| n.trim_end_matches(".json").to_string())
            .collect(),
        Err(_) => BTreeSet::new(),
    }
}

#[test]
fn merging_into_an_earlier_merge_keeps_every_run_and_its_summary() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), "ten.toml", TEN).unwrap();
    assert_eq!(s.runs.len(), 10);
    let all: BTreeSet<String> = s.runs.iter().map(|r| r.id.clone()).collect();
    let shards: Vec<PathBuf> = (1..=3)
        .map(|i| {
            let d = dir.path().join(format!("s{i}"));
            run(&s, &d, Some((i, 3)));
            d
        })
        .collect();
    let m = dir.path().join("M");
    let o = pkm_study::merge::merge(&shards[..2], &m).unwrap();
    assert_eq!((o.found, o.runs, o.without_files), (7, 10, 0));
    assert_eq!(rows(&m.join("results.csv")), 7);
    assert_eq!(summaries(&m).len(), 7, "the merge carries the per-run summaries");
    // the third shard into the earlier merge: all ten
    let o = pkm_study::merge::merge(&shards[2..], &m).unwrap();
    assert_eq!((o.found, o.runs), (10, 10));
    assert_eq!(ids(&m.join("results.csv")), all);
    assert_eq!(summaries(&m), all);

    // a merge of two shards, resumed to the whole study, then merged again with the same shards
    let m2 = dir.path().join("M2");
    pkm_study::merge::merge(&shards[..2], &m2).unwrap();
    let o = run(&s, &m2, None);
    assert_eq!((o.resumed, o.ran), (7, 3));
    let o = pkm_study::merge::merge(&shards[..2], &m2).unwrap();
    assert_eq!(o.found, 10, "the runs done in the merged directory are kept");
    assert_eq!(ids(&m2.join("results.csv")), all);
    assert_eq!(summaries(&m2), all);

    // a merged directory missing a summary: its resume runs that run again and writes it
    let gone = s.runs[4].id.clone();
    std::fs::remove_file(m2.join("runs").join(format!("{gone}.json"))).unwrap();
    let o = run(&s, &m2, None);
    assert_eq!((o.resumed, o.ran), (9, 1));
    assert!(m2.join("runs").join(format!("{gone}.json")).is_file());
    // and a merge from directories that lack a run's files says so
    std::fs::remove_file(shards[0].join("runs").join(format!("{}.json", s.runs[0].id))).unwrap();
    let o = pkm_study::merge::merge(&shards, &dir.path().join("M3")).unwrap();
    assert_eq!((o.found, o.without_files), (10, 1));
}

/// Unmounts a tmpfs when dropped (also when the test fails).
struct Mount(PathBuf);

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

fn mount_tmpfs(at: &Path, size: &str) -> Result<Mount, String> {
    let uid = std::process::Command::new("id")
        .arg("-u")
        .output()
        .map_err(|e| format!("cannot run id: {e}"))?;
    if String::from_utf8_lossy(&uid.stdout).trim() != "0" {
        return Err("not running as root".into());
    }
    let st = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
        .arg(at)
        .status()
        .map_err(|e| format!("cannot run mount: {e}"))?;
    if !st.success() {
        return Err(format!("mount -t tmpfs failed ({st})"));
    }
    Ok(Mount(at.to_path_buf()))
}

#[test]
fn a_full_disk_leaves_no_run_done_without_its_files_and_the_resume_redoes_them() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(
        dir.path(),
        "full.toml",
        &TEN.replace("summary = true", "summary = true\nseries = true"),
    )
    .unwrap();
    let disk = dir.path().join("disk");
    std::fs::create_dir(&disk).unwrap();
    // a disk that holds about half of what the study writes (measured on a disk with room)
    let roomy = dir.path().join("roomy");
    run(&s, &roomy, None);
    let written: u64 = std::fs::read_dir(&roomy)
        .unwrap()
        .chain(std::fs::read_dir(roomy.join("runs")).unwrap())
        .map(|e| e.unwrap().metadata().unwrap())
        .filter(|m| m.is_file())
        .map(|m| m.len())
        .sum();
    let half_kb = written / 2048;
    let mount = match mount_tmpfs(&disk, &format!("{}k", half_kb.max(16))) {
        Ok(m) => m,
        Err(why) => {
            println!("skipped: a full disk needs a tmpfs mount: {why}");
            return;
        }
    };
    let out = disk.join("study");
    let first = exec::run_study(
        &s,
        &SweepOptions {
            out: out.clone(),
            jobs: Some(2),
            quiet: true,
            ..Default::default()
        },
    );
    // the disk is full before the end: the failures are reported, not hidden
    let failed = match &first {
        Ok(o) => !o.write_failures.is_empty(),
        Err(e) => !e.is_input(),
    };
    assert!(failed, "{half_kb} kB cannot hold the study's files: {first:?}");
    let complete = |id: &str| {
        out.join("runs").join(format!("{id}.json")).is_file()
            && out.join("runs").join(format!("{id}-series.csv")).is_file()
    };
    let missing = s.runs.iter().filter(|r| !complete(&r.id)).count();
    assert!(missing > 0, "some runs lost files on the full disk");
    // room again: the resume runs exactly the runs whose files are missing
    let st = std::process::Command::new("mount")
        .args(["-o", "remount,size=64m"])
        .arg(&disk)
        .status()
        .unwrap();
    assert!(st.success());
    let again = run(&s, &out, None);
    assert!(again.write_failures.is_empty(), "{:?}", again.write_failures);
    assert_eq!(again.ran, missing, "the runs without their files run again");
    assert_eq!(again.resumed, s.runs.len() - missing);
    for r in &s.runs {
        assert!(complete(&r.id), "run {} has all its files", r.id);
        assert!(!out.join("runs").join(format!("{}-series.csv.tmp", r.id)).exists());
    }
    assert_eq!(rows(&out.join("results.csv")), 10);
    let done = run(&s, &out, None);
    assert_eq!((done.resumed, done.ran), (10, 0));
    drop(mount);
}

#[test]
fn huge_studies_are_refused_with_their_count_before_anything_is_built() {
    let dir = tempfile::tempdir().unwrap();
    let base = "name = \"huge\"\nbase = \"paper-s1\"\ncontrollers = [\"PD\"]\nduration = 0.1\n";
    let refuse = |extra: &str, line: usize, count: &str| {
        let e = load(dir.path(), "huge.toml", &format!("{base}{extra}")).unwrap_err();
        assert!(e.is_input());
        let m = e.to_string();
        assert!(
            m.starts_with(&format!("{}:{line}:", dir.path().join("huge.toml").display())) && m.contains(count),
            "{m}"
        );
        assert!(m.contains("limit of 50000"), "{m}");
    };
    refuse(
        "[[axis]]\nkey = \"plant.friction.coulomb\"\nrange = { from = 0.0, to = 1.0, steps = 1000000000 }\n",
        5,
        "1000000000 values",
    );
    refuse("replications = 4294967295\n", 5, "4294967295 points");
    refuse(
        "[monte_carlo]\ndraws = 1000000000\nseed = 1\n[[monte_carlo.vary]]\nkey = \"plant.payload.mass\"\ndistribution = \"uniform\"\nlow = 0.0\nhigh = 1.0\n",
        6,
        "1000000000 points",
    );
    // a product of modest axes
    refuse(
        "[[axis]]\nkey = \"plant.friction.coulomb\"\nrange = { from = 0.0, to = 1.0, steps = 1000 }\n[[axis]]\nkey = \"plant.friction.viscous\"\nrange = { from = 0.0, to = 1.0, steps = 1000 }\n",
        5,
        "1000000 points",
    );
    // runs: points × controllers
    let e = load(
        dir.path(),
        "runs.toml",
        "name = \"runs\"\nbase = \"paper-s1\"\nduration = 0.1\nreplications = 40000\n",
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("runs") && e.to_string().contains("limit of 100000 runs"),
        "{e}"
    );
}

#[test]
fn jobs_and_the_check_apply_the_limits_the_run_applies() {
    let dir = tempfile::tempdir().unwrap();
    let e = exec::jobs(Some(100_000)).unwrap_err().to_string();
    assert!(e.contains("--jobs 100000: at most"), "{e}");
    assert!(exec::jobs(Some(0)).is_err());
    assert_eq!(exec::jobs(Some(3)).unwrap(), 3);
    let s = load(dir.path(), "ten.toml", TEN).unwrap();
    assert!(exec::plan(&s, None, Some(100_000)).is_err());
    let e = exec::run_study(
        &s,
        &SweepOptions {
            out: dir.path().join("j"),
            jobs: Some(100_000),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("at most"), "{e}");
    assert!(!dir.path().join("j").exists());
    // outputs.max_gb: the check refuses what the run refuses, with the same words
    let big = load(
        dir.path(),
        "big.toml",
        &TEN.replace("summary = true", "series = true\nmax_gb = 0.0001"),
    )
    .unwrap();
    let check = exec::plan(&big, None, None).unwrap_err();
    let ran = exec::run_study(
        &big,
        &SweepOptions {
            out: dir.path().join("big"),
            quiet: true,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(check.is_input() && check.to_string().contains("max_gb"), "{check}");
    assert_eq!(check.to_string(), ran.to_string());
}

#[test]
fn a_stop_while_the_study_is_checked_ends_it_before_any_run_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let s = load(dir.path(), "ten.toml", TEN).unwrap();
    let out = dir.path().join("stopped");
    let e = exec::run_study(
        &s,
        &SweepOptions {
            out: out.clone(),
            jobs: Some(1),
            quiet: true,
            stop: Some(Arc::new(AtomicBool::new(true))),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, StudyError::Interrupted), "{e}");
    assert!(!out.exists(), "nothing written");
}

#[test]
fn the_report_shows_every_requested_metric_and_ranks_short_lists_truthfully() {
    let dir = tempfile::tempdir().unwrap();
    let metrics = ["rmse_c_mm", "rmse_q_deg", "torque_tv_Nm"];
    let head = format!(
        "name = \"grid\"\nbase = \"paper-s1\"\ncontrollers = [\"PD\"]\nduration = 0.1\n[report]\nmetrics = {metrics:?}\n"
    );
    let axis = |k: &str| {
        let v = if k == "sensors.noise_std" { "1e-6" } else { "0.05" };
        format!("[[axis]]\nkey = \"{k}\"\nvalues = [0.0, {v}]\n")
    };
    for (n, keys) in [
        (2, vec!["plant.friction.coulomb", "plant.friction.viscous"]),
        (
            3,
            vec!["plant.friction.coulomb", "plant.friction.viscous", "sensors.noise_std"],
        ),
    ] {
        let text = format!("{head}{}", keys.iter().map(|k| axis(k)).collect::<String>());
        let s = load(dir.path(), &format!("grid{n}.toml"), &text).unwrap();
        let out = dir.path().join(format!("grid{n}"));
        run(&s, &out, None);
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        for m in metrics {
            let label = pkm_study::report::metric_label(m);
            let shown = if n == 2 {
                format!("{label} of PD")
            } else {
                format!("{label} at each point of the grid")
            };
            assert!(md.contains(&shown), "{n} axes: `{shown}` is not in the report:\n{md}");
        }
        // four (or eight) runs: ranked whole, the first the best and the last the worst
        let k = s.runs.len();
        assert!(
            md.contains("| 1 (best) |") && md.contains(&format!("| {k} (worst) |")),
            "{md}"
        );
        assert!(!md.contains(&format!("best {k}")), "{md}");
    }
}
