//! The control protocol, version 1.
//!
//! A Unix stream socket (`[control] socket`, default `/run/eha/ehad.sock`) carrying one JSON
//! object per line (`\n`-terminated, UTF-8) in each direction. A client sends requests; the
//! server answers each one, in order, with one line (a `watch` with one line per sample).
//! Requests may be pipelined. Empty lines are ignored.
//!
//! # Requests
//! `{"v":1,"id":7,"cmd":"arm"}`: `v` (required) is the protocol version, 1; `id` (optional,
//! non-negative integer) is echoed in the reply; `cmd` names the request; the other fields
//! are the request's parameters. Unknown fields are refused, and so is a key that appears
//! twice in an object (at any depth): `malformed`.
//!
//! | `cmd` | parameters | needs | `ok` of the reply |
//! |---|---|---|---|
//! | `hello` | | anyone | `{"protocol":1,"uid":..,"gid":..,"groups":[..],"role":"operator"/"viewer"/"none"}` |
//! | `status` | | viewer | [`Status`](crate::service::api::Status) |
//! | `stats` | | viewer | [`Stats`](crate::service::api::Stats) |
//! | `controller_list` | | viewer | `[`[`ControllerInfo`](crate::service::api::ControllerInfo)`]` |
//! | `watch` | `hz` (0 < hz <= 1000, default 10), `count` (optional, >= 1) | viewer | a `Status` line per sample |
//! | `arm`, `disarm`, `reset` | | operator | `{}` |
//! | `estop` | | operator | `{"requested_at_tick":..}`: the period the daemon read it at |
//! | `controller_set` | `name`, `gains` (optional absolute path of a gains file) | operator | `{}` |
//! | `reference_set` | `reference`: a `[reference]` table as JSON, e.g. `{"kind":"d4","scale":0.2}` | operator | `{}` |
//! | `reference_stop` | | operator | `{}` |
//! | `gains_reload` | | operator | `{}` |
//! | `record_start` | `name` (optional recording name, no `/`: the files go into `[recording] dir`; `path` is accepted as an alias) | operator | `{"path":".."}` |
//! | `record_stop` | | operator | [`RecordingSummary`](crate::service::api::RecordingSummary) |
//! | `shutdown` | | operator | `{}` (sent before the daemon stops) |
//!
//! "viewer" means a member of `[control] viewer_group` or of `operator_group`; "operator" a
//! member of `operator_group` or root. Membership is the peer's primary gid and supplementary
//! groups as the kernel reports them for the connecting process (SO_PEERCRED, SO_PEERGROUPS;
//! the user's group list from the group database where SO_PEERGROUPS is not available).
//!
//! A `watch` streams `{"v":1,"id":..,"ok":<Status>}` lines at `hz` until `count` lines were
//! sent or the client closes the connection; a line sent by the client during a watch ends
//! the watch and is then handled as the next request.
//!
//! # Replies
//! Success: `{"v":1,"id":7,"ok":...}`. Failure:
//! `{"v":1,"id":7,"error":{"kind":"...","message":"..."}}`, where `kind` is one of
//! [`ReplyErrorKind`] and bad parameters also carry `field`, `value` and `expected`. `id` is
//! omitted when the request had none (or could not be read).
//!
//! A line longer than `[control] max_request_bytes` gets an `oversized` error and the server
//! closes the connection (it cannot know where the next request starts). So does a line left
//! incomplete for [`LINE_TIMEOUT`](super::server::LINE_TIMEOUT). Everything else is answered
//! and the connection stays open.

use std::path::PathBuf;

use eha_config::ReferenceConfig;
use serde::{Deserialize, Serialize};

use crate::service::api::{PROTOCOL_VERSION, Refusal};

/// A request's command and parameters (the `cmd` field selects the variant).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum OperatorCommand {
    Hello,
    Status,
    Stats,
    ControllerList,
    Watch {
        #[serde(default = "default_watch_hz")]
        hz: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        count: Option<u64>,
    },
    Arm,
    Disarm,
    Estop,
    Reset,
    ControllerSet {
        name: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        gains: Option<PathBuf>,
    },
    ReferenceSet {
        reference: ReferenceConfig,
    },
    ReferenceStop,
    GainsReload,
    RecordStart {
        /// The recording's name (the Rust field keeps its old name; `path` on the wire is
        /// an alias of `name`).
        #[serde(
            default,
            rename = "name",
            alias = "path",
            skip_serializing_if = "Option::is_none"
        )]
        path: Option<String>,
    },
    RecordStop,
    Shutdown,
}

fn default_watch_hz() -> f64 {
    10.0
}

