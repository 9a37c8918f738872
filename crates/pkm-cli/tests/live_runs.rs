//! `pkm simulate --record / --live` and `pkm plant serve --record`, end to end through the
//! binary: the simulation's recording holds every control step, and at the rows of the run's
//! CSV series the same values to the last digit (read with the `mcap` crate); a live
//! simulation serves its frames to a Foxglove-protocol client (tungstenite); a lockstep plant
//! server's recording holds one message per period; bad combinations are refused with one
//! line and exit 2. Nothing here asserts wall-clock timing.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::{json, Value};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

fn pkm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pkm"))
}

/// Every message of the recording: topic → cycle → payload.
fn read_mcap(path: &Path) -> BTreeMap<String, BTreeMap<u64, Value>> {
    let buf = std::fs::read(path).unwrap();
    let mut out: BTreeMap<String, BTreeMap<u64, Value>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        let cycle = v["cycle"].as_u64().unwrap();
        assert_eq!(m.log_time, cycle * 100_000, "log time of cycle {cycle} (10 kHz)");
        let prev = out.entry(m.channel.topic.clone()).or_default().insert(cycle, v);
        assert!(prev.is_none(), "{} cycle {cycle} twice", m.channel.topic);
    }
    out
}

/// The rest of a child's stderr, read on a thread (so that the child never blocks on it).
fn read_rest(mut err: BufReader<std::process::ChildStderr>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    })
}

/// A Foxglove WebSocket client of the live server at `addr`, subscribed to every channel it
/// advertises (subscription `100 + channel id`); returns it and the topics by channel id.
fn subscribe_all(addr: &str) -> (WebSocket<TcpStream>, BTreeMap<u64, String>) {
    let (mut ws, topics) = advertised(addr);
    subscribe(&mut ws, &topics);
    (ws, topics)
}

/// A Foxglove WebSocket client of the live server at `addr`, once the server advertised its
/// channels (not subscribed yet); the topics by channel id.
fn advertised(addr: &str) -> (WebSocket<TcpStream>, BTreeMap<u64, String>) {
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.websocket.v1".parse().unwrap());
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    let (mut ws, _) = tungstenite::client(req, stream).unwrap();
    let mut topics = BTreeMap::new();
    while topics.is_empty() {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                for ch in v["channels"].as_array().unwrap() {
                    topics.insert(ch["id"].as_u64().unwrap(), ch["topic"].as_str().unwrap().to_string());
                }
            }
        }
    }
    (ws, topics)
}

/// Subscribes to every channel of `topics` (subscription `100 + channel id`).
fn subscribe(ws: &mut WebSocket<TcpStream>, topics: &BTreeMap<u64, String>) {
    let subs: Vec<Value> = topics
        .keys()
        .map(|id| json!({ "id": 100 + id, "channelId": id }))
        .collect();
    ws.send(Message::text(
        json!({ "op": "subscribe", "subscriptions": subs }).to_string(),
    ))
    .unwrap();
}

/// The subscription and the JSON payload of a binary message-data frame.
fn message_data(b: &[u8]) -> (u64, Value) {
    assert_eq!(b[0], 1, "message data");
    let sub = u32::from_le_bytes(b[1..5].try_into().unwrap()) as u64;
    (sub, serde_json::from_slice(&b[13..]).unwrap())
}

