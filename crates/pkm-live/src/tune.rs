//! Online tuning from live clients (`pkm rt --tune`): the Foxglove `setParameters` op on the
//! gains, checked, sent to the loop, and logged.
//!
//! A [`Tuner`] lives on the server's thread (behind a mutex the session shares, never touched
//! by the loop). A request to set `/gains/<name>` is checked by
//! [`TuningBounds::check`] (a tunable gain of the law, accepted by the law's own validation,
//! within the scenario's `[tuning]` range and largest step); an accepted change is pushed into
//! the tuning ring ([`pkm_rt::tuning`]) with the ramp of the scenario; a refused one is
//! answered with the reason. When the loop acknowledges a change (the cycle at which its ramp
//! started), it enters the audit log ([`GainChangeEntry`]: time, cycle, gain, old, new,
//! client), which goes into the report and the recording. `/tuning/revert` = `true` sends every
//! gain back to its starting value (ramped; the largest step does not apply to going back);
//! `/tuning/save` = `true` writes the current set as a scenario file ([`Tuner::save`]).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use pkm_control::tunable::{TuningBounds, TuningSection};
use pkm_control::{ControllerConfig, Diag};
use pkm_model::{Robot, Vector};
use pkm_rt::tuning::{tuning_ring, GainChange, TuningRx, TuningTx};
use serde::Serialize;
use serde_json::Value;

/// A parameter (a controller gain): name and value.
#[derive(Clone, Debug, PartialEq)]
pub struct Parameter {
    /// Name (`/gains/<field>`).
    pub name: String,
    /// A number or an array of numbers.
    pub value: Value,
}

/// Refused requests logged with their value and reason; later ones are only counted (a
/// client that keeps sending bad requests costs no memory).
pub const MAX_REFUSED_LOGGED: usize = 1000;

/// The parameter that reverts the gains.
pub const REVERT: &str = "/tuning/revert";
/// The parameter that saves the current gains.
pub const SAVE: &str = "/tuning/save";

/// One change of a gain, as the loop applied it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GainChangeEntry {
    /// Control time of the cycle its ramp started (s).
    pub t_s: f64,
    /// That cycle.
    pub cycle: u64,
    /// The gain.
    pub gain: String,
    /// Its value before (as in the configuration: a number or one per joint).
    pub old: Value,
    /// Its new value.
    pub new: Value,
    /// Cycles of the ramp.
    pub ramp_cycles: u64,
    /// Who asked: the client's address, or `revert`.
    pub client: String,
}

/// A request that was refused.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RefusedEntry {
    /// The parameter.
    pub parameter: String,
    /// The value asked for.
    pub value: Value,
    /// The client's address.
    pub client: String,
    /// Why (what the client was told).
    pub reason: String,
}

/// What the tuning did, at the end of the run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TuningSummary {
    /// Whether clients could set gains (`--tune`).
    pub enabled: bool,
    /// The ramp time (s).
    pub ramp_s: f64,
    /// The bounds, per tunable gain.
    pub bounds: Value,
    /// Applied changes, in order.
    pub changes: Vec<GainChangeEntry>,
    /// Accepted changes the loop had not taken when the run ended (not applied).
    pub not_applied: usize,
    /// Refused requests, in order (the first [`MAX_REFUSED_LOGGED`]).
    pub refused: Vec<RefusedEntry>,
    /// Refused requests past the first [`MAX_REFUSED_LOGGED`] (counted, not logged).
    pub refused_not_logged: u64,
    /// The gains at the end.
    pub final_gains: Value,
}

struct Pending {
    seq: u64,
    gain: String,
    old: Value,
    new: Value,
    client: String,
}

/// The tuning side of a live session (generic over the joints; the server sees it as a
/// [`TuneHandler`]).
pub struct Tuner<const N: usize> {
    robot: Robot<N>,
    bounds: TuningBounds<N>,
    start: ControllerConfig,
    current: ControllerConfig,
    tx: Option<TuningTx<N>>,
    rate_hz: u32,
    ramp_cycles: u64,
    seq: u64,
    pending: Vec<Pending>,
    summary: TuningSummary,
    save: Option<(PathBuf, Saver)>,
}

/// How the current set is written: turns the configuration in force into the text of a
/// scenario file (the run's scenario with this controller's gains replaced).
pub type Saver = Box<dyn Fn(&ControllerConfig) -> Result<String, String> + Send>;

/// What the server asks of the tuning (object-safe: the server does not know the joints).
pub trait TuneHandler: Send {
    /// Whether clients may set gains.
    fn enabled(&self) -> bool;
    /// Every parameter with its current value: the gains, `/tuning/revert`, `/tuning/save`.
    fn parameters(&self) -> Vec<Parameter>;
    /// A request from `client` to set `name` to `value`: `Ok(what was done)` or
    /// `Err(why not)`.
    fn set(&mut self, name: &str, value: &Value, client: &str) -> Result<String, String>;
    /// Takes the loop's acknowledgements into the audit log; returns how many arrived.
    fn poll(&mut self) -> usize;
    /// The audit so far.
    fn summary(&self) -> TuningSummary;
    /// Writes the current set as a scenario file ([`Tuner::save`]).
    fn save(&self) -> Result<PathBuf, String>;
}

