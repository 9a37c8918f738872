//! Shared helpers of the pkm-control integration tests: Veloce, a check state inside the
//! working box, a smooth periodic trajectory, two plants (the high-fidelity one and the
//! controllers' own nominal model) and a fixed-step RK4 closed loop with zero-order hold.
#![allow(dead_code)]

use pkm_control::{Controller, ControllerConfig, JointState, Reference};
use pkm_model::{Matrix, Plant, PlantConfig, Robot, RobotDescription, Theta, Vector};

/// Control period of Veloce (10 kHz).
pub const TS: f64 = 1e-4;

/// Veloce as specified.
pub fn veloce() -> Robot<4> {
    Robot::<4>::new(RobotDescription::veloce()).expect("Veloce description is valid")
}

/// `sig(x)^a = |x|^a sign(x)`, written out here so that the tests do not rely on the
/// library's helper for their expected values.
pub fn sig(x: f64, a: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        x.abs().powf(a) * x.signum()
    }
}

/// Element-wise `sig`.
pub fn sigv(x: &Vector<4>, a: f64) -> Vector<4> {
    x.map(|v| sig(v, a))
}

/// Element-wise sign with `sign(0) = 0`.
pub fn signv(x: &Vector<4>) -> Vector<4> {
    x.map(|v| if v == 0.0 { 0.0 } else { v.signum() })
}

/// The check pose of the independent test vectors (docs/paper.md), `X_d = (0.05, −0.08, −0.55, 0.7)`.
pub fn x_check() -> Vector<4> {
    Vector::<4>::new(0.05, -0.08, -0.55, 0.7)
}

/// A moving reference at the check pose: `q_d`, `q̇_d`, `q̈_d` from the inverse models of a
/// non-zero `Ẋ_d`, `Ẍ_d`.
pub fn check_reference(robot: &Robot<4>) -> Reference<4> {
    let x = x_check();
    let xd = Vector::<4>::new(0.2, -0.1, 0.05, 1.0);
    let xdd = Vector::<4>::new(3.0, 2.0, -1.0, 5.0);
    let (kin, qd, qdd) = robot.inverse_models(&x, &xd, &xdd).expect("check pose is reachable");
    Reference {
        q: kin.q,
        qd,
        qdd,
        x,
        yd: None,
    }
}

/// Known position offsets of the measured state from the reference (rad).
pub fn dq() -> Vector<4> {
    Vector::<4>::new(2.0e-3, -1.0e-3, 1.5e-3, -2.5e-3)
}

/// Known velocity offsets of the measured state from the reference (rad/s).
pub fn dqd() -> Vector<4> {
    Vector::<4>::new(0.02, -0.03, 0.01, 0.04)
}

/// The measured state: reference plus the known offsets.
pub fn measured(r: &Reference<4>) -> JointState<4> {
    JointState {
        q: r.q + dq(),
        qd: r.qd + dqd(),
    }
}

/// Builds a law with its default gains at 10 kHz.
pub fn build_default(robot: &Robot<4>, name: &str) -> Box<dyn Controller<4>> {
    let cfg = ControllerConfig::default_for(name).expect("known law");
    pkm_control::build(&cfg, robot, TS).expect("default gains are valid")
}

/// A unit vector of Θ.
pub fn unit_theta(j: usize) -> Theta {
    let mut t = Theta::zeros();
    t[j] = 1.0;
    t
}

/// The nominal `M(q) a + C(q, q̇) b + G(q)` at `(q, X)` for parameters `theta`, formed from
/// `mass_matrix`, `coriolis_matrix` and `gravity`.
pub fn model_torque(
    robot: &Robot<4>,
    q: &Vector<4>,
    x: &Vector<4>,
    qd: &Vector<4>,
    a: &Vector<4>,
    b: &Vector<4>,
    theta: &Theta,
) -> Vector<4> {
    let kin = robot.kinematics(q, x);
    let m = robot.mass_matrix(&kin, theta);
    let c = robot.coriolis_matrix(&kin, qd, theta);
    let g = robot.gravity(&kin, theta);
    m * a + c * b + g
}

/// The regressor `Y` with `Y Θ = M(q) a + C(q, q̇) b + G(q)`, column by column from the
/// linearity of the model in Θ (column j = the model at Θ = e_j).
pub fn regressor_by_columns(
    robot: &Robot<4>,
    q: &Vector<4>,
    x: &Vector<4>,
    qd: &Vector<4>,
    a: &Vector<4>,
    b: &Vector<4>,
) -> pkm_model::Regressor<4> {
    let mut y = pkm_model::Regressor::<4>::zeros();
    for j in 0..4 {
        let col = model_torque(robot, q, x, qd, a, b, &unit_theta(j));
        y.set_column(j, &col);
    }
    y
}