/// A lockstep `pkm rt` of 0.2 s of paper-s1 with adaptive TSM against the plant server at
/// `udp`, its report in `out`; it must succeed.
fn rt_against_plant(udp: &str, out: &Path) {
    let rt = pkm()
        .args([
            "rt",
            "--scenario",
            "paper-s1",
            "--controller",
            "Adaptive TSM",
            "--plant",
        ])
        .arg(format!("udp://{udp}"))
        .args(["--lockstep", "--no-rt", "--duration", "0.2", "--quiet", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(rt.status.success(), "{}", String::from_utf8_lossy(&rt.stderr));
}

fn num(v: &Value) -> f64 {
    // null is what the CSV writes as NaN
    v.as_f64().unwrap_or(f64::NAN)
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn a_recorded_simulation_holds_every_step_and_equals_its_csv_series() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("sim.mcap");
    let out = pkm()
        .args([
            "simulate",
            "paper-s1",
            "--controller",
            "Adaptive TSM",
            "--duration",
            "0.2",
            "--quiet",
        ])
        .arg("--out")
        .arg(dir.path().join("run"))
        .arg("--record")
        .arg(&rec)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("recorded 10000 messages"), "{stderr}");
    let m = read_mcap(&rec);
    let topics: Vec<&str> = m.keys().map(String::as_str).collect();
    assert_eq!(
        topics,
        [
            "/pkm/controller",
            "/pkm/joints",
            "/pkm/pose",
            "/pkm/timing",
            "/pkm/truth"
        ]
    );
    // every control step: 0.2 s at 10 kHz
    for (topic, msgs) in &m {
        assert_eq!(msgs.len(), 2_000, "{topic}");
        assert_eq!(
            msgs.keys().copied().collect::<Vec<_>>(),
            (0..2_000).collect::<Vec<u64>>(),
            "{topic}"
        );
    }
    let csv = std::fs::read_to_string(dir.path().join("run/series-adaptive-tsm.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{name} in {header:?}"))
    };
    // CSV columns → (topic, field, index)
    let mut map: Vec<(usize, &str, &str, usize)> = Vec::new();
    let pose = ["x", "y", "z", "alpha"];
    for i in 0..4 {
        map.push((col(&format!("qd{}", i + 1)), "/pkm/joints", "q_d", i));
        map.push((col(&format!("q{}", i + 1)), "/pkm/joints", "q", i));
        map.push((col(&format!("eq{}", i + 1)), "/pkm/joints", "e_q", i));
        map.push((col(&format!("tau{}", i + 1)), "/pkm/joints", "tau", i));
        map.push((col(&format!("Xd_{}", pose[i])), "/pkm/pose", "x_d", i));
        map.push((col(&format!("X_{}", pose[i])), "/pkm/pose", "x", i));
        map.push((col(&format!("eX_{}", pose[i])), "/pkm/pose", "e_c", i));
        map.push((col(&format!("s{}", i + 1)), "/pkm/controller", "s", i));
    }
    for (i, n) in pkm_model::PARAM_NAMES.iter().enumerate() {
        map.push((col(&format!("theta_{n}")), "/pkm/controller", "theta", i));
    }
    assert_eq!(map.len() + 1, header.len(), "every column compared");
    let mut rows = 0;
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let cycle = (v[0] * 1e4).round() as u64;
        assert!(same(num(&m["/pkm/joints"][&cycle]["t"]), v[0]), "t at cycle {cycle}");
        for &(c, topic, field, i) in &map {
            let got = num(&m[topic][&cycle][field][i]);
            assert!(
                same(got, v[c]),
                "{} at cycle {cycle}: CSV {} vs MCAP {topic}.{field}[{i}] {got}",
                header[c],
                v[c]
            );
        }
        rows += 1;
    }
    assert_eq!(rows, 200, "the CSV holds the 1 kHz record rate");
    // the run's description inside it
    let show = pkm().args(["log", "show", "--json"]).arg(&rec).output().unwrap();
    assert!(show.status.success(), "{}", String::from_utf8_lossy(&show.stderr));
    let s: Value = serde_json::from_slice(&show.stdout).unwrap();
    assert_eq!(s["messages"], 10_000);
    assert_eq!(s["metadata"]["run"]["controller"], "Adaptive TSM");
    assert_eq!(s["metadata"]["run"]["plant"], "simulated (pkm simulate)");
    assert!(s["metadata"]["gains"]["k1"].is_string(), "{s}");
    assert_eq!(s["attachments"], json!(["scenario.toml"]));
}

