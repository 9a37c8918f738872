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

/// The bound on max |e| over the last 0.5 s (rad) of each law. Measured when the tests were
/// written: pd 8.1e-4, pid 1.2e-4, computed-torque 1.4e-5, augmented-pd 5.7e-6, slotine-li
/// 6.5e-4, standard-tsm 3.2e-6 (default rho_s = 20; chattering grows with rho_s), tsm 4.7e-6,
/// adaptive-tsm 8.6e-4 (the adaptive laws start from m̂_p = Î_a = 0 and are still learning).
const END_BOUNDS: [(&str, f64); 8] = [
    ("pd", 2e-3),
    ("pid", 5e-4),
    ("computed-torque", 5e-5),
    ("augmented-pd", 2e-5),
    ("slotine-li", 2e-3),
    ("standard-tsm", 1e-5),
    ("tsm", 2e-5),
    ("adaptive-tsm", 2e-3),
];

fn bound(name: &str) -> f64 {
    END_BOUNDS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, b)| *b)
        .unwrap_or_else(|| panic!("no bound for {name}"))
}

macro_rules! law_test {
    ($fn:ident, $name:literal) => {
        #[test]
        fn $fn() {
            stabilizes($name, bound($name));
        }
    };
}

law_test!(pd_stabilizes_the_ideal_plant, "pd");
law_test!(pid_stabilizes_the_ideal_plant, "pid");
law_test!(computed_torque_stabilizes_the_ideal_plant, "computed-torque");
law_test!(augmented_pd_stabilizes_the_ideal_plant, "augmented-pd");
law_test!(slotine_li_stabilizes_the_ideal_plant, "slotine-li");
law_test!(standard_tsm_stabilizes_the_ideal_plant, "standard-tsm");
law_test!(tsm_stabilizes_the_ideal_plant, "tsm");
law_test!(adaptive_tsm_stabilizes_the_ideal_plant, "adaptive-tsm");

/// Every law of the factory's table has a closed-loop bound (and so a test above, which looks
/// its bound up), and every bound belongs to a law.
#[test]
fn every_law_has_a_closed_loop_test() {
    for law in LAW_NAMES {
        assert!(
            END_BOUNDS.iter().any(|(n, _)| *n == law),
            "law `{law}` has no closed-loop test: add it to END_BOUNDS and a law_test! line"
        );
    }
    for (n, _) in END_BOUNDS {
        assert!(LAW_NAMES.contains(&n), "`{n}` is not a law");
    }
}
