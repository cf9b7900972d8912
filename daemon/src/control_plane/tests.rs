//! Tests of the protocol, the access policy and the server against the fake service.

use std::io::{Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use eha_config::{ControlConfig, ReferenceConfig};
use proptest::prelude::*;

use super::access::{GroupSpec, Peer, Policy, Role};
use super::fake::Fake;
use super::protocol::*;
use super::{Client, ClientError, serve};

fn every_command() -> Vec<OperatorCommand> {
    vec![
        OperatorCommand::Hello,
        OperatorCommand::Status,
        OperatorCommand::Stats,
        OperatorCommand::ControllerList,
        OperatorCommand::Watch {
            hz: 50.0,
            count: Some(3),
        },
        OperatorCommand::Arm,
        OperatorCommand::Disarm,
        OperatorCommand::Estop,
        OperatorCommand::Reset,
        OperatorCommand::ControllerSet {
            name: "rsmc".into(),
            gains: Some("/etc/eha/rsmc.toml".into()),
        },
        OperatorCommand::ReferenceSet {
            reference: ReferenceConfig::QuasiStep {
                steps: vec![[0.5, 0.01], [2.0, 0.0]],
                ramp: 0.2,
            },
        },
        OperatorCommand::ReferenceStop,
        OperatorCommand::GainsReload,
        OperatorCommand::RecordStart {
            path: Some("r.csv".into()),
        },
        OperatorCommand::RecordStop,
        OperatorCommand::Shutdown,
    ]
}

#[test]
fn every_command_round_trips_and_is_listed() {
    let all = every_command();
    assert_eq!(all.len(), COMMANDS.len());
    for (i, c) in all.iter().enumerate() {
        assert_eq!(c.name(), COMMANDS[i]);
        let line = request_line(Some(i as u64), c);
        assert!(line.ends_with('\n') && !line[..line.len() - 1].contains('\n'));
        let parsed = parse_request(line.trim_end().as_bytes()).unwrap();
        assert_eq!(parsed.id, Some(i as u64));
        assert_eq!(&parsed.command, c);
    }
}

#[test]
fn the_wire_format_is_the_documented_one() {
    let r = parse_request(br#"{"v":1,"id":7,"cmd":"arm"}"#).unwrap();
    assert_eq!((r.id, r.command), (Some(7), OperatorCommand::Arm));
    let r = parse_request(br#"{"v":1,"cmd":"controller_set","name":"rsmc","gains":"/g.toml"}"#)
        .unwrap();
    assert_eq!(
        r.command,
        OperatorCommand::ControllerSet {
            name: "rsmc".into(),
            gains: Some("/g.toml".into())
        }
    );
    let r =
        parse_request(br#"{"v":1,"cmd":"reference_set","reference":{"kind":"d4","scale":0.2}}"#)
            .unwrap();
    assert_eq!(
        r.command,
        OperatorCommand::ReferenceSet {
            reference: ReferenceConfig::D4 { scale: 0.2 }
        }
    );
    let r = parse_request(br#"{"v":1,"cmd":"watch"}"#).unwrap();
    assert_eq!(
        r.command,
        OperatorCommand::Watch {
            hz: 10.0,
            count: None
        }
    );
    assert_eq!(ok_line(Some(7), &Done {}), "{\"v\":1,\"id\":7,\"ok\":{}}\n");
    let e = ErrorBody::new(ReplyErrorKind::Busy, "x");
    assert_eq!(
        error_line(None, &e),
        "{\"v\":1,\"error\":{\"kind\":\"busy\",\"message\":\"x\"}}\n"
    );
}

fn err_of(line: &str) -> (Option<u64>, ErrorBody) {
    parse_request(line.as_bytes()).expect_err(line)
}

#[test]
fn bad_requests_name_the_field_the_value_and_what_is_accepted() {
    let (_, e) = err_of("{\"v\":1,");
    assert_eq!(e.kind, ReplyErrorKind::Malformed);
    assert!(
        e.message.contains("not a JSON request line"),
        "{}",
        e.message
    );

    let (_, e) = err_of("[1,2]");
    assert_eq!(e.kind, ReplyErrorKind::Malformed);
    assert!(e.message.contains("JSON object"), "{}", e.message);

    let (id, e) = err_of(r#"{"id":3,"cmd":"status"}"#);
    assert_eq!((id, e.kind), (Some(3), ReplyErrorKind::BadVersion));
    assert_eq!(e.field.as_deref(), Some("v"));
    assert_eq!(e.value.as_deref(), Some("missing"));

    let (_, e) = err_of(r#"{"v":2,"cmd":"status"}"#);
    assert_eq!(e.kind, ReplyErrorKind::BadVersion);
    assert!(e.message.contains("`v` = 2: expected 1"), "{}", e.message);

    let (id, e) = err_of(r#"{"v":1,"id":9,"cmd":"fly"}"#);
    assert_eq!((id, e.kind), (Some(9), ReplyErrorKind::UnknownCommand));
    assert_eq!(e.value.as_deref(), Some("\"fly\""));
    assert!(e.expected.as_deref().unwrap().contains("controller_set"));

    let (_, e) = err_of(r#"{"v":1}"#);
    assert_eq!(e.kind, ReplyErrorKind::UnknownCommand);
    assert_eq!(e.value.as_deref(), Some("missing"));

    let (_, e) = err_of(r#"{"v":1,"cmd":"controller_set"}"#);
    assert_eq!(e.kind, ReplyErrorKind::BadRequest);
    assert!(e.message.contains("missing field `name`"), "{}", e.message);

    let (_, e) = err_of(r#"{"v":1,"cmd":"arm","force":true}"#);
    assert_eq!(e.kind, ReplyErrorKind::BadRequest);
    assert_eq!(e.field.as_deref(), Some("force"));
    assert!(
        e.message.contains("no parameters for `arm`"),
        "{}",
        e.message
    );

    let (_, e) = err_of(r#"{"v":1,"cmd":"controller_set","name":"h2","gain":"/g"}"#);
    assert_eq!(e.field.as_deref(), Some("gain"));
    assert!(e.expected.as_deref().unwrap().contains("name, gains"));

    let (_, e) = err_of(r#"{"v":1,"cmd":"watch","hz":0}"#);
    assert_eq!(e.field.as_deref(), Some("hz"));
    assert!(e.expected.as_deref().unwrap().contains("1000"));

    let (_, e) = err_of(r#"{"v":1,"cmd":"watch","hz":5000}"#);
    assert_eq!(e.field.as_deref(), Some("hz"));

    let (_, e) = err_of(r#"{"v":1,"cmd":"watch","count":0}"#);
    assert_eq!(e.field.as_deref(), Some("count"));

    // A recording is named, never placed: paths are refused under either field name.
    for bad in ["rel/r.csv", "/tmp/r.csv", "..", "../r.csv"] {
        for field in ["name", "path"] {
            let (_, e) = err_of(&format!(
                r#"{{"v":1,"cmd":"record_start","{field}":"{bad}"}}"#
            ));
            assert_eq!(e.field.as_deref(), Some("name"), "{bad}");
            assert!(e.expected.as_deref().unwrap().contains("no `/`"), "{e:?}");
        }
    }

    let (_, e) = err_of(r#"{"v":1,"cmd":"controller_set","name":"h2","gains":"g.toml"}"#);
    assert_eq!(e.field.as_deref(), Some("gains"));

    let (_, e) = err_of(r#"{"v":1,"cmd":"reference_set","reference":{"kind":"square"}}"#);
    assert_eq!(e.kind, ReplyErrorKind::BadRequest);
    assert!(e.message.contains("square"), "{}", e.message);

    let (_, e) = err_of(r#"{"v":1,"id":-1,"cmd":"status"}"#);
    assert_eq!(e.field.as_deref(), Some("id"));
}

#[test]
fn refusals_keep_their_kind_and_fields() {
    use crate::service::api::Refusal;
    let e = ErrorBody::from(Refusal::BadRequest {
        field: "reference.scale".into(),
        value: "7".into(),
        expected: "(0, 1]".into(),
    });
    assert_eq!(e.kind, ReplyErrorKind::BadRequest);
    assert_eq!(e.field.as_deref(), Some("reference.scale"));
    assert_eq!(
        ErrorBody::from(Refusal::NotPermitted("x".into())).kind,
        ReplyErrorKind::NotPermitted
    );
    assert_eq!(
        ErrorBody::from(Refusal::LoopGone).kind,
        ReplyErrorKind::LoopGone
    );
    let w = ErrorBody::from(Refusal::WrongState {
        state: "fault".into(),
        reason: "reset first".into(),
    });
    assert_eq!(w.kind, ReplyErrorKind::WrongState);
    assert!(w.message.contains("fault") && w.message.contains("reset first"));
}

#[test]
fn replies_parse_back() {
    let r = parse_reply(ok_line(Some(4), &Done {}).trim_end()).unwrap();
    assert_eq!(r.id, Some(4));
    assert_eq!(r.result, Ok(serde_json::json!({})));
    let e = ErrorBody::bad_field("hz", 0, "more");
    let r = parse_reply(error_line(None, &e).trim_end()).unwrap();
    assert_eq!(r.result, Err(e));
    assert!(parse_reply(r#"{"v":2,"ok":1}"#).is_err());
    assert!(parse_reply(r#"{"v":1}"#).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Arbitrary bytes never panic the parser and always give an error the client can read.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        if let Err((id, e)) = parse_request(&bytes) {
            let line = error_line(id, &e);
            prop_assert!(parse_reply(line.trim_end()).is_ok());
        }
    }

    /// Objects with a known or random `cmd` and random fields: never a panic; errors say
    /// which field or command was wrong.
    #[test]
    fn arbitrary_objects_never_panic(
        cmd in prop_oneof![
            proptest::sample::select(COMMANDS.to_vec()).prop_map(String::from),
            "[a-z_]{0,12}",
        ],
        v in prop_oneof![Just(serde_json::json!(1)), any::<i64>().prop_map(serde_json::Value::from), Just(serde_json::Value::Null)],
        fields in proptest::collection::vec(
            ("[a-z_]{1,8}", prop_oneof![
                any::<f64>().prop_map(|f| serde_json::json!(f)),
                any::<i64>().prop_map(serde_json::Value::from),
                "[ -~]{0,20}".prop_map(serde_json::Value::from),
                Just(serde_json::json!({"kind":"d4","scale":0.2})),
                Just(serde_json::json!([[0.5, 0.01]])),
            ]),
            0..4,
        ),
    ) {
        let mut map = serde_json::Map::new();
        map.insert("v".into(), v.clone());
        map.insert("cmd".into(), cmd.clone().into());
        for (k, val) in fields {
            map.insert(k, val);
        }
        let line = serde_json::Value::Object(map).to_string();
        match parse_request(line.as_bytes()) {
            Ok(r) => {
                prop_assert_eq!(v, serde_json::json!(1));
                prop_assert_eq!(r.command.name(), cmd.as_str());
            }
            Err((_, e)) => {
                prop_assert!(!e.message.is_empty());
                if e.kind == ReplyErrorKind::UnknownCommand {
                    prop_assert!(!COMMANDS.contains(&cmd.as_str()));
                }
            }
        }
    }
}

fn peer(uid: u32, groups: &[u32]) -> Peer {
    Peer {
        uid,
        gid: groups[0],
        pid: None,
        groups: groups.to_vec(),
    }
}

fn policy(op: u32, view: u32) -> Policy {
    Policy {
        operator: GroupSpec::resolve(&op.to_string()),
        viewer: GroupSpec::resolve(&view.to_string()),
    }
}

#[test]
fn roles_follow_the_groups_and_root_is_an_operator() {
    let p = policy(5001, 5002);
    assert_eq!(p.role(&peer(0, &[0])), Role::Operator);
    assert_eq!(p.role(&peer(1000, &[1000, 5001])), Role::Operator);
    assert_eq!(p.role(&peer(1000, &[5002])), Role::Viewer);
    assert_eq!(p.role(&peer(1000, &[5001, 5002])), Role::Operator);
    assert_eq!(p.role(&peer(1000, &[1000, 27])), Role::None);
}

#[test]
fn viewers_read_and_only_operators_move_the_rig() {
    let p = policy(5001, 5002);
    let viewer = peer(1000, &[5002]);
    let nobody = peer(1001, &[1001]);
    for c in every_command() {
        let as_viewer = p.check(&viewer, p.role(&viewer), &c);
        let as_nobody = p.check(&nobody, p.role(&nobody), &c);
        match c.access() {
            Access::Open => {
                assert!(as_viewer.is_ok() && as_nobody.is_ok());
            }
            Access::View => {
                assert!(as_viewer.is_ok(), "{}", c.name());
                let e = as_nobody.unwrap_err();
                assert_eq!(e.kind, ReplyErrorKind::NotPermitted);
                assert!(e.message.contains("viewer group gid 5002"), "{}", e.message);
            }
            Access::Operate => {
                let e = as_viewer.unwrap_err();
                assert_eq!(e.kind, ReplyErrorKind::NotPermitted);
                assert!(
                    e.message.contains("operator group gid 5001"),
                    "{}",
                    e.message
                );
                assert!(
                    e.message.contains(&format!("`{}`", c.name())),
                    "{}",
                    e.message
                );
                assert!(as_nobody.is_err());
            }
        }
    }
    // Every command that changes the rig needs the operator.
    for c in every_command() {
        let reads = matches!(
            c,
            OperatorCommand::Hello
                | OperatorCommand::Status
                | OperatorCommand::Stats
                | OperatorCommand::ControllerList
                | OperatorCommand::Watch { .. }
        );
        assert_eq!(c.access() == Access::Operate, !reads, "{}", c.name());
    }
}

#[test]
fn group_names_resolve_through_the_group_database() {
    // Every Linux system has group "root" with gid 0.
    assert_eq!(GroupSpec::resolve("root").gid, Some(0));
    assert_eq!(GroupSpec::resolve("1234").gid, Some(1234));
    assert_eq!(GroupSpec::resolve("no-such-group-eha-test").gid, None);
    let p = Policy {
        operator: GroupSpec::resolve("no-such-group-eha-test"),
        viewer: GroupSpec::resolve("no-such-group-eha-test-2"),
    };
    // A group missing from the host grants nothing, and the refusal says so.
    assert_eq!(p.role(&peer(1000, &[1000])), Role::None);
    let e = p
        .check(&peer(1000, &[1000]), Role::None, &OperatorCommand::Arm)
        .unwrap_err();
    assert!(
        e.message.contains("no such group on this host"),
        "{}",
        e.message
    );
}

// ---- the server against the fake service -------------------------------------------------

struct Harness {
    _dir: tempfile::TempDir,
    socket: PathBuf,
    fake: Arc<Fake>,
    plane: Option<super::ControlPlane>,
}

fn config(socket: &Path, max: usize) -> ControlConfig {
    ControlConfig {
        socket: socket.display().to_string(),
        operator_group: "no-such-group-eha-op".into(),
        viewer_group: "no-such-group-eha-view".into(),
        max_request_bytes: max,
        ..ControlConfig::default()
    }
}

fn harness(max: usize) -> Harness {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("run/ehad.sock");
    let fake = Fake::new();
    let plane = serve(fake.clone(), &config(&socket, max)).unwrap();
    Harness {
        _dir: dir,
        socket,
        fake,
        plane: Some(plane),
    }
}

impl Harness {
    fn client(&self) -> Client {
        Client::connect(&self.socket, Some(Duration::from_secs(10))).unwrap()
    }
}

fn is_root() -> bool {
    // SAFETY: getuid has no preconditions.
    unsafe { libc::getuid() == 0 }
}

#[test]
fn requests_reach_the_service_and_replies_come_back_in_order() {
    let h = harness(4096);
    let mut c = h.client();
    let hello: Hello = c.call_as(&OperatorCommand::Hello).unwrap();
    assert_eq!(hello.protocol, 1);
    // SAFETY: getuid has no preconditions.
    assert_eq!(hello.uid, unsafe { libc::getuid() });
    let status: crate::service::api::Status = c.call_as(&OperatorCommand::Status).unwrap();
    assert_eq!(status.controller, "hinf_pi_ff");
    if !is_root() {
        // Outside the (missing) groups: a refusal, and the connection stays usable.
        let Err(ClientError::Refused(e)) = c.call(&OperatorCommand::Arm) else {
            panic!("arm accepted without the operator group")
        };
        assert_eq!(e.kind, ReplyErrorKind::NotPermitted);
        return;
    }
    c.call(&OperatorCommand::Arm).unwrap();
    let Err(ClientError::Refused(e)) = c.call(&OperatorCommand::Arm) else {
        panic!("second arm accepted")
    };
    assert_eq!(e.kind, ReplyErrorKind::WrongState);
    c.call(&OperatorCommand::ControllerSet {
        name: "rsmc".into(),
        gains: None,
    })
    .unwrap();
    let Err(ClientError::Refused(e)) = c.call(&OperatorCommand::ControllerSet {
        name: "nope".into(),
        gains: None,
    }) else {
        panic!("unknown controller accepted")
    };
    assert_eq!(e.field.as_deref(), Some("name"));
    let list: Vec<crate::service::api::ControllerInfo> =
        c.call_as(&OperatorCommand::ControllerList).unwrap();
    assert!(list.iter().any(|i| i.name == "rsmc" && i.active));
    let started: RecordStarted = c
        .call_as(&OperatorCommand::RecordStart {
            path: Some("x.csv".into()),
        })
        .unwrap();
    assert_eq!(started.path, PathBuf::from("/tmp/x.csv"));
    let summary: crate::service::api::RecordingSummary =
        c.call_as(&OperatorCommand::RecordStop).unwrap();
    assert_eq!(summary.records, 10);

    // Pipelined: three requests written at once, three replies in order.
    let ids: Vec<u64> = [
        OperatorCommand::Status,
        OperatorCommand::Disarm,
        OperatorCommand::Stats,
    ]
    .iter()
    .map(|cmd| c.send(cmd).unwrap())
    .collect();
    for id in ids {
        let (got, _) = c.read_reply().unwrap();
        assert_eq!(got, Some(id));
    }
    assert_eq!(
        h.fake.calls(),
        [
            "arm",
            "arm",
            "set_controller rsmc None",
            "set_controller nope None",
            "record_start",
            "record_stop",
            "disarm"
        ]
    );
}

#[test]
fn oversized_lines_are_refused_and_the_connection_closed() {
    let h = harness(64);
    let mut c = h.client();
    let mut line = vec![b' '; 65];
    line.push(b'\n');
    c.send_raw(&line).unwrap();
    let Err(ClientError::Refused(e)) = c.read_reply() else {
        panic!("oversized line accepted")
    };
    assert_eq!(e.kind, ReplyErrorKind::Oversized);
    assert!(e.message.contains("64 bytes"), "{}", e.message);
    assert_eq!(c.read_line().unwrap(), None, "connection left open");
    // A line of exactly the limit is read (and answered).
    let mut c = h.client();
    let mut line = br#"{"v":1,"cmd":"status"}"#.to_vec();
    line.resize(64, b' ');
    line.push(b'\n');
    c.send_raw(&line).unwrap();
    c.read_reply().unwrap();
}

#[test]
fn a_watch_streams_status_and_ends_on_count_or_the_next_request() {
    let h = harness(4096);
    let mut c = h.client();
    let id = c
        .send(&OperatorCommand::Watch {
            hz: 1000.0,
            count: Some(5),
        })
        .unwrap();
    let mut ticks = Vec::new();
    for _ in 0..5 {
        let (got, v) = c.read_reply().unwrap();
        assert_eq!(got, Some(id));
        ticks.push(v["tick"].as_u64().unwrap());
    }
    assert!(ticks.windows(2).all(|w| w[0] <= w[1]), "{ticks:?}");
    // After the count, the connection takes requests again.
    c.call(&OperatorCommand::Hello).unwrap();

    // An endless watch, ended by the next request, which is then answered.
    c.send(&OperatorCommand::Watch {
        hz: 200.0,
        count: None,
    })
    .unwrap();
    c.read_reply().unwrap();
    let hello_id = c.send(&OperatorCommand::Hello).unwrap();
    loop {
        let (got, v) = c.read_reply().unwrap();
        if got == Some(hello_id) {
            assert_eq!(v["protocol"], 1);
            break;
        }
    }
}

#[test]
fn a_slow_call_holds_up_only_its_own_connection() {
    if !is_root() {
        return; // needs the operator role for controller_set
    }
    let h = harness(4096);
    let (started, release) = h.fake.block_hook();
    let mut slow = h.client();
    slow.send(&OperatorCommand::ControllerSet {
        name: "block".into(),
        gains: None,
    })
    .unwrap();
    started.recv().unwrap();
    // While that call is blocked in the service, another client is served.
    let mut other = h.client();
    for _ in 0..20 {
        other.call(&OperatorCommand::Status).unwrap();
    }
    release.send(()).unwrap();
    slow.read_reply().unwrap();
}

#[test]
fn a_panic_in_the_service_is_an_internal_error_for_that_request_only() {
    if !is_root() {
        return;
    }
    let h = harness(4096);
    let mut c = h.client();
    let Err(ClientError::Refused(e)) = c.call(&OperatorCommand::ControllerSet {
        name: "panic".into(),
        gains: None,
    }) else {
        panic!("a panic was not reported")
    };
    assert_eq!(e.kind, ReplyErrorKind::Internal);
    c.call(&OperatorCommand::Status).unwrap();
    h.client().call(&OperatorCommand::Status).unwrap();
}

#[test]
fn shutdown_is_answered_then_handed_to_the_service() {
    if !is_root() {
        return;
    }
    let h = harness(4096);
    let mut c = h.client();
    c.call(&OperatorCommand::Shutdown).unwrap();
    assert_eq!(c.read_line().unwrap(), None);
    for _ in 0..1000 {
        if h.fake.shutdowns.load(Ordering::Relaxed) == 1 {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("the service never got the shutdown");
}

#[test]
fn garbage_and_unknown_requests_never_stall_the_server() {
    let h = harness(256);
    let mut rng_state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        rng_state ^= rng_state << 13;
        rng_state ^= rng_state >> 7;
        rng_state ^= rng_state << 17;
        rng_state
    };
    for round in 0..40 {
        let mut c = h.client();
        let len = (next() % 600) as usize;
        let bytes: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        let _ = c.send_raw(&bytes);
        let _ = c.send_raw(b"\n");
        let _ = c.send_raw(br#"{"v":1,"cmd":"selfdestruct"}"#);
        let _ = c.send_raw(b"\n");
        // Read whatever comes back until the server closes or answers both.
        let mut replies = 0;
        while replies < 2 {
            match c.read_line() {
                Ok(Some(line)) => {
                    parse_reply(line.trim_end()).unwrap_or_else(|e| panic!("round {round}: {e}"));
                    replies += 1;
                }
                _ => break,
            }
        }
        // A half-written line from a client that then vanishes.
        let mut half = UnixStream::connect(&h.socket).unwrap();
        half.write_all(br#"{"v":1,"cmd":"sta"#).unwrap();
        drop(half);
    }
    let before = h.fake.heartbeat.load(Ordering::Relaxed);
    let mut c = h.client();
    let s: crate::service::api::Status = c.call_as(&OperatorCommand::Status).unwrap();
    assert!(s.heartbeat >= before);
}

#[test]
fn connections_beyond_the_limit_are_told_busy() {
    let h = harness(4096);
    let held: Vec<Client> = (0..super::server::MAX_CONNECTIONS)
        .map(|_| {
            let mut c = h.client();
            c.call(&OperatorCommand::Hello).unwrap();
            c
        })
        .collect();
    let mut extra = h.client();
    let Err(ClientError::Refused(e)) = extra.read_reply() else {
        panic!("connection beyond the limit served")
    };
    assert_eq!(e.kind, ReplyErrorKind::Busy);
    drop(held);
    // Slots come back when the clients leave.
    for _ in 0..1000 {
        let mut c = h.client();
        if c.call(&OperatorCommand::Hello).is_ok() {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("slots not released");
}

#[test]
fn the_socket_is_replaced_when_stale_and_refused_when_live() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("ehad.sock");
    // A stale socket: bound, then its listener gone.
    drop(std::os::unix::net::UnixListener::bind(&socket).unwrap());
    let fake = Fake::new();
    let plane = serve(fake.clone(), &config(&socket, 4096)).unwrap();
    let mode = std::fs::metadata(&socket).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o666);
    // A second daemon on the same path is refused and leaves the first one alone.
    let e = serve(fake.clone(), &config(&socket, 4096)).unwrap_err();
    assert!(e.to_string().contains("another daemon is listening"), "{e}");
    Client::connect(&socket, None)
        .unwrap()
        .call(&OperatorCommand::Hello)
        .unwrap();
    plane.shutdown();
    assert!(!socket.exists(), "socket file left behind");

    // A regular file in the way is not deleted.
    std::fs::write(&socket, b"data").unwrap();
    let e = serve(fake, &config(&socket, 4096)).unwrap_err();
    assert!(e.to_string().contains("not a socket"), "{e}");
    assert_eq!(std::fs::read(&socket).unwrap(), b"data");
}

#[test]
fn a_line_left_unfinished_times_out_and_its_connection_closes() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("ehad.sock");
    let plane = super::bind(&config(&socket, 4096))
        .unwrap()
        .with_line_timeout(Duration::from_millis(100))
        .serve(Fake::new())
        .unwrap();
    let mut slow = Client::connect(&socket, Some(Duration::from_secs(10))).unwrap();
    slow.send_raw(br#"{"v":1,"cmd":"sta"#).unwrap();
    // Meanwhile another client is served.
    Client::connect(&socket, None)
        .unwrap()
        .call(&OperatorCommand::Hello)
        .unwrap();
    let Err(ClientError::Refused(e)) = slow.read_reply() else {
        panic!("an unfinished line was not timed out")
    };
    assert_eq!(e.kind, ReplyErrorKind::Timeout);
    assert_eq!(slow.read_line().unwrap(), None);
    // An idle connection (no partial line) is not timed out.
    let mut idle = Client::connect(&socket, Some(Duration::from_secs(10))).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    idle.call(&OperatorCommand::Hello).unwrap();
    plane.shutdown();
}

#[test]
fn a_socket_bound_but_never_served_is_removed() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("ehad.sock");
    let bound = super::bind(&config(&socket, 4096)).unwrap();
    assert_eq!(bound.path(), socket.as_path());
    assert!(socket.exists());
    // While bound, another daemon is refused.
    assert!(matches!(
        super::bind(&config(&socket, 4096)),
        Err(super::ControlPlaneError::InUse { .. })
    ));
    drop(bound);
    assert!(!socket.exists());
}

#[test]
fn an_unreachable_daemon_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let e = Client::connect(&dir.path().join("none.sock"), None).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("none.sock") && text.contains("ehad serve"),
        "{text}"
    );
}

#[test]
fn shutting_the_plane_down_closes_open_connections() {
    let mut h = harness(4096);
    let mut c = h.client();
    c.send(&OperatorCommand::Watch {
        hz: 10.0,
        count: None,
    })
    .unwrap();
    c.read_reply().unwrap();
    h.plane.take().unwrap().shutdown();
    let mut rest = Vec::new();
    // Closed: reading ends (maybe after watch lines already in flight).
    let mut stream = UnixStream::connect(&h.socket);
    assert!(stream.is_err(), "still accepting after shutdown");
    let _ = stream.as_mut().map(|s| s.read_to_end(&mut rest));
    while let Ok(Some(_)) = c.read_line() {}
}

#[test]
fn a_key_given_twice_is_refused_not_resolved() {
    // serde_json keeps the last `cmd`: this would be an `arm`.
    let (_, e) = err_of(r#"{"v":1,"cmd":"status","cmd":"arm"}"#);
    assert_eq!(e.kind, ReplyErrorKind::Malformed);
    assert!(e.message.contains("duplicate key `cmd`"), "{}", e.message);
    let (_, e) =
        err_of(r#"{"v":1,"cmd":"reference_set","reference":{"kind":"d4","scale":0.1,"scale":9}}"#);
    assert_eq!(e.kind, ReplyErrorKind::Malformed);
}