/// Forward model of the measured joints, warm-started at the desired pose (what the laws do
/// on their first step).
pub fn fk_at(robot: &Robot<4>, q: &Vector<4>, guess: &Vector<4>) -> Vector<4> {
    robot.fk(q, guess).expect("forward model converges").x
}

/// `X_d(t) = home + a(t) f(t)`: a small periodic motion in all four coordinates,
/// `f = (A sin ωt, A cos ωt − A, c sin 2ωt, α_a sin ωt)`, faded in by the quintic
/// `a(τ) = 10τ³ − 15τ⁴ + 6τ⁵`, `τ = t / T_r`, so that it starts at rest at home.
#[derive(Clone, Copy, Debug)]
pub struct Trajectory {
    /// Start pose.
    pub home: Vector<4>,
    /// Angular frequency (rad/s).
    pub omega: f64,
    /// Radius of the xy circle (m).
    pub a: f64,
    /// Amplitude of the vertical motion (m).
    pub c: f64,
    /// Amplitude of the tool rotation (rad).
    pub alpha: f64,
    /// Fade-in time (s).
    pub ramp: f64,
}

impl Trajectory {
    /// The brief's trajectory: 1 Hz, 30 mm circle, ±10 mm, ±0.3 rad, 0.5 s fade-in.
    pub fn standard(robot: &Robot<4>) -> Self {
        Self {
            home: robot.home,
            omega: 2.0 * std::f64::consts::PI,
            a: 0.03,
            c: 0.01,
            alpha: 0.3,
            ramp: 0.5,
        }
    }

    /// `(X, Ẋ, Ẍ)` at time `t`.
    pub fn pose(&self, t: f64) -> (Vector<4>, Vector<4>, Vector<4>) {
        let w = self.omega;
        let (s1, c1) = (w * t).sin_cos();
        let (s2, c2) = (2.0 * w * t).sin_cos();
        let f = Vector::<4>::new(self.a * s1, self.a * c1 - self.a, self.c * s2, self.alpha * s1);
        let fd = Vector::<4>::new(
            self.a * w * c1,
            -self.a * w * s1,
            2.0 * self.c * w * c2,
            self.alpha * w * c1,
        );
        let fdd = Vector::<4>::new(
            -self.a * w * w * s1,
            -self.a * w * w * c1,
            -4.0 * self.c * w * w * s2,
            -self.alpha * w * w * s1,
        );
        let (r, rd, rdd) = if t >= self.ramp {
            (1.0, 0.0, 0.0)
        } else {
            let tau = t / self.ramp;
            (
                tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau),
                30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / self.ramp,
                60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (self.ramp * self.ramp),
            )
        };
        (self.home + f * r, fd * r + f * rd, fdd * r + fd * (2.0 * rd) + f * rdd)
    }

    /// The joint reference at time `t` (inverse models of `X_d(t)`).
    pub fn reference(&self, robot: &Robot<4>, t: f64) -> Reference<4> {
        let (x, xd, xdd) = self.pose(t);
        let (kin, qd, qdd) = robot.inverse_models(&x, &xd, &xdd).expect("trajectory is reachable");
        Reference {
            q: kin.q,
            qd,
            qdd,
            x,
            yd: None,
        }
    }
}

/// Something that maps `(q, q̇, Γ)` to `q̈`.
pub trait Dynamics {
    /// Joint accelerations under torque `torque`.
    fn accel(&mut self, q: &Vector<4>, qd: &Vector<4>, torque: &Vector<4>) -> Result<Vector<4>, String>;
}

/// The high-fidelity plant, forward model warm-started from its last solution.
pub struct HiFi {
    /// The plant.
    pub plant: Plant<4>,
    /// Warm start of the forward model.
    pub x: Vector<4>,
}

impl HiFi {
    /// The exact plant (no friction, no mismatch, no payload).
    pub fn ideal(robot: &Robot<4>) -> Self {
        Self {
            plant: Plant::new(robot, &PlantConfig::ideal()).expect("ideal plant"),
            x: robot.home,
        }
    }
}

impl Dynamics for HiFi {
    fn accel(&mut self, q: &Vector<4>, qd: &Vector<4>, torque: &Vector<4>) -> Result<Vector<4>, String> {
        let (qdd, x) = self
            .plant
            .forward_dynamics(q, qd, &self.x, torque, &Vector::<4>::zeros())
            .map_err(|e| e.to_string())?;
        self.x = x;
        Ok(qdd)
    }
}

