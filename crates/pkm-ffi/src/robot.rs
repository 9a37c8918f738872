//! The robot: built-in or from TOML, its degrees of freedom, the geometric and inverse models
//! and the regressor.

use std::ffi::c_char;

use pkm_model::{AnyRobot, Regressor, Robot, RobotDescription, Vector, NPARAM};

#[allow(clippy::wildcard_imports)]
use crate::*;

/// A built-in robot: `"veloce"` (the paper's 4-DOF robot) or `"delta"` (3-DOF).
///
/// # Safety
/// `name` must be null or a NUL-terminated string; `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_builtin(name: *const c_char, out: *mut *mut PkmRobot) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let name = unsafe { text(name, "name") }?;
        non_null(out, "out")?;
        let inner = AnyRobot::builtin(name).ok_or_else(|| {
            model_failure(pkm_model::ModelError::Invalid {
                field: "robot".into(),
                value: name.to_string(),
                allowed: RobotDescription::BUILTIN_NAMES.into(),
            })
        })?;
        // SAFETY: checked non-null above.
        unsafe { give(out, RobotValue { inner }) };
        Ok(())
    })
}

/// Creates a robot from the text of a robot TOML description (the format of
/// `pkm robot show veloce`, documented in `docs/model.md`; read a file into a string first).
///
/// # Safety
/// `toml` must be null or a NUL-terminated string; `out` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_from_toml(toml: *const c_char, out: *mut *mut PkmRobot) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let text = unsafe { text(toml, "toml") }?;
        non_null(out, "out")?;
        // the parse of `pkm_sim::robot_file::parse` (the C library does not link the simulator)
        let desc: RobotDescription = toml::from_str(text).map_err(|e| {
            model_failure(pkm_model::ModelError::Parse {
                file: "robot TOML".into(),
                message: e.to_string().trim_end().to_string(),
            })
        })?;
        let inner = AnyRobot::from_description(desc).map_err(|e| model_failure(e.in_file("robot TOML")))?;
        // SAFETY: checked non-null above.
        unsafe { give(out, RobotValue { inner }) };
        Ok(())
    })
}

/// Frees a robot (null is ignored; so is a handle already freed or of another kind, with
/// `pkm_last_error()` saying so). Controllers made from it keep working: they hold their own
/// copy of the model.
///
/// # Safety
/// `robot` must be null or a handle from `pkm_robot_builtin`/`pkm_robot_from_toml`, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_free(robot: *mut PkmRobot) {
    // SAFETY: the caller's contract.
    let _ = catch_unwind(|| unsafe { release::<RobotValue>(robot, "robot") });
}

/// The robot's number of joints (= degrees of freedom, = the length `n` of every vector).
///
/// # Safety
/// `robot` must be null or a live handle; `dof` null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_dof(robot: *const PkmRobot, dof: *mut usize) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        non_null(dof, "dof")?;
        // SAFETY: checked non-null.
        unsafe { *dof = dof_of(&r.inner) };
        Ok(())
    })
}

pub(crate) fn dof_of(r: &AnyRobot) -> usize {
    match r {
        AnyRobot::Three(_) => 3,
        AnyRobot::Four(_) => 4,
    }
}

pub(crate) fn vector<const N: usize>(s: &[f64]) -> Vector<N> {
    Vector::<N>::from_column_slice(s)
}

/// Inverse geometric model: joint positions `q` (rad) of pose `x` (m, rad; `(x, y, z, α)` for
/// Veloce, `(x, y, z)` for Delta), elbow-out branch.
///
/// # Safety
/// `x` must point to `n` readable doubles and `q` to `n` writable ones (or be null).
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_ik(robot: *const PkmRobot, x: *const f64, n: usize, q: *mut f64) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract, for all three.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        check_len(n, dof_of(&r.inner))?;
        let x = unsafe { input(x, n, "x") }?;
        let q = unsafe { output(q, n, "q") }?;
        with_robot!(r, rb => {
            let v = checks::ik(rb, &vector(x), "x").map_err(refused)?;
            q.copy_from_slice(v.as_slice());
        });
        Ok(())
    })
}