/// A tuner shared between the server's thread and the session.
pub type SharedTuner = Arc<Mutex<dyn TuneHandler>>;

fn diag_value(d: &Diag) -> Value {
    serde_json::to_value(d).unwrap_or(Value::Null)
}

fn gain_of(config: &ControllerConfig, gain: &str) -> Value {
    serde_json::to_value(config)
        .ok()
        .and_then(|v| v.get(gain).cloned())
        .unwrap_or(Value::Null)
}

fn vector_value<const N: usize>(v: &Vector<N>) -> Value {
    Value::from(v.iter().copied().collect::<Vec<f64>>())
}

impl<const N: usize> Tuner<N> {
    /// A tuner for `config` on `robot` at `rate_hz`, within `section`'s bounds, sending to
    /// `tx` (`None`: read-only, `--tune` not given). Fails when the bounds do not fit the law
    /// (the error names the field from the section: `gains.k1`).
    pub fn new(
        robot: &Robot<N>,
        config: &ControllerConfig,
        section: &TuningSection,
        rate_hz: u32,
        tx: Option<TuningTx<N>>,
    ) -> Result<Self, pkm_control::ConfigError> {
        let bounds = section.bounds::<N>(config)?;
        let ramp_cycles = ((bounds.ramp_s * rate_hz as f64).round() as u64).max(1);
        let summary = TuningSummary {
            enabled: tx.is_some(),
            ramp_s: bounds.ramp_s,
            bounds: serde_json::to_value(
                bounds
                    .gains
                    .iter()
                    .map(|g| {
                        (
                            g.name.to_string(),
                            serde_json::json!({
                                "start": vector_value(&g.start),
                                "min": vector_value(&g.min),
                                "max": vector_value(&g.max),
                                "max_step": vector_value(&g.max_step),
                            }),
                        )
                    })
                    .collect::<serde_json::Map<String, Value>>(),
            )
            .unwrap_or_default(),
            final_gains: serde_json::to_value(config).unwrap_or_default(),
            ..TuningSummary::default()
        };
        Ok(Self {
            robot: robot.clone(),
            bounds,
            start: config.clone(),
            current: config.clone(),
            tx,
            rate_hz,
            ramp_cycles,
            seq: 0,
            pending: Vec::new(),
            summary,
            save: None,
        })
    }

    /// Where `/tuning/save` (and [`Tuner::save`]) writes the current set, and how.
    pub fn save_to(mut self, path: PathBuf, saver: Saver) -> Self {
        self.save = Some((path, saver));
        self
    }

    /// The configuration in force (the last accepted changes).
    pub fn current(&self) -> &ControllerConfig {
        &self.current
    }

    /// Writes the current set where [`Tuner::save_to`] said (temp file, then rename); the path.
    pub fn save(&self) -> Result<PathBuf, String> {
        let Some((path, saver)) = &self.save else {
            return Err("no file to save to: start the run with --tune-save FILE".into());
        };
        let text = saver(&self.current)?;
        write_atomic(path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(path.clone())
    }

    fn send(&mut self, index: usize, value: Vector<N>, ramp_cycles: u64) -> Result<u64, String> {
        let tx = self
            .tx
            .as_mut()
            .ok_or("the gains are read-only in this run (start it with --tune)")?;
        self.seq += 1;
        tx.push(GainChange {
            seq: self.seq,
            index,
            value,
            ramp_cycles,
            not_before: 0,
        })
        .map_err(|_| "too many changes waiting for the loop: try again".to_string())?;
        Ok(self.seq)
    }

    fn set_gain(&mut self, gain: &str, value: &Value, client: &str) -> Result<String, String> {
        if self.tx.is_none() {
            return Err("the gains are read-only in this run (start it with --tune)".into());
        }
        let diag: Diag = serde_json::from_value(value.clone())
            .map_err(|e| format!("{gain} = {value}: {e}"))
            .and_then(|d: Diag| match d {
                Diag::PerJoint(ref v) if v.len() != N => Err(format!(
                    "{gain} = {value}: allowed one value, or {N} values (one per joint)"
                )),
                d => Ok(d),
            })?;
        let acc = self
            .bounds
            .check(&self.current, &self.robot, gain, &diag)
            .map_err(|e| e.to_string())?;
        let old = gain_of(&self.current, gain);
        let seq = self.send(acc.index, acc.value, self.ramp_cycles)?;
        self.current = acc.config;
        self.pending.push(Pending {
            seq,
            gain: gain.to_string(),
            old,
            new: diag_value(&diag),
            client: client.to_string(),
        });
        Ok(format!(
            "{gain} = {value} accepted: applied at the next cycle, ramped over {} s",
            self.bounds.ramp_s
        ))
    }

    fn revert(&mut self, client: &str) -> Result<String, String> {
        if self.tx.is_none() {
            return Err("the gains are read-only in this run (start it with --tune)".into());
        }
        let start = self.start.clone();
        let mut n = 0;
        for (index, g) in self.bounds.gains.clone().iter().enumerate() {
            let (old, new) = (gain_of(&self.current, g.name), gain_of(&start, g.name));
            if old == new {
                continue;
            }
            let seq = self.send(index, g.start, self.ramp_cycles)?;
            self.pending.push(Pending {
                seq,
                gain: g.name.to_string(),
                old,
                new,
                client: format!("{client} (revert)"),
            });
            n += 1;
        }
        self.current = start;
        Ok(format!("{n} gain(s) back to their starting values"))
    }
}

/// What `--tune` needs from the run: the controller, the scenario's bounds, and how to write
/// the current set as a scenario file.
pub struct TuneContext<'a> {
    /// The controller's configuration at the start.
    pub config: &'a ControllerConfig,
    /// The scenario's `[tuning]` (checked for this law by the caller, with its location).
    pub section: &'a TuningSection,
    /// The scenario file's text with a configuration in place of the controller's.
    pub saver: Saver,
}

