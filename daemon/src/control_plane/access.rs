//! Who may do what: the peer's credentials from the kernel (SO_PEERCRED, SO_PEERGROUPS) against
//! `[control] operator_group` and `viewer_group`.

use std::ffi::{CStr, CString};
use std::os::fd::RawFd;

use serde::{Deserialize, Serialize};

use super::protocol::{Access, ErrorBody, OperatorCommand, ReplyErrorKind};

/// What a client may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// In neither group: may only say hello.
    None,
    Viewer,
    Operator,
}

/// The connecting process as the kernel reported it at connect time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    pub uid: u32,
    pub gid: u32,
    pub pid: Option<i32>,
    /// Primary gid first, then the supplementary groups.
    pub groups: Vec<u32>,
}

/// A group of the configuration, resolved once at start.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GroupSpec {
    /// As configured: a name or a numeric gid.
    pub configured: String,
    /// `None`: no such group on this host (then only root has the role it grants).
    pub gid: Option<u32>,
}

impl GroupSpec {
    pub fn resolve(configured: &str) -> GroupSpec {
        let gid = match configured.parse::<u32>() {
            Ok(gid) => Some(gid),
            Err(_) => group_gid(configured),
        };
        GroupSpec {
            configured: configured.to_string(),
            gid,
        }
    }

    fn describe(&self) -> String {
        match self.gid {
            Some(gid) if self.configured == gid.to_string() => format!("gid {gid}"),
            Some(gid) => format!("{} (gid {gid})", self.configured),
            None => format!("{} (no such group on this host)", self.configured),
        }
    }
}

/// The two groups of `[control]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Policy {
    pub operator: GroupSpec,
    pub viewer: GroupSpec,
}

impl Policy {
    pub fn from_config(cfg: &eha_config::ControlConfig) -> Policy {
        Policy {
            operator: GroupSpec::resolve(&cfg.operator_group),
            viewer: GroupSpec::resolve(&cfg.viewer_group),
        }
    }

    pub fn role(&self, peer: &Peer) -> Role {
        let member = |g: &GroupSpec| g.gid.is_some_and(|gid| peer.groups.contains(&gid));
        if peer.uid == 0 || member(&self.operator) {
            Role::Operator
        } else if member(&self.viewer) {
            Role::Viewer
        } else {
            Role::None
        }
    }

    /// `Ok` when `role` may send `command`; otherwise the refusal, naming the group needed.
    pub fn check(
        &self,
        peer: &Peer,
        role: Role,
        command: &OperatorCommand,
    ) -> Result<(), ErrorBody> {
        let needed = match command.access() {
            Access::Open => return Ok(()),
            Access::View if role >= Role::Viewer => return Ok(()),
            Access::Operate if role >= Role::Operator => return Ok(()),
            Access::View => format!(
                "the viewer group {} or the operator group {}",
                self.viewer.describe(),
                self.operator.describe()
            ),
            Access::Operate => format!("the operator group {}", self.operator.describe()),
        };
        Err(ErrorBody::new(
            ReplyErrorKind::NotPermitted,
            format!(
                "not permitted: `{}` needs {needed}; uid {} is in groups {:?}",
                command.name(),
                peer.uid,
                peer.groups
            ),
        ))
    }
}

/// The peer of a connected Unix socket. `SO_PEERGROUPS` gives the groups of the connecting
/// process itself; where the kernel lacks it, the user's groups come from the group database.
pub fn peer(fd: RawFd, uid: u32, gid: u32, pid: Option<i32>) -> Peer {
    let supplementary = peer_groups(fd).unwrap_or_else(|| user_groups(uid, gid));
    let mut groups = vec![gid];
    for g in supplementary {
        if !groups.contains(&g) {
            groups.push(g);
        }
    }
    Peer {
        uid,
        gid,
        pid,
        groups,
    }
}

