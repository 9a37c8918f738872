//! The simulated robot: the high-fidelity plant behind the sensors and actuators of docs/simulation.md ("One control period").
//!
//! Per control period `T_s` (sample `k` at `t_k = k T_s`):
//!
//! 1. [`SimRobot::measure`]: encoder quantization of the true `q(t_k)` (plus optional seeded
//!    Gaussian noise), velocity from a backward difference of the measured positions through a
//!    first-order low-pass filter;
//! 2. the controller computes a command from that measurement;
//! 3. [`SimRobot::command`]: saturation, then the computation delay: the command of sample
//!    `k` is applied from `t_{k+d}` (`d = 1` by default), held constant (zero-order hold);
//!    an optional first-order current-loop lag sits between the held command and the joint;
//! 4. [`SimRobot::advance`]: fixed-step RK4 over `[t_k, t_{k+1}]` with `substeps` substeps.
//!    The integrated state is the pose and its rate `(X, Ẋ)`: at each stage the loop closure
//!    is solved exactly by the closed-form inverse model (no Newton iteration, so no warm start
//!    is needed) and the plant's task-space dynamics give `Ẍ` directly
//!    ([`Plant::pose_acceleration_at`]: `Λ Ẍ = …` with `B = J⁻¹ = −J_q⁻¹ J_x`, neither `J`
//!    nor a factorization of `J_x`). The legs' geometry at the end of a (sub)step, which gives
//!    the joint angles `q`, is the geometry of the next one's first stage: it is computed once
//!    and used twice.

pub use pkm_control::filter::VelocityEstimator;
use std::ops::ControlFlow;

use pkm_control::JointState;
use pkm_model::{Plant, PlantError, PoseGeometry, Vector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::invalid::{inv, Invalid};

/// Sensor models.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Quantize positions to encoder counts; default true.
    pub quantize: bool,
    /// Encoder counts per revolution; default 1,280,000 (5000 periods × 256, reconstructed).
    pub counts_per_rev: f64,
    /// Cut-off of the velocity low-pass filter (Hz); 0 = no filter. Default 1000.
    pub velocity_cutoff_hz: f64,
    /// Standard deviation of Gaussian position noise (rad), added before quantization;
    /// default 0 (off).
    pub noise_std: f64,
}

/// `Ok` for a finite value > 0, else the error for `key`.
fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(inv(key, v, "a finite value > 0"))
    }
}

/// `Ok` for a finite value ≥ 0, else the error for `key`.
fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(inv(key, v, "a finite value ≥ 0"))
    }
}

impl SensorConfig {
    /// Checks every value (errors name the scenario key, `sensors.…`): counts per revolution
    /// finite and > 0, cut-off and noise finite and ≥ 0.
    pub fn validate(&self) -> Result<(), Invalid> {
        positive("sensors.counts_per_rev", self.counts_per_rev)?;
        non_negative("sensors.velocity_cutoff_hz", self.velocity_cutoff_hz)?;
        non_negative("sensors.noise_std", self.noise_std)
    }
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            quantize: true,
            counts_per_rev: 1_280_000.0,
            velocity_cutoff_hz: 1000.0,
            noise_std: 0.0,
        }
    }
}

/// Actuator models.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuatorConfig {
    /// Saturate commands at ±`torque_limit`; default true.
    pub saturate: bool,
    /// Peak torque (N·m); default 127 (ETEL TMB0140-100-3RBS).
    pub torque_limit: f64,
    /// Speed limit (rpm), reported when exceeded; default 550.
    pub speed_limit_rpm: f64,
    /// Computation delay in samples; default 1 (the real target's).
    pub delay_samples: usize,
    /// Time constant of a first-order current-loop lag (s); default 0 (off).
    pub current_lag: f64,
}

