//! The safety supervisor between the controller and the robot.
//!
//! Every cycle it checks the fresh measurement (joint position window, joint speed, tracking
//! error) and the controller's command (finite, magnitude, rate of change). The watchdog
//! (periods without a fresh measurement) and the controller's own errors are checked by the
//! loop. Any violation is a [`StopCause`]; the loop then sends the safe torque
//! ([`SafeTorque`]) for a short hold time and ends the session.

use pkm_control::{ControlError, JointState};
use pkm_model::{PlantError, Vector};
use serde::{Deserialize, Serialize};

use crate::config::ConfigError;
use crate::interface::RobotError;

/// What the robot gets after a safe stop.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum SafeTorque {
    /// Zero torque.
    Zero,
    /// `τ = −D q̇` (N·m·s/rad) on the last fresh measurement, clamped to the torque limit;
    /// zero torque when the measurement is not fresh (a stale velocity could push the robot).
    Damping {
        /// Damping gain D (N·m·s/rad).
        gain: f64,
    },
}

/// The limits checked every cycle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Limits<const N: usize> {
    /// Lower joint positions (rad).
    #[serde(with = "vec_serde")]
    pub q_min: Vector<N>,
    /// Upper joint positions (rad).
    #[serde(with = "vec_serde")]
    pub q_max: Vector<N>,
    /// Joint speed limit (rad/s), on the measured velocity.
    pub qd_max: f64,
    /// Torque limit (N·m), on the controller's command.
    pub torque_max: f64,
    /// Torque-rate limit (N·m/s), on the controller's command from one cycle to the next.
    pub torque_rate_max: f64,
    /// Joint tracking error limit `|q − q_d|` (rad); infinite = off.
    pub tracking_max: f64,
}

impl SafeTorque {
    /// Checks the damping gain (finite, ≥ 0).
    pub fn validate(&self) -> Result<(), ConfigError> {
        match self {
            SafeTorque::Zero => Ok(()),
            SafeTorque::Damping { gain } => {
                if gain.is_finite() && *gain >= 0.0 {
                    Ok(())
                } else {
                    Err(ConfigError::new(
                        "safe_torque.gain",
                        gain,
                        "a finite damping gain ≥ 0 N·m·s/rad",
                    ))
                }
            }
        }
    }
}

impl<const N: usize> Limits<N> {
    /// Checks every limit: a finite, non-empty position window per joint, positive speed
    /// and torque limits (finite), positive torque-rate and tracking limits (infinite turns
    /// them off).
    pub fn validate(&self) -> Result<(), ConfigError> {
        for j in 0..N {
            let (lo, hi) = (self.q_min[j], self.q_max[j]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(ConfigError::new(
                    format!("joint {} position window", j + 1),
                    format!("[{lo}, {hi}] rad"),
                    "finite bounds with q_min < q_max",
                ));
            }
        }
        let finite = |name: &str, v: f64, unit: &'static str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::new(name, v, unit))
            }
        };
        finite("qd_max", self.qd_max, "a finite speed limit > 0 rad/s")?;
        finite("torque_max", self.torque_max, "a finite torque limit > 0 N·m")?;
        let positive = |name: &str, v: f64, unit: &'static str| {
            if v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::new(name, v, unit))
            }
        };
        positive(
            "torque_rate_max",
            self.torque_rate_max,
            "a torque-rate limit > 0 N·m/s (infinite: off)",
        )?;
        positive(
            "tracking_max",
            self.tracking_max,
            "a tracking limit > 0 rad (infinite: off)",
        )?;
        Ok(())
    }

    /// Limits around a reference: the joint range of `q_refs` widened by `margin` rad on
    /// each side, and the other limits as given; checked.
    pub fn around_reference(
        q_refs: impl IntoIterator<Item = Vector<N>>,
        margin: f64,
        qd_max: f64,
        torque_max: f64,
        torque_rate_max: f64,
        tracking_max: f64,
    ) -> Result<Self, ConfigError> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(ConfigError::new("position_margin", margin, "a finite margin ≥ 0 rad"));
        }
        let mut q_min = Vector::<N>::repeat(f64::INFINITY);
        let mut q_max = Vector::<N>::repeat(f64::NEG_INFINITY);
        for q in q_refs {
            q_min = q_min.inf(&q);
            q_max = q_max.sup(&q);
        }
        let l = Limits {
            q_min: q_min.add_scalar(-margin),
            q_max: q_max.add_scalar(margin),
            qd_max,
            torque_max,
            torque_rate_max,
            tracking_max,
        };
        l.validate()?;
        Ok(l)
    }
}

