//! `ehad serve` under a harness that speaks the sd_notify protocol: READY=1 once the loop
//! runs, WATCHDOG=1 while its heartbeat advances, none while the loop is stalled on purpose
//! (the simulator SIGSTOPped in lockstep: the loop blocks in its HAL read), again after
//! SIGCONT, and STOPPING=1 on SIGTERM.

#[path = "operator_harness/mod.rs"]
mod harness;

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use harness::{Options, PATIENCE, signal, start};

/// WatchdogSec= of the test: pets are due every half of it.
const WATCHDOG: Duration = Duration::from_millis(200);

struct Manager {
    socket: UnixDatagram,
}

impl Manager {
    /// Every assignment received within `window`.
    fn collect(&self, window: Duration) -> Vec<String> {
        let end = Instant::now() + window;
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return out;
            }
            self.socket
                .set_read_timeout(Some(left.max(Duration::from_millis(1))))
                .unwrap();
            match self.socket.recv(&mut buf) {
                Ok(n) => out.extend(
                    String::from_utf8_lossy(&buf[..n])
                        .lines()
                        .map(str::to_string),
                ),
                Err(_) => return out,
            }
        }
    }

    /// Waits for an assignment that starts with `prefix`; the ones before it are returned.
    fn wait_for(&self, prefix: &str) -> Vec<String> {
        let end = Instant::now() + PATIENCE;
        let mut seen = Vec::new();
        while Instant::now() < end {
            for line in self.collect(Duration::from_millis(50)) {
                let hit = line.starts_with(prefix);
                seen.push(line);
                if hit {
                    return seen;
                }
            }
        }
        panic!("no {prefix} within {PATIENCE:?}; got {seen:?}");
    }
}

fn count(lines: &[String], what: &str) -> usize {
    lines.iter().filter(|l| *l == what).count()
}

#[test]
fn ready_then_watchdog_only_while_the_loop_runs_then_stopping() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notify.sock");
    let manager = Manager {
        socket: UnixDatagram::bind(&path).unwrap(),
    };
    let mut d = start(&Options {
        own_sim: true,
        // The loop waits this long for a sample before it calls the backend broken.
        sample_timeout_ms: Some(60_000),
        env: vec![
            ("NOTIFY_SOCKET".into(), path.display().to_string()),
            ("WATCHDOG_USEC".into(), WATCHDOG.as_micros().to_string()),
        ],
        ..Options::default()
    });

    let before_ready = manager.wait_for("READY=1");
    assert_eq!(
        count(&before_ready, "WATCHDOG=1"),
        0,
        "pets before READY: {before_ready:?}"
    );
    // Running: pets keep coming, roughly every WATCHDOG / 2.
    let running = manager.collect(WATCHDOG * 5);
    let pets = count(&running, "WATCHDOG=1");
    println!("running: {pets} pets in {:?}", WATCHDOG * 5);
    assert!(pets >= 3, "too few pets while running: {running:?}");

    // Stall the loop: the simulator stops answering, the loop blocks in its read.
    let sim = d.sim.as_ref().unwrap().id();
    signal(sim, libc::SIGSTOP);
    // A pet already decided before the stall may still arrive; after one watchdog interval
    // there must be none.
    let _ = manager.collect(WATCHDOG * 2);
    let stalled = manager.collect(WATCHDOG * 5);
    let beat_stalled = d.status()["heartbeat"].as_u64().unwrap();
    assert_eq!(
        count(&stalled, "WATCHDOG=1"),
        0,
        "pets while the loop was stalled: {stalled:?}"
    );
    // The control plane still answers while the loop is stuck, and the status says so.
    assert_eq!(d.status()["heartbeat"].as_u64().unwrap(), beat_stalled);

    signal(sim, libc::SIGCONT);
    manager.wait_for("WATCHDOG=1");
    d.wait_heartbeat_past(beat_stalled);

    let status = d.terminate();
    let tail = manager.wait_for("STOPPING=1");
    println!("after SIGTERM: {tail:?}");
    assert!(
        status.success(),
        "exit after SIGTERM: {status}:\n{}",
        d.log_text()
    );
}

#[test]
fn without_a_notify_socket_the_service_runs_and_says_nothing() {
    // No NOTIFY_SOCKET: no notifier, and the service runs as usual.
    let mut d = start(&Options::default());
    let beat = d.status()["heartbeat"].as_u64().unwrap();
    d.wait_heartbeat_past(beat);
    assert!(d.terminate().success());
}

#[test]
fn a_shutdown_request_says_stopping_and_exits_zero() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notify.sock");
    let manager = Manager {
        socket: UnixDatagram::bind(&path).unwrap(),
    };
    let mut d = start(&Options {
        env: vec![
            ("NOTIFY_SOCKET".into(), path.display().to_string()),
            ("WATCHDOG_USEC".into(), WATCHDOG.as_micros().to_string()),
        ],
        ..Options::default()
    });
    manager.wait_for("READY=1");
    let o = d.ehactl(&["shutdown"]);
    assert!(o.status.success(), "{}", harness::stderr(&o));
    manager.wait_for("STOPPING=1");
    let status = d.wait_exit();
    assert!(
        status.success(),
        "exit after shutdown: {status}:\n{}",
        d.log_text()
    );
}