/// Starts the tuning of a run (`--tune`): the tuner of `ctx` on `robot` at `rate_hz`, saving
/// to `save` (`--tune-save`), shared with the live server, and the tuning ring's receiver for
/// the loop.
pub fn start_tuning<const N: usize>(
    robot: &Robot<N>,
    rate_hz: u32,
    ctx: TuneContext<'_>,
    save: Option<PathBuf>,
) -> Result<(TuningRx<N>, SharedTuner), crate::LiveError> {
    let (tx, rx) = tuning_ring::<N>(256);
    let mut t = Tuner::new(robot, ctx.config, ctx.section, rate_hz, Some(tx))
        .map_err(|e| crate::LiveError::Input(format!("[tuning]: {e}")))?;
    if let Some(p) = save {
        t = t.save_to(p, ctx.saver);
    }
    Ok((rx, Arc::new(Mutex::new(t))))
}

/// `bytes` into `path` through a temporary file beside it, renamed into place.
fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)?;
        }
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

impl<const N: usize> TuneHandler for Tuner<N> {
    fn enabled(&self) -> bool {
        self.tx.is_some()
    }

    fn parameters(&self) -> Vec<Parameter> {
        let mut out: Vec<Parameter> = crate::gain_parameters(&serde_json::to_value(&self.current).unwrap_or_default());
        if self.tx.is_some() {
            out.push(Parameter {
                name: REVERT.into(),
                value: Value::Bool(false),
            });
            out.push(Parameter {
                name: SAVE.into(),
                value: Value::Bool(false),
            });
        }
        out
    }

    fn set(&mut self, name: &str, value: &Value, client: &str) -> Result<String, String> {
        let r = match name {
            REVERT if value == &Value::Bool(true) => self.revert(client),
            SAVE if value == &Value::Bool(true) => self.save().map(|p| format!("gains saved to {}", p.display())),
            REVERT | SAVE => Ok(format!("{name}: nothing to do (set it to true)")),
            n => match n.strip_prefix("/gains/") {
                Some(gain) => self.set_gain(gain, value, client),
                None => Err(format!(
                    "{n}: not a parameter of this run (the gains are /gains/<name>)"
                )),
            },
        };
        if let Err(reason) = &r {
            if self.summary.refused.len() >= MAX_REFUSED_LOGGED {
                self.summary.refused_not_logged += 1;
                return r;
            }
            self.summary.refused.push(RefusedEntry {
                parameter: name.chars().take(128).collect(),
                value: if value.to_string().len() > 256 {
                    Value::from("(a value of more than 256 characters)")
                } else {
                    value.clone()
                },
                client: client.to_string(),
                reason: reason.chars().take(512).collect(),
            });
        }
        r
    }

    fn poll(&mut self) -> usize {
        let mut n = 0;
        while let Some(a) = self.tx.as_mut().and_then(|t| t.applied()) {
            n += 1;
            if let Some(i) = self.pending.iter().position(|p| p.seq == a.seq) {
                let p = self.pending.remove(i);
                self.summary.changes.push(GainChangeEntry {
                    t_s: a.cycle as f64 / self.rate_hz as f64,
                    cycle: a.cycle,
                    gain: p.gain,
                    old: p.old,
                    new: p.new,
                    ramp_cycles: self.ramp_cycles,
                    client: p.client,
                });
            }
        }
        n
    }

    fn save(&self) -> Result<PathBuf, String> {
        Tuner::save(self)
    }

    fn summary(&self) -> TuningSummary {
        TuningSummary {
            final_gains: serde_json::to_value(&self.current).unwrap_or_default(),
            not_applied: self.pending.len(),
            ..self.summary.clone()
        }
    }
}
