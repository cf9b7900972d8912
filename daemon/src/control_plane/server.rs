//! The socket server: a current-thread tokio runtime on its own thread. Every connection is
//! its own task; calls into the service run on tokio's blocking pool, so a slow call
//! (building a controller from a gains file) holds up only the connection that made it,
//! except the reads and the safe requests (`status`, `estop`, `disarm`, ...), which have
//! threads of their own ([`super::lanes`]) so that a full pool cannot hold them up. The
//! loop thread is never involved: the service answers from its lock-free status board.
//! Connections are limited per role and uid ([`super::limits`]) and closed when idle.

use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncRead, AsyncWrite, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::watch;

use super::access::{self, Peer, Policy, Role};
use super::lanes::Lane;
use super::limits::{Holder, Slots};
use super::protocol::{
    self, Done, ErrorBody, EstopDone, Hello, OperatorCommand, RecordStarted, ReplyErrorKind,
    parse_request,
};
use crate::service::api::{PROTOCOL_VERSION, ServiceApi};

/// A request line must be completed this long after its first byte (a client that sends half
/// a line and stops is disconnected).
pub const LINE_TIMEOUT: Duration = Duration::from_secs(10);
/// A reply line must be taken by the client within this time.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(10);
pub use super::limits::MAX_CONNECTIONS;
/// Threads calling into the service at once.
const MAX_BLOCKING_THREADS: usize = 8;

/// Why the control plane could not start.
#[derive(Debug, thiserror::Error)]
pub enum ControlPlaneError {
    #[error("cannot create the socket directory {path}: {source}")]
    Dir {
        path: String,
        #[source]
        source: io::Error,
    },
    #[error("another daemon is listening on {path}")]
    InUse { path: String },
    #[error("{path} exists and is not a socket: refusing to replace it")]
    NotSocket { path: String },
    #[error("cannot remove the stale socket {path}: {source}")]
    Stale {
        path: String,
        #[source]
        source: io::Error,
    },
    #[error("cannot listen on {path}: {source}")]
    Bind {
        path: String,
        #[source]
        source: io::Error,
    },
    #[error("cannot start the control-plane thread: {0}")]
    Runtime(#[source] io::Error),
}

/// The running control plane. Dropping it stops it, like [`ControlPlane::shutdown`].
#[derive(Debug)]
pub struct ControlPlane {
    path: PathBuf,
    /// Device and inode of the socket file we bound, so that stop removes only ours.
    ident: (u64, u64),
    policy: Policy,
    stop: watch::Sender<bool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ControlPlane {
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The groups as resolved at start.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// Stops accepting, closes every connection and removes the socket file.
    pub fn shutdown(mut self) {
        self.stop_now();
    }

    fn stop_now(&mut self) {
        let _ = self.stop.send(true);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        remove_ours(&self.path, self.ident);
    }
}

impl Drop for ControlPlane {
    fn drop(&mut self) {
        self.stop_now();
    }
}

/// Binds `cfg.socket` and serves the protocol (see [`protocol`]) until shutdown: [`bind`]
/// then [`BoundSocket::serve`].
pub fn serve(
    api: Arc<dyn ServiceApi>,
    cfg: &eha_config::ControlConfig,
) -> Result<ControlPlane, ControlPlaneError> {
    bind(cfg)?.serve(api)
}

/// A bound control socket not served yet. `ehad serve` binds before it starts the loop, so
/// that a second daemon fails before it touches the rig; clients that connect meanwhile wait
/// in the listen backlog. Dropping it unserved removes the socket file.
#[derive(Debug)]
pub struct BoundSocket {
    listener: Option<std::os::unix::net::UnixListener>,
    path: PathBuf,
    ident: (u64, u64),
    policy: Policy,
    max_request: usize,
    line_timeout: Duration,
    idle_timeout: Duration,
}

/// Binds `cfg.socket`. A stale socket file (nobody listening) is replaced; a live one, or a
/// file that is not a socket, is refused. The socket is made connectable by every local user
/// (mode 0666): access is decided per request from the peer's kernel credentials, so that a
/// client outside the groups gets a refusal naming the group it needs rather than EACCES.
/// Restrict who can reach it with the mode of its directory.
pub fn bind(cfg: &eha_config::ControlConfig) -> Result<BoundSocket, ControlPlaneError> {
    let path = PathBuf::from(&cfg.socket);
    let listener = bind_path(&path)?;
    let shown = path.display().to_string();
    let bind_err = |source| ControlPlaneError::Bind {
        path: shown.clone(),
        source,
    };
    let meta = std::fs::symlink_metadata(&path).map_err(bind_err)?;
    let bound = BoundSocket {
        listener: Some(listener),
        path: path.clone(),
        ident: (meta.dev(), meta.ino()),
        policy: Policy::from_config(cfg),
        max_request: cfg.max_request_bytes,
        line_timeout: LINE_TIMEOUT,
        idle_timeout: Duration::from_secs(cfg.idle_timeout_s),
    };
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o666)).map_err(bind_err)?;
    Ok(bound)
}

