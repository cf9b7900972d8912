//! The real daemon's socket under random bytes, oversized lines, unknown and malformed
//! requests and clients that stop mid-line: every reply is a well-formed error (or a valid
//! answer), nothing crashes or stalls, and afterwards status still answers while the loop's
//! heartbeat advances.

#[path = "operator_harness/mod.rs"]
mod harness;

use std::io::Write;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use eha_daemon::control_plane::protocol::{self, ReplyErrorKind};
use eha_daemon::control_plane::{Client, ClientError, OperatorCommand};
use harness::{Daemon, Options, start};
use proptest::prelude::*;
use proptest::test_runner::TestRunner;

/// Small, so that oversized lines are cheap to make.
const MAX_REQUEST: usize = 512;

/// The group the tests use for the operator: one the test process is not in (unless root),
/// so that mutating requests among the random ones are refused, not carried out.
const OPERATOR_GID: &str = "47021";

/// Sends `bytes` on a fresh connection, closes the sending half and reads what comes back
/// until the server closes; every line must be a reply the protocol defines.
fn throw(d: &Daemon, bytes: &[u8]) -> Vec<protocol::Reply> {
    let mut c = Client::connect(&d.socket, Some(Duration::from_secs(20))).unwrap();
    let _ = c.send_raw(bytes);
    let _ = c.finish_sending();
    let mut replies = Vec::new();
    loop {
        match c.read_line() {
            Ok(Some(line)) => replies.push(
                protocol::parse_reply(line.trim_end())
                    .unwrap_or_else(|e| panic!("unreadable reply {line:?}: {e}")),
            ),
            Ok(None) => break,
            // The server closed first (after an oversized line) while we were still sending.
            Err(ClientError::Io { message, .. }) if message.contains("reset") => break,
            Err(e) => panic!("{e}"),
        }
    }
    replies
}

fn request_text() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        // Random bytes, with and without newlines.
        proptest::collection::vec(any::<u8>(), 0..2000),
        // Printable junk lines.
        proptest::collection::vec("[ -~]{0,80}", 1..5)
            .prop_map(|l| (l.join("\n") + "\n").into_bytes()),
        // Unknown commands and versions.
        ("[a-z_]{0,16}", 0u32..4)
            .prop_map(|(c, v)| format!("{{\"v\":{v},\"cmd\":\"{c}\"}}\n").into_bytes()),
        // Known commands with junk parameters.
        (
            proptest::sample::select(protocol::COMMANDS.to_vec()),
            "[a-z]{1,6}",
            any::<i64>()
        )
            .prop_map(
                |(c, k, n)| format!("{{\"v\":1,\"cmd\":\"{c}\",\"{k}\":{n}}}\n").into_bytes()
            ),
        // Oversized lines.
        (MAX_REQUEST + 1..4 * MAX_REQUEST).prop_map(|n| {
            let mut v = b"{\"v\":1,\"cmd\":\"status\",\"pad\":\"".to_vec();
            v.resize(n, b'x');
            v.extend_from_slice(b"\"}\n");
            v
        }),
    ]
}

#[test]
fn random_requests_get_errors_nothing_stalls_and_the_loop_runs() {
    // SAFETY: getgid has no preconditions.
    let gid = unsafe { libc::getgid() };
    let d = start(&Options {
        operator_group: Some(OPERATOR_GID.into()),
        viewer_group: Some(gid.to_string()),
        max_request_bytes: Some(MAX_REQUEST),
        ..Options::default()
    });
    let mut runner = TestRunner::new(ProptestConfig {
        cases: 96,
        failure_persistence: None,
        ..ProptestConfig::default()
    });
    let kinds = std::cell::RefCell::new(std::collections::BTreeMap::<String, u32>::new());
    runner
        .run(&request_text(), |bytes| {
            for r in throw(&d, &bytes) {
                if let Err(e) = &r.result {
                    prop_assert!(!e.message.is_empty());
                    if e.kind == ReplyErrorKind::Oversized {
                        prop_assert!(bytes.len() > MAX_REQUEST);
                    }
                    *kinds
                        .borrow_mut()
                        .entry(format!("{:?}", e.kind))
                        .or_default() += 1;
                }
            }
            if !harness::is_root() {
                // Mutating requests among the random ones were all refused.
                let s = d.status();
                prop_assert_eq!(s["lifecycle"].as_str(), Some("inactive"));
            }
            Ok(())
        })
        .unwrap();
    println!("error replies by kind: {:?}", kinds.borrow());

    // Clients that send half a line and hold the connection, and one that never reads.
    let mut held = Vec::new();
    for _ in 0..10 {
        let mut s = UnixStream::connect(&d.socket).unwrap();
        s.write_all(br#"{"v":1,"cmd":"sta"#).unwrap();
        held.push(s);
    }
    let mut deaf = UnixStream::connect(&d.socket).unwrap();
    deaf.write_all(b"{\"v\":1,\"cmd\":\"watch\",\"hz\":1000}\n")
        .unwrap();
    // An oversized line closes its connection after the error.
    let mut big = vec![b'a'; MAX_REQUEST + 10];
    big.push(b'\n');
    let replies = throw(&d, &big);
    assert_eq!(replies.len(), 1);
    assert_eq!(
        replies[0].result.as_ref().unwrap_err().kind,
        ReplyErrorKind::Oversized
    );

    let mut c = d.client();
    let before = c.call(&OperatorCommand::Status).unwrap()["heartbeat"]
        .as_u64()
        .unwrap();
    d.wait_heartbeat_past(before);
    let stats = c.call(&OperatorCommand::Stats).unwrap();
    println!("after the fuzz: {stats}");
    drop(held);
    drop(deaf);
}
