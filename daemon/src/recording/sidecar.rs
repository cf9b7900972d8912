//! The sidecar `<name>.meta.json`: what a reader of the CSV needs besides the numbers.
//! Written when the recording starts (so a crash still leaves it, marked incomplete) and
//! replaced atomically (temporary file, fsync, rename) when it finishes.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::columns::{COLUMNS, Kind};
use super::{RecordingError, RecordingMeta, create_new};

/// Version of the sidecar layout.
pub const SIDECAR_VERSION: u32 = 1;

/// One column of the CSV as the sidecar describes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Column {
    /// The header name in the CSV, e.g. `x_true`.
    pub name: String,
    /// "integer", "number" or "bool".
    pub kind: String,
    /// What the column means, with its unit.
    pub description: String,
}

/// The sidecar's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    /// Always `eha-recording`: what kind of file this is.
    pub format: String,
    /// [`SIDECAR_VERSION`] of the writer.
    pub version: u32,
    /// File name of the CSV, next to the sidecar.
    pub csv: String,
    /// File name of the MCAP copy, when one is written.
    pub mcap: Option<String>,
    /// What was recorded: the run's settings (flattened into the top level).
    #[serde(flatten)]
    pub meta: RecordingMeta,
    /// The CSV's columns, in file order.
    pub columns: Vec<Column>,
    /// False until the recording was finished (flushed and fsynced).
    pub complete: bool,
    /// Records in the file.
    pub records: u64,
    /// Period index of the first record; `None`: no records.
    pub first_tick: Option<u64>,
    /// Period index of the last record; `None`: no records.
    pub last_tick: Option<u64>,
    /// Ticks between the first and the last record that are not in the file (ring overflow).
    pub missing_ticks: u64,
    /// Why the recording stopped early (a write error), when it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Records the writer took but could not put in the file (after a write error).
    #[serde(default)]
    pub lost: u64,
}

impl Sidecar {
    pub(super) fn new(csv: &Path, mcap: Option<&Path>, meta: &RecordingMeta) -> Self {
        let name = |p: &Path| {
            p.file_name()
                .map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into())
        };
        Sidecar {
            format: "eha-recording".into(),
            version: SIDECAR_VERSION,
            csv: name(csv),
            mcap: mcap.map(name),
            meta: meta.clone(),
            columns: COLUMNS
                .iter()
                .map(|&(name, kind, description)| Column {
                    name: name.into(),
                    kind: match kind {
                        Kind::Integer => "integer",
                        Kind::Number => "number",
                        Kind::Bool => "bool",
                    }
                    .into(),
                    description: description.into(),
                })
                .collect(),
            complete: false,
            records: 0,
            first_tick: None,
            last_tick: None,
            missing_ticks: 0,
            error: None,
            lost: 0,
        }
    }

    fn bytes(&self) -> Vec<u8> {
        let mut v = serde_json::to_vec_pretty(self).unwrap_or_default();
        v.push(b'\n');
        v
    }

    /// First version: must not exist yet. Removed again if it cannot be written whole, so a
    /// refused start leaves no empty sidecar.
    pub(super) fn create(&self, path: &Path) -> Result<(), RecordingError> {
        let mut f = create_new(path)?;
        let written = f.write_all(&self.bytes()).and_then(|()| f.sync_all());
        written.map_err(|source| {
            let _ = std::fs::remove_file(path);
            RecordingError::Sync {
                path: path.to_path_buf(),
                source,
            }
        })
    }

    /// Final version, replacing the first atomically. The temporary file is created like
    /// every recording file (O_EXCL, no symlink followed); one left by a crash is removed
    /// first (unlink never follows a symlink either).
    pub(super) fn replace(&self, path: &Path) -> Result<(), RecordingError> {
        let mut tmp = PathBuf::from(path);
        tmp.as_mut_os_string().push(".tmp");
        let sync = |p: &Path, source| RecordingError::Sync {
            path: p.to_path_buf(),
            source,
        };
        match std::fs::remove_file(&tmp) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(sync(&tmp, e)),
            _ => {}
        }
        let mut f = create_new(&tmp)?;
        let written = f
            .write_all(&self.bytes())
            .and_then(|()| f.sync_all())
            .and_then(|()| std::fs::rename(&tmp, path));
        written.map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            sync(path, e)
        })
    }

    /// Reads a sidecar back.
    pub fn read(path: &Path) -> Result<Sidecar, RecordingError> {
        let read = |message: String| RecordingError::Read {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| read(e.to_string()))?;
        serde_json::from_str(&text).map_err(|e| read(e.to_string()))
    }
}
