//! Reading the files a request names (reference CSVs, gains files): only beneath the
//! directories the configuration allows, only regular files (no FIFO, device or /proc entry),
//! at most `max_file_bytes`, and on a thread of its own that the request waits for at most
//! `file_timeout_ms`, so that a file that never ends (or never opens) costs the request its
//! answer, not the daemon a worker or a lock. Errors name the file and the problem, never
//! what the file holds.

use std::fs::File;
use std::io::Read;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, mpsc};
use std::time::Duration;

use super::api::Refusal;

/// Loads that may be stuck at once (each holds a thread until its file answers); more are
/// refused until one ends.
const MAX_LOADS_IN_FLIGHT: usize = 4;

/// Where a kind of file may come from, and how much of it is read how long.
#[derive(Debug, Clone)]
pub struct FilePolicy {
    /// The request field that names the file (`gains`, `reference.path`).
    pub field: &'static str,
    /// The configuration key listing the directories (for the error text).
    pub key: &'static str,
    pub dirs: Vec<PathBuf>,
    pub max_bytes: u64,
    pub timeout: Duration,
    in_flight: Arc<AtomicUsize>,
}

impl FilePolicy {
    pub fn new(
        field: &'static str,
        key: &'static str,
        dirs: &[String],
        max_bytes: u64,
        timeout: Duration,
    ) -> Self {
        FilePolicy {
            field,
            key,
            dirs: dirs.iter().map(PathBuf::from).collect(),
            max_bytes,
            timeout,
            in_flight: Arc::new(AtomicUsize::new(0)),
        }
    }

    fn bad(&self, path: &Path, expected: impl Into<String>) -> Refusal {
        Refusal::BadRequest {
            field: self.field.into(),
            value: format!("{:?}", path.display().to_string()),
            expected: expected.into(),
        }
    }

    fn allowed(&self) -> String {
        if self.dirs.is_empty() {
            format!("(none: `[control] {}` is empty)", self.key)
        } else {
            let dirs: Vec<String> = self.dirs.iter().map(|d| d.display().to_string()).collect();
            dirs.join(", ")
        }
    }

    /// Reads `path` under this policy. `contained`: it must lie beneath one of the dirs
    /// (false only for the files the daemon was started with, which its administrator chose).
    pub fn read(&self, path: &Path, contained: bool) -> Result<Vec<u8>, Refusal> {
        if !path.is_absolute() {
            return Err(self.bad(path, "an absolute path"));
        }
        if contained {
            self.check_dirs(path)?;
        }
        if self.in_flight.fetch_add(1, Ordering::AcqRel) >= MAX_LOADS_IN_FLIGHT {
            self.in_flight.fetch_sub(1, Ordering::AcqRel);
            return Err(Refusal::Failed(format!(
                "{MAX_LOADS_IN_FLIGHT} file reads are still waiting for their files; try again later"
            )));
        }
        let (tx, rx) = mpsc::channel();
        let job = {
            let (policy, path) = (self.clone(), path.to_path_buf());
            move || {
                let r = policy.read_now(&path, contained);
                policy.in_flight.fetch_sub(1, Ordering::AcqRel);
                let _ = tx.send(r);
            }
        };
        if let Err(e) = std::thread::Builder::new()
            .name("eha-file".into())
            .spawn(job)
        {
            self.in_flight.fetch_sub(1, Ordering::AcqRel);
            return Err(Refusal::Failed(format!("cannot start a file reader: {e}")));
        }
        match rx.recv_timeout(self.timeout) {
            Ok(r) => r,
            Err(_) => Err(self.bad(
                path,
                format!(
                    "a file that can be read within {} ms ([control] file_timeout_ms); gave up",
                    self.timeout.as_millis()
                ),
            )),
        }
    }

    /// Lexically beneath one of the dirs, without `.`/`..` tricks.
    fn check_dirs(&self, path: &Path) -> Result<(), Refusal> {
        let plain = path
            .components()
            .all(|c| matches!(c, Component::RootDir | Component::Normal(_)));
        if !plain {
            return Err(self.bad(path, "a path without `.` or `..` components"));
        }
        if !self.dirs.iter().any(|d| path.starts_with(d) && path != d) {
            return Err(self.bad(
                path,
                format!(
                    "a file beneath one of the directories `[control] {}` allows: {}",
                    self.key,
                    self.allowed()
                ),
            ));
        }
        Ok(())
    }

