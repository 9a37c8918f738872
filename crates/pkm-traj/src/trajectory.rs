//! Cartesian trajectories `X(t)` with analytic `Ẋ(t)`, `Ẍ(t)` (docs/simulation.md, "Trajectories").
//!
//! * [`T2`]: closed-form periodic path `x = a cos φ, y = b sin φ, z = z0 + c sin 2φ,
//!   α = α_a sin φ` with the start-up time warp `φ̇ = ω r(t/T_r)`, `r(τ) = 10τ³ − 15τ⁴ + 6τ⁵`.
//! * [`PickAndPlace`] (T1): rise, travel along y with α turning, descend; dwell; return.
//! * [`Waypoints`]: timed poses joined by rest-to-rest quintic segments.
//! * [`Spline`]: `X(t)` samples (from a CSV file) joined by a clamped cubic spline.
//! * [`Fourier`]: a finite Fourier series per coordinate, the excitation trajectory of
//!   parameter identification.
//!
//! Every trajectory is smooth to the acceleration and starts at rest.

use pkm_model::Vector;
use std::f64::consts::PI;

/// A Cartesian reference `X(t)` for an `N`-DOF robot.
pub trait Trajectory<const N: usize>: Send + Sync {
    /// `(X, Ẋ, Ẍ)` at time `t` (s).
    fn sample(&self, t: f64) -> (Vector<N>, Vector<N>, Vector<N>);

    /// `Some((t0, T))` if the trajectory is periodic with period `T` from `t0` on.
    fn periodicity(&self) -> Option<(f64, f64)> {
        None
    }

    /// Whether the payload is carried at time `t` (pick-and-place); `None` if the trajectory
    /// has no notion of it (the payload is then always on).
    fn carrying(&self, _t: f64) -> Option<bool> {
        None
    }
}

/// Quintic smoothstep `S(τ) = 10τ³ − 15τ⁴ + 6τ⁵` on [0, 1] with its first two derivatives.
#[inline]
pub fn quintic(tau: f64) -> (f64, f64, f64) {
    if tau <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    if tau >= 1.0 {
        return (1.0, 0.0, 0.0);
    }
    let t2 = tau * tau;
    let t3 = t2 * tau;
    (
        t3 * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * (1.0 - 2.0 * tau + t2),
        60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2),
    )
}

/// T2: closed-form periodic trajectory with a start-up time warp (docs/paper.md, "The trajectories").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct T2 {
    /// Semi-axis along x (m).
    pub a: f64,
    /// Semi-axis along y (m).
    pub b: f64,
    /// Amplitude of the vertical figure-eight (m).
    pub c: f64,
    /// Centre height (m).
    pub z0: f64,
    /// Amplitude of α (rad).
    pub alpha_amp: f64,
    /// Angular rate of φ after start-up (rad/s).
    pub omega: f64,
    /// Start-up time `T_r` (s).
    pub ramp: f64,
}

impl Default for T2 {
    fn default() -> Self {
        Self {
            a: 0.1,
            b: 0.1,
            c: 0.025,
            z0: -0.55,
            alpha_amp: PI / 4.0,
            omega: 2.0 * PI,
            ramp: 2.0,
        }
    }
}

impl T2 {
    /// `(φ, φ̇, φ̈)` at `t`.
    pub fn phase(&self, t: f64) -> (f64, f64, f64) {
        let t = t.max(0.0);
        if self.ramp > 0.0 && t < self.ramp {
            let tau = t / self.ramp;
            let t2 = tau * tau;
            let t4 = t2 * t2;
            // ∫ r = 2.5τ⁴ − 3τ⁵ + τ⁶
            let integral = t4 * (2.5 - 3.0 * tau + t2);
            let (r, rd, _) = quintic(tau);
            (
                self.omega * self.ramp * integral,
                self.omega * r,
                self.omega * rd / self.ramp,
            )
        } else {
            (self.omega * (t - self.ramp / 2.0), self.omega, 0.0)
        }
    }
}

