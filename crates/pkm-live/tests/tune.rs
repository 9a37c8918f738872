//! Online tuning in lockstep, over the Foxglove protocol: the loop is stepped by the test, a
//! client sets a gain while it is paused at a known cycle, and the run goes on. A change in
//! range is applied at the cycle the audit log names and changes the run exactly as the same
//! change scheduled at that cycle in a second lockstep run (`GainChange::not_before`); a
//! refused change (out of range, too large a step, not a tunable gain, malformed) is answered
//! with its reason and changes nothing; "revert" brings the starting gains back; the saved set
//! is a scenario that loads with the final gains. The same for a simulation (below), held at a
//! known step instead of paused. No wall-clock timing is asserted.

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpStream};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use pkm_control::tunable::{GainBounds, TuningSection};
use pkm_control::{build_tunable, ControllerConfig};
use pkm_live::sim::{Pace, SimRun, SimTelemetry};
use pkm_live::tune::{SharedTuner, TuneContext, Tuner};
use pkm_live::{record, LiveConfig, LiveSession, RunInfo};
use pkm_model::{AnyRobot, Vector};
use pkm_plant::SimPlant;
use pkm_rt::tuning::{tuning_ring, GainChange, TuningRx};
use pkm_rt::{Limits, NoSleepClock, RunOutcome, RunStatus, Runner, RunnerConfig, SafeTorque, Supervisor};
use pkm_sim::run::{load_robot, Prepared, RunControl, SeriesData};
use pkm_sim::telemetry::{GainAccess, RunStart, StepObserver, StepView, Telemetry};
use serde_json::{json, Value};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

const LABEL: &str = "Adaptive TSM";
/// 0.01 s at 10 kHz.
const RAMP: u64 = 100;
/// The step at which the run is held while the client sets the gain.
const HOLD: u64 = 1000;

fn prepared() -> Prepared<4> {
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = 0.4;
    sc.tuning = TuningSection {
        ramp_s: Some(0.01),
        gains: BTreeMap::from([(
            "k1".to_string(),
            GainBounds {
                min: Some(500.0),
                max: Some(2000.0),
                max_step: Some(600.0),
            },
        )]),
    };
    sc.validate().unwrap();
    match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::new(*r, &sc, base.as_deref()).unwrap(),
        _ => unreachable!(),
    }
}

fn config(p: &Prepared<4>) -> ControllerConfig {
    p.scenario.controllers[LABEL].clone()
}

/// A lockstep run of `p` with `tuning`; `pause(cycle)` is called before the cycles listed in
/// `pauses` (the loop is stopped there: whatever the callback does happens between two
/// cycles).
fn run(
    p: &Prepared<4>,
    tuning: Option<TuningRx<4>>,
    sink: Option<pkm_rt::FrameSink<4>>,
    pauses: &[u64],
    mut pause: impl FnMut(u64),
) -> RunOutcome<4> {
    let mut ctrl = build_tunable(&config(p), &p.robot, 1e-4).unwrap();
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
    let robot = SimPlant::new(p).unwrap();
    let mut runner = match tuning {
        Some(t) => Runner::new_tunable(cfg, ctrl.as_mut(), robot, NoSleepClock, p.table.as_ref(), sup, t),
        None => Runner::new(cfg, ctrl.as_mut(), robot, NoSleepClock, p.table.as_ref(), sup),
    }
    .unwrap();
    if let Some(s) = sink {
        runner = runner.with_frames(s);
    }
    runner.start().unwrap();
    for &k in pauses {
        while runner.cycle_index() < k {
            assert_eq!(runner.cycle(), None);
        }
        pause(k);
    }
    let out = runner.run().unwrap();
    assert_eq!(out.status, RunStatus::Completed);
    out
}

fn connect(addr: SocketAddr) -> WebSocket<TcpStream> {
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.websocket.v1".parse().unwrap());
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    tungstenite::client(req, stream).unwrap().0
}

/// The next JSON message whose op is `op` (binary data and other ops are skipped).
fn next_op(ws: &mut WebSocket<TcpStream>, op: &str) -> Value {
    loop {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["op"] == op {
                return v;
            }
        }
    }
}

