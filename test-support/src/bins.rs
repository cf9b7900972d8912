//! The workspace's binaries, as built beside the test executable.

use std::path::PathBuf;

/// The path of a workspace binary (`ehad`, `ehactl`, `eha-sim`, ...) in the target directory
/// these tests were built into (`target/<profile>/<name>`). Panics with a hint when it is
/// missing: the binaries must be built before the tests (`cargo build --workspace --bins`).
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
