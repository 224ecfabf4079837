//! Files: crash-safe output (a reader sees the old file or the new one, never half of one),
//! and the autopilot's parameter files read as overrides.

use std::io::Write;
use std::path::{Path, PathBuf};

use autopilot_core::Params;

/// Why a parameter file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ParamsFileError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line is not `NAME value`, or the autopilot refuses it.
    #[error("{file}:{line}: {reason}")]
    Line {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// The parameters a file (`NAME value` lines, as `autopilot --params` reads) sets to other
/// than their defaults, in table order.
pub fn read_params(path: &Path) -> Result<Vec<(String, f64)>, ParamsFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| ParamsFileError::Io {
        file: path.to_owned(),
        source,
    })?;
    let mut params = Params::default();
    if let Some(e) = autopilot_core::mav::params::apply_file(&mut params, &text)
        .into_iter()
        .next()
    {
        return Err(ParamsFileError::Line {
            file: path.to_owned(),
            line: e.line,
            reason: e.reason,
        });
    }
    let defaults = Params::default();
    Ok((0..params.len())
        .filter_map(|i| Some((params.by_index(i)?, defaults.by_index(i)?.1)))
        .filter(|((_, v), d)| v != d)
        .map(|((def, v), _)| (def.name.to_owned(), v))
        .collect())
}

/// Writes `bytes` to `path` through a temporary file in the same directory, fsynced and renamed
/// over the target (then the directory is fsynced so the rename itself survives a crash).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other(format!("{} is not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("kestrel-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.toml");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
