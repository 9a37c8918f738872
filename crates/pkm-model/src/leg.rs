//! One leg's primitives, each written once (docs/model.md §1-§2).
//!
//! Every model of the crate works leg by leg, and every per-leg computation lives here:
//!
//! * the leg's **inverse model**: with `D_i = C_i(X) − A_i`, the loop closure
//!   `‖D_i − (B_i − A_i)‖² = L²` reads `a_i cos q_i + b_i sin q_i = K_i`
//!   ([`Closure`]: `a_i = D_i·e_i`, `b_i = −D_i·e_z`, `K_i = (l² + ‖D_i‖² − L²)/(2l)`), and its
//!   elbow-out branch `q_i = atan2(b_i, a_i) − acos(K_i / r_i)`, `r_i² = a_i² + b_i²`, is
//!   evaluated without trigonometric calls as `(r² cos q_i, r² sin q_i) = (a K + b w, b K − a w)`,
//!   `w = √(r² − K²)` ([`Closure::elbow_out`]);
//! * the **arm** at `(cos q_i, sin q_i)`: `B_i = A_i + l (cos q_i e_i − sin q_i e_z)`,
//!   `∂B_i/∂q_i = −l (sin q_i e_i + cos q_i e_z)` and `∂²B_i/∂q_i² = −(B_i − A_i)` ([`Arm`]);
//! * the **row of `J_x`**, `[d_iᵀ, σ_i k d_i·e_z]` with `d_i = C_i − B_i` ([`forearm`],
//!   [`jx_row`]), and the diagonal entry `J_q,ii = −d_i·∂B_i/∂q_i` ([`jq`]);
//! * the leg's **rate terms**: `ḋ_i = Ċ_i − (∂B_i/∂q_i) q̇_i`, `(J̇_x Ẋ)_i = ḋ_i·Ċ_i` and
//!   `J̇_q,ii = −(ḋ_i·∂B_i/∂q_i + d_i·∂²B_i/∂q_i² q̇_i)` ([`rates`]).
//!
//! The primitives are generic over the number type [`Lane`]: `f64` for one leg at a time (the
//! joint-space routines) and `F64x4` (`lanes.rs`) for all the legs at once, one SIMD lane per leg (the
//! task-space plant, [`PoseGeometry`](crate::PoseGeometry)). Both run the same operations in
//! the same order, so a leg's values are bit for bit the same either way; unused lanes of a
//! 3-leg robot repeat leg 1 and are never read.
//!
//! The order of every operation is fixed on purpose: the simulator reproduces its results to
//! the last bit from one version to the next only if the models that feed the controllers and
//! the reference keep their rounding.
//!
//! **Branch and sign.** On the elbow-out branch `J_q,ii = l (a_i sin q_i − b_i cos q_i) =
//! −l √(r_i² − K_i²) < 0`; `J_q,ii > 0` means the leg is elbow-in (the other branch), and
//! `J_q,ii = 0` is the serial singularity between the two (leg stretched or folded).

use std::ops::{Add, Div, Mul, Neg, Sub};

use crate::lanes::F64x4;
use nalgebra::Vector3;

/// Per-leg constants precomputed from the description.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Leg {
    /// Actuator pivot `A_i` (m).
    pub pivot: Vector3<f64>,
    /// Unit direction `e_i` of the rear arm at `q_i = 0`.
    pub dir: Vector3<f64>,
    /// Attachment offset `c_i` on the plate (m).
    pub attach: Vector3<f64>,
    /// `σ_i`: 0 for part A, 1 for part B.
    pub sigma: f64,
}

/// A number the leg primitives compute with: one leg (`f64`) or four legs at once (`F64x4`).
pub(crate) trait Lane:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    /// The same value in every lane.
    fn splat(v: f64) -> Self;
    /// Correctly rounded square root, lane by lane.
    fn sqrt(self) -> Self;
}

impl Lane for f64 {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
}

impl Lane for F64x4 {
    #[inline(always)]
    fn splat(v: f64) -> Self {
        F64x4::splat(v)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F64x4::sqrt(self)
    }
}

/// The constants of one leg (`T = f64`) or of all the legs (`T = F64x4`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LegConsts<T> {
    /// Plate attachment `c_i` (m).
    pub cx: T,
    pub cy: T,
    pub cz: T,
    /// Actuator pivot `A_i` (m).
    pub px: T,
    pub py: T,
    pub pz: T,
    /// `e_i` (horizontal).
    pub ex: T,
    pub ey: T,
    /// `σ_i k` (m/rad).
    pub sk: T,
    /// `σ_i h0` (m).
    pub lift: T,
}

