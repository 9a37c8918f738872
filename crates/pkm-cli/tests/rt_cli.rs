//! `pkm rt` against the in-process simulation (safe stops on limit violations with their
//! cause, the report's contents, bad input) and `pkm plant serve` receiving malformed,
//! foreign, duplicated, out-of-order, stale and non-finite datagrams on a socket.

use std::io::{BufRead, BufReader, Read};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use nalgebra::Vector4;
use pkm_rt::protocol::{
    decode_measurement, encode_command, CommandMsg, CMD_START, CMD_STOP, MAX_DATAGRAM, MEAS_BRAKE, MEAS_RESET,
};
use serde_json::Value;

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn pkm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pkm")).args(args).output().unwrap()
}

fn report(p: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("report written")).unwrap()
}

#[test]
fn torque_limit_violation_stops_safely_with_the_cause() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("r.json");
    let out = pkm(&[
        "rt",
        "--scenario",
        "paper-s1",
        "--controller",
        "tsm",
        "--duration",
        "1",
        "--no-rt",
        "--torque-limit",
        "0.2",
        "--out",
        out_path.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("safe stop at t = ") && stderr.contains("torque limit"),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("SAFE STOP"), "{stdout}");
    let r = report(&out_path);
    assert_eq!(r["status"]["status"], "safe-stop");
    assert_eq!(r["status"]["cause_kind"], "torque-limit");
    assert!(r["status"]["cause"].as_str().unwrap().contains("limit ±0.200 N·m"));
    assert!(r["status"]["t_s"].as_f64().is_some());
    assert_eq!(r["status"]["safe_torque"].as_array().unwrap().len(), 4);
    assert!(r["timing"]["lateness"].is_object());
}

#[test]
fn velocity_limit_violation_stops_safely_with_the_cause() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("r.json");
    let out = pkm(&[
        "rt",
        "--scenario",
        "paper-s1",
        "--controller",
        "Adaptive TSM",
        "--duration",
        "2",
        "--no-rt",
        "--velocity-limit",
        "0.05",
        "--safe-stop",
        "zero",
        "--out",
        out_path.to_str().unwrap(),
    ]);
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
}

