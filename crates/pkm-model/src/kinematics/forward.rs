//! The forward geometric model (docs/model.md §2.2): joints to pose.
//!
//! Newton's method on the loop closures `f_i(q, X) = ‖B_i − C_i‖² − L² = 0` in `X`. Since
//! `∂f_i/∂X = 2 d_iᵀ E_i = 2 J_x,i` (row `i` of `J_x`, `d_i = C_i − B_i`), the step is
//! `X ← X − ½ J_x⁻¹ f`. [`Robot::fk`] starts from a given guess (a real-time loop has the last
//! solution); [`Robot::fk_cold`] starts from the home pose and the corners of the working box
//! and keeps only solutions in the robot's working mode; [`Robot::fk_closed_form`] is the
//! three-sphere intersection of a 3-leg robot.

use nalgebra::Vector3;

use crate::error::{pad, KinematicsError};
use crate::kinematics::KinState;
use crate::leg;
use crate::linalg::Lu;
use crate::robot::Robot;
use crate::{Matrix, Vector};

/// Tolerance of the forward model: max over legs of |‖B−C‖² − L²| / (2L), in metres.
pub const FK_TOLERANCE: f64 = 1e-12;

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

/// The loop closure at one iterate: residual (m), worst leg, `f` and `J_x`.
struct Closures<const N: usize> {
    res: f64,
    leg: usize,
    f: Vector<N>,
    jx: Matrix<N>,
}

impl<const N: usize> Robot<N> {
    /// Elbow position `B_i(q_i)`.
    pub fn elbow(&self, i: usize, qi: f64) -> Vector3<f64> {
        let (s, c) = qi.sin_cos();
        self.elbow_cs(i, c, s)
    }

    /// Forearm lower end `C_i(X) = P + c_i + σ_i (h0 + k α) e_z`.
    #[inline(always)]
    pub fn plate_point(&self, i: usize, x: &Vector<N>) -> Vector3<f64> {
        Vector3::from(self.leg_plate_point(i, x))
    }

    /// Loop-closure residuals `f_i = ‖B_i − C_i‖² − L²` (m²).
    pub fn constraints(&self, q: &Vector<N>, x: &Vector<N>) -> Vector<N> {
        let mut f = Vector::<N>::zeros();
        for i in 0..N {
            let (s, c) = q[i].sin_cos();
            let d = leg::forearm(&self.leg_plate_point(i, x), &self.leg_arm(i, c, s));
            f[i] = leg::dot(&d, &d) - self.big_l * self.big_l;
        }
        f
    }

    /// Residual, worst leg, `f` and `J_x` at `X` for given arms (`B_i − A_i`).
    #[inline(always)]
    fn closures_at(&self, arms: &[leg::Arm<f64>; N], x: &Vector<N>) -> Closures<N> {
        let mut out = Closures {
            res: 0.0,
            leg: 0,
            f: Vector::<N>::zeros(),
            jx: Matrix::<N>::zeros(),
        };
        let l2 = self.big_l * self.big_l;
        let inv = 1.0 / (2.0 * self.big_l);
        for i in 0..N {
            let d = leg::forearm(&self.leg_plate_point(i, x), &arms[i]);
            out.f[i] = leg::dot(&d, &d) - l2;
            let row = leg::jx_row::<N>(&d, self.leg(i).sk);
            for c in 0..N {
                out.jx[(i, c)] = row[c];
            }
            let r = out.f[i].abs() * inv;
            if r > out.res {
                out.res = r;
                out.leg = i;
            }
        }
        out
    }

    /// Forward geometric model by Newton's method from `guess` (warm start).
    ///
    /// Converges quadratically from a nearby guess (a real-time loop passes the previous
    /// solution); stops when the residual is below [`FK_TOLERANCE`]. Fails after 12
    /// iterations with the residual and the worst leg. It stays in the assembly mode of its
    /// guess; [`Robot::fk_cold`] checks the mode.
    #[inline]
    pub fn fk(&self, q: &Vector<N>, guess: &Vector<N>) -> Result<FkSolution<N>, KinematicsError> {
        self.fk_newton(q, guess, 12, false)
    }