/// The legs' constants: one [`LegConsts`] per leg, the same packed one SIMD lane per leg, and
/// the robot's lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LegLanes<const N: usize> {
    pub legs: [LegConsts<f64>; N],
    pub packed: LegConsts<F64x4>,
    /// `l` (m).
    pub l: f64,
    /// `l²` and `L²` (m²).
    pub l2: f64,
    pub big_l2: f64,
    /// `2 l` (m).
    pub two_l: f64,
}

/// `v[i]` in lane `i < N`, `v[0]` in the unused lanes.
#[inline(always)]
pub(crate) fn pack(v: &[f64]) -> F64x4 {
    let n = v.len().min(4);
    let mut a = [v[0]; 4];
    a[..n].copy_from_slice(&v[..n]);
    F64x4::new(a)
}

impl<const N: usize> LegLanes<N> {
    pub(crate) fn new(legs: &[Leg; N], l: f64, big_l: f64, k: f64, h0: f64) -> Self {
        debug_assert!((1..=4).contains(&N), "the lane form holds up to 4 legs");
        let one = |g: &Leg| LegConsts {
            cx: g.attach.x,
            cy: g.attach.y,
            cz: g.attach.z,
            px: g.pivot.x,
            py: g.pivot.y,
            pz: g.pivot.z,
            ex: g.dir.x,
            ey: g.dir.y,
            sk: g.sigma * k,
            lift: g.sigma * h0,
        };
        let consts: [LegConsts<f64>; N] = std::array::from_fn(|i| one(&legs[i]));
        let lane = |f: &dyn Fn(&LegConsts<f64>) -> f64| pack(&std::array::from_fn::<f64, N, _>(|i| f(&consts[i])));
        Self {
            packed: LegConsts {
                cx: lane(&|g| g.cx),
                cy: lane(&|g| g.cy),
                cz: lane(&|g| g.cz),
                px: lane(&|g| g.px),
                py: lane(&|g| g.py),
                pz: lane(&|g| g.pz),
                ex: lane(&|g| g.ex),
                ey: lane(&|g| g.ey),
                sk: lane(&|g| g.sk),
                lift: lane(&|g| g.lift),
            },
            legs: consts,
            l,
            l2: l * l,
            big_l2: big_l * big_l,
            two_l: 2.0 * l,
        }
    }
}

impl<T: Lane> LegConsts<T> {
    /// `C_i(X) = P + c_i + σ_i (h0 + k α) e_z` at the plate position `(x, y, z)` and tool
    /// angle `α` (`σ_i h0 + σ_i k α = σ_i (h0 + k α)` exactly, `σ_i ∈ {0, 1}`).
    #[inline(always)]
    pub fn plate_point(&self, x: T, y: T, z: T, alpha: T) -> [T; 3] {
        [x + self.cx, y + self.cy, z + self.cz + (self.lift + self.sk * alpha)]
    }

    /// `D_i = C_i − A_i`.
    #[inline(always)]
    pub fn offset(&self, c: &[T; 3]) -> [T; 3] {
        [c[0] - self.px, c[1] - self.py, c[2] - self.pz]
    }

    /// `Ċ_i = E_i Ẋ = Ṗ + σ_i k α̇ e_z`.
    #[inline(always)]
    pub fn plate_rate(&self, xd: T, yd: T, zd: T, alpha_d: T) -> [T; 3] {
        [xd, yd, zd + self.sk * alpha_d]
    }

    /// The loop-closure coefficients at `D_i`, for a robot with lengths `lens`.
    #[inline(always)]
    pub fn closure<const N: usize>(&self, lens: &LegLanes<N>, d: &[T; 3]) -> Closure<T> {
        let a = d[0] * self.ex + d[1] * self.ey;
        let b = -d[2];
        Closure {
            a,
            b,
            k: (T::splat(lens.l2) + dot(d, d) - T::splat(lens.big_l2)) / T::splat(lens.two_l),
            r2: a * a + b * b,
        }
    }

    /// The arm at `(cos q_i, sin q_i)`.
    #[inline(always)]
    pub fn arm(&self, l: f64, c: T, s: T) -> Arm<T> {
        let (l, ml) = (T::splat(l), T::splat(-l));
        let offset = [l * (c * self.ex), l * (c * self.ey), l * -s];
        Arm {
            elbow: [self.px + offset[0], self.py + offset[1], self.pz + offset[2]],
            offset,
            rate: [ml * (s * self.ex), ml * (s * self.ey), ml * c],
        }
    }
}

