//! Online tuning of a simulation (`pkm simulate --live --tune`), over the Foxglove protocol:
//! the run is held at a known step while a client sets a gain, so that the change is taken at
//! the next step's boundary. The run then equals, to the last bit, the same simulation whose
//! gain is written at that step by the test itself (the documented ramp, computed here), and
//! differs from the untuned run only from that step on; a refused change changes nothing. No
//! wall-clock timing is asserted.

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpStream};
use std::sync::mpsc;
use std::sync::Mutex;
use std::time::Duration;

use pkm_control::tunable::{GainBounds, TuningSection};
use pkm_control::ControllerConfig;
use pkm_live::sim::{Pace, SimRun, SimTelemetry};
use pkm_live::tune::TuneContext;
use pkm_live::{LiveConfig, RunInfo};
use pkm_model::AnyRobot;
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
    sc.duration = 0.3;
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

fn connect(addr: SocketAddr) -> WebSocket<TcpStream> {
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.websocket.v1".parse().unwrap());
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    tungstenite::client(req, stream).unwrap().0
}

/// Sets `name` to `value`; the status level and message (binary data is skipped).
fn set(ws: &mut WebSocket<TcpStream>, name: &str, value: Value) -> (u64, String) {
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
        scenario: p.scenario.name.clone(),
        scenario_toml: None,
        controller: LABEL.into(),
        law: "adaptive-tsm".into(),
        gains: serde_json::to_value(&cfg).unwrap(),
        rate_hz: 10_000,
        plant: "simulated (pkm simulate)".into(),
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
