//! Captures the git commit the autopilot is built from, for AUTOPILOT_VERSION's
//! `flight_custom_version` and the boot banner ("Kestrel V0.1.0 (abcdef12)"), as ArduPilot's
//! build does with GIT_VERSION. Without git (a source tarball) the hash is empty and the
//! message carries zeros.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?;
    Some(s.trim().to_owned())
}

fn main() {
    let hash = git(&["rev-parse", "--short=8", "HEAD"])
        .filter(|h| h.len() == 8 && h.bytes().all(|b| b.is_ascii_hexdigit()))
        .unwrap_or_default();
    println!("cargo:rustc-env=KESTREL_GIT_HASH={hash}");
    // A new commit or checkout moves HEAD's reflog (per worktree), so the hash is refreshed;
    // otherwise the build script does not rerun.
    for path in ["HEAD", "logs/HEAD"] {
        if let Some(p) = git(&["rev-parse", "--git-path", path]) {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