/// Removes the socket file at `path` if it is still the one we bound.
fn remove_ours(path: &Path, ident: (u64, u64)) {
    if let Ok(meta) = std::fs::symlink_metadata(path)
        && (meta.dev(), meta.ino()) == ident
    {
        let _ = std::fs::remove_file(path);
    }
}

impl Drop for BoundSocket {
    fn drop(&mut self) {
        if self.listener.is_some() {
            remove_ours(&self.path, self.ident);
        }
    }
}

impl BoundSocket {
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A shorter [`LINE_TIMEOUT`], so that tests need not wait for the real one.
    #[cfg(test)]
    pub(crate) fn with_line_timeout(mut self, t: Duration) -> Self {
        self.line_timeout = t;
        self
    }

    /// Starts serving `api` on its own thread.
    pub fn serve(mut self, api: Arc<dyn ServiceApi>) -> Result<ControlPlane, ControlPlaneError> {
        let policy = self.policy.clone();
        for (what, group) in [("operator", &policy.operator), ("viewer", &policy.viewer)] {
            if group.gid.is_none() {
                tracing::warn!(
                    "control plane: the {what} group {} does not exist on this host; only root has that role",
                    group.configured
                );
            }
        }
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .max_blocking_threads(MAX_BLOCKING_THREADS)
            .thread_name("eha-control-plane")
            .build()
            .map_err(ControlPlaneError::Runtime)?;
        let (stop_tx, stop_rx) = watch::channel(false);
        let ctx = Arc::new(Ctx {
            api,
            policy: policy.clone(),
            max_request: self.max_request,
            line_timeout: self.line_timeout,
            idle_timeout: self.idle_timeout,
            slots: Mutex::new(Slots::default()),
            // SAFETY: geteuid has no preconditions.
            own_uid: unsafe { libc::geteuid() },
            reads: Lane::spawn("eha-control-read").map_err(ControlPlaneError::Runtime)?,
            safe: Lane::spawn("eha-control-safe").map_err(ControlPlaneError::Runtime)?,
        });
        let Some(listener) = self.listener.take() else {
            unreachable!("a BoundSocket is served at most once (serve takes it by value)");
        };
        let thread = std::thread::Builder::new()
            .name("eha-control".into())
            .spawn(move || {
                runtime.block_on(accept_loop(listener, ctx, stop_rx));
                // Calls still running in the service get a moment; connections are dropped.
                runtime.shutdown_timeout(Duration::from_secs(2));
            });
        let thread = match thread {
            Ok(t) => t,
            Err(e) => {
                remove_ours(&self.path, self.ident);
                return Err(ControlPlaneError::Runtime(e));
            }
        };
        tracing::info!(
            "control plane listening on {} (operator group {}, viewer group {})",
            self.path.display(),
            policy.operator.configured,
            policy.viewer.configured
        );
        Ok(ControlPlane {
            path: self.path.clone(),
            ident: self.ident,
            policy,
            stop: stop_tx,
            thread: Some(thread),
        })
    }
}

