#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

use std::path::PathBuf;
use std::process::{Command, Output};

pub use eha_test_support::{ChildGuard, TestConfig, bin, release_bin, unique_instance};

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
