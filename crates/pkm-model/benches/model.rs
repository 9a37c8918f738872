//! Cost of the model evaluations a 10 kHz control loop makes, on Veloce (4 legs).
//!
//! ```text
//! cargo bench -p pkm-model -- --warm-up-time 1 --measurement-time 2
//! ```
//!
//! The state is the check state of docs/paper.md's test vectors (X = (0.05, −0.08, −0.55, 0.7),
//! q̇ = (0.3, −0.2, 0.5, 0.1), q̈ = (10, −5, 3, 2)). The warm-started forward model starts from
//! the pose of a neighbouring joint position 1e-4 rad away on every joint, what a 10 kHz loop
//! sees at ~1 rad/s. Figures are recorded in `docs/model.md`.

use std::hint::black_box;

use criterion::{criterion_main, Criterion};
use pkm_model::{Plant, PlantConfig, Robot, RobotDescription, Vector};

fn model(c: &mut Criterion) {
    let r = Robot::<4>::new(RobotDescription::veloce()).unwrap();
    let plant = Plant::new(&r, &PlantConfig::ideal()).unwrap();
    let mut loaded_cfg = PlantConfig::ideal();
    loaded_cfg.friction = pkm_model::Friction::default();
    loaded_cfg.payload.mass = 0.5;
    let loaded = Plant::new(&r, &loaded_cfg).unwrap();

    let x = Vector::<4>::new(0.05, -0.08, -0.55, 0.7);
    let q = r.ik(&x).unwrap();
    let qd = Vector::<4>::new(0.3, -0.2, 0.5, 0.1);
    let qdd = Vector::<4>::new(10.0, -5.0, 3.0, 2.0);
    let theta = r.theta_nominal;
    let kin = r.kinematics(&q, &x);
    let tau = Vector::<4>::new(-1.3, -1.1, -1.3, -1.1);
    let zero = Vector::<4>::zeros();
    // the previous sample of a 10 kHz loop: every joint 1e-4 rad away
    let q_prev = q + Vector::<4>::new(1e-4, -1e-4, 1e-4, -1e-4);
    let x_prev = r.fk_cold(&q_prev).unwrap().x;

    let mut g = c.benchmark_group("veloce");

    g.bench_function("ik", |b| b.iter(|| r.ik(black_box(&x)).unwrap()));

    // Large results (`KinState` is ~0.8 kB, `NominalTerms` ~0.35 kB) are kept in place and
    // passed to `black_box` by reference, as a control loop uses them, rather than returned
    // (which would add a copy of the whole struct to every iteration).
    g.bench_function("kinematics (J)", |b| {
        b.iter(|| {
            let kin = r.kinematics(black_box(&q), black_box(&x));
            black_box(&kin);
        })
    });

    g.bench_function("kinematics (J) + jdot_qd", |b| {
        b.iter(|| {
            let kin = r.kinematics(black_box(&q), black_box(&x));
            let jdqd = r.jdot_qd(&kin, black_box(&qd));
            black_box(&kin);
            jdqd
        })
    });

    g.bench_function("nominal_terms (M, Cq̇, G, Y) given kin", |b| {
        b.iter(|| {
            let t = r.nominal_terms(black_box(&kin), black_box(&qd), black_box(&qdd), &theta);
            black_box(&t);
        })
    });

    g.bench_function("kinematics + nominal_terms", |b| {
        b.iter(|| {
            let kin = r.kinematics(black_box(&q), black_box(&x));
            let t = r.nominal_terms(&kin, black_box(&qd), black_box(&qdd), &theta);
            black_box(&t);
        })
    });

    g.bench_function("inverse_dynamics_with (YΘ) given kin", |b| {
        b.iter(|| {
            let jdqd = r.jdot_qd(black_box(&kin), black_box(&qd));
            r.inverse_dynamics_with(&kin, &jdqd, black_box(&qdd), &theta)
        })
    });

    g.bench_function("fk warm (neighbour 1e-4 rad)", |b| {
        b.iter(|| r.fk(black_box(&q), black_box(&x_prev)).unwrap())
    });

    g.bench_function("fk cold", |b| b.iter(|| r.fk_cold(black_box(&q)).unwrap()));

    g.bench_function("plant acceleration given kin", |b| {
        b.iter(|| {
            plant
                .acceleration(black_box(&kin), black_box(&qd), black_box(&tau), &zero)
                .unwrap()
        })
    });

    g.bench_function("plant forward_dynamics (warm fk + q̈)", |b| {
        b.iter(|| {
            plant
                .forward_dynamics(
                    black_box(&q),
                    black_box(&qd),
                    black_box(&x_prev),
                    black_box(&tau),
                    &zero,
                )
                .unwrap()
        })
    });

    // What the simulator integrates: (X, Ẋ) ↦ Ẍ, loop closure in closed form.
    let xd = r.pose_velocity(&kin, &qd);
    g.bench_function("plant pose_acceleration_lanes (task space)", |b| {
        b.iter(|| {
            plant
                .pose_acceleration_lanes(black_box(&x), black_box(&xd), black_box(&tau), &zero)
                .unwrap()
        })
    });
    // Its two halves: the legs' geometry at a pose (the inverse model of every leg, all legs
    // at once), and the dynamics given the geometry (what an RK4 stage reusing it costs).
    let mut geo = r.pose_geometry(&x).unwrap();
    g.bench_function("pose_geometry (lane form, all legs)", |b| {
        b.iter(|| {
            r.pose_geometry_into(black_box(&x), &mut geo).unwrap();
            black_box(&geo);
        })
    });
    g.bench_function("pose_geometry + joint_angles (4 atan2)", |b| {
        b.iter(|| {
            r.pose_geometry_into(black_box(&x), &mut geo).unwrap();
            geo.joint_angles()
        })
    });
    let geo = r.pose_geometry(&x).unwrap();
    g.bench_function("plant pose_acceleration_at (given the geometry)", |b| {
        b.iter(|| {
            plant
                .pose_acceleration_at(black_box(&geo), black_box(&xd), black_box(&tau), &zero)
                .unwrap()
        })
    });

    g.bench_function("plant forward_dynamics, payload + friction", |b| {
        b.iter(|| {
            loaded
                .forward_dynamics(
                    black_box(&q),
                    black_box(&qd),
                    black_box(&x_prev),
                    black_box(&tau),
                    &zero,
                )
                .unwrap()
        })
    });

    g.finish();
}

fn delta(c: &mut Criterion) {
    let r = Robot::<3>::new(RobotDescription::delta()).unwrap();
    let x = Vector::<3>::new(0.01, -0.02, -0.25);
    let q = r.ik(&x).unwrap();
    let q_prev = q + Vector::<3>::new(1e-4, -1e-4, 1e-4);
    let x_prev = r.fk_cold(&q_prev).unwrap().x;
    let mut g = c.benchmark_group("delta");
    g.bench_function("ik", |b| b.iter(|| r.ik(black_box(&x)).unwrap()));
    g.bench_function("fk warm (neighbour 1e-4 rad)", |b| {
        b.iter(|| r.fk(black_box(&q), black_box(&x_prev)).unwrap())
    });
    g.bench_function("fk closed form", |b| {
        b.iter(|| r.fk_closed_form(black_box(&q)).unwrap())
    });
    g.finish();
}

// `criterion_group!` defines a public function; keeping it in a private module keeps the
// crate's `missing_docs` lint quiet.
mod group {
    criterion::criterion_group!(benches, super::model, super::delta);
}
criterion_main!(group::benches);