fn bind_path(path: &Path) -> Result<std::os::unix::net::UnixListener, ControlPlaneError> {
    let shown = path.display().to_string();
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|source| ControlPlaneError::Dir {
            path: dir.display().to_string(),
            source,
        })?;
    }
    match std::fs::symlink_metadata(path) {
        Ok(meta) if !meta.file_type().is_socket() => {
            return Err(ControlPlaneError::NotSocket { path: shown });
        }
        Ok(_) => match std::os::unix::net::UnixStream::connect(path) {
            Ok(_) => return Err(ControlPlaneError::InUse { path: shown }),
            // Nobody answers: a socket left by a daemon that did not stop cleanly.
            Err(_) => std::fs::remove_file(path).map_err(|source| ControlPlaneError::Stale {
                path: shown.clone(),
                source,
            })?,
        },
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(source) => {
            return Err(ControlPlaneError::Bind {
                path: shown,
                source,
            });
        }
    }
    let listener =
        std::os::unix::net::UnixListener::bind(path).map_err(|source| ControlPlaneError::Bind {
            path: shown.clone(),
            source,
        })?;
    listener
        .set_nonblocking(true)
        .map_err(|source| ControlPlaneError::Bind {
            path: shown,
            source,
        })?;
    Ok(listener)
}

struct Ctx {
    api: Arc<dyn ServiceApi>,
    policy: Policy,
    max_request: usize,
    line_timeout: Duration,
    idle_timeout: Duration,
    /// Open connections. Only the runtime's thread takes this lock, never across an await.
    slots: Mutex<Slots>,
    /// The daemon's own user: its watchdog probe gets the slots kept for root.
    own_uid: u32,
    /// `status`, `stats`, `controller_list`.
    reads: Lane,
    /// `estop`, `disarm`.
    safe: Lane,
}

/// A connection slot; released on drop.
struct Slot {
    ctx: Arc<Ctx>,
    holder: Holder,
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut slots = self.ctx.slots.lock().unwrap_or_else(|e| e.into_inner());
        slots.give_back(self.holder);
    }
}

impl Ctx {
    fn take_slot(self: &Arc<Self>, uid: u32, role: Role) -> Result<Slot, String> {
        let privileged = uid == 0 || uid == self.own_uid;
        let mut slots = self.slots.lock().unwrap_or_else(|e| e.into_inner());
        let holder = slots.take(uid, role, privileged)?;
        Ok(Slot {
            ctx: self.clone(),
            holder,
        })
    }
}

/// Resolves once the plane is told to stop (or its handle is gone).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}

async fn accept_loop(
    listener: std::os::unix::net::UnixListener,
    ctx: Arc<Ctx>,
    mut stop: watch::Receiver<bool>,
) {
    let listener = match UnixListener::from_std(listener) {
        Ok(l) => l,
        Err(e) => {
            tracing::error!("control plane: cannot register the socket: {e}");
            return;
        }
    };
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => {
                    tokio::spawn(connection(stream, ctx.clone(), stop.clone()));
                }
                Err(e) => {
                    // EMFILE and the like: back off instead of spinning.
                    tracing::warn!("control plane: accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
            _ = stopped(&mut stop) => return,
        }
    }
}

/// What the line reader produced.
#[derive(Debug, PartialEq)]
enum Line {
    Text(Vec<u8>),
    Oversized,
    TimedOut,
    Eof,
}

/// Reads `\n`-terminated lines of at most `max` bytes. Cancel-safe: state lives in the
/// struct and is only changed after `fill_buf` (itself cancel-safe) returned.
struct LineReader<R> {
    inner: BufReader<R>,
    buf: Vec<u8>,
    max: usize,
    timeout: Duration,
    /// When the line being read must be complete.
    deadline: Option<tokio::time::Instant>,
}

impl<R: AsyncRead + Unpin> LineReader<R> {
    fn new(inner: R, max: usize, timeout: Duration) -> Self {
        LineReader {
            inner: BufReader::with_capacity(8192, inner),
            buf: Vec::new(),
            max,
            timeout,
            deadline: None,
        }
    }

