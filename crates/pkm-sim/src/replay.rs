//! 3D replays: one self-contained `replay.html` per scenario, to open from the file system in
//! any current browser, with no network and no server.
//!
//! * [`MotionTrack`]: what a run recorded for display, at [`DISPLAY_RATE_HZ`] — the time, the
//!   desired pose `X_d`, the true pose (simulation only), the pose from the forward model of
//!   the measured joints (what the metrics use), the measured joints `q` and the applied
//!   torques. [`crate::run::Prepared::run`] fills one per controller ([`RunResult::motion`]).
//! * [`scene_geometry`]: the scene built from the robot description (actuator pivots and axes,
//!   rear-arm and forearm lengths, plate parts, screw, working box), never from a drawing of
//!   one robot: Veloce, Delta and a user's TOML robot take the same path.
//! * [`replay_html`] / [`write_replay`]: the page for any robot and any set of recorded
//!   motions (the real-time runner's reports can call it with its own tracks);
//!   `crate::output::write_scenario_replay` writes a scenario's `replay.html` from its report.
//! * [`read_embedded`]: the inverse of the writer, for tests and tools.
//!
//! ## What the page holds
//!
//! A small HTML shell; the scene and the runs' metadata as JSON in a
//! `<script type="application/json">` (every `<`, `>` and `&` written as a `\u` escape, so no
//! label or scenario name can close the element or inject markup; the page inserts them as
//! text, never as markup); the samples as base64 of a compact binary in a second script
//! element; and the viewer ([`VIEWER_JS`]: three.js plus the viewer's own code, bundled and
//! minified from `web/replay/`, MIT licence notice kept).
//!
//! The binary: every signal is a block of `cols × frames` little-endian `f32` values stored
//! column by column, each column's bytes split into four byte planes (all first bytes, then
//! all second bytes, …), and the whole compressed with zlib (the browser inflates it with its
//! built-in `DecompressionStream`). Splitting the planes groups the slowly varying sign and
//! exponent bytes, which is what makes smooth signals compress. Time and `X_d` are stored
//! once per page (every run of a scenario follows the same reference table); each run adds
//! its measured pose, true pose, joints and torques. A 100 s `paper-s1` run with its 7
//! controllers gives a page of 2.0 MB, 0.63 MB of which is the viewer (`docs/replay.md` has
//! the measurement).
//!
//! ```no_run
//! use pkm_model::{Robot, RobotDescription, Vector};
//! use pkm_sim::replay::{write_replay, JointSource, MotionTrack, ReplayMeta, ReplayRun};
//!
//! let robot = Robot::<4>::new(RobotDescription::veloce()).unwrap();
//! let mut track = MotionTrack::new(&robot, JointSource::Measured, 100);
//! for k in 0..100 {
//!     let x = robot.home;
//!     let q = robot.ik(&x).unwrap();
//!     track.push(k as f64 * 0.01, &x, None, &x, &q, &Vector::<4>::zeros());
//! }
//! let runs = [ReplayRun::new("standing still", "none", &track)];
//! let meta = ReplayMeta { title: "demo", description: "", source: "example" };
//! write_replay(std::path::Path::new("replay.html"), &meta, &robot.description, &runs).unwrap();
//! ```
//!
//! [`RunResult::motion`]: crate::run::RunResult::motion

use std::io::{Read, Write};
use std::path::Path;

use base64::Engine as _;
use pkm_model::{ModelError, RobotDescription};
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::metrics::Metrics;
pub use crate::motion::{JointSource, MotionTrack};
pub use crate::scenario::ReplayFormat;
use crate::scene::scene_of;
pub use crate::scene::{scene_geometry, SceneDisplay, SceneGeometry, SceneLeg, ScenePlate};

/// Rate at which runs record their motion for display (Hz).
pub const DISPLAY_RATE_HZ: f64 = 100.0;

/// The viewer: three.js and the replay viewer, bundled and minified from `web/replay/` (see
/// `docs/replay.md` to rebuild it). Building pkm needs no JavaScript tools.
pub const VIEWER_JS: &str = include_str!("../assets/replay.min.js");

/// three.js's licence (MIT), shipped beside the bundled viewer.
pub const THREE_LICENSE: &str = include_str!("../assets/three.LICENSE");

/// Format version of the embedded data.
pub const FORMAT_VERSION: u32 = 1;