mod vec_serde {
    use pkm_model::Vector;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer, const N: usize>(v: &Vector<N>, s: S) -> Result<S::Ok, S::Error> {
        v.iter().copied().collect::<Vec<f64>>().serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<Vector<N>, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        if v.len() != N {
            return Err(serde::de::Error::custom(format!(
                "expected {N} values, got {}",
                v.len()
            )));
        }
        Ok(Vector::<N>::from_column_slice(&v))
    }
}

/// What failed at the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlantFault {
    /// The plant set the FAULT flag (simulation error, drive fault).
    Reported,
    /// The in-process simulation could not be integrated.
    Simulation {
        /// Plant time (s).
        t: f64,
        /// Why.
        error: PlantError,
    },
}

/// Why the loop stopped safely. `Copy` and allocation-free: the loop returns it from the
/// cycle that found it; the words are produced when reporting ([`StopCause::describe`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StopCause {
    /// No fresh measurement for more than the watchdog budget.
    Watchdog {
        /// Periods since the last fresh measurement.
        periods: u64,
        /// The budget (periods).
        budget: u32,
        /// Cycle of the last fresh measurement.
        last_fresh_cycle: u64,
        /// A stall of this process since then, when longer than the budget (see
        /// [`own_stall`]): the plant may have been fine, this side did not run (ns).
        own_stall_ns: Option<u64>,
    },
    /// A joint left its position window.
    PositionLimit {
        /// Joint (0-based).
        joint: usize,
        /// Measured position (rad).
        value: f64,
        /// Window (rad).
        min: f64,
        /// Window (rad).
        max: f64,
    },
    /// A joint moved faster than the speed limit.
    VelocityLimit {
        /// Joint.
        joint: usize,
        /// Measured velocity (rad/s).
        value: f64,
        /// Limit (rad/s).
        limit: f64,
    },
    /// The controller asked for more than the torque limit.
    TorqueLimit {
        /// Joint.
        joint: usize,
        /// Commanded torque (N·m).
        value: f64,
        /// Limit (N·m).
        limit: f64,
    },
    /// The command changed faster than the torque-rate limit.
    TorqueRateLimit {
        /// Joint.
        joint: usize,
        /// Rate (N·m/s).
        rate: f64,
        /// Limit (N·m/s).
        limit: f64,
    },
    /// The joint tracking error exceeded its limit.
    TrackingError {
        /// Joint.
        joint: usize,
        /// `q − q_d` (rad).
        error: f64,
        /// Limit (rad).
        limit: f64,
    },
    /// A non-finite torque.
    NonFiniteTorque {
        /// Joint.
        joint: usize,
    },
    /// The controller's step failed.
    Controller(ControlError),
    /// Too many consecutive deadline misses (overrun policy).
    Overrun {
        /// Consecutive misses.
        consecutive: u32,
    },
    /// The plant reported that it is braking (its own command timeout).
    PlantBrake {
        /// A stall of this process before the plant braked, when longer than the watchdog
        /// budget (see [`own_stall`]): the likely reason the plant stopped hearing from it (ns).
        own_stall_ns: Option<u64>,
    },
    /// The plant reported a failure, or could not be simulated.
    PlantFault(PlantFault),
    /// The link to the plant failed (socket error; in lockstep, a command not answered).
    Link(RobotError),
    /// SIGINT / SIGTERM.
    Interrupted,
}