impl<const N: usize> Trajectory<N> for T2 {
    fn sample(&self, t: f64) -> (Vector<N>, Vector<N>, Vector<N>) {
        let (p, pd, pdd) = self.phase(t);
        let (s, c) = p.sin_cos();
        let (s2, c2) = (2.0 * p).sin_cos();
        let pd2 = pd * pd;
        let mut x = Vector::<N>::zeros();
        let mut xd = Vector::<N>::zeros();
        let mut xdd = Vector::<N>::zeros();
        x[0] = self.a * c;
        xd[0] = -self.a * s * pd;
        xdd[0] = -self.a * (c * pd2 + s * pdd);
        x[1] = self.b * s;
        xd[1] = self.b * c * pd;
        xdd[1] = self.b * (-s * pd2 + c * pdd);
        x[2] = self.z0 + self.c * s2;
        xd[2] = 2.0 * self.c * c2 * pd;
        xdd[2] = self.c * (-4.0 * s2 * pd2 + 2.0 * c2 * pdd);
        if N == 4 {
            x[3] = self.alpha_amp * s;
            xd[3] = self.alpha_amp * c * pd;
            xdd[3] = self.alpha_amp * (-s * pd2 + c * pdd);
        }
        (x, xd, xdd)
    }

    fn periodicity(&self) -> Option<(f64, f64)> {
        if self.omega > 0.0 {
            Some((self.ramp.max(0.0), 2.0 * PI / self.omega))
        } else {
            None
        }
    }
}

/// T1: pick-and-place cycle (docs/paper.md, "The trajectories"). One cycle: dwell at the pick point, travel out
/// (rising `height`, moving `travel` along y, turning α by `turn`, descending, the vertical
/// moves blended into the travel), dwell at the place point, travel back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PickAndPlace {
    /// Centre of the cycle (x, y, z) (m); the pick and place points are at `y ∓ travel/2`
    /// and `z − height/2`.
    pub centre: [f64; 3],
    /// Travel along y (m).
    pub travel: f64,
    /// Rise and descent (m).
    pub height: f64,
    /// Rotation during the travel (rad).
    pub turn: f64,
    /// Duration of one travel (s).
    pub travel_time: f64,
    /// Dwell at each end (s).
    pub dwell: f64,
    /// Fraction of the travel time over which the rise (and the descent) happens, in (0, 0.5].
    pub vertical_fraction: f64,
}

impl Default for PickAndPlace {
    fn default() -> Self {
        Self {
            centre: [0.0, 0.0, -0.55],
            travel: 0.305,
            height: 0.025,
            turn: PI / 2.0,
            travel_time: 0.3,
            dwell: 0.2,
            vertical_fraction: 0.4,
        }
    }
}

impl PickAndPlace {
    /// Cycle duration (s).
    pub fn period(&self) -> f64 {
        2.0 * (self.travel_time + self.dwell)
    }

    /// One travel: progress `u(τ)` along the path and the lift `w(τ)` ∈ [0, 1], both with
    /// their time derivatives (per second).
    fn travel_profile(&self, tt: f64) -> ((f64, f64, f64), (f64, f64, f64)) {
        let tau = tt / self.travel_time;
        let (u, ud, udd) = quintic(tau);
        let inv = 1.0 / self.travel_time;
        let f = self.vertical_fraction;
        let (w, wd, wdd) = if tau < f {
            let (a, b, c) = quintic(tau / f);
            (a, b / f, c / (f * f))
        } else if tau > 1.0 - f {
            let (a, b, c) = quintic((1.0 - tau) / f);
            (a, -b / f, c / (f * f))
        } else {
            (1.0, 0.0, 0.0)
        };
        ((u, ud * inv, udd * inv * inv), (w, wd * inv, wdd * inv * inv))
    }
}

