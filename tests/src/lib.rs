#![doc = include_str!("../README.md")]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The path of a workspace binary in the target directory these tests were built into.
/// Panics with a hint when it is missing: the binaries must be built before the tests.
pub fn bin(name: &str) -> PathBuf {
    profile_bin(None, name)
}

/// The path of a workspace binary built with `--release`, beside the profile these tests were
/// built with. The real-time demo test runs these: they are what an operator runs, and an
/// unoptimised loop and simulator (about 100 us of compute per period instead of 2 us) measure
/// the debug build, not the product.
pub fn release_bin(name: &str) -> PathBuf {
    profile_bin(Some("release"), name)
}

fn profile_bin(profile: Option<&str>, name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let mut dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target directory")
        .to_path_buf();
    if let Some(p) = profile {
        dir = dir.parent().expect("target directory").join(p);
    }
    let path = dir.join(name);
    let build = match profile {
        Some(p) => format!("cargo build --{p} -p eha-daemon -p eha-sim"),
        None => "cargo build --workspace --bins".to_string(),
    };
    assert!(
        path.exists(),
        "{} is not built: build the binaries first (`{build}`, as in the README's test command)",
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
    run_ehad(bin("ehad"), args)
}

/// Runs the release build of `ehad` (which starts the release `eha-sim` beside it).
pub fn ehad_release(args: &[&str]) -> Output {
    run_ehad(release_bin("ehad"), args)
}

fn run_ehad(path: PathBuf, args: &[&str]) -> Output {
    Command::new(path)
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
