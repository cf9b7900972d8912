//! The MCAP side: one channel of JSON messages with a JSON schema (encodings `json` and
//! `jsonschema`, which Foxglove and PlotJuggler decode without plugins), uncompressed
//! chunks (the workspace builds `mcap` without zstd/lz4), and the recording's metadata in
//! a Metadata record.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};

use super::columns::{self, Row};
use super::{METADATA_NAME, RecordingError, RecordingMeta, SCHEMA_NAME, TOPIC, create_new};
use crate::telemetry::TickRecord;

/// An MCAP error with its I/O cause spelled out (the mcap crate's text alone hides whether
/// the disk was full).
fn mcap_error(path: &Path, e: mcap::McapError) -> RecordingError {
    match &e {
        mcap::McapError::Io(io) => RecordingError::write(path, format!("{e}: {io}")),
        _ => RecordingError::write(path, e),
    }
}

pub(super) struct McapSink {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channel: u16,
    sequence: u32,
    /// Time of the first record [s]; log_time counts from it.
    t0: Option<f64>,
    /// Reused for every message: no allocation per record once it has grown.
    buf: Vec<u8>,
}

/// The Metadata record (string map) of a recording.
pub(super) fn metadata_map(meta: &RecordingMeta) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert(
        "controllers".into(),
        serde_json::to_string(&meta.controllers).unwrap_or_default(),
    );
    m.insert("period_s".into(), meta.period_s.to_string());
    m.insert("tool_version".into(), meta.tool_version.clone());
    m.insert(
        "wall_clock_start_unix_ns".into(),
        meta.wall_clock_start_unix_ns.to_string(),
    );
    m.insert(
        "log_time".into(),
        "ns since the recording's first record (its t), not wall clock".into(),
    );
    m.insert("config_toml".into(), meta.config_toml.clone());
    m
}

impl McapSink {
    pub(super) fn create(path: &Path, meta: &RecordingMeta) -> Result<Self, RecordingError> {
        let file = create_new(path)?;
        let err = |e: mcap::McapError| mcap_error(path, e);
        let options = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(format!("eha {} (mcap-rs)", meta.tool_version));
        let mut writer = options
            .create(BufWriter::with_capacity(256 << 10, file))
            .map_err(err)?;
        let schema = serde_json::to_vec(&columns::json_schema())
            .map_err(|e| RecordingError::write(path, e))?;
        let schema_id = writer
            .add_schema(SCHEMA_NAME, "jsonschema", &schema)
            .map_err(err)?;
        let mut channel_meta = BTreeMap::new();
        channel_meta.insert("period_s".to_string(), meta.period_s.to_string());
        let channel = writer
            .add_channel(schema_id, TOPIC, "json", &channel_meta)
            .map_err(err)?;
        writer
            .write_metadata(&Metadata {
                name: METADATA_NAME.into(),
                metadata: metadata_map(meta),
            })
            .map_err(err)?;
        Ok(McapSink {
            path: path.to_path_buf(),
            writer,
            channel,
            sequence: 0,
            t0: None,
            buf: Vec::with_capacity(1024),
        })
    }

    pub(super) fn write(&mut self, r: &TickRecord) -> Result<(), RecordingError> {
        let t0 = *self.t0.get_or_insert(r.t);
        // Rounded, and clamped at 0: a clock that ran backwards must not wrap to 2^64.
        let log_time = ((r.t - t0) * 1e9).round().max(0.0) as u64;
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, r)
            .map_err(|e| RecordingError::write(&self.path, e))?;
        let header = MessageHeader {
            channel_id: self.channel,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| mcap_error(&self.path, e))
    }

    /// Closes the current chunk and hands it to the OS: a crash after this loses nothing
    /// before it (`mcap recover` rebuilds the missing summary).
    pub(super) fn flush(&mut self) -> Result<(), RecordingError> {
        self.writer.flush().map_err(|e| mcap_error(&self.path, e))
    }

    /// Writes the summary and footer, flushes and fsyncs; returns the path.
    pub(super) fn finish(mut self) -> Result<PathBuf, RecordingError> {
        self.writer
            .finish()
            .map_err(|e| mcap_error(&self.path, e))?;
        let sync = |source| RecordingError::Sync {
            path: self.path.clone(),
            source,
        };
        let file = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| sync(e.into_error()))?;
        file.sync_all().map_err(sync)?;
        Ok(self.path)
    }
}

/// A recording's MCAP read back with the mcap crate's reader.
#[derive(Debug)]
pub struct McapRecording {
    /// The decoded tick records, in file order.
    pub records: Vec<TickRecord>,
    /// log_time of every message [ns], in file order.
    pub log_times: Vec<u64>,
    /// The `eha.recording` Metadata record.
    pub metadata: BTreeMap<String, String>,
}

/// Reads the messages of the recording topic (and the metadata) from an MCAP file.
pub fn read_mcap(path: &Path) -> Result<McapRecording, RecordingError> {
    let read = |message: String| RecordingError::Read {
        path: path.to_path_buf(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| read(e.to_string()))?;
    let mut out = McapRecording {
        records: Vec::new(),
        log_times: Vec::new(),
        metadata: BTreeMap::new(),
    };
    for message in mcap::MessageStream::new(&bytes).map_err(|e| read(e.to_string()))? {
        let message = message.map_err(|e| read(e.to_string()))?;
        if message.channel.topic != TOPIC {
            continue;
        }
        if message.channel.message_encoding != "json" {
            return Err(RecordingError::Format {
                path: path.to_path_buf(),
                message: format!(
                    "topic {TOPIC} has message encoding {:?}, expected \"json\"",
                    message.channel.message_encoding
                ),
            });
        }
        let row: Row = serde_json::from_slice(&message.data)
            .map_err(|e| read(format!("message {} of {TOPIC}: {e}", message.sequence)))?;
        out.records.push(row.into());
        out.log_times.push(message.log_time);
    }
    if let Some(summary) = mcap::Summary::read(&bytes).map_err(|e| read(e.to_string()))? {
        for index in &summary.metadata_indexes {
            if index.name == METADATA_NAME {
                let m = mcap::read::metadata(&bytes, index).map_err(|e| read(e.to_string()))?;
                out.metadata = m.metadata;
            }
        }
    }
    Ok(out)
}
