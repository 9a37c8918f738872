//! Controllers: from a configuration or a scenario, their step, reset, estimates and law.

use std::ffi::c_char;

use pkm_control::{Controller, ControllerConfig, JointState, Reference};
use pkm_model::{AnyRobot, Regressor, Vector, NPARAM};

use crate::robot::vector;
#[allow(clippy::wildcard_imports)]
use crate::*;

/// Builds the controller of `config` for the robot behind `r` and writes its handle.
fn new_controller(
    r: &RobotValue,
    config: &ControllerConfig,
    sample_time: f64,
    out: *mut *mut PkmController,
) -> Result<(), Failure> {
    let built = |e: pkm_control::ConfigError| fail(PkmStatus::InvalidArgument, e.to_string());
    let inner = match &r.inner {
        AnyRobot::Three(rb) => AnyController::Three(pkm_control::build(config, rb, sample_time).map_err(built)?),
        AnyRobot::Four(rb) => AnyController::Four(pkm_control::build(config, rb, sample_time).map_err(built)?),
    };
    let law = CString::new(config.law()).unwrap_or_default();
    // SAFETY: `out` was checked non-null by the callers.
    unsafe { give(out, ControllerValue { inner, law }) };
    Ok(())
}

/// Creates a controller for `robot`, sampled every `sample_time` seconds, from the TOML text
/// of a controller configuration: the body of a scenario's `[controllers.*]` table, e.g.
/// `controller = "adaptive-tsm"` followed by any gains to change (the others take their
/// defaults, the paper's Table II where it applies; `docs/controllers.md` lists them). The
/// controller keeps its own copy of the robot's model.
///
/// `adaptive-tsm` with its defaults adapts `m_p` and `I_a` (Ξ of Table II) and starts them
/// from 0, as in the paper's experiments: `Θ̂(0) = (0, I_p, 0, m_a r_Ga)` with the robot's
/// nominal `I_p` and `m_a r_Ga` (set `initial = { m_p = …, I_a = … }` to start elsewhere).
/// The same holds for `slotine-li`'s adapted parameters.
///
/// # Safety
/// `robot` must be null or a live handle, `config_toml` null or a NUL-terminated string,
/// `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_new(
    robot: *const PkmRobot,
    config_toml: *const c_char,
    sample_time: f64,
    out: *mut *mut PkmController,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        let text = unsafe { text(config_toml, "config_toml") }?;
        non_null(out, "out")?;
        let config = parse_controller_config(text).map_err(|m| fail(PkmStatus::InvalidArgument, m))?;
        new_controller(r, &config, sample_time, out)
    })
}

/// Creates the controller a scenario configures under `label`: `scenario` is a built-in name
/// (`"paper-s1"`, `"paper-s2"`, `"pick-and-place"`, `"excitation"`) or the TOML text of a
/// scenario file; `label` one of its `[controllers.*]` labels (`"Adaptive TSM"`, `"TSM"`, …) or
/// a law name (the first controller of that law). The gains are the scenario's, as
/// `pkm simulate` runs them; `sample_time` is yours (the built-in scenarios run at 1e-4 s).
///
/// # Safety
/// `robot` must be null or a live handle, `scenario` and `label` null or NUL-terminated
/// strings, `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_from_scenario(
    robot: *const PkmRobot,
    scenario: *const c_char,
    label: *const c_char,
    sample_time: f64,
    out: *mut *mut PkmController,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        let sc = unsafe { text(scenario, "scenario") }?;
        let label = unsafe { text(label, "label") }?;
        non_null(out, "out")?;
        let config = scenarios::controller_config(sc, label).map_err(|m| fail(PkmStatus::InvalidArgument, m))?;
        new_controller(r, &config, sample_time, out)
    })
}

/// Frees a controller (null is ignored; so is a handle already freed or of another kind, with
/// `pkm_last_error()` saying so).
///
/// # Safety
/// `controller` must be null or a handle from `pkm_controller_new`, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_free(controller: *mut PkmController) {
    // SAFETY: the caller's contract.
    let _ = catch_unwind(|| unsafe { release::<ControllerValue>(controller, "controller") });
}

