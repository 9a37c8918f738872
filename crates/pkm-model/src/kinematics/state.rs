//! The kinematic state at one configuration `(q, X)`, the singularity measures and the
//! assembly mode (docs/model.md §2).
//!
//! `J_x`, row `i` = `[d_iᵀ, σ_i k d_i·e_z]`, `J_q = diag(−d_i·∂B_i/∂q_i)`, `d_i = C_i − B_i`,
//! `J = −J_x⁻¹ J_q` from the LU factors of `J_x`.

use nalgebra::Vector3;

use crate::leg;
use crate::linalg::{condition_number, Lu};
use crate::robot::Robot;
use crate::{Matrix, Vector};

/// Kinematic quantities at one configuration `(q, X)`, reused by dynamics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KinState<const N: usize> {
    /// Joint positions (rad).
    pub q: Vector<N>,
    /// Pose `X`.
    pub x: Vector<N>,
    /// `cos q_i`.
    pub cos_q: Vector<N>,
    /// `sin q_i`.
    pub sin_q: Vector<N>,
    /// `d_i = C_i − B_i` (m).
    pub d: [Vector3<f64>; N],
    /// `∂B_i/∂q_i` (m/rad).
    pub db: [Vector3<f64>; N],
    /// `J_x`.
    pub jx: Matrix<N>,
    /// Diagonal of `J_q`.
    pub jq: Vector<N>,
    /// LU factors of `J_x`.
    pub lu: Lu<N>,
    /// `J = −J_x⁻¹ J_q` (Ẋ = J q̇).
    pub j: Matrix<N>,
}

/// Distance from singularities at a configuration (see [`Robot::singularity_measures`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SingularityMeasures {
    /// `min_i |J_q,ii| / (l L)` ∈ [0, 1]: the smallest |sine| of the angle between a forearm
    /// and its rear arm (|cosine| of its angle with the elbow's velocity); 0 at a serial
    /// singularity, where a leg is fully stretched or folded.
    pub serial: f64,
    /// Inverse 2-norm condition number of `J_x` with its α column divided by `k` (so that all
    /// columns are lengths) ∈ [0, 1]; 0 at a parallel singularity.
    pub parallel: f64,
    /// 2-norm condition number of `J_x` as is.
    pub cond_jx: f64,
    /// 2-norm condition number of `J` as is (mixed units for 4-DOF robots).
    pub cond_j: f64,
    /// `det J_x`.
    pub det_jx: f64,
}

/// Which assembly mode a configuration is in, relative to the robot's working mode (the mode
/// of its home pose: every leg elbow-out, the plate on the home side of the parallel
/// singularities). The models of this crate (the inverse model, the dynamics) describe the
/// working mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AssemblyMode {
    /// Bit `i` set: leg `i` (0-based) is elbow-in (`J_q,ii > 0`), the branch the inverse model
    /// does not return.
    pub elbow_in: u8,
    /// `det J_x` has the other sign than at the home pose: the plate is across a parallel
    /// singularity (another solution of the forward model for the same joints).
    pub plate_flipped: bool,
}

impl AssemblyMode {
    /// The robot's working mode.
    pub fn is_working(&self) -> bool {
        self.elbow_in == 0 && !self.plate_flipped
    }

    /// Plain words for reports: "working mode (every leg elbow-out)" or what differs.
    pub fn describe(&self, dof: usize) -> String {
        if self.is_working() {
            return "working mode (every leg elbow-out, plate on the home side)".into();
        }
        let legs: Vec<String> = (0..dof)
            .filter(|i| self.elbow_in >> i & 1 == 1)
            .map(|i| format!("{}", i + 1))
            .collect();
        let mut parts = Vec::new();
        match legs.len() {
            0 => {}
            1 => parts.push(format!("leg {} elbow-in", legs[0])),
            _ => parts.push(format!("legs {} elbow-in", legs.join(", "))),
        }
        if self.plate_flipped {
            parts.push("plate across a parallel singularity from the home pose".into());
        }
        format!("another assembly mode ({})", parts.join(", "))
    }
}

