//! Kinematics of the Delta-like family (spec §2; paper eq 1-4).
//!
//! * Inverse geometric model, closed form per leg, elbow-out branch:
//!   `D_i = C_i − A_i`, `a_i = D_i·e_i`, `b_i = −D_i·e_z`, `K_i = (l² + ‖D_i‖² − L²)/(2l)`,
//!   `q_i = atan2(b_i, a_i) − acos(K_i / √(a_i² + b_i²))`.
//! * Forward geometric model: Newton on `f_i = ‖B_i − C_i‖² − L² = 0` in `X`, warm-started
//!   (`∂f_i/∂X = 2 J_x,i`), with a damped, multi-start cold start, and the closed-form
//!   three-sphere intersection for 3-leg robots.
//! * Velocities: `J_x Ẋ + J_q q̇ = 0`, row `i` of `J_x` = `[d_iᵀ, σ_i k d_i·e_z]`,
//!   `J_q = diag(−d_i·∂B_i/∂q_i)`, `d_i = C_i − B_i`, `J = −J_x⁻¹ J_q`.
//! * Accelerations: `Ẍ = J q̈ + J̇ q̇`, `J̇ q̇ = −J_x⁻¹ (J̇_x Ẋ + J̇_q q̇)`.
//!
//! Every evaluation works on fixed-size values and never allocates. [`KinState`] is the
//! "data" half of the model/data split: it holds everything a dynamic evaluation reuses.

use nalgebra::Vector3;

use crate::error::{pad, KinematicsError, SingularityKind};
use crate::linalg::{condition_number, Lu};
use crate::robot::Robot;
use crate::{Matrix, Vector};

/// Tolerance of the forward model: max over legs of |‖B−C‖² − L²| / (2L), in metres.
pub const FK_TOLERANCE: f64 = 1e-12;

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

/// Result of a forward solve.
#[derive(Clone, Copy, Debug)]
pub struct FkSolution<const N: usize> {
    /// The pose.
    pub x: Vector<N>,
    /// Newton iterations used.
    pub iterations: usize,
    /// Final residual (m).
    pub residual: f64,
}

impl<const N: usize> Robot<N> {
    /// Elbow `B_i` from its joint angle's cosine and sine.
    #[inline(always)]
    fn elbow_cs(&self, i: usize, c: f64, s: f64) -> Vector3<f64> {
        let leg = &self.legs[i];
        leg.pivot + self.l * Vector3::new(c * leg.dir.x, c * leg.dir.y, -s)
    }

    /// Elbow position `B_i(q_i)`.
    pub fn elbow(&self, i: usize, qi: f64) -> Vector3<f64> {
        let (s, c) = qi.sin_cos();
        self.elbow_cs(i, c, s)
    }

    /// Forearm lower end `C_i(X) = P + c_i + σ_i (h0 + k α) e_z`.
    #[inline(always)]
    pub fn plate_point(&self, i: usize, x: &Vector<N>) -> Vector3<f64> {
        let leg = &self.legs[i];
        let lift = leg.sigma * (self.h0 + self.k * Self::alpha(x));
        Vector3::new(x[0] + leg.attach.x, x[1] + leg.attach.y, x[2] + leg.attach.z + lift)
    }

    /// Loop-closure residuals `f_i = ‖B_i − C_i‖² − L²` (m²).
    pub fn constraints(&self, q: &Vector<N>, x: &Vector<N>) -> Vector<N> {
        let mut f = Vector::<N>::zeros();
        for i in 0..N {
            let d = self.plate_point(i, x) - self.elbow(i, q[i]);
            f[i] = d.norm_squared() - self.big_l * self.big_l;
        }
        f
    }