    async fn next(&mut self) -> io::Result<Line> {
        loop {
            let avail = match self.deadline {
                None => self.inner.fill_buf().await?,
                Some(at) => match tokio::time::timeout_at(at, self.inner.fill_buf()).await {
                    Ok(r) => r?,
                    Err(_) => return Ok(Line::TimedOut),
                },
            };
            if avail.is_empty() {
                self.deadline = None;
                return Ok(if self.buf.is_empty() {
                    Line::Eof
                } else {
                    Line::Text(std::mem::take(&mut self.buf))
                });
            }
            let (chunk, used, complete) = match avail.iter().position(|&b| b == b'\n') {
                Some(pos) => (&avail[..pos], pos + 1, true),
                None => (avail, avail.len(), false),
            };
            if self.buf.len() + chunk.len() > self.max {
                self.inner.consume(used);
                self.buf.clear();
                return Ok(Line::Oversized);
            }
            self.buf.extend_from_slice(chunk);
            self.inner.consume(used);
            if complete {
                self.deadline = None;
                let mut line = std::mem::take(&mut self.buf);
                if line.last() == Some(&b'\r') {
                    line.pop();
                }
                return Ok(Line::Text(line));
            }
            if self.deadline.is_none() {
                self.deadline = Some(tokio::time::Instant::now() + self.timeout);
            }
        }
    }
}

async fn send<W: AsyncWrite + Unpin>(w: &mut W, line: &str) -> io::Result<()> {
    match tokio::time::timeout(WRITE_TIMEOUT, w.write_all(line.as_bytes())).await {
        Ok(r) => r,
        Err(_) => Err(io::Error::new(
            io::ErrorKind::TimedOut,
            "the client does not read its replies",
        )),
    }
}

async fn connection(stream: UnixStream, ctx: Arc<Ctx>, mut stop: watch::Receiver<bool>) {
    let peer = match stream.peer_cred() {
        Ok(cred) => access::peer(stream.as_raw_fd(), cred.uid(), cred.gid(), cred.pid()),
        Err(e) => {
            tracing::warn!("control plane: no peer credentials, closing: {e}");
            return;
        }
    };
    let (rd, mut wr) = stream.into_split();
    // The daemon's own user may read (its watchdog probes `status`).
    let role = match ctx.policy.role(&peer) {
        Role::None if peer.uid == ctx.own_uid => Role::Viewer,
        role => role,
    };
    let _slot = match ctx.take_slot(peer.uid, role) {
        Ok(slot) => slot,
        Err(why) => {
            let busy = ErrorBody::new(
                ReplyErrorKind::Busy,
                format!("busy: {why}; try again later"),
            );
            let _ = send(&mut wr, &protocol::error_line(None, &busy)).await;
            return;
        }
    };
    let mut lines = LineReader::new(rd, ctx.max_request, ctx.line_timeout);
    let mut pending: Option<Line> = None;
    loop {
        let line = match pending.take() {
            Some(line) => line,
            None => tokio::select! {
                l = lines.next() => match l {
                    Ok(l) => l,
                    Err(_) => return,
                },
                () = tokio::time::sleep(ctx.idle_timeout) => {
                    let e = ErrorBody::new(
                        ReplyErrorKind::Timeout,
                        format!(
                            "no request for {} s (idle_timeout_s); closing the connection",
                            ctx.idle_timeout.as_secs()
                        ),
                    );
                    let _ = send(&mut wr, &protocol::error_line(None, &e)).await;
                    return;
                }
                _ = stopped(&mut stop) => return,
            },
        };
        let text = match line {
            Line::Eof => return,
            Line::Oversized => {
                let e = ErrorBody::new(
                    ReplyErrorKind::Oversized,
                    format!(
                        "request line longer than {} bytes (max_request_bytes); closing the connection",
                        ctx.max_request
                    ),
                );
                let _ = send(&mut wr, &protocol::error_line(None, &e)).await;
                return;
            }
            Line::TimedOut => {
                let e = ErrorBody::new(
                    ReplyErrorKind::Timeout,
                    format!(
                        "request line not completed within {:?}; closing the connection",
                        ctx.line_timeout
                    ),
                );
                let _ = send(&mut wr, &protocol::error_line(None, &e)).await;
                return;
            }
            Line::Text(text) => text,
        };
        if text.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let request = match parse_request(&text) {
            Ok(r) => r,
            Err((id, e)) => {
                if send(&mut wr, &protocol::error_line(id, &e)).await.is_err() {
                    return;
                }
                continue;
            }
        };
        let id = request.id;
        if let Err(e) = ctx.policy.check(&peer, role, &request.command) {
            if send(&mut wr, &protocol::error_line(id, &e)).await.is_err() {
                return;
            }
            continue;
        }
        match request.command {
            OperatorCommand::Watch { hz, count } => {
                match watch_status(&ctx, &mut wr, &mut lines, &mut stop, id, hz, count).await {
                    Ok(next) => pending = next,
                    Err(_) => return,
                }
            }
            OperatorCommand::Shutdown => {
                // Answer first: the daemon may be gone before the call returns.
                let _ = send(&mut wr, &protocol::ok_line(id, &Done {})).await;
                let _ = wr.shutdown().await;
                let api = ctx.api.clone();
                tracing::info!("control plane: shutdown requested by uid {}", peer.uid);
                let _ = tokio::task::spawn_blocking(move || api.shutdown()).await;
                return;
            }
            command => {
                let reply = execute(&ctx, &peer, role, id, command).await;
                if send(&mut wr, &reply).await.is_err() {
                    return;
                }
            }
        }
    }
}