/// Sets `name` to `value`; returns the status (level, message) and the parameter's value as
/// the server answers it.
fn set(ws: &mut WebSocket<TcpStream>, name: &str, value: Value) -> (u64, String, Value) {
    ws.send(Message::text(
        json!({ "op": "setParameters", "id": "t", "parameters": [{ "name": name, "value": value }] }).to_string(),
    ))
    .unwrap();
    let st = next_op(ws, "status");
    let pv = next_op(ws, "parameterValues");
    assert_eq!(pv["id"], "t");
    let v = pv["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .map(|p| p["value"].clone())
        .unwrap_or(Value::Null);
    (
        st["level"].as_u64().unwrap(),
        st["message"].as_str().unwrap().to_string(),
        v,
    )
}

fn info(p: &Prepared<4>) -> RunInfo {
    RunInfo {
        scenario: p.scenario.name.clone(),
        scenario_toml: None,
        controller: LABEL.into(),
        law: "adaptive-tsm".into(),
        gains: serde_json::to_value(config(p)).unwrap(),
        rate_hz: 10_000,
        plant: "in-process simulation".into(),
    }
}

#[test]
fn a_change_from_a_client_changes_the_run_as_the_same_change_scheduled_at_its_cycle() {
    let p = prepared();
    let dir = tempfile::tempdir().unwrap();
    let saved = dir.path().join("tuned.toml");
    let mcap_path = dir.path().join("tuned.mcap");
    let (tx, rx) = tuning_ring::<4>(64);
    let sc = p.scenario.clone();
    let tuner = Tuner::new(&p.robot, &config(&p), &p.scenario.tuning, 10_000, Some(tx))
        .unwrap()
        .save_to(
            saved.clone(),
            Box::new(move |c: &ControllerConfig| {
                let mut s = sc.clone();
                s.controllers.insert(LABEL.into(), c.clone());
                Ok(s.to_toml())
            }),
        );
    let shared: SharedTuner = Arc::new(Mutex::new(tuner));
    let cfg = LiveConfig {
        live: Some("127.0.0.1:0".into()),
        record: Some(mcap_path.clone()),
        lossless: true,
        ..LiveConfig::default()
    };
    let (sink, live) = LiveSession::start_tuned(&cfg, &p.robot, &info(&p), Some(shared.clone())).unwrap();
    let mut ws = connect(live.address().unwrap());
    let srv_info = next_op(&mut ws, "serverInfo");
    assert!(srv_info["capabilities"]
        .as_array()
        .unwrap()
        .contains(&json!("parameters")));

    let mut answers = Vec::new();
    let live_run = run(&p, Some(rx), Some(sink), &[1_000, 2_000], |k| {
        if k == 1_000 {
            // refused: out of range, too large a step, not tunable, not a gain, wrong length
            answers.push(set(&mut ws, "/gains/k1", json!(2500.0)));
            answers.push(set(&mut ws, "/gains/k1", json!(1700.0)));
            answers.push(set(&mut ws, "/gains/gamma", json!(1.5)));
            answers.push(set(&mut ws, "/nope", json!(1.0)));
            answers.push(set(&mut ws, "/gains/k2", json!([1.0, 2.0])));
            answers.push(set(&mut ws, "/gains/k2", json!("big")));
            // accepted: in range, a step of 500 (k2 from 35 to 40: its default bounds)
            answers.push(set(&mut ws, "/gains/k1", json!(1500.0)));
            answers.push(set(&mut ws, "/gains/k2", json!([40.0, 35.0, 40.0, 35.0])));
        } else {
            answers.push(set(&mut ws, "/tuning/revert", json!(true)));
            answers.push(set(&mut ws, "/gains/k1", json!(1400.0)));
            answers.push(set(&mut ws, "/tuning/save", json!(true)));
        }
    });
    drop(ws);
    let summary = live.finish().unwrap();

    // what the client was told
    let levels: Vec<u64> = answers.iter().map(|a| a.0).collect();
    assert_eq!(levels, [2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0], "{answers:#?}");
    assert!(answers[0].1.contains("500 to 2000"), "{}", answers[0].1);
    assert!(answers[1].1.contains("a step of at most 600"), "{}", answers[1].1);
    assert!(
        answers[2]
            .1
            .contains("a tunable gain of `adaptive-tsm`: k1, k2, k3, k4"),
        "{}",
        answers[2].1
    );
    assert!(answers[3].1.contains("not a parameter"), "{}", answers[3].1);
    assert!(answers[4].1.contains("one per joint"), "{}", answers[4].1);
    assert!(answers[5].1.contains("k2"), "{}", answers[5].1);
    // a refused change leaves the value as it was; an accepted one answers the new value
    assert_eq!(answers[0].2, json!(1000.0));
    assert_eq!(answers[6].2, json!(1500.0));
    assert!(
        answers[10].1.contains(&saved.display().to_string()),
        "{}",
        answers[10].1
    );

    // the audit log: each change at the cycle the loop took it, with its old and new value
    let t = summary.tuning.unwrap();
    let log: Vec<(u64, &str, Value, Value)> = t
        .changes
        .iter()
        .map(|c| (c.cycle, c.gain.as_str(), c.old.clone(), c.new.clone()))
        .collect();
    assert_eq!(
        log,
        vec![
            (1_000, "k1", json!(1000.0), json!(1500.0)),
            (1_000, "k2", json!(35.0), json!([40.0, 35.0, 40.0, 35.0])),
            (2_000, "k1", json!(1500.0), json!(1000.0)),
            (2_000, "k2", json!([40.0, 35.0, 40.0, 35.0]), json!(35.0)),
            (2_000, "k1", json!(1000.0), json!(1400.0)),
        ]
    );
    assert!(t
        .changes
        .iter()
        .all(|c| c.ramp_cycles == RAMP && c.client.starts_with("127.0.0.1:")));
    assert!((t.changes[0].t_s - 0.1).abs() < 1e-12);
    assert_eq!(t.refused.len(), 6);
    assert_eq!(t.not_applied, 0);

    // the same changes scheduled at those cycles: the same run, to the last bit
    let (mut tx2, rx2) = tuning_ring::<4>(8);
    for (seq, (cycle, index, v)) in [
        (1_000, 0, [1500.0; 4]),
        (1_000, 1, [40.0, 35.0, 40.0, 35.0]),
        (2_000, 0, [1000.0; 4]),
        (2_000, 1, [35.0; 4]),
        (2_000, 0, [1400.0; 4]),
    ]
    .into_iter()
    .enumerate()
    {
        tx2.push(GainChange {
            seq: seq as u64,
            index,
            value: Vector::<4>::from_column_slice(&v),
            ramp_cycles: RAMP,
            not_before: cycle,
        })
        .unwrap();
    }
    let scheduled = run(&p, Some(rx2), None, &[], |_| {});
    assert_eq!(live_run.records, scheduled.records);
    assert_eq!(live_run.torque_tv, scheduled.torque_tv);
    assert_eq!(live_run.metrics, scheduled.metrics);

    // and the changes did change the run, from cycle 1000 on only
    let untuned = run(&p, None, None, &[], |_| {});
    let first_diff = untuned
        .records
        .iter()
        .zip(&live_run.records)
        .find(|(a, b)| a != b)
        .map(|(a, _)| a.cycle);
    assert_eq!(first_diff, Some(1_000));

    // the recording holds the changes at their cycles' log times
    let msgs = record::messages(&mcap_path, "/pkm/tuning").unwrap();
    let times: Vec<u64> = msgs.iter().map(|(t, _)| *t).collect();
    assert_eq!(times, [100_000_000, 100_000_000, 200_000_000, 200_000_000, 200_000_000]);
    assert_eq!(msgs[0].1["new"], json!(1500.0));
    let shown = pkm_live::show(&mcap_path).unwrap();
    assert_eq!(shown.metadata["tuning"]["changes"], "5");
    let words = shown.to_string();
    assert!(
        words.contains("tuning: 5 change(s) on /pkm/tuning (ramp 0.01 s, tunable: yes)"),
        "{words}"
    );

    // the saved set is a scenario that loads, with the gains in force when it was saved
    let text = std::fs::read_to_string(&saved).unwrap();
    let back = pkm_sim::scenario::load_str(&text, "tuned.toml").unwrap();
    match &back.controllers[LABEL] {
        ControllerConfig::AdaptiveTsm(g) => {
            assert_eq!(g.k1, pkm_control::Diag::Scalar(1400.0));
            assert_eq!(g.k2, pkm_control::Diag::Scalar(35.0));
        }
        c => panic!("{c:?}"),
    }
    assert_eq!(back.tuning, p.scenario.tuning);
}

#[test]
fn without_tune_the_gains_are_read_only_and_bad_bounds_are_refused() {
    let p = prepared();
    // a tuner without a ring: read-only
    let mut t = Tuner::new(&p.robot, &config(&p), &p.scenario.tuning, 10_000, None).unwrap();
    use pkm_live::TuneHandler;
    let e = t.set("/gains/k1", &json!(1200.0), "127.0.0.1:1").unwrap_err();
    assert!(e.contains("read-only"), "{e}");
    assert!(t.parameters().iter().all(|p| !p.name.starts_with("/tuning/")));
    // bounds that do not fit the law or its starting gains
    let mut s = p.scenario.tuning.clone();
    s.gains.insert("gamma".into(), GainBounds::default());
    let e = Tuner::new(&p.robot, &config(&p), &s, 10_000, None).err().unwrap();
    assert!(e.to_string().contains("gains.gamma"), "{e}");
    let mut s = p.scenario.tuning.clone();
    s.gains.get_mut("k1").unwrap().min = Some(1500.0);
    let e = Tuner::new(&p.robot, &config(&p), &s, 10_000, None).err().unwrap();
    assert!(e.to_string().contains("starting value 1000"), "{e}");
    let mut s = p.scenario.tuning.clone();
    s.ramp_s = Some(-1.0);
    let e = s.validate().unwrap_err();
    assert!(e.to_string().contains("ramp_s"), "{e}");
}

#[test]
fn the_tuning_section_of_the_docs_is_a_scenario_section_that_fits_adaptive_tsm() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/live.md")).unwrap();
    let block = doc
        .split("```toml\n")
        .nth(1)
        .and_then(|b| b.split("```").next())
        .unwrap();
    assert!(block.starts_with("[tuning]"), "{block}");
    let base = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/paper-s1.toml")).unwrap();
    let sc = pkm_sim::scenario::load_str(&format!("{base}\n{block}"), "live.md").unwrap();
    let bounds = sc.tuning.bounds::<4>(&sc.controllers[LABEL]).unwrap();
    assert_eq!(bounds.ramp_s, 0.05);
    let k1 = &bounds.gains[0];
    assert_eq!((k1.min[0], k1.max[0], k1.max_step[0]), (500.0, 3000.0, 500.0));
    let k2 = &bounds.gains[1];
    assert_eq!((k2.min[0], k2.max[0], k2.max_step[0]), (17.5, 60.0, 8.75));
}

