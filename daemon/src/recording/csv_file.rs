//! The CSV side: the same columns as the run CSV (`telemetry.rs`), no comment lines, so
//! pandas, PlotJuggler's CSV loader and spreadsheets read it without options.
//!
//! Rows reach the file whole: they are formatted into a buffer of whole rows, and the buffer
//! goes to the file only at a row boundary, so a crash (kill -9, power cut before fsync)
//! leaves at most a cut last row from a short write, never a half-written buffer. After a
//! failed write (ENOSPC, EIO) the file is cut back to the last whole row.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::columns::{self, Row};
use super::{RecordingError, create_new};
use crate::telemetry::TickRecord;

/// Whole rows kept before they go to the file (about 250 periods).
const CHUNK: usize = 64 << 10;

pub(super) struct CsvSink {
    path: PathBuf,
    file: File,
    /// Whole rows not yet in the file.
    pending: Vec<u8>,
    pending_rows: u64,
    /// What the file holds: bytes (header included) and rows, always whole.
    file_bytes: u64,
    file_rows: u64,
}

impl CsvSink {
    /// Creates the file and writes the header into it at once: a disk that cannot take the
    /// header refuses the start.
    pub(super) fn create(path: &Path) -> Result<Self, RecordingError> {
        let mut file = create_new(path)?;
        let mut header = Vec::new();
        {
            let mut w = csv::Writer::from_writer(&mut header);
            w.write_record(columns::names())
                .and_then(|()| w.flush().map_err(csv::Error::from))
                .map_err(|e| RecordingError::write(path, e))?;
        }
        if let Err(e) = file.write_all(&header) {
            let _ = std::fs::remove_file(path);
            return Err(RecordingError::write(path, e));
        }
        Ok(CsvSink {
            path: path.to_path_buf(),
            file,
            pending: Vec::with_capacity(CHUNK + 4096),
            pending_rows: 0,
            file_bytes: header.len() as u64,
            file_rows: 0,
        })
    }

    pub(super) fn write(&mut self, r: &TickRecord) -> Result<(), RecordingError> {
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .buffer_capacity(1024)
            .from_writer(&mut self.pending);
        w.serialize(r)
            .and_then(|()| w.flush().map_err(csv::Error::from))
            .map_err(|e| RecordingError::write(&self.path, e))?;
        drop(w);
        self.pending_rows += 1;
        if self.pending.len() >= CHUNK {
            self.flush()?;
        }
        Ok(())
    }

    /// Hands the buffered rows to the OS (no fsync). On failure the file is cut back to its
    /// last whole row; [`Self::rows_in_file`] says how many it holds.
    pub(super) fn flush(&mut self) -> Result<(), RecordingError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        if let Err(e) = self.file.write_all(&self.pending) {
            // A short write may have left part of a row: cut it (ftruncate frees space, so
            // it works on a full disk too).
            let _ = self.file.set_len(self.file_bytes);
            let _ = self.file.seek(SeekFrom::Start(self.file_bytes));
            return Err(RecordingError::write(&self.path, e));
        }
        self.file_bytes += self.pending.len() as u64;
        self.file_rows += self.pending_rows;
        self.pending.clear();
        self.pending_rows = 0;
        Ok(())
    }

    /// Rows in the file (handed to the OS).
    pub(super) fn rows_in_file(&self) -> u64 {
        self.file_rows
    }

    /// After a write error: drops what could not be written and fsyncs what is in the file
    /// (best effort: the disk has already failed once).
    pub(super) fn abandon(mut self) -> PathBuf {
        self.pending.clear();
        let _ = self.file.sync_all();
        self.path
    }

    /// Flushes and fsyncs; returns the path.
    pub(super) fn finish(mut self) -> Result<PathBuf, RecordingError> {
        self.flush()?;
        self.file
            .sync_all()
            .map_err(|source| RecordingError::Sync {
                path: self.path.clone(),
                source,
            })?;
        Ok(self.path)
    }
}

/// A CSV read back.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvRead {
    /// The complete rows, in file order.
    pub records: Vec<TickRecord>,
    /// Set when the file ended in a cut row (a crash while writing), which was skipped:
    /// says where and how much.
    pub truncated: Option<String>,
}

/// Bytes of the file's tail searched for the last row end (a row is a few hundred bytes).
const TAIL: u64 = 64 << 10;

/// Length of the file up to and including its last `\n` (the whole rows), and the file's
/// length.
fn whole_rows_len(file: &mut File) -> std::io::Result<(u64, u64)> {
    let len = file.metadata()?.len();
    let from = len.saturating_sub(TAIL);
    file.seek(SeekFrom::Start(from))?;
    let mut tail = Vec::new();
    Read::by_ref(file).take(len - from).read_to_end(&mut tail)?;
    file.seek(SeekFrom::Start(0))?;
    let whole = tail
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(from, |i| from + i as u64 + 1);
    Ok((whole, len))
}

/// Reads a recording's CSV (or a run CSV) back. The header must be exactly the recording
/// columns; every whole row must parse. A cut last row (no line end: the writer ends every
/// row with one) is skipped and reported in [`CsvRead::truncated`].
pub fn read_csv_tolerant(path: &Path) -> Result<CsvRead, RecordingError> {
    let read = |message: String| RecordingError::Read {
        path: path.to_path_buf(),
        message,
    };
    let mut file = File::open(path).map_err(|e| read(e.to_string()))?;
    let (whole, len) = whole_rows_len(&mut file).map_err(|e| read(e.to_string()))?;
    let truncated = (whole < len).then(|| {
        format!(
            "{}: the last row is incomplete ({} bytes after the last whole row, e.g. a crash \
             while recording); it was skipped",
            path.display(),
            len - whole
        )
    });
    let mut reader = csv::Reader::from_reader(file.take(whole));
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
    Ok(CsvRead { records, truncated })
}

/// As [`read_csv_tolerant`], for files that must be complete: a cut last row is an error.
pub fn read_csv(path: &Path) -> Result<Vec<TickRecord>, RecordingError> {
    let got = read_csv_tolerant(path)?;
    match got.truncated {
        Some(why) => Err(RecordingError::Read {
            path: path.to_path_buf(),
            message: why,
        }),
        None => Ok(got.records),
    }
}
