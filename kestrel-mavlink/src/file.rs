//! Crash-safe file writes: a reader, or the next start after a crash, sees the old file or the
//! new one, never half of one; and the temporary files a killed process left are cleaned up.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The mode of a file that holds a secret (a signing key): the owner's alone.
pub const SECRET_MODE: u32 = 0o600;

/// The directory of `path` and the prefix of its temporary files (`.NAME.tmp`, then the PID).
fn temp_prefix(path: &Path) -> std::io::Result<(&Path, String)> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other(format!("{} is not a file path", path.display())))?;
    Ok((dir, format!(".{}.tmp", name.to_string_lossy())))
}

/// Writes `bytes` so that a crash at any point leaves either the old or the new file: a
/// temporary file in the same directory, fsync, rename over the old one, fsync the directory
/// (so the rename itself survives). `mode` (e.g. [`SECRET_MODE`]) is set on the temporary file
/// before any byte is written, so the file is never readable by others, not even for a moment;
/// None keeps the umask's. On failure the temporary file is removed.
pub fn write_atomic(path: &Path, bytes: &[u8], mode: Option<u32>) -> std::io::Result<()> {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let (dir, prefix) = temp_prefix(path)?;
    let tmp = dir.join(format!("{prefix}{}", std::process::id()));
    let result = (|| {
        let mut open = std::fs::OpenOptions::new();
        open.write(true).create(true).truncate(true);
        if let Some(m) = mode {
            open.mode(m);
        }
        let mut f = open.open(&tmp)?;
        if let Some(m) = mode {
            // A leftover temporary file keeps its old mode through `open`: set it.
            f.set_permissions(std::fs::Permissions::from_mode(m))?;
        }
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Removes the temporary files of [`write_atomic`] that a killed process left next to `path`
/// (`.NAME.tmpPID` with no such process running); returns the ones removed.
pub fn remove_stale_temps(path: &Path) -> Vec<PathBuf> {
    let Ok((dir, prefix)) = temp_prefix(path) else {
        return Vec::new();
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        // A live process of that PID may be writing it right now (another vehicle on the same
        // file is a misconfiguration, but its write must not fail because of us).
        if pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        match std::fs::remove_file(e.path()) {
            Ok(()) => {
                tracing::info!("removed {} left by a killed process", e.path().display());
                removed.push(e.path());
            }
            Err(err) => tracing::warn!("removing {}: {err}", e.path().display()),
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("kestrel-file-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn mode(p: &Path) -> u32 {
        std::fs::metadata(p).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = scratch("replace");
        let path = dir.join("out.toml");
        write_atomic(&path, b"old", None).unwrap();
        write_atomic(&path, b"new", None).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_secret_is_never_readable_by_others_even_over_a_leftover_temporary() {
        let dir = scratch("mode");
        let path = dir.join("key.signing");
        // A temporary file of ours, world-readable, from an interrupted earlier write.
        let tmp = dir.join(format!(".key.signing.tmp{}", std::process::id()));
        std::fs::write(&tmp, b"x").unwrap();
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o644)).unwrap();
        write_atomic(&path, b"secret", Some(SECRET_MODE)).unwrap();
        assert_eq!(mode(&path), 0o600);
        assert_eq!(std::fs::read(&path).unwrap(), b"secret");
        assert!(!tmp.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = scratch("fail");
        // The target is a directory: the rename fails after the temporary file was written.
        let path = dir.join("params");
        std::fs::create_dir(&path).unwrap();
        std::fs::write(path.join("inside"), b"old").unwrap();
        assert!(write_atomic(&path, b"new", None).is_err());
        assert_eq!(std::fs::read(path.join("inside")).unwrap(), b"old");
        let names: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        assert_eq!(names.len(), 1, "{names:?}");
        assert!(
            write_atomic(Path::new("/"), b"x", None).is_err(),
            "no file name"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stale_temporaries_of_dead_processes_go_and_live_ones_stay() {
        let dir = scratch("stale");
        let path = dir.join("vehicle.params");
        // PID 0x7fff_fff0 runs nowhere; PID 1 always does.
        let dead = dir.join(".vehicle.params.tmp2147483632");
        let live = dir.join(".vehicle.params.tmp1");
        let ours = dir.join(format!(".vehicle.params.tmp{}", std::process::id()));
        let other = dir.join(".other.tmp2147483632");
        for p in [&dead, &live, &ours, &other] {
            std::fs::write(p, b"half").unwrap();
        }
        assert_eq!(remove_stale_temps(&path), vec![dead.clone()]);
        assert!(!dead.exists() && live.exists() && ours.exists() && other.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
