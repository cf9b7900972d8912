//! Access control of the control socket through real processes: clients outside the operator
//! group can read but not move the rig; clients outside both groups are refused with the
//! group they need. As root the clients run as other uids/gids; otherwise the test's own gid
//! plays the viewer.

#[path = "operator_harness/mod.rs"]
mod harness;

use std::process::Output;

use harness::{Daemon, Options, as_user, ehactl_cmd, is_root, start, stderr};

const OPERATOR_GID: u32 = 47_011;
const VIEWER_GID: u32 = 47_012;

fn ehactl_as(d: &Daemon, uid: u32, gid: u32, groups: &[u32], args: &[&str]) -> Output {
    let mut cmd = ehactl_cmd(&d.socket, args);
    as_user(&mut cmd, uid, gid, groups);
    cmd.output().expect("ehactl runs")
}

fn lifecycle(d: &Daemon) -> String {
    d.status()["lifecycle"].as_str().unwrap().to_string()
}

fn assert_refused(o: &Output, needs: &str) {
    assert_eq!(o.status.code(), Some(1), "not refused: {}", stderr(o));
    let e = stderr(o);
    assert!(e.contains("not permitted") && e.contains(needs), "{e}");
}

#[test]
fn viewers_read_but_cannot_arm_or_switch_and_outsiders_get_the_reason() {
    if !is_root() {
        return viewer_without_root();
    }
    let d = start(&Options {
        operator_group: Some(OPERATOR_GID.to_string()),
        viewer_group: Some(VIEWER_GID.to_string()),
        ..Options::default()
    });
    let needs_operator = format!("operator group gid {OPERATOR_GID}");
    let needs_viewer = format!("viewer group gid {VIEWER_GID}");

    // A viewer by primary group.
    let (vu, vg) = (48_001, VIEWER_GID);
    for verb in [
        &["status"][..],
        &["status", "--json"],
        &["stats"],
        &["controller", "list"],
        &["watch", "--count", "2", "--hz", "50"],
    ] {
        let o = ehactl_as(&d, vu, vg, &[], verb);
        assert!(o.status.success(), "viewer {verb:?}: {}", stderr(&o));
    }
    for verb in [
        &["arm"][..],
        &["controller", "set", "pid"],
        &["reference", "set", "d4", "--scale", "0.2"],
        &["gains", "reload"],
        &["record", "start"],
        &["shutdown"],
        &["estop"],
    ] {
        assert_refused(&ehactl_as(&d, vu, vg, &[], verb), &needs_operator);
    }
    assert_eq!(lifecycle(&d), "inactive");

    // In neither group: even status is refused, naming the groups.
    let o = ehactl_as(&d, 48_002, 48_002, &[], &["status"]);
    assert_refused(&o, &needs_viewer);
    assert_refused(
        &ehactl_as(&d, 48_002, 48_002, &[], &["arm"]),
        &needs_operator,
    );

    // An operator by supplementary group (SO_PEERGROUPS) and one by primary group.
    let o = ehactl_as(&d, 48_003, 48_003, &[OPERATOR_GID], &["arm"]);
    assert!(
        o.status.success(),
        "operator (supplementary): {}",
        stderr(&o)
    );
    assert_eq!(lifecycle(&d), "armed");
    let o = ehactl_as(&d, 48_004, OPERATOR_GID, &[], &["disarm"]);
    assert!(o.status.success(), "operator (primary): {}", stderr(&o));
    assert_eq!(lifecycle(&d), "inactive");
    // A viewer with a supplementary viewer group.
    let o = ehactl_as(&d, 48_005, 48_005, &[VIEWER_GID], &["status"]);
    assert!(o.status.success(), "{}", stderr(&o));

    // The loop ran throughout.
    let beat = d.status()["heartbeat"].as_u64().unwrap();
    d.wait_heartbeat_past(beat);
}

/// Without root: the test's own gid is the viewer group, an unused gid the operator group.
fn viewer_without_root() {
    // SAFETY: getgid has no preconditions.
    let gid = unsafe { libc::getgid() };
    let d = start(&Options {
        operator_group: Some(OPERATOR_GID.to_string()),
        viewer_group: Some(gid.to_string()),
        ..Options::default()
    });
    let o = d.ehactl(&["status"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_refused(
        &d.ehactl(&["arm"]),
        &format!("operator group gid {OPERATOR_GID}"),
    );
    assert_refused(
        &d.ehactl(&["controller", "set", "pid"]),
        &format!("operator group gid {OPERATOR_GID}"),
    );
}

#[test]
fn group_names_in_the_configuration_resolve() {
    // "root" exists on every Linux host (gid 0); "nogroup"-style names vary, so only root.
    let d = start(&Options {
        operator_group: Some("root".into()),
        viewer_group: Some("no-such-group-eha".into()),
        ..Options::default()
    });
    let hello = d
        .client()
        .call(&eha_daemon::control_plane::OperatorCommand::Hello)
        .unwrap();
    // SAFETY: getgid has no preconditions.
    let in_root_group = unsafe { libc::getgid() } == 0;
    if is_root() || in_root_group {
        assert_eq!(hello["role"], "operator", "{hello}");
    } else {
        assert_eq!(hello["role"], "none", "{hello}");
    }
    if is_root() {
        // A user in no configured group is told the viewer group does not exist here.
        let o = ehactl_as(&d, 48_006, 48_006, &[], &["status"]);
        assert_refused(&o, "no such group on this host");
    }
}
