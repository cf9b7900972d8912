use std::ffi::OsStr;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use super::*;

/// A datagram socket the test binds, standing in for systemd's; unique per test.
struct Manager {
    socket: UnixDatagram,
    name: String,
    path: Option<std::path::PathBuf>,
}

fn unique(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "eha-notify-{}-{}-{tag}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

impl Manager {
    fn abstract_socket(tag: &str) -> Manager {
        let name = unique(tag);
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let socket = UnixDatagram::bind_addr(&addr).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        Manager {
            socket,
            name: format!("@{name}"),
            path: None,
        }
    }

    fn path_socket(tag: &str) -> Manager {
        let path = std::env::temp_dir().join(unique(tag));
        let socket = UnixDatagram::bind(&path).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        Manager {
            socket,
            name: path.display().to_string(),
            path: Some(path),
        }
    }

    /// The next datagram; panics after the 10 s read timeout (a hung test, not a timing check).
    fn recv(&self) -> String {
        let mut buf = [0u8; 4096];
        let n = self.socket.recv(&mut buf).expect("no datagram within 10 s");
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }

    fn notifier(&self, usec: Option<&str>) -> Notifier {
        let pid = std::process::id().to_string();
        Notifier::from_vars(
            OsStr::new(&self.name),
            usec.map(OsStr::new),
            Some(OsStr::new(&pid)),
        )
        .unwrap()
    }
}

impl Drop for Manager {
    fn drop(&mut self) {
        if let Some(p) = &self.path {
            let _ = std::fs::remove_file(p);
        }
    }
}

#[test]
fn ready_status_and_stopping_arrive_on_a_path_socket() {
    let m = Manager::path_socket("path");
    let n = m.notifier(None);
    n.ready("loop running, SCHED_FIFO 80");
    assert_eq!(m.recv(), "READY=1\nSTATUS=loop running, SCHED_FIFO 80\n");
    n.status("armed");
    assert_eq!(m.recv(), "STATUS=armed\n");
    n.stopping();
    assert_eq!(m.recv(), "STOPPING=1\n");
    n.watchdog();
    assert_eq!(m.recv(), "WATCHDOG=1\n");
    assert_eq!(n.watchdog_interval(), None);
}

#[test]
fn abstract_sockets_work_and_status_stays_on_one_line() {
    let m = Manager::abstract_socket("abs");
    let n = m.notifier(Some("1500000"));
    assert_eq!(n.watchdog_interval(), Some(Duration::from_millis(1500)));
    n.status("two\nlines");
    assert_eq!(m.recv(), "STATUS=two lines\n");
    // A clone shares the socket.
    n.clone().ready("x");
    assert_eq!(m.recv(), "READY=1\nSTATUS=x\n");
}

#[test]
fn the_watchdog_is_petted_only_while_the_heartbeat_advances() {
    let m = Manager::abstract_socket("wd");
    // 40 ms: pings every 20 ms; the test waits for messages, never for a duration.
    let n = m.notifier(Some("40000"));
    let heartbeat = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let advancing = Arc::new(AtomicBool::new(true));
    let ticker = {
        let (hb, adv, stop) = (heartbeat.clone(), advancing.clone(), stop.clone());
        std::thread::spawn(move || {
            while !stop.load(Ordering::Acquire) {
                if adv.load(Ordering::Acquire) {
                    hb.fetch_add(1, Ordering::AcqRel);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    };
    let wd = spawn_watchdog(n, heartbeat.clone(), stop.clone());

    // Advancing: pings arrive.
    for _ in 0..3 {
        assert_eq!(m.recv(), "WATCHDOG=1\n");
    }
    // Stalled: a status naming the stuck heartbeat, then no ping at all.
    advancing.store(false, Ordering::Release);
    let stalled = loop {
        let msg = m.recv();
        if msg != "WATCHDOG=1\n" {
            break msg;
        }
    };
    let at = heartbeat.load(Ordering::Acquire);
    assert_eq!(stalled, format!("STATUS=loop stalled at heartbeat {at}\n"));
    m.socket
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut buf = [0u8; 64];
    let quiet = m.socket.recv(&mut buf);
    assert!(
        quiet.is_err(),
        "a datagram while stalled: {:?}",
        String::from_utf8_lossy(&buf[..quiet.unwrap_or(0)])
    );
    m.socket
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    // Running again: pings resume, with a status saying so.
    advancing.store(true, Ordering::Release);
    assert_eq!(m.recv(), "WATCHDOG=1\n");
    assert_eq!(m.recv(), "STATUS=loop running again\n");
    stop.store(true, Ordering::Release);
    wd.join().unwrap();
    ticker.join().unwrap();
}

#[test]
fn no_watchdog_for_another_pid_or_without_an_interval() {
    let m = Manager::abstract_socket("pid");
    let n = Notifier::from_vars(
        OsStr::new(&m.name),
        Some(OsStr::new("40000")),
        Some(OsStr::new("1")),
    )
    .unwrap();
    assert_eq!(n.watchdog_interval(), None);
    let stop = Arc::new(AtomicBool::new(false));
    // Ends by itself although `stop` is never set.
    spawn_watchdog(n, Arc::new(AtomicU64::new(0)), stop)
        .join()
        .unwrap();
    assert_eq!(
        parse_watchdog(Some(OsStr::new("5")), None, 42).unwrap(),
        Some(Duration::from_micros(5))
    );
}

#[test]
fn bad_variables_name_the_variable_and_the_value() {
    let e = parse_watchdog(Some(OsStr::new("2s")), None, 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("WATCHDOG_USEC") && e.contains("\"2s\""), "{e}");
    let e = parse_watchdog(Some(OsStr::new("0")), None, 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("> 0"), "{e}");
    let e = parse_watchdog(Some(OsStr::new("10")), Some(OsStr::new("me")), 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("WATCHDOG_PID") && e.contains("\"me\""), "{e}");
    let e = Notifier::from_vars(OsStr::new("relative/sock"), None, None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("NOTIFY_SOCKET") && e.contains("relative/sock"),
        "{e}"
    );
    let e = Notifier::from_vars(OsStr::new("/nonexistent/eha.sock"), None, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/eha.sock"), "{e}");
}

/// `from_env` in a child process (this test binary again), so that no test here changes
/// the environment of the others.
#[test]
fn from_env_reads_notify_socket_and_watchdog_usec() {
    const CHILD: &str = "EHA_NOTIFY_TEST_CHILD";
    if std::env::var_os(CHILD).is_some() {
        let n = Notifier::from_env().expect("NOTIFY_SOCKET is set");
        n.ready(&format!("child {:?}", n.watchdog_interval()));
        return;
    }
    let m = Manager::abstract_socket("env");
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "notify::tests::from_env_reads_notify_socket_and_watchdog_usec",
            "--quiet",
        ])
        .env(CHILD, "1")
        .env("NOTIFY_SOCKET", &m.name)
        .env("WATCHDOG_USEC", "2000000")
        .env_remove("WATCHDOG_PID")
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    assert_eq!(m.recv(), "READY=1\nSTATUS=child Some(2s)\n");
}
