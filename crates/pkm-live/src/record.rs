//! MCAP recording of every frame (every channel at the full control rate, zstd-compressed
//! chunks), with the scenario as an attachment and the run's settings and the resolved gains
//! as metadata; and reading a recording back ([`show`]).
//!
//! The file is written as `FILE.partial` and renamed to `FILE` when complete: a `FILE` that
//! exists is a whole recording.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::channels::{schema, ChannelDef, Encoded, CHANNELS};
use crate::LiveError;

/// The run's description stored in the recording.
#[derive(Clone, Debug, Default)]
pub struct RunInfo {
    /// Scenario name.
    pub scenario: String,
    /// The scenario file's text (stored as the attachment `scenario.toml`), if known.
    pub scenario_toml: Option<String>,
    /// Controller label.
    pub controller: String,
    /// The law's configuration name.
    pub law: String,
    /// The resolved gains, as JSON (stored as metadata `gains`, one entry per gain).
    pub gains: serde_json::Value,
    /// Control rate (Hz).
    pub rate_hz: u32,
    /// Where the commands went (the plant's description).
    pub plant: String,
}

/// Writes the recording.
pub struct Recorder {
    w: mcap::Writer<BufWriter<File>>,
    ids: Vec<u16>,
    seq: u32,
    partial: PathBuf,
    path: PathBuf,
    messages: u64,
}

fn failed(path: &Path, e: impl std::fmt::Display) -> LiveError {
    LiveError::Record(format!("{}: {e}", path.display()))
}

impl Recorder {
    /// Creates `path` (as `path.partial` until [`Recorder::finish`]) with the run's description
    /// and the loop's channels ([`CHANNELS`]).
    pub fn create(path: &Path, n_joints: usize, info: &RunInfo) -> Result<Self, LiveError> {
        Self::create_with(path, &CHANNELS, n_joints, info)
    }

    /// [`Recorder::create`] with a channel set of its own (the simulator's, the plant's).
    pub fn create_with(
        path: &Path,
        channels: &[ChannelDef],
        n_joints: usize,
        info: &RunInfo,
    ) -> Result<Self, LiveError> {
        if let Some(dir) = path.parent() {
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir).map_err(|e| failed(dir, e))?;
            }
        }
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        let file = File::create(&partial).map_err(|e| failed(&partial, e))?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .create(BufWriter::new(file))
            .map_err(|e| failed(&partial, e))?;
        let mut ids = Vec::with_capacity(channels.len());
        for ch in channels {
            let s = schema(ch.id, n_joints).map(|s| s.to_string()).unwrap_or_default();
            let sid = w
                .add_schema(ch.schema_name, "jsonschema", s.as_bytes())
                .map_err(|e| failed(&partial, e))?;
            ids.push(
                w.add_channel(sid, ch.topic, "json", &BTreeMap::new())
                    .map_err(|e| failed(&partial, e))?,
            );
        }
        let mut run = BTreeMap::new();
        run.insert("scenario".to_string(), info.scenario.clone());
        run.insert("controller".to_string(), info.controller.clone());
        run.insert("law".to_string(), info.law.clone());
        run.insert("rate_hz".to_string(), info.rate_hz.to_string());
        run.insert("plant".to_string(), info.plant.clone());
        run.insert("joints".to_string(), n_joints.to_string());
        run.insert("pkm_version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        w.write_metadata(&mcap::records::Metadata {
            name: "run".to_string(),
            metadata: run,
        })
        .map_err(|e| failed(&partial, e))?;
        let mut gains = BTreeMap::new();
        if let Some(obj) = info.gains.as_object() {
            for (k, v) in obj {
                gains.insert(k.clone(), v.to_string());
            }
        }
        w.write_metadata(&mcap::records::Metadata {
            name: "gains".to_string(),
            metadata: gains,
        })
        .map_err(|e| failed(&partial, e))?;
        if let Some(text) = &info.scenario_toml {
            w.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: "scenario.toml".to_string(),
                media_type: "application/toml".to_string(),
                data: Cow::Borrowed(text.as_bytes()),
            })
            .map_err(|e| failed(&partial, e))?;
        }
        Ok(Self {
            w,
            ids,
            seq: 0,
            partial,
            path: path.to_path_buf(),
            messages: 0,
        })
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the messages of one frame.
    pub fn write(&mut self, e: &Encoded) -> Result<(), LiveError> {
        for (id, payload) in self.ids.iter().zip(e.payloads.iter()) {
            self.w
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: *id,
                        sequence: self.seq,
                        log_time: e.log_time_ns,
                        publish_time: e.log_time_ns,
                    },
                    payload,
                )
                .map_err(|err| failed(&self.partial, err))?;
            self.messages += 1;
        }
        self.seq = self.seq.wrapping_add(1);
        Ok(())
    }

    /// The gain changes of the run: one message per change on `/pkm/tuning` at the log time
    /// of the cycle its ramp started (the entry as JSON), and the metadata `tuning` (the ramp,
    /// the bounds, the refused requests, the gains at the end).
    pub fn write_tuning(&mut self, s: &crate::TuningSummary) -> Result<(), LiveError> {
        let schema = serde_json::json!({
            "type": "object",
            "properties": {
                "t_s": { "type": "number" }, "cycle": { "type": "integer" },
                "gain": { "type": "string" }, "old": {}, "new": {},
                "ramp_cycles": { "type": "integer" }, "client": { "type": "string" },
            },
        })
        .to_string();
        if !s.changes.is_empty() {
            let sid = self
                .w
                .add_schema("pkm.GainChange", "jsonschema", schema.as_bytes())
                .map_err(|e| failed(&self.partial, e))?;
            let ch = self
                .w
                .add_channel(sid, "/pkm/tuning", "json", &BTreeMap::new())
                .map_err(|e| failed(&self.partial, e))?;
            for (seq, c) in s.changes.iter().enumerate() {
                let payload = serde_json::to_vec(c).map_err(|e| failed(&self.partial, e))?;
                let t = (c.t_s * 1e9).round() as u64;
                self.w
                    .write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: ch,
                            sequence: seq as u32,
                            log_time: t,
                            publish_time: t,
                        },
                        &payload,
                    )
                    .map_err(|e| failed(&self.partial, e))?;
                self.messages += 1;
            }
        }
        let mut meta = BTreeMap::new();
        meta.insert("enabled".to_string(), s.enabled.to_string());
        meta.insert("ramp_s".to_string(), s.ramp_s.to_string());
        meta.insert("bounds".to_string(), s.bounds.to_string());
        meta.insert("changes".to_string(), s.changes.len().to_string());
        meta.insert(
            "refused".to_string(),
            serde_json::to_string(&s.refused).unwrap_or_default(),
        );
        meta.insert("final_gains".to_string(), s.final_gains.to_string());
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: "tuning".to_string(),
                metadata: meta,
            })
            .map_err(|e| failed(&self.partial, e))
    }

    /// Completes the file and renames it into place; returns the messages written.
    pub fn finish(mut self) -> Result<u64, LiveError> {
        self.w.finish().map_err(|e| failed(&self.partial, e))?;
        drop(self.w);
        std::fs::rename(&self.partial, &self.path).map_err(|e| failed(&self.path, e))?;
        Ok(self.messages)
    }
}

