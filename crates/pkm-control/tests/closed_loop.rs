//! Every law, with its default gains, stabilizes Veloce's high-fidelity plant (ideal: no
//! friction, no mismatch, no payload) on a short smooth trajectory: RK4 at 10 kHz, torque held
//! over each period, the controller seeing the exact state.

mod common;

use common::{build_default, run, veloce, HiFi, Trajectory, TS};
use pkm_control::LAW_NAMES;
use pkm_model::Vector;

/// Results of one run.
struct Outcome {
    /// max |e| over the whole run (rad).
    max_e: f64,
    /// max |e| over the last 0.5 s (rad).
    max_e_end: f64,
    /// max |Γ| over the run (N·m).
    max_torque: f64,
}

fn track(name: &str, seconds: f64) -> Outcome {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    let mut plant = HiFi::ideal(&robot);
    let mut ctrl = build_default(&robot, name);
    let steps = (seconds / TS).round() as usize;
    let end_from = seconds - 0.5;
    let r0 = traj.reference(&robot, 0.0);
    let mut out = Outcome {
        max_e: 0.0,
        max_e_end: 0.0,
        max_torque: 0.0,
    };
    run(
        &mut *ctrl,
        &mut plant,
        r0.q,
        Vector::<4>::zeros(),
        TS,
        steps,
        |k| traj.reference(&robot, k as f64 * TS),
        |s, _| {
            let e = s.e.amax();
            out.max_e = out.max_e.max(e);
            if s.t >= end_from {
                out.max_e_end = out.max_e_end.max(e);
            }
            out.max_torque = out.max_torque.max(s.torque.amax());
        },
    )
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    out
}

/// Checks one law: the run completes without error, the torque stays within the actuators'
/// ±127 N·m, and the error over the last 0.5 s is below `end_bound` (rad). The bounds are the
/// errors measured when the tests were written (see the comments), with a margin of 2.5-5×.
fn stabilizes(name: &str, end_bound: f64) {
    let o = track(name, 1.5);
    eprintln!(
        "{name:>16}: max|e| = {:.3e} rad, last 0.5 s {:.3e} rad, max|Γ| = {:.2} N·m",
        o.max_e, o.max_e_end, o.max_torque
    );
    assert!(o.max_e < 5e-3, "{name}: max |e| = {} rad", o.max_e);
    assert!(
        o.max_e_end < end_bound,
        "{name}: max |e| over the last 0.5 s = {} rad (bound {end_bound})",
        o.max_e_end
    );
    assert!(o.max_torque < 127.0, "{name}: max |Γ| = {} N·m", o.max_torque);
}

macro_rules! law_test {
    ($fn:ident, $name:literal, $bound:expr) => {
        #[test]
        fn $fn() {
            stabilizes($name, $bound);
        }
    };
}

// Measured (max |e| over the last 0.5 s): pd 8.1e-4, pid 1.2e-4, computed-torque 1.4e-5,
// augmented-pd 5.7e-6, slotine-li 6.5e-4, standard-tsm 3.6e-7, tsm 4.7e-6, adaptive-tsm 8.6e-4
// (the adaptive laws start from m̂_p = Î_a = 0 and are still learning).
law_test!(pd_stabilizes_the_ideal_plant, "pd", 2e-3);
law_test!(pid_stabilizes_the_ideal_plant, "pid", 5e-4);
law_test!(computed_torque_stabilizes_the_ideal_plant, "computed-torque", 5e-5);
law_test!(augmented_pd_stabilizes_the_ideal_plant, "augmented-pd", 2e-5);
law_test!(slotine_li_stabilizes_the_ideal_plant, "slotine-li", 2e-3);
// measured 3.2e-6 rad with the default rho_s = 20 (chattering grows with rho_s)
law_test!(standard_tsm_stabilizes_the_ideal_plant, "standard-tsm", 1e-5);
law_test!(tsm_stabilizes_the_ideal_plant, "tsm", 2e-5);
law_test!(adaptive_tsm_stabilizes_the_ideal_plant, "adaptive-tsm", 2e-3);

#[test]
fn every_law_is_covered() {
    assert_eq!(LAW_NAMES.len(), 8, "add a closed-loop test for the new law");
}
