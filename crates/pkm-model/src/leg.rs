//! One leg's primitives, each written once (spec §2).
//!
//! Every model of the crate works leg by leg, and every per-leg computation lives here:
//!
//! * the leg's **inverse model**: with `D_i = C_i(X) − A_i`, the loop closure
//!   `‖D_i − (B_i − A_i)‖² = L²` reads `a_i cos q_i + b_i sin q_i = K_i`
//!   ([`Closure`]: `a_i = D_i·e_i`, `b_i = −D_i·e_z`, `K_i = (l² + ‖D_i‖² − L²)/(2l)`), and its
//!   elbow-out branch `q_i = atan2(b_i, a_i) − acos(K_i / r_i)`, `r_i² = a_i² + b_i²`, is
//!   evaluated without trigonometric calls as `(r² cos q_i, r² sin q_i) = (a K + b w, b K − a w)`,
//!   `w = √(r² − K²)` ([`Closure::elbow_out`]);
//! * the **arm** at `(cos q_i, sin q_i)`: `B_i − A_i = l (cos q_i e_i − sin q_i e_z)`,
//!   `∂B_i/∂q_i = −l (sin q_i e_i + cos q_i e_z)` and `∂²B_i/∂q_i² = −(B_i − A_i)` ([`Arm`]);
//! * the **row of `J_x`**, `[d_iᵀ, σ_i k d_i·e_z]` with `d_i = C_i − B_i`, and the diagonal entry
//!   `J_q,ii = −d_i·∂B_i/∂q_i` ([`jx_row`], [`jq`]);
//! * the leg's **rate terms**: `ḋ_i = Ċ_i − (∂B_i/∂q_i) q̇_i`, `(J̇_x Ẋ)_i = ḋ_i·Ċ_i` and
//!   `J̇_q,ii = −(ḋ_i·∂B_i/∂q_i + d_i·∂²B_i/∂q_i² q̇_i)` ([`rates`]).
//!
//! The functions take plain numbers, so that the joint-space routines (one leg at a time) and
//! the task-space plant (one array lane per leg, which the compiler vectorizes) call the same
//! code; the property tests compare the two routes.
//!
//! **Branch and sign.** On the elbow-out branch `J_q,ii = l (a_i sin q_i − b_i cos q_i) =
//! −l √(r_i² − K_i²) < 0`; `J_q,ii > 0` means the leg is elbow-in (the other branch), and
//! `J_q,ii = 0` is the serial singularity between the two (leg stretched or folded).

use nalgebra::Vector3;

use crate::error::{pad, KinematicsError, Reach};
use crate::robot::Robot;
use crate::Vector;

/// Per-leg constants laid out one array per quantity (one lane per leg).
///
/// The arithmetic of the primitives is fixed (the order of every operation): the simulator's
/// results are reproducible to the last bit from one version to the next only if the models
/// that feed the controllers and the reference do not change their rounding.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LegLanes<const N: usize> {
    /// Plate attachment `c_i` (m).
    pub cx: [f64; N],
    pub cy: [f64; N],
    pub cz: [f64; N],
    /// Actuator pivot `A_i` (m).
    pub px: [f64; N],
    pub py: [f64; N],
    pub pz: [f64; N],
    /// `e_i` (horizontal).
    pub ex: [f64; N],
    pub ey: [f64; N],
    /// `σ_i k` (m/rad).
    pub sk: [f64; N],
    /// `σ_i h0` (m).
    pub lift: [f64; N],
    /// `l` (m).
    pub l: f64,
    /// `l²` and `L²` (m²).
    pub l2: f64,
    pub big_l2: f64,
    /// `2 l` (m).
    pub two_l: f64,
}

impl<const N: usize> LegLanes<N> {
    pub(crate) fn new(legs: &[crate::robot::Leg; N], l: f64, big_l: f64, k: f64, h0: f64) -> Self {
        let lane = |f: &dyn Fn(&crate::robot::Leg) -> f64| {
            let mut a = [0.0; N];
            for i in 0..N {
                a[i] = f(&legs[i]);
            }
            a
        };
        Self {
            cx: lane(&|g| g.attach.x),
            cy: lane(&|g| g.attach.y),
            cz: lane(&|g| g.attach.z),
            px: lane(&|g| g.pivot.x),
            py: lane(&|g| g.pivot.y),
            pz: lane(&|g| g.pivot.z),
            ex: lane(&|g| g.dir.x),
            ey: lane(&|g| g.dir.y),
            sk: lane(&|g| g.sigma * k),
            lift: lane(&|g| g.sigma * h0),
            l,
            l2: l * l,
            big_l2: big_l * big_l,
            two_l: 2.0 * l,
        }
    }