#[test]
fn a_recording_of_several_runs_is_one_file_per_run() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s1.mcap");
    let out = pkm()
        .args([
            "simulate",
            "paper-s1",
            "--controller",
            "pd",
            "--controller",
            "tsm",
            "--duration",
            "0.05",
            "--quiet",
        ])
        .arg("--out")
        .arg(dir.path().join("run"))
        .arg("--record")
        .arg(&rec)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut files: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".mcap"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 2, "{files:?}");
    for f in &files {
        assert!(f.starts_with("s1-"), "{f}");
        let m = read_mcap(&dir.path().join(f));
        assert_eq!(m["/pkm/joints"].len(), 500, "{f}");
    }
}

#[test]
fn a_live_simulation_serves_its_frames() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = pkm()
        .args([
            "simulate",
            "paper-s1",
            "--controller",
            "Adaptive TSM",
            "--duration",
            "0.3",
            "--quiet",
        ])
        .args([
            "--live",
            "127.0.0.1:0",
            "--live-wait",
            "120",
            "--pace",
            "max",
            "--live-rate",
            "1000",
        ])
        .arg("--out")
        .arg(dir.path().join("run"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (_, addr, rest) = live_address(&mut child);
    let (mut ws, topics) = subscribe_all(&addr);
    assert_eq!(
        topics.values().map(String::as_str).collect::<Vec<_>>(),
        [
            "/pkm/joints",
            "/pkm/pose",
            "/pkm/controller",
            "/pkm/timing",
            "/pkm/truth"
        ]
    );
    let mut cycles: BTreeMap<u64, Vec<u64>> = BTreeMap::new();
    loop {
        match ws.read() {
            Ok(Message::Binary(b)) => {
                let (sub, v) = message_data(&b);
                let truth = &v["q"];
                if sub == 105 {
                    assert_eq!(truth.as_array().unwrap().len(), 4);
                }
                cycles.entry(sub).or_default().push(v["cycle"].as_u64().unwrap());
            }
            Ok(_) => {}
            Err(_) => break, // the run ended: the server closed
        }
    }
    let status = child.wait().unwrap();
    let log = rest.join().unwrap();
    assert!(status.success(), "{log}");
    // the run started once the client subscribed, so it saw every decimated frame (1 kHz of
    // 10 kHz: every 10th cycle), in order, on every channel
    for id in 1..=5u64 {
        let c = &cycles[&(100 + id)];
        assert_eq!(c.len(), 300, "channel {id}: {log}");
        assert!(c.iter().enumerate().all(|(i, &k)| k == 10 * i as u64), "channel {id}");
    }
}

/// The `live: ws://…` line a child prints, the address on it, and a reader of the rest of its
/// stderr.
fn live_address(child: &mut std::process::Child) -> (String, String, std::thread::JoinHandle<String>) {
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    let addr = loop {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "no live line");
        if let Some(rest) = line.strip_prefix("live: ws://") {
            break rest.split('/').next().unwrap().to_string();
        }
    };
    (line, addr, read_rest(err))
}

/// The status a `setParameters` of `name` to `value` is answered with: level, message.
fn set_parameter(ws: &mut WebSocket<TcpStream>, name: &str, value: Value) -> (u64, String) {
    ws.send(Message::text(
        json!({ "op": "setParameters", "id": "t", "parameters": [{ "name": name, "value": value }] }).to_string(),
    ))
    .unwrap();
    loop {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "status" {
                return (v["level"].as_u64().unwrap(), v["message"].as_str().unwrap().to_string());
            }
        }
    }
}