/// A replay could not be built, written or read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// The robot description is not valid.
    #[error("replay robot: {0}")]
    Robot(#[from] ModelError),
    /// There is nothing to show.
    #[error("a replay needs at least one run")]
    NoRuns,
    /// A run was recorded on another robot than the one of the replay.
    #[error("run `{label}`: recorded on robot `{track}`, the replay shows `{robot}`")]
    OtherRobot {
        /// Run label.
        label: String,
        /// Robot of the track.
        track: String,
        /// Robot of the replay.
        robot: String,
    },
    /// A run's time or reference differs from the replay's common time grid.
    #[error("run `{label}`, frame {frame}: {what} differs from the other runs ({value} vs {expected}); the runs of one replay share the time grid and the reference")]
    Grid {
        /// Run label.
        label: String,
        /// Frame index.
        frame: usize,
        /// `t` or `X_d`.
        what: &'static str,
        /// The run's value.
        value: f64,
        /// The value of the longest run.
        expected: f64,
    },
    /// The file could not be written.
    #[error("{path}: {message}")]
    Io {
        /// Path.
        path: String,
        /// Message.
        message: String,
    },
    /// An embedded replay could not be decoded.
    #[error("replay data: {0}")]
    Decode(String),
}

/// What a page says about where it comes from.
#[derive(Clone, Copy, Debug)]
pub struct ReplayMeta<'a> {
    /// Title (the scenario name).
    pub title: &'a str,
    /// One-line description.
    pub description: &'a str,
    /// Provenance line (program, version, scenario hash, rate…).
    pub source: &'a str,
}

/// One run of a replay.
#[derive(Clone, Debug)]
pub struct ReplayRun<'a> {
    /// Label (the controller's name in the scenario).
    pub label: &'a str,
    /// Law name.
    pub law: &'a str,
    /// How the run ended, in words (`completed`, `diverged at t = … s: …`).
    pub outcome: String,
    /// Whether the run completed.
    pub completed: bool,
    /// Its metrics, shown in the legend.
    pub metrics: Option<&'a Metrics>,
    /// The recorded motion.
    pub motion: &'a MotionTrack,
}

impl<'a> ReplayRun<'a> {
    /// A completed run without metrics.
    pub fn new(label: &'a str, law: &'a str, motion: &'a MotionTrack) -> Self {
        Self {
            label,
            law,
            outcome: "completed".into(),
            completed: true,
            metrics: None,
            motion,
        }
    }
}

/// The metadata JSON of a page (what the viewer reads first).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayHeader {
    /// `"pkm-replay"`.
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub version: u32,
    /// Title.
    pub title: String,
    /// Description.
    pub description: String,
    /// Provenance.
    pub source: String,
    /// The scene.
    pub scene: SceneGeometry,
    /// Frames of the common time grid (the longest run).
    pub frames: usize,
    /// Display rate (Hz), from the time grid.
    pub rate_hz: f64,
    /// The runs.
    pub runs: Vec<RunHeader>,
    /// How the binary is encoded.
    pub encoding: String,
    /// The binary's blocks.
    pub blocks: Vec<Block>,
    /// Decompressed size of the binary (bytes).
    pub raw_bytes: usize,
}

/// One run in the header.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunHeader {
    /// Label.
    pub label: String,
    /// Law.
    pub law: String,
    /// Outcome in words.
    pub outcome: String,
    /// Completed?
    pub completed: bool,
    /// Frames recorded (fewer than the grid's if the run stopped early).
    pub frames: usize,
    /// Which joints the `q` block holds.
    pub joints: JointSource,
    /// Whether the `x_true` block holds values (else NaN).
    pub has_true_pose: bool,
    /// Metrics.
    pub metrics: Option<Metrics>,
    /// The run's colour, `#rrggbb` (`plots::run_color` of its place: as in its figures).
    #[serde(default)]
    pub color: String,
}

/// One signal in the binary: `cols × frames` f32, column by column, byte planes split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Block {
    /// `t`, `x_desired` (shared) or `x_measured`, `x_true`, `q`, `torque` (per run).
    pub name: String,
    /// Run index, or `None` for a shared block.
    pub run: Option<usize>,
    /// Columns.
    pub cols: usize,
    /// Frames.
    pub frames: usize,
    /// Byte offset in the decompressed binary.
    pub offset: usize,
}

