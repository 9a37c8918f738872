//! The evaluations a real-time loop calls never allocate.
//!
//! `pkm_testkit::CountingAllocator` counts this thread's allocations while
//! `pkm_testkit::allocations` runs a closure. Everything measured runs in one `#[test]`.

use std::hint::black_box;

use pkm_model::{Friction, Plant, PlantConfig, Robot, RobotDescription, Vector};

#[global_allocator]
static GLOBAL: pkm_testkit::CountingAllocator = pkm_testkit::CountingAllocator;

use pkm_testkit::allocations;

const CALLS: usize = 1000;

/// Poses along a small circle in the box, so that every call sees a new state and the
/// warm-started forward model has work to do.
fn pose(i: usize) -> Vector<4> {
    let t = i as f64 * 1e-3;
    Vector::<4>::new(
        0.1 * t.cos(),
        0.1 * t.sin(),
        -0.55 + 0.02 * (2.0 * t).sin(),
        0.8 * t.sin(),
    )
}

#[test]
fn real_time_evaluations_do_not_allocate() {
    // The counter itself works: a Vec allocates.
    assert!(allocations(|| drop(black_box(vec![1u8; 16]))) >= 1);

    // Set-up (allowed to allocate): robots, plants, inputs.
    let r = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let d = Robot::<3>::new(RobotDescription::delta()).unwrap();
    let mut cfg = PlantConfig::ideal();
    cfg.friction = Friction::default();
    cfg.payload.mass = 0.5;
    let plant = Plant::new(&r, &cfg).unwrap();
    let plant_d = Plant::new(&d, &PlantConfig::ideal()).unwrap();
    let qd = Vector::<4>::new(0.3, -0.2, 0.5, 0.1);
    let qdd = Vector::<4>::new(10.0, -5.0, 3.0, 2.0);
    let tau = Vector::<4>::new(-1.3, -1.1, -1.3, -1.1);
    let dist = Vector::<4>::new(0.01, 0.0, -0.01, 0.0);
    let theta = r.theta_nominal;
    let unreachable = Vector::<4>::new(0.0, 0.0, -2.0, 0.0);

    let mut x_prev = pose(0);
    let mut sink = 0.0;
    let mut measure = |name: &str, f: &mut dyn FnMut(usize) -> f64| {
        f(0); // warm-up outside the count
        let n = allocations(|| {
            for i in 1..=CALLS {
                sink += black_box(f(i));
            }
        });
        assert_eq!(n, 0, "{name} allocated {n} times in {CALLS} calls");
    };

    measure("ik", &mut |i| r.ik(black_box(&pose(i))).unwrap()[0]);
    measure("ik (unreachable: the error path)", &mut |_| {
        r.ik(black_box(&unreachable)).is_err() as u8 as f64
    });
    measure("fk (warm)", &mut |i| {
        let q = r.ik(&pose(i)).unwrap();
        let x = r.fk(black_box(&q), &x_prev).unwrap().x;
        x_prev = x;
        x[0]
    });
    measure("kinematics", &mut |i| {
        let x = pose(i);
        let q = r.ik(&x).unwrap();
        r.kinematics(black_box(&q), black_box(&x)).j[(3, 0)]
    });
    measure("jdot_qd", &mut |i| {
        let x = pose(i);
        let kin = r.kinematics(&r.ik(&x).unwrap(), &x);
        r.jdot_qd(black_box(&kin), black_box(&qd))[3]
    });
    measure("regressor", &mut |i| {
        let x = pose(i);
        let kin = r.kinematics(&r.ik(&x).unwrap(), &x);
        r.regressor(black_box(&kin), &qd, &qdd)[(0, 0)]
    });
    measure("nominal_terms", &mut |i| {
        let x = pose(i);
        let kin = r.kinematics(&r.ik(&x).unwrap(), &x);
        let t = r.nominal_terms(black_box(&kin), &qd, &qdd, &theta);
        t.m[(0, 0)] + t.c_qd[0] + t.g[0] + t.y[(0, 0)]
    });
    measure("inverse_dynamics_with", &mut |i| {
        let x = pose(i);
        let kin = r.kinematics(&r.ik(&x).unwrap(), &x);
        let jdqd = r.jdot_qd(&kin, &qd);
        r.inverse_dynamics_with(black_box(&kin), &jdqd, &qdd, &theta)[0]
    });
    measure("inverse_models", &mut |i| {
        let (kin, a, b) = r.inverse_models(&pose(i), &qd, &qdd).unwrap();
        kin.j[(0, 0)] + a[0] + b[0]
    });
    measure("singularity_measures", &mut |i| {
        let x = pose(i);
        let kin = r.kinematics(&r.ik(&x).unwrap(), &x);
        r.singularity_measures(black_box(&kin)).parallel
    });
    measure("plant.terms", &mut |i| {
        let x = pose(i);
        let kin = r.kinematics(&r.ik(&x).unwrap(), &x);
        plant.terms(black_box(&kin), &qd).h[0]
    });
    measure("plant.acceleration", &mut |i| {
        let x = pose(i);
        let kin = r.kinematics(&r.ik(&x).unwrap(), &x);
        plant.acceleration(black_box(&kin), &qd, &tau, &dist).unwrap()[0]
    });
    let mut x_guess = pose(0);
    measure("plant.forward_dynamics", &mut |i| {
        let q = r.ik(&pose(i)).unwrap();
        let (a, x) = plant
            .forward_dynamics(black_box(&q), &qd, &x_guess, &tau, &dist)
            .unwrap();
        x_guess = x;
        a[0]
    });

    measure("kinematics_at_pose", &mut |i| {
        r.kinematics_at_pose(black_box(&pose(i)), true).unwrap().j[(3, 0)]
    });
    let mut x_fk = pose(0);
    measure("fk_kinematics + predict_pose", &mut |i| {
        let q = r.ik(&pose(i)).unwrap();
        let kin = r.fk_kinematics(black_box(&q), &x_fk).unwrap();
        x_fk = r.predict_pose(&kin, &q);
        kin.j[(0, 0)]
    });
    let xd = Vector::<4>::new(0.1, -0.2, 0.05, 1.0);
    measure("plant.pose_dynamics", &mut |i| {
        plant.pose_dynamics(black_box(&pose(i)), &xd, &tau, &dist).unwrap().0[0]
    });
    let qd_state = Vector::<4>::new(0.3, -0.2, 0.5, 0.1);
    measure("pose_acceleration (Ẍ = J q̈ + J̇ q̇)", &mut |i| {
        let x = pose(i);
        let kin = r.kinematics(&r.ik(&x).unwrap(), &x);
        r.pose_acceleration(black_box(&kin), &qd_state, &qdd)[0]
    });
    measure("pose_geometry + joint_angles", &mut |i| {
        r.pose_geometry(black_box(&pose(i))).unwrap().joint_angles()[0]
    });
    let mut geo = r.pose_geometry(&pose(0)).unwrap();
    measure("pose_geometry_into + plant.pose_acceleration_at", &mut |i| {
        r.pose_geometry_into(black_box(&pose(i)), &mut geo).unwrap();
        plant.pose_acceleration_at(&geo, &xd, &tau, &dist).unwrap().0[0]
    });
    measure("plant.pose_acceleration_lanes", &mut |i| {
        plant
            .pose_acceleration_lanes(black_box(&pose(i)), &xd, &tau, &dist)
            .unwrap()
            .0[0]
    });

    // Delta (3 legs, closed-form cold start) too
    let dx = |i: usize| {
        let t = i as f64 * 1e-3;
        Vector::<3>::new(0.03 * t.cos(), 0.03 * t.sin(), -0.25)
    };
    let qd3 = Vector::<3>::new(0.3, -0.2, 0.5);
    let qdd3 = Vector::<3>::new(10.0, -5.0, 3.0);
    let mut xd_prev = dx(0);
    measure("delta: ik + fk (warm) + fk_closed_form", &mut |i| {
        let q = d.ik(&dx(i)).unwrap();
        let x = d.fk(black_box(&q), &xd_prev).unwrap().x;
        xd_prev = x;
        x[0] + d.fk_closed_form(&q).unwrap()[1]
    });
    let dxd = Vector::<3>::new(0.1, -0.05, 0.02);
    measure("delta: pose_geometry + plant.pose_acceleration_at", &mut |i| {
        let g = d.pose_geometry(&dx(i)).unwrap();
        plant_d
            .pose_acceleration_at(&g, &dxd, &Vector::<3>::zeros(), &Vector::<3>::zeros())
            .unwrap()
            .0[0]
            + g.joint_angles()[2]
    });
    measure("delta: nominal_terms + plant.forward_dynamics", &mut |i| {
        let x = dx(i);
        let q = d.ik(&x).unwrap();
        let kin = d.kinematics(&q, &x);
        let t = d.nominal_terms(&kin, &qd3, &qdd3, &d.theta_nominal);
        let (a, _) = plant_d
            .forward_dynamics(&q, &qd3, &x, &Vector::<3>::zeros(), &Vector::<3>::zeros())
            .unwrap();
        t.m[(0, 0)] + a[0]
    });

    assert!(sink.is_finite());
}
