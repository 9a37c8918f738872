//! Numerical safety and the controller lifecycle: non-finite inputs are refused without touching
//! the torque or the state, large finite inputs never produce a NaN command, snapshot/restore
//! resumes bit for bit, a foreign snapshot is refused, and reset is a fresh start.

mod common;

use common::*;
use pkm_control::{ControlError, Controller, JointState, Reference, Snapshot, LAW_NAMES};
use pkm_model::{Regressor, Robot, Vector};

/// A deterministic, varying measurement around the trajectory: sample `k`.
fn inputs(robot: &Robot<4>, traj: &Trajectory, k: usize) -> (JointState<4>, Reference<4>) {
    let r = traj.reference(robot, 0.3 + k as f64 * TS);
    let kf = k as f64;
    let off = Vector::<4>::from_fn(|j, _| 1e-3 * (0.37 * kf + j as f64).sin());
    let voff = Vector::<4>::from_fn(|j, _| 2e-2 * (0.21 * kf + 2.0 * j as f64).cos());
    (
        JointState {
            q: r.q + off,
            qd: r.qd + voff,
        },
        r,
    )
}

fn steps(c: &mut dyn Controller<4>, robot: &Robot<4>, traj: &Trajectory, from: usize, n: usize) -> Vec<Vector<4>> {
    let mut out = Vec::with_capacity(n);
    let mut tau = Vector::<4>::zeros();
    for k in from..from + n {
        let (m, r) = inputs(robot, traj, k);
        c.step(k as f64 * TS, &m, &r, &mut tau).unwrap();
        out.push(tau);
    }
    out
}

fn bits(v: &[Vector<4>]) -> Vec<[u64; 4]> {
    v.iter().map(|t| [0, 1, 2, 3].map(|i| t[i].to_bits())).collect()
}

const SENTINEL: f64 = 7.25;

#[test]
fn non_finite_inputs_are_refused_leaving_torque_and_state_untouched() {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    let (m0, r0) = inputs(&robot, &traj, 0);
    let kin = robot.kinematics(&r0.q, &r0.x);
    let yd = robot.regressor(&kin, &r0.qd, &r0.qdd);
    for name in LAW_NAMES {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for (field, what) in [
                ("q", "measured q"),
                ("qd", "measured q̇"),
                ("q_d", "reference"),
                ("qd_d", "reference"),
                ("qdd_d", "reference"),
                ("x_d", "reference"),
                ("y_d", "reference regressor Y_d"),
            ] {
                let mut c = build_default(&robot, name);
                steps(&mut *c, &robot, &traj, 0, 3);
                let before = c.snapshot();
                let (mut m, mut r) = (m0, r0);
                match field {
                    "q" => m.q[1] = bad,
                    "qd" => m.qd[3] = bad,
                    "q_d" => r.q[0] = bad,
                    "qd_d" => r.qd[2] = bad,
                    "qdd_d" => r.qdd[1] = bad,
                    "x_d" => r.x[3] = bad,
                    _ => {
                        let mut y = yd;
                        y[(2, 1)] = bad;
                        r.yd = Some(y);
                    }
                }
                let mut tau = Vector::<4>::repeat(SENTINEL);
                let res = c.step(0.0, &m, &r, &mut tau);
                assert_eq!(
                    res,
                    Err(ControlError::NonFiniteInput { what }),
                    "{name}, {field} = {bad}"
                );
                assert_eq!(
                    tau,
                    Vector::<4>::repeat(SENTINEL),
                    "{name}, {field} = {bad}: torque touched"
                );
                assert_eq!(c.snapshot(), before, "{name}, {field} = {bad}: state touched");
                // …and the controller carries on with good inputs.
                c.step(0.0, &m0, &r0, &mut tau).unwrap();
            }
        }
    }
}