    /// `C_i(X) = P + c_i + σ_i (h0 + k α) e_z` at the plate position `(x, y, z)` and tool
    /// angle `α` (`σ_i h0 + σ_i k α = σ_i (h0 + k α)` exactly, `σ_i ∈ {0, 1}`).
    #[inline(always)]
    pub fn plate_point(&self, i: usize, x: f64, y: f64, z: f64, alpha: f64) -> [f64; 3] {
        [
            x + self.cx[i],
            y + self.cy[i],
            z + self.cz[i] + (self.lift[i] + self.sk[i] * alpha),
        ]
    }

    /// `D_i = C_i − A_i`.
    #[inline(always)]
    pub fn offset(&self, i: usize, c: &[f64; 3]) -> [f64; 3] {
        [c[0] - self.px[i], c[1] - self.py[i], c[2] - self.pz[i]]
    }

    /// `Ċ_i = E_i Ẋ = Ṗ + σ_i k α̇ e_z`.
    #[inline(always)]
    pub fn plate_rate(&self, i: usize, xd: f64, yd: f64, zd: f64, alpha_d: f64) -> [f64; 3] {
        [xd, yd, zd + self.sk[i] * alpha_d]
    }

    /// The loop-closure coefficients of leg `i` at `D_i`.
    #[inline(always)]
    pub fn closure(&self, i: usize, d: &[f64; 3]) -> Closure {
        let a = d[0] * self.ex[i] + d[1] * self.ey[i];
        let b = -d[2];
        Closure {
            a,
            b,
            k: (self.l2 + dot(d, d) - self.big_l2) / self.two_l,
            r2: a * a + b * b,
        }
    }

    /// The arm of leg `i` at `(cos q_i, sin q_i)`.
    #[inline(always)]
    pub fn arm(&self, i: usize, c: f64, s: f64) -> Arm {
        let (l, ex, ey) = (self.l, self.ex[i], self.ey[i]);
        let offset = [l * (c * ex), l * (c * ey), l * -s];
        Arm {
            elbow: [self.px[i] + offset[0], self.py[i] + offset[1], self.pz[i] + offset[2]],
            offset,
            rate: [-l * (s * ex), -l * (s * ey), -l * c],
        }
    }
}

/// One leg's loop closure at a plate point: `a cos q + b sin q = K`, `r² = a² + b²`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Closure {
    pub a: f64,
    pub b: f64,
    pub k: f64,
    pub r2: f64,
}

impl Closure {
    /// The leg reaches the point: `K² ≤ r²`, with `r² > 0` and everything finite (a NaN or an
    /// overflow is "not reachable", never a NaN angle).
    #[inline(always)]
    pub fn reachable(&self) -> bool {
        self.k * self.k <= self.r2 && self.r2 > 0.0 && self.r2 < f64::INFINITY
    }

    /// The elbow-out branch as `(r² cos q, r² sin q) = (a K + b w, b K − a w)`,
    /// `w = √(r² − K²)`; only meaningful when [`Closure::reachable`].
    #[inline(always)]
    pub fn elbow_out(&self) -> (f64, f64) {
        let w = (self.r2 - self.k * self.k).sqrt();
        (self.a * self.k + self.b * w, self.b * self.k - self.a * w)
    }

    /// `(cos q, sin q)` of the elbow-out branch.
    #[inline(always)]
    pub fn cos_sin(&self) -> (f64, f64) {
        let (c, s) = self.elbow_out();
        let inv = 1.0 / self.r2;
        (c * inv, s * inv)
    }
}