/// One control step at sample time `t` (s): the measured joint positions `q` (rad) and
/// velocities `qd` (rad/s), the reference `q_d`, `qd_d`, `qdd_d` (rad, rad/s, rad/s²) and pose
/// `x_d` (m, rad; consistent with `q_d`), and optionally `Y_d = Y(q_d, q̇_d, q̈_d)` precomputed
/// (`n × 4` row-major, see `pkm_robot_regressor`; null: laws that need it compute it) give the
/// joint torques written to `torque` (N·m). Allocates nothing. On failure `torque` is left as
/// it was: hold or stop safely.
///
/// # Safety
/// `controller` must be null or a live handle used by no other thread during the call; the
/// inputs must point to `n` readable doubles (`y_d`: `4 n`, or null) and `torque` to `n`
/// writable ones.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_step(
    controller: *mut PkmController,
    t: f64,
    q: *const f64,
    qd: *const f64,
    q_d: *const f64,
    qd_d: *const f64,
    qdd_d: *const f64,
    x_d: *const f64,
    y_d: *const f64,
    n: usize,
    torque: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: a live handle, used by this thread only (the caller's contract).
        let c = unsafe { handle_mut::<ControllerValue>(controller, "controller") }?;
        let dof = match c.inner {
            AnyController::Three(_) => 3,
            AnyController::Four(_) => 4,
        };
        check_len(n, dof)?;
        if !t.is_finite() {
            return Err(fail(PkmStatus::NonFinite, format!("non-finite input: `t` = {t}")));
        }
        // SAFETY: the caller's contract, for every array.
        let inputs = unsafe {
            [
                non_null(q, "q").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(qd, "qd").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(q_d, "q_d").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(qd_d, "qd_d").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(qdd_d, "qdd_d").map(|p| std::slice::from_raw_parts(p, n))?,
                non_null(x_d, "x_d").map(|p| std::slice::from_raw_parts(p, n))?,
            ]
        };
        let yd = if y_d.is_null() {
            None
        } else {
            // SAFETY: non-null, `4 n` readable doubles by the caller's contract.
            Some(unsafe { std::slice::from_raw_parts(y_d, n * NPARAM) })
        };
        let out = unsafe { output(torque, n, "torque") }?;
        match &mut c.inner {
            AnyController::Three(law) => step_n::<3>(law.as_mut(), t, &inputs, yd, out),
            AnyController::Four(law) => step_n::<4>(law.as_mut(), t, &inputs, yd, out),
        }
    })
}

#[inline]
fn step_n<const N: usize>(
    law: &mut dyn Controller<N>,
    t: f64,
    inputs: &[&[f64]; 6],
    yd: Option<&[f64]>,
    out: &mut [f64],
) -> Result<(), Failure> {
    let measured = JointState {
        q: vector(inputs[0]),
        qd: vector(inputs[1]),
    };
    let reference = Reference {
        q: vector(inputs[2]),
        qd: vector(inputs[3]),
        qdd: vector(inputs[4]),
        x: vector(inputs[5]),
        yd: yd.map(Regressor::<N>::from_row_slice),
    };
    let mut tau = Vector::<N>::zeros();
    law.step(t, &measured, &reference, &mut tau).map_err(control_failure)?;
    out.copy_from_slice(tau.as_slice());
    Ok(())
}

/// Back to the initial state: integrators cleared, estimates at their initial values, filters
/// and warm starts forgotten.
///
/// # Safety
/// `controller` must be null or a live handle used by no other thread during the call.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_reset(controller: *mut PkmController) -> PkmStatus {
    guard(|| {
        // SAFETY: a live handle, used by this thread only.
        let c = unsafe { handle_mut::<ControllerValue>(controller, "controller") }?;
        match &mut c.inner {
            AnyController::Three(law) => law.reset(),
            AnyController::Four(law) => law.reset(),
        }
        Ok(())
    })
}

/// The current parameter estimates `Θ̂ = (m_p, I_p, I_a, m_a r_Ga)` of an adaptive law
/// (`len` must be 4). `*adaptive` tells whether the law adapts; for one that does not, `theta`
/// is left as it was. Right after `pkm_controller_new` (or `_reset`) they are the initial
/// estimates: for `adaptive-tsm` with its defaults, 0 for `m_p` and `I_a`.
///
/// # Safety
/// `controller` must be null or a live handle; `theta` null or `len` writable doubles;
/// `adaptive` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_estimates(
    controller: *const PkmController,
    theta: *mut f64,
    len: usize,
    adaptive: *mut bool,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let c = unsafe { handle::<ControllerValue>(controller, "controller") }?;
        non_null(adaptive, "adaptive")?;
        if len != NPARAM {
            return Err(fail(
                PkmStatus::WrongLength,
                format!("len = {len}: Θ has {NPARAM} parameters (m_p, I_p, I_a, m_a r_Ga)"),
            ));
        }
        let out = unsafe { output(theta, len, "theta") }?;
        let est = match &c.inner {
            AnyController::Three(law) => law.estimates(),
            AnyController::Four(law) => law.estimates(),
        };
        if let Some(th) = est {
            out.copy_from_slice(th.as_slice());
        }
        // SAFETY: checked non-null.
        unsafe { *adaptive = est.is_some() };
        Ok(())
    })
}

/// The configuration name of the controller's law (`"adaptive-tsm"`, …), valid as long as the
/// controller.
///
/// # Safety
/// `controller` must be null or a live handle; `law` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_controller_law(controller: *const PkmController, law: *mut *const c_char) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let c = unsafe { handle::<ControllerValue>(controller, "controller") }?;
        non_null(law, "law")?;
        // SAFETY: checked non-null.
        unsafe { *law = c.law.as_ptr() };
        Ok(())
    })
}
