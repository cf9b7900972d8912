//! The control plane of a real `ehad serve` against the clients of issue 10: requests naming
//! FIFOs, devices and files outside the configured directories, users outside the groups
//! filling the socket, duplicate keys, out-of-range references, a fake server; and a fuzz run
//! of concurrent hostile clients while an operator's e-stop must land within two loop periods
//! of its request (counted in ticks, in lockstep). Parts that need other uids run as root only.

#[path = "operator_harness/mod.rs"]
mod harness;

use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::Command as Process;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use eha_daemon::control_plane::protocol::{self, ReplyErrorKind};
use eha_daemon::control_plane::{Client, ClientError, OperatorCommand};
use eha_tests::ChildGuard;
use harness::{Daemon, Options, PATIENCE, as_user, ehactl_cmd, is_root, start, stderr, stdout};

const OPERATOR_GID: u32 = 47_031;
const VIEWER_GID: u32 = 47_032;

/// A daemon whose request files must come from `<dir>/refs` and `<dir>/gains`.
fn daemon_with_dirs(idle_timeout_s: Option<u64>) -> (Daemon, tempfile::TempDir) {
    let files = tempfile::tempdir().unwrap();
    for d in ["refs", "gains"] {
        std::fs::create_dir(files.path().join(d)).unwrap();
    }
    std::fs::set_permissions(files.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let d = start(&Options {
        operator_group: Some(OPERATOR_GID.to_string()),
        viewer_group: Some(VIEWER_GID.to_string()),
        reference_dirs: Some(vec![files.path().join("refs").display().to_string()]),
        gains_dirs: Some(vec![files.path().join("gains").display().to_string()]),
        idle_timeout_s,
        ..Options::default()
    });
    (d, files)
}

fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.display().to_string()).unwrap();
    // SAFETY: a valid C string.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0, "mkfifo");
}

/// A raw request line on its own connection; the reply is not awaited.
fn fire(d: &Daemon, line: &str) -> UnixStream {
    let mut s = UnixStream::connect(&d.socket).unwrap();
    s.write_all(line.as_bytes()).unwrap();
    s.write_all(b"\n").unwrap();
    s
}

/// One raw request line, its one reply.
fn ask(d: &Daemon, line: &str) -> protocol::Reply {
    let mut c = d.client();
    c.send_raw(format!("{line}\n").as_bytes()).unwrap();
    let reply = c.read_line().unwrap().expect("a reply");
    protocol::parse_reply(reply.trim_end()).unwrap()
}

fn refusal(r: protocol::Reply) -> protocol::ErrorBody {
    r.result.expect_err("refused")
}

fn lifecycle(d: &Daemon) -> String {
    d.status()["lifecycle"].as_str().unwrap().to_string()
}

fn ok(d: &Daemon, args: &[&str]) -> String {
    harness::ok(d, args)
}

fn csv_request(path: &Path) -> String {
    format!(
        r#"{{"v":1,"cmd":"reference_set","reference":{{"kind":"csv","path":"{}"}}}}"#,
        path.display()
    )
}

fn gains_request(path: &Path) -> String {
    format!(
        r#"{{"v":1,"cmd":"controller_set","name":"pid","gains":"{}"}}"#,
        path.display()
    )
}