// SO_PEERGROUPS (Linux 4.13) is 59 in asm-generic; the architectures listed have that value.
#[cfg(all(
    target_os = "linux",
    any(
        target_arch = "x86_64",
        target_arch = "x86",
        target_arch = "aarch64",
        target_arch = "arm",
        target_arch = "riscv64",
        target_arch = "loongarch64",
        target_arch = "powerpc64",
        target_arch = "s390x"
    )
))]
fn peer_groups(fd: RawFd) -> Option<Vec<u32>> {
    const SO_PEERGROUPS: libc::c_int = 59;
    let mut groups: Vec<libc::gid_t> = vec![0; 64];
    for _ in 0..4 {
        let mut len = (groups.len() * std::mem::size_of::<libc::gid_t>()) as libc::socklen_t;
        // SAFETY: the buffer is valid for `len` bytes; the kernel writes at most `len` bytes
        // and sets `len` to the size it needs (ERANGE) or wrote.
        let rc = unsafe {
            libc::getsockopt(
                fd,
                libc::SOL_SOCKET,
                SO_PEERGROUPS,
                groups.as_mut_ptr().cast(),
                &mut len,
            )
        };
        let n = len as usize / std::mem::size_of::<libc::gid_t>();
        if rc == 0 {
            groups.truncate(n);
            return Some(groups);
        }
        if std::io::Error::last_os_error().raw_os_error() == Some(libc::ERANGE) && n > groups.len()
        {
            groups.resize(n, 0);
            continue;
        }
        return None;
    }
    None
}

#[cfg(not(all(
    target_os = "linux",
    any(
        target_arch = "x86_64",
        target_arch = "x86",
        target_arch = "aarch64",
        target_arch = "arm",
        target_arch = "riscv64",
        target_arch = "loongarch64",
        target_arch = "powerpc64",
        target_arch = "s390x"
    )
)))]
fn peer_groups(_fd: RawFd) -> Option<Vec<u32>> {
    None
}

/// Calls a `get*_r` function with a growing buffer (ERANGE means "larger buffer").
fn with_buffer(mut call: impl FnMut(&mut Vec<libc::c_char>) -> libc::c_int) -> bool {
    let mut buf: Vec<libc::c_char> = vec![0; 1024];
    loop {
        match call(&mut buf) {
            0 => return true,
            libc::ERANGE if buf.len() < 1 << 20 => {
                let n = buf.len() * 2;
                buf.resize(n, 0);
            }
            _ => return false,
        }
    }
}

/// The gid of a group name, from the group database.
pub fn group_gid(name: &str) -> Option<u32> {
    let cname = CString::new(name).ok()?;
    // SAFETY: zeroed `group` is a valid out-parameter; the buffer outlives the call and
    // `result` points into `grp` only.
    let mut grp: libc::group = unsafe { std::mem::zeroed() };
    let mut result: *mut libc::group = std::ptr::null_mut();
    let found = with_buffer(|buf| unsafe {
        libc::getgrnam_r(
            cname.as_ptr(),
            &mut grp,
            buf.as_mut_ptr(),
            buf.len(),
            &mut result,
        )
    });
    (found && !result.is_null()).then_some(grp.gr_gid)
}

/// The user name of a uid, from the user database.
fn user_name(uid: u32) -> Option<CString> {
    // SAFETY: as in `group_gid`; the name is copied out while the buffer lives.
    let mut pwd: libc::passwd = unsafe { std::mem::zeroed() };
    let mut result: *mut libc::passwd = std::ptr::null_mut();
    let mut name = None;
    with_buffer(|buf| {
        let rc =
            unsafe { libc::getpwuid_r(uid, &mut pwd, buf.as_mut_ptr(), buf.len(), &mut result) };
        if rc == 0 && !result.is_null() && !pwd.pw_name.is_null() {
            name = Some(unsafe { CStr::from_ptr(pwd.pw_name) }.to_owned());
        }
        rc
    });
    name
}

/// The groups of the user `uid` (with `gid` as its primary group), from the group database;
/// empty for a uid without a user entry.
pub fn user_groups(uid: u32, gid: u32) -> Vec<u32> {
    let Some(name) = user_name(uid) else {
        return Vec::new();
    };
    let mut groups: Vec<libc::gid_t> = vec![0; 64];
    for _ in 0..8 {
        let mut n = groups.len() as libc::c_int;
        // SAFETY: `groups` holds `n` entries; getgrouplist writes at most `n` and sets `n`.
        let rc = unsafe { libc::getgrouplist(name.as_ptr(), gid, groups.as_mut_ptr(), &mut n) };
        if rc >= 0 {
            groups.truncate(n.max(0) as usize);
            return groups;
        }
        let want = (n.max(0) as usize).max(groups.len() * 2);
        groups.resize(want, 0);
    }
    Vec::new()
}