/// The controllers' own nominal model used as the plant, `M(q) q̈ = Γ − C(q, q̇) q̇ − G(q)`
/// with true parameters `theta`: a plant that the adaptive laws can represent exactly.
pub struct NominalPlant {
    /// The robot.
    pub robot: Robot<4>,
    /// True parameters.
    pub theta: Theta,
    /// Warm start of the forward model.
    pub x: Vector<4>,
}

impl NominalPlant {
    /// Nominal model with nominal parameters.
    pub fn new(robot: &Robot<4>) -> Self {
        Self {
            robot: robot.clone(),
            theta: robot.theta_nominal,
            x: robot.home,
        }
    }
}

impl Dynamics for NominalPlant {
    fn accel(&mut self, q: &Vector<4>, qd: &Vector<4>, torque: &Vector<4>) -> Result<Vector<4>, String> {
        let kin = self.robot.fk_kinematics(q, &self.x).map_err(|e| e.to_string())?;
        self.x = kin.x;
        let m: Matrix<4> = self.robot.mass_matrix(&kin, &self.theta);
        let jdqd = self.robot.jdot_qd(&kin, qd);
        let rhs = torque - self.robot.coriolis_qd(&kin, &jdqd, &self.theta) - self.robot.gravity(&kin, &self.theta);
        let qdd = m.lu().solve(&rhs).ok_or("singular mass matrix")?;
        if qdd.iter().all(|v| v.is_finite()) {
            Ok(qdd)
        } else {
            Err("non-finite acceleration".into())
        }
    }
}

/// One classical RK4 step of `(q, q̇)` over `dt` with the torque held constant.
pub fn rk4_step<D: Dynamics>(
    plant: &mut D,
    q: &Vector<4>,
    qd: &Vector<4>,
    torque: &Vector<4>,
    dt: f64,
) -> Result<(Vector<4>, Vector<4>), String> {
    let a1 = plant.accel(q, qd, torque)?;
    let (q2, v2) = (q + qd * (0.5 * dt), qd + a1 * (0.5 * dt));
    let a2 = plant.accel(&q2, &v2, torque)?;
    let (q3, v3) = (q + v2 * (0.5 * dt), qd + a2 * (0.5 * dt));
    let a3 = plant.accel(&q3, &v3, torque)?;
    let (q4, v4) = (q + v3 * dt, qd + a3 * dt);
    let a4 = plant.accel(&q4, &v4, torque)?;
    let qn = q + (qd + v2 * 2.0 + v3 * 2.0 + v4) * (dt / 6.0);
    let vn = qd + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (dt / 6.0);
    Ok((qn, vn))
}

/// One logged sample of a closed-loop run.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// Tracking error `q − q_d` (rad).
    pub e: Vector<4>,
    /// Velocity error (rad/s).
    pub ed: Vector<4>,
    /// Torque applied over the following period (N·m).
    pub torque: Vector<4>,
}

/// Runs `ctrl` on `plant` from `(q0, q̇0)` for `steps` periods of `dt`: the controller sees
/// the exact state, its torque is held over the period (no delay), the plant is integrated by
/// RK4. `reference(k)` gives the reference of sample `k`; `each` sees every sample.
pub fn run<D: Dynamics>(
    ctrl: &mut dyn Controller<4>,
    plant: &mut D,
    q0: Vector<4>,
    qd0: Vector<4>,
    dt: f64,
    steps: usize,
    mut reference: impl FnMut(usize) -> Reference<4>,
    mut each: impl FnMut(&Sample, &dyn Controller<4>),
) -> Result<(Vector<4>, Vector<4>), String> {
    let (mut q, mut qd) = (q0, qd0);
    let mut torque = Vector::<4>::zeros();
    for k in 0..steps {
        let t = k as f64 * dt;
        let r = reference(k);
        let m = JointState { q, qd };
        ctrl.step(t, &m, &r, &mut torque)
            .map_err(|e| format!("{} at t = {t}: {e}", ctrl.law()))?;
        each(
            &Sample {
                t,
                e: q - r.q,
                ed: qd - r.qd,
                torque,
            },
            &*ctrl,
        );
        let next = rk4_step(plant, &q, &qd, &torque, dt).map_err(|e| format!("plant at t = {t}: {e}"))?;
        q = next.0;
        qd = next.1;
    }
    Ok((q, qd))
}

/// Max-abs of a vector.
pub fn amax(v: &Vector<4>) -> f64 {
    v.amax()
}