/// This machine's address on its default route (no packet is sent: a UDP socket only picks
/// the interface), when it has one that is not a loopback address.
fn non_loopback_address() -> Option<std::net::IpAddr> {
    let s = std::net::UdpSocket::bind("0.0.0.0:0").ok()?;
    s.connect("192.0.2.1:9").ok()?;
    let ip = s.local_addr().ok()?.ip();
    (!ip.is_loopback() && !ip.is_unspecified()).then_some(ip)
}

#[test]
fn a_client_on_another_address_tunes_only_with_the_token() {
    let Some(ip) = non_loopback_address() else {
        eprintln!("skipped: this machine has no non-loopback address to connect from");
        return;
    };
    let p = prepared();
    let (tx, _rx) = tuning_ring::<4>(64);
    let tuner = Tuner::new(&p.robot, &config(&p), &p.scenario.tuning, 10_000, Some(tx)).unwrap();
    let shared: SharedTuner = Arc::new(Mutex::new(tuner));
    let cfg = LiveConfig {
        live: Some("0.0.0.0:0".into()),
        token: Some("s3cret-token".into()),
        ..LiveConfig::default()
    };
    let (_sink, live) = LiveSession::start_tuned(&cfg, &p.robot, &info(&p), Some(shared)).unwrap();
    let addr = SocketAddr::new(ip, live.address().unwrap().port());
    let open = |path: &str| {
        let mut req = format!("ws://{addr}{path}").into_client_request().unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.websocket.v1".parse().unwrap());
        let stream = TcpStream::connect(addr).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        tungstenite::client(req, stream)
            .map(|(ws, _)| ws)
            .map_err(|e| e.to_string())
    };
    // the server sees this client at a non-loopback address: without the token it is refused
    let e = open("/").err().unwrap();
    assert!(e.contains("401"), "{e}");
    // with it, the client may tune: the change is checked and accepted like a local one
    let mut ws = open("/?token=s3cret-token").unwrap();
    next_op(&mut ws, "serverInfo");
    let (level, message, value) = set(&mut ws, "/gains/k1", json!(1500.0));
    assert_eq!(level, 0, "{message}");
    assert_eq!(value, json!(1500.0));
    let (level, message, _) = set(&mut ws, "/gains/k1", json!(2500.0));
    assert_eq!(level, 2, "{message}");
    drop(ws);
    let summary = live.finish().unwrap();
    // no loop ran: the accepted change is counted as not applied, the refusal is logged with
    // the client's non-loopback address
    let t = summary.tuning.unwrap();
    assert_eq!(t.not_applied, 1, "{t:?}");
    assert_eq!(t.refused.len(), 1, "{t:?}");
    assert!(t.refused[0].client.starts_with(&ip.to_string()), "{:?}", t.refused[0]);
    assert_eq!(summary.server.unwrap().disconnects.unauthorized, 1);
}