impl StopCause {
    /// A stable short name (`watchdog`, `position-limit`, …), for reports and tests.
    pub fn kind(&self) -> &'static str {
        match self {
            StopCause::Watchdog { .. } => "watchdog",
            StopCause::PositionLimit { .. } => "position-limit",
            StopCause::VelocityLimit { .. } => "velocity-limit",
            StopCause::TorqueLimit { .. } => "torque-limit",
            StopCause::TorqueRateLimit { .. } => "torque-rate-limit",
            StopCause::TrackingError { .. } => "tracking-error",
            StopCause::NonFiniteTorque { .. } => "non-finite-torque",
            StopCause::Controller(_) => "controller-error",
            StopCause::Overrun { .. } => "overrun",
            StopCause::PlantBrake { .. } => "plant-brake",
            StopCause::PlantFault(_) => "plant-fault",
            StopCause::Link(_) => "link",
            StopCause::Interrupted => "interrupted",
        }
    }

    /// One sentence; `period_s` turns periods into time.
    pub fn describe(&self, period_s: f64) -> String {
        match self {
            StopCause::Watchdog {
                periods,
                budget,
                last_fresh_cycle,
                own_stall_ns,
            } => {
                let mut s = format!(
                    "watchdog: no fresh measurement for {periods} periods ({:.1} ms; budget {budget} periods = {:.1} ms), last fresh at t = {:.4} s",
                    *periods as f64 * period_s * 1e3,
                    *budget as f64 * period_s * 1e3,
                    *last_fresh_cycle as f64 * period_s
                );
                match own_stall_ns {
                    Some(ns) => s.push_str(&format!(
                        ": this machine did not run pkm for {:.1} ms in that time (a stall of this process, longer than the watchdog budget), so the silence is not necessarily the plant's",
                        *ns as f64 * 1e-6
                    )),
                    None => s.push_str(": the plant went silent (this process ran on time)"),
                }
                s
            }
            StopCause::PositionLimit { joint, value, min, max } => format!(
                "position limit: joint {} at {value:.4} rad is outside [{min:.4}, {max:.4}] rad",
                joint + 1
            ),
            StopCause::VelocityLimit { joint, value, limit } => format!(
                "velocity limit: joint {} at {value:.3} rad/s exceeds ±{limit:.3} rad/s",
                joint + 1
            ),
            StopCause::TorqueLimit { joint, value, limit } => format!(
                "torque limit: controller asked {value:.3} N·m on joint {}, limit ±{limit:.3} N·m",
                joint + 1
            ),
            StopCause::TorqueRateLimit { joint, rate, limit } => format!(
                "torque-rate limit: joint {} command changing at {rate:.4e} N·m/s, limit {limit:.4e} N·m/s",
                joint + 1
            ),
            StopCause::TrackingError { joint, error, limit } => format!(
                "tracking error: joint {} off by {error:.4} rad, limit {limit:.4} rad",
                joint + 1
            ),
            StopCause::NonFiniteTorque { joint } => {
                format!("non-finite torque on joint {} from the controller", joint + 1)
            }
            StopCause::Controller(e) => format!("controller error: {e}"),
            StopCause::Overrun { consecutive } => {
                format!("overrun: {consecutive} consecutive deadline misses (overrun policy: stop)")
            }
            StopCause::PlantBrake { own_stall_ns } => {
                let mut s = String::from(
                    "the plant reported that it is braking (it stopped applying commands: its command timeout or session end)",
                );
                if let Some(ns) = own_stall_ns {
                    s.push_str(&format!(
                        ": this machine did not run pkm for {:.1} ms just before (a stall of this process, longer than the watchdog budget), so the plant's command timeout (`pkm plant serve --command-timeout-ms`, 10 ms by default) likely ran out while this side sent nothing",
                        *ns as f64 * 1e-6
                    ));
                }
                s
            }
            StopCause::PlantFault(PlantFault::Reported) => "plant fault: the plant reported a fault".into(),
            StopCause::PlantFault(PlantFault::Simulation { t, error }) => {
                format!("plant fault: simulation failed at t = {t:.4} s: {error}")
            }
            StopCause::Link(e) => format!("link failure: {e}"),
            StopCause::Interrupted => "interrupted (SIGINT/SIGTERM)".into(),
        }
    }
}

