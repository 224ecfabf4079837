//! Helpers for the end-to-end tests: where the workspace's release binaries are.

use std::path::PathBuf;

/// Path of a workspace binary built by `cargo build --release --workspace --bins`
/// (the test command builds them first). Looks next to the running test executable.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let profile_dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("test executable lives in target/<profile>/deps");
    let path = profile_dir.join(name);
    assert!(
        path.exists(),
        "{} not found: run `cargo build --release --workspace --bins` first (tests/run.sh does)",
        path.display()
    );
    path
}
