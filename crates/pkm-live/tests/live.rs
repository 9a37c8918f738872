//! Lockstep runs of the loop with the live server and the recording on: a Foxglove-protocol
//! client (tungstenite) receives the advertised channels and values equal to the run's
//! records at the same cycles; the MCAP recording holds every cycle, equal to the records to
//! the last digit; hostile clients are disconnected with their reason counted, and a client
//! that never reads leaves the run unchanged. No wall-clock timing is asserted.

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use pkm_live::{record, LiveConfig, LiveSession, RunInfo, ServerLimits};
use pkm_model::AnyRobot;
use pkm_plant::SimPlant;
use pkm_rt::{Limits, NoSleepClock, Record, RunOutcome, RunStatus, Runner, RunnerConfig, SafeTorque, Supervisor};
use pkm_sim::run::{load_robot, Prepared};
use serde_json::{json, Value};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

const LABEL: &str = "Adaptive TSM";

fn prepared(duration: f64) -> Prepared<4> {
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = duration;
    match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::new(*r, &sc, base.as_deref()).unwrap(),
        _ => unreachable!(),
    }
}

fn info(p: &Prepared<4>) -> RunInfo {
    let config = &p.scenario.controllers[LABEL];
    RunInfo {
        scenario: p.scenario.name.clone(),
        scenario_toml: Some("name = \"paper-s1\"\n".into()),
        controller: LABEL.into(),
        law: config.law().into(),
        gains: serde_json::to_value(config).unwrap(),
        rate_hz: 10_000,
        plant: "in-process simulation".into(),
    }
}

/// A lockstep run of `p` with frames into `sink` (or none).
fn run(p: &Prepared<4>, sink: Option<pkm_rt::FrameSink<4>>) -> RunOutcome<4> {
    let config = &p.scenario.controllers[LABEL];
    let mut ctrl = pkm_control::build(config, &p.robot, 1e-4).unwrap();
    let mut cfg = RunnerConfig::new(10_000, p.table.steps as u64);
    cfg.lockstep = true;
    let limits = Limits::around_reference(
        (0..p.table.steps).map(|k| p.table.sample(k).q),
        0.3,
        57.6,
        127.0,
        1.27e6,
        0.2,
    )
    .unwrap();
    let sup = Supervisor::new(limits, SafeTorque::Damping { gain: 2.0 }, 1e-4).unwrap();
    let mut runner = Runner::new(
        cfg,
        ctrl.as_mut(),
        SimPlant::new(p).unwrap(),
        NoSleepClock,
        p.table.as_ref(),
        sup,
    )
    .unwrap();
    if let Some(s) = sink {
        runner = runner.with_frames(s);
    }
    let out = runner.run().unwrap();
    assert_eq!(out.status, RunStatus::Completed);
    out
}

fn connect(addr: SocketAddr, path: &str, protocol: Option<&str>) -> Result<WebSocket<TcpStream>, String> {
    let mut req = format!("ws://{addr}{path}").into_client_request().unwrap();
    if let Some(p) = protocol {
        req.headers_mut().insert("Sec-WebSocket-Protocol", p.parse().unwrap());
    }
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    match tungstenite::client(req, stream) {
        Ok((ws, resp)) => {
            assert_eq!(
                resp.headers()
                    .get("sec-websocket-protocol")
                    .and_then(|v| v.to_str().ok()),
                Some("foxglove.websocket.v1")
            );
            Ok(ws)
        }
        Err(e) => Err(e.to_string()),
    }
}

fn text(ws: &mut WebSocket<TcpStream>) -> Value {
    loop {
        match ws.read().unwrap() {
            Message::Text(t) => return serde_json::from_str(&t).unwrap(),
            Message::Ping(_) | Message::Pong(_) => {}
            m => panic!("expected a JSON message, got {m:?}"),
        }
    }
}