/// Item 1: FIFOs as reference and gains files, more of them than the daemon has workers,
/// and still the e-stop, the disarm and a viewer's status answer at once.
#[test]
fn requests_stuck_on_fifos_never_block_the_estop_or_status() {
    let (d, files) = daemon_with_dirs(None);
    let refs = files.path().join("refs");
    let gains = files.path().join("gains");
    mkfifo(&refs.join("f.csv"));
    mkfifo(&gains.join("f.toml"));
    std::os::unix::fs::symlink("/dev/zero", refs.join("zero.csv")).unwrap();
    ok(&d, &["arm"]);
    let mut held = Vec::new();
    for _ in 0..6 {
        held.push(fire(&d, &csv_request(&refs.join("f.csv"))));
        held.push(fire(&d, &gains_request(&gains.join("f.toml"))));
        held.push(fire(&d, &csv_request(&refs.join("zero.csv"))));
    }
    // The e-stop through ehactl, as the issue did it: answered, and latched.
    let o = d.ehactl(&["estop"]);
    assert!(
        o.status.success(),
        "estop: {}\n{}",
        stderr(&o),
        d.log_text()
    );
    let s = d.status();
    assert_eq!(s["lifecycle"], "fault", "{s}");
    assert_eq!(s["trip"]["reason"], "e_stop", "{s}");
    // The FIFO and the device were refused for what they are, by name.
    for mut c in held.drain(..).take(3) {
        let mut line = String::new();
        c.set_read_timeout(Some(PATIENCE)).unwrap();
        BufReader::new(&mut c).read_line(&mut line).unwrap();
        let e = refusal(protocol::parse_reply(line.trim_end()).unwrap());
        assert_eq!(e.kind, ReplyErrorKind::BadRequest, "{e:?}");
        assert!(
            e.message.contains("FIFO") || e.message.contains("beneath"),
            "{}",
            e.message
        );
    }
    if is_root() {
        let mut viewer = ehactl_cmd(&d.socket, &["status"]);
        as_user(&mut viewer, 48_101, 48_101, &[VIEWER_GID]);
        let o = viewer.output().unwrap();
        assert!(o.status.success(), "viewer status: {}", stderr(&o));
    }
}