/// Forward geometric model: the pose `x` of joint positions `q`, by Newton's method from
/// `x_guess` (warm start, e.g. the previous solution) or, when `x_guess` is null, from the home
/// pose and the corners of the working box (cold start).
///
/// # Safety
/// `q` (and `x_guess` unless null) must point to `n` readable doubles, `x` to `n` writable ones.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_fk(
    robot: *const PkmRobot,
    q: *const f64,
    x_guess: *const f64,
    n: usize,
    x: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract, for all four.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        check_len(n, dof_of(&r.inner))?;
        let q = unsafe { input(q, n, "q") }?;
        let guess = if x_guess.is_null() {
            None
        } else {
            Some(unsafe { input(x_guess, n, "x_guess") }?)
        };
        let x = unsafe { output(x, n, "x") }?;
        with_robot!(r, rb => {
            let g = guess.map(vector);
            let sol = checks::fk(rb, &vector(q), g.as_ref(), "q").map_err(refused)?;
            x.copy_from_slice(sol.as_slice());
        });
        Ok(())
    })
}

/// Inverse models in one call: the joint reference `(q, q̇, q̈)` of a Cartesian one
/// `(X, Ẋ, Ẍ)` — what a controller's reference is made of. Finite inputs whose results
/// overflow (a velocity of 1e300) give `PKM_STATUS_NON_FINITE`, never NaN outputs.
///
/// # Safety
/// `x`, `xd`, `xdd` must point to `n` readable doubles; `q`, `qd`, `qdd` to `n` writable ones.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_inverse_models(
    robot: *const PkmRobot,
    x: *const f64,
    xd: *const f64,
    xdd: *const f64,
    n: usize,
    q: *mut f64,
    qd: *mut f64,
    qdd: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract, for all of them.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        check_len(n, dof_of(&r.inner))?;
        let (x, xd, xdd) = unsafe { (input(x, n, "x")?, input(xd, n, "xd")?, input(xdd, n, "xdd")?) };
        let (q, qd, qdd) = unsafe { (output(q, n, "q")?, output(qd, n, "qd")?, output(qdd, n, "qdd")?) };
        with_robot!(r, rb => {
            let (jq, v, a) = checks::inverse_models(rb, &vector(x), &vector(xd), &vector(xdd)).map_err(refused)?;
            q.copy_from_slice(jq.as_slice());
            qd.copy_from_slice(v.as_slice());
            qdd.copy_from_slice(a.as_slice());
        });
        Ok(())
    })
}

/// The regressor `Y(q, q̇, q̈)` of the nominal model (`Y Θ = M q̈ + C q̇ + G`), `n × 4`
/// row-major, at the configuration `(q, x)`: `x` must be the pose of `q` (each leg's loop
/// closure within 1e-6 of the squared forearm length, else `PKM_STATUS_INVALID_ARGUMENT`; take
/// it from `pkm_robot_fk` or `pkm_robot_ik`). Finite inputs whose result overflows give
/// `PKM_STATUS_NON_FINITE`. With the desired trajectory, this is the `Y_d` an adaptive TSM
/// step can take precomputed.
///
/// # Safety
/// `q`, `x`, `qd`, `qdd` must point to `n` readable doubles; `y` to `4 n` writable ones.
#[no_mangle]
pub unsafe extern "C" fn pkm_robot_regressor(
    robot: *const PkmRobot,
    q: *const f64,
    x: *const f64,
    qd: *const f64,
    qdd: *const f64,
    n: usize,
    y: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract, for all of them.
        let r = unsafe { handle::<RobotValue>(robot, "robot") }?;
        check_len(n, dof_of(&r.inner))?;
        let (q, x) = unsafe { (input(q, n, "q")?, input(x, n, "x")?) };
        let (qd, qdd) = unsafe { (input(qd, n, "qd")?, input(qdd, n, "qdd")?) };
        let y = unsafe { output(y, n * NPARAM, "y") }?;
        with_robot!(r, rb => {
            let m = checks::regressor(rb, &vector(q), &vector(x), &vector(qd), &vector(qdd)).map_err(refused)?;
            write_row_major(&m, y);
        });
        Ok(())
    })
}

fn write_row_major<const N: usize>(m: &Regressor<N>, out: &mut [f64]) {
    for i in 0..N {
        for j in 0..NPARAM {
            out[i * NPARAM + j] = m[(i, j)];
        }
    }
}