impl<const N: usize> Robot<N> {
    /// All kinematic quantities at `(q, X)` (`X` must satisfy the loop closure with `q`).
    #[inline]
    pub fn kinematics(&self, q: &Vector<N>, x: &Vector<N>) -> KinState<N> {
        let mut cos_q = Vector::<N>::zeros();
        let mut sin_q = Vector::<N>::zeros();
        for i in 0..N {
            let (s, c) = q[i].sin_cos();
            cos_q[i] = c;
            sin_q[i] = s;
        }
        self.kinematics_cs(q, x, &cos_q, &sin_q)
    }

    /// The kinematic state from the joint angles' cosines and sines.
    #[inline(always)]
    pub(crate) fn kinematics_cs(
        &self,
        q: &Vector<N>,
        x: &Vector<N>,
        cos_q: &Vector<N>,
        sin_q: &Vector<N>,
    ) -> KinState<N> {
        let mut d = [Vector3::zeros(); N];
        let mut db = [Vector3::zeros(); N];
        let mut jx = Matrix::<N>::zeros();
        let mut jq = Vector::<N>::zeros();
        for i in 0..N {
            let arm = self.leg_arm(i, cos_q[i], sin_q[i]);
            let di = leg::forearm(&self.leg_plate_point(i, x), &arm);
            let row = leg::jx_row::<N>(&di, self.leg(i).sk);
            for c in 0..N {
                jx[(i, c)] = row[c];
            }
            jq[i] = leg::jq(&di, &arm);
            d[i] = Vector3::from(di);
            db[i] = Vector3::from(arm.rate);
        }
        let lu = Lu::new(&jx);
        // J = −J_x⁻¹ diag(jq): columns of the inverse, scaled
        let mut j = lu.inverse();
        for c in 0..N {
            let s = -jq[c];
            for r in 0..N {
                j[(r, c)] *= s;
            }
        }
        KinState {
            q: *q,
            x: *x,
            cos_q: *cos_q,
            sin_q: *sin_q,
            d,
            db,
            jx,
            jq,
            lu,
            j,
        }
    }

    /// Distance from singularities at a configuration.
    pub fn singularity_measures(&self, kin: &KinState<N>) -> SingularityMeasures {
        SingularityMeasures {
            serial: self.serial_measure(kin),
            parallel: self.parallel_measure(kin),
            cond_jx: condition_number(&kin.jx),
            cond_j: condition_number(&kin.j),
            det_jx: kin.lu.determinant(),
        }
    }

    /// The serial measure of [`SingularityMeasures`] alone.
    pub fn serial_measure(&self, kin: &KinState<N>) -> f64 {
        let mut serial = f64::INFINITY;
        for i in 0..N {
            serial = serial.min(kin.jq[i].abs() / (self.l * self.big_l));
        }
        serial
    }

    /// The parallel measure of [`SingularityMeasures`] alone.
    pub fn parallel_measure(&self, kin: &KinState<N>) -> f64 {
        let mut scaled = kin.jx;
        if N == 4 && self.k != 0.0 {
            for r in 0..N {
                scaled[(r, 3)] /= self.k;
            }
        }
        let cs = condition_number(&scaled);
        if cs.is_finite() {
            1.0 / cs
        } else {
            0.0
        }
    }

    /// The assembly mode of a configuration: which legs are elbow-in and whether the plate is
    /// on the home pose's side of the parallel singularities.
    pub fn assembly_mode(&self, kin: &KinState<N>) -> AssemblyMode {
        let mut elbow_in = 0u8;
        for i in 0..N {
            if kin.jq[i] > 0.0 {
                elbow_in |= 1 << i;
            }
        }
        let det = kin.lu.determinant();
        AssemblyMode {
            elbow_in,
            plate_flipped: !(det * self.home_det_sign > 0.0),
        }
    }
}