/// Runs a call into the service on the blocking pool; a panic in it becomes an `internal`
/// error for this request only.
async fn call<T: Send + 'static>(
    ctx: &Ctx,
    f: impl FnOnce(&dyn ServiceApi) -> T + Send + 'static,
) -> Result<T, ErrorBody> {
    let api = ctx.api.clone();
    tokio::task::spawn_blocking(move || f(api.as_ref()))
        .await
        .map_err(|e| {
            tracing::error!("control plane: the service panicked answering a request: {e}");
            ErrorBody::new(
                ReplyErrorKind::Internal,
                "the daemon failed answering this request (logged); it was not carried out",
            )
        })
}

/// A read on its own lane (see [`super::lanes`]).
async fn read<T: Send + 'static>(
    ctx: &Ctx,
    f: impl FnOnce(&dyn ServiceApi) -> T + Send + 'static,
) -> Result<T, ErrorBody> {
    let api = ctx.api.clone();
    ctx.reads.run(move || f(api.as_ref())).await
}

/// A safe request on its own lane.
async fn safe<T: Send + 'static>(
    ctx: &Ctx,
    f: impl FnOnce(&dyn ServiceApi) -> T + Send + 'static,
) -> Result<T, ErrorBody> {
    let api = ctx.api.clone();
    ctx.safe.run(move || f(api.as_ref())).await
}

fn reply<T: serde::Serialize>(id: Option<u64>, r: Result<T, ErrorBody>) -> String {
    match r {
        Ok(v) => protocol::ok_line(id, &v),
        Err(e) => protocol::error_line(id, &e),
    }
}

/// Flattens a call's result: the outer error is a panic, the inner one a refusal.
fn done<T>(r: Result<Result<T, crate::service::api::Refusal>, ErrorBody>) -> Result<T, ErrorBody> {
    r?.map_err(ErrorBody::from)
}

