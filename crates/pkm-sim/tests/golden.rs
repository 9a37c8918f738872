//! The simulator's numbers are pinned: a short deterministic run of each paper scenario (every
//! controller, 2 s) is compared with a committed `summary.json`, so that a change in any figure
//! of the README is noticed.
//!
//! Numbers must agree to a relative 1e-6 (far below the 4 printed digits, far above the last-bit
//! differences a reordering of floating-point operations may cause); everything else exactly.
//! After a deliberate change of the results, regenerate the files with
//! `PKM_UPDATE_GOLDEN=1 cargo test -p pkm-sim --test golden` and say why in the commit.

use std::path::PathBuf;

use pkm_sim::experiment::{run_scenarios, RunOptions};
use pkm_sim::output::summary_json;
use pkm_sim::scenario;
use serde_json::Value;

const REL: f64 = 1e-6;

fn compare(path: &str, a: &Value, b: &Value, diffs: &mut Vec<String>) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (x - y).abs() > REL * x.abs().max(y.abs()) + 1e-300 {
                diffs.push(format!("{path}: {x} now, {y} in the golden file"));
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            for (k, v) in x {
                match y.get(k) {
                    Some(w) => compare(&format!("{path}.{k}"), v, w, diffs),
                    None => diffs.push(format!("{path}.{k}: new key")),
                }
            }
            for k in y.keys().filter(|k| !x.contains_key(*k)) {
                diffs.push(format!("{path}.{k}: missing"));
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (v, w)) in x.iter().zip(y).enumerate() {
                compare(&format!("{path}[{i}]"), v, w, diffs);
            }
        }
        _ if a == b => {}
        _ => diffs.push(format!("{path}: {a} now, {b} in the golden file")),
    }
}

#[test]
fn short_paper_runs_match_their_golden_summaries() {
    let golden_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let tmp = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for name in ["paper-s1", "paper-s2"] {
        let (mut sc, base) = scenario::load(name).unwrap();
        sc.outputs.csv = false;
        sc.outputs.plots = false;
        sc.metrics.steady_window = Some([1.0, 2.0]);
        let opts = RunOptions {
            duration: Some(2.0),
            quiet: true,
            ..RunOptions::default()
        };
        let rep = run_scenarios(&[(sc, base, tmp.path().join(name))], &opts)
            .unwrap()
            .remove(0);
        assert!(rep.all_completed());
        let mut now = summary_json(&rep);
        now.as_object_mut().unwrap().remove("pkm_version");
        let file = golden_dir.join(format!("{name}-2s.json"));
        if std::env::var_os("PKM_UPDATE_GOLDEN").is_some() {
            std::fs::create_dir_all(&golden_dir).unwrap();
            std::fs::write(&file, serde_json::to_string_pretty(&now).unwrap() + "\n").unwrap();
            continue;
        }
        let golden: Value =
            serde_json::from_str(&std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display())))
                .unwrap();
        let mut diffs = Vec::new();
        compare(name, &now, &golden, &mut diffs);
        if !diffs.is_empty() {
            failures.push(format!("{name}:\n  {}", diffs.join("\n  ")));
        }
    }
    assert!(
        failures.is_empty(),
        "the simulator's figures changed (regenerate with PKM_UPDATE_GOLDEN=1 if deliberate):\n{}",
        failures.join("\n")
    );
}
