//! The robot's evaluations leg by leg, on the legs' constants of [`crate::leg`].

use nalgebra::Vector3;

use crate::error::{pad, KinematicsError, Reach};
use crate::leg::{Arm, Closure, LegConsts};
use crate::robot::Robot;
use crate::Vector;

impl<const N: usize> Robot<N> {
    /// The constants of leg `i`.
    #[inline(always)]
    pub(crate) fn leg(&self, i: usize) -> &LegConsts<f64> {
        &self.lanes.legs[i]
    }

    /// `C_i(X)` of leg `i` at pose `x`.
    #[inline(always)]
    pub(crate) fn leg_plate_point(&self, i: usize, x: &Vector<N>) -> [f64; 3] {
        self.leg(i).plate_point(x[0], x[1], x[2], Self::alpha(x))
    }

    /// `D_i = C_i(X) − A_i` of leg `i` at pose `x`.
    #[inline(always)]
    pub(crate) fn leg_offset(&self, i: usize, x: &Vector<N>) -> [f64; 3] {
        self.leg(i).offset(&self.leg_plate_point(i, x))
    }

    /// The loop closure of leg `i` at pose `x`.
    #[inline(always)]
    pub(crate) fn leg_closure(&self, i: usize, x: &Vector<N>) -> Closure<f64> {
        self.leg(i).closure(&self.lanes, &self.leg_offset(i, x))
    }

    /// The arm of leg `i` at `(cos q_i, sin q_i)`.
    #[inline(always)]
    pub(crate) fn leg_arm(&self, i: usize, c: f64, s: f64) -> Arm<f64> {
        self.leg(i).arm(self.l, c, s)
    }

    /// `Ċ_i = E_i v` for a pose-space vector `v`.
    #[inline(always)]
    pub(crate) fn leg_plate_rate(&self, i: usize, v: &Vector<N>) -> [f64; 3] {
        self.leg(i).plate_rate(v[0], v[1], v[2], Self::alpha(v))
    }

    /// Elbow position `B_i` from a joint angle's cosine and sine.
    #[inline(always)]
    pub(crate) fn elbow_cs(&self, i: usize, c: f64, s: f64) -> Vector3<f64> {
        Vector3::from(self.leg_arm(i, c, s).elbow)
    }

    /// Why leg `i` cannot reach pose `x`, in lengths a user can picture.
    ///
    /// Over one turn of the arm, the distance from the plate point `C_i` to the elbow `B_i`
    /// ranges over `[√(h² + (r − l)²), √(h² + (r + l)²)]`, with `r` the distance of `C_i` from
    /// the actuator axis in the arm's plane and `h` its offset along the axis. A forearm shorter
    /// than the lower bound cannot get there (the pose is too far), one longer than the upper
    /// bound cannot fold enough (the pose is too close). The error carries the difference.
    #[cold]
    pub(crate) fn unreachable(&self, i: usize, x: &Vector<N>) -> KinematicsError {
        let g = self.leg(i);
        let d = self.leg_offset(i, x);
        let a = d[0] * g.ex + d[1] * g.ey;
        let h = d[1] * g.ex - d[0] * g.ey;
        let r = a.hypot(d[2]);
        let near = h.hypot(r - self.l);
        let far = h.hypot(r + self.l);
        let (reach, by) = if self.big_l <= near {
            (Reach::TooFar, near - self.big_l)
        } else if self.big_l >= far {
            (Reach::TooClose, self.big_l - far)
        } else if self.big_l - near < far - self.big_l {
            // reachable within rounding: the nearer bound is the one that failed
            (Reach::TooFar, 0.0)
        } else {
            (Reach::TooClose, 0.0)
        };
        KinematicsError::Unreachable {
            leg: i,
            x: pad(x),
            dof: N,
            excess: by,
            reach,
        }
    }
}