#[test]
fn a_simulation_tuned_live_equals_the_simulation_of_its_saved_gains() {
    let dir = tempfile::tempdir().unwrap();
    let show = pkm().args(["scenario", "show", "paper-s1"]).output().unwrap();
    assert!(show.status.success());
    // no ramp: a change is applied whole at the step the audit log names
    let scenario = dir.path().join("tunable.toml");
    let mut text = String::from_utf8(show.stdout).unwrap();
    text.push_str("\n[tuning]\nramp_s = 0.0\n[tuning.gains]\nk1 = { min = 500.0, max = 2000.0 }\n");
    std::fs::write(&scenario, text).unwrap();
    let saved = dir.path().join("saved.toml");
    let simulate = |file: &Path, out: &str| {
        let mut c = pkm();
        c.arg("simulate")
            .arg(file)
            .args([
                "--controller",
                "Adaptive TSM",
                "--duration",
                "0.2",
                "--quiet",
                "--replay",
                "none",
            ])
            .arg("--out")
            .arg(dir.path().join(out));
        c
    };
    let mut child = simulate(&scenario, "tuned")
        .args([
            "--live",
            "127.0.0.1:0",
            "--live-wait",
            "120",
            "--pace",
            "max",
            "--tune",
            "--tune-save",
        ])
        .arg(&saved)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (line, addr, rest) = live_address(&mut child);
    let (mut ws, topics) = advertised(&addr);
    // before subscribing: the run waits for a subscriber, so these come before its first step
    let refused = set_parameter(&mut ws, "/gains/k1", json!(5000.0));
    let accepted = set_parameter(&mut ws, "/gains/k1", json!(1200.0));
    subscribe(&mut ws, &topics);
    while ws.read().is_ok() {} // until the run ends
    let status = child.wait().unwrap();
    let log = rest.join().unwrap();
    assert!(status.success(), "{log}");
    assert!(line.contains("gains tunable"), "{line}");
    assert_eq!(refused.0, 2, "{refused:?}");
    assert!(refused.1.contains("500 to 2000"), "{refused:?}");
    assert_eq!(accepted.0, 0, "{accepted:?}");

    // the audit beside the report, and the report says the gains changed
    let tuned = dir.path().join("tuned");
    let audit: Value = serde_json::from_slice(&std::fs::read(tuned.join("tuning.json")).unwrap()).unwrap();
    let changes = audit["changes"].as_array().unwrap();
    assert_eq!(changes.len(), 1, "{audit}");
    let c = &changes[0];
    assert_eq!(
        (&c["cycle"], &c["gain"], &c["old"], &c["new"]),
        (&json!(0), &json!("k1"), &json!(1000.0), &json!(1200.0))
    );
    assert!(c["client"].as_str().unwrap().starts_with("127.0.0.1:"), "{c}");
    assert_eq!(audit["refused"][0]["value"], json!(5000.0));
    let report = std::fs::read_to_string(tuned.join("report.md")).unwrap();
    assert!(
        report.contains("Gains tuned while the run went") && report.contains("| 0 | 0 | k1 | 1000.0 | 1200.0 |"),
        "{report}"
    );

    // the run equals `pkm simulate` of the gains saved at its end, and not the untuned one
    let csv = |d: &str| std::fs::read(dir.path().join(d).join("series-adaptive-tsm.csv")).unwrap();
    let again = simulate(&saved, "saved").output().unwrap();
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert!(
        csv("tuned") == csv("saved"),
        "the tuned run differs from the simulation of its saved gains"
    );
    let plain = simulate(&scenario, "plain").output().unwrap();
    assert!(plain.status.success());
    assert!(csv("tuned") != csv("plain"), "the change made no difference");
}

fn one_line_refusal(args: &[&str], what: &str) {
    let out = pkm().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    assert!(err.contains(what), "{args:?}: {err}");
}

