//! End to end over loopback UDP: `pkm plant serve` in one process, `pkm rt --plant udp://…`
//! in another. Short runs (2.5 s) at 1 kHz and 10 kHz track the reference and report their
//! telemetry; dropped and delayed replies are counted and tolerated within the watchdog
//! budget; killing the plant stops the controller safely by its watchdog; killing the
//! controller makes the plant brake.
//!
//! The machine running the tests may be small and busy (debug build, shared cores), so the
//! runs use `--overrun continue` and generous watchdogs, and nothing asserts zero deadline
//! misses: the assertions are on completion, tracking and the presence of telemetry.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::Value;

/// One plant/controller pair at a time (they are timing-sensitive).
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

struct Plant {
    child: Child,
    addr: String,
    stdout: Option<JoinHandle<String>>,
    stderr: Option<JoinHandle<String>>,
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
    let stderr = collect(child.stderr.take().unwrap());
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let addr = match line.trim().strip_prefix("listening on udp://") {
        Some(a) => a.to_string(),
        None => {
            let _ = child.kill();
            panic!("plant did not start: {line:?}\n{}", stderr.join().unwrap());
        }
    };
    Plant {
        child,
        addr,
        stdout: Some(collect(out)),
        stderr: Some(stderr),
    }
}

impl Plant {
    /// Waits for the plant to exit by itself (`--once`); returns (stdout, stderr).
    fn wait(mut self, limit: Duration) -> (String, String) {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                let out = self.stdout.take().unwrap().join().unwrap();
                let err = self.stderr.take().unwrap().join().unwrap();
                assert!(st.success(), "plant exit {st:?}\n{err}");
                return (out, err);
            }
            if t0.elapsed() > limit {
                let _ = self.child.kill();
                let err = self.stderr.take().unwrap().join().unwrap();
                panic!("plant did not exit within {limit:?}\n{err}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn summary(out: &str) -> Value {
        let line = out
            .lines()
            .find(|l| l.starts_with("{\"plant_server\""))
            .unwrap_or_else(|| panic!("no plant summary in {out:?}"));
        serde_json::from_str::<Value>(line).unwrap()["plant_server"].clone()
    }
}

impl Drop for Plant {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs a timing-dependent end-to-end check up to `attempts` times and passes if one attempt
/// passes. This shared 2-core virtual machine sometimes deschedules a process for tens of
/// milliseconds (27 ms seen, on an idle machine); a 10 kHz loop against a plant that keeps
/// moving in real time cannot track through that, and no bound on the tracking error that a
/// broken loop would still meet survives it. A real defect fails every attempt.
fn with_retries(attempts: usize, body: fn()) {
    let mut last = None;
    for attempt in 1..=attempts {
        match std::panic::catch_unwind(body) {
            Ok(()) => return,
            Err(e) => {
                eprintln!("attempt {attempt} of {attempts} failed; retrying");
                last = Some(e);
            }
        }
    }
    std::panic::resume_unwind(last.expect("at least one attempt"));
}

/// The end-to-end runs use PD, the most forgiving law, with the supervisor's torque limits
/// widened (the simulated actuators still saturate at ±127 N·m). On this shared 2-core virtual
/// machine the process is sometimes descheduled for tens of milliseconds (27 ms seen): the
/// real-time plant moves on meanwhile, and the controller's answer to the error it finds (PD
/// asked 145 N·m; TSM jumps by ~200 N·m in one period) would trip the torque or torque-rate
/// limit and end the run on a limit instead of the behaviour under test. The limits
/// themselves are tested in `rt_cli.rs` and `crates/pkm-rt/tests`, the TSM family in the loop
/// there too (in-process plant, which cannot drift during a stall).
fn rt(addr: &str, report: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["--torque-limit", "10000", "--torque-rate-limit", "1e12"];
    args.extend_from_slice(extra);
    rt_with(addr, report, "pd", &args)
}

fn rt_with(addr: &str, report: &Path, controller: &str, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(["rt", "--scenario", "paper-s1", "--controller", controller, "--plant"])
        .arg(format!("udp://{addr}"))
        .arg("--out")
        .arg(report)
        .args(["--overrun", "continue", "--quiet"])
        .args(extra)
        .output()
        .expect("run pkm rt")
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

fn assert_tracks_and_reports(rep: &Value, rate: f64, duration: f64) {
    assert_eq!(rep["status"]["status"], "completed", "{:#}", rep["status"]);
    let cycles = f(rep, "cycles_run") + f(rep, "deadlines.skipped_cycles");
    assert!(
        (cycles - rate * duration).abs() < 1.5,
        "cycles {cycles} for {} s at {rate} Hz",
        duration
    );
    // tracking: the simulator reaches ≈ 0.075 deg RMSE_q with PD on paper-s1
    assert!(f(rep, "tracking.rmse_q_deg") < 0.5, "{:#}", rep["tracking"]);
    // (bounds with room for stalls of a loaded machine: without RT settings, under two CPU
    // hogs, a 10 kHz run still gives ≈ 0.2 deg RMSE_q and 1.6 deg max)
    assert!(f(rep, "tracking.max_q_deg") < 5.0, "{:#}", rep["tracking"]);
    assert!(f(rep, "tracking.rmse_c_mm") < 2.0, "{:#}", rep["tracking"]);
    assert!(f(rep, "tracking.samples") > 0.5 * 1000.0 * duration);
    // telemetry
    for q in ["lateness", "period", "compute", "plant_io", "cycle_busy", "round_trip"] {
        let h = &rep["timing"][q];
        assert!(
            h["count"].as_u64().unwrap() > (0.5 * rate * duration) as u64,
            "{q}: {h:#}"
        );
        for p in ["p50_us", "p99_us", "p999_us", "max_us"] {
            assert!(h[p].as_f64().unwrap() >= 0.0, "{q}.{p}");
        }
        assert!(!h["histogram"].as_array().unwrap().is_empty(), "{q}");
    }
    let p50 = f(rep, "timing.period.p50_us");
    assert!((p50 - 1e6 / rate).abs() < 0.5 * 1e6 / rate, "period p50 {p50} µs");
    let sent = f(rep, "link.sent");
    assert!(f(rep, "link.accepted") > 0.9 * sent, "{:#}", rep["link"]);
    assert!(rep["deadlines"]["misses"].is_u64());
    assert_eq!(rep["rt_setup"].as_array().unwrap().len(), 4);
}

#[test]
fn udp_loopback_1khz_tracks_and_reports() {
    let _g = serial();
    with_retries(3, udp_loopback_1khz_tracks_and_reports_once);
}

fn udp_loopback_1khz_tracks_and_reports_once() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let plant = spawn_plant(&["--once", "--json", "--command-timeout-ms", "500"]);
    let out = rt(
        &plant.addr,
        &report,
        &["--rate", "1000", "--duration", "2.5", "--watchdog", "200"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{stderr}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("lateness") && stdout.contains("round trip"), "{stdout}");
    let rep = read_report(&report);
    assert_tracks_and_reports(&rep, 1000.0, 2.5);
    let (pout, perr) = plant.wait(Duration::from_secs(5));
    let s = Plant::summary(&pout);
    assert_eq!(s["sessions"], 1, "{s:#}");
    assert_eq!(s["stops"], 1, "{s:#}");
    assert!(s["applied"].as_u64().unwrap() > 2000, "{s:#}");
    assert!(perr.contains("ended by the controller"), "{perr}");
}

#[test]
fn udp_loopback_10khz_tracks_and_reports() {
    let _g = serial();
    with_retries(3, udp_loopback_10khz_tracks_and_reports_once);
}

fn udp_loopback_10khz_tracks_and_reports_once() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let plant = spawn_plant(&["--once", "--json", "--command-timeout-ms", "500"]);
    let out = rt(
        &plant.addr,
        &report,
        &["--rate", "10000", "--duration", "2.5", "--watchdog", "500"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{stderr}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let rep = read_report(&report);
    assert_tracks_and_reports(&rep, 10_000.0, 2.5);
    let (pout, _) = plant.wait(Duration::from_secs(5));
    let s = Plant::summary(&pout);
    assert_eq!(s["sessions"], 1);
    assert!(s["applied"].as_u64().unwrap() > 10_000, "{s:#}");
}

#[test]
fn dropped_and_delayed_replies_are_counted_and_tolerated() {
    let _g = serial();
    with_retries(3, dropped_and_delayed_replies_are_counted_and_tolerated_once);
}

fn dropped_and_delayed_replies_are_counted_and_tolerated_once() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    // every 50th reply lost, every 37th one 3 ms late (3 periods at 1 kHz: newer replies
    // overtake it, so it arrives out of order)
    let plant = spawn_plant(&[
        "--once",
        "--json",
        "--command-timeout-ms",
        "500",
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
        &["--rate", "1000", "--duration", "2.5", "--watchdog", "20"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let rep = read_report(&report);
    assert_eq!(rep["status"]["status"], "completed");
    let (pout, _) = plant.wait(Duration::from_secs(5));
    let s = Plant::summary(&pout);
    let dropped = s["dropped"].as_u64().unwrap();
    let delayed = s["delayed"].as_u64().unwrap();
    assert!(dropped >= 40 && delayed >= 50, "{s:#}");
    let link = &rep["link"];
    let rejected_late =
        link["rejected"]["out_of_order"].as_u64().unwrap() + link["rejected"]["stale"].as_u64().unwrap();
    assert!(rejected_late >= delayed / 2, "delayed {delayed}, link {link:#}");
    let (sent, received) = (link["sent"].as_u64().unwrap(), link["received"].as_u64().unwrap());
    assert!(
        received <= sent - dropped && received + 3 >= sent - dropped,
        "every reply but the dropped ones arrives: {link:#}"
    );
    // each lost or late reply costs the loop a fresh measurement, never the watchdog budget
    let missing = f(&rep, "measurements.missing_cycles");
    assert!(missing >= 0.5 * (dropped + delayed) as f64, "{:#}", rep["measurements"]);
    assert!(
        f(&rep, "measurements.max_missing_run") < 20.0,
        "{:#}",
        rep["measurements"]
    );
    assert!(f(&rep, "tracking.rmse_q_deg") < 0.5, "{:#}", rep["tracking"]);
}

#[test]
fn killing_the_plant_stops_the_controller_within_the_watchdog() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let mut plant = spawn_plant(&["--command-timeout-ms", "500"]);
    let addr = plant.addr.clone();
    let rep_path = report.clone();
    let client = std::thread::spawn(move || {
        let t0 = Instant::now();
        let out = rt(
            &addr,
            &rep_path,
            &["--rate", "1000", "--duration", "20", "--watchdog", "100"],
        );
        (out, t0.elapsed())
    });
    std::thread::sleep(Duration::from_millis(2000));
    plant.child.kill().unwrap(); // pull the plug (SIGKILL)
    let killed = Instant::now();
    let (out, ran) = client.join().unwrap();
    let after_kill = killed.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("safe stop") && stderr.contains("watchdog"), "{stderr}");
    assert!(ran < Duration::from_secs(10), "the run was cut short: {ran:?}");
    assert!(
        after_kill < Duration::from_secs(3),
        "stopped {after_kill:?} after the kill"
    );
    let rep = read_report(&report);
    assert_eq!(rep["status"]["status"], "safe-stop");
    assert_eq!(rep["status"]["cause_kind"], "watchdog", "{:#}", rep["status"]);
    // the stop came after the kill, after exactly the budget of cycles without measurements
    assert!(f(&rep, "status.t_s") > 1.0, "{:#}", rep["status"]);
    assert_eq!(
        f(&rep, "measurements.max_missing_run"),
        101.0,
        "{:#}",
        rep["measurements"]
    );
    // telemetry gathered so far is in the report
    assert!(f(&rep, "timing.lateness.count") > 500.0);
    assert!(rep["tracking"]["samples"].as_u64().unwrap() > 500);
}

#[test]
fn killing_the_controller_makes_the_plant_brake() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let plant = spawn_plant(&["--once", "--json", "--command-timeout-ms", "20", "--brake", "hold"]);
    let mut client = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(["rt", "--scenario", "paper-s1", "--controller", "tsm", "--rate", "1000"])
        .args(["--duration", "20", "--overrun", "continue", "--quiet", "--plant"])
        .arg(format!("udp://{}", plant.addr))
        .arg("--out")
        .arg(dir.path().join("r.json"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    client.kill().unwrap();
    let _ = client.wait();
    let (pout, perr) = plant.wait(Duration::from_secs(5));
    let s = Plant::summary(&pout);
    assert_eq!(s["brake_events"], 1, "{s:#}\n{perr}");
    assert!(perr.contains("no valid command for"), "{perr}");
    assert!(perr.contains("holding brakes"), "{perr}");
}
