//! The plant server's period allocates nothing with `--live` / `--record` on: the period's
//! copy into the ring of `pkm_live::plant` (a small ring, not lossless, as in real time: the
//! push and, when the pump is behind, the drop-and-count), counted on the server's thread by
//! `pkm_testkit::CountingAllocator` while 3000 periods run. The pump's thread (encoding,
//! recording) is not counted. No timing is asserted.

use std::hint::black_box;

use pkm_live::{LiveConfig, RunInfo};
use pkm_model::{AnyRobot, Vector};
use pkm_plant::{PlantServer, ServerConfig};
use pkm_sim::run::{load_robot, Prepared};
use pkm_testkit::allocations;

#[global_allocator]
static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;

#[test]
fn a_plant_period_with_the_frames_on_allocates_nothing() {
    assert!(allocations(|| drop(black_box(vec![1u8; 16]))) > 0, "the counter counts");
    let (mut sc, base) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = 1.0;
    let p = match load_robot(&sc, base.as_deref()).unwrap() {
        AnyRobot::Four(r) => Prepared::new(*r, &sc, base.as_deref()).unwrap(),
        _ => unreachable!(),
    };
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plant.mcap");
    let cfg = LiveConfig {
        record: Some(file.clone()),
        ring: 16,
        ..LiveConfig::default()
    };
    let info = RunInfo {
        scenario: "paper-s1".into(),
        rate_hz: 10_000,
        ..RunInfo::default()
    };
    let (obs, session) = pkm_live::plant::start::<4>(&cfg, &info, false).unwrap();
    let server_cfg = ServerConfig {
        bind: "127.0.0.1:0".into(),
        lockstep: true,
        ..ServerConfig::default()
    };
    let mut server = PlantServer::bind(&p, server_cfg).unwrap();
    server.set_observer(Box::new(obs));
    // the scenario's adaptive TSM closes the loop (its step allocates nothing either: the
    // pkm-plant alloc test)
    let mut ctrl = pkm_control::build(&p.scenario.controllers["Adaptive TSM"], &p.robot, 1e-4).unwrap();
    let mut torque = Vector::<4>::zeros();
    let table = &p.table;
    let mut control = |k: u64, meas: &pkm_control::JointState<4>| {
        let rs = table.sample(k as usize);
        let reference = pkm_control::Reference {
            q: rs.q,
            qd: rs.qd,
            qdd: rs.qdd,
            x: rs.x,
            yd: Some(rs.yd),
        };
        ctrl.step(k as f64 * 1e-4, meas, &reference, &mut torque).unwrap();
        torque
    };
    let n = server.with_session(&mut control, |run| {
        run(100);
        allocations(|| run(3_000))
    });
    assert_eq!(n, 0, "3000 plant periods with the frames on allocated {n} times");
    drop(server);
    let s = session.finish().unwrap();
    assert_eq!(
        s.frames + s.frames_dropped_in_loop,
        3_100,
        "every period read or dropped and counted: {s:?}"
    );
    let (path, messages) = s.recording.unwrap();
    assert_eq!(messages, 2 * s.frames, "two channels per period read");
    assert!(std::path::Path::new(&path).exists());
}
