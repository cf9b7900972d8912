//! A blocking client of the control protocol (ehactl and the tests use it).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::protocol::{self, ErrorBody, OperatorCommand};

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("cannot connect to {path}: {source}; is `ehad serve` running?")]
    Connect {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("connection to {path}: {message}")]
    Io { path: String, message: String },
    #[error("connection to {path}: {message}")]
    Protocol { path: String, message: String },
    /// The daemon answered with an error.
    #[error("{0}")]
    Refused(ErrorBody),
    /// Whoever serves the socket is not a user the daemon runs as: its answers mean nothing.
    #[error(
        "{path} is served by uid {uid}, not by root or the service user ({allowed}): not \
         trusting it (is the socket in a directory other users can write?)"
    )]
    Untrusted {
        path: String,
        uid: u32,
        allowed: String,
    },
}

/// The uid of the process that serves a connected Unix socket (SO_PEERCRED).
pub fn server_uid(stream: &UnixStream) -> std::io::Result<u32> {
    use std::os::fd::AsRawFd;
    let mut cred = libc::ucred {
        pid: 0,
        uid: 0,
        gid: 0,
    };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: `cred` is valid for `len` bytes; the kernel writes at most that.
    let rc = unsafe {
        libc::getsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&mut cred as *mut libc::ucred).cast(),
            &mut len,
        )
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(cred.uid)
}

/// One connection to the daemon.
#[derive(Debug)]
pub struct Client {
    path: PathBuf,
    writer: UnixStream,
    reader: BufReader<UnixStream>,
    next_id: u64,
}

impl Client {
    /// Connects; `timeout` bounds every read and write (a daemon that stops answering).
    pub fn connect(path: &Path, timeout: Option<Duration>) -> Result<Client, ClientError> {
        let connect_err = |source| ClientError::Connect {
            path: path.display().to_string(),
            source,
        };
        let stream = UnixStream::connect(path).map_err(connect_err)?;
        stream.set_read_timeout(timeout).map_err(connect_err)?;
        stream.set_write_timeout(timeout).map_err(connect_err)?;
        let reader = BufReader::new(stream.try_clone().map_err(connect_err)?);
        Ok(Client {
            path: path.to_path_buf(),
            writer: stream,
            reader,
            next_id: 1,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Refuses the connection unless the server runs as one of `allowed` (checked before
    /// anything is sent, so that a fake server learns nothing and is believed in nothing).
    pub fn require_server(&self, allowed: &[u32]) -> Result<u32, ClientError> {
        let path = self.path.display().to_string();
        let uid = server_uid(&self.writer).map_err(|e| ClientError::Io {
            path: path.clone(),
            message: format!("cannot read the server's credentials: {e}"),
        })?;
        if allowed.contains(&uid) {
            return Ok(uid);
        }
        let allowed: Vec<String> = allowed.iter().map(|u| format!("uid {u}")).collect();
        Err(ClientError::Untrusted {
            path,
            uid,
            allowed: allowed.join(", "),
        })
    }

    fn io(&self, what: &str, e: std::io::Error) -> ClientError {
        let message = match e.kind() {
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => {
                format!("no answer from the daemon ({what} timed out)")
            }
            _ => format!("{what} failed: {e}"),
        };
        ClientError::Io {
            path: self.path.display().to_string(),
            message,
        }
    }

    /// Sends a request; returns its id.
    pub fn send(&mut self, command: &OperatorCommand) -> Result<u64, ClientError> {
        let id = self.next_id;
        self.next_id += 1;
        let line = protocol::request_line(Some(id), command);
        if let Err(e) = self.writer.write_all(line.as_bytes()) {
            return Err(self.refusal_before(e));
        }
        Ok(id)
    }

    /// A write the server closed on: it may have said why first (`busy`); that beats
    /// "Broken pipe".
    fn refusal_before(&mut self, e: std::io::Error) -> ClientError {
        let closed = matches!(
            e.kind(),
            std::io::ErrorKind::BrokenPipe | std::io::ErrorKind::ConnectionReset
        );
        if closed
            && let Ok(Some(line)) = self.read_line()
            && let Ok(reply) = protocol::parse_reply(line.trim_end())
            && let Err(body) = reply.result
        {
            return ClientError::Refused(body);
        }
        self.io("sending the request", e)
    }

    /// Sends raw bytes (tests of the server's handling of bad input).
    pub fn send_raw(&mut self, bytes: &[u8]) -> Result<(), ClientError> {
        self.writer
            .write_all(bytes)
            .map_err(|e| self.io("sending", e))
    }

    /// Closes the sending half: the daemon answers what it has and then closes.
    pub fn finish_sending(&mut self) -> Result<(), ClientError> {
        self.writer
            .shutdown(std::net::Shutdown::Write)
            .map_err(|e| self.io("closing", e))
    }

    /// Reads the next reply line; `None` when the daemon closed the connection.
    pub fn read_line(&mut self) -> Result<Option<String>, ClientError> {
        let mut line = String::new();
        let n = self
            .reader
            .read_line(&mut line)
            .map_err(|e| self.io("reading the reply", e))?;
        if n == 0 {
            return Ok(None);
        }
        Ok(Some(line))
    }

    /// Reads the next reply; the daemon's error becomes [`ClientError::Refused`].
    pub fn read_reply(&mut self) -> Result<(Option<u64>, serde_json::Value), ClientError> {
        let path = self.path.display().to_string();
        let proto = |message: String| ClientError::Protocol {
            path: path.clone(),
            message,
        };
        let Some(line) = self.read_line()? else {
            return Err(proto("the daemon closed the connection".into()));
        };
        let reply = protocol::parse_reply(line.trim_end()).map_err(proto)?;
        match reply.result {
            Ok(v) => Ok((reply.id, v)),
            Err(e) => Err(ClientError::Refused(e)),
        }
    }

    /// One request, one reply.
    pub fn call(&mut self, command: &OperatorCommand) -> Result<serde_json::Value, ClientError> {
        let id = self.send(command)?;
        let (got, value) = self.read_reply()?;
        if got.is_some_and(|g| g != id) {
            return Err(ClientError::Protocol {
                path: self.path.display().to_string(),
                message: format!("reply for request {got:?}, expected {id}"),
            });
        }
        Ok(value)
    }

    /// A typed call.
    pub fn call_as<T: serde::de::DeserializeOwned>(
        &mut self,
        command: &OperatorCommand,
    ) -> Result<T, ClientError> {
        let value = self.call(command)?;
        serde_json::from_value(value).map_err(|e| ClientError::Protocol {
            path: self.path.display().to_string(),
            message: format!("cannot read the `{}` reply: {e}", command.name()),
        })
    }
}
