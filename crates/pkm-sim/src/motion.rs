//! A run's motion at the display rate (100 Hz): what the 3D replay and the live view show.

use pkm_model::{Robot, RobotDescription, Vector};
use serde::{Deserialize, Serialize};

/// Which joint positions a [`MotionTrack`] holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointSource {
    /// The measured (quantized, possibly noisy) joints the controller saw.
    Measured,
    /// The true joints of the simulated robot.
    True,
}

/// A run's motion, recorded for display (typically at [`DISPLAY_RATE_HZ`](crate::replay::DISPLAY_RATE_HZ)).
///
/// Poses are `X = (x, y, z[, α])` in m and rad, joints in rad, torques in N·m. Samples are
/// stored flat, `dof` values per frame. Created with the capacity of the whole run, so that
/// [`MotionTrack::push`] does not allocate inside a control loop.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionTrack {
    robot: RobotDescription,
    dof: usize,
    joints: JointSource,
    t: Vec<f64>,
    x_desired: Vec<f64>,
    x_true: Vec<f64>,
    x_measured: Vec<f64>,
    q: Vec<f64>,
    torque: Vec<f64>,
}

impl MotionTrack {
    /// An empty track for `robot`, with room for `frames` samples.
    pub fn new<const N: usize>(robot: &Robot<N>, joints: JointSource, frames: usize) -> Self {
        let v = || Vec::with_capacity(frames * N);
        Self {
            robot: robot.description.clone(),
            dof: N,
            joints,
            t: Vec::with_capacity(frames),
            x_desired: v(),
            x_true: v(),
            x_measured: v(),
            q: v(),
            torque: v(),
        }
    }

    /// Appends one frame: time (s), desired pose, true pose (`None` when unknown, e.g. on a
    /// real robot: stored as NaN), pose from the forward model of the measured joints, joints
    /// (of the kind given to [`MotionTrack::new`]) and applied torques.
    ///
    /// # Panics
    /// If `N` is not the track's number of degrees of freedom (a programming error).
    #[inline]
    pub fn push<const N: usize>(
        &mut self,
        t: f64,
        x_desired: &Vector<N>,
        x_true: Option<&Vector<N>>,
        x_measured: &Vector<N>,
        q: &Vector<N>,
        torque: &Vector<N>,
    ) {
        assert_eq!(N, self.dof, "a {}-DOF motion track fed {N} values", self.dof);
        self.t.push(t);
        self.x_desired.extend(x_desired.iter());
        match x_true {
            Some(x) => self.x_true.extend(x.iter()),
            None => self.x_true.extend(std::iter::repeat_n(f64::NAN, N)),
        }
        self.x_measured.extend(x_measured.iter());
        self.q.extend(q.iter());
        self.torque.extend(torque.iter());
    }

    /// The robot the motion was recorded on.
    pub fn robot(&self) -> &RobotDescription {
        &self.robot
    }

    /// Degrees of freedom (values per pose, joint or torque sample).
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Which joints [`MotionTrack::q`] holds.
    pub fn joints(&self) -> JointSource {
        self.joints
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True if nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Times (s).
    pub fn t(&self) -> &[f64] {
        &self.t
    }

    /// Desired poses, `dof` values per frame.
    pub fn x_desired(&self) -> &[f64] {
        &self.x_desired
    }

    /// True poses (NaN where unknown), `dof` values per frame.
    pub fn x_true(&self) -> &[f64] {
        &self.x_true
    }

    /// Poses from the forward model of the measured joints, `dof` values per frame.
    pub fn x_measured(&self) -> &[f64] {
        &self.x_measured
    }

    /// Joint positions, `dof` values per frame.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Applied torques, `dof` values per frame.
    pub fn torque(&self) -> &[f64] {
        &self.torque
    }

    /// Whether any true pose is known.
    pub fn has_true_pose(&self) -> bool {
        self.x_true.iter().any(|v| !v.is_nan())
    }
}