/// Highest watch rate [Hz]: one sample per loop period at 1 kHz.
pub const MAX_WATCH_HZ: f64 = 1000.0;

/// Every `cmd` the protocol knows, as it is spelled on the wire.
pub const COMMANDS: [&str; 16] = [
    "hello",
    "status",
    "stats",
    "controller_list",
    "watch",
    "arm",
    "disarm",
    "estop",
    "reset",
    "controller_set",
    "reference_set",
    "reference_stop",
    "gains_reload",
    "record_start",
    "record_stop",
    "shutdown",
];

/// Who may send a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Access {
    /// Any connected client.
    Open,
    /// Viewer or operator: reads only.
    View,
    /// Operator: moves the rig or changes what the daemon does.
    Operate,
}

impl OperatorCommand {
    /// The `cmd` string of this command.
    pub fn name(&self) -> &'static str {
        match self {
            OperatorCommand::Hello => "hello",
            OperatorCommand::Status => "status",
            OperatorCommand::Stats => "stats",
            OperatorCommand::ControllerList => "controller_list",
            OperatorCommand::Watch { .. } => "watch",
            OperatorCommand::Arm => "arm",
            OperatorCommand::Disarm => "disarm",
            OperatorCommand::Estop => "estop",
            OperatorCommand::Reset => "reset",
            OperatorCommand::ControllerSet { .. } => "controller_set",
            OperatorCommand::ReferenceSet { .. } => "reference_set",
            OperatorCommand::ReferenceStop => "reference_stop",
            OperatorCommand::GainsReload => "gains_reload",
            OperatorCommand::RecordStart { .. } => "record_start",
            OperatorCommand::RecordStop => "record_stop",
            OperatorCommand::Shutdown => "shutdown",
        }
    }

    /// The parameters each `cmd` takes (serde ignores extra fields of unit variants in an
    /// internally tagged enum, so they are checked against this list first).
    pub fn parameters(cmd: &str) -> &'static [&'static str] {
        match cmd {
            "watch" => &["hz", "count"],
            "controller_set" => &["name", "gains"],
            "reference_set" => &["reference"],
            "record_start" => &["name", "path"],
            _ => &[],
        }
    }

    pub fn access(&self) -> Access {
        match self {
            OperatorCommand::Hello => Access::Open,
            OperatorCommand::Status
            | OperatorCommand::Stats
            | OperatorCommand::ControllerList
            | OperatorCommand::Watch { .. } => Access::View,
            _ => Access::Operate,
        }
    }

    /// Checks the parameters serde cannot (ranges, absolute paths).
    fn check(&self) -> Result<(), ErrorBody> {
        match self {
            OperatorCommand::Watch { hz, count } => {
                if !(hz.is_finite() && *hz > 0.0 && *hz <= MAX_WATCH_HZ) {
                    return Err(ErrorBody::bad_field(
                        "hz",
                        hz,
                        format!("a rate in (0, {MAX_WATCH_HZ}] Hz"),
                    ));
                }
                if *count == Some(0) {
                    return Err(ErrorBody::bad_field("count", 0, "at least 1"));
                }
            }
            OperatorCommand::ControllerSet { name, gains } => {
                if name.is_empty() {
                    return Err(ErrorBody::bad_field("name", "\"\"", "a controller name"));
                }
                absolute("gains", gains.as_ref())?;
            }
            OperatorCommand::RecordStart { path: Some(name) } => {
                crate::recording::name::csv_file_name(name)
                    .map_err(|rule| ErrorBody::bad_field("name", format!("{name:?}"), rule))?;
            }
            _ => {}
        }
        Ok(())
    }
}

/// The daemon resolves paths in its own working directory: clients must send absolute ones.
fn absolute(field: &str, path: Option<&PathBuf>) -> Result<(), ErrorBody> {
    match path {
        Some(p) if !p.is_absolute() => Err(ErrorBody::bad_field(
            field,
            format!("{:?}", p.display().to_string()),
            "an absolute path",
        )),
        _ => Ok(()),
    }
}

/// A parsed request line.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatorRequest {
    pub id: Option<u64>,
    pub command: OperatorCommand,
}

/// The kinds of error a reply can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplyErrorKind {
    /// Not JSON, or not an object.
    Malformed,
    /// `v` missing or not 1.
    BadVersion,
    /// `cmd` missing or not one of the known commands.
    UnknownCommand,
    /// A parameter is missing, unknown or out of range.
    BadRequest,
    /// The line was longer than `max_request_bytes` (the connection is then closed).
    Oversized,
    /// The line was not completed in time (the connection is then closed).
    Timeout,
    /// The client's groups do not allow the command.
    NotPermitted,
    /// The rig's state does not allow it (e.g. arm while in fault).
    WrongState,
    /// Valid, but it failed (e.g. a file could not be written).
    Failed,
    /// The control loop has stopped.
    LoopGone,
    /// Too many connections; try again.
    Busy,
    /// The daemon hit a bug answering (the request was not carried out).
    Internal,
}

