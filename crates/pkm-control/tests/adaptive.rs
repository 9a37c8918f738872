//! Adaptive laws on a plant whose parameters they can represent exactly: the controllers' own
//! nominal model `M(q) q̈ + C(q, q̇) q̇ + G(q) = Γ` with the true Θ = the nominal one, tracking a
//! smooth periodic trajectory (1 Hz circle of 30 mm, ±10 mm in z, ±0.3 rad in α, faded in over
//! 0.5 s) from rest. The adapted parameters (m_p and I_a, the paper's choice) start at zero.

mod common;

use common::*;
use pkm_control::gains::ParamMap;
use pkm_control::{build, AdaptiveTsmGains, ControllerConfig, SlotineLiGains};
use pkm_model::{Theta, Vector};

/// Per 0.5 s window: max |e| (rad); and Θ̂ at the end of each window.
struct Run {
    max_e: Vec<f64>,
    theta: Vec<Theta>,
}

fn track(cfg: &ControllerConfig, seconds: f64) -> Run {
    let robot = veloce();
    let traj = Trajectory::standard(&robot);
    let mut plant = NominalPlant::new(&robot);
    let mut ctrl = build(cfg, &robot, TS).unwrap();
    let steps = (seconds / TS).round() as usize;
    let per_window = (0.5 / TS).round() as usize;
    let mut out = Run {
        max_e: vec![0.0; steps.div_ceil(per_window)],
        theta: vec![],
    };
    let mut k = 0;
    run(
        &mut *ctrl,
        &mut plant,
        traj.reference(&robot, 0.0).q,
        Vector::<4>::zeros(),
        TS,
        steps,
        |k| traj.reference(&robot, k as f64 * TS),
        |s, c| {
            let w = k / per_window;
            out.max_e[w] = out.max_e[w].max(s.e.amax());
            if (k + 1) % per_window == 0 {
                out.theta.push(c.estimates().unwrap());
            }
            k += 1;
        },
    )
    .unwrap();
    out
}

fn theta_true() -> Theta {
    veloce().theta_nominal
}

/// m_p and I_a moved from 0 towards their true values: positive, and closer than at the start.
fn assert_moved_towards_truth(law: &str, run: &Run) {
    let truth = theta_true();
    let last = run.theta.last().unwrap();
    for j in [0, 2] {
        assert!(last[j] > 0.0, "{law}: Θ̂[{j}] = {}", last[j]);
        assert!(
            (last[j] - truth[j]).abs() < truth[j],
            "{law}: Θ̂[{j}] = {} vs true {}",
            last[j],
            truth[j]
        );
    }
    // Non-adapted parameters stay at their nominal values.
    for th in &run.theta {
        assert_eq!(th[1], truth[1]);
        assert_eq!(th[3], truth[3]);
    }
}

fn scaled_atsm(f: f64) -> ControllerConfig {
    ControllerConfig::AdaptiveTsm(AdaptiveTsmGains {
        xi: ParamMap {
            m_p: Some(1.5 * f),
            i_a: Some(0.015 * f),
            ..Default::default()
        },
        ..Default::default()
    })
}

fn scaled_slotine_li(f: f64) -> ControllerConfig {
    ControllerConfig::SlotineLi(SlotineLiGains {
        gamma_a: ParamMap {
            m_p: Some(5.0 * f),
            i_a: Some(0.05 * f),
            ..Default::default()
        },
        ..Default::default()
    })
}

#[test]
fn adaptive_tsm_with_table_ii_gains_moves_its_estimates_towards_the_true_values() {
    // Table II's Ξ = diag(1.5, 0.015) adapts on the scale of tens of seconds (the paper runs
    // 100 s): over 2 s, m̂_p and Î_a rise steadily from 0 and the error shrinks.
    let run = track(&ControllerConfig::default_for("adaptive-tsm").unwrap(), 2.0);
    assert_moved_towards_truth("adaptive-tsm", &run);
    for w in run.theta.windows(2) {
        assert!(
            w[1][0] > w[0][0] && w[1][2] > w[0][2],
            "estimates rise steadily: {:?}",
            run.theta
        );
    }
    assert!(
        run.theta.last().unwrap()[0] < theta_true()[0],
        "no overshoot of m_p yet"
    );
    let (first, last) = (run.max_e[0], *run.max_e.last().unwrap());
    assert!(last < 0.8 * first && last < 1e-3, "max |e| per 0.5 s: {:?}", run.max_e);
}

#[test]
fn adaptive_tsm_converges_to_the_true_parameters_and_zero_error_with_faster_adaptation() {
    // Ξ = 100 × Table II, so that convergence fits in a few seconds.
    let run = track(&scaled_atsm(100.0), 3.0);
    assert_moved_towards_truth("adaptive-tsm ×100", &run);
    let truth = theta_true();
    let last = run.theta.last().unwrap();
    assert!((last[0] - truth[0]).abs() < 1e-2 * truth[0], "m̂_p = {}", last[0]);
    assert!((last[2] - truth[2]).abs() < 2e-2 * truth[2], "Î_a = {}", last[2]);
    let end = *run.max_e.last().unwrap();
    assert!(
        end < 1e-6 && end < 1e-3 * run.max_e[0],
        "max |e| per 0.5 s: {:?}",
        run.max_e
    );
    // The error decreases window after window once the fade-in is over.
    for w in run.max_e[1..].windows(2) {
        assert!(w[1] < w[0], "max |e| per 0.5 s: {:?}", run.max_e);
    }
}

#[test]
fn slotine_li_with_default_gains_learns_and_reduces_the_error() {
    let run = track(&ControllerConfig::default_for("slotine-li").unwrap(), 2.0);
    assert_moved_towards_truth("slotine-li", &run);
    let (first, last) = (run.max_e[0], *run.max_e.last().unwrap());
    assert!(last < 0.5 * first, "max |e| per 0.5 s: {:?}", run.max_e);
    for w in run.max_e.windows(2) {
        assert!(w[1] < w[0], "max |e| per 0.5 s: {:?}", run.max_e);
    }
}

#[test]
fn slotine_li_converges_with_faster_adaptation() {
    // Γ_a = 5 × the default.
    let run = track(&scaled_slotine_li(5.0), 3.0);
    assert_moved_towards_truth("slotine-li ×5", &run);
    let truth = theta_true();
    let last = run.theta.last().unwrap();
    assert!((last[0] - truth[0]).abs() < 3e-2 * truth[0], "m̂_p = {}", last[0]);
    assert!((last[2] - truth[2]).abs() < 0.15 * truth[2], "Î_a = {}", last[2]);
    let end = *run.max_e.last().unwrap();
    assert!(
        end < 3e-5 && end < 0.03 * run.max_e[0],
        "max |e| per 0.5 s: {:?}",
        run.max_e
    );
}