    /// Inverse geometric model (closed form, elbow-out branch), `q_i ∈ (−π, π]`.
    #[inline]
    pub fn ik(&self, x: &Vector<N>) -> Result<Vector<N>, KinematicsError> {
        if !x.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite { what: "pose X" });
        }
        let l = self.l;
        let ll = self.big_l;
        let mut q = Vector::<N>::zeros();
        for i in 0..N {
            let leg = &self.legs[i];
            let dv = self.plate_point(i, x) - leg.pivot;
            let a = dv.x * leg.dir.x + dv.y * leg.dir.y;
            let b = -dv.z;
            let kk = (l * l + dv.norm_squared() - ll * ll) / (2.0 * l);
            let r2 = a * a + b * b;
            if kk * kk > r2 || kk.is_nan() || r2.is_nan() {
                return Err(KinematicsError::Unreachable {
                    leg: i,
                    x: pad(x),
                    dof: N,
                    excess: (kk.abs() - r2.sqrt()).abs(),
                });
            }
            // q = atan2(b, a) − acos(K / r), as one atan2 of cos q and sin q (scaled by r²):
            // cos q = (a K + b √(r² − K²)) / r², sin q = (b K − a √(r² − K²)) / r²
            let w = (r2 - kk * kk).sqrt();
            q[i] = (b * kk - a * w).atan2(a * kk + b * w);
        }
        Ok(q)
    }

    /// Kinematic state at pose `X` from the closed-form inverse model, without trigonometric
    /// calls for the sines and cosines: with `cos θ = a/r`, `sin θ = b/r`, `cos φ = K/r`,
    /// `sin φ = √(1 − (K/r)²)`, `q = θ − φ` gives `cos q` and `sin q` algebraically. `q` itself
    /// (one `atan2` per leg) is filled only if `with_q`; otherwise it is left as NaN.
    #[inline]
    pub fn kinematics_at_pose(&self, x: &Vector<N>, with_q: bool) -> Result<KinState<N>, KinematicsError> {
        if !x.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite { what: "pose X" });
        }
        let l = self.l;
        let ll = self.big_l;
        let mut cos_q = Vector::<N>::zeros();
        let mut sin_q = Vector::<N>::zeros();
        let mut q = Vector::<N>::repeat(f64::NAN);
        for i in 0..N {
            let leg = &self.legs[i];
            let dv = self.plate_point(i, x) - leg.pivot;
            let a = dv.x * leg.dir.x + dv.y * leg.dir.y;
            let b = -dv.z;
            let kk = (l * l + dv.norm_squared() - ll * ll) / (2.0 * l);
            let r2 = a * a + b * b;
            let r = r2.sqrt();
            if kk.abs() > r || kk.is_nan() || r.is_nan() || r == 0.0 {
                return Err(KinematicsError::Unreachable {
                    leg: i,
                    x: pad(x),
                    dof: N,
                    excess: (kk.abs() - r).abs(),
                });
            }
            let inv = 1.0 / r2;
            let sphi = (r2 - kk * kk).max(0.0).sqrt();
            // cos(θ − φ) = (a K + b √(r² − K²)) / r², sin(θ − φ) = (b K − a √(r² − K²)) / r²
            let c = (a * kk + b * sphi) * inv;
            let s = (b * kk - a * sphi) * inv;
            cos_q[i] = c;
            sin_q[i] = s;
            if with_q {
                q[i] = s.atan2(c);
            }
        }
        Ok(self.kinematics_cs(&q, x, &cos_q, &sin_q))
    }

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

    #[inline(always)]
    fn kinematics_cs(&self, q: &Vector<N>, x: &Vector<N>, cos_q: &Vector<N>, sin_q: &Vector<N>) -> KinState<N> {
        let mut d = [Vector3::zeros(); N];
        let mut db = [Vector3::zeros(); N];
        let mut jx = Matrix::<N>::zeros();
        let mut jq = Vector::<N>::zeros();
        for i in 0..N {
            let leg = &self.legs[i];
            let (c, s) = (cos_q[i], sin_q[i]);
            let b = self.elbow_cs(i, c, s);
            let di = self.plate_point(i, x) - b;
            let dbi = -self.l * Vector3::new(s * leg.dir.x, s * leg.dir.y, c);
            jx[(i, 0)] = di.x;
            jx[(i, 1)] = di.y;
            jx[(i, 2)] = di.z;
            if N == 4 {
                jx[(i, 3)] = leg.sigma * self.k * di.z;
            }
            jq[i] = -di.dot(&dbi);
            d[i] = di;
            db[i] = dbi;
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

    /// Forward velocity model `Ẋ = J q̇`.
    #[inline]
    pub fn pose_velocity(&self, kin: &KinState<N>, qd: &Vector<N>) -> Vector<N> {
        kin.j * qd
    }

    /// Inverse velocity model `q̇ = −J_q⁻¹ J_x Ẋ`.
    #[inline]
    pub fn joint_velocity(&self, kin: &KinState<N>, xd: &Vector<N>) -> Vector<N> {
        let t = kin.jx * xd;
        let mut qd = Vector::<N>::zeros();
        for i in 0..N {
            qd[i] = -t[i] / kin.jq[i];
        }
        qd
    }

    /// The two velocity-product vectors `J̇_x Ẋ` and `J̇_q q̇` (per leg).
    #[inline(always)]
    fn velocity_products(&self, kin: &KinState<N>, xd: &Vector<N>, qd: &Vector<N>) -> (Vector<N>, Vector<N>) {
        let ad = Self::alpha(xd);
        let mut jxd_xd = Vector::<N>::zeros();
        let mut jqd_qd = Vector::<N>::zeros();
        for i in 0..N {
            let leg = &self.legs[i];
            let cdot = Vector3::new(xd[0], xd[1], xd[2] + leg.sigma * self.k * ad);
            let dd = cdot - kin.db[i] * qd[i];
            // ∂²B/∂q² = −l (cos q e_i − sin q e_z)
            let ddb = -self.l * Vector3::new(kin.cos_q[i] * leg.dir.x, kin.cos_q[i] * leg.dir.y, -kin.sin_q[i]);
            jxd_xd[i] = dd.dot(&cdot);
            let jqd = -(dd.dot(&kin.db[i]) + kin.d[i].dot(&ddb) * qd[i]);
            jqd_qd[i] = jqd * qd[i];
        }
        (jxd_xd, jqd_qd)
    }

    /// `J̇ q̇ = −J_x⁻¹ (J̇_x Ẋ + J̇_q q̇)`, with `Ẋ = J q̇`.
    #[inline]
    pub fn jdot_qd(&self, kin: &KinState<N>, qd: &Vector<N>) -> Vector<N> {
        let xd = kin.j * qd;
        self.jdot_qd_with(kin, &xd, qd)
    }

    /// `J̇ q̇` when `Ẋ` is already known.
    #[inline]
    pub fn jdot_qd_with(&self, kin: &KinState<N>, xd: &Vector<N>, qd: &Vector<N>) -> Vector<N> {
        let (a, b) = self.velocity_products(kin, xd, qd);
        // −J_x⁻¹ v = J J_q⁻¹ v (J = −J_x⁻¹ J_q): a product instead of two triangular solves
        kin.j * (a + b).component_div(&kin.jq)
    }

    /// The full matrix `J̇ = −J_x⁻¹ (J̇_x J + J̇_q)` (for the Coriolis matrix).
    pub fn jdot(&self, kin: &KinState<N>, qd: &Vector<N>) -> Matrix<N> {
        let xd = kin.j * qd;
        let ad = Self::alpha(&xd);
        let mut jxd = Matrix::<N>::zeros();
        let mut jqd = Matrix::<N>::zeros();
        for i in 0..N {
            let leg = &self.legs[i];
            let cdot = Vector3::new(xd[0], xd[1], xd[2] + leg.sigma * self.k * ad);
            let dd = cdot - kin.db[i] * qd[i];
            let ddb = -self.l * Vector3::new(kin.cos_q[i] * leg.dir.x, kin.cos_q[i] * leg.dir.y, -kin.sin_q[i]);
            jxd[(i, 0)] = dd.x;
            jxd[(i, 1)] = dd.y;
            jxd[(i, 2)] = dd.z;
            if N == 4 {
                jxd[(i, 3)] = leg.sigma * self.k * dd.z;
            }
            jqd[(i, i)] = -(dd.dot(&kin.db[i]) + kin.d[i].dot(&ddb) * qd[i]);
        }
        -kin.lu.solve_matrix(&(jxd * kin.j + jqd))
    }

    /// `J̇(q, q̇) v` for any joint-space vector `v`, without forming `J̇`
    /// (`= −J_x⁻¹ (J̇_x J v + J̇_q v)`); with `v = q̇` it is [`Robot::jdot_qd`]. Used by the
    /// Coriolis term `C(q, q̇) v` of augmented PD and Slotine-Li.
    #[inline]
    pub fn jdot_mul(&self, kin: &KinState<N>, qd: &Vector<N>, v: &Vector<N>) -> Vector<N> {
        let xd = kin.j * qd;
        let xv = kin.j * v;
        let ad = Self::alpha(&xd);
        let av = Self::alpha(&xv);
        let mut rhs = Vector::<N>::zeros();
        for i in 0..N {
            let leg = &self.legs[i];
            let cdot = Vector3::new(xd[0], xd[1], xd[2] + leg.sigma * self.k * ad);
            let cv = Vector3::new(xv[0], xv[1], xv[2] + leg.sigma * self.k * av);
            let dd = cdot - kin.db[i] * qd[i];
            let ddb = -self.l * Vector3::new(kin.cos_q[i] * leg.dir.x, kin.cos_q[i] * leg.dir.y, -kin.sin_q[i]);
            let jqd = -(dd.dot(&kin.db[i]) + kin.d[i].dot(&ddb) * qd[i]);
            rhs[i] = dd.dot(&cv) + jqd * v[i];
        }
        kin.j * rhs.component_div(&kin.jq)
    }

    /// Forward acceleration model `Ẍ = J q̈ + J̇ q̇`.
    #[inline]
    pub fn pose_acceleration(&self, kin: &KinState<N>, qd: &Vector<N>, qdd: &Vector<N>) -> Vector<N> {
        kin.j * qdd + self.jdot_qd(kin, qd)
    }

    /// Inverse acceleration model `q̈ = −J_q⁻¹ (J_x Ẍ + J̇_x Ẋ + J̇_q q̇)`.
    #[inline]
    pub fn joint_acceleration(&self, kin: &KinState<N>, xd: &Vector<N>, xdd: &Vector<N>, qd: &Vector<N>) -> Vector<N> {
        let (a, b) = self.velocity_products(kin, xd, qd);
        let t = kin.jx * xdd + a + b;
        let mut qdd = Vector::<N>::zeros();
        for i in 0..N {
            qdd[i] = -t[i] / kin.jq[i];
        }
        qdd
    }

    /// Inverse models in one call: `(q, q̇, q̈)` and the kinematic state from `(X, Ẋ, Ẍ)`.
    #[inline]
    pub fn inverse_models(
        &self,
        x: &Vector<N>,
        xd: &Vector<N>,
        xdd: &Vector<N>,
    ) -> Result<(KinState<N>, Vector<N>, Vector<N>), KinematicsError> {
        let q = self.ik(x)?;
        let kin = self.kinematics(&q, x);
        if kin.jq.iter().any(|v| *v == 0.0) {
            return Err(KinematicsError::Singular {
                x: pad(x),
                dof: N,
                kind: SingularityKind::Serial,
            });
        }
        let qd = self.joint_velocity(&kin, xd);
        let qdd = self.joint_acceleration(&kin, xd, xdd, &qd);
        Ok((kin, qd, qdd))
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

    /// Residual (m) and worst leg of the loop closure for given elbows.
    #[inline(always)]
    fn residual_with(&self, b: &[Vector3<f64>; N], x: &Vector<N>) -> (f64, usize, Vector<N>) {
        let mut f = Vector::<N>::zeros();
        let mut worst = 0.0;
        let mut leg = 0;
        let l2 = self.big_l * self.big_l;
        let inv = 1.0 / (2.0 * self.big_l);
        for i in 0..N {
            let d = self.plate_point(i, x) - b[i];
            f[i] = d.norm_squared() - l2;
            let r = f[i].abs() * inv;
            if r > worst {
                worst = r;
                leg = i;
            }
        }
        (worst, leg, f)
    }

    /// Newton step matrix `∂f/∂X = 2 J_x` at `X` for given elbows.
    #[inline(always)]
    fn constraint_jacobian(&self, b: &[Vector3<f64>; N], x: &Vector<N>) -> Matrix<N> {
        let mut jx = Matrix::<N>::zeros();
        for i in 0..N {
            let d = self.plate_point(i, x) - b[i];
            jx[(i, 0)] = d.x;
            jx[(i, 1)] = d.y;
            jx[(i, 2)] = d.z;
            if N == 4 {
                jx[(i, 3)] = self.legs[i].sigma * self.k * d.z;
            }
        }
        jx
    }

    /// Forward geometric model by Newton's method from `guess` (warm start).
    ///
    /// Converges quadratically from a nearby guess (a real-time loop passes the previous
    /// solution); stops when the residual is below [`FK_TOLERANCE`]. Fails after
    /// `max_iter` iterations with the residual and the worst leg.
    #[inline]
    pub fn fk(&self, q: &Vector<N>, guess: &Vector<N>) -> Result<FkSolution<N>, KinematicsError> {
        self.fk_newton(q, guess, 12, false)
    }

    /// Forward geometric model from the home pose and, if that fails, from the corners and
    /// centre of the working box, with a damped Newton iteration. Use when no nearby solution
    /// is known.
    pub fn fk_cold(&self, q: &Vector<N>) -> Result<FkSolution<N>, KinematicsError> {
        if N == 3 {
            if let Ok(x) = self.fk_closed_form(q) {
                return self.fk_newton(q, &x, 4, false);
            }
        }
        let mut last = match self.fk_newton(q, &self.home, 60, true) {
            Ok(s) => return Ok(s),
            Err(e) => e,
        };
        let centre = (self.workspace_min + self.workspace_max) * 0.5;
        for corner in 0..=(1usize << N) {
            let mut x0 = centre;
            if corner < (1usize << N) {
                for i in 0..N {
                    let half = 0.5 * (self.workspace_max[i] - self.workspace_min[i]);
                    x0[i] += if corner >> i & 1 == 1 { half } else { -half };
                }
            }
            match self.fk_newton(q, &x0, 60, true) {
                Ok(s) => return Ok(s),
                Err(e) => last = e,
            }
        }
        Err(last)
    }

    fn fk_newton(
        &self,
        q: &Vector<N>,
        guess: &Vector<N>,
        max_iter: usize,
        damped: bool,
    ) -> Result<FkSolution<N>, KinematicsError> {
        if !q.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite {
                what: "joint positions q",
            });
        }
        let mut b = [Vector3::zeros(); N];
        for i in 0..N {
            b[i] = self.elbow(i, q[i]);
        }
        self.fk_newton_b(q, &b, guess, max_iter, damped)
    }

    #[inline]
    fn fk_newton_b(
        &self,
        q: &Vector<N>,
        b: &[Vector3<f64>; N],
        guess: &Vector<N>,
        max_iter: usize,
        damped: bool,
    ) -> Result<FkSolution<N>, KinematicsError> {
        if !guess.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite {
                what: "forward-model guess",
            });
        }
        let b = *b;
        let mut x = *guess;
        let (mut res, mut leg, mut f) = self.residual_with(&b, &x);
        let mut it = 0;
        while res > FK_TOLERANCE {
            if it >= max_iter {
                return Err(KinematicsError::NoConvergence {
                    q: pad(q),
                    dof: N,
                    residual: res,
                    leg,
                    iterations: it,
                });
            }
            it += 1;
            let jx = self.constraint_jacobian(&b, &x);
            let lu = Lu::new(&jx);
            if lu.is_singular() {
                return Err(KinematicsError::NoConvergence {
                    q: pad(q),
                    dof: N,
                    residual: res,
                    leg,
                    iterations: it,
                });
            }
            let step = lu.solve(&f) * 0.5;
            if damped {
                // Backtracking on ‖f‖: halve until the residual decreases.
                let norm0 = f.norm();
                let mut t = 1.0;
                loop {
                    let xt = x - step * t;
                    let (r, lg, ft) = self.residual_with(&b, &xt);
                    if ft.norm() < norm0 || t < 1e-4 {
                        x = xt;
                        res = r;
                        leg = lg;
                        f = ft;
                        break;
                    }
                    t *= 0.5;
                }
            } else {
                x -= step;
                let r = self.residual_with(&b, &x);
                res = r.0;
                leg = r.1;
                f = r.2;
            }
            if !res.is_finite() {
                break;
            }
        }
        if !res.is_finite() || res > FK_TOLERANCE {
            return Err(KinematicsError::NoConvergence {
                q: pad(q),
                dof: N,
                residual: res,
                leg,
                iterations: it,
            });
        }
        Ok(FkSolution {
            x,
            iterations: it,
            residual: res,
        })
    }

    /// Forward model and kinematic state in one call, warm-started from `guess` (the joint
    /// angles' sines and cosines are computed once for both).
    #[inline]
    pub fn fk_kinematics(&self, q: &Vector<N>, guess: &Vector<N>) -> Result<KinState<N>, KinematicsError> {
        if !q.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite {
                what: "joint positions q",
            });
        }
        let mut cos_q = Vector::<N>::zeros();
        let mut sin_q = Vector::<N>::zeros();
        let mut b = [Vector3::zeros(); N];
        for i in 0..N {
            let (s, c) = q[i].sin_cos();
            cos_q[i] = c;
            sin_q[i] = s;
            b[i] = self.elbow_cs(i, c, s);
        }
        let sol = self.fk_newton_b(q, &b, guess, 12, false)?;
        Ok(self.kinematics_cs(q, &sol.x, &cos_q, &sin_q))
    }

    /// A first-order prediction of the pose at `q` from a known state: `X + J (q − q_known)`,
    /// the warm start that lets the forward model converge in one Newton step at 10 kHz.
    #[inline]
    pub fn predict_pose(&self, known: &KinState<N>, q: &Vector<N>) -> Vector<N> {
        known.x + known.j * (q - known.q)
    }

    /// Closed-form forward model of a 3-leg robot with a rigid plate: `P` is the lower
    /// intersection of the three spheres of radius `L` centred at `B_i − c_i`.
    pub fn fk_closed_form(&self, q: &Vector<N>) -> Result<Vector<N>, KinematicsError> {
        if N != 3 {
            return self.fk_cold(q).map(|s| s.x);
        }
        let mut p = [Vector3::zeros(); 3];
        for i in 0..3 {
            p[i] = self.elbow(i, q[i]) - self.legs[i].attach;
        }
        let r = self.big_l;
        let ex = p[1] - p[0];
        let dist = ex.norm();
        let fail = |res: f64| KinematicsError::NoConvergence {
            q: pad(q),
            dof: N,
            residual: res,
            leg: 0,
            iterations: 0,
        };
        if dist == 0.0 {
            return Err(fail(f64::INFINITY));
        }
        let ex = ex / dist;
        let t = p[2] - p[0];
        let i_ = ex.dot(&t);
        let ey = t - ex * i_;
        let ey_n = ey.norm();
        if ey_n == 0.0 {
            return Err(fail(f64::INFINITY));
        }
        let ey = ey / ey_n;
        let ez = ex.cross(&ey);
        let jj = ey.dot(&t);
        let x = dist / 2.0; // equal radii: (r² − r² + d²) / 2d
        let y = (i_ * i_ + jj * jj) / (2.0 * jj) - i_ / jj * x;
        let z2 = r * r - x * x - y * y;
        if z2 < 0.0 {
            return Err(fail(z2.abs().sqrt()));
        }
        let z = z2.sqrt();
        let base = p[0] + ex * x + ey * y;
        let c1 = base + ez * z;
        let c2 = base - ez * z;
        let sol = if c1.z < c2.z { c1 } else { c2 };
        let mut out = Vector::<N>::zeros();
        out[0] = sol.x;
        out[1] = sol.y;
        out[2] = sol.z;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::RobotDescription;
    use nalgebra::Vector4;

    fn veloce() -> Robot<4> {
        Robot::new(RobotDescription::veloce()).unwrap()
    }

    #[test]
    fn ik_rejects_unreachable_with_leg() {
        let r = veloce();
        let e = r.ik(&Vector4::new(0.0, 0.0, -2.0, 0.0)).unwrap_err();
        match e {
            KinematicsError::Unreachable { leg, dof, .. } => {
                assert_eq!(dof, 4);
                assert!(leg < 4);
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