impl ActuatorConfig {
    /// Checks every value (errors name the scenario key, `actuators.…`): torque and speed
    /// limits finite and > 0, current lag finite and ≥ 0, delay at most [`MAX_DELAY`] samples.
    pub fn validate(&self) -> Result<(), Invalid> {
        positive("actuators.torque_limit", self.torque_limit)?;
        positive("actuators.speed_limit_rpm", self.speed_limit_rpm)?;
        non_negative("actuators.current_lag", self.current_lag)?;
        if self.delay_samples > MAX_DELAY {
            return Err(inv(
                "actuators.delay_samples",
                self.delay_samples,
                &format!("0 to {MAX_DELAY}"),
            ));
        }
        Ok(())
    }
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self {
            saturate: true,
            torque_limit: 127.0,
            speed_limit_rpm: 550.0,
            delay_samples: 1,
            current_lag: 0.0,
        }
    }
}

/// An additive joint disturbance: `Γ_d(t) = constant + amplitude · sin(2π f t)` for a
/// frequency `f ≠ 0`; with `f = 0` (the default) the amplitude is a second constant,
/// `Γ_d = constant + amplitude`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Constant part per joint (N·m); empty = 0.
    pub constant: Vec<f64>,
    /// Sinusoid amplitude per joint (N·m); empty = 0.
    pub amplitude: Vec<f64>,
    /// Sinusoid frequency (Hz); 0 makes the amplitude a constant.
    pub frequency_hz: f64,
}

impl DisturbanceConfig {
    /// Checks every value (errors name the scenario key, `plant.disturbance.…`): finite
    /// constants and amplitudes, a finite frequency ≥ 0, and with `dof` given, vectors that are
    /// empty or have one value per joint.
    pub fn validate(&self, dof: Option<usize>) -> Result<(), Invalid> {
        for (k, v) in [
            ("plant.disturbance.constant", &self.constant),
            ("plant.disturbance.amplitude", &self.amplitude),
        ] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(inv(
                    &format!("{k}[{}]", i + 1),
                    v[i],
                    "finite values (N·m), one per joint",
                ));
            }
            if let Some(n) = dof {
                if !v.is_empty() && v.len() != n {
                    return Err(inv(
                        k,
                        format!("{v:?} ({} values)", v.len()),
                        &format!("empty (no disturbance) or {n} values, one per joint"),
                    ));
                }
            }
        }
        non_negative("plant.disturbance.frequency_hz", self.frequency_hz)
    }
}

/// Integration settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IntegratorConfig {
    /// RK4 substeps per control period; default 1.
    pub substeps: usize,
}

impl IntegratorConfig {
    /// Checks the number of substeps: 1 to 1000.
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(inv("integrator.substeps", self.substeps, "1 to 1000"));
        }
        Ok(())
    }
}

impl Default for IntegratorConfig {
    fn default() -> Self {
        Self { substeps: 1 }
    }
}

/// Quantizes to a step (round to nearest count, halves away from zero).
#[inline(always)]
pub fn quantize(v: f64, step: f64) -> f64 {
    round_half_away(v / step) * step
}

/// `f64::round` (halves away from zero), bit for bit, without the libm call it compiles to on
/// the baseline x86-64 target (which has no rounding instruction), and without a branch or an
/// integer conversion, so that the four joints' roundings can share vector instructions. Below
/// 2⁵², `(|y| + 2⁵²) − 2⁵²` is `|y|` rounded to the nearest integer, ties to even; the
/// difference `r − |y|` is exact, and is −½ exactly for a tie rounded down, which is then moved
/// up (away from zero); the sign is put back. From 2⁵² on `y` is already an integer; NaN and
/// ±∞ are returned as they are.
#[inline(always)]
fn round_half_away(y: f64) -> f64 {
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    let a = y.abs();
    let r = (a + TWO_52) - TWO_52;
    let r = r + if r - a == -0.5 { 1.0 } else { 0.0 };
    if a < TWO_52 {
        r.copysign(y)
    } else {
        y
    }
}