    /// Forward geometric model when no nearby solution is known: a damped Newton iteration
    /// from the home pose and, if that fails or lands in another assembly mode, from the
    /// centre and the corners of the working box (for a 3-leg robot, the closed form first).
    ///
    /// Only a solution in the robot's working mode (see
    /// [`AssemblyMode`](crate::AssemblyMode)) is returned: joints whose only solution found is
    /// in another mode give [`KinematicsError::OtherAssemblyMode`], naming the pose found and
    /// which legs are elbow-in.
    pub fn fk_cold(&self, q: &Vector<N>) -> Result<FkSolution<N>, KinematicsError> {
        let mut other: Option<KinematicsError> = None;
        let mut accept = |sol: FkSolution<N>| -> Option<FkSolution<N>> {
            let kin = self.kinematics(q, &sol.x);
            let mode = self.assembly_mode(&kin);
            if mode.is_working() {
                Some(sol)
            } else {
                other.get_or_insert(KinematicsError::OtherAssemblyMode {
                    q: pad(q),
                    x: pad(&sol.x),
                    dof: N,
                    elbow_in: mode.elbow_in,
                    plate_flipped: mode.plate_flipped,
                });
                None
            }
        };
        if N == 3 {
            if let Ok(x) = self.fk_closed_form(q) {
                if let Some(s) = self.fk_newton(q, &x, 4, false).ok().and_then(&mut accept) {
                    return Ok(s);
                }
            }
        }
        let mut last = match self.fk_newton(q, &self.home, 60, true) {
            Ok(s) => match accept(s) {
                Some(s) => return Ok(s),
                None => None,
            },
            Err(e) => Some(e),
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
                Ok(s) => {
                    if let Some(s) = accept(s) {
                        return Ok(s);
                    }
                }
                Err(e) => last = Some(e),
            }
        }
        Err(other.or(last).expect("at least one start was tried"))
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
        let mut arms = [self.leg_arm(0, 1.0, 0.0); N];
        for i in 0..N {
            let (s, c) = q[i].sin_cos();
            arms[i] = self.leg_arm(i, c, s);
        }
        self.fk_newton_arms(q, &arms, guess, max_iter, damped)
    }

    #[inline]
    fn fk_newton_arms(
        &self,
        q: &Vector<N>,
        arms: &[leg::Arm<f64>; N],
        guess: &Vector<N>,
        max_iter: usize,
        damped: bool,
    ) -> Result<FkSolution<N>, KinematicsError> {
        if !guess.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite {
                what: "forward-model guess",
            });
        }
        let fail = |c: &Closures<N>, it: usize| KinematicsError::NoConvergence {
            q: pad(q),
            dof: N,
            residual: c.res,
            leg: c.leg,
            iterations: it,
        };
        let mut x = *guess;
        let mut cur = self.closures_at(arms, &x);
        let mut it = 0;
        while cur.res > FK_TOLERANCE {
            if it >= max_iter {
                return Err(fail(&cur, it));
            }
            it += 1;
            let lu = Lu::new(&cur.jx);
            if lu.is_singular() {
                return Err(fail(&cur, it));
            }
            // ∂f/∂X = 2 J_x: the Newton step is ½ J_x⁻¹ f
            let step = lu.solve(&cur.f) * 0.5;
            if damped {
                // Backtracking on ‖f‖: halve until the residual decreases.
                let norm0 = cur.f.norm();
                let mut t = 1.0;
                loop {
                    let xt = x - step * t;
                    let trial = self.closures_at(arms, &xt);
                    if trial.f.norm() < norm0 || t < 1e-4 {
                        x = xt;
                        cur = trial;
                        break;
                    }
                    t *= 0.5;
                }
            } else {
                x -= step;
                cur = self.closures_at(arms, &x);
            }
            if !cur.res.is_finite() {
                break;
            }
        }
        if !cur.res.is_finite() || cur.res > FK_TOLERANCE {
            return Err(fail(&cur, it));
        }
        Ok(FkSolution {
            x,
            iterations: it,
            residual: cur.res,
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
        let mut arms = [self.leg_arm(0, 1.0, 0.0); N];
        for i in 0..N {
            let (s, c) = q[i].sin_cos();
            cos_q[i] = c;
            sin_q[i] = s;
            arms[i] = self.leg_arm(i, c, s);
        }
        let sol = self.fk_newton_arms(q, &arms, guess, 12, false)?;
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