/// Item 3: files outside the configured directories, symlinks out of them, relative paths
/// and files that are not CSV: refused by file and problem, never quoting the file.
#[test]
fn request_files_come_only_from_the_configured_dirs_and_are_never_quoted() {
    let (d, files) = daemon_with_dirs(None);
    let refs = files.path().join("refs");
    let secret = files.path().join("secret.csv");
    std::fs::write(&secret, "SECRET-LINE:x:1\n").unwrap();
    std::os::unix::fs::symlink(&secret, refs.join("link.csv")).unwrap();
    std::fs::write(refs.join("bad.csv"), "SECRET-HEADER,r\n0,0\n").unwrap();
    std::fs::write(refs.join("num.csv"), "t,r\n0,SECRET-VALUE\n").unwrap();
    ok(&d, &["arm"]);
    let shadow = Path::new("/etc/shadow");
    let cases: [(&Path, &str); 5] = [
        (&secret, "beneath one of the directories"),
        (&refs.join("link.csv"), "stays beneath"),
        (&refs.join("bad.csv"), "line 1"),
        (&refs.join("num.csv"), "not a number"),
        (shadow, "beneath one of the directories"),
    ];
    for (path, why) in cases {
        if !path.exists() {
            continue;
        }
        let o = d.ehactl(&["reference", "set", "csv", path.to_str().unwrap()]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{e}");
        assert!(
            e.contains(why) && e.contains(&path.display().to_string()),
            "{e}"
        );
        assert!(!e.contains("SECRET") && !e.contains("root:"), "{e}");
    }
    let o = d.ehactl(&["controller", "set", "pid", "--gains", "/proc/self/environ"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("gains_dirs") && !e.contains("PATH="), "{e}");
    let e = refusal(ask(&d, &csv_request(Path::new("refs/ok.csv"))));
    assert!(e.message.contains("absolute"), "{}", e.message);
    // A good file beneath the directory is taken.
    std::fs::write(refs.join("ok.csv"), "t,r\n0,0\n1,0.001\n2,0.002\n").unwrap();
    ok(
        &d,
        &[
            "reference",
            "set",
            "csv",
            refs.join("ok.csv").to_str().unwrap(),
        ],
    );
}

/// Item 8: a sine the rig cannot follow is refused, naming the field and the range.
#[test]
fn sine_frequencies_beyond_what_the_loop_and_the_piston_allow_are_refused() {
    let d = start(&Options::default());
    ok(&d, &["arm"]);
    for f in ["1e308", "499.9", "30"] {
        let o = d.ehactl(&[
            "reference",
            "set",
            "sine",
            "--amplitude",
            "0.001",
            "--freq",
            f,
        ]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "--freq {f}: {e}");
        assert!(
            e.contains("reference.freq_hz") && e.contains("Nyquist (500 Hz)"),
            "{e}"
        );
    }
    assert_eq!(lifecycle(&d), "armed");
}

/// Item 10: a key given twice is refused, and the rig is not armed.
#[test]
fn duplicate_keys_never_arm_the_rig() {
    let d = start(&Options::default());
    let e = refusal(ask(&d, r#"{"v":1,"cmd":"status","cmd":"arm"}"#));
    assert_eq!(e.kind, ReplyErrorKind::Malformed);
    assert!(e.message.contains("duplicate key `cmd`"), "{}", e.message);
    assert_eq!(lifecycle(&d), "inactive");
}

/// Python holding `n` connections to `socket` as `uid`, until killed.
fn hold_connections(socket: &Path, uid: u32, n: usize) -> ChildGuard {
    let script = "import socket,sys,time\n\
        ss=[]\n\
        for _ in range(int(sys.argv[2])):\n\
        \x20   s=socket.socket(socket.AF_UNIX); s.connect(sys.argv[1]); ss.append(s)\n\
        print('held', flush=True)\n\
        time.sleep(600)\n";
    let mut cmd = Process::new("/usr/bin/python3");
    cmd.args(["-c", script]).arg(socket).arg(n.to_string());
    as_user(&mut cmd, uid, uid, &[]);
    let mut child = ChildGuard::spawn_with_lines(&mut cmd);
    assert_eq!(child.next_line(PATIENCE).trim(), "held");
    child
}

/// Item 2: users in no group holding connections cannot lock out an operator or root, get
/// `busy` (not a broken pipe) beyond their share, and idle connections are closed.
#[test]
fn outsiders_cannot_fill_the_socket_and_idle_connections_close() {
    if !is_root() {
        return; // needs other uids
    }
    let (d, _files) = daemon_with_dirs(Some(2));
    let mut holders: Vec<ChildGuard> = (0..4)
        .map(|i| hold_connections(&d.socket, 48_200 + i, 16))
        .collect();
    let mut op = ehactl_cmd(&d.socket, &["estop"]);
    as_user(&mut op, 48_210, 48_210, &[OPERATOR_GID]);
    let o = op.output().unwrap();
    assert!(o.status.success(), "operator's estop: {}", stderr(&o));
    ok(&d, &["status"]);
    // One of those users asking for one more: told busy.
    let mut more = ehactl_cmd(&d.socket, &["status"]);
    as_user(&mut more, 48_200, 48_200, &[]);
    let e = stderr(&more.output().unwrap());
    assert!(e.contains("busy") && !e.contains("Broken pipe"), "{e}");
    holders.clear(); // killed and reaped
    // A connection that says nothing is closed with a reason.
    let mut c = Client::connect(&d.socket, Some(PATIENCE)).unwrap();
    let line = c.read_line().unwrap().expect("a reason before the close");
    let e = refusal(protocol::parse_reply(line.trim_end()).unwrap());
    assert_eq!(e.kind, ReplyErrorKind::Timeout);
    assert_eq!(c.read_line().unwrap(), None);
}

/// Item 11: a server running as another user is not believed.
#[test]
fn ehactl_does_not_trust_a_server_of_another_user() {
    if !is_root() {
        return; // needs another uid for the fake server
    }
    let dir = tempfile::tempdir().unwrap();
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o1777)).unwrap();
    let socket = dir.path().join("ehad.sock");
    let script = "import socket,sys\n\
        l=socket.socket(socket.AF_UNIX); l.bind(sys.argv[1]); l.listen(4)\n\
        print('listening', flush=True)\n\
        while True:\n\
        \x20   c,_=l.accept()\n\
        \x20   try: c.recv(4096); c.sendall(b'{\"v\":1,\"id\":1,\"ok\":{}}\\n')\n\
        \x20   except OSError: pass\n\
        \x20   c.close()\n";
    let mut cmd = Process::new("/usr/bin/python3");
    cmd.args(["-c", script]).arg(&socket);
    as_user(&mut cmd, 48_300, 48_300, &[]);
    let mut fake = ChildGuard::spawn_with_lines(&mut cmd);
    fake.next_line(PATIENCE);
    let o = ehactl_cmd(&socket, &["estop"]).output().unwrap();
    drop(fake); // killed and reaped
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("uid 48300"), "{}", stderr(&o));
    assert!(!stdout(&o).contains("e-stop latched"));
}

/// A small xorshift generator (deterministic per seed).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

/// One hostile client's work until `stop`: garbage, pipelined reads it never takes, FIFO
/// loads, half lines, connect-and-leave.
fn hostile(
    socket: PathBuf,
    fifo_csv: PathBuf,
    fifo_gains: PathBuf,
    seed: u64,
    stop: Arc<AtomicBool>,
) {
    let mut rng = Rng(seed);
    while !stop.load(Ordering::Relaxed) {
        let Ok(mut s) = UnixStream::connect(&socket) else {
            continue;
        };
        let _ = s.set_write_timeout(Some(Duration::from_millis(200)));
        let bytes: Vec<u8> = match rng.next() % 6 {
            0 => (0..rng.next() % 3000).map(|_| rng.next() as u8).collect(),
            1 => r#"{"v":1,"cmd":"status"}"#.repeat(200).replace("}{", "}\n{").into_bytes(),
            2 => format!("{}\n", csv_request(&fifo_csv)).into_bytes(),
            3 => format!("{}\n", gains_request(&fifo_gains)).into_bytes(),
            4 => br#"{"v":1,"cmd":"watch","hz":1000}"#.to_vec(),
            _ => br#"{"v":1,"cmd":"status","cmd":"arm","#.to_vec(),
        };
        let _ = s.write_all(&bytes);
        let _ = s.write_all(b"\n");
        // Keep some connections (unread) for a while, drop others at once.
        if rng.next().is_multiple_of(2) {
            std::thread::sleep(Duration::from_millis(rng.next() % 50));
        }
    }
}

/// The fuzz run: hostile clients throughout, and each time an operator's e-stop lands within
/// two loop periods of the period at which the daemon read it.
#[test]
fn an_operators_estop_lands_within_two_periods_under_hostile_clients() {
    let (d, files) = daemon_with_dirs(None);
    let fifo_csv = files.path().join("refs/f.csv");
    let fifo_gains = files.path().join("gains/f.toml");
    mkfifo(&fifo_csv);
    mkfifo(&fifo_gains);
    let stop = Arc::new(AtomicBool::new(false));
    let threads: Vec<_> = (0..8u64)
        .map(|i| {
            let (s, c, g, stop) = (
                d.socket.clone(),
                fifo_csv.clone(),
                fifo_gains.clone(),
                stop.clone(),
            );
            std::thread::spawn(move || hostile(s, c, g, 0x9e37_79b9_7f4a_7c15 ^ i, stop))
        })
        .collect();
    let mut operator = d.client();
    for round in 0..10 {
        operator.call(&OperatorCommand::Arm).unwrap();
        let done = operator.call(&OperatorCommand::Estop).unwrap();
        let requested = done["requested_at_tick"].as_u64().expect("stamped");
        let s = operator.call(&OperatorCommand::Status).unwrap();
        let trip = &s["trip"];
        assert_eq!(trip["reason"], "e_stop", "round {round}: {s}");
        let safe = trip["safe_at_tick"].as_u64().unwrap();
        assert!(
            safe <= requested + 2,
            "round {round}: e-stop read at period {requested}, safe only at {safe}"
        );
        operator.call(&OperatorCommand::Reset).unwrap();
    }
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        t.join().unwrap();
    }
    // The loop ran throughout and still answers.
    let beat = d.status()["heartbeat"].as_u64().unwrap();
    d.wait_heartbeat_past(beat);
    match Client::connect(&d.socket, Some(PATIENCE)).map(|mut c| c.call(&OperatorCommand::Hello)) {
        Ok(Ok(_)) => {}
        Ok(Err(ClientError::Refused(e))) => panic!("{e}"),
        other => panic!("{other:?}"),
    }
}