/// A stall of this process, from the loop's own timestamps: `longest_gap_ns` is the longest
/// interval between two consecutive wake-ups of the loop (since the last fresh measurement),
/// `period_ns` the loop's period. The time the process did not run beyond its period,
/// `longest_gap_ns − period_ns`, is a stall when it exceeds `budget_ns` (the watchdog budget):
/// then a silence of the plant over that time may be nothing but this side not listening.
pub fn own_stall(longest_gap_ns: u64, period_ns: u64, budget_ns: u64) -> Option<u64> {
    let stall = longest_gap_ns.saturating_sub(period_ns);
    (stall > budget_ns).then_some(stall)
}

/// The supervisor: limits, the safe torque, and the last command for the rate check.
#[derive(Clone, Debug)]
pub struct Supervisor<const N: usize> {
    /// Limits.
    pub limits: Limits<N>,
    /// Safe-stop torque.
    pub safe: SafeTorque,
    prev: Option<(u64, Vector<N>)>,
    period_s: f64,
}

impl<const N: usize> Supervisor<N> {
    /// A supervisor for a loop of period `period_s`; checks the limits, the safe torque and
    /// the period.
    pub fn new(limits: Limits<N>, safe: SafeTorque, period_s: f64) -> Result<Self, ConfigError> {
        limits.validate()?;
        safe.validate()?;
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(ConfigError::new("period_s", period_s, "a finite period > 0 s"));
        }
        Ok(Self {
            limits,
            safe,
            prev: None,
            period_s,
        })
    }

    /// Position window and speed of a fresh measurement.
    #[inline]
    pub fn check_measurement(&self, m: &JointState<N>) -> Result<(), StopCause> {
        let l = &self.limits;
        for j in 0..N {
            let q = m.q[j];
            if !(q >= l.q_min[j] && q <= l.q_max[j]) {
                return Err(StopCause::PositionLimit {
                    joint: j,
                    value: q,
                    min: l.q_min[j],
                    max: l.q_max[j],
                });
            }
            let v = m.qd[j];
            if v.is_nan() || v.abs() > l.qd_max {
                return Err(StopCause::VelocityLimit {
                    joint: j,
                    value: v,
                    limit: l.qd_max,
                });
            }
        }
        Ok(())
    }

    /// Tracking error `q − q_d` of a fresh measurement.
    #[inline]
    pub fn check_tracking(&self, q: &Vector<N>, q_d: &Vector<N>) -> Result<(), StopCause> {
        let lim = self.limits.tracking_max;
        for j in 0..N {
            let e = q[j] - q_d[j];
            if e.is_nan() || e.abs() > lim {
                return Err(StopCause::TrackingError {
                    joint: j,
                    error: e,
                    limit: lim,
                });
            }
        }
        Ok(())
    }

    /// The controller's command at cycle `k`: finite, within the torque limit, and changing
    /// no faster than the rate limit since the previous command. Accepted commands become
    /// the reference of the next rate check.
    #[inline]
    pub fn check_torque(&mut self, k: u64, tau: &Vector<N>) -> Result<(), StopCause> {
        let l = &self.limits;
        for j in 0..N {
            if !tau[j].is_finite() {
                return Err(StopCause::NonFiniteTorque { joint: j });
            }
            if tau[j].abs() > l.torque_max {
                return Err(StopCause::TorqueLimit {
                    joint: j,
                    value: tau[j],
                    limit: l.torque_max,
                });
            }
        }
        if let Some((k0, p)) = &self.prev {
            let dt = (k.saturating_sub(*k0)).max(1) as f64 * self.period_s;
            for j in 0..N {
                let rate = (tau[j] - p[j]).abs() / dt;
                if rate > l.torque_rate_max {
                    return Err(StopCause::TorqueRateLimit {
                        joint: j,
                        rate,
                        limit: l.torque_rate_max,
                    });
                }
            }
        }
        self.prev = Some((k, *tau));
        Ok(())
    }

    /// The safe torque for the last measurement (`fresh`: whether it is recent enough to use
    /// its velocity).
    #[inline]
    pub fn safe_torque(&self, m: &JointState<N>, fresh: bool) -> Vector<N> {
        match self.safe {
            SafeTorque::Zero => Vector::<N>::zeros(),
            SafeTorque::Damping { gain } => {
                if !fresh {
                    return Vector::<N>::zeros();
                }
                let lim = self.limits.torque_max;
                m.qd.map(|v| {
                    let t = -gain * v;
                    if t.is_finite() {
                        t.clamp(-lim, lim)
                    } else {
                        0.0
                    }
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

    fn sup() -> Supervisor<4> {
        Supervisor::new(
            Limits {
                q_min: Vector4::repeat(-1.0),
                q_max: Vector4::repeat(1.0),
                qd_max: 10.0,
                torque_max: 50.0,
                torque_rate_max: 1e5,
                tracking_max: 0.1,
            },
            SafeTorque::Damping { gain: 2.0 },
            1e-4,
        )
        .unwrap()
    }

    fn js(q: f64, qd: f64) -> JointState<4> {
        JointState {
            q: Vector4::repeat(q),
            qd: Vector4::repeat(qd),
        }
    }

    #[test]
    fn each_limit_has_its_cause() {
        let mut s = sup();
        assert!(s.check_measurement(&js(0.5, 1.0)).is_ok());
        let mut m = js(0.0, 0.0);
        m.q[2] = 1.2;
        assert_eq!(s.check_measurement(&m).unwrap_err().kind(), "position-limit");
        let mut m = js(0.0, 0.0);
        m.q[1] = f64::NAN;
        assert_eq!(s.check_measurement(&m).unwrap_err().kind(), "position-limit");
        let mut m = js(0.0, 0.0);
        m.qd[3] = -11.0;
        match s.check_measurement(&m).unwrap_err() {
            StopCause::VelocityLimit { joint, .. } => assert_eq!(joint, 3),
            c => panic!("{c:?}"),
        }
        assert_eq!(
            s.check_tracking(&Vector4::repeat(0.2), &Vector4::zeros())
                .unwrap_err()
                .kind(),
            "tracking-error"
        );
        assert!(s.check_torque(0, &Vector4::repeat(5.0)).is_ok());
        // 5 -> 6 N·m in 0.1 ms = 1e4 N·m/s: fine; 6 -> 30 = 2.4e5: too fast
        assert!(s.check_torque(1, &Vector4::repeat(6.0)).is_ok());
        let e = s.check_torque(2, &Vector4::new(6.0, 30.0, 6.0, 6.0)).unwrap_err();
        assert_eq!(e.kind(), "torque-rate-limit");
        assert!(e.describe(1e-4).contains("joint 2"), "{}", e.describe(1e-4));
        // over several skipped cycles the same jump is slow enough
        assert!(s.check_torque(10, &Vector4::new(6.0, 30.0, 6.0, 6.0)).is_ok());
        assert_eq!(
            s.check_torque(11, &Vector4::new(0.0, 60.0, 0.0, 0.0))
                .unwrap_err()
                .kind(),
            "torque-limit"
        );
        assert_eq!(
            s.check_torque(12, &Vector4::new(0.0, f64::NAN, 0.0, 0.0))
                .unwrap_err()
                .kind(),
            "non-finite-torque"
        );
    }

    #[test]
    fn every_bad_limit_is_rejected_with_its_name() {
        let good = sup().limits;
        assert!(good.validate().is_ok());
        let cases: Vec<(Limits<4>, &str)> = vec![
            (
                Limits {
                    q_min: Vector4::repeat(1.0),
                    ..good
                },
                "joint 1 position window",
            ),
            (
                Limits {
                    q_max: Vector4::new(1.0, 1.0, f64::NAN, 1.0),
                    ..good
                },
                "joint 3 position window",
            ),
            (Limits { qd_max: 0.0, ..good }, "qd_max"),
            (
                Limits {
                    qd_max: f64::INFINITY,
                    ..good
                },
                "qd_max",
            ),
            (
                Limits {
                    torque_max: -1.0,
                    ..good
                },
                "torque_max",
            ),
            (
                Limits {
                    torque_max: f64::NAN,
                    ..good
                },
                "torque_max",
            ),
            (
                Limits {
                    torque_rate_max: 0.0,
                    ..good
                },
                "torque_rate_max",
            ),
            (
                Limits {
                    torque_rate_max: f64::NAN,
                    ..good
                },
                "torque_rate_max",
            ),
            (
                Limits {
                    tracking_max: -0.1,
                    ..good
                },
                "tracking_max",
            ),
        ];
        for (l, field) in cases {
            let e = l.validate().unwrap_err();
            assert_eq!(e.field, field, "{e}");
            let e = Supervisor::new(l, SafeTorque::Zero, 1e-4).unwrap_err();
            assert_eq!(e.field, field);
        }
        // off switches
        let off = Limits {
            torque_rate_max: f64::INFINITY,
            tracking_max: f64::INFINITY,
            ..good
        };
        assert!(off.validate().is_ok());
        for g in [-1.0, f64::NAN, f64::INFINITY] {
            let e = Supervisor::new(good, SafeTorque::Damping { gain: g }, 1e-4).unwrap_err();
            assert_eq!(e.field, "safe_torque.gain");
        }
        for p in [0.0, -1e-4, f64::NAN] {
            assert_eq!(
                Supervisor::new(good, SafeTorque::Zero, p).unwrap_err().field,
                "period_s"
            );
        }
        // the window around a reference
        let refs = [Vector4::new(0.0, 0.1, 0.2, 0.3), Vector4::new(0.5, -0.1, 0.2, 0.0)];
        let l = Limits::around_reference(refs, 0.3, 10.0, 50.0, 1e6, 0.2).unwrap();
        assert!((l.q_min - Vector4::new(-0.3, -0.4, -0.1, -0.3)).amax() < 1e-15);
        assert!((l.q_max - Vector4::new(0.8, 0.4, 0.5, 0.6)).amax() < 1e-15);
        for m in [-0.1, f64::NAN] {
            let e = Limits::around_reference(refs, m, 10.0, 50.0, 1e6, 0.2).unwrap_err();
            assert_eq!(e.field, "position_margin");
        }
        assert!(
            Limits::<4>::around_reference([], 0.3, 10.0, 50.0, 1e6, 0.2).is_err(),
            "no reference"
        );
    }

    #[test]
    fn safe_torque_damps_fresh_velocities_only() {
        let s = sup();
        let t = s.safe_torque(&js(0.0, 3.0), true);
        assert_eq!(t, Vector4::repeat(-6.0));
        assert_eq!(s.safe_torque(&js(0.0, 3.0), false), Vector4::zeros());
        assert_eq!(s.safe_torque(&js(0.0, 1e9), true), Vector4::repeat(-50.0));
        let z = Supervisor::new(s.limits, SafeTorque::Zero, 1e-4).unwrap();
        assert_eq!(z.safe_torque(&js(0.0, 3.0), true), Vector4::zeros());
    }
}