impl<const N: usize> Trajectory<N> for PickAndPlace {
    fn sample(&self, t: f64) -> (Vector<N>, Vector<N>, Vector<N>) {
        let period = self.period();
        let tc = t.max(0.0) % period;
        let d = self.dwell;
        let tt = self.travel_time;
        // direction: +1 out (pick → place), −1 back; progress from the pick point
        let (p, pd, pdd, w, wd, wdd) = if tc < d {
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        } else if tc < d + tt {
            let ((u, ud, udd), (w, wd, wdd)) = self.travel_profile(tc - d);
            (u, ud, udd, w, wd, wdd)
        } else if tc < 2.0 * d + tt {
            (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        } else {
            let ((u, ud, udd), (w, wd, wdd)) = self.travel_profile(tc - 2.0 * d - tt);
            (1.0 - u, -ud, -udd, w, wd, wdd)
        };
        let [cx, cy, cz] = self.centre;
        let mut x = Vector::<N>::zeros();
        let mut xd = Vector::<N>::zeros();
        let mut xdd = Vector::<N>::zeros();
        x[0] = cx;
        x[1] = cy - self.travel / 2.0 + self.travel * p;
        xd[1] = self.travel * pd;
        xdd[1] = self.travel * pdd;
        x[2] = cz - self.height / 2.0 + self.height * w;
        xd[2] = self.height * wd;
        xdd[2] = self.height * wdd;
        if N == 4 {
            x[3] = -self.turn / 2.0 + self.turn * p;
            xd[3] = self.turn * pd;
            xdd[3] = self.turn * pdd;
        }
        (x, xd, xdd)
    }

    fn periodicity(&self) -> Option<(f64, f64)> {
        Some((0.0, self.period()))
    }

    fn carrying(&self, t: f64) -> Option<bool> {
        let tc = t.max(0.0) % self.period();
        // picked at the end of the first dwell, dropped on arrival at the place point
        Some(tc >= self.dwell && tc < self.dwell + self.travel_time)
    }
}

/// Timed waypoints joined by rest-to-rest quintic segments (the robot stops at each one).
#[derive(Clone, Debug, PartialEq)]
pub struct Waypoints<const N: usize> {
    times: Vec<f64>,
    poses: Vec<Vector<N>>,
}

/// A trajectory definition error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The data is not usable.
    #[error("{0}")]
    Invalid(String),
}

impl<const N: usize> Waypoints<N> {
    /// `times` strictly increasing, starting at 0; one pose per time.
    pub fn new(times: Vec<f64>, poses: Vec<Vector<N>>) -> Result<Self, TrajectoryError> {
        check_times(&times, poses.len())?;
        Ok(Self { times, poses })
    }
}

fn check_times(times: &[f64], n: usize) -> Result<(), TrajectoryError> {
    if times.len() != n || n < 2 {
        return Err(TrajectoryError::Invalid(format!(
            "need at least 2 samples with one time each (got {} times, {n} poses)",
            times.len()
        )));
    }
    if times[0] != 0.0 {
        return Err(TrajectoryError::Invalid(format!(
            "the first time must be 0 (got {})",
            times[0]
        )));
    }
    for w in times.windows(2) {
        if w[1] <= w[0] || w[1].is_nan() || !w[1].is_finite() {
            return Err(TrajectoryError::Invalid(format!(
                "times must increase strictly (got {} then {})",
                w[0], w[1]
            )));
        }
    }
    Ok(())
}

fn segment(times: &[f64], t: f64) -> usize {
    match times.binary_search_by(|v| v.partial_cmp(&t).unwrap_or(std::cmp::Ordering::Less)) {
        Ok(i) => i.min(times.len() - 2),
        Err(i) => i.saturating_sub(1).min(times.len() - 2),
    }
}

impl<const N: usize> Trajectory<N> for Waypoints<N> {
    fn sample(&self, t: f64) -> (Vector<N>, Vector<N>, Vector<N>) {
        let last = *self.times.last().expect("validated");
        if t >= last {
            return (
                *self.poses.last().expect("validated"),
                Vector::<N>::zeros(),
                Vector::<N>::zeros(),
            );
        }
        let i = segment(&self.times, t.max(0.0));
        let h = self.times[i + 1] - self.times[i];
        let (s, sd, sdd) = quintic((t - self.times[i]) / h);
        let dx = self.poses[i + 1] - self.poses[i];
        (self.poses[i] + dx * s, dx * (sd / h), dx * (sdd / (h * h)))
    }
}

/// Samples `X(t_k)` joined by a cubic spline per coordinate, clamped to zero velocity at
/// both ends (the trajectory starts and ends at rest); used for CSV trajectories.
#[derive(Clone, Debug, PartialEq)]
pub struct Spline<const N: usize> {
    times: Vec<f64>,
    values: Vec<Vector<N>>,
    second: Vec<Vector<N>>,
}

