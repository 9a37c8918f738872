//! The motion of a real-time run for the 3D replay (`pkm_sim::replay`), from the runner's
//! records.
//!
//! The runner keeps a [`Record`] every `record_every` cycles (1 kHz by default): the measured
//! joints, the reference and the command. [`motion_track`] takes one of them per display
//! frame ([`DISPLAY_RATE_HZ`], 100 Hz) and places the measured joints with the forward model
//! (warm-started from the previous frame, as the metrics do). The true pose is unknown to the
//! controller (stored as NaN: the page then shows the measured tool point only), and the
//! torques are the commands sent (a real drive's applied torque is not seen either).
//!
//! A frame whose measured joints the forward model cannot place (after a fault, outside the
//! working space) is left out; so are frames past the records kept ([`pkm_rt::runner::MAX_RECORDS`]).

use pkm_model::Robot;
use pkm_sim::replay::{JointSource, MotionTrack, DISPLAY_RATE_HZ};

use pkm_rt::runner::Record;

/// The motion of a run at `rate_hz` for display: one record per display period, from the
/// first; `t = cycle / rate_hz`. Allocates the track once.
pub fn motion_track<const N: usize>(robot: &Robot<N>, records: &[Record<N>], rate_hz: u32) -> MotionTrack {
    let every = ((rate_hz as f64 / DISPLAY_RATE_HZ).round() as u64).max(1);
    let frames = records
        .last()
        .map(|r| (r.cycle / every + 1) as usize)
        .unwrap_or(0)
        .min(records.len());
    let mut track = MotionTrack::new(robot, JointSource::Measured, frames);
    let ts = 1.0 / rate_hz as f64;
    let mut next = 0u64;
    let mut guess = records.first().map(|r| r.x_d).unwrap_or(robot.home);
    for r in records {
        if r.cycle < next {
            continue;
        }
        next = (r.cycle / every + 1) * every;
        let Ok(fk) = robot.fk(&r.q, &guess) else {
            continue;
        };
        guess = fk.x;
        track.push(r.cycle as f64 * ts, &r.x_d, None, &fk.x, &r.q, &r.tau);
    }
    track
}

#[cfg(test)]
mod tests {
    use super::*;
    use pkm_model::{RobotDescription, Vector};

    fn record(robot: &Robot<4>, cycle: u64, dz: f64) -> Record<4> {
        let mut x = robot.home;
        x[2] += dz;
        Record {
            cycle,
            q: robot.ik(&x).unwrap(),
            q_d: robot.ik(&robot.home).unwrap(),
            x_d: robot.home,
            tau: Vector::<4>::repeat(cycle as f64),
            theta: None,
        }
    }

    #[test]
    fn one_frame_per_display_period_with_the_forward_model_of_the_measured_joints() {
        let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        // records every 10 cycles at 10 kHz for 0.05 s, cycles 20 and 30 skipped
        let recs: Vec<Record<4>> = (0..50)
            .filter(|k| *k != 2 && *k != 3)
            .map(|k| record(&robot, k * 10, 1e-4 * k as f64))
            .collect();
        let m = motion_track(&robot, &recs, 10_000);
        // frames at cycles 0, 100, 200, 300, 400 (display every 100 cycles)
        let at = |c: &[u64]| c.iter().map(|&c| c as f64 * 1e-4).collect::<Vec<_>>();
        assert_eq!(m.t(), at(&[0, 100, 200, 300, 400]));
        assert!(!m.has_true_pose(), "the controller does not see the true pose");
        for (i, k) in [0u64, 10, 20, 30, 40].iter().enumerate() {
            let z = m.x_measured()[4 * i + 2];
            assert!((z - (robot.home[2] + 1e-4 * *k as f64)).abs() < 1e-9, "frame {i}: {z}");
            assert_eq!(m.torque()[4 * i], (*k * 10) as f64);
            assert_eq!(&m.x_desired()[4 * i..4 * i + 4], robot.home.as_slice());
        }
    }

    #[test]
    fn a_skipped_display_cycle_takes_the_next_record_and_no_records_give_no_frames() {
        let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
        // cycle 100 missing: the frame of [100, 200) is the record of cycle 110
        let recs: Vec<Record<4>> = [0u64, 90, 110, 120, 200]
            .iter()
            .map(|&c| record(&robot, c, 0.0))
            .collect();
        let m = motion_track(&robot, &recs, 10_000);
        let at: Vec<f64> = [0u64, 110, 200].iter().map(|&c| c as f64 * 1e-4).collect();
        assert_eq!(m.t(), at);
        assert!(motion_track(&robot, &[], 10_000).is_empty());
    }
}
