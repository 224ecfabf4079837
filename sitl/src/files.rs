//! Files: the autopilot's parameter files read as overrides. (Crash-safe output is
//! `kestrel_mavlink::file::write_atomic`, shared with the autopilot.)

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
