//! Trajectories: the paper's T2, sampled.

use pkm_traj::trajectory::{Trajectory, T2};

#[allow(clippy::wildcard_imports)]
use crate::*;

/// The closed-form periodic trajectory T2 of the paper scenarios (`docs/simulation.md`,
/// "Trajectories"): `x = a cos φ, y = b sin φ, z = z0 + c sin 2φ, α = alpha_amp sin φ`,
/// `φ̇ = 2π frequency_hz` after a start-up time warp of `ramp` seconds (velocity and
/// acceleration start at 0). The built-in scenarios use a = b = 0.1, c = 0.025, z0 = −0.55
/// (m), alpha_amp = π/4 (rad), 1 Hz, ramp 2 s.
///
/// # Safety
/// `out` must be null or writable.
#[no_mangle]
pub unsafe extern "C" fn pkm_trajectory_t2(
    a: f64,
    b: f64,
    c: f64,
    z0: f64,
    alpha_amp: f64,
    frequency_hz: f64,
    ramp: f64,
    out: *mut *mut PkmTrajectory,
) -> PkmStatus {
    guard(|| {
        non_null(out, "out")?;
        checks::finite(
            &[a, b, c, z0, alpha_amp, frequency_hz, ramp],
            "(a, b, c, z0, alpha_amp, frequency_hz, ramp)",
        )
        .map_err(refused)?;
        if frequency_hz <= 0.0 {
            return Err(fail(
                PkmStatus::InvalidArgument,
                format!("invalid value for `frequency_hz`: {frequency_hz} (allowed: a finite value > 0)"),
            ));
        }
        if ramp < 0.0 {
            return Err(fail(
                PkmStatus::InvalidArgument,
                format!("invalid value for `ramp`: {ramp} (allowed: a finite value ≥ 0)"),
            ));
        }
        let inner = T2 {
            a,
            b,
            c,
            z0,
            alpha_amp,
            omega: 2.0 * std::f64::consts::PI * frequency_hz,
            ramp,
        };
        // SAFETY: checked non-null above.
        unsafe { give(out, TrajectoryValue { inner }) };
        Ok(())
    })
}

/// `X(t)`, `Ẋ(t)`, `Ẍ(t)` of a trajectory, `n` = 4 (`(x, y, z, α)`) or 3 (`(x, y, z)`). Each
/// of `x`, `xd`, `xdd` may be null: that output is not wanted, and not written. A time so
/// large that the values are not finite gives `PKM_STATUS_NON_FINITE`, nothing written.
///
/// # Safety
/// `trajectory` must be null or a live handle; `x`, `xd`, `xdd` null or `n` writable doubles.
#[no_mangle]
pub unsafe extern "C" fn pkm_trajectory_sample(
    trajectory: *const PkmTrajectory,
    t: f64,
    n: usize,
    x: *mut f64,
    xd: *mut f64,
    xdd: *mut f64,
) -> PkmStatus {
    guard(|| {
        // SAFETY: the caller's contract.
        let tr = unsafe { handle::<TrajectoryValue>(trajectory, "trajectory") }?;
        checks::finite(&[t], "t").map_err(refused)?;
        if n != 3 && n != 4 {
            return Err(fail(
                PkmStatus::WrongLength,
                format!("n = {n}: a pose has 4 values (x, y, z, α) or 3 (x, y, z)"),
            ));
        }
        let mut values = [0.0; 12];
        if n == 4 {
            let (p, v, a) = Trajectory::<4>::sample(&tr.inner, t);
            values[..4].copy_from_slice(p.as_slice());
            values[4..8].copy_from_slice(v.as_slice());
            values[8..].copy_from_slice(a.as_slice());
        } else {
            let (p, v, a) = Trajectory::<3>::sample(&tr.inner, t);
            values[..3].copy_from_slice(p.as_slice());
            values[4..7].copy_from_slice(v.as_slice());
            values[8..11].copy_from_slice(a.as_slice());
        }
        if !values.iter().all(|v| v.is_finite()) {
            return Err(refused(checks::Refusal::NonFiniteResult { what: "the trajectory" }));
        }
        // SAFETY: the caller's contract, for each non-null output.
        let outs = unsafe { [optional_output(x, n), optional_output(xd, n), optional_output(xdd, n)] };
        for (k, o) in outs.into_iter().enumerate() {
            if let Some(o) = o {
                o.copy_from_slice(&values[4 * k..4 * k + n]);
            }
        }
        Ok(())
    })
}

/// Frees a trajectory (null is ignored; so is a handle already freed or of another kind, with
/// `pkm_last_error()` saying so).
///
/// # Safety
/// `trajectory` must be null or a handle from `pkm_trajectory_t2`, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn pkm_trajectory_free(trajectory: *mut PkmTrajectory) {
    // SAFETY: the caller's contract.
    let _ = catch_unwind(|| unsafe { release::<TrajectoryValue>(trajectory, "trajectory") });
}