async fn execute(
    ctx: &Ctx,
    peer: &Peer,
    role: Role,
    id: Option<u64>,
    command: OperatorCommand,
) -> String {
    match command {
        OperatorCommand::Hello => reply(
            id,
            Ok(Hello {
                protocol: PROTOCOL_VERSION,
                uid: peer.uid,
                gid: peer.gid,
                groups: peer.groups.clone(),
                role,
            }),
        ),
        OperatorCommand::Status => reply(id, read(ctx, |a| a.status()).await),
        OperatorCommand::Stats => reply(id, read(ctx, |a| a.stats()).await),
        OperatorCommand::ControllerList => reply(id, read(ctx, |a| a.controllers()).await),
        OperatorCommand::Arm => reply(id, done(call(ctx, |a| a.arm()).await).map(|()| Done {})),
        OperatorCommand::Disarm => {
            reply(id, done(safe(ctx, |a| a.disarm()).await).map(|()| Done {}))
        }
        OperatorCommand::Estop => {
            // Handed to the loop here, on arrival (two atomic operations, nothing to wait
            // for), then stamped: the loop carries it out within two periods of the stamp.
            let ticket = match ctx.api.estop_begin() {
                Ok(t) => t,
                Err(e) => return protocol::error_line(id, &ErrorBody::from(e)),
            };
            let requested_at_tick = ctx.api.tick();
            reply(
                id,
                done(safe(ctx, move |a| a.estop_confirm(ticket)).await)
                    .map(|()| EstopDone { requested_at_tick }),
            )
        }
        OperatorCommand::Reset => reply(id, done(call(ctx, |a| a.reset()).await).map(|()| Done {})),
        OperatorCommand::ControllerSet { name, gains } => reply(
            id,
            done(call(ctx, move |a| a.set_controller(&name, gains.as_deref())).await)
                .map(|()| Done {}),
        ),
        OperatorCommand::ReferenceSet { reference } => reply(
            id,
            done(call(ctx, move |a| a.set_reference(reference)).await).map(|()| Done {}),
        ),
        OperatorCommand::ReferenceStop => reply(
            id,
            done(call(ctx, |a| a.stop_reference()).await).map(|()| Done {}),
        ),
        OperatorCommand::GainsReload => reply(
            id,
            done(call(ctx, |a| a.reload_gains()).await).map(|()| Done {}),
        ),
        OperatorCommand::RecordStart { path } => reply(
            id,
            done(call(ctx, move |a| a.record_start(path.as_deref())).await)
                .map(|path| RecordStarted { path }),
        ),
        OperatorCommand::RecordStop => reply(id, done(call(ctx, |a| a.record_stop()).await)),
        // Handled by the connection (they stream or end it).
        OperatorCommand::Watch { .. } | OperatorCommand::Shutdown => protocol::error_line(
            id,
            &ErrorBody::new(ReplyErrorKind::Internal, "not a single-reply request"),
        ),
    }
}

/// Streams status lines; returns the client line that ended the watch, if any.
async fn watch_status<R: AsyncRead + Unpin, W: AsyncWrite + Unpin>(
    ctx: &Ctx,
    wr: &mut W,
    lines: &mut LineReader<R>,
    stop: &mut watch::Receiver<bool>,
    id: Option<u64>,
    hz: f64,
    count: Option<u64>,
) -> io::Result<Option<Line>> {
    let mut interval = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut sent = 0u64;
    loop {
        tokio::select! {
            _ = interval.tick() => {
                send(wr, &reply(id, read(ctx, |a| a.status()).await)).await?;
                sent += 1;
                if count.is_some_and(|c| sent >= c) {
                    return Ok(None);
                }
            }
            line = lines.next() => return line.map(Some),
            _ = stopped(stop) => return Ok(Some(Line::Eof)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn lines_of(input: &[u8], max: usize) -> Vec<Line> {
        let mut r = LineReader::new(input, max, LINE_TIMEOUT);
        let mut out = Vec::new();
        loop {
            let l = r.next().await.unwrap();
            let end = l == Line::Eof;
            out.push(l);
            if end {
                return out;
            }
        }
    }

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
    }

    #[test]
    fn line_reader_splits_limits_and_strips_cr() {
        rt().block_on(async {
            let got = lines_of(b"ab\r\n\ncd\nxyz", 3).await;
            assert_eq!(
                got,
                vec![
                    Line::Text(b"ab".to_vec()),
                    Line::Text(vec![]),
                    Line::Text(b"cd".to_vec()),
                    Line::Text(b"xyz".to_vec()),
                    Line::Eof
                ]
            );
            // 4 bytes before the newline: one more than allowed.
            let got = lines_of(b"abcd\nok\n", 3).await;
            assert_eq!(got[0], Line::Oversized);
            // A limit of exactly the line length accepts it.
            let got = lines_of(b"abc\n", 3).await;
            assert_eq!(got[0], Line::Text(b"abc".to_vec()));
        });
    }
}
