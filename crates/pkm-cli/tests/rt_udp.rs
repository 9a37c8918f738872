//! End to end over loopback UDP: `pkm plant serve` in one process, `pkm rt --plant udp://…`
//! (or the Python client of `examples/python`) in another.
//!
//! The default run checks the protocol, the controllers and the safety chain in lockstep
//! (`--no-rt`: the tests run side by side and need no real-time priority), which nothing on a
//! busy machine can disturb: adaptive TSM with the scenario's own limits
//! gives exactly `pkm simulate`'s metrics, a lost answer and a killed process stop the other
//! side with the cause named, and the Python client works from the docs alone.
//!
//! What only real time can show — the 10 kHz loop holding its deadlines, lost and late
//! answers ridden out within the watchdog budget, the watchdog on a pulled plug, garbage
//! thrown at the plant while it serves, the overrun policy — needs a quiet machine: those
//! tests are `#[ignore]`d and run by `scripts/rt-timing.sh`.

mod common;

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;

struct Plant {
    child: Child,
    addr: String,
    stdout: Option<JoinHandle<String>>,
    stderr: Arc<Mutex<String>>,
    stderr_done: Option<JoinHandle<()>>,
}

fn collect(mut r: impl Read + Send + 'static) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = r.read_to_string(&mut s);
        s
    })
}

fn spawn_plant(extra: &[&str]) -> Plant {
    let mut child = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(["plant", "serve", "--scenario", "paper-s1", "--bind", "127.0.0.1:0"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn pkm plant serve");
    let stderr = Arc::new(Mutex::new(String::new()));
    let sink = stderr.clone();
    let pipe = child.stderr.take().unwrap();
    let stderr_done = std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines().map_while(Result::ok) {
            let mut s = sink.lock().unwrap();
            s.push_str(&line);
            s.push('\n');
        }
    });
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    if extra.contains(&"--json") {
        // the address is on stderr then: stdout holds the JSON document only
        let t0 = Instant::now();
        while !stderr.lock().unwrap().contains("listening on udp://") && t0.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(10));
        }
        let log = stderr.lock().unwrap().clone();
        line = log
            .lines()
            .find(|l| l.starts_with("listening on udp://"))
            .unwrap_or_default()
            .to_string();
    } else {
        out.read_line(&mut line).unwrap();
    }
    let addr = match line.trim().strip_prefix("listening on udp://") {
        Some(a) => a.to_string(),
        None => {
            let _ = child.kill();
            let _ = stderr_done.join();
            panic!("plant did not start: {line:?}\n{}", stderr.lock().unwrap());
        }
    };
    Plant {
        child,
        addr,
        stdout: Some(collect(out)),
        stderr,
        stderr_done: Some(stderr_done),
    }
}

