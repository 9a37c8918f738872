//! Evaluation of the model at the measured state: the forward geometric model warm-started
//! from the previous sample's solution (a real-time loop always has it).

use pkm_model::{KinState, Robot, Vector};

use crate::ControlError;

/// Warm-start memory for the forward model at the measured joints.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct MeasuredPose<const N: usize> {
    pub guess: Option<Vector<N>>,
}

impl<const N: usize> MeasuredPose<N> {
    /// Kinematic state at the measured `q`; the first call starts from `hint` (the desired
    /// pose), later ones from the last solution; a failed warm start retries cold.
    #[inline]
    pub fn kinematics(
        &mut self,
        robot: &Robot<N>,
        q: &Vector<N>,
        hint: &Vector<N>,
    ) -> Result<KinState<N>, ControlError> {
        let start = self.guess.unwrap_or(*hint);
        let sol = match robot.fk(q, &start) {
            Ok(s) => s,
            Err(_) => robot.fk_cold(q)?,
        };
        self.guess = Some(sol.x);
        Ok(robot.kinematics(q, &sol.x))
    }
}