/// The `error` of a reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorBody {
    pub kind: ReplyErrorKind,
    pub message: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expected: Option<String>,
}

impl std::fmt::Display for ErrorBody {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for ErrorBody {}

impl ErrorBody {
    pub fn new(kind: ReplyErrorKind, message: impl Into<String>) -> Self {
        ErrorBody {
            kind,
            message: message.into(),
            field: None,
            value: None,
            expected: None,
        }
    }

    /// A bad parameter: names the field, the value and what is accepted.
    pub fn bad_field(
        field: &str,
        value: impl std::fmt::Display,
        expected: impl Into<String>,
    ) -> Self {
        let (value, expected) = (value.to_string(), expected.into());
        ErrorBody {
            kind: ReplyErrorKind::BadRequest,
            message: format!("`{field}` = {value}: expected {expected}"),
            field: Some(field.to_string()),
            value: Some(value),
            expected: Some(expected),
        }
    }

    fn with_field(kind: ReplyErrorKind, field: &str, value: String, expected: String) -> Self {
        ErrorBody {
            kind,
            ..Self::bad_field(field, value, expected)
        }
    }
}

impl From<Refusal> for ErrorBody {
    fn from(r: Refusal) -> Self {
        let message = r.to_string();
        match r {
            Refusal::NotPermitted(_) => ErrorBody::new(ReplyErrorKind::NotPermitted, message),
            Refusal::WrongState { .. } => ErrorBody::new(ReplyErrorKind::WrongState, message),
            Refusal::BadRequest {
                field,
                value,
                expected,
            } => ErrorBody {
                kind: ReplyErrorKind::BadRequest,
                message,
                field: Some(field),
                value: Some(value),
                expected: Some(expected),
            },
            Refusal::Failed(_) => ErrorBody::new(ReplyErrorKind::Failed, message),
            Refusal::LoopGone => ErrorBody::new(ReplyErrorKind::LoopGone, message),
        }
    }
}

/// Shortens client-supplied text quoted in errors (the line may be up to the size limit).
fn quote(value: &serde_json::Value) -> String {
    const MAX: usize = 60;
    let text = value.to_string();
    if text.chars().count() <= MAX {
        text
    } else {
        let cut: String = text.chars().take(MAX).collect();
        format!("{cut}...")
    }
}

/// Parses one request line (without its newline). On error, the id is returned when it
/// could be read, so that the error reply carries it.
pub fn parse_request(line: &[u8]) -> Result<OperatorRequest, (Option<u64>, ErrorBody)> {
    let value: serde_json::Value = super::strict_json::from_slice(line).map_err(|e| {
        (
            None,
            ErrorBody::new(
                ReplyErrorKind::Malformed,
                format!("not a JSON request line: {e}"),
            ),
        )
    })?;
    let serde_json::Value::Object(mut map) = value else {
        return Err((
            None,
            ErrorBody::new(
                ReplyErrorKind::Malformed,
                format!(
                    "a request is a JSON object like {{\"v\":1,\"cmd\":\"status\"}}, got {}",
                    quote(&value)
                ),
            ),
        ));
    };
    let id = match map.remove("id") {
        None => None,
        Some(v) => match v.as_u64() {
            Some(id) => Some(id),
            None => {
                return Err((
                    None,
                    ErrorBody::bad_field("id", quote(&v), "a non-negative integer"),
                ));
            }
        },
    };
    let fail = |e: ErrorBody| (id, e);
    match map.remove("v") {
        Some(v) if v.as_u64() == Some(u64::from(PROTOCOL_VERSION)) => {}
        other => {
            let shown = other.as_ref().map_or("missing".to_string(), quote);
            return Err(fail(ErrorBody::with_field(
                ReplyErrorKind::BadVersion,
                "v",
                shown,
                format!("{PROTOCOL_VERSION} (the protocol version this daemon speaks)"),
            )));
        }
    }
    match map.get("cmd") {
        Some(serde_json::Value::String(c)) if COMMANDS.contains(&c.as_str()) => {}
        other => {
            let shown = other.map_or("missing".to_string(), quote);
            return Err(fail(ErrorBody::with_field(
                ReplyErrorKind::UnknownCommand,
                "cmd",
                shown,
                format!("one of {}", COMMANDS.join(", ")),
            )));
        }
    }
    let cmd_name = map
        .get("cmd")
        .and_then(|c| c.as_str())
        .unwrap_or_default()
        .to_string();
    let known = OperatorCommand::parameters(&cmd_name);
    if let Some(extra) = map
        .keys()
        .find(|k| *k != "cmd" && !known.contains(&k.as_str()))
    {
        let expected = if known.is_empty() {
            format!("no parameters for `{cmd_name}`")
        } else {
            format!("a parameter of `{cmd_name}`: {}", known.join(", "))
        };
        return Err(fail(ErrorBody::bad_field(
            extra,
            "(unknown field)",
            expected,
        )));
    }
    let command: OperatorCommand =
        serde_json::from_value(serde_json::Value::Object(map)).map_err(|e| {
            fail(ErrorBody::new(
                ReplyErrorKind::BadRequest,
                format!("`{cmd_name}` request: {e}"),
            ))
        })?;
    command.check().map_err(fail)?;
    Ok(OperatorRequest { id, command })
}

/// Serialises a request line (with its newline), as a client sends it.
pub fn request_line(id: Option<u64>, command: &OperatorCommand) -> String {
    let mut value = serde_json::to_value(command).expect("a OperatorCommand always serialises");
    if let serde_json::Value::Object(map) = &mut value {
        map.insert("v".into(), PROTOCOL_VERSION.into());
        if let Some(id) = id {
            map.insert("id".into(), id.into());
        }
    }
    let mut line = value.to_string();
    line.push('\n');
    line
}

#[derive(Serialize)]
struct OkReply<'a, T: Serialize> {
    v: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    id: Option<u64>,
    ok: &'a T,
}