impl<const N: usize> Spline<N> {
    /// Builds the clamped cubic spline through the samples.
    pub fn new(times: Vec<f64>, values: Vec<Vector<N>>) -> Result<Self, TrajectoryError> {
        check_times(&times, values.len())?;
        let n = times.len();
        let mut second = vec![Vector::<N>::zeros(); n];
        // Tridiagonal system for the second derivatives, clamped ends (first derivative 0).
        let mut cprime = vec![0.0; n];
        let mut dprime = vec![Vector::<N>::zeros(); n];
        for i in 0..n {
            let (a, b, c, d) = if i == 0 {
                let h = times[1] - times[0];
                (0.0, h / 3.0, h / 6.0, (values[1] - values[0]) / h)
            } else if i == n - 1 {
                let h = times[n - 1] - times[n - 2];
                (h / 6.0, h / 3.0, 0.0, -(values[n - 1] - values[n - 2]) / h)
            } else {
                let h0 = times[i] - times[i - 1];
                let h1 = times[i + 1] - times[i];
                (
                    h0 / 6.0,
                    (h0 + h1) / 3.0,
                    h1 / 6.0,
                    (values[i + 1] - values[i]) / h1 - (values[i] - values[i - 1]) / h0,
                )
            };
            if i == 0 {
                cprime[0] = c / b;
                dprime[0] = d / b;
            } else {
                let m = b - a * cprime[i - 1];
                cprime[i] = c / m;
                dprime[i] = (d - dprime[i - 1] * a) / m;
            }
        }
        second[n - 1] = dprime[n - 1];
        for i in (0..n - 1).rev() {
            second[i] = dprime[i] - second[i + 1] * cprime[i];
        }
        Ok(Self { times, values, second })
    }

    /// Duration covered by the samples (s).
    pub fn duration(&self) -> f64 {
        *self.times.last().expect("validated")
    }
}

impl<const N: usize> Trajectory<N> for Spline<N> {
    fn sample(&self, t: f64) -> (Vector<N>, Vector<N>, Vector<N>) {
        if t >= self.duration() {
            return (
                *self.values.last().expect("validated"),
                Vector::<N>::zeros(),
                Vector::<N>::zeros(),
            );
        }
        let t = t.max(0.0);
        let i = segment(&self.times, t);
        let h = self.times[i + 1] - self.times[i];
        let a = (self.times[i + 1] - t) / h;
        let b = (t - self.times[i]) / h;
        let (y0, y1) = (self.values[i], self.values[i + 1]);
        let (m0, m1) = (self.second[i], self.second[i + 1]);
        let x = y0 * a + y1 * b + (m0 * (a * a * a - a) + m1 * (b * b * b - b)) * (h * h / 6.0);
        let xd = (y1 - y0) / h + (m1 * (3.0 * b * b - 1.0) - m0 * (3.0 * a * a - 1.0)) * (h / 6.0);
        let xdd = m0 * a + m1 * b;
        (x, xd, xdd)
    }
}

/// Parses a CSV of `t, x, y, z[, alpha]` rows into a spline (see [`parse_csv_samples`]); every
/// row must have `N + 1` columns.
pub fn parse_csv<const N: usize>(text: &str, origin: &str) -> Result<Spline<N>, TrajectoryError> {
    let (times, poses) = parse_rows(text, origin, Some(N + 1))?;
    let values = poses.iter().map(|p| Vector::<N>::from_column_slice(p)).collect();
    Spline::new(times, values).map_err(|e| TrajectoryError::Invalid(format!("{origin}: {e}")))
}

/// Parses a CSV of `t, x, y, z[, alpha]` rows (comma-separated; the first line may be a
/// header; `#` starts a comment): the times and the poses. Every row has the width of the
/// first one, 4 or 5 columns; any other line that is not numbers is an error naming its line
/// and column.
pub fn parse_csv_samples(text: &str, origin: &str) -> Result<(Vec<f64>, Vec<Vec<f64>>), TrajectoryError> {
    parse_rows(text, origin, None)
}

