//! The results of one scenario ([`ScenarioReport`]) as data. Their Markdown is made in
//! `report_tables.rs` (the main tables) and `report_paper.rs` (the comparison with the paper,
//! the ablation, the consistency checks), as methods of [`ScenarioReport`]; written to files by
//! [`crate::output`]; drawn by [`crate::plots`].

use std::path::PathBuf;

use crate::run::RunResult;
use crate::scenario::Scenario;

/// The results of one scenario.
#[derive(Debug)]
pub struct ScenarioReport {
    /// The resolved scenario (self-contained: see [`Scenario::resolved`]), with the options
    /// applied (duration override, controller selection).
    pub scenario: Scenario,
    /// The scenario's duration as written in its file (differs from `scenario.duration` when
    /// `--duration` overrode it).
    pub file_duration: f64,
    /// Its run directory.
    pub dir: PathBuf,
    /// One result per controller, in the scenario's order.
    pub results: Vec<RunResult>,
    /// Number of degrees of freedom of the robot.
    pub dof: usize,
    /// The plant's parameters as the nominal model's Θ (what the estimates should approach).
    pub plant_theta: [f64; 4],
    /// Times (s) the payload is picked (`true`) or dropped (`false`), pick-and-place only.
    pub payload_events: Vec<(f64, bool)>,
    /// Files that could not be written: `(path, OS error in words)`.
    pub write_failures: Vec<(String, String)>,
    /// The controllers' nominal Θ (the robot description's), for the ablation table.
    pub nominal_theta: [f64; 4],
    /// How joint errors map to plate position errors along the reference and over the
    /// working box (the consistency bound of RMSE_c against RMSE_q).
    pub position_sensitivity: Option<PositionSensitivity>,
}

/// The largest singular value `σ̄` of `∂p/∂q` (the plate position `p = (x, y, z)` against the
/// joints: the first three rows of `J`), in m/rad. To first order `e_c = (∂p/∂q) e_q`, so over
/// any set of samples `RMSE_c ≤ σ̄ · RMSE_q` (eq 23 and eq 25, in consistent units).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PositionSensitivity {
    /// `max σ̄` over the reference samples (m/rad).
    pub along_reference: f64,
    /// The time (s) of that maximum.
    pub along_reference_t: f64,
    /// `max σ̄` over a grid of the robot's working box, 11 points per coordinate (m/rad): a
    /// bound for any trajectory inside the box.
    pub over_box: Option<f64>,
}

/// Degrees per radian over millimetres per metre: `RMSE_c [mm] / RMSE_q [deg] ≤ σ̄ · MM_PER_DEG`.
pub(crate) const MM_PER_DEG: f64 = 1e3 * std::f64::consts::PI / 180.0;

fn sigma_max_position<const N: usize>(j: &pkm_model::Matrix<N>) -> f64 {
    let jp = j.fixed_view::<3, N>(0, 0);
    let jjt: nalgebra::Matrix3<f64> = jp * jp.transpose();
    jjt.symmetric_eigenvalues().max().max(0.0).sqrt()
}

/// [`PositionSensitivity`] of a robot along a reference table (at most 50,000 of its stored
/// samples, evenly spaced) and over its working box. `None` for a robot with fewer than three
/// coordinates.
pub fn position_sensitivity<const N: usize>(
    robot: &pkm_model::Robot<N>,
    table: &crate::reference::ReferenceTable<N>,
) -> Option<PositionSensitivity> {
    if N < 3 || table.stored() == 0 {
        return None;
    }
    let stride = table.stored().div_ceil(50_000).max(1);
    let (mut best, mut best_t) = (0.0f64, 0.0);
    for k in (0..table.stored()).step_by(stride) {
        let r = table.sample(k);
        let kin = robot.kinematics(&r.q, &r.x);
        let sv = sigma_max_position(&kin.j);
        if sv > best {
            best = sv;
            best_t = k as f64 * table.ts;
        }
    }
    const GRID: usize = 11;
    let mut over_box: Option<f64> = None;
    let total = GRID.pow(N as u32);
    for idx in 0..total {
        let mut rest = idx;
        let x = pkm_model::Vector::<N>::from_fn(|i, _| {
            let g = rest % GRID;
            rest /= GRID;
            let (lo, hi) = (robot.workspace_min[i], robot.workspace_max[i]);
            lo + (hi - lo) * g as f64 / (GRID - 1) as f64
        });
        if let Ok(kin) = robot.kinematics_at_pose(&x, false) {
            let sv = sigma_max_position(&kin.j);
            over_box = Some(over_box.map_or(sv, |b| b.max(sv)));
        }
    }
    Some(PositionSensitivity {
        along_reference: best,
        along_reference_t: best_t,
        over_box,
    })
}

impl ScenarioReport {
    /// True if every run completed.
    pub fn all_completed(&self) -> bool {
        self.results.iter().all(|r| r.status.is_completed())
    }

    /// True if any run was interrupted.
    pub fn interrupted(&self) -> bool {
        self.results.iter().any(|r| r.status.is_interrupted())
    }

    /// True if `--duration` changed the scenario's duration.
    pub fn duration_overridden(&self) -> bool {
        self.scenario.duration != self.file_duration
    }

    pub(crate) fn find(&self, law: &str) -> Option<&RunResult> {
        self.results.iter().find(|r| r.law == law)
    }
}