#[test]
fn bad_combinations_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let o = out.to_str().unwrap();
    let sim = [
        "simulate",
        "paper-s1",
        "--controller",
        "Adaptive TSM",
        "--duration",
        "0.1",
        "--out",
        o,
    ];
    one_line_refusal(&[&sim[..], &["--tune"]].concat(), "--tune: needs --live");
    one_line_refusal(
        &[&sim[..], &["--live", "127.0.0.1:0", "--tune-save", "x.toml"]].concat(),
        "--tune-save: needs --tune",
    );
    let show = pkm().args(["scenario", "show", "paper-s1"]).output().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = String::from_utf8(show.stdout).unwrap();
    std::fs::write(&bad, format!("{text}\n[tuning.gains]\ngamma = {{ max = 1.5 }}\n")).unwrap();
    let line = format!(
        "bad.toml:{}: invalid value for `tuning.gains.gamma`",
        text.lines().count() + 3
    );
    let bad_sim = [&["simulate", bad.to_str().unwrap()], &sim[2..]].concat();
    one_line_refusal(&[&bad_sim[..], &["--live", "127.0.0.1:0", "--tune"]].concat(), &line);
    assert!(!out.exists(), "nothing is written for a refused run");
    one_line_refusal(
        &[
            "simulate",
            "paper-s1",
            "--duration",
            "0.1",
            "--out",
            o,
            "--live",
            "127.0.0.1:0",
        ],
        "--live: shows one run",
    );
    one_line_refusal(
        &[
            "simulate",
            "paper-s1",
            "--controller",
            "pd",
            "--duration",
            "0.1",
            "--out",
            o,
            "--pace",
            "2",
        ],
        "--pace: needs --live or --record",
    );
    one_line_refusal(
        &[
            "simulate",
            "paper-s1",
            "--controller",
            "pd",
            "--duration",
            "0.1",
            "--out",
            o,
            "--live",
            "127.0.0.1:0",
            "--pace",
            "0",
        ],
        "--pace 0",
    );
    one_line_refusal(
        &[
            "simulate",
            "paper-s1",
            "--controller",
            "pd",
            "--duration",
            "0.1",
            "--out",
            o,
            "--live-wait",
            "3",
        ],
        "--live-wait",
    );
    one_line_refusal(
        &[
            "simulate",
            "paper-s1",
            "--controller",
            "pd",
            "--duration",
            "0.1",
            "--out",
            o,
            "--record",
            "x.mcap",
            "--live-rate",
            "0",
        ],
        "--live-rate 0",
    );
    one_line_refusal(
        &[
            "plant",
            "serve",
            "--scenario",
            "paper-s1",
            "--bind",
            "127.0.0.1:0",
            "--no-rt",
            "--live-wait",
            "3",
        ],
        "--live-wait",
    );
    one_line_refusal(
        &[
            "plant",
            "serve",
            "--scenario",
            "paper-s1",
            "--bind",
            "127.0.0.1:0",
            "--no-rt",
            "--live",
            "10.1.2.3:8765",
        ],
        "--token is required",
    );
    assert!(!out.exists(), "nothing written");
    assert!(!Path::new("x.mcap").exists() && !Path::new("x.mcap.partial").exists());
}

#[test]
fn a_lockstep_plant_records_one_message_per_period() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("plant.mcap");
    let mut plant = pkm()
        .args(["plant", "serve", "--scenario", "paper-s1", "--bind", "127.0.0.1:0"])
        .args(["--lockstep", "--no-rt", "--once", "--json", "--record"])
        .arg(&rec)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(plant.stderr.take().unwrap());
    let mut line = String::new();
    let addr = loop {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "the plant did not start");
        if let Some(a) = line.trim().strip_prefix("listening on udp://") {
            break a.to_string();
        }
    };
    let rest = read_rest(err);
    rt_against_plant(&addr, &dir.path().join("rt.json"));
    let mut stdout = String::new();
    plant.stdout.take().unwrap().read_to_string(&mut stdout).unwrap();
    let status = plant.wait().unwrap();
    let log = rest.join().unwrap();
    assert!(status.success(), "{log}");
    let summary: Value = serde_json::from_str(&stdout).unwrap();
    let ticks = summary["plant_server"]["ticks"].as_u64().unwrap();
    // the run and its safe-stop hold, one period per command in lockstep
    assert_eq!(ticks, summary["plant_server"]["applied"].as_u64().unwrap());
    assert!(ticks >= 2_000, "{ticks}");
    assert_eq!(summary["live"]["frames"], ticks, "{summary}");
    assert_eq!(summary["live"]["frames_dropped_in_loop"], 0);
    let m = read_mcap(&rec);
    let topics: Vec<&str> = m.keys().map(String::as_str).collect();
    assert_eq!(topics, ["/plant/state", "/plant/timing"]);
    for (topic, msgs) in &m {
        assert_eq!(msgs.len() as u64, ticks, "{topic}");
        assert_eq!(*msgs.keys().last().unwrap(), ticks - 1, "{topic}");
    }
    let first = &m["/plant/state"][&0];
    assert_eq!(first["tick"], 0);
    assert_eq!(first["mode"], "active");
    assert_eq!(first["q"].as_array().unwrap().len(), 4);
    // the periods of a session are consecutive
    assert!(m["/plant/state"]
        .values()
        .enumerate()
        .all(|(i, v)| v["tick"].as_u64() == Some(i as u64)));
    let show = pkm().args(["log", "show"]).arg(&rec).output().unwrap();
    let text = String::from_utf8_lossy(&show.stdout);
    assert!(show.status.success(), "{text}");
    assert!(text.contains("/plant/state"), "{text}");
}