/// The rows of a trajectory CSV; `width` (columns, t included) is required when given.
fn parse_rows(text: &str, origin: &str, width: Option<usize>) -> Result<(Vec<f64>, Vec<Vec<f64>>), TrajectoryError> {
    let mut times = Vec::new();
    let mut values: Vec<Vec<f64>> = Vec::new();
    let mut first = true;
    for (lineno, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let is_first = std::mem::replace(&mut first, false);
        let fields: Vec<&str> = line.split(',').map(|f| f.trim()).collect();
        let nums: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        let nums = match nums {
            Ok(v) => v,
            // at most one header line, the first one
            Err(_) if is_first => continue,
            Err(_) => {
                let bad = fields.iter().position(|f| f.parse::<f64>().is_err()).unwrap_or(0);
                return Err(TrajectoryError::Invalid(format!(
                    "{origin}:{}: column {}: `{}` is not a number (rows are `t, x, y, z[, alpha]` separated by commas; only the first line may be a header)",
                    lineno + 1,
                    bad + 1,
                    fields[bad],
                )));
            }
        };
        let want = width.or(values.first().map(|v| v.len() + 1));
        if !(nums.len() == 4 || nums.len() == 5) || want.is_some_and(|w| w != nums.len()) {
            return Err(TrajectoryError::Invalid(format!(
                "{origin}:{}: expected {} columns (t, x, y, z[, alpha]), got {}",
                lineno + 1,
                want.map(|w| w.to_string()).unwrap_or_else(|| "4 or 5".into()),
                nums.len(),
            )));
        }
        if let Some(i) = nums.iter().position(|v| !v.is_finite()) {
            return Err(TrajectoryError::Invalid(format!(
                "{origin}:{}: column {}: non-finite value",
                lineno + 1,
                i + 1
            )));
        }
        times.push(nums[0]);
        values.push(nums[1..].to_vec());
    }
    if times.is_empty() {
        return Err(TrajectoryError::Invalid(format!("{origin}: no samples")));
    }
    Ok((times, values))
}

/// A finite Fourier series per pose coordinate, the classic excitation trajectory of
/// parameter identification:
///
/// ```text
/// X(τ) = X_c + Σ_{l=1..L} (S_l sin(l ω τ) + C_l cos(l ω τ)),
/// ```
///
/// band-limited to `L ω` (so its data can be low-pass filtered without distorting it) and
/// periodic. `τ(t)` is the start-up time warp of [`T2`] (`τ̇ = r(t/T_r)`, `τ = t − T_r/2`
/// after the start-up), so the trajectory starts at rest at `X(0) = X_c + Σ C_l` with zero
/// acceleration and is periodic with period `2π/ω` from `T_r` on.
#[derive(Clone, Debug, PartialEq)]
pub struct Fourier<const N: usize> {
    centre: Vector<N>,
    omega: f64,
    sin: Vec<Vector<N>>,
    cos: Vec<Vector<N>>,
    ramp: f64,
}

impl<const N: usize> Fourier<N> {
    /// `centre` `X_c`, fundamental `period` `2π/ω` (s), start-up time `ramp` `T_r` (s), and the
    /// coefficients of harmonics 1, 2, … (a shorter list is padded with zeros).
    pub fn new(
        centre: Vector<N>,
        period: f64,
        ramp: f64,
        mut sin: Vec<Vector<N>>,
        mut cos: Vec<Vector<N>>,
    ) -> Result<Self, TrajectoryError> {
        if !(period.is_finite() && period > 0.0) {
            return Err(TrajectoryError::Invalid(format!(
                "the period must be a finite value > 0 (got {period})"
            )));
        }
        if !(ramp.is_finite() && ramp >= 0.0) {
            return Err(TrajectoryError::Invalid(format!(
                "the start-up time must be a finite value ≥ 0 (got {ramp})"
            )));
        }
        let finite = |v: &Vector<N>| v.iter().all(|x| x.is_finite());
        if !finite(&centre) || !sin.iter().all(finite) || !cos.iter().all(finite) {
            return Err(TrajectoryError::Invalid(
                "the centre and every coefficient must be finite".into(),
            ));
        }
        let harmonics = sin.len().max(cos.len());
        sin.resize(harmonics, Vector::<N>::zeros());
        cos.resize(harmonics, Vector::<N>::zeros());
        Ok(Self {
            centre,
            omega: 2.0 * PI / period,
            sin,
            cos,
            ramp,
        })
    }

