//! A real-time session's options, each with its default beside it, and their names for the
//! errors that refuse one.

use pkm_rt::{OverrunAction, SafeTorque, WaitMode};

/// The options of a real-time session, each with its default (see [`Default`]). Times are in
/// seconds, limits in SI units; `None` takes the scenario's value where the field says so.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionOptions {
    /// Lockstep: no clock, each command sent once the previous period's measurement has
    /// arrived; gives the numbers of `pkm simulate` bit for bit. Default `false`.
    pub lockstep: bool,
    /// Start-up grace period (s): misses are counted, not acted on, and timing statistics
    /// start after it. Default 0.2 s.
    pub grace_s: f64,
    /// What to do after the grace period when cycles overrun. Default: stop after 10
    /// consecutive misses.
    pub overrun: OverrunAction,
    /// Watchdog: executed periods in a row without a fresh measurement before a safe stop.
    /// Default 100 (10 ms at 10 kHz).
    pub watchdog_periods: u32,
    /// UDP: a measurement answering a command more than this many commands old is stale.
    /// Default 10.
    pub stale_after: u32,
    /// UDP, real time: how long each write waits for the answer (s). Default `None`: half a
    /// period, or with a spin margin what the margin leaves of the period less 5 %.
    pub reply_wait_s: Option<f64>,
    /// Torque after a safe stop. Default damping −2 N·m·s/rad · q̇.
    pub safe_torque: SafeTorque,
    /// How long the safe torque is sent before the session ends (s). Default 0.05 s.
    pub stop_hold_s: f64,
    /// Torque limit (N·m). Default `None`: the scenario's actuator torque limit.
    pub torque_limit: Option<f64>,
    /// Torque-rate limit (N·m/s). Default `None`: the whole torque limit in 0.1 ms (1.27e6
    /// N·m/s for 127 N·m), which trips on violent jumps only.
    pub torque_rate_limit: Option<f64>,
    /// Joint speed limit (rad/s). Default `None`: the scenario's actuator speed limit.
    pub velocity_limit: Option<f64>,
    /// Joint position window: the reference's range widened by this much (rad). Default 0.3.
    pub position_margin: f64,
    /// Joint tracking error limit (rad). Default `None`: the scenario's divergence threshold.
    pub tracking_limit: Option<f64>,
    /// How long to wait for the plant's first answer (s) and, in lockstep, for every answer.
    /// Default 2 s.
    pub connect_timeout_s: f64,
    /// A waiting strategy forced by the caller; default `None` (the real-time setup's
    /// calibration chooses, [`Session::set_wait`](crate::session::Session::set_wait)).
    pub wait: Option<WaitMode>,
    /// Stop safely on SIGINT / SIGTERM (after [`pkm_rt::install_stop_signals`]). Default true.
    pub watch_signals: bool,
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self {
            lockstep: false,
            grace_s: 0.2,
            overrun: OverrunAction::Stop { consecutive: 10 },
            watchdog_periods: 100,
            stale_after: 10,
            reply_wait_s: None,
            safe_torque: SafeTorque::Damping { gain: 2.0 },
            stop_hold_s: 0.05,
            torque_limit: None,
            torque_rate_limit: None,
            velocity_limit: None,
            position_margin: 0.3,
            tracking_limit: None,
            connect_timeout_s: 2.0,
            wait: None,
            watch_signals: true,
        }
    }
}

/// The options a session can refuse, and the scenario values it depends on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SessionOption {
    /// The scenario's control rate (the loop's rate).
    Rate,
    /// The scenario's `metrics.record_rate`.
    RecordRate,
    /// [`SessionOptions::grace_s`].
    Grace,
    /// [`SessionOptions::overrun`].
    Overrun,
    /// [`SessionOptions::watchdog_periods`].
    Watchdog,
    /// [`SessionOptions::stale_after`].
    StaleAfter,
    /// [`SessionOptions::reply_wait_s`].
    ReplyWait,
    /// [`SessionOptions::safe_torque`].
    SafeTorque,
    /// [`SessionOptions::stop_hold_s`].
    StopHold,
    /// [`SessionOptions::torque_limit`].
    TorqueLimit,
    /// [`SessionOptions::torque_rate_limit`].
    TorqueRateLimit,
    /// [`SessionOptions::velocity_limit`].
    VelocityLimit,
    /// [`SessionOptions::position_margin`].
    PositionMargin,
    /// [`SessionOptions::tracking_limit`].
    TrackingLimit,
    /// [`SessionOptions::connect_timeout_s`].
    ConnectTimeout,
    /// [`SessionOptions::wait`] or the chosen wait mode.
    Wait,
}

impl SessionOption {
    /// Every option, once.
    pub const ALL: [SessionOption; 16] = [
        SessionOption::Rate,
        SessionOption::RecordRate,
        SessionOption::Grace,
        SessionOption::Overrun,
        SessionOption::Watchdog,
        SessionOption::StaleAfter,
        SessionOption::ReplyWait,
        SessionOption::SafeTorque,
        SessionOption::StopHold,
        SessionOption::TorqueLimit,
        SessionOption::TorqueRateLimit,
        SessionOption::VelocityLimit,
        SessionOption::PositionMargin,
        SessionOption::TrackingLimit,
        SessionOption::ConnectTimeout,
        SessionOption::Wait,
    ];

    /// The option's name: its field in [`SessionOptions`], or the scenario key.
    pub fn name(self) -> &'static str {
        match self {
            SessionOption::Rate => "control_rate",
            SessionOption::RecordRate => "metrics.record_rate",
            SessionOption::Grace => "grace_s",
            SessionOption::Overrun => "overrun",
            SessionOption::Watchdog => "watchdog_periods",
            SessionOption::StaleAfter => "stale_after",
            SessionOption::ReplyWait => "reply_wait_s",
            SessionOption::SafeTorque => "safe_torque",
            SessionOption::StopHold => "stop_hold_s",
            SessionOption::TorqueLimit => "torque_limit",
            SessionOption::TorqueRateLimit => "torque_rate_limit",
            SessionOption::VelocityLimit => "velocity_limit",
            SessionOption::PositionMargin => "position_margin",
            SessionOption::TrackingLimit => "tracking_limit",
            SessionOption::ConnectTimeout => "connect_timeout_s",
            SessionOption::Wait => "wait",
        }
    }

    /// The option behind a setting of the runtime's types ([`RunnerConfig`], [`Limits`],
    /// [`Supervisor`], [`UdpClientConfig`]) as their checks name it: the one map from their
    /// fields to the session's options (a unit test provokes every one of them).
    pub(crate) fn of_field(field: &str) -> Option<SessionOption> {
        let root = field.split('.').next().unwrap_or(field);
        Some(match root {
            "rate_hz" => SessionOption::Rate,
            "record_every" => SessionOption::RecordRate,
            "watchdog_periods" => SessionOption::Watchdog,
            "overrun" => SessionOption::Overrun,
            "start_timeout" | "reply_wait_ns" => SessionOption::ConnectTimeout,
            "wait" => SessionOption::Wait,
            "position_margin" => SessionOption::PositionMargin,
            "qd_max" => SessionOption::VelocityLimit,
            "torque_max" => SessionOption::TorqueLimit,
            "torque_rate_max" => SessionOption::TorqueRateLimit,
            "tracking_max" => SessionOption::TrackingLimit,
            "safe_torque" => SessionOption::SafeTorque,
            // the window is the reference's range widened by the margin
            f if f.starts_with("joint ") && f.ends_with(" position window") => SessionOption::PositionMargin,
            _ => return None,
        })
    }
}
