//! The high-fidelity plant: the simulated robot's dynamics (docs/model.md §4).
//!
//! Deliberately richer than the controllers' model:
//!
//! * rear arms: `I_act + I_ra` about the actuator axis, centre of mass at `r_ra`;
//! * forearms: uniform slender rods of mass `m_fa` from `B_i` to `C_i` with their exact
//!   rotational inertia. With `v_B = A_B q̇`, `v_C = A_C q̇`, the rod's generalized inertial
//!   force is `m_fa [A_Bᵀ (a_B/3 + a_C/6) + A_Cᵀ (a_B/6 + a_C/3)]`, its weight acts at its
//!   midpoint;
//! * plate part A (plus the payload) at `P`, part B at `P + (h0 + kα) e_z`, the tool shaft
//!   (plus the payload's inertia) rotating with α;
//! * actuator friction `Γ_f = f_v q̇ + f_c tanh(q̇ / v_s)`, an additive disturbance `Γ_d`, and
//!   every inertial parameter scaled or offset from the nominal one.
//!
//! Since `A_B` has one non-zero column (`∂B_i/∂q_i`, in column `i`) and `A_C = E_i J` with the
//! constant `E_i = [1₃ | σ_i k e_z]`, the rod terms fold into a constant task-space mass matrix
//! plus a rank-two coupling per leg:
//!
//! ```text
//! M_t = diag(I_act + I_ra + m_fa l²/3) + Jᵀ M_X J + (m_fa/6) Σ_i (e_i w_iᵀ + w_i e_iᵀ),
//!   w_i = Jᵀ E_iᵀ ∂B_i/∂q_i,
//! M_X = (m_A + m_pl) diag(1,1,1,0) + m_B E_Bᵀ E_B + (I_p + I_pl) e₄e₄ᵀ + (m_fa/3) Σ_i E_iᵀ E_i,
//! h_t = Jᵀ M_X J̇q̇ + (m_fa/6) Σ_i [e_i (∂B_i·E_i J̇q̇) + Jᵀ E_iᵀ ∂²B_i q̇_i²] + ∂V/∂q,
//! ```
//!
//! where `∂V/∂q_i = −(m_ra r_ra + m_fa l/2) g cos q_i + [Jᵀ ∂V/∂X]_i`. The equations of motion
//! are `M_t q̈ + h_t = Γ − Γ_f + Γ_d`.
//!
//! The files: `config.rs` (what makes the plant differ from the description, and
//! [`Plant::new`]), `joint.rs` (the joint-space route: `M_t`, `h_t`, forward and inverse
//! dynamics, energies; the independent check) and `task.rs` (the task-space route the
//! simulator integrates, one array lane per leg). Every per-leg term is a primitive of
//! `leg.rs`.

mod config;
mod joint;
mod task;

pub use config::{Adjust, Friction, InertiaAdjust, Payload, PlantConfig, PlantError};

use crate::robot::{Inertia, Robot};
use crate::{Matrix, Vector};

/// The simulated robot's dynamics, precomputed for one configuration of deviations.
#[derive(Clone, Debug)]
pub struct Plant<const N: usize> {
    /// The robot (geometry shared with the controllers).
    pub robot: Robot<N>,
    /// The plant's inertial parameters after the mismatch.
    pub inertia: Inertia,
    /// Payload.
    pub payload: Payload,
    /// Friction.
    pub friction: Friction,
    /// `A = I_act + I_ra + m_fa l²/3`: what each actuator sees of its arm and forearm end.
    arm_inertia: f64,
    /// `(m_ra r_ra + m_fa l/2) g`: the arm's gravity torque per `cos q_i`.
    arm_gravity: f64,
    /// The constant task-space mass matrix `M_X`.
    mx: Matrix<N>,
    /// The task-space gravity force `∂V/∂X`.
    gx: Vector<N>,
    /// One forearm's mass `m_fa` (kg), after the mismatch.
    forearm_mass: f64,
}

/// The plant's terms at one state.
#[derive(Clone, Copy, Debug)]
pub struct PlantTerms<const N: usize> {
    /// Mass matrix `M_t(q)`.
    pub m: Matrix<N>,
    /// Bias `h_t(q, q̇)` (velocity products and gravity).
    pub h: Vector<N>,
}

