//! Logging through `tracing`: to journald when the process runs under systemd, to the
//! terminal (stderr) otherwise.
//!
//! Under systemd means: stderr is the journal stream systemd set up (`JOURNAL_STREAM` holds
//! the device and inode of stderr's stream socket, see systemd.exec(5)), or the process is
//! a unit's (`INVOCATION_ID` set, e.g. with `StandardError=null`). Then events go straight to
//! the journal socket with their level as the journal priority and their fields as journal
//! fields (`journalctl -u ehad -p warning`, `journalctl -o verbose`), instead of as text lines
//! on stderr. If the journal socket does not answer, the terminal is used after all.
//!
//! The level: `RUST_LOG` when set (any `EnvFilter` directive, e.g. `info,eha_daemon=debug`),
//! else `default_level`. Nothing here may be called from the loop thread.

use std::ffi::OsStr;
use std::os::unix::fs::MetadataExt;

use tracing_subscriber::EnvFilter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// Where log events go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogTarget {
    /// Structured entries on the journal socket, with the level as journal priority.
    Journald,
    /// Text lines on stderr.
    Terminal,
}

/// Why logging could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LoggingError {
    /// The default level given by the caller is not a level nor valid `EnvFilter`
    /// directives.
    #[error(
        "log level {value:?} ({source}): expected a level (error, warn, info, debug, trace) or EnvFilter directives"
    )]
    BadLevel {
        /// The refused level.
        value: String,
        /// Why `EnvFilter` refused it.
        source: tracing_subscriber::filter::ParseError,
    },
    /// `RUST_LOG` is set but is not valid `EnvFilter` directives.
    #[error("`RUST_LOG` = {value:?} ({source}): expected a level or EnvFilter directives")]
    BadRustLog {
        /// The value of `RUST_LOG`.
        value: String,
        /// Why `EnvFilter` refused it.
        source: tracing_subscriber::filter::ParseError,
    },
    /// Another global `tracing` subscriber was installed first.
    #[error("a global logger is already installed")]
    AlreadySet,
}

/// True when `journal_stream` ("DEV:INODE", as systemd writes it) names the stream that
/// `stderr_dev`/`stderr_ino` identify.
pub fn journal_stream_matches(journal_stream: &OsStr, stderr_dev: u64, stderr_ino: u64) -> bool {
    let Some((dev, ino)) = journal_stream.to_str().and_then(|s| s.split_once(':')) else {
        return false;
    };
    dev.parse() == Ok(stderr_dev) && ino.parse() == Ok(stderr_ino)
}

/// Whether this process runs as a systemd unit whose logs belong in the journal.
pub fn under_systemd() -> bool {
    if let Some(stream) = std::env::var_os("JOURNAL_STREAM") {
        // /proc/self/fd/2 follows to the socket inode; its metadata is stderr's fstat.
        if let Ok(meta) = std::fs::metadata("/proc/self/fd/2")
            && journal_stream_matches(&stream, meta.dev(), meta.ino())
        {
            return true;
        }
    }
    std::env::var_os("INVOCATION_ID").is_some_and(|v| !v.is_empty())
}

fn filter(default_level: &str) -> Result<EnvFilter, LoggingError> {
    match std::env::var("RUST_LOG") {
        Ok(value) if !value.trim().is_empty() => {
            EnvFilter::try_new(&value).map_err(|source| LoggingError::BadRustLog { value, source })
        }
        _ => EnvFilter::try_new(default_level).map_err(|source| LoggingError::BadLevel {
            value: default_level.to_string(),
            source,
        }),
    }
}

/// Installs the global subscriber; returns where events go.
pub fn init(default_level: &str) -> Result<LogTarget, LoggingError> {
    let filter = filter(default_level)?;
    if under_systemd() {
        match tracing_journald::layer() {
            Ok(journald) => {
                tracing_subscriber::registry()
                    .with(filter)
                    .with(journald)
                    .try_init()
                    .map_err(|_| LoggingError::AlreadySet)?;
                return Ok(LogTarget::Journald);
            }
            Err(e) => {
                init_terminal(filter)?;
                tracing::warn!("journald does not answer ({e}); logging to stderr");
                return Ok(LogTarget::Terminal);
            }
        }
    }
    init_terminal(filter)?;
    Ok(LogTarget::Terminal)
}

fn init_terminal(filter: EnvFilter) -> Result<(), LoggingError> {
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init()
        .map_err(|_| LoggingError::AlreadySet)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn journal_stream_must_name_stderrs_device_and_inode() {
        assert!(journal_stream_matches(OsStr::new("8:12345"), 8, 12345));
        assert!(!journal_stream_matches(OsStr::new("8:12345"), 8, 12346));
        assert!(!journal_stream_matches(OsStr::new("9:12345"), 8, 12345));
        assert!(!journal_stream_matches(OsStr::new("garbage"), 8, 12345));
        assert!(!journal_stream_matches(OsStr::new(""), 0, 0));
    }

    #[test]
    fn bad_levels_are_named() {
        // RUST_LOG is not set by cargo test; a directive that does not parse names itself.
        if std::env::var_os("RUST_LOG").is_none() {
            let e = filter("info=[[").unwrap_err().to_string();
            assert!(e.contains("info=[["), "{e}");
            assert!(filter("debug").is_ok());
        }
    }

    /// `init` in a child process (this test binary again): without systemd's variables, and
    /// with `INVOCATION_ID` as a unit has it (journald then if its socket answers here).
    #[test]
    fn init_picks_journald_only_under_systemd() {
        const CHILD: &str = "EHA_LOGGING_TEST_CHILD";
        if let Some(mode) = std::env::var_os(CHILD) {
            let target = init("info").unwrap();
            let journal = tracing_journald::layer().is_ok();
            let expected = if mode == "unit" && journal {
                LogTarget::Journald
            } else {
                LogTarget::Terminal
            };
            assert_eq!(target, expected);
            assert!(matches!(init("info"), Err(LoggingError::AlreadySet)));
            return;
        }
        for (mode, invocation) in [("plain", None), ("unit", Some("0123456789abcdef"))] {
            let mut cmd = std::process::Command::new(std::env::current_exe().unwrap());
            cmd.args([
                "--exact",
                "logging::tests::init_picks_journald_only_under_systemd",
                "--quiet",
            ])
            .env(CHILD, mode)
            .env_remove("JOURNAL_STREAM")
            .env_remove("RUST_LOG")
            .stdout(std::process::Stdio::null());
            match invocation {
                Some(id) => cmd.env("INVOCATION_ID", id),
                None => cmd.env_remove("INVOCATION_ID"),
            };
            assert!(cmd.status().unwrap().success(), "mode {mode}");
        }
    }
}
