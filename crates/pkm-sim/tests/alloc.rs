//! The simulated robot's control period (measure, command, advance) never allocates.
//!
//! `pkm_testkit::CountingAllocator` counts this thread's allocations while
//! `pkm_testkit::allocations` runs a closure. Everything measured runs in one `#[test]`.

use std::hint::black_box;

use pkm_control::build;
use pkm_model::{Plant, PlantConfig, Robot, RobotDescription, Vector};
use pkm_sim::robot::{ActuatorConfig, DisturbanceConfig, IntegratorConfig, SensorConfig, SimRobot};
use pkm_sim::run::Prepared;
use pkm_sim::scenario;

#[global_allocator]
static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;

use pkm_testkit::allocations;

#[test]
fn a_simulated_control_period_allocates_nothing() {
    // the counter counts: a Vec allocates
    assert!(allocations(|| drop(black_box(vec![1u8; 16]))) > 0);

    let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let (mut sc, base) = scenario::load("paper-s1").unwrap();
    sc.duration = 4.0;
    let p = Prepared::new(robot.clone(), &sc, base.as_deref()).unwrap();
    let ts = 1.0 / sc.control_rate;
    let r0 = p.table.sample(0);
    let plant = Plant::new(&robot, &PlantConfig::default()).unwrap();
    let mut sim = SimRobot::new(
        plant,
        None,
        r0.q,
        r0.x,
        ts,
        SensorConfig {
            noise_std: 1e-6,
            ..SensorConfig::default()
        },
        ActuatorConfig {
            current_lag: 2e-4,
            ..ActuatorConfig::default()
        },
        IntegratorConfig { substeps: 2 },
        &DisturbanceConfig {
            constant: vec![0.01; 4],
            amplitude: vec![0.02; 4],
            frequency_hz: 3.0,
        },
        1,
    )
    .unwrap();
    for label in ["Adaptive TSM", "TSM"] {
        let mut ctrl = build(&sc.controllers[label], &robot, ts).unwrap();
        let mut torque = Vector::<4>::zeros();
        // warm up outside the count
        for k in 0..10 {
            let m = sim.measure();
            ctrl.step(k as f64 * ts, &m, &p.table.reference(k), &mut torque)
                .unwrap();
            sim.command(&torque);
            sim.advance(k as f64 * ts).unwrap();
        }
        let n = allocations(|| {
            for k in 10..3000 {
                let t = k as f64 * ts;
                let reference = p.table.reference(k);
                let m = sim.measure();
                ctrl.step(t, &m, &reference, &mut torque).unwrap();
                sim.command(black_box(&torque));
                sim.advance(t).unwrap();
                black_box(sim.true_pose());
            }
        });
        assert_eq!(n, 0, "{label}: {n} allocations in 2990 control periods");
    }
}