const ENCODING: &str = "f32le-columns-byteplanes-zlib-base64";

struct Encoder {
    raw: Vec<u8>,
    blocks: Vec<Block>,
}

impl Encoder {
    /// Adds a block from flat row-major samples (`cols` per frame).
    fn block(&mut self, name: &str, run: Option<usize>, cols: usize, rows: &[f64]) {
        let frames = rows.len() / cols;
        self.blocks.push(Block {
            name: name.into(),
            run,
            cols,
            frames,
            offset: self.raw.len(),
        });
        for c in 0..cols {
            let col: Vec<[u8; 4]> = (0..frames).map(|k| (rows[k * cols + c] as f32).to_le_bytes()).collect();
            for plane in 0..4 {
                self.raw.extend(col.iter().map(|b| b[plane]));
            }
        }
    }
}

fn escape_html(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// JSON text safe inside a `<script>` element: `<`, `>`, `&` and the two JavaScript line
/// separators as `\u` escapes (they can only occur inside JSON strings, where the escape
/// means the same character).
fn escape_script_json(json: &str) -> String {
    let mut o = String::with_capacity(json.len());
    for c in json.chars() {
        match c {
            '<' => o.push_str("\\u003c"),
            '>' => o.push_str("\\u003e"),
            '&' => o.push_str("\\u0026"),
            '\u{2028}' => o.push_str("\\u2028"),
            '\u{2029}' => o.push_str("\\u2029"),
            c => o.push(c),
        }
    }
    o
}

/// JavaScript source safe inside a `<script>` element: a `</script` or `<!--` in it (which
/// could only be inside a string or a regular expression, where `<\/` and `<\!` mean the
/// same) is broken up.
fn escape_script_js(js: &str) -> String {
    let lower = js.to_ascii_lowercase();
    if !lower.contains("</script") && !js.contains("<!--") {
        return js.to_string();
    }
    let mut o = String::with_capacity(js.len() + 16);
    let bytes = js.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        if lower.as_bytes()[i..].starts_with(b"</script") {
            o.push_str("<\\/");
            i += 2;
        } else if bytes[i..].starts_with(b"<!--") {
            o.push_str("<\\!--");
            i += 4;
        } else {
            let ch = js[i..].chars().next().expect("in bounds");
            o.push(ch);
            i += ch.len_utf8();
        }
    }
    o
}

/// Builds the page.
pub fn replay_html(meta: &ReplayMeta, robot: &RobotDescription, runs: &[ReplayRun]) -> Result<String, ReplayError> {
    let scene = scene_of(robot)?;
    let n = scene.dof;
    let longest = runs.iter().max_by_key(|r| r.motion.len()).ok_or(ReplayError::NoRuns)?;
    for r in runs {
        if r.motion.robot() != robot || r.motion.dof() != n {
            return Err(ReplayError::OtherRobot {
                label: r.label.into(),
                track: r.motion.robot().name.clone(),
                robot: robot.name.clone(),
            });
        }
        let grid = |what: &'static str, a: &[f64], b: &[f64]| -> Result<(), ReplayError> {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                let tol = 1e-9 * (1.0 + y.abs());
                if !((x - y).abs() <= tol || (x.is_nan() && y.is_nan())) {
                    let cols = if what == "t" { 1 } else { n };
                    return Err(ReplayError::Grid {
                        label: r.label.into(),
                        frame: i / cols,
                        what,
                        value: *x,
                        expected: *y,
                    });
                }
            }
            Ok(())
        };
        grid("t", r.motion.t(), longest.motion.t())?;
        grid("X_d", r.motion.x_desired(), longest.motion.x_desired())?;
    }
    let frames = longest.motion.len();
    let t = longest.motion.t();
    let rate_hz = if frames > 1 && t[frames - 1] > t[0] {
        (frames - 1) as f64 / (t[frames - 1] - t[0])
    } else {
        DISPLAY_RATE_HZ
    };
    let mut enc = Encoder {
        raw: Vec::new(),
        blocks: Vec::new(),
    };
    enc.block("t", None, 1, t);
    enc.block("x_desired", None, n, longest.motion.x_desired());
    for (i, r) in runs.iter().enumerate() {
        let m = r.motion;
        enc.block("x_measured", Some(i), n, m.x_measured());
        enc.block("x_true", Some(i), n, m.x_true());
        enc.block("q", Some(i), n, m.q());
        enc.block("torque", Some(i), n, m.torque());
    }
    let mut z = flate2::write::ZlibEncoder::new(Vec::with_capacity(enc.raw.len() / 3), flate2::Compression::default());
    // compressing into memory cannot fail
    z.write_all(&enc.raw).expect("in-memory compression");
    let packed = z.finish().expect("in-memory compression");
    let header = ReplayHeader {
        format: "pkm-replay".into(),
        version: FORMAT_VERSION,
        title: meta.title.into(),
        description: meta.description.into(),
        source: meta.source.into(),
        scene,
        frames,
        rate_hz,
        runs: runs
            .iter()
            .enumerate()
            .map(|(i, r)| RunHeader {
                label: r.label.into(),
                law: r.law.into(),
                outcome: r.outcome.clone(),
                completed: r.completed,
                frames: r.motion.len(),
                joints: r.motion.joints(),
                has_true_pose: r.motion.has_true_pose(),
                metrics: r.metrics.cloned(),
                color: crate::palette::run_color_hex(i),
            })
            .collect(),
        encoding: ENCODING.into(),
        blocks: enc.blocks,
        raw_bytes: enc.raw.len(),
    };
    let json = serde_json::to_string(&header).map_err(|e| ReplayError::Decode(e.to_string()))?;
    let b64 = base64::engine::general_purpose::STANDARD.encode(&packed);
    Ok(html_page(&PageParts {
        kind: "replay",
        noun: "replay",
        title: meta.title,
        header_json: &json,
        data_base64: Some(&b64),
        script: VIEWER_JS,
    }))
}