    fn read_now(&self, path: &Path, contained: bool) -> Result<Vec<u8>, Refusal> {
        let io = |what: &str, e: std::io::Error| self.bad(path, format!("{what} ({e})"));
        // Symlinks resolved; the result must still be beneath a configured directory.
        let real = std::fs::canonicalize(path).map_err(|e| io("an existing file", e))?;
        if contained {
            let inside = self
                .dirs
                .iter()
                .any(|d| std::fs::canonicalize(d).is_ok_and(|d| real.starts_with(&d) && real != d));
            if !inside {
                return Err(self.bad(
                    path,
                    format!(
                        "a file that stays beneath {} (it resolves to {})",
                        self.allowed(),
                        real.display()
                    ),
                ));
            }
        }
        // Non-blocking: opening a FIFO must not wait for a writer. No following of a symlink
        // swapped in since the check.
        let file = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK | libc::O_NOFOLLOW | libc::O_NOCTTY)
            .open(&real)
            .map_err(|e| io("a readable file", e))?;
        let meta = file.metadata().map_err(|e| io("a readable file", e))?;
        let ft = meta.file_type();
        if !ft.is_file() {
            let kind = if ft.is_fifo() {
                "a FIFO"
            } else if ft.is_char_device() || ft.is_block_device() {
                "a device"
            } else if ft.is_dir() {
                "a directory"
            } else if ft.is_socket() {
                "a socket"
            } else {
                "not a regular file"
            };
            return Err(self.bad(path, format!("a regular file, not {kind}")));
        }
        if contained && !self.fd_inside(&file) {
            return Err(self.bad(path, "a file that stays where it was checked"));
        }
        if meta.len() > self.max_bytes {
            return Err(self.too_big(path));
        }
        let mut bytes = Vec::new();
        file.take(self.max_bytes + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| io("a readable file", e))?;
        if bytes.len() as u64 > self.max_bytes {
            return Err(self.too_big(path));
        }
        Ok(bytes)
    }

    fn too_big(&self, path: &Path) -> Refusal {
        self.bad(
            path,
            format!(
                "a file of at most {} bytes ([control] max_file_bytes)",
                self.max_bytes
            ),
        )
    }

    /// Where the open file really is (a directory swapped for a symlink between the check and
    /// the open shows here). Without /proc the check before the open stands alone.
    fn fd_inside(&self, file: &File) -> bool {
        use std::os::fd::AsRawFd;
        let Ok(at) = std::fs::read_link(format!("/proc/self/fd/{}", file.as_raw_fd())) else {
            return true;
        };
        self.dirs
            .iter()
            .any(|d| std::fs::canonicalize(d).is_ok_and(|d| at.starts_with(&d)))
    }
}

/// Text of a file read for a request; not UTF-8 is a refusal that names only the file.
pub fn text(policy: &FilePolicy, path: &Path, bytes: Vec<u8>) -> Result<String, Refusal> {
    String::from_utf8(bytes).map_err(|e| {
        policy.bad(
            path,
            format!(
                "a UTF-8 text file (byte {} is not UTF-8)",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(dir: &Path) -> FilePolicy {
        FilePolicy::new(
            "gains",
            "gains_dirs",
            &[dir.display().to_string()],
            64,
            Duration::from_secs(5),
        )
    }

    fn refusal(r: Result<Vec<u8>, Refusal>) -> String {
        match r {
            Err(Refusal::BadRequest {
                field, expected, ..
            }) => {
                assert_eq!(field, "gains");
                expected
            }
            other => panic!("not a bad request: {other:?}"),
        }
    }

    #[test]
    fn only_regular_files_beneath_the_dirs_are_read() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("gains");
        std::fs::create_dir(&dir).unwrap();
        let p = policy(&dir);
        std::fs::write(dir.join("ok.toml"), "x = 1").unwrap();
        assert_eq!(p.read(&dir.join("ok.toml"), true).unwrap(), b"x = 1");
        // A symlink inside that stays inside is fine.
        std::os::unix::fs::symlink(dir.join("ok.toml"), dir.join("alias.toml")).unwrap();
        assert_eq!(p.read(&dir.join("alias.toml"), true).unwrap(), b"x = 1");

        let outside = root.path().join("secret");
        std::fs::write(&outside, "root:x:0:0").unwrap();
        assert!(refusal(p.read(&outside, true)).contains("beneath one of the directories"));
        std::os::unix::fs::symlink(&outside, dir.join("link.toml")).unwrap();
        let e = refusal(p.read(&dir.join("link.toml"), true));
        assert!(e.contains("stays beneath") && !e.contains("root:x"), "{e}");
        let e = refusal(p.read(&dir.join("../secret"), true));
        assert!(e.contains("`..`"), "{e}");
        assert!(refusal(p.read(Path::new("gains/ok.toml"), true)).contains("absolute"));

        let fifo = dir.join("f.toml");
        let c = std::ffi::CString::new(fifo.display().to_string()).unwrap();
        // SAFETY: a valid C string.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        assert!(refusal(p.read(&fifo, true)).contains("not a FIFO"));
        std::fs::write(dir.join("big.toml"), [b'x'; 65]).unwrap();
        assert!(refusal(p.read(&dir.join("big.toml"), true)).contains("at most 64 bytes"));
        // A file outside the dirs is fine for the daemon's own start-up files.
        assert_eq!(p.read(&outside, false).unwrap(), b"root:x:0:0");
        assert!(refusal(p.read(Path::new("/dev/zero"), false)).contains("device"));
    }
}
