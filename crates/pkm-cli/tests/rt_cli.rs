//! `pkm rt` against the in-process simulation and `pkm plant serve` on a raw socket, all in
//! lockstep (deterministic: nothing here depends on timing): safe stops on limit violations
//! with their cause, the report's contents and its metrics equal to `pkm simulate`'s, bad
//! input named and rejected with exit code 2, and the plant's protocol rules (malformed,
//! foreign, duplicated, out-of-order, stale and non-finite datagrams; sessions, restarts).

mod common;

use std::io::{BufRead, BufReader, Read};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::Duration;

use nalgebra::Vector4;
use pkm_rt::protocol::{
    decode_measurement, encode_command, CommandMsg, MeasurementMsg, CMD_START, CMD_STOP, MAX_DATAGRAM, MEAS_BRAKE,
    MEAS_RESET, MEAS_STALE,
};
use serde_json::Value;

fn pkm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pkm")).args(args).output().unwrap()
}

fn report(p: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("report written")).unwrap()
}

/// `pkm rt --lockstep` in-process on paper-s1 with `extra` options.
fn rt_lockstep(controller: &str, duration: &str, out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "rt",
        "--scenario",
        "paper-s1",
        "--controller",
        controller,
        "--duration",
        duration,
        "--lockstep",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    pkm(&args)
}

#[test]
fn torque_limit_violation_stops_safely_with_the_cause() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("r.json");
    let out = rt_lockstep("tsm", "1", &out_path, &["--torque-limit", "0.2"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("safe stop at t = 0.0000 s (cycle 0") && stderr.contains("torque limit"),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("SAFE STOP"), "{stdout}");
    let r = report(&out_path);
    assert_eq!(r["status"]["status"], "safe-stop");
    assert_eq!(r["status"]["cause_kind"], "torque-limit");
    assert!(r["status"]["cause"].as_str().unwrap().contains("limit ±0.200 N·m"));
    assert_eq!(r["status"]["t_s"], 0.0);
    assert_eq!(r["status"]["safe_torque"].as_array().unwrap().len(), 4);
}

#[test]
fn velocity_limit_violation_stops_safely_with_the_cause() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("r.json");
    let out = rt_lockstep(
        "Adaptive TSM",
        "2",
        &out_path,
        &["--velocity-limit", "0.05", "--safe-stop", "zero"],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("velocity limit: joint"), "{stderr}");
    let r = report(&out_path);
    assert_eq!(r["status"]["cause_kind"], "velocity-limit");
    assert_eq!(r["controller"], "Adaptive TSM");
    assert_eq!(r["law"], "adaptive-tsm");
    assert!(r["status"]["safe_torque"]
        .as_array()
        .unwrap()
        .iter()
        .all(|v| v.as_f64() == Some(0.0)));
    // the same stop at the same cycle every time: lockstep is deterministic
    let again = dir.path().join("r2.json");
    rt_lockstep(
        "Adaptive TSM",
        "2",
        &again,
        &["--velocity-limit", "0.05", "--safe-stop", "zero"],
    );
    assert_eq!(report(&again)["status"]["cycle"], r["status"]["cycle"]);
    // the replay shows the motion up to the stop, labelled with it
    let page = std::fs::read_to_string(out_path.with_extension("replay.html")).unwrap();
    let h = pkm_sim::replay::read_embedded(&page).unwrap().header;
    assert!(!h.runs[0].completed);
    assert!(
        h.runs[0].outcome.starts_with("safe stop at t = "),
        "{}",
        h.runs[0].outcome
    );
    let t_stop = r["status"]["t_s"].as_f64().unwrap();
    assert_eq!(h.frames as f64, (t_stop * 100.0).floor() + 1.0, "frames up to the stop");
}