// Online tuning of a simulation (`pkm simulate --live --tune`), over the Foxglove protocol:
// the run is held at a known step while a client sets a gain, so that the change is taken at
// the next step's boundary. The run then equals, to the last bit, the same simulation whose
// gain is written at that step by the test itself (the documented ramp, computed here), and
// differs from the untuned run only from that step on; a refused change changes nothing. No
// wall-clock timing is asserted.

fn series(p: &Prepared<4>, telemetry: Option<&dyn Telemetry>) -> SeriesData {
    let r = p
        .run_with(
            LABEL,
            &config(p),
            &RunControl {
                keep_series: true,
                telemetry,
                ..RunControl::default()
            },
        )
        .unwrap();
    assert!(r.status.is_completed(), "{:?}", r.status);
    r.series_data.unwrap()
}

/// An observer around another one that holds the run inside step [`HOLD`]'s observation
/// (after its controller's step) until the test says go on.
struct Holding {
    inner: Box<dyn StepObserver>,
    held: mpsc::Sender<()>,
    go_on: mpsc::Receiver<()>,
}

impl StepObserver for Holding {
    fn step(&mut self, v: &StepView<'_>) {
        self.inner.step(v);
        if v.cycle == HOLD {
            self.held.send(()).unwrap();
            self.go_on.recv_timeout(Duration::from_secs(120)).unwrap();
        }
    }
    fn finish(self: Box<Self>, steps: u64) {
        self.inner.finish(steps)
    }
    fn tunes(&self) -> bool {
        self.inner.tunes()
    }
    fn tune(&mut self, cycle: u64, gains: &mut dyn GainAccess) {
        self.inner.tune(cycle, gains)
    }
}