#[test]
fn large_finite_inputs_never_yield_a_nan_command() {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    let (m0, r0) = inputs(&robot, &traj, 0);
    let mut cases: Vec<(String, JointState<4>, Reference<4>)> = vec![];
    for v in [1e3, -1e6, 1e12, 1e100, -1e300, f64::MAX] {
        cases.push((
            format!("q̇ = {v:e}"),
            JointState {
                q: m0.q,
                qd: Vector::<4>::repeat(v),
            },
            r0,
        ));
        cases.push((
            format!("q̇_d = {v:e}"),
            m0,
            Reference {
                qd: Vector::<4>::repeat(v),
                ..r0
            },
        ));
        cases.push((
            format!("q̈_d = {v:e}"),
            m0,
            Reference {
                qdd: Vector::<4>::repeat(v),
                ..r0
            },
        ));
        cases.push((
            format!("Y_d = {v:e}"),
            m0,
            Reference {
                yd: Some(Regressor::<4>::repeat(v)),
                ..r0
            },
        ));
        cases.push((
            format!("q = q_d + {v:e}"),
            JointState {
                q: r0.q.add_scalar(v),
                qd: m0.qd,
            },
            r0,
        ));
    }
    for tiny in [1e-300, 5e-324, -5e-324] {
        // Errors in the subnormal range: sig(x)^a and the standard TSM's |e|^{r−1} stay finite.
        cases.push((
            format!("e = ė = {tiny:e}"),
            JointState {
                q: r0.q.add_scalar(tiny),
                qd: r0.qd.add_scalar(tiny),
            },
            r0,
        ));
    }
    // Far from the reference: the forward model may not find the pose.
    cases.push((
        "q = q_d + 3 rad".into(),
        JointState {
            q: r0.q.add_scalar(3.0),
            qd: m0.qd,
        },
        r0,
    ));
    for name in LAW_NAMES {
        for (label, m, r) in &cases {
            let mut c = build_default(&robot, name);
            steps(&mut *c, &robot, &traj, 0, 2);
            let mut tau = Vector::<4>::repeat(SENTINEL);
            let before = c.snapshot();
            for k in 0..3 {
                match c.step(k as f64 * TS, m, r, &mut tau) {
                    Ok(()) => assert!(tau.iter().all(|t| t.is_finite()), "{name}, {label}: torque {tau}"),
                    Err(e) => {
                        assert!(
                            matches!(e, ControlError::NonFiniteOutput { .. } | ControlError::Kinematics(_)),
                            "{name}, {label}: {e}"
                        );
                        if k == 0 {
                            assert_eq!(
                                tau,
                                Vector::<4>::repeat(SENTINEL),
                                "{name}, {label}: torque written on error"
                            );
                            assert_eq!(
                                c.snapshot().theta,
                                before.theta,
                                "{name}, {label}: estimates moved on error"
                            );
                        }
                    }
                }
                assert!(!tau.iter().any(|t| t.is_nan()), "{name}, {label}");
                if let Some(th) = c.estimates() {
                    assert!(th.iter().all(|t| t.is_finite()), "{name}, {label}: estimates {th}");
                }
                if let Some(s) = c.sliding_variable() {
                    assert!(!s.iter().any(|t| t.is_nan()), "{name}, {label}: s = {s}");
                }
            }
            // Whatever happened, a reset controller works again on sane inputs.
            c.reset();
            c.step(0.0, &m0, &r0, &mut tau).unwrap();
            assert!(tau.iter().all(|t| t.is_finite()));
        }
    }
}

#[test]
fn snapshot_and_restore_resume_bit_for_bit() {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    let (n, m) = (40, 40);
    for name in LAW_NAMES {
        let mut c = build_default(&robot, name);
        steps(&mut *c, &robot, &traj, 0, n);
        let snap = c.snapshot();
        assert_eq!(snap.law, name);
        assert_eq!(snap.steps, n as u64);
        let first = steps(&mut *c, &robot, &traj, n, m);
        let est_first = c.estimates();
        c.restore(&snap).unwrap();
        assert_eq!(c.snapshot().theta, snap.theta);
        let again = steps(&mut *c, &robot, &traj, n, m);
        assert_eq!(bits(&first), bits(&again), "{name}: rerun after restore differs");
        assert_eq!(c.estimates(), est_first);
        // Resuming in another instance of the law (pause here, continue there).
        let mut other = build_default(&robot, name);
        other.restore(&snap).unwrap();
        let elsewhere = steps(&mut *other, &robot, &traj, n, m);
        assert_eq!(
            bits(&first),
            bits(&elsewhere),
            "{name}: resume in a new instance differs"
        );
    }
}

#[test]
fn a_snapshot_of_another_law_is_refused() {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    let snaps: Vec<Snapshot<4>> = LAW_NAMES
        .iter()
        .map(|name| {
            let mut c = build_default(&robot, name);
            steps(&mut *c, &robot, &traj, 0, 5);
            c.snapshot()
        })
        .collect();
    for (i, name) in LAW_NAMES.iter().enumerate() {
        let mut c = build_default(&robot, name);
        steps(&mut *c, &robot, &traj, 0, 3);
        let before = c.snapshot();
        for (j, snap) in snaps.iter().enumerate() {
            if i == j {
                continue;
            }
            assert_eq!(
                c.restore(snap),
                Err(ControlError::WrongSnapshot {
                    expected: name,
                    found: LAW_NAMES[j]
                })
            );
            assert_eq!(c.snapshot(), before, "{name}: a refused restore changed the state");
        }
    }
}

#[test]
fn reset_is_a_fresh_start() {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    for name in LAW_NAMES {
        let mut fresh = build_default(&robot, name);
        let initial = fresh.snapshot();
        let want = steps(&mut *fresh, &robot, &traj, 0, 30);
        let mut c = build_default(&robot, name);
        steps(&mut *c, &robot, &traj, 100, 60);
        assert_ne!(c.snapshot(), initial);
        c.reset();
        assert_eq!(c.snapshot(), initial, "{name}");
        assert_eq!(c.estimates(), build_default(&robot, name).estimates(), "{name}");
        let got = steps(&mut *c, &robot, &traj, 0, 30);
        assert_eq!(
            bits(&want),
            bits(&got),
            "{name}: torques after reset differ from a fresh controller's"
        );
    }
}