/// The parts of one of pkm's pages (the replay, the live page).
pub(crate) struct PageParts<'a> {
    /// `replay` or `live`: the element ids `pkm-KIND`, `pkm-KIND-header`, `pkm-KIND-data`.
    pub(crate) kind: &'a str,
    /// What the page's own words call it (`replay`, `live page`).
    pub(crate) noun: &'a str,
    pub(crate) title: &'a str,
    pub(crate) header_json: &'a str,
    pub(crate) data_base64: Option<&'a str>,
    /// The bundled script (three.js and the page's code).
    pub(crate) script: &'a str,
}

/// One self-contained HTML page: the header (JSON) and data in script elements, then the
/// bundled script, everything escaped for where it goes.
pub(crate) fn html_page(p: &PageParts) -> String {
    let kind = p.kind;
    let data_len = p.data_base64.map_or(0, str::len);
    let mut html = String::with_capacity(data_len + p.script.len() + p.header_json.len() + 4096);
    html.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    html.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    html.push_str(&format!(
        "<meta name=\"generator\" content=\"pkm {}\">\n<title>{} — pkm {kind}</title>\n</head>\n<body>\n",
        env!("CARGO_PKG_VERSION"),
        escape_html(p.title)
    ));
    let noun = p.noun;
    html.push_str(&format!(
        "<noscript>This {noun} is drawn by JavaScript: enable it to see the robot.</noscript>\n"
    ));
    html.push_str(&format!("<div id=\"pkm-{kind}\">Loading the {noun}…</div>\n"));
    html.push_str(&format!("<script type=\"application/json\" id=\"pkm-{kind}-header\">"));
    html.push_str(&escape_script_json(p.header_json));
    html.push_str("</script>\n");
    if let Some(b64) = p.data_base64 {
        html.push_str(&format!(
            "<script type=\"application/octet-stream\" id=\"pkm-{kind}-data\">"
        ));
        html.push_str(b64);
        html.push_str("</script>\n");
    }
    html.push_str("<!-- The viewer bundles three.js (https://threejs.org), MIT License, Copyright © 2010-2026 three.js authors. -->\n<script>");
    html.push_str(&escape_script_js(p.script));
    html.push_str("</script>\n</body>\n</html>\n");
    html
}

/// Writes the page to `path` atomically (temporary file, then rename); returns its size in
/// bytes.
pub fn write_replay(
    path: &Path,
    meta: &ReplayMeta,
    robot: &RobotDescription,
    runs: &[ReplayRun],
) -> Result<u64, ReplayError> {
    let html = replay_html(meta, robot, runs)?;
    crate::files::write_atomic(path, html.as_bytes()).map_err(|e| match e {
        SimError::Write { mut failures, .. } if !failures.is_empty() => {
            let (path, message) = failures.remove(0);
            ReplayError::Io { path, message }
        }
        other => ReplayError::Io {
            path: path.display().to_string(),
            message: other.to_string(),
        },
    })?;
    Ok(html.len() as u64)
}