#[cfg(test)]
mod lane_tests {
    use crate::{Plant, PlantConfig, Robot, RobotDescription, Vector};

    #[test]
    fn lane_form_matches_the_joint_space_route() {
        let r = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        for cfg in [PlantConfig::ideal(), PlantConfig::default()] {
            let p = Plant::new(&r, &cfg).unwrap();
            for (x, xd) in [
                (
                    Vector::<4>::new(0.05, -0.08, -0.55, 0.7),
                    Vector::<4>::new(0.1, 0.2, -0.05, 0.3),
                ),
                (
                    Vector::<4>::new(-0.12, 0.1, -0.59, -1.2),
                    Vector::<4>::new(-0.6, 0.4, 0.2, -2.0),
                ),
                (r.home, Vector::<4>::zeros()),
            ] {
                let tau = Vector::<4>::new(1.0, 0.5, 0.2, -0.3);
                let d = Vector::<4>::new(0.01, 0.0, -0.02, 0.0);
                let (a1, _, qd1) = p.pose_dynamics(&x, &xd, &tau, &d).unwrap();
                let (a2, qd2) = p.pose_acceleration_lanes(&x, &xd, &tau, &d).unwrap();
                assert!((a1 - a2).norm() < 1e-11 * (1.0 + a1.norm()), "{a1:?} vs {a2:?}");
                assert!((qd1 - qd2).norm() < 1e-13);
            }
        }
        let d = Robot::<3>::new(RobotDescription::delta()).unwrap();
        let p = Plant::new(&d, &PlantConfig::default()).unwrap();
        // (Delta: three legs, the L D Lᵀ solve; Veloce above: the 2×2-block solve)
        let x = Vector::<3>::new(0.02, -0.01, -0.25);
        let xd = Vector::<3>::new(0.1, 0.05, -0.1);
        let tau = Vector::<3>::new(0.1, 0.2, -0.1);
        let (a1, _, _) = p.pose_dynamics(&x, &xd, &tau, &Vector::<3>::zeros()).unwrap();
        let (a2, _) = p.pose_acceleration_lanes(&x, &xd, &tau, &Vector::<3>::zeros()).unwrap();
        assert!((a1 - a2).norm() < 1e-11 * (1.0 + a1.norm()));
    }

    /// Over the working space (poses around home, velocities, torques): the task-space plant,
    /// whose 4×4 solve goes by 2×2 blocks, against the joint-space route (its own mass matrix
    /// and Cholesky), to 1e-11.
    #[test]
    fn lane_form_matches_the_joint_space_route_over_the_working_space() {
        use proptest::prelude::*;
        let r = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        let p = Plant::new(&r, &PlantConfig::default()).unwrap();
        let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig::with_cases(500));
        let span = |h: f64| -h..h;
        let reached = std::sync::atomic::AtomicUsize::new(0);
        runner
            .run(
                &(
                    (span(0.1), span(0.1), span(0.05), span(1.2)),
                    (span(1.0), span(1.0), span(0.5), span(3.0)),
                    (span(3.0), span(3.0), span(3.0), span(3.0)),
                ),
                |((dx, dy, dz, da), (vx, vy, vz, va), (t0, t1, t2, t3))| {
                    let x = r.home + Vector::<4>::new(dx, dy, dz, da);
                    let xd = Vector::<4>::new(vx, vy, vz, va);
                    let tau = Vector::<4>::new(t0, t1, t2, t3);
                    let z = Vector::<4>::zeros();
                    let Ok((a1, _, _)) = p.pose_dynamics(&x, &xd, &tau, &z) else {
                        return Ok(()); // outside the reachable space
                    };
                    let (a2, _) = p.pose_acceleration_lanes(&x, &xd, &tau, &z).unwrap();
                    reached.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    prop_assert!(
                        (a1 - a2).norm() < 1e-11 * (1.0 + a1.norm()),
                        "{a1:?} vs {a2:?} at {x:?}"
                    );
                    Ok(())
                },
            )
            .unwrap();
        let n = reached.into_inner();
        assert!(n >= 400, "only {n} of 500 states were reachable");
    }
}