/// The simulated robot.
#[derive(Clone, Debug)]
pub struct SimRobot<const N: usize> {
    plant: Plant<N>,
    plant_unloaded: Option<Plant<N>>,
    /// True joint positions.
    pub q: Vector<N>,
    /// True joint velocities at the start of the last integrated period (the task-space
    /// integrator recovers them in its first stage).
    pub qd: Vector<N>,
    /// Last computed true pose (see [`SimRobot::true_pose`]).
    x: Vector<N>,
    ts: f64,
    sensors: SensorConfig,
    actuators: ActuatorConfig,
    substeps: usize,
    step_q: f64,
    vel: VelocityEstimator<N>,
    queue: [Vector<N>; 8],
    queue_len: usize,
    queue_head: usize,
    held: Vector<N>,
    lagged: Vector<N>,
    rng: ChaCha8Rng,
    noise: Option<Normal<f64>>,
    dist_const: Vector<N>,
    dist_amp: Vector<N>,
    dist_freq: f64,
    carrying: bool,
    xd: Vector<N>,
    /// The legs' geometry at `x`, when known (reused by the next stage evaluated at `x`).
    geo: Option<PoseGeometry<N>>,
    /// Room for the geometry of the inner RK4 stages.
    scratch: Option<PoseGeometry<N>>,
    /// Samples at which a joint exceeded the speed limit.
    pub speed_violations: u64,
    /// First time the speed limit was exceeded.
    pub first_speed_violation: Option<f64>,
    speed_limit: f64,
}

/// Whether the simulated robot's plant period runs as code compiled for AVX2: the processor
/// has AVX2 and the environment variable `PKM_SIMD` is not `baseline` (which keeps the
/// baseline x86-64 code, for comparing the two; both give the same bits). Decided once per
/// process.
pub fn avx2_period() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        let has = std::arch::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let has = false;
        has && std::env::var_os("PKM_SIMD").is_none_or(|v| v != "baseline")
    })
}

/// The legs' geometry at `x` written into `slot` (in place when it already holds one).
#[inline(always)]
fn geometry_into<const N: usize>(
    plant: &Plant<N>,
    x: &Vector<N>,
    slot: &mut Option<PoseGeometry<N>>,
) -> Result<(), PlantError> {
    match slot {
        Some(g) => plant.robot.pose_geometry_into(x, g)?,
        None => *slot = Some(plant.robot.pose_geometry(x)?),
    }
    Ok(())
}

/// Maximum computation delay in samples.
pub const MAX_DELAY: usize = 8;