#[test]
fn in_process_lockstep_writes_the_report_with_the_simulators_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("sub/r.json");
    let out = rt_lockstep("Adaptive TSM", "1", &out_path, &["--json"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let r: Value = serde_json::from_slice(&out.stdout).expect("--json prints the report");
    assert_eq!(r, report(&out_path));
    assert_eq!(r["plant"], "in-process simulation");
    assert_eq!(r["rate_hz"], 10_000);
    assert_eq!(r["lockstep"], true);
    assert!(r["wait"].is_null(), "lockstep does not wait");
    // each RT item applied or refused with a reason, never fatal without --require-rt
    let items = r["rt_setup"].as_array().unwrap();
    assert_eq!(items.len(), 4, "{items:#?}");
    for i in items {
        let d = i["detail"].as_str().unwrap();
        assert!(d.starts_with("applied") || d.starts_with("refused: "), "{d}");
    }
    assert!(r["environment"]["kernel"].as_str().unwrap().contains("Linux"));
    // 10 000 cycles, 2 000 of them in the grace period
    for q in ["period", "compute", "plant_io", "cycle_busy"] {
        assert_eq!(r["timing"][q]["count"], 8_000, "{q}");
    }
    assert_eq!(r["timing"]["lateness"]["count"], 0, "no deadlines in lockstep");
    assert!(r["timing"]["round_trip"].is_null(), "no round trip in-process");
    assert_eq!(r["deadlines"]["misses"], 0);
    assert!(
        stderr.contains("exchange"),
        "the summary goes to stderr with --json: {stderr}"
    );

    // the metrics are the simulator's, bit for bit
    let sim = pkm(&[
        "simulate",
        "paper-s1",
        "--controller",
        "adaptive-tsm",
        "--duration",
        "1",
        "--json",
        "--quiet",
        "--out",
        dir.path().join("sim").to_str().unwrap(),
    ]);
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let s: Value = serde_json::from_slice(&sim.stdout).unwrap();
    let m = &s["runs"][0]["metrics"];
    for f in common::controller_fields() {
        assert_eq!(r["tracking"][&f], m[&f], "{f}");
    }
    assert_eq!(r["tracking"]["samples"], 1_000);
    assert_eq!(r["tracking"]["window_s"], serde_json::json!([0.0, 1.0]));
    assert_eq!(r["tracking"]["span_s"], serde_json::json!([0.0, 1.0]));
    assert_eq!(
        r["estimates"], s["runs"][0]["estimates"],
        "the estimates are the simulator's"
    );
    assert!(r["estimates"]["final_value"][0].as_f64().unwrap() > 0.0);
    assert!(
        r["tracking_steady"].is_null(),
        "[80, 100] s is past the run: n/a, not zeros"
    );

    // the replay beside the report holds the run's motion: the simulator's, frame for frame
    let page = out_path.with_extension("replay.html");
    assert_eq!(r["replay"], page.display().to_string());
    let rt = pkm_sim::replay::read_embedded(&std::fs::read_to_string(&page).unwrap()).unwrap();
    let sim =
        pkm_sim::replay::read_embedded(&std::fs::read_to_string(dir.path().join("sim/replay.html")).unwrap()).unwrap();
    assert_eq!(rt.header.frames, 100, "1 s at 100 Hz");
    assert_eq!(rt.header.runs[0].label, "Adaptive TSM");
    assert!(
        !rt.header.runs[0].has_true_pose,
        "the controller does not see the true pose"
    );
    for (name, run) in [("t", None), ("x_desired", None), ("q", Some(0))] {
        assert_eq!(rt.block(name, run), sim.block(name, run), "{name}");
    }
    let (a, b) = (
        rt.block("x_measured", Some(0)).unwrap(),
        sim.block("x_measured", Some(0)).unwrap(),
    );
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= 1e-6 * y.abs().max(1.0), "{x} vs {y}");
    }

    // and `--replay none` writes none
    let quiet = dir.path().join("none.json");
    let out = rt_lockstep("Adaptive TSM", "0.05", &quiet, &["--replay", "none"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(report(&quiet)["replay"].is_null());
    assert!(!quiet.with_extension("replay.html").exists());
}

#[test]
fn bad_input_is_named_and_rejected() {
    let rt = |extra: &[&str]| {
        let mut a = vec!["rt", "--scenario", "paper-s1", "--duration", "0.1"];
        if !extra.contains(&"--controller") {
            a.extend_from_slice(&["--controller", "tsm"]);
        }
        a.extend_from_slice(extra);
        pkm(&a)
    };
    for (extra, want) in [
        (&["--watchdog", "0"][..], "--watchdog: watchdog_periods = 0"),
        (&["--max-misses", "0"], "--max-misses: overrun.consecutive = 0"),
        (&["--torque-limit=-1"], "--torque-limit: torque_max = -1"),
        (&["--torque-limit", "NaN"], "--torque-limit: torque_max = NaN"),
        (&["--velocity-limit", "0"], "--velocity-limit: qd_max = 0"),
        (&["--torque-rate-limit", "0"], "--torque-rate-limit"),
        (&["--tracking-limit=-0.1"], "--tracking-limit"),
        (&["--damping=-2"], "--damping: safe_torque.gain = -2"),
        (&["--position-margin=-0.1"], "--position-margin"),
        (&["--position-margin=-2"], "--position-margin"),
        (&["--grace=-1"], "--grace = -1"),
        (&["--stop-hold", "inf"], "--stop-hold = inf"),
        (&["--connect-timeout", "0"], "--connect-timeout = 0"),
        (&["--spin-us=-5"], "--spin-us = -5"),
        (&["--wait", "spin=0"], "--wait spin=0: allowed"),
        (&["--wait", "busy"], "--wait busy: allowed auto, sleep, spin=US"),
        (&["--calibration-ms", "0"], "--calibration-ms = 0"),
        (&["--rate", "0"], "--rate = 0: allowed 1 to 100000 Hz"),
        (&["--rate", "200000"], "--rate = 200000"),
        (&["--reply-wait-us=-1"], "--reply-wait-us = -1"),
        (&["--controller", "nope"], "not in scenario paper-s1"),
        (
            &["--plant", "tcp://x:1"],
            "allowed `sim`, `udp://HOST:PORT` or `ethercat://IFACE`",
        ),
        (
            &["--plant", "udp://127.0.0.1"],
            "--plant udp://127.0.0.1: cannot resolve the plant's address",
        ),
    ] {
        let o = rt(extra);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(want), "{extra:?}: want {want:?} in {err}");
        assert_eq!(err.lines().filter(|l| l.starts_with("error:")).count(), 1, "{err}");
    }
    let serve = |extra: &[&str]| {
        let mut a = vec!["plant", "serve", "--scenario", "paper-s1"];
        if !extra.contains(&"--bind") {
            a.extend_from_slice(&["--bind", "127.0.0.1:0"]);
        }
        a.extend_from_slice(extra);
        pkm(&a)
    };
    for (extra, want) in [
        (&["--command-timeout-ms", "0"][..], "--command-timeout-ms = 0"),
        (&["--stale-ms=-1"], "--stale-ms = -1"),
        (&["--delay-us=-1"], "--delay-us = -1"),
        (&["--delay-every", "3"], "--delay-us: delay_ns = 0"),
        (&["--brake", "damping", "--damping=-1"], "--damping: brake.gain = -1"),
        (&["--max-run=-1"], "--max-run: max_run_s = -1"),
        (&["--rate", "0"], "--rate = 0"),
        (&["--wait", "spin=-1"], "--wait spin=-1: allowed"),
        (&["--bind", "300.0.0.1:0"], "300.0.0.1:0"),
    ] {
        let o = serve(extra);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(want), "{extra:?}: want {want:?} in {err}");
    }
}

