//! Benchmarks of the simulator's hot loop: one plant period (RK4, 4 stages) and one whole
//! closed-loop control step (sensors, controller, actuators, plant) on paper-s1.
//!
//! `cargo bench -p pkm-sim`; the figures are in `docs/performance.md`.

use criterion::{black_box, criterion_main, Criterion};
use pkm_control::build;
use pkm_model::{Robot, RobotDescription, Vector};
use pkm_sim::robot::SimRobot;
use pkm_sim::run::Prepared;
use pkm_sim::scenario;

fn benches(c: &mut Criterion) {
    let (mut sc, base) = scenario::load("paper-s1").unwrap();
    sc.duration = 4.0;
    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let p = Prepared::new(robot, &sc, base.as_deref()).unwrap();
    let ts = 1.0 / sc.control_rate;
    let r0 = p.table.sample(0);
    let new_sim = || {
        SimRobot::new(
            p.plant.clone(),
            None,
            r0.q,
            r0.x,
            ts,
            sc.sensors,
            sc.actuators,
            sc.integrator,
            &sc.plant.disturbance,
            1,
        )
        .unwrap()
    };
    // open loop: restart every 0.1 s before the robot drifts out of its workspace
    c.bench_function("plant period (RK4, friction on)", |b| {
        let mut sim = new_sim();
        let tau = Vector::<4>::new(0.5, -0.2, 0.3, 0.1);
        let mut k = 0usize;
        b.iter(|| {
            sim.command(black_box(&tau));
            sim.advance(k as f64 * ts).unwrap();
            k += 1;
            if k == 1_000 {
                sim = new_sim();
                k = 0;
            }
        })
    });
    for label in ["Adaptive TSM", "TSM", "PD"] {
        let cfg = &sc.controllers[label];
        c.bench_function(&format!("closed-loop step, {label}"), |b| {
            let mut sim = new_sim();
            let mut ctrl = build(cfg, &p.robot, ts).unwrap();
            let mut torque = Vector::<4>::zeros();
            let mut k = 0usize;
            b.iter(|| {
                let reference = p.table.reference(k);
                let m = sim.measure();
                ctrl.step(k as f64 * ts, &m, &reference, &mut torque).unwrap();
                sim.command(&torque);
                sim.advance(k as f64 * ts).unwrap();
                k += 1;
                if k == 30_000 {
                    sim = new_sim();
                    ctrl.reset();
                    k = 0;
                }
            })
        });
    }
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(sim, super::benches);
}
criterion_main!(group::sim);
