//! The CSV side: the same columns as the run CSV (`telemetry.rs`), no comment lines, so
//! pandas, PlotJuggler's CSV loader and spreadsheets read it without options.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::columns::{self, Row};
use super::{RecordingError, create_new};
use crate::telemetry::TickRecord;

pub(super) struct CsvSink {
    path: PathBuf,
    writer: csv::Writer<BufWriter<File>>,
}

impl CsvSink {
    pub(super) fn create(path: &Path) -> Result<Self, RecordingError> {
        let file = create_new(path)?;
        Ok(CsvSink {
            path: path.to_path_buf(),
            writer: csv::Writer::from_writer(BufWriter::with_capacity(256 << 10, file)),
        })
    }

    pub(super) fn write(&mut self, r: &TickRecord) -> Result<(), RecordingError> {
        self.writer
            .serialize(r)
            .map_err(|e| RecordingError::write(&self.path, e))
    }

    /// Hands the buffered rows to the OS (no fsync).
    pub(super) fn flush(&mut self) -> Result<(), RecordingError> {
        self.writer.flush().map_err(|source| RecordingError::Sync {
            path: self.path.clone(),
            source,
        })
    }

    /// Flushes and fsyncs; returns the path.
    pub(super) fn finish(mut self) -> Result<PathBuf, RecordingError> {
        self.flush()?;
        let sync = |source| RecordingError::Sync {
            path: self.path.clone(),
            source,
        };
        let buffered = self.writer.into_inner().map_err(|e| sync(e.into_error()))?;
        let file = buffered.into_inner().map_err(|e| sync(e.into_error()))?;
        file.sync_all().map_err(sync)?;
        Ok(self.path)
    }
}

/// Reads a recording's CSV (or a run CSV) back. The header must be exactly the recording
/// columns; every row must parse.
pub fn read_csv(path: &Path) -> Result<Vec<TickRecord>, RecordingError> {
    let read = |message: String| RecordingError::Read {
        path: path.to_path_buf(),
        message,
    };
    let mut reader = csv::Reader::from_path(path).map_err(|e| read(e.to_string()))?;
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| read(e.to_string()))?
        .iter()
        .map(str::to_string)
        .collect();
    let expected: Vec<&str> = columns::names().collect();
    if header != expected {
        return Err(RecordingError::Format {
            path: path.to_path_buf(),
            message: format!(
                "header is [{}], expected [{}]",
                header.join(","),
                expected.join(",")
            ),
        });
    }
    let mut records = Vec::new();
    for row in reader.deserialize::<Row>() {
        let row = row.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            read(format!("line {line}: {e}"))
        })?;
        records.push(TickRecord::from(row));
    }
    Ok(records)
}