#[derive(Serialize)]
struct ErrReply<'a> {
    v: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    id: Option<u64>,
    error: &'a ErrorBody,
}

/// A success reply line (with its newline).
pub fn ok_line<T: Serialize>(id: Option<u64>, ok: &T) -> String {
    let reply = OkReply {
        v: PROTOCOL_VERSION,
        id,
        ok,
    };
    match serde_json::to_string(&reply) {
        Ok(mut s) => {
            s.push('\n');
            s
        }
        // Only a map with non-string keys fails; none of the API's types has one.
        Err(e) => error_line(
            id,
            &ErrorBody::new(
                ReplyErrorKind::Internal,
                format!("cannot encode the reply: {e}"),
            ),
        ),
    }
}

/// An error reply line (with its newline).
pub fn error_line(id: Option<u64>, error: &ErrorBody) -> String {
    let reply = ErrReply {
        v: PROTOCOL_VERSION,
        id,
        error,
    };
    let mut s = serde_json::to_string(&reply).expect("an error reply always serialises");
    s.push('\n');
    s
}

/// A reply as a client reads it.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    pub id: Option<u64>,
    pub result: Result<serde_json::Value, ErrorBody>,
}

/// Parses a reply line (client side).
pub fn parse_reply(line: &str) -> Result<Reply, String> {
    let value: serde_json::Value = serde_json::from_str(line)
        .map_err(|e| format!("the daemon sent a line that is not JSON: {e}"))?;
    let serde_json::Value::Object(mut map) = value else {
        return Err("the daemon sent a reply that is not a JSON object".into());
    };
    match map.get("v").and_then(|v| v.as_u64()) {
        Some(v) if v == u64::from(PROTOCOL_VERSION) => {}
        other => {
            return Err(format!(
                "the daemon speaks protocol version {other:?}, this client {PROTOCOL_VERSION}"
            ));
        }
    }
    let id = map.get("id").and_then(|v| v.as_u64());
    if let Some(ok) = map.remove("ok") {
        return Ok(Reply { id, result: Ok(ok) });
    }
    match map.remove("error") {
        Some(e) => {
            let body: ErrorBody = serde_json::from_value(e)
                .map_err(|e| format!("the daemon sent an error this client cannot read: {e}"))?;
            Ok(Reply {
                id,
                result: Err(body),
            })
        }
        None => Err("the daemon sent a reply with neither `ok` nor `error`".into()),
    }
}

/// What `hello` answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    pub protocol: u32,
    pub uid: u32,
    pub gid: u32,
    pub groups: Vec<u32>,
    pub role: super::access::Role,
}

/// The `ok` of `record_start`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordStarted {
    pub path: PathBuf,
}

/// The `ok` of `estop`: the loop period the daemon was at when it read the request (the
/// trip's `safe_at_tick` follows within two periods).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EstopDone {
    pub requested_at_tick: u64,
}

/// The `ok` of requests that return nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Done {}
