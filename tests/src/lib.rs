#![doc = include_str!("../README.md")]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The path of a workspace binary in the target directory these tests were built into.
/// Panics with a hint when it is missing: the binaries must be built before the tests.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target directory");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: build the binaries first (`cargo build --workspace --bins && cargo test --workspace`)",
        path.display()
    );
    path
}

/// An instance name no other test (or a concurrent run) uses.
pub fn unique_instance(tag: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Runs `ehad` with arguments and returns its output.
pub fn ehad(args: &[&str]) -> Output {
    Command::new(bin("ehad"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("ehad starts")
}

/// The summary a run wrote.
pub fn summary(out_dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out_dir.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).expect("summary.json is JSON")
}