struct HoldAt<'a> {
    inner: &'a SimTelemetry,
    channels: Mutex<Option<(mpsc::Sender<()>, mpsc::Receiver<()>)>>,
}

impl Telemetry for HoldAt<'_> {
    fn observer(&self, run: &RunStart<'_>) -> Option<Box<dyn StepObserver>> {
        let inner = self.inner.observer(run)?;
        let (held, go_on) = self.channels.lock().unwrap().take()?;
        Some(Box::new(Holding { inner, held, go_on }))
    }
}

/// Writes k1 (gain index 0 of adaptive TSM) as the documented ramp does: from `from` to `to`
/// over [`RAMP`] steps from step `c`, `to` itself from step `c + RAMP - 1` on.
struct Scheduled {
    c: u64,
    from: f64,
    to: f64,
}

impl StepObserver for Scheduled {
    fn step(&mut self, _: &StepView<'_>) {}
    fn finish(self: Box<Self>, _: u64) {}
    fn tunes(&self) -> bool {
        true
    }
    fn tune(&mut self, k: u64, gains: &mut dyn GainAccess) {
        assert_eq!(gains.names()[0], "k1");
        if k < self.c {
            return;
        }
        let i = k - self.c + 1;
        let v = if i >= RAMP {
            self.to
        } else {
            self.from + (self.to - self.from) * (i as f64 / RAMP as f64)
        };
        for g in gains.gain(0).unwrap() {
            *g = v;
        }
    }
}

impl Telemetry for Scheduled {
    fn observer(&self, _: &RunStart<'_>) -> Option<Box<dyn StepObserver>> {
        Some(Box::new(Scheduled { ..*self }))
    }
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// `a` and `b` equal to the last bit (else the first value that differs is named).
fn same(a: &[f64], b: &[f64], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    if let Some(i) = (0..a.len()).find(|&i| a[i].to_bits() != b[i].to_bits()) {
        panic!("{what}: value {i} differs: {} against {}", a[i], b[i]);
    }
}

/// The first kept row (1 kHz record: every 10th step) whose torques differ.
fn first_difference(a: &SeriesData, b: &SeriesData) -> Option<usize> {
    (0..a.t.len()).find(|&r| bits(&a.tau[4 * r..4 * r + 4]) != bits(&b.tau[4 * r..4 * r + 4]))
}

#[test]
fn a_simulation_tuned_live_equals_the_same_change_written_at_its_step() {
    let p = prepared();
    let cfg = config(&p);
    let info = RunInfo {
        plant: "simulated (pkm simulate)".into(),
        ..info(&p)
    };
    let run = SimRun {
        label: LABEL.into(),
        info,
        config: LiveConfig {
            live: Some("127.0.0.1:0".into()),
            lossless: true,
            ..LiveConfig::default()
        },
        tune: Some(TuneContext {
            config: &cfg,
            section: &p.scenario.tuning,
            saver: Box::new(|_| Err("not saved".into())),
        }),
    };
    let tele = SimTelemetry::start(&p.robot, vec![run], Pace::Max, None).unwrap();
    let addr = tele.sessions().next().unwrap().1.address().unwrap();
    let (held_tx, held_rx) = mpsc::channel();
    let (go_tx, go_rx) = mpsc::channel();
    let hold = HoldAt {
        inner: &tele,
        channels: Mutex::new(Some((held_tx, go_rx))),
    };
    let client = std::thread::spawn(move || {
        let mut ws = connect(addr);
        held_rx.recv_timeout(Duration::from_secs(120)).unwrap();
        // held at step HOLD: a refused change, then one in range (its answer comes before the
        // run goes on, so the loop takes it at the next step's boundary)
        let refused = set(&mut ws, "/gains/k1", json!(1700.0));
        let accepted = set(&mut ws, "/gains/k1", json!(1500.0));
        go_tx.send(()).unwrap();
        (refused, accepted)
    });
    let tuned = series(&p, Some(&hold));
    let (refused, accepted) = client.join().unwrap();
    let (sums, failure) = tele.finish();
    assert!(failure.is_none(), "{failure:?}");
    assert_eq!(refused.0, 2, "{refused:?}");
    assert!(
        refused.1.contains("step"),
        "the largest step (600) is named: {refused:?}"
    );
    assert_eq!(accepted.0, 0, "{accepted:?}");

    let audit = sums[0].summary.tuning.clone().unwrap();
    assert_eq!(audit.changes.len(), 1, "{audit:?}");
    let change = &audit.changes[0];
    assert_eq!(
        (change.cycle, change.gain.as_str(), change.ramp_cycles),
        (HOLD + 1, "k1", RAMP)
    );
    assert_eq!((change.old.clone(), change.new.clone()), (json!(1000.0), json!(1500.0)));
    assert_eq!(audit.refused.len(), 1);
    assert_eq!(audit.refused[0].value, json!(1700.0));

    // the same change, written by the test at the step the audit log names
    let scheduled = Scheduled {
        c: change.cycle,
        from: 1000.0,
        to: 1500.0,
    };
    let written = series(&p, Some(&scheduled));
    same(&tuned.tau, &written.tau, "torques");
    same(&tuned.q, &written.q, "joints");
    same(&tuned.x, &written.x, "poses");
    same(
        tuned.theta.as_ref().unwrap(),
        written.theta.as_ref().unwrap(),
        "estimates",
    );

    // and it changed the run from that step on, not before: the kept rows are every 10th step,
    // so the first that differs is the first at or after HOLD + 1
    let plain = series(&p, None);
    let first = first_difference(&tuned, &plain).expect("the change made no difference");
    assert_eq!(first as u64 * 10, (HOLD + 1).div_ceil(10) * 10);
}
