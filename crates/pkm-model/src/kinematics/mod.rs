//! Kinematics of the Delta-like family (docs/model.md §2; paper eq 1-4), one idea per file:
//!
//! * [`inverse`]: the inverse geometric model, closed form per leg, elbow-out branch
//!   (`q_i = atan2(b_i, a_i) − acos(K_i / √(a_i² + b_i²))`), and the reachability diagnosis;
//!   also its lane-wise form at a pose ([`PoseGeometry`]) that the task-space plant uses;
//! * [`state`]: the kinematic state [`KinState`] at `(q, X)` — `J_x`, `J_q`, the LU factors of
//!   `J_x` and `J = −J_x⁻¹ J_q` — the singularity measures and the assembly mode;
//! * [`rates`]: velocities `J_x Ẋ + J_q q̇ = 0` and accelerations
//!   `Ẍ = J q̈ + J̇ q̇`, `J̇ q̇ = −J_x⁻¹ (J̇_x Ẋ + J̇_q q̇)`;
//! * [`forward`]: the forward geometric model, Newton on `f_i = ‖B_i − C_i‖² − L² = 0` in `X`,
//!   warm-started, with a damped multi-start cold start that keeps to the working mode, and
//!   the closed-form three-sphere intersection for 3-leg robots.
//!
//! Every per-leg computation is one of the primitives of `leg.rs`. Every evaluation works on
//! fixed-size values and never allocates. [`KinState`] is the "data" half of the model/data
//! split: it holds everything a dynamic evaluation reuses.

pub mod forward;
pub mod inverse;
pub mod rates;
pub mod state;

pub use forward::{FkSolution, FK_TOLERANCE};
pub use inverse::PoseGeometry;
pub use state::{AssemblyMode, KinState, SingularityMeasures};

#[cfg(test)]
mod tests {
    use crate::error::{KinematicsError, Reach};
    use crate::robot::{Robot, RobotDescription};
    use nalgebra::Vector4;

    fn veloce() -> Robot<4> {
        Robot::new(RobotDescription::veloce()).unwrap()
    }

    #[test]
    fn ik_rejects_unreachable_with_leg() {
        let r = veloce();
        let e = r.ik(&Vector4::new(0.0, 0.0, -2.0, 0.0)).unwrap_err();
        match e {
            KinematicsError::Unreachable { leg, dof, reach, .. } => {
                assert_eq!(dof, 4);
                assert!(leg < 4);
                assert_eq!(reach, Reach::TooFar);
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(format!("{e}").contains("cannot reach"));
        let e = r.ik(&Vector4::new(f64::NAN, 0.0, -0.55, 0.0)).unwrap_err();
        assert!(matches!(e, KinematicsError::NonFinite { .. }));
    }

    #[test]
    fn fk_reports_no_convergence_for_impossible_joints() {
        // A Veloce with short forearms: with every arm horizontal, the elbows of legs 1 and 3
        // are 0.6 m apart, more than two forearms (0.5 m) can bridge.
        let mut d = RobotDescription::veloce();
        d.forearm = 0.25;
        d.home = vec![0.0, 0.0, -0.2, 0.0];
        d.workspace_min = d.home.clone();
        d.workspace_max = d.home.clone();
        let r = Robot::<4>::new(d).unwrap();
        let e = r.fk_cold(&Vector4::zeros()).unwrap_err();
        match e {
            KinematicsError::NoConvergence { residual, dof, .. } => {
                assert_eq!(dof, 4);
                assert!(residual > 1e-3, "residual {residual}");
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(format!("{e}").contains("did not converge"));
        let e = r.fk(&Vector4::new(f64::NAN, 0.0, 0.0, 0.0), &r.home).unwrap_err();
        assert!(matches!(e, KinematicsError::NonFinite { .. }));
    }
}