    /// Number of harmonics `L`.
    pub fn harmonics(&self) -> usize {
        self.sin.len()
    }

    /// The highest frequency in the series, `L ω / 2π` (Hz).
    pub fn bandwidth_hz(&self) -> f64 {
        self.harmonics() as f64 * self.omega / (2.0 * PI)
    }
}

impl<const N: usize> Trajectory<N> for Fourier<N> {
    fn sample(&self, t: f64) -> (Vector<N>, Vector<N>, Vector<N>) {
        // T2's phase at unit rate is the warped time τ with τ̇ and τ̈.
        let warp = T2 {
            omega: 1.0,
            ramp: self.ramp,
            ..T2::default()
        };
        let (tau, tau_d, tau_dd) = warp.phase(t);
        let mut x = self.centre;
        let mut x1 = Vector::<N>::zeros();
        let mut x2 = Vector::<N>::zeros();
        for (l, (s, c)) in self.sin.iter().zip(self.cos.iter()).enumerate() {
            let w = (l + 1) as f64 * self.omega;
            let (sn, cs) = (w * tau).sin_cos();
            x += s * sn + c * cs;
            x1 += (s * cs - c * sn) * w;
            x2 -= (s * sn + c * cs) * (w * w);
        }
        (x, x1 * tau_d, x2 * (tau_d * tau_d) + x1 * tau_dd)
    }

    fn periodicity(&self) -> Option<(f64, f64)> {
        Some((self.ramp, 2.0 * PI / self.omega))
    }
}

#[cfg(test)]
mod fourier_tests {
    use super::*;

    fn series() -> Fourier<4> {
        Fourier::new(
            Vector::<4>::new(0.0, 0.0, -0.55, 0.0),
            4.0,
            1.0,
            vec![
                Vector::<4>::new(0.05, 0.02, 0.01, 0.3),
                Vector::<4>::new(0.0, 0.01, 0.0, 0.1),
            ],
            vec![Vector::<4>::new(0.01, 0.0, 0.005, 0.0)],
        )
        .unwrap()
    }

    #[test]
    fn fourier_derivatives_match_central_differences() {
        let f = series();
        let h = 1e-5;
        for t in [0.3, 0.99, 1.7, 5.25] {
            let (x0, v0, a0) = f.sample(t);
            let (xm, vm, _) = f.sample(t - h);
            let (xp, vp, _) = f.sample(t + h);
            let v_fd = (xp - xm) / (2.0 * h);
            let a_fd = (vp - vm) / (2.0 * h);
            assert!((v_fd - v0).norm() < 1e-7, "t = {t}: {v_fd:?} vs {v0:?}");
            assert!(
                (a_fd - a0).norm() < 1e-5 * (1.0 + a0.norm()),
                "t = {t}: {a_fd:?} vs {a0:?}"
            );
            assert!(x0.iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn fourier_starts_at_rest_at_centre_plus_cosines_and_is_periodic_after_the_start_up() {
        let f = series();
        let (x, v, a) = f.sample(0.0);
        assert!((x - Vector::<4>::new(0.01, 0.0, -0.545, 0.0)).norm() < 1e-15);
        assert_eq!(v.norm(), 0.0);
        assert_eq!(a.norm(), 0.0);
        let (t0, period) = f.periodicity().unwrap();
        assert_eq!((t0, period), (1.0, 4.0));
        let (x1, v1, a1) = f.sample(2.3);
        let (x2, v2, a2) = f.sample(2.3 + period);
        assert!((x1 - x2).norm() < 1e-12 && (v1 - v2).norm() < 1e-11 && (a1 - a2).norm() < 1e-10);
        assert_eq!(f.harmonics(), 2);
        assert!((f.bandwidth_hz() - 0.5).abs() < 1e-15);
    }

    #[test]
    fn fourier_rejects_a_bad_period_and_non_finite_coefficients() {
        let c = Vector::<4>::zeros();
        assert!(Fourier::new(c, 0.0, 1.0, vec![], vec![]).is_err());
        assert!(Fourier::new(c, 1.0, -1.0, vec![], vec![]).is_err());
        assert!(Fourier::new(c, 1.0, 1.0, vec![Vector::<4>::repeat(f64::NAN)], vec![]).is_err());
    }
}