/// One channel of a recording, as [`show`] reads it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ChannelSummary {
    /// Topic.
    pub topic: String,
    /// Message encoding.
    pub encoding: String,
    /// Messages.
    pub messages: u64,
}

/// What a recording holds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RecordingSummary {
    /// The file.
    pub path: String,
    /// Its size (bytes).
    pub bytes: u64,
    /// The channels, by topic.
    pub channels: Vec<ChannelSummary>,
    /// Messages in all.
    pub messages: u64,
    /// First and last log time (s), if any message.
    pub span_s: Option<(f64, f64)>,
    /// Attachment names.
    pub attachments: Vec<String>,
    /// Metadata records: name → entries.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

impl std::fmt::Display for RecordingSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}: {} bytes, {} messages", self.path, self.bytes, self.messages)?;
        match self.span_s {
            Some((a, b)) => writeln!(f, "time span: {a:.6} s to {b:.6} s ({:.6} s)", b - a)?,
            None => writeln!(f, "time span: n/a (no message)")?,
        }
        writeln!(f, "channels:")?;
        for c in &self.channels {
            writeln!(f, "  {:<18} {:>10} messages ({})", c.topic, c.messages, c.encoding)?;
        }
        if let Some(run) = self.metadata.get("run") {
            let get = |k: &str| run.get(k).map(String::as_str).unwrap_or("n/a");
            writeln!(
                f,
                "run: scenario {}, controller {} ({}), {} Hz, plant {}",
                get("scenario"),
                get("controller"),
                get("law"),
                get("rate_hz"),
                get("plant")
            )?;
        }
        if let Some(g) = self.metadata.get("gains") {
            let list: Vec<String> = g.iter().map(|(k, v)| format!("{k} = {v}")).collect();
            writeln!(
                f,
                "gains: {}",
                if list.is_empty() { "n/a".into() } else { list.join(", ") }
            )?;
        }
        if let Some(t) = self.metadata.get("tuning") {
            let get = |k: &str| t.get(k).map(String::as_str).unwrap_or("n/a");
            writeln!(
                f,
                "tuning: {} change(s) on /pkm/tuning (ramp {} s, tunable: {})",
                get("changes"),
                get("ramp_s"),
                if get("enabled") == "true" { "yes" } else { "no" }
            )?;
        }
        let att = if self.attachments.is_empty() {
            "none".to_string()
        } else {
            self.attachments.join(", ")
        };
        writeln!(f, "attachments: {att}")
    }
}