/// `plant serve --live`: a Foxglove client subscribed before the session sees the plant's
/// true state of every decimated period, in order, and the summary counts what it was sent.
#[test]
fn a_live_plant_serves_its_true_state() {
    let dir = tempfile::tempdir().unwrap();
    let mut plant = pkm()
        .args(["plant", "serve", "--scenario", "paper-s1", "--bind", "127.0.0.1:0"])
        .args(["--lockstep", "--no-rt", "--once", "--json"])
        .args(["--live", "127.0.0.1:0", "--live-rate", "1000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(plant.stderr.take().unwrap());
    let mut line = String::new();
    let (mut udp, mut ws_addr) = (None, None);
    while udp.is_none() || ws_addr.is_none() {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "the plant did not start: {line}");
        if let Some(a) = line.trim().strip_prefix("listening on udp://") {
            udp = Some(a.to_string());
        }
        if let Some(rest) = line.strip_prefix("live: ws://") {
            ws_addr = Some(rest.split('/').next().unwrap().to_string());
        }
    }
    let (udp, ws_addr) = (udp.unwrap(), ws_addr.unwrap());
    let rest = read_rest(err);
    let (mut ws, topics) = subscribe_all(&ws_addr);
    assert_eq!(
        topics.values().map(String::as_str).collect::<Vec<_>>(),
        ["/plant/state", "/plant/timing"]
    );
    // the subscription is in place before the first period: the server answers a ping-like
    // request only after reading it, so a round trip through the socket orders the two
    ws.send(Message::text(
        json!({ "op": "getParameters", "parameterNames": [], "id": "sync" }).to_string(),
    ))
    .unwrap();
    loop {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "parameterValues" {
                break;
            }
        }
    }
    rt_against_plant(&udp, &dir.path().join("rt.json"));
    let state_id = 100 + topics.iter().find(|(_, t)| *t == "/plant/state").unwrap().0;
    let mut ticks_seen = Vec::new();
    loop {
        match ws.read() {
            Ok(Message::Binary(b)) => {
                let (sub, v) = message_data(&b);
                if sub == state_id {
                    assert_eq!(v["q"].as_array().unwrap().len(), 4, "{v}");
                    ticks_seen.push(v["tick"].as_u64().unwrap());
                }
            }
            Ok(_) => {}
            Err(_) => break, // the session ended: the server closed
        }
    }
    let mut stdout = String::new();
    plant.stdout.take().unwrap().read_to_string(&mut stdout).unwrap();
    let status = plant.wait().unwrap();
    let log = rest.join().unwrap();
    assert!(status.success(), "{log}");
    let summary: Value = serde_json::from_str(&stdout).unwrap();
    let ticks = summary["plant_server"]["ticks"].as_u64().unwrap();
    assert!(ticks >= 2_000, "{ticks}");
    assert_eq!(summary["live"]["frames_dropped_in_loop"], 0, "{summary}");
    // 1 kHz of 10 kHz: every 10th period, in order, none missing
    let expected: Vec<u64> = (0..ticks).step_by(10).collect();
    assert_eq!(ticks_seen, expected, "{log}");
}
