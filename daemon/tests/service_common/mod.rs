//! Shared by the service tests: a real `eha-sim` process (with `--inject` faults) that the
//! service connects to over shared memory in lockstep, and bounded waits on the service's
//! status. Ticks are counted, never wall time (the wall-clock bounds only keep a broken loop
//! from hanging the test).

#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use eha_config::Config;
use eha_daemon::service::{Refusal, ServeOptions, Service, ServiceApi, Status};
use eha_test_support::{TestConfig, bin};

pub use eha_test_support::{ChildGuard, unique_instance};

/// The shipped rig in lockstep against a simulator started by the test, recordings in `dir`.
pub fn lockstep_config(dir: &Path, instance: &str) -> Config {
    TestConfig::shipped()
        .lockstep()
        .own_simulator()
        .instance(instance)
        .unpinned()
        .recordings_in(dir)
        .edit(|c| {
            // A killed simulator is noticed after this long (a lockstep read waits for the
            // sample).
            c.backend.sim.sample_timeout_ms = 300;
            // The fault tests look at the service after the simulator died: it stays up in
            // fault.
            c.backend.sim.on_peer_loss = eha_config::PeerLossPolicy::Fault;
        })
        .build()
}

/// A running `eha-sim`; killed when dropped.
pub type Sim = ChildGuard;

/// Starts `eha-sim` for `config` (written to `dir`) with the `--inject` faults, and waits for
/// its ready line.
pub fn start_sim(dir: &Path, config: &Config, inject: &[String]) -> Sim {
    let path = dir.join(format!("{}.toml", config.backend.sim.instance));
    std::fs::write(&path, config.to_toml_string()).unwrap();
    let mut cmd = Command::new(bin("eha-sim"));
    cmd.arg("--config")
        .arg(&path)
        .args(["--mode", "lockstep", "--peer-timeout-ms", "0"])
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stderr(Stdio::inherit());
    for f in inject {
        cmd.args(["--inject", f]);
    }
    let mut sim = ChildGuard::spawn_with_lines(&mut cmd);
    let line = sim.next_line(Duration::from_secs(30));
    assert!(line.starts_with("eha-sim ready"), "{line}");
    sim
}

/// The service on `config`'s simulator.
pub fn serve(config: &Config) -> (Service, Arc<dyn ServiceApi>) {
    let service =
        Service::start(ServeOptions::new(config.clone(), None)).expect("the service starts");
    let api = service.api();
    (service, api)
}

/// Polls the status until `done` holds.
pub fn until(api: &Arc<dyn ServiceApi>, what: &str, done: impl Fn(&Status) -> bool) -> Status {
    let end = Instant::now() + Duration::from_secs(120);
    loop {
        let s = api.status();
        if done(&s) {
            return s;
        }
        assert!(
            Instant::now() < end,
            "gave up waiting for {what}: status {s:#?}"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// `r` is a `WrongState` refusal whose reason says `wanted`.
pub fn refused(r: Result<(), Refusal>, wanted: &str) {
    match r {
        Err(Refusal::WrongState { state, reason }) => assert!(
            reason.contains(wanted),
            "`{wanted}` not in the refusal `{reason}` (state {state})"
        ),
        other => panic!("expected a refusal saying `{wanted}`, got {other:?}"),
    }
}

/// One row of a recording.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    pub k: u64,
    pub r: f64,
    pub dr: f64,
    pub y: f64,
    pub u: f64,
    pub controller: u8,
    pub switched: bool,
}

pub fn read_csv(path: &Path) -> Vec<Row> {
    let mut reader = csv::Reader::from_path(path).unwrap();
    let headers = reader.headers().unwrap().clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {headers:?}"))
    };
    let (ck, cr, cdr, cy, cu, cc, cs) = (
        col("k"),
        col("r"),
        col("dr"),
        col("y"),
        col("u"),
        col("controller"),
        col("switched"),
    );
    reader
        .records()
        .map(|rec| {
            let rec = rec.unwrap();
            let f = |i: usize| rec[i].parse::<f64>().unwrap();
            Row {
                k: rec[ck].parse().unwrap(),
                r: f(cr),
                dr: f(cdr),
                y: f(cy),
                u: f(cu),
                controller: rec[cc].parse().unwrap(),
                switched: &rec[cs] == "true",
            }
        })
        .collect()
}