fn bad(path: &Path, e: impl std::fmt::Display) -> LiveError {
    LiveError::Input(format!("{}: not a readable MCAP recording: {e}", path.display()))
}

/// The longest record of a summary section [`show`] reads (64 MiB).
const MAX_SUMMARY_RECORD: usize = 64 << 20;

/// Reads the summary of the recording at `path` (channels, message counts, time span,
/// attachments, metadata): the footer at the file's end, the summary section it points at and
/// the metadata records, nothing else (the messages are neither read nor decompressed, so the
/// time and memory do not grow with the recording).
pub fn show(path: &Path) -> Result<RecordingSummary, LiveError> {
    use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::io::{Read, Seek, SeekFrom};
    let open_error = |e: std::io::Error| LiveError::Input(format!("{}: {e}", path.display()));
    let mut file = std::fs::File::open(path).map_err(open_error)?;
    let bytes = file.metadata().map_err(open_error)?.len();
    // the footer at the end points at the summary section: only those records are read (a
    // record longer than MAX_SUMMARY_RECORD is refused, not allocated)
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(bytes)
            .with_record_length_limit(MAX_SUMMARY_RECORD),
    );
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| bad(path, e))? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n)).map_err(|e| bad(path, e))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(|e| bad(path, e))?;
                reader.notify_seeked(pos);
            }
        }
    }
    let summary = reader
        .finish()
        .ok_or_else(|| bad(path, "no summary section (an incomplete file?)"))?;
    // each metadata record, where its index says
    let mut read_metadata = |idx: &mcap::records::MetadataIndex| -> Result<mcap::records::Metadata, LiveError> {
        if idx.length > MAX_SUMMARY_RECORD as u64 || idx.offset.saturating_add(idx.length) > bytes {
            return Err(bad(
                path,
                format!("metadata `{}` out of the file or too large", idx.name),
            ));
        }
        let mut buf = vec![0u8; idx.length as usize];
        file.seek(SeekFrom::Start(idx.offset)).map_err(|e| bad(path, e))?;
        file.read_exact(&mut buf).map_err(|e| bad(path, e))?;
        match mcap::read::LinearReader::sans_magic(&buf).next() {
            Some(Ok(mcap::records::Record::Metadata(m))) => Ok(m),
            Some(Err(e)) => Err(bad(path, e)),
            _ => Err(bad(path, format!("metadata `{}`: not a metadata record", idx.name))),
        }
    };
    let stats = summary
        .stats
        .as_ref()
        .ok_or_else(|| bad(path, "no statistics record"))?;
    let mut channels: Vec<ChannelSummary> = summary
        .channels
        .iter()
        .map(|(id, ch)| ChannelSummary {
            topic: ch.topic.clone(),
            encoding: ch.message_encoding.clone(),
            messages: stats.channel_message_counts.get(id).copied().unwrap_or(0),
        })
        .collect();
    channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    let mut metadata = BTreeMap::new();
    for idx in &summary.metadata_indexes {
        let m = read_metadata(idx)?;
        metadata.insert(m.name, m.metadata);
    }
    let attachments = summary.attachment_indexes.iter().map(|a| a.name.clone()).collect();
    Ok(RecordingSummary {
        path: path.display().to_string(),
        bytes,
        channels,
        messages: stats.message_count,
        span_s: (stats.message_count > 0).then_some((
            stats.message_start_time as f64 * 1e-9,
            stats.message_end_time as f64 * 1e-9,
        )),
        attachments,
        metadata,
    })
}

/// Every message of `topic` in the recording at `path`, in log-time order: (log time in ns,
/// the JSON payload).
pub fn messages(path: &Path, topic: &str) -> Result<Vec<(u64, serde_json::Value)>, LiveError> {
    let buf = std::fs::read(path).map_err(|e| LiveError::Input(format!("{}: {e}", path.display())))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&buf).map_err(|e| bad(path, e))? {
        let m = m.map_err(|e| bad(path, e))?;
        if m.channel.topic == topic {
            let v = serde_json::from_slice(&m.data).map_err(|e| bad(path, e))?;
            out.push((m.log_time, v));
        }
    }
    out.sort_by_key(|(t, _)| *t);
    Ok(out)
}