/// Reads serverInfo and advertise; subscribes to every channel (subscription id = 10 + channel
/// id); returns topic by channel id.
fn handshake(ws: &mut WebSocket<TcpStream>) -> BTreeMap<u64, String> {
    let info = text(ws);
    assert_eq!(info["op"], "serverInfo");
    let caps = info["capabilities"].as_array().unwrap();
    assert!(caps.contains(&json!("parameters")), "{info}");
    let adv = text(ws);
    assert_eq!(adv["op"], "advertise");
    let mut topics = BTreeMap::new();
    let mut subs = Vec::new();
    for ch in adv["channels"].as_array().unwrap() {
        assert_eq!(ch["encoding"], "json");
        assert_eq!(ch["schemaEncoding"], "jsonschema");
        let schema: Value = serde_json::from_str(ch["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema["type"], "object");
        let id = ch["id"].as_u64().unwrap();
        topics.insert(id, ch["topic"].as_str().unwrap().to_string());
        subs.push(json!({ "id": 10 + id, "channelId": id }));
    }
    ws.send(Message::text(
        json!({ "op": "subscribe", "subscriptions": subs }).to_string(),
    ))
    .unwrap();
    topics
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn assert_record(r: &Record<4>, joints: &Value, what: &str) {
    assert_eq!(vec_of(&joints["q"]), r.q.as_slice(), "{what}: q at cycle {}", r.cycle);
    assert_eq!(
        vec_of(&joints["q_d"]),
        r.q_d.as_slice(),
        "{what}: q_d at cycle {}",
        r.cycle
    );
    assert_eq!(
        vec_of(&joints["tau"]),
        r.tau.as_slice(),
        "{what}: tau at cycle {}",
        r.cycle
    );
    let e: Vec<f64> = (r.q - r.q_d).iter().copied().collect();
    assert_eq!(vec_of(&joints["e_q"]), e, "{what}: e_q at cycle {}", r.cycle);
}

#[test]
fn a_client_receives_the_runs_values_and_the_recording_holds_every_cycle() {
    let p = prepared(0.2);
    let dir = tempfile::tempdir().unwrap();
    let mcap_path = dir.path().join("run.mcap");
    let cfg = LiveConfig {
        live: Some("127.0.0.1:0".into()),
        record: Some(mcap_path.clone()),
        ..LiveConfig::default()
    };
    let (sink, session) = LiveSession::start(&cfg, &p.robot, &info(&p)).unwrap();
    let addr = session.address().unwrap();
    let client = std::thread::spawn(move || {
        let mut ws = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap();
        let topics = handshake(&mut ws);
        // the gains, read-only
        ws.send(Message::text(
            json!({ "op": "getParameters", "parameterNames": [], "id": "g" }).to_string(),
        ))
        .unwrap();
        let mut params = None;
        let mut data: Vec<(String, u64, Value)> = Vec::new();
        loop {
            match ws.read() {
                Ok(Message::Binary(b)) => {
                    assert_eq!(b[0], 0x01);
                    let sid = u32::from_le_bytes(b[1..5].try_into().unwrap()) as u64;
                    let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                    let v: Value = serde_json::from_slice(&b[13..]).unwrap();
                    data.push((topics[&(sid - 10)].clone(), t, v));
                }
                Ok(Message::Text(t)) => {
                    let v: Value = serde_json::from_str(&t).unwrap();
                    if v["op"] == "parameterValues" {
                        params = Some(v);
                    }
                }
                Ok(Message::Close(_)) | Err(_) => break,
                Ok(_) => {}
            }
        }
        (topics, params, data)
    });
    assert!(
        session.wait_for_subscriber(Duration::from_secs(60)),
        "the client did not subscribe"
    );
    let out = run(&p, Some(sink));
    let summary = session.finish().unwrap();
    let (topics, params, data) = client.join().unwrap();

    assert_eq!(
        topics.values().cloned().collect::<Vec<_>>(),
        ["/pkm/joints", "/pkm/pose", "/pkm/controller", "/pkm/timing"]
    );
    let params = params.expect("parameterValues");
    assert_eq!(params["id"], "g");
    let names: Vec<&str> = params["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert!(
        !names.is_empty() && names.iter().all(|n| n.starts_with("/gains/")),
        "{names:?}"
    );

    // every cycle read, none dropped; 500 Hz of the 10 kHz to the client (every 20th cycle)
    assert_eq!(summary.frames, out.cycles_run);
    assert_eq!(summary.frames_dropped_in_loop, 0);
    let joints: Vec<&Value> = data.iter().filter(|d| d.0 == "/pkm/joints").map(|d| &d.2).collect();
    assert_eq!(joints.len() as u64, out.cycles_run / 20, "{summary}");
    let by_cycle: BTreeMap<u64, &Record<4>> = out.records.iter().map(|r| (r.cycle, r)).collect();
    for j in &joints {
        let k = j["cycle"].as_u64().unwrap();
        assert_eq!(k % 20, 0);
        assert_record(by_cycle[&k], j, "live");
    }
    // the log time is the control time
    for (_, t, v) in &data {
        assert_eq!(*t, v["cycle"].as_u64().unwrap() * 100_000);
    }
    // the adaptive law's estimates and sliding variable are there
    let ctrl = data.iter().find(|d| d.0 == "/pkm/controller").unwrap();
    assert_eq!(ctrl.2["theta"].as_array().unwrap().len(), 4);
    assert_eq!(ctrl.2["s"].as_array().unwrap().len(), 4);
    let pose = data.iter().find(|d| d.0 == "/pkm/pose").unwrap();
    assert_eq!(pose.2["x"].as_array().unwrap().len(), 4);
    let srv = summary.server.as_ref().unwrap();
    assert_eq!(srv.clients, 1);
    assert_eq!(srv.disconnects.end_of_run, 1, "{srv:?}");

    // the recording: every cycle on every channel, equal to the records
    let (path, n) = summary.recording.clone().unwrap();
    assert_eq!(path, mcap_path.display().to_string());
    assert_eq!(n, 4 * out.cycles_run);
    let rec = record::messages(&mcap_path, "/pkm/joints").unwrap();
    assert_eq!(rec.len() as u64, out.cycles_run);
    for (i, (t, v)) in rec.iter().enumerate() {
        assert_eq!(v["cycle"].as_u64().unwrap(), i as u64);
        assert_eq!(*t, i as u64 * 100_000);
    }
    for r in &out.records {
        assert_record(r, &rec[r.cycle as usize].1, "recording");
    }
    let s = record::show(&mcap_path).unwrap();
    assert_eq!(s.messages, 4 * out.cycles_run);
    assert_eq!(s.channels.len(), 4);
    assert!(s.channels.iter().all(|c| c.messages == out.cycles_run));
    assert_eq!(s.span_s, Some((0.0, (out.cycles_run - 1) as f64 * 1e-4)));
    assert_eq!(s.attachments, ["scenario.toml"]);
    assert_eq!(s.metadata["run"]["law"], "adaptive-tsm");
    assert!(!s.metadata["gains"].is_empty());
    let shown = s.to_string();
    assert!(
        shown.contains("/pkm/joints") && shown.contains("attachments: scenario.toml"),
        "{shown}"
    );
    // no partial file left
    assert!(!dir.path().join("run.mcap.partial").exists());

    // `show` reads the footer, the summary and the metadata, not the messages: with bytes of
    // the messages' chunks overwritten (the middle of the file: the metadata and the
    // attachment come first, the summary last) the summary is the same, while reading the
    // messages fails
    let mut bytes = std::fs::read(&mcap_path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid..mid + 2000].fill(0xA5);
    let broken = dir.path().join("broken.mcap");
    std::fs::write(&broken, &bytes).unwrap();
    assert_eq!(
        record::show(&broken)
            .unwrap()
            .to_string()
            .replace("broken.mcap", "run.mcap"),
        shown
    );
    assert!(record::messages(&broken, "/pkm/joints").is_err());
    // a file cut short has no footer: refused with a reason
    std::fs::write(&broken, &bytes[..bytes.len() / 2]).unwrap();
    let e = record::show(&broken).unwrap_err().to_string();
    assert!(e.contains("broken.mcap: not a readable MCAP recording"), "{e}");
}

fn session(limits: ServerLimits, token: Option<&str>) -> (pkm_rt::FrameSink<4>, LiveSession, Prepared<4>) {
    let p = prepared(0.05);
    let cfg = LiveConfig {
        live: Some("127.0.0.1:0".into()),
        token: token.map(str::to_string),
        limits,
        ..LiveConfig::default()
    };
    let (sink, s) = LiveSession::start(&cfg, &p.robot, &info(&p)).unwrap();
    (sink, s, p)
}

/// Reads until the server closes the connection; whether it did.
fn closed_by_server(ws: &mut WebSocket<TcpStream>) -> bool {
    loop {
        match ws.read() {
            Ok(Message::Close(_)) | Err(_) => return true,
            Ok(_) => {}
        }
    }
}

#[test]
fn hostile_clients_are_disconnected_with_their_reason_counted() {
    let (sink, s, p) = session(ServerLimits::default(), None);
    let addr = s.address().unwrap();

    // garbage
    let mut ws = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap();
    ws.send(Message::text("this is not JSON")).unwrap();
    assert!(closed_by_server(&mut ws));
    // an unknown op is answered with an error status (the connection stays)
    let mut ws = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap();
    ws.send(Message::text(r#"{"op":"launchMissiles"}"#)).unwrap();
    let _info = text(&mut ws);
    let _adv = text(&mut ws);
    let st = text(&mut ws);
    assert_eq!(st["op"], "status");
    assert_eq!(st["level"], 2);
    assert!(st["message"].as_str().unwrap().contains("launchMissiles"), "{st}");
    ws.close(None).unwrap();
    assert!(closed_by_server(&mut ws));
    // binary data (the server has no client channels)
    let mut ws = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap();
    ws.send(Message::binary(vec![1u8, 2, 3])).unwrap();
    assert!(closed_by_server(&mut ws));
    // a huge message (1 MiB, over the 64 KiB limit)
    let mut ws = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap();
    let _ = ws.send(Message::text(format!(
        "{{\"op\":\"subscribe\",\"x\":\"{}\"}}",
        "a".repeat(1 << 20)
    )));
    assert!(closed_by_server(&mut ws));
    // thousands of subscriptions
    let mut ws = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap();
    let subs: Vec<Value> = (0..2000).map(|i| json!({ "id": i, "channelId": 1 + i % 4 })).collect();
    ws.send(Message::text(
        json!({ "op": "subscribe", "subscriptions": subs }).to_string(),
    ))
    .unwrap();
    assert!(closed_by_server(&mut ws));
    // not the subprotocol: refused at the handshake
    let e = connect(addr, "/", Some("something.else")).unwrap_err();
    assert!(e.contains("400"), "{e}");
    let e = connect(addr, "/", None).unwrap_err();
    assert!(e.contains("400"), "{e}");
    // a plain TCP client that sends nonsense instead of a handshake
    {
        use std::io::Write;
        let mut t = TcpStream::connect(addr).unwrap();
        t.write_all(b"GARBAGE GARBAGE\r\n\r\n").unwrap();
    }

    // a well-behaved client still gets everything
    let good = std::thread::spawn(move || {
        let mut ws = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap();
        handshake(&mut ws);
        let mut n = 0;
        while let Ok(m) = ws.read() {
            if let Message::Binary(_) = m {
                n += 1;
            }
        }
        n
    });
    assert!(s.wait_for_subscriber(Duration::from_secs(60)));
    let out = run(&p, Some(sink));
    let summary = s.finish().unwrap();
    let n = good.join().unwrap();
    assert_eq!(n, 4 * (out.cycles_run / 20));
    let d = &summary.server.unwrap().disconnects;
    assert_eq!(d.malformed, 2, "{d:?}");
    assert_eq!(d.closed_by_client, 1, "{d:?}");
    assert_eq!(d.too_large, 1, "{d:?}");
    assert_eq!(d.too_many_subscriptions, 1, "{d:?}");
    assert_eq!(d.wrong_subprotocol, 2, "{d:?}");
    assert_eq!(d.bad_handshake, 1, "{d:?}");
    assert_eq!(d.end_of_run, 1, "{d:?}");
}

#[test]
fn a_token_is_required_when_set_and_off_loopback() {
    let (sink, s, p) = session(ServerLimits::default(), Some("s3cret-token"));
    let addr = s.address().unwrap();
    let e = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap_err();
    assert!(e.contains("401"), "{e}");
    let e = connect(addr, "/?token=wrong-token", Some("foxglove.websocket.v1")).unwrap_err();
    assert!(e.contains("401"), "{e}");
    let mut ws = connect(addr, "/?token=s3cret-token", Some("foxglove.websocket.v1")).unwrap();
    handshake(&mut ws);
    assert!(s.wait_for_subscriber(Duration::from_secs(60)));
    drop(ws);
    run(&p, Some(sink));
    let d = s.finish().unwrap().server.unwrap().disconnects;
    assert_eq!(d.unauthorized, 2, "{d:?}");

    // a non-loopback address needs a token; bad settings are refused in words
    let cfg = LiveConfig {
        live: Some("0.0.0.0:0".into()),
        ..LiveConfig::default()
    };
    let e = LiveSession::start(&cfg, &p.robot, &info(&p)).err().unwrap().to_string();
    assert!(e.contains("not a loopback address") && e.contains("--token"), "{e}");
    let cfg = LiveConfig {
        live: Some("127.0.0.1:0".into()),
        live_rate_hz: 20_000.0,
        ..LiveConfig::default()
    };
    let e = LiveSession::start(&cfg, &p.robot, &info(&p)).err().unwrap().to_string();
    assert!(e.contains("--live-rate 20000") && e.contains("1 to 10000 Hz"), "{e}");
    let cfg = LiveConfig {
        live: Some("nowhere".into()),
        ..LiveConfig::default()
    };
    let e = LiveSession::start(&cfg, &p.robot, &info(&p)).err().unwrap().to_string();
    assert!(e.contains("--live nowhere"), "{e}");
}

#[test]
fn a_client_that_never_reads_is_disconnected_and_the_run_is_unchanged() {
    let p = prepared(2.0);
    let reference = run(&p, None);
    let cfg = LiveConfig {
        live: Some("127.0.0.1:0".into()),
        live_rate_hz: 10_000.0,
        limits: ServerLimits {
            max_send_buffer_bytes: 256 * 1024,
            ..ServerLimits::default()
        },
        ..LiveConfig::default()
    };
    let (sink, s) = LiveSession::start(&cfg, &p.robot, &info(&p)).unwrap();
    let addr = s.address().unwrap();
    let mut ws = connect(addr, "/", Some("foxglove.websocket.v1")).unwrap();
    small_receive_buffer(ws.get_ref());
    handshake(&mut ws);
    assert!(s.wait_for_subscriber(Duration::from_secs(60)));
    // the client now reads nothing
    let out = run(&p, Some(sink));
    let summary = s.finish().unwrap();
    drop(ws);
    let d = &summary.server.as_ref().unwrap().disconnects;
    assert_eq!(d.not_reading, 1, "{summary} {d:?}");
    assert_eq!(out.records, reference.records);
    assert_eq!(out.torque_tv, reference.torque_tv);
    assert_eq!(out.cycles_run, reference.cycles_run);
}

/// A 4 KiB receive buffer (no autotuning): the kernel holds little of what the client does
/// not read, so that the server's own send buffer fills.
#[allow(unsafe_code)]
fn small_receive_buffer(s: &TcpStream) {
    use std::os::fd::AsRawFd;
    let size: libc::c_int = 4096;
    // SAFETY: a valid socket descriptor and a c_int option value of the size given
    let r = unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    assert_eq!(r, 0);
}