#[test]
fn require_rt_and_an_absent_plant_fail_with_exit_1() {
    let o = pkm(&[
        "rt",
        "--scenario",
        "paper-s1",
        "--controller",
        "tsm",
        "--duration",
        "0.1",
        "--no-rt",
        "--require-rt",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--require-rt"));
    // nobody listening: a clear message, exit 1
    let silent = UdpSocket::bind("127.0.0.1:0").unwrap();
    let o = pkm(&[
        "rt",
        "--scenario",
        "paper-s1",
        "--controller",
        "tsm",
        "--duration",
        "0.1",
        "--no-rt",
        "--lockstep",
        "--connect-timeout",
        "0.2",
        "--plant",
        &format!("udp://{}", silent.local_addr().unwrap()),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no answer from the plant"), "{err}");
    assert!(err.contains("for a robot with 4 joints"), "{err}");
}

fn command(session: u32, seq: u32, flags: u8, ack_tick: u64, torque: Vector4<f64>) -> Vec<u8> {
    let c = CommandMsg::<4> {
        flags,
        session,
        seq,
        timestamp_ns: 0,
        ack_tick,
        torque,
    };
    let mut b = [0u8; MAX_DATAGRAM];
    let n = encode_command(&c, &mut b);
    b[..n].to_vec()
}

/// A controller on a raw socket.
struct Raw {
    sock: UdpSocket,
    buf: [u8; 512],
}

impl Raw {
    fn new(addr: &str) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.connect(addr).unwrap();
        sock.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        Self { sock, buf: [0; 512] }
    }

    fn send(&self, d: &[u8]) {
        self.sock.send(d).unwrap();
    }

    /// Sends and returns the answer.
    fn ask(&mut self, d: &[u8]) -> MeasurementMsg<4> {
        self.send(d);
        let n = self.sock.recv(&mut self.buf).expect("an answer");
        decode_measurement::<4>(&self.buf[..n]).unwrap()
    }
}

#[test]
fn the_plant_applies_the_protocol_rules() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(["plant", "serve", "--scenario", "paper-s1", "--bind", "127.0.0.1:0"])
        .args([
            "--lockstep",
            "--once",
            "--json",
            "--no-rt",
            "--command-timeout-ms",
            "30000",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // with --json the address is on stderr: stdout holds the JSON document only
    let mut err_lines = BufReader::new(child.stderr.take().unwrap());
    let mut head = String::new();
    let addr = loop {
        let mut line = String::new();
        assert!(
            err_lines.read_line(&mut line).unwrap() > 0,
            "no address on stderr:\n{head}"
        );
        if let Some(a) = line.trim().strip_prefix("listening on udp://") {
            break a.to_string();
        }
        head.push_str(&line);
    };
    let err = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err_lines.read_to_string(&mut s);
        s
    });
    let mut out = child.stdout.take().unwrap();

    let mut a = Raw::new(&addr);
    let b = Raw::new(&addr);
    let s = 0xC0FFEE;
    let zero = Vector4::zeros();
    let good = command(s, 0, CMD_START, 0, zero);
    let mut bad_magic = good.clone();
    bad_magic[1] = b'Q';
    let mut bad_version = good.clone();
    bad_version[4] = 7;
    let bad_length = good[..40].to_vec();
    let mut bad_crc = good.clone();
    bad_crc[40] ^= 0x10;
    let three = {
        let c = CommandMsg::<3> {
            flags: CMD_START,
            session: s,
            seq: 0,
            timestamp_ns: 0,
            ack_tick: 0,
            torque: nalgebra::Vector3::zeros(),
        };
        let mut buf = [0u8; MAX_DATAGRAM];
        let n = encode_command(&c, &mut buf);
        buf[..n].to_vec()
    };
    let no_session = command(s, 0, 0, 0, zero); // not a START, no session yet
    let session_zero = command(0, 0, CMD_START, 0, zero); // 0 is not a session id
    for d in [
        &bad_magic,
        &bad_version,
        &bad_length,
        &bad_crc,
        &three,
        &no_session,
        &session_zero,
    ] {
        a.send(d);
    }

    // START carries a torque: it is not applied
    let m0 = a.ask(&command(s, 0, CMD_START, 0, Vector4::repeat(30.0)));
    assert_eq!((m0.session, m0.ack, m0.tick), (s, 0, 0));
    assert_eq!(m0.flags & MEAS_RESET, MEAS_RESET);
    let m1 = a.ask(&command(s, 1, 0, 0, zero));
    assert_eq!(
        (m1.ack, m1.tick, m1.seq),
        (1, 1, 1),
        "one period per command, answers numbered from 0"
    );

    // while the session is live: another address may neither start nor command
    b.send(&command(0xBEEF, 0, CMD_START, 0, zero));
    b.send(&command(s, 2, 0, 1, zero));
    // a restart of the live session with seq 0 is an old datagram (a delayed copy of START)
    a.send(&command(s, 0, CMD_START, 0, zero));
    // a restart with the next sequence number is one: the plant resets
    let r0 = a.ask(&command(s, 2, CMD_START, 0, zero));
    assert_eq!((r0.tick, r0.seq, r0.flags & MEAS_RESET), (0, 0, MEAS_RESET));
    assert_eq!((r0.q, r0.qd), (m0.q, m0.qd));
    let r1 = a.ask(&command(s, 3, 0, 0, zero));
    assert_eq!((r1.q, r1.qd), (m1.q, m1.qd), "START's 30 N·m had not been applied");

    // a new session id from the same address replaces the live session
    let s2 = 0xD00D;
    let n0 = a.ask(&command(s2, 0, CMD_START, 0, zero));
    assert_eq!((n0.session, n0.tick), (s2, 0));
    // ... and the old one is gone
    a.send(&command(s, 4, 0, 1, zero));

    // 101 applied commands, each from the last measurement
    let mut tick = 0;
    for seq in 1..=101u32 {
        let m = a.ask(&command(s2, seq, 0, tick, Vector4::repeat(0.1)));
        assert_eq!(m.flags, 0);
        tick = m.tick;
    }
    assert_eq!(tick, 101);
    // duplicate, out of order, non-finite: not answered, not applied
    a.send(&command(s2, 101, 0, tick, zero));
    a.send(&command(s2, 50, 0, tick, zero));
    a.send(&command(s2, 102, 0, tick, Vector4::new(0.0, f64::NAN, 0.0, 0.0)));
    // stale (computed from tick 0, more than 10 ms = 100 periods ago) and from the future:
    // answered with the STALE flag, not applied, the plant does not advance
    let st = a.ask(&command(s2, 103, 0, 0, Vector4::repeat(100.0)));
    assert_eq!((st.ack, st.tick, st.flags), (103, 101, MEAS_STALE));
    let fu = a.ask(&command(s2, 104, 0, 999, Vector4::repeat(100.0)));
    assert_eq!((fu.ack, fu.tick, fu.flags), (104, 101, MEAS_STALE));
    // a stale command uses up its sequence number
    a.send(&command(s2, 104, 0, tick, zero));
    let ok = a.ask(&command(s2, 105, 0, tick, zero));
    assert_eq!((ok.tick, ok.flags), (102, 0));
    // STOP: the brake, then the plant exits (--once)
    let stop = a.ask(&command(s2, 106, CMD_STOP, ok.tick, Vector4::repeat(50.0)));
    assert_eq!(stop.flags & MEAS_BRAKE, MEAS_BRAKE);
    assert_eq!(stop.tick, 102, "STOP's torque is not applied");

    let status = child.wait().unwrap();
    assert!(status.success());
    let mut rest = String::new();
    out.read_to_string(&mut rest).unwrap();
    let stderr = err.join().unwrap();
    let summary: Value = serde_json::from_str(&rest)
        .unwrap_or_else(|e| panic!("stdout of `pkm plant serve --json` is not one JSON document ({e}):\n{rest}"));
    let p = &summary["plant_server"];
    let r = &p["rejected"];
    for (k, v) in [
        ("bad_magic", 1),
        ("bad_version", 1),
        ("bad_length", 1),
        ("bad_checksum", 1),
        ("bad_joints", 1),
        ("wrong_session", 5),
        ("duplicate", 2),
        ("out_of_order", 2),
        ("non_finite", 1),
        ("stale", 2),
    ] {
        assert_eq!(r[k], v, "{k}: {r:#}\n{stderr}");
    }
    assert_eq!(p["applied"], 1 + 1 + 101 + 1, "{p:#}");
    assert_eq!(p["sessions"], 3);
    let ends: Vec<&str> = p["session_reports"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["end"].as_str().unwrap())
        .collect();
    assert_eq!(
        ends,
        [
            "replaced by a new session",
            "replaced by a new session",
            "stopped by the controller"
        ]
    );
    assert_eq!(p["session_reports"][2]["ticks"], 102);
    assert!(stderr.contains("rejected a datagram from"), "{stderr}");
}