impl Plant {
    /// Waits (up to `limit`) until the plant's log contains `what`.
    fn wait_for_log(&self, what: &str, limit: Duration) {
        let t0 = Instant::now();
        while !self.stderr.lock().unwrap().contains(what) {
            assert!(
                t0.elapsed() < limit,
                "no {what:?} in the plant's log:\n{}",
                self.stderr.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits for the plant to exit by itself (`--once`); returns (stdout, stderr).
    fn wait(mut self, limit: Duration) -> (String, String) {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                let out = self.stdout.take().unwrap().join().unwrap();
                let _ = self.stderr_done.take().unwrap().join();
                let err = self.stderr.lock().unwrap().clone();
                assert!(st.success(), "plant exit {st:?}\n{err}");
                return (out, err);
            }
            if t0.elapsed() > limit {
                let _ = self.child.kill();
                panic!("plant did not exit within {limit:?}\n{}", self.stderr.lock().unwrap());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The plant's summary: with `--json`, stdout is exactly this one JSON document.
    fn summary(out: &str) -> Value {
        serde_json::from_str::<Value>(out).unwrap_or_else(|e| panic!("stdout is not one JSON document ({e}): {out:?}"))
            ["plant_server"]
            .clone()
    }
}

impl Drop for Plant {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn rt_cmd(addr: &str, report: &Path, controller: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pkm"));
    c.args(["rt", "--scenario", "paper-s1", "--controller", controller, "--plant"])
        .arg(format!("udp://{addr}"))
        .arg("--out")
        .arg(report)
        .arg("--quiet")
        .args(extra);
    c
}

fn rt(addr: &str, report: &Path, controller: &str, extra: &[&str]) -> Output {
    rt_cmd(addr, report, controller, extra).output().expect("run pkm rt")
}

fn read_report(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("report written")).unwrap()
}

fn f(v: &Value, path: &str) -> f64 {
    let mut x = v;
    for k in path.split('.') {
        x = &x[k];
    }
    x.as_f64().unwrap_or_else(|| panic!("{path} missing in {v:#}"))
}

fn simulate(dir: &Path, duration: &str) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args([
            "simulate",
            "paper-s1",
            "--controller",
            "adaptive-tsm",
            "--duration",
            duration,
        ])
        .args(["--json", "--quiet", "--out"])
        .arg(dir.join("sim"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    s["runs"][0].clone()
}

// ------------------------------------------------------------------ lockstep (default run)

#[test]
fn lockstep_over_udp_gives_the_simulators_metrics_and_estimates() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let plant = spawn_plant(&["--lockstep", "--no-rt", "--once", "--json"]);
    // adaptive TSM with the scenario's own supervisor limits
    let out = rt(
        &plant.addr,
        &report,
        "Adaptive TSM",
        &["--lockstep", "--no-rt", "--duration", "2"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{stderr}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let rep = read_report(&report);
    let (pout, _) = plant.wait(Duration::from_secs(30));
    let p = Plant::summary(&pout);
    let sim = simulate(dir.path(), "2");
    let m = &sim["metrics"];

    // the controller's view: every field it can see, equal to the simulator's
    for k in common::controller_fields() {
        assert_eq!(rep["tracking"][&k], m[&k], "controller side {k}");
    }
    // ... and the estimates, which only the controller sees
    assert_eq!(rep["estimates"], sim["estimates"]);
    assert!(
        rep["estimates"]["final_value"][0].as_f64().unwrap() > 0.0,
        "m_p was adapted"
    );
    // the plant's view: every field of the simulator's metrics; its window is its own
    // scenario's (100 s: it does not know how long the controller will run), the span used the
    // same
    let sp = &p["session_reports"][0]["metrics"];
    for (k, v) in m.as_object().unwrap() {
        if k == "window" {
            assert_eq!(sp[k], serde_json::json!([0.0, 100.0]));
        } else {
            assert_eq!(&sp[k], v, "plant side {k}");
        }
    }
    assert_eq!(m["samples"], 2_000);
    // one exchange per cycle, nothing lost, nothing rejected
    assert_eq!(rep["cycles_run"], 20_000);
    assert_eq!(rep["link"]["late_replies"], 0);
    assert_eq!(rep["link"]["stale_commands"], 0);
    assert_eq!(rep["measurements"]["missing_cycles"], 0);
    assert_eq!(p["sessions"], 1);
    assert_eq!(p["stops"], 1);
    assert_eq!(p["lockstep"], true);
    assert_eq!(p["applied"], 20_000 + 500, "the run and its 0.05 s safe-stop hold");
    assert_eq!(p["rejected"]["stale"], 0);
}

#[test]
fn a_lost_answer_in_lockstep_stops_the_controller_with_the_cause() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    // the 500th reply is lost (the START's answer is the first): cycle 498's. The plant waits
    // longer than the controller's 1 s for an answer, so that it is the controller's STOP
    // that ends the session, however loaded the machine
    let plant = spawn_plant(&[
        "--lockstep",
        "--no-rt",
        "--once",
        "--json",
        "--drop-every",
        "500",
        "--command-timeout-ms",
        "30000",
    ]);
    let out = rt(
        &plant.addr,
        &report,
        "Adaptive TSM",
        &["--lockstep", "--no-rt", "--duration", "1", "--connect-timeout", "1"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("no answer to command 499 within 1000 ms"), "{stderr}");
    let rep = read_report(&report);
    assert_eq!(rep["status"]["cause_kind"], "link", "{:#}", rep["status"]);
    assert_eq!(rep["status"]["cycle"], 498);
    let (pout, _) = plant.wait(Duration::from_secs(30));
    let p = Plant::summary(&pout);
    assert_eq!(p["dropped"], 1);
    assert_eq!(p["applied"], 499);
    assert_eq!(p["stops"], 1, "the controller still ended the session");
}

#[test]
fn killing_the_plant_in_lockstep_stops_the_controller() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let mut plant = spawn_plant(&["--lockstep", "--no-rt"]);
    let client = rt_cmd(
        &plant.addr,
        &report,
        "Adaptive TSM",
        &["--lockstep", "--no-rt", "--duration", "100", "--connect-timeout", "0.5"],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    plant.wait_for_log("started by", Duration::from_secs(60));
    plant.child.kill().unwrap(); // pull the plug (SIGKILL)
    let out = client.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("safe stop") && stderr.contains("link failure"),
        "{stderr}"
    );
    let rep = read_report(&report);
    assert_eq!(rep["status"]["cause_kind"], "link");
    assert!(f(&rep, "cycles_run") < 1e6, "stopped before the end");
}

#[test]
fn killing_the_controller_ends_the_plants_lockstep_session() {
    let dir = tempfile::tempdir().unwrap();
    let plant = spawn_plant(&[
        "--lockstep",
        "--no-rt",
        "--once",
        "--json",
        "--command-timeout-ms",
        "300",
    ]);
    let mut client = rt_cmd(
        &plant.addr,
        &dir.path().join("r.json"),
        "tsm",
        &["--lockstep", "--no-rt", "--duration", "100"],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    plant.wait_for_log("started by", Duration::from_secs(60));
    client.kill().unwrap();
    let _ = client.wait();
    let (pout, perr) = plant.wait(Duration::from_secs(30));
    let s = Plant::summary(&pout);
    assert_eq!(s["brake_events"], 1, "{s:#}\n{perr}");
    assert_eq!(s["session_reports"][0]["end"], "command timeout");
    assert!(perr.contains("no valid command for"), "{perr}");
    // (how far the session got before the kill depends on the machine's load: from no
    // command at all to many; the session ends the same way)
    assert_eq!(s["sessions"], 1, "{s:#}");
}

/// The standard-library Python client of `examples/python`, written from docs/protocol.md:
/// 2000 lockstep commands applied, and every malformed datagram it throws at the plant during
/// the session rejected, counted by reason and not applied.
#[test]
fn the_python_client_controls_the_plant() {
    let python = match Command::new("python3").arg("--version").output() {
        Ok(o) if o.status.success() => "python3",
        _ => {
            eprintln!("SKIPPED the_python_client_controls_the_plant: python3 is not installed");
            return;
        }
    };
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/python/pkm_client.py");
    let plant = spawn_plant(&["--lockstep", "--no-rt", "--once", "--json"]);
    let out = Command::new(python)
        .arg(script)
        .arg("--plant")
        .arg(format!("udp://{}", plant.addr))
        .args(["--commands", "2000", "--malformed", "--json"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let py: Value = serde_json::from_slice(&out.stdout).expect("the client's JSON summary");
    let (pout, _) = plant.wait(Duration::from_secs(30));
    let p = Plant::summary(&pout);
    assert_eq!(py["final_tick"], 2_000);
    assert_eq!(py["stopped"], true);
    assert_eq!(py["rejected"], serde_json::json!({}), "every answer was valid");
    assert_eq!(p["applied"], 2_000, "only the valid commands were applied");
    assert_eq!(p["session_reports"][0]["ticks"], 2_000);
    let sent = py["malformed_sent"].as_object().unwrap();
    let kinds: u64 = sent.values().map(|v| v.as_u64().unwrap()).sum();
    assert!(kinds >= 25, "{sent:?}");
    for (reason, count) in p["rejected"].as_object().unwrap() {
        let want = sent.get(reason).and_then(|v| v.as_u64()).unwrap_or(0);
        assert_eq!(
            count.as_u64().unwrap(),
            want,
            "{reason}: {sent:?} vs {:#}",
            p["rejected"]
        );
    }
    // the PD held the arms near their start (they sag a little under gravity)
    let (q0, q1) = (py["q_start"].as_array().unwrap(), py["q_final"].as_array().unwrap());
    for (a, b) in q0.iter().zip(q1) {
        assert!(
            (a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 0.02,
            "{q0:?} → {q1:?}"
        );
    }
}

// ------------------------------------------------------------------ real time (quiet machine)

fn assert_completed_with_telemetry(rep: &Value, rate: f64, duration: f64) {
    assert_eq!(rep["status"]["status"], "completed", "{:#}", rep["status"]);
    let cycles = f(rep, "cycles_run") + f(rep, "deadlines.skipped_cycles");
    assert_eq!(cycles, rate * duration);
    let timed = f(rep, "timing.lateness.count");
    assert!(timed > 0.5 * rate * duration, "{:#}", rep["timing"]["lateness"]);
    for q in ["period", "compute", "plant_io", "cycle_busy", "round_trip"] {
        assert!(f(rep, &format!("timing.{q}.count")) > 0.5 * timed, "{q}");
    }
    let p50 = f(rep, "timing.period.p50_us");
    assert!((p50 - 1e6 / rate).abs() < 0.1 * 1e6 / rate, "period p50 {p50} µs");
    assert!(rep["wait"]["chosen"].is_string(), "{:#}", rep["wait"]);
}

#[test]
#[ignore = "needs a quiet machine: scripts/rt-timing.sh"]
fn real_time_10khz_adaptive_tsm_holds_its_deadlines() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let plant = spawn_plant(&["--once", "--json"]);
    let out = rt(&plant.addr, &report, "Adaptive TSM", &["--duration", "3"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rep = read_report(&report);
    assert_completed_with_telemetry(&rep, 10_000.0, 3.0);
    assert!(f(&rep, "deadlines.misses") <= 30.0, "{:#}", rep["deadlines"]);
    assert!(f(&rep, "tracking.rmse_q_deg") < 0.2, "{:#}", rep["tracking"]);
    let (pout, _) = plant.wait(Duration::from_secs(10));
    let s = Plant::summary(&pout);
    assert_eq!(s["sessions"], 1);
    assert!(s["applied"].as_u64().unwrap() > 29_000, "{s:#}");
}

#[test]
#[ignore = "needs a quiet machine: scripts/rt-timing.sh"]
fn lost_and_late_answers_are_ridden_out_within_the_watchdog_budget() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    // every 50th reply lost, every 37th one 3 ms late (3 periods at 1 kHz: newer replies
    // overtake it, so it arrives out of order)
    let plant = spawn_plant(&[
        "--once",
        "--json",
        "--drop-every",
        "50",
        "--delay-every",
        "37",
        "--delay-us",
        "3000",
    ]);
    let out = rt(
        &plant.addr,
        &report,
        "Adaptive TSM",
        &["--rate", "1000", "--duration", "2.5", "--watchdog", "20"],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rep = read_report(&report);
    assert_completed_with_telemetry(&rep, 1_000.0, 2.5);
    let (pout, _) = plant.wait(Duration::from_secs(5));
    let s = Plant::summary(&pout);
    let dropped = s["dropped"].as_u64().unwrap();
    let delayed = s["delayed"].as_u64().unwrap();
    assert!(dropped >= 45 && delayed >= 60, "{s:#}");
    let link = &rep["link"];
    let rejected_late =
        link["rejected"]["out_of_order"].as_u64().unwrap() + link["rejected"]["stale"].as_u64().unwrap();
    assert!(rejected_late >= delayed / 2, "delayed {delayed}, link {link:#}");
    // each lost or late reply costs the loop a fresh measurement, never the watchdog budget
    let missing = f(&rep, "measurements.missing_cycles");
    assert!(missing >= 0.5 * (dropped + delayed) as f64, "{:#}", rep["measurements"]);
    assert!(
        f(&rep, "measurements.max_missing_run") < 20.0,
        "{:#}",
        rep["measurements"]
    );
}

#[test]
#[ignore = "needs a quiet machine: scripts/rt-timing.sh"]
fn pulling_the_plug_stops_the_controller_within_the_watchdog_budget() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let mut plant = spawn_plant(&[]);
    let client = rt_cmd(&plant.addr, &report, "Adaptive TSM", &["--duration", "20"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    plant.wait_for_log("started by", Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1000));
    plant.child.kill().unwrap(); // SIGKILL
    let killed = Instant::now();
    let out = client.wait_with_output().unwrap();
    let after_kill = killed.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("safe stop") && stderr.contains("watchdog"), "{stderr}");
    let rep = read_report(&report);
    assert_eq!(rep["status"]["cause_kind"], "watchdog", "{:#}", rep["status"]);
    // exactly the budget of executed cycles without a measurement, then the stop
    assert_eq!(
        f(&rep, "measurements.max_missing_run"),
        101.0,
        "{:#}",
        rep["measurements"]
    );
    assert!(
        after_kill < Duration::from_millis(500),
        "stopped {after_kill:?} after the kill"
    );
}

#[test]
#[ignore = "needs a quiet machine: scripts/rt-timing.sh"]
fn garbage_at_the_plant_is_rejected_while_the_loop_runs() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let plant = spawn_plant(&["--once", "--json"]);
    let target = plant.addr.clone();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    // 200 garbage datagrams per second, of every length from 0 to 199 bytes
    let sender = std::thread::spawn(move || {
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut sent = 0u64;
        let mut x = 0x9E37_79B9u32;
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            let len = (sent % 200) as usize;
            let d: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x as u8
                })
                .collect();
            sock.send_to(&d, &target).unwrap();
            sent += 1;
            std::thread::sleep(Duration::from_millis(5));
        }
        sent
    });
    let out = rt(&plant.addr, &report, "Adaptive TSM", &["--duration", "3"]);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = sender.join().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (pout, _) = plant.wait(Duration::from_secs(5));
    let s = Plant::summary(&pout);
    let rejected = s["rejected"].as_object().unwrap();
    let malformed: u64 = ["bad_length", "bad_magic"]
        .iter()
        .map(|k| rejected[*k].as_u64().unwrap())
        .sum();
    // every garbage datagram that arrived before the plant exited was rejected, none applied
    assert!(malformed + 5 >= sent && malformed <= sent, "sent {sent}, {s:#}");
    assert_eq!(
        s["received"].as_u64().unwrap(),
        s["applied"].as_u64().unwrap() + 2 + malformed
    );
}

#[test]
#[ignore = "needs a quiet machine: scripts/rt-timing.sh"]
fn the_overrun_policy_stops_a_loop_that_cannot_keep_up() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    // every answer 1 ms late, and the loop waits 150 µs for each: every 100 µs cycle overruns
    let plant = spawn_plant(&["--once", "--json", "--delay-every", "1", "--delay-us", "1000"]);
    let out = rt(
        &plant.addr,
        &report,
        "tsm",
        &[
            "--duration",
            "2",
            "--reply-wait-us",
            "150",
            "--grace",
            "0.01",
            "--watchdog",
            "1000",
        ],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("overrun: 10 consecutive deadline misses"), "{stderr}");
    let rep = read_report(&report);
    assert_eq!(rep["status"]["cause_kind"], "overrun", "{:#}", rep["status"]);
    assert_eq!(rep["deadlines"]["max_consecutive_misses"], 10);
    assert!(f(&rep, "status.t_s") < 0.1, "{:#}", rep["status"]);
    drop(plant);
}