#[test]
fn in_process_run_writes_the_full_report() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("sub/r.json");
    let out = pkm(&[
        "rt",
        "--scenario",
        "paper-s1",
        "--controller",
        "augmented-pd",
        "--duration",
        "1",
        "--overrun",
        "continue",
        "--json",
        "--out",
        out_path.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let r: Value = serde_json::from_slice(&out.stdout).expect("--json prints the report");
    assert_eq!(r, report(&out_path));
    assert_eq!(r["plant"], "in-process simulation");
    assert_eq!(r["rate_hz"], 10_000);
    // each RT item applied or refused with a reason; never fatal without --require-rt
    let items = r["rt_setup"].as_array().unwrap();
    assert_eq!(items.len(), 4, "{items:#?}");
    for i in items {
        let d = i["detail"].as_str().unwrap();
        assert!(d.starts_with("applied") || d.starts_with("refused: "), "{d}");
    }
    assert!(r["environment"]["kernel"].as_str().unwrap().contains("Linux"));
    for q in ["lateness", "period", "compute", "plant_io", "cycle_busy"] {
        assert!(r["timing"][q]["count"].as_u64().unwrap() > 5_000, "{q}");
    }
    assert!(r["timing"]["round_trip"].is_null(), "no round trip in-process");
    let samples = r["tracking"]["samples"].as_u64().unwrap();
    assert!((990..=1000).contains(&samples), "{samples}");
    assert!(r["tracking"]["rmse_q_deg"].as_f64().unwrap() < 0.1);
    assert!(stderr.contains("lateness"), "the summary goes to stderr with --json");
}

#[test]
fn bad_input_and_require_rt() {
    let _g = serial();
    let o = pkm(&[
        "rt",
        "--scenario",
        "paper-s1",
        "--controller",
        "nope",
        "--duration",
        "0.1",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not in scenario paper-s1"));
    let o = pkm(&[
        "rt",
        "--scenario",
        "paper-s1",
        "--controller",
        "tsm",
        "--plant",
        "tcp://x:1",
    ]);
    assert_eq!(o.status.code(), Some(2));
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
        "--connect-timeout",
        "0.2",
        "--plant",
        &format!("udp://{}", silent.local_addr().unwrap()),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no answer from the plant"));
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

#[test]
fn plant_rejects_and_counts_malformed_datagrams() {
    let _g = serial();
    let mut child = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(["plant", "serve", "--scenario", "paper-s1", "--bind", "127.0.0.1:0"])
        .args(["--once", "--json", "--no-rt", "--command-timeout-ms", "2000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr_pipe = child.stderr.take().unwrap();
    let err = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr_pipe.read_to_string(&mut s);
        s
    });
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on udp://")
        .expect("address")
        .to_string();

    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(&addr).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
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
        let mut b = [0u8; MAX_DATAGRAM];
        let n = encode_command(&c, &mut b);
        b[..n].to_vec()
    };
    let no_session = command(s, 0, 0, 0, zero); // not a START, no session yet
    for d in [&bad_magic, &bad_version, &bad_length, &bad_crc, &three, &no_session] {
        sock.send(d).unwrap();
    }
    // a valid session start is answered with the initial measurement
    sock.send(&good).unwrap();
    let mut buf = [0u8; 512];
    let n = sock.recv(&mut buf).unwrap();
    let m = decode_measurement::<4>(&buf[..n]).unwrap();
    assert_eq!((m.session, m.ack, m.tick), (s, 0, 0));
    assert_eq!(m.flags & MEAS_RESET, MEAS_RESET);
    // in order: answered; duplicate and out of order: not
    sock.send(&command(s, 5, 0, 0, zero)).unwrap();
    let n = sock.recv(&mut buf).unwrap();
    let m = decode_measurement::<4>(&buf[..n]).unwrap();
    assert_eq!(m.ack, 5);
    sock.send(&command(s, 5, 0, 0, zero)).unwrap(); // duplicate
    sock.send(&command(s, 3, 0, 0, zero)).unwrap(); // out of order
    sock.send(&command(s, 6, 0, 0, Vector4::new(0.0, f64::NAN, 0.0, 0.0)))
        .unwrap(); // non-finite
    sock.send(&command(s ^ 1, 7, 0, 0, zero)).unwrap(); // another session
                                                        // stale: computed from tick 0, which is > 10 ms old after 50 ms
    std::thread::sleep(Duration::from_millis(50));
    sock.send(&command(s, 8, 0, 0, Vector4::repeat(100.0))).unwrap();
    let n = sock.recv(&mut buf).unwrap();
    let m = decode_measurement::<4>(&buf[..n]).unwrap();
    assert_eq!(m.ack, 8, "a stale command is answered (not applied)");
    assert!(m.tick > 300, "the plant advanced in real time: tick {}", m.tick);
    sock.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    assert!(sock.recv(&mut buf).is_err(), "nothing else was answered");
    sock.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    sock.send(&command(s, 9, CMD_STOP, m.tick, zero)).unwrap();
    let n = sock.recv(&mut buf).unwrap();
    let m = decode_measurement::<4>(&buf[..n]).unwrap();
    assert_eq!(m.flags & MEAS_BRAKE, MEAS_BRAKE);

    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "plant did not exit after STOP");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(status.success());
    let mut rest = String::new();
    out.read_to_string(&mut rest).unwrap();
    let stderr = err.join().unwrap();
    let summary: Value = serde_json::from_str(rest.lines().find(|l| l.starts_with('{')).expect("summary")).unwrap();
    let r = &summary["plant_server"]["rejected"];
    for (k, v) in [
        ("bad_magic", 1),
        ("bad_version", 1),
        ("bad_length", 1),
        ("bad_checksum", 1),
        ("bad_joints", 1),
        ("wrong_session", 2),
        ("duplicate", 1),
        ("out_of_order", 1),
        ("non_finite", 1),
        ("stale", 1),
    ] {
        assert_eq!(r[k], v, "{k}: {r:#}\n{stderr}");
    }
    assert_eq!(summary["plant_server"]["applied"], 1, "only seq 5 was applied");
    assert!(stderr.contains("rejected a datagram from"), "{stderr}");
}
