//! The channels: what each topic carries, its JSON schema, and the encoding of a frame.
//!
//! Every message is a JSON object with the cycle and the control time `t` (s) first; vectors
//! are JSON arrays, one entry per joint (or per estimate); a value the loop does not have
//! (no sliding variable, no estimates, no round trip, a pose the forward model cannot place)
//! is `null`. Numbers are written with the shortest decimal form that reads back to the same
//! `f64`, so that a value in a message equals the loop's to the last digit.

use pkm_model::{Robot, Vector};
use pkm_rt::Frame;
use serde_json::{json, Value};

/// One channel: its id, topic, schema name and what it carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelDef {
    /// Channel id (as advertised; MCAP channel ids are the same).
    pub id: u32,
    /// Topic.
    pub topic: &'static str,
    /// Schema name.
    pub schema_name: &'static str,
    /// One line on the contents and units.
    pub describe: &'static str,
}

/// The channels of a loop (`pkm rt`), in id order.
pub const CHANNELS: [ChannelDef; 4] = [
    ChannelDef {
        id: 1,
        topic: "/pkm/joints",
        schema_name: "pkm.Joints",
        describe: "q, q_d, e_q = q − q_d (rad), tau (N·m)",
    },
    ChannelDef {
        id: 2,
        topic: "/pkm/pose",
        schema_name: "pkm.Pose",
        describe: "x = X(q) (forward model of the measured joints), x_d, e_c = x − x_d (m, m, m, rad)",
    },
    ChannelDef {
        id: 3,
        topic: "/pkm/controller",
        schema_name: "pkm.Controller",
        describe: "s (the sliding variable, laws that have one), theta (the estimates, adaptive laws)",
    },
    ChannelDef {
        id: 4,
        topic: "/pkm/timing",
        schema_name: "pkm.Timing",
        describe: "lateness, period, compute, round trip (µs), supervisor state, counters",
    },
];

/// The simulated robot's true state (`pkm simulate`).
pub const TRUTH: ChannelDef = ChannelDef {
    id: 5,
    topic: "/pkm/truth",
    schema_name: "pkm.Truth",
    describe: "q the true joints, x the true pose, e_q = q − q_d, e_c = x − x_d (rad; m, m, m, rad)",
};

/// The channels of a simulation (`pkm simulate`): the loop's and the true state.
pub const SIM_CHANNELS: [ChannelDef; 5] = [CHANNELS[0], CHANNELS[1], CHANNELS[2], CHANNELS[3], TRUTH];

/// The channels of the plant server (`pkm plant serve`): its true state and its timing.
pub const PLANT_CHANNELS: [ChannelDef; 2] = [
    ChannelDef {
        id: 11,
        topic: "/plant/state",
        schema_name: "pkm.PlantState",
        describe: "session, tick, q and qd the true joints (rad, rad/s), x the true pose (m, m, m, rad), tau the torque applied (N·m), mode",
    },
    ChannelDef {
        id: 12,
        topic: "/plant/timing",
        schema_name: "pkm.PlantTiming",
        describe: "lateness, period, step (µs), dropped frames",
    },
];

fn vector_schema(n: usize, what: &str) -> Value {
    json!({
        "type": ["array", "null"],
        "items": { "type": ["number", "null"] },
        "minItems": n,
        "maxItems": n,
        "description": what,
    })
}

/// The JSON schema of channel `id` for a robot with `n` joints (`None` for an unknown id).
pub fn schema(id: u32, n: usize) -> Option<Value> {
    let head = |props: Value| {
        let mut p = json!({
            "cycle": { "type": "integer", "description": "control cycle" },
            "t": { "type": "number", "description": "control time (s)" },
        });
        if let (Some(p), Value::Object(extra)) = (p.as_object_mut(), props) {
            p.extend(extra);
        }
        json!({ "type": "object", "properties": p })
    };
    let np = pkm_rt::frames::FRAME_ESTIMATES;
    Some(match id {
        1 => head(json!({
            "q": vector_schema(n, "measured joints (rad)"),
            "q_d": vector_schema(n, "desired joints (rad)"),
            "e_q": vector_schema(n, "joint error q − q_d (rad)"),
            "tau": vector_schema(n, "command (N·m)"),
        })),
        2 => head(json!({
            "x": vector_schema(n, "measured pose X(q) (m, m, m, rad)"),
            "x_d": vector_schema(n, "desired pose (m, m, m, rad)"),
            "e_c": vector_schema(n, "pose error x − x_d (m, m, m, rad)"),
        })),
        3 => head(json!({
            "s": vector_schema(n, "sliding variable"),
            "theta": vector_schema(np, "parameter estimates"),
        })),
        4 => head(json!({
            "lateness_us": { "type": "number", "description": "wake-up lateness (µs)" },
            "period_us": { "type": "number", "description": "wake-up to wake-up (µs)" },
            "compute_us": { "type": "number", "description": "controller step (µs)" },
            "round_trip_us": { "type": ["number", "null"], "description": "command to measurement (µs)" },
            "state": { "type": "string", "enum": ["running", "holding"] },
            "misses": { "type": "integer" },
            "missing_measurements": { "type": "integer" },
            "skipped_cycles": { "type": "integer" },
            "dropped_frames": { "type": "integer" },
        })),
        5 => head(json!({
            "q": vector_schema(n, "true joints (rad)"),
            "x": vector_schema(n, "true pose (m, m, m, rad)"),
            "e_q": vector_schema(n, "true joint error q − q_d (rad)"),
            "e_c": vector_schema(n, "true pose error x − x_d (m, m, m, rad)"),
        })),
        11 => head(json!({
            "session": { "type": "string", "description": "session id (hex)" },
            "tick": { "type": "integer", "description": "the session's plant period" },
            "mode": { "type": "string", "enum": ["active", "braking"] },
            "q": vector_schema(n, "true joints (rad)"),
            "qd": vector_schema(n, "true joint velocities (rad/s)"),
            "x": vector_schema(n, "true pose (m, m, m, rad)"),
            "tau": vector_schema(n, "torque applied over the period (N·m)"),
        })),
        12 => head(json!({
            "lateness_us": { "type": "number", "description": "tick lateness (µs; 0 in lockstep)" },
            "period_us": { "type": "number", "description": "tick to tick (µs; 0 in lockstep and at a session's first tick)" },
            "step_us": { "type": "number", "description": "the plant's integration of the period (µs)" },
            "dropped_frames": { "type": "integer" },
        })),
        _ => return None,
    })
}