/// One leg's loop closure at a plate point: `a cos q + b sin q = K`, `r² = a² + b²`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Closure<T> {
    pub a: T,
    pub b: T,
    pub k: T,
    pub r2: T,
}

impl Closure<f64> {
    /// The leg reaches the point (see [`reaches`]).
    #[inline(always)]
    pub fn reachable(&self) -> bool {
        reaches(self.k, self.r2)
    }
}

/// A leg with loop-closure coefficients `K` and `r²` reaches its plate point: `K² ≤ r²`, with
/// `r² > 0` and everything finite (a NaN or an overflow is "not reachable", never a NaN angle).
#[inline(always)]
pub(crate) fn reaches(k: f64, r2: f64) -> bool {
    k * k <= r2 && r2 > 0.0 && r2 < f64::INFINITY
}

/// [`reaches`] of every lane at once (the unused lanes of a robot with fewer than four legs
/// repeat leg 1): the same comparisons, combined without a branch per lane so that the
/// compiler can evaluate them as vector comparisons.
#[inline(always)]
pub(crate) fn all_reach(k: F64x4, r2: F64x4) -> bool {
    ((k * k).le(r2) & r2.gt(F64x4::ZERO) & r2.lt(F64x4::splat(f64::INFINITY))).all()
}

impl<T: Lane> Closure<T> {
    /// The elbow-out branch as `(r² cos q, r² sin q) = (a K + b w, b K − a w)`,
    /// `w = √(r² − K²)`; only meaningful where the leg reaches.
    #[inline(always)]
    pub fn elbow_out(&self) -> (T, T) {
        let w = (self.r2 - self.k * self.k).sqrt();
        (self.a * self.k + self.b * w, self.b * self.k - self.a * w)
    }

    /// `(cos q, sin q)` of the elbow-out branch from [`Closure::elbow_out`].
    #[inline(always)]
    pub fn cos_sin(&self, (c, s): (T, T)) -> (T, T) {
        let inv = T::splat(1.0) / self.r2;
        (c * inv, s * inv)
    }
}

/// One rear arm at a joint angle: the elbow `B_i`, `B_i − A_i` and `∂B_i/∂q_i`
/// (`∂²B_i/∂q_i² = −(B_i − A_i)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Arm<T> {
    /// `B_i = A_i + l (cos q e_i − sin q e_z)`.
    pub elbow: [T; 3],
    /// `B_i − A_i = l (cos q e_i − sin q e_z)`.
    pub offset: [T; 3],
    /// `∂B_i/∂q_i = −l (sin q e_i + cos q e_z)`.
    pub rate: [T; 3],
}

impl<T: Lane> Arm<T> {
    /// `∂²B_i/∂q_i² = −l (cos q e_i − sin q e_z) = −(B_i − A_i)`.
    #[inline(always)]
    pub fn curvature(&self) -> [T; 3] {
        [-self.offset[0], -self.offset[1], -self.offset[2]]
    }
}

#[inline(always)]
pub(crate) fn dot<T: Lane>(a: &[T; 3], b: &[T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `d_i = C_i − B_i`, from the plate point `C_i`.
#[inline(always)]
pub(crate) fn forearm<T: Lane>(plate_point: &[T; 3], arm: &Arm<T>) -> [T; 3] {
    [
        plate_point[0] - arm.elbow[0],
        plate_point[1] - arm.elbow[1],
        plate_point[2] - arm.elbow[2],
    ]
}

/// `J_q,ii = −d_i·∂B_i/∂q_i`.
#[inline(always)]
pub(crate) fn jq<T: Lane>(d: &[T; 3], arm: &Arm<T>) -> T {
    -dot(d, &arm.rate)
}

/// Row `i` of `J_x`: `[d_iᵀ, σ_i k d_i·e_z]` (`N` entries; the last only for a 4-leg robot).
/// The same shape is `E_iᵀ v` for any 3-vector `v`.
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
pub(crate) fn rates<T: Lane>(d: &[T; 3], db: &[T; 3], ddb: &[T; 3], cdot: &[T; 3], qd: T) -> ([T; 3], T) {
    let dd = [cdot[0] - db[0] * qd, cdot[1] - db[1] * qd, cdot[2] - db[2] * qd];
    let jqd = -(dot(&dd, db) + dot(d, ddb) * qd);
    (dd, jqd)
}