impl<const N: usize> SimRobot<N> {
    /// A robot at rest at `q0` (pose `x0`). `plant_unloaded` is the plant without the payload,
    /// used when a pick-and-place trajectory says the payload is not carried.
    ///
    /// Every setting is checked first ([`SensorConfig::validate`], [`ActuatorConfig::validate`],
    /// [`IntegratorConfig::validate`], [`DisturbanceConfig::validate`] with `N` joints, a
    /// sample time `ts` finite and > 0, finite initial joints and pose): a value out of range is an
    /// error naming its scenario key, never a division by zero or a NaN later.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        plant: Plant<N>,
        plant_unloaded: Option<Plant<N>>,
        q0: Vector<N>,
        x0: Vector<N>,
        ts: f64,
        sensors: SensorConfig,
        actuators: ActuatorConfig,
        integrator: IntegratorConfig,
        disturbance: &DisturbanceConfig,
        seed: u64,
    ) -> Result<Self, Invalid> {
        sensors.validate()?;
        actuators.validate()?;
        integrator.validate()?;
        disturbance.validate(Some(N))?;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(inv("ts", ts, "a finite sample time > 0 (s): 1 / control_rate"));
        }
        for (key, v) in [("q0", &q0), ("x0", &x0)] {
            if let Some(i) = v.iter().position(|v| !v.is_finite()) {
                return Err(inv(
                    &format!("{key}[{}]", i + 1),
                    v[i],
                    "a finite initial joint position and pose",
                ));
            }
        }
        let vec = |v: &Vec<f64>| {
            let mut out = Vector::<N>::zeros();
            for i in 0..N.min(v.len()) {
                out[i] = v[i];
            }
            out
        };
        let step_q = 2.0 * std::f64::consts::PI / sensors.counts_per_rev;
        let noise = if sensors.noise_std > 0.0 {
            Normal::new(0.0, sensors.noise_std).ok()
        } else {
            None
        };
        let mut s = Self {
            plant,
            plant_unloaded,
            q: q0,
            qd: Vector::<N>::zeros(),
            x: x0,
            ts,
            sensors,
            actuators,
            substeps: integrator.substeps.max(1),
            step_q,
            vel: VelocityEstimator::new(q0, ts, sensors.velocity_cutoff_hz),
            queue: [Vector::<N>::zeros(); MAX_DELAY],
            queue_len: actuators.delay_samples.min(MAX_DELAY),
            queue_head: 0,
            held: Vector::<N>::zeros(),
            lagged: Vector::<N>::zeros(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise,
            dist_const: vec(&disturbance.constant),
            dist_amp: vec(&disturbance.amplitude),
            dist_freq: disturbance.frequency_hz,
            carrying: true,
            xd: Vector::<N>::zeros(),
            geo: None,
            scratch: None,
            speed_violations: 0,
            first_speed_violation: None,
            speed_limit: actuators.speed_limit_rpm * 2.0 * std::f64::consts::PI / 60.0,
        };
        let q_meas = s.measure_positions();
        s.vel = VelocityEstimator::new(q_meas, ts, sensors.velocity_cutoff_hz);
        Ok(s)
    }

    fn measure_positions(&mut self) -> Vector<N> {
        let mut q = self.q;
        if let Some(n) = self.noise {
            for i in 0..N {
                q[i] += n.sample(&mut self.rng);
            }
        }
        if self.sensors.quantize {
            q = q.map(|v| quantize(v, self.step_q));
        }
        q
    }

    /// The measurement at the current sample (positions and estimated velocities).
    #[inline]
    pub fn measure(&mut self) -> JointState<N> {
        let q = self.measure_positions();
        let qd = self.vel.update(&q);
        JointState { q, qd }
    }

    /// Sets whether the payload is carried (pick-and-place).
    pub fn set_carrying(&mut self, on: bool) {
        self.carrying = on;
    }

    /// Hands a command over; returns the saturated command. It is applied after the delay.
    #[inline]
    pub fn command(&mut self, cmd: &Vector<N>) -> Vector<N> {
        let c = if self.actuators.saturate {
            let l = self.actuators.torque_limit;
            cmd.map(|v| v.clamp(-l, l))
        } else {
            *cmd
        };
        if self.queue_len == 0 {
            self.held = c;
        } else {
            self.held = self.queue[self.queue_head];
            self.queue[self.queue_head] = c;
            self.queue_head = (self.queue_head + 1) % self.queue_len;
        }
        c
    }

    /// The torque held over the current period (before the optional current-loop lag).
    pub fn held_torque(&self) -> Vector<N> {
        self.held
    }

    /// The disturbance at time `t`.
    #[inline(always)]
    fn disturbance(&self, t: f64) -> Vector<N> {
        if self.dist_freq != 0.0 {
            self.dist_const + self.dist_amp * (2.0 * std::f64::consts::PI * self.dist_freq * t).sin()
        } else {
            self.dist_const + self.dist_amp
        }
    }

    #[inline(always)]
    fn torque_at(&self, tau0: &Vector<N>, dt: f64) -> Vector<N> {
        let tc = self.actuators.current_lag;
        if tc > 0.0 {
            self.held + (tau0 - self.held) * (-dt / tc).exp()
        } else {
            self.held
        }
    }

    /// The plant in effect (without the payload while it is not carried).
    #[inline(always)]
    fn active_plant(&self) -> &Plant<N> {
        match (&self.plant_unloaded, self.carrying) {
            (Some(p), false) => p,
            _ => &self.plant,
        }
    }

    /// `(Ẍ, q̇)` at a pose whose legs' geometry is known.
    #[inline(always)]
    fn deriv_at(
        &self,
        geo: &PoseGeometry<N>,
        xd: &Vector<N>,
        tau: &Vector<N>,
        dist: &Vector<N>,
    ) -> Result<(Vector<N>, Vector<N>), PlantError> {
        self.active_plant().pose_acceleration_at(geo, xd, tau, dist)
    }

    /// `(Ẍ, q̇)` at a pose, its legs' geometry computed in the scratch room.
    #[inline(always)]
    fn deriv(
        &mut self,
        x: &Vector<N>,
        xd: &Vector<N>,
        tau: &Vector<N>,
        dist: &Vector<N>,
    ) -> Result<(Vector<N>, Vector<N>), PlantError> {
        geometry_into(&self.plant, x, &mut self.scratch)?;
        let geo = self.scratch.as_ref().expect("just computed");
        self.deriv_at(geo, xd, tau, dist)
    }

    /// The true pose at the current state.
    pub fn true_pose(&self) -> Vector<N> {
        self.x
    }

    /// Integrates one control period from time `t`.
    ///
    /// The integrated state is the pose and its rate `(X, Ẋ)`: each RK4 stage solves the loop
    /// closure with the closed-form inverse model (exact, no iteration) and evaluates the
    /// task-space dynamics of [`Plant`]; `q` is recovered at the end of the period from the
    /// legs' geometry there, which the next period's first stage reuses, and `q̇` at the start
    /// of the period from its first stage.
    ///
    /// On x86-64 processors with AVX2 the period runs as code compiled for them (see
    /// [`avx2_period`]): the same operations in the same order, so the same bits.
    pub fn advance(&mut self, t: f64) -> Result<(), PlantError> {
        #[cfg(target_arch = "x86_64")]
        if avx2_period() {
            // SAFETY: the processor has AVX2 (detected at run time by `avx2_period`).
            #[allow(unsafe_code)]
            return unsafe { self.advance_avx2(t) };
        }
        self.advance_period(t)
    }

    /// [`SimRobot::advance`] compiled with AVX2 enabled: every inlined operation of the
    /// period (the legs' SIMD lanes, the task-space terms, the solve) is encoded with VEX
    /// instructions. No FMA is enabled, so no multiply and add are fused: the arithmetic and
    /// its rounding are those of the baseline code, bit for bit (checked by the tests).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn advance_avx2(&mut self, t: f64) -> Result<(), PlantError> {
        self.advance_period(t)
    }

    #[inline(always)]
    fn advance_period(&mut self, t: f64) -> Result<(), PlantError> {
        let h = self.ts / self.substeps as f64;
        let tau0 = self.lagged;
        for sub in 0..self.substeps {
            let t0 = t + sub as f64 * h;
            let off = sub as f64 * h;
            let (x, xd) = (self.x, self.xd);
            let tau_a = self.torque_at(&tau0, off);
            let tau_m = self.torque_at(&tau0, off + 0.5 * h);
            let tau_b = self.torque_at(&tau0, off + h);
            let d_a = self.disturbance(t0);
            let d_m = self.disturbance(t0 + 0.5 * h);
            let d_b = self.disturbance(t0 + h);
            let k1v = xd;
            if self.geo.is_none() {
                geometry_into(&self.plant, &x, &mut self.geo)?;
            }
            let geo = self.geo.as_ref().expect("just computed");
            let (k1a, qd_start) = self.deriv_at(geo, &xd, &tau_a, &d_a)?;
            if sub == 0 {
                // joint velocity at the start of the period
                self.qd = qd_start;
            }
            let x2 = x + k1v * (0.5 * h);
            let v2 = xd + k1a * (0.5 * h);
            let (k2a, _) = self.deriv(&x2, &v2, &tau_m, &d_m)?;
            let x3 = x + v2 * (0.5 * h);
            let v3 = xd + k2a * (0.5 * h);
            let (k3a, _) = self.deriv(&x3, &v3, &tau_m, &d_m)?;
            let x4 = x + v3 * h;
            let v4 = xd + k3a * h;
            let (k4a, _) = self.deriv(&x4, &v4, &tau_b, &d_b)?;
            self.x = x + (k1v + (v2 + v3) * 2.0 + v4) * (h / 6.0);
            self.xd = xd + (k1a + (k2a + k3a) * 2.0 + k4a) * (h / 6.0);
            if !self.x.iter().chain(self.xd.iter()).all(|v| v.is_finite()) {
                self.geo = None;
                return Err(PlantError::NonFinite { what: "state" });
            }
            let x_end = self.x;
            if let Err(e) = geometry_into(&self.plant, &x_end, &mut self.geo) {
                self.geo = None;
                return Err(e);
            }
        }
        self.lagged = self.torque_at(&tau0, self.ts);
        if let Some(g) = &self.geo {
            self.q = g.joint_angles();
        }
        for i in 0..N {
            if self.qd[i].abs() > self.speed_limit {
                self.speed_violations += 1;
                if self.first_speed_violation.is_none() {
                    self.first_speed_violation = Some(t);
                }
                break;
            }
        }
        Ok(())
    }

    /// The plant.
    pub fn plant(&self) -> &Plant<N> {
        &self.plant
    }

    /// One control period of the simulated robot, `[t_k, t_{k+1}]` with `t = t_k`: the one
    /// place where the period is written, for every loop that drives the simulated robot (the
    /// simulator, the plant server, the in-process plant of the real-time runner, the FMU,
    /// Python's `Plant`).
    ///
    /// 1. the payload is carried or not as the reference sample of `t_k` says (pick-and-place);
    /// 2. `torque` goes to the actuators ([`SimRobot::command`]: saturation, delay);
    /// 3. `observe` sees the robot at `t_k` with the torque the actuators took (the saturated
    ///    command): recording, the divergence check ([`SimRobot::joint_error_beyond`]). It may
    ///    end the period there, before the plant moves ([`ControlFlow::Break`]);
    /// 4. the plant advances over the period ([`SimRobot::advance`]); a numerical failure is
    ///    the error, with the state left at `t_k`;
    /// 5. the sensors measure `t_{k+1}` ([`SimRobot::measure`]): the measurement the next
    ///    period's command is computed from.
    ///
    /// The first measurement (of `t_0`) is the caller's [`SimRobot::measure`], once, before the
    /// first period.
    #[inline(always)]
    pub fn period<B>(
        &mut self,
        t: f64,
        carrying: bool,
        torque: &Vector<N>,
        observe: impl FnOnce(&Self, &Vector<N>) -> ControlFlow<B>,
    ) -> Result<PeriodEnd<N, B>, PlantError> {
        self.set_carrying(carrying);
        let applied = self.command(torque);
        if let ControlFlow::Break(b) = observe(self, &applied) {
            return Ok(PeriodEnd::Stopped(b));
        }
        self.advance(t)?;
        Ok(PeriodEnd::Measured(self.measure()))
    }

    /// The joint whose true error from `q_ref` is the largest, and that error (rad), when it
    /// exceeds `threshold` (rad): the divergence check of every loop (the scenario's
    /// `metrics.divergence_joint_error`).
    #[inline]
    pub fn joint_error_beyond(&self, q_ref: &Vector<N>, threshold: f64) -> Option<(usize, f64)> {
        let e = self.q - q_ref;
        (e.amax() > threshold).then(|| {
            let j = e.iamax();
            (j, e[j])
        })
    }
}

/// How a [`SimRobot::period`] ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PeriodEnd<const N: usize, B> {
    /// The plant advanced over the period: the measurement of `t_{k+1}`.
    Measured(JointState<N>),
    /// The observer ended the period before the plant advanced, for this reason.
    Stopped(B),
}

#[cfg(test)]
mod tests;