pub(crate) fn arr<const N: usize>(v: &Vector<N>) -> Value {
    Value::Array(v.iter().map(|&x| num(x)).collect())
}

pub(crate) fn num(x: f64) -> Value {
    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
}

/// The messages of one frame, one per channel, in the order of its channel set
/// ([`CHANNELS`], [`SIM_CHANNELS`], [`PLANT_CHANNELS`]).
pub struct Encoded {
    /// Cycle.
    pub cycle: u64,
    /// Log time (ns): the control time.
    pub log_time_ns: u64,
    /// The JSON payload per channel.
    pub payloads: Vec<Vec<u8>>,
}

pub(crate) fn to_bytes(v: &Value) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

/// Encodes frames, with the forward model of the measured joints (warm-started from the last
/// pose).
pub struct Encoder<const N: usize> {
    robot: Robot<N>,
    x_guess: Vector<N>,
}

impl<const N: usize> Encoder<N> {
    /// An encoder for `robot` (its home pose as the first guess of the forward model).
    pub fn new(robot: Robot<N>) -> Self {
        let x_guess = robot.home;
        Self { robot, x_guess }
    }

    /// The messages of `f`; `period_ns` is the control period (for the log time).
    pub fn encode(&mut self, f: &Frame<N>, period_ns: u64) -> Encoded {
        self.encode_with_pose(f, None, period_ns)
    }

    /// [`Encoder::encode`], with the measured pose `x` when the loop computed it (the
    /// simulator's own forward model, at its record steps), else the forward model here.
    pub fn encode_with_pose(&mut self, f: &Frame<N>, x: Option<Vector<N>>, period_ns: u64) -> Encoded {
        let t = f.t;
        let x = match x {
            Some(x) => {
                self.x_guess = x;
                Some(x)
            }
            None => match self.robot.fk(&f.q, &self.x_guess) {
                Ok(k) => {
                    self.x_guess = k.x;
                    Some(k.x)
                }
                Err(_) => None,
            },
        };
        let joints = json!({
            "cycle": f.cycle, "t": t,
            "q": arr(&f.q), "q_d": arr(&f.q_d), "e_q": arr(&f.e_q()), "tau": arr(&f.tau),
        });
        let pose = json!({
            "cycle": f.cycle, "t": t,
            "x": x.as_ref().map_or(Value::Null, arr),
            "x_d": arr(&f.x_d),
            "e_c": x.map_or(Value::Null, |x| arr(&(x - f.x_d))),
        });
        let ctrl = json!({
            "cycle": f.cycle, "t": t,
            "s": if f.has_sliding_variable() { arr(&f.s) } else { Value::Null },
            "theta": if f.has_estimates() { arr(&f.theta) } else { Value::Null },
        });
        let timing = json!({
            "cycle": f.cycle, "t": t,
            "lateness_us": f.lateness_ns as f64 / 1e3,
            "period_us": f.period_ns as f64 / 1e3,
            "compute_us": f.compute_ns as f64 / 1e3,
            "round_trip_us": f.round_trip_ns.map_or(Value::Null, |r| num(r as f64 / 1e3)),
            "state": f.state.name(),
            "misses": f.misses,
            "missing_measurements": f.missing_measurements,
            "skipped_cycles": f.skipped_cycles,
            "dropped_frames": f.dropped_frames,
        });
        Encoded {
            cycle: f.cycle,
            log_time_ns: f.cycle.saturating_mul(period_ns),
            payloads: vec![to_bytes(&joints), to_bytes(&pose), to_bytes(&ctrl), to_bytes(&timing)],
        }
    }
}