/// A decoded page (see [`read_embedded`]).
#[derive(Clone, Debug)]
pub struct EmbeddedReplay {
    /// The header JSON.
    pub header: ReplayHeader,
    /// The blocks' values, in the header's order, row-major (`cols` per frame).
    pub values: Vec<Vec<f32>>,
}

impl EmbeddedReplay {
    /// The values of a block (`run` = `None` for `t` and `x_desired`), row-major.
    pub fn block(&self, name: &str, run: Option<usize>) -> Option<&[f32]> {
        self.header
            .blocks
            .iter()
            .position(|b| b.name == name && b.run == run)
            .map(|i| self.values[i].as_slice())
    }
}

fn between<'h>(html: &'h str, open: &str) -> Result<&'h str, ReplayError> {
    let start = html
        .find(open)
        .ok_or_else(|| ReplayError::Decode(format!("no `{open}` element")))?
        + open.len();
    let end = html[start..]
        .find("</script>")
        .ok_or_else(|| ReplayError::Decode(format!("`{open}` element not closed")))?;
    Ok(&html[start..start + end])
}

/// Decodes the data of a page written by [`replay_html`].
pub fn read_embedded(html: &str) -> Result<EmbeddedReplay, ReplayError> {
    let dec = |e: &dyn std::fmt::Display| ReplayError::Decode(e.to_string());
    let json = between(html, "<script type=\"application/json\" id=\"pkm-replay-header\">")?;
    let header: ReplayHeader = serde_json::from_str(json).map_err(|e| dec(&e))?;
    if header.encoding != ENCODING {
        return Err(ReplayError::Decode(format!("unknown encoding `{}`", header.encoding)));
    }
    let b64 = between(
        html,
        "<script type=\"application/octet-stream\" id=\"pkm-replay-data\">",
    )?;
    let packed = base64::engine::general_purpose::STANDARD
        .decode(b64.trim())
        .map_err(|e| dec(&e))?;
    let mut raw = Vec::with_capacity(header.raw_bytes);
    flate2::read::ZlibDecoder::new(packed.as_slice())
        .read_to_end(&mut raw)
        .map_err(|e| dec(&e))?;
    if raw.len() != header.raw_bytes {
        return Err(ReplayError::Decode(format!(
            "{} bytes decompressed, the header says {}",
            raw.len(),
            header.raw_bytes
        )));
    }
    let mut values = Vec::with_capacity(header.blocks.len());
    for b in &header.blocks {
        let len = b.cols * b.frames;
        let bytes = raw
            .get(b.offset..b.offset + 4 * len)
            .ok_or_else(|| ReplayError::Decode(format!("block {} of run {:?} out of bounds", b.name, b.run)))?;
        let mut v = vec![0f32; len];
        for c in 0..b.cols {
            let col = &bytes[4 * c * b.frames..4 * (c + 1) * b.frames];
            for k in 0..b.frames {
                let w = [col[k], col[b.frames + k], col[2 * b.frames + k], col[3 * b.frames + k]];
                v[k * b.cols + c] = f32::from_le_bytes(w);
            }
        }
        values.push(v);
    }
    Ok(EmbeddedReplay { header, values })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn script_content_cannot_close_its_element() {
        assert_eq!(escape_script_js("s='</script>'"), "s='<\\/script>'");
        assert_eq!(escape_script_js("é</SCRIPT x<!--y"), "é<\\/SCRIPT x<\\!--y");
        assert_eq!(escape_script_js("a < b && c"), "a < b && c");
        assert_eq!(
            escape_script_json(r#"{"a":"</script><b>&"}"#),
            r#"{"a":"\u003c/script\u003e\u003cb\u003e\u0026"}"#
        );
        let parsed: serde_json::Value = serde_json::from_str(&escape_script_json("{\"a\":\"<x>\u{2028}\"}")).unwrap();
        assert_eq!(parsed["a"], "<x>\u{2028}");
        assert_eq!(
            escape_html("<a href=\"x\">&'"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
    }
}
