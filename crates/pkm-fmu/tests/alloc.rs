//! A communication step of either FMU allocates nothing (after initialization).

use pkm_fmu::model::Instance;
use pkm_fmu::{FmuKind, FmuSpec};

#[global_allocator]
static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;

#[test]
fn a_step_of_the_controller_and_of_the_plant_allocates_nothing() {
    let (mut sc, _) = pkm_sim::scenario::load("paper-s1").unwrap();
    sc.duration = 0.05;
    let mk = |kind| {
        let mut i = Instance::new(FmuSpec::new(kind, &sc, None).unwrap()).unwrap();
        i.enter_initialization(0.0, None).unwrap();
        i.exit_initialization().unwrap();
        i
    };
    let mut ctrl = mk(FmuKind::Controller {
        label: "Adaptive TSM".into(),
    });
    let mut plant = mk(FmuKind::Plant);
    let q_meas: Vec<u32> = (101..=104).collect();
    let ctrl_in: Vec<u32> = (1..=4).collect();
    let tau: Vec<u32> = (101..=104).collect();
    let plant_in: Vec<u32> = (1..=4).collect();
    let mut q = [0.0; 4];
    let mut u = [0.0; 4];
    let ts = 1e-4;
    // warm up: the first step starts the velocity filter
    let mut k = 0usize;
    let mut one = |k: usize, q: &mut [f64; 4], u: &mut [f64; 4]| {
        let t = k as f64 * ts;
        plant.get(&q_meas, q).unwrap();
        ctrl.set(&ctrl_in, q).unwrap();
        ctrl.do_step(t, ts).unwrap();
        ctrl.get(&tau, u).unwrap();
        plant.set(&plant_in, u).unwrap();
        plant.do_step(t, ts).unwrap();
    };
    one(k, &mut q, &mut u);
    k += 1;
    let n = pkm_testkit::allocations(|| {
        for _ in 0..200 {
            one(k, &mut q, &mut u);
            k += 1;
        }
    });
    assert_eq!(n, 0, "allocations in 200 co-simulation steps");
    assert!(u.iter().all(|x| x.is_finite()) && u.iter().any(|x| *x != 0.0));
}
