//! Evaluation of the model at the measured state: the forward geometric model warm-started
//! from a first-order prediction off the previous sample's solution (a real-time loop always
//! has it), which converges in one Newton step at 10 kHz.

use pkm_model::{KinState, Robot, Vector};

use crate::{ControlError, Snapshot};

/// Warm-start memory for the forward model at the measured joints.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct MeasuredPose<const N: usize> {
    pub guess: Option<Vector<N>>,
    pub last: Option<KinState<N>>,
}

impl<const N: usize> MeasuredPose<N> {
    /// Restores the warm-start memory of a snapshot.
    pub fn restored(guess: Option<Vector<N>>, last: Option<KinState<N>>) -> Self {
        Self { guess, last }
    }

    /// Kinematic state at the measured `q`; the first call starts from `hint` (the desired
    /// pose), later ones from a prediction off the last solution; a failed warm start retries
    /// cold.
    #[inline]
    pub fn kinematics(
        &mut self,
        robot: &Robot<N>,
        q: &Vector<N>,
        hint: &Vector<N>,
    ) -> Result<KinState<N>, ControlError> {
        let start = match (&self.last, &self.guess) {
            (Some(k), _) => robot.predict_pose(k, q),
            (None, Some(g)) => *g,
            (None, None) => *hint,
        };
        let kin = match robot.fk_kinematics(q, &start) {
            Ok(k) => k,
            Err(_) => {
                let sol = robot.fk_cold(q)?;
                robot.kinematics(q, &sol.x)
            }
        };
        self.guess = Some(kin.x);
        self.last = Some(kin);
        Ok(kin)
    }

    /// The snapshot of a law whose only state is its step count, its Θ and this warm start.
    pub fn snapshot(&self, law: &'static str, steps: u64, theta: pkm_model::Theta) -> Snapshot<N> {
        Snapshot {
            law,
            steps,
            integral: Vector::<N>::zeros(),
            theta,
            x_guess: self.guess,
            warm_start: self.last,
        }
    }
}