/// One rear arm at a joint angle: the elbow `B_i`, `B_i − A_i` and `∂B_i/∂q_i`
/// (`∂²B_i/∂q_i² = −(B_i − A_i)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Arm {
    /// `B_i = A_i + l (cos q e_i − sin q e_z)`.
    pub elbow: [f64; 3],
    /// `B_i − A_i = l (cos q e_i − sin q e_z)`.
    pub offset: [f64; 3],
    /// `∂B_i/∂q_i = −l (sin q e_i + cos q e_z)`.
    pub rate: [f64; 3],
}

impl Arm {
    /// `∂²B_i/∂q_i² = −l (cos q e_i − sin q e_z) = −(B_i − A_i)`.
    #[inline(always)]
    pub fn curvature(&self) -> [f64; 3] {
        [-self.offset[0], -self.offset[1], -self.offset[2]]
    }
}

#[inline(always)]
pub(crate) fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
pub(crate) fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `d_i = C_i − B_i`, from the plate point `C_i`.
#[inline(always)]
pub(crate) fn forearm(plate_point: &[f64; 3], arm: &Arm) -> [f64; 3] {
    sub(plate_point, &arm.elbow)
}

/// `J_q,ii = −d_i·∂B_i/∂q_i`.
#[inline(always)]
pub(crate) fn jq(d: &[f64; 3], arm: &Arm) -> f64 {
    -dot(d, &arm.rate)
}

/// Row `i` of `J_x`: `[d_iᵀ, σ_i k d_i·e_z]` (`N` entries; the last only for a 4-leg robot).
#[inline(always)]
pub(crate) fn jx_row<const N: usize>(d: &[f64; 3], sk: f64) -> [f64; N] {
    let mut row = [0.0; N];
    row[0] = d[0];
    row[1] = d[1];
    row[2] = d[2];
    if N == 4 {
        row[3] = sk * d[2];
    }
    row
}

/// The rate terms of one leg: `ḋ_i = Ċ_i − ∂B_i q̇_i` and
/// `J̇_q,ii = −(ḋ_i·∂B_i + d_i·∂²B_i q̇_i)`. `(J̇_x Ẋ)_i = ḋ_i·Ċ_i`, and for any pose-space
/// vector `v`, `(J̇_x v)_i = ḋ_i·E_i v`.
#[inline(always)]
pub(crate) fn rates(d: &[f64; 3], db: &[f64; 3], ddb: &[f64; 3], cdot: &[f64; 3], qd: f64) -> ([f64; 3], f64) {
    let dd = [cdot[0] - db[0] * qd, cdot[1] - db[1] * qd, cdot[2] - db[2] * qd];
    let jqd = -(dot(&dd, db) + dot(d, ddb) * qd);
    (dd, jqd)
}

impl<const N: usize> Robot<N> {
    /// `C_i(X)` of leg `i` at pose `x`.
    #[inline(always)]
    pub(crate) fn leg_plate_point(&self, i: usize, x: &Vector<N>) -> [f64; 3] {
        self.lanes.plate_point(i, x[0], x[1], x[2], Self::alpha(x))
    }

    /// `D_i = C_i(X) − A_i` of leg `i` at pose `x`.
    #[inline(always)]
    pub(crate) fn leg_offset(&self, i: usize, x: &Vector<N>) -> [f64; 3] {
        self.lanes.offset(i, &self.leg_plate_point(i, x))
    }

    /// The arm of leg `i` at `(cos q_i, sin q_i)`.
    #[inline(always)]
    pub(crate) fn leg_arm(&self, i: usize, c: f64, s: f64) -> Arm {
        self.lanes.arm(i, c, s)
    }

    /// `Ċ_i = E_i v` for a pose-space vector `v`.
    #[inline(always)]
    pub(crate) fn leg_plate_rate(&self, i: usize, v: &Vector<N>) -> [f64; 3] {
        self.lanes.plate_rate(i, v[0], v[1], v[2], Self::alpha(v))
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
        let g = &self.lanes;
        let d = self.leg_offset(i, x);
        let a = d[0] * g.ex[i] + d[1] * g.ey[i];
        let h = d[1] * g.ex[i] - d[0] * g.ey[i];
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

    /// Elbow position `B_i` from a joint angle's cosine and sine.
    #[inline(always)]
    pub(crate) fn elbow_cs(&self, i: usize, c: f64, s: f64) -> Vector3<f64> {
        Vector3::from(self.leg_arm(i, c, s).elbow)
    }
}
