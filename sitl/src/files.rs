//! Files: the autopilot's parameter files (or a DataFlash log's PARM records) read as
//! overrides. (Crash-safe output is
//! `kestrel_mavlink::file::write_atomic`, shared with the autopilot.)

use std::path::{Path, PathBuf};

use autopilot_core::ParamError;
use autopilot_core::Params;

use crate::binlog::{self, BinError};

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
    /// A DataFlash log's PARM record was refused (names the file and the byte offset).
    #[error(transparent)]
    Bin(#[from] BinError),
}

/// The parameters a file (`NAME value` lines, as `autopilot --params` reads) sets to other
/// than their defaults, in table order. A DataFlash log (by its content) gives the values its
/// PARM records hold: the last of each name, so the value the flight ended on.
pub fn read_params(path: &Path) -> Result<Vec<(String, f64)>, ParamsFileError> {
    let bytes = std::fs::read(path).map_err(|source| ParamsFileError::Io {
        file: path.to_owned(),
        source,
    })?;
    let mut params = Params::default();
    if binlog::is_dataflash(&bytes) {
        apply_bin(&mut params, &bytes, path)?;
    } else if let Some(e) = autopilot_core::mav::params::apply_file(&mut params, &bytes)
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

/// Sets `params` from the PARM records (`Name`, `Value`) of the DataFlash log `bytes`. Names
/// Kestrel does not have (an ArduPilot log holds hundreds) are skipped and counted; a value
/// Kestrel refuses refuses the file at that record.
fn apply_bin(params: &mut Params, bytes: &[u8], file: &Path) -> Result<(), BinError> {
    let mut unknown = 0;
    let warnings = binlog::for_each(bytes, file, |r| {
        if r.name() != "PARM" {
            return Ok(());
        }
        let name = r
            .get("Name")
            .and_then(|v| v.as_str())
            .ok_or("no text field `Name`")?;
        match params.set(name, binlog::field(r, "Value")?) {
            Err(ParamError::Unknown(_)) => unknown += 1,
            other => other.map_err(|e| e.to_string())?,
        }
        Ok(())
    })?;
    for w in warnings {
        tracing::warn!("{w}");
    }
    if unknown > 0 {
        tracing::warn!(
            "{}: {unknown} PARM records name parameters Kestrel does not have: skipped",
            file.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_dataflash::{Field, Format, Writer, write};

    const PARM: Format = Format {
        id: 64,
        name: "PARM",
        types: "QNf",
        labels: "TimeUS,Name,Value",
        units: "s--",
        mults: "F--",
    };

    fn log(records: &[(&str, f64)]) -> Vec<u8> {
        let mut b = Vec::new();
        Writer::new(&[PARM]).unwrap().header(0, &mut b);
        for (name, value) in records {
            let f = [Field::U(0), Field::S(name), Field::F(*value)];
            write::record(&mut b, &PARM, &f).unwrap();
        }
        b
    }

    #[test]
    fn a_bin_gives_its_last_parm_values_and_skips_names_kestrel_lacks() {
        let path = std::env::temp_dir().join(format!("kestrel-parm-{}.bin", std::process::id()));
        let b = log(&[
            ("ATC_RLL_KP", 0.1),
            ("Q_NOT_OURS", 1.0),
            ("ATC_RLL_KP", 0.2),
        ]);
        std::fs::write(&path, b).unwrap();
        let read = read_params(&path);
        std::fs::remove_file(&path).unwrap();
        // PARM's Value is a float, as ArduPilot logs it.
        assert_eq!(
            read.unwrap(),
            [("ATC_RLL_KP".to_owned(), f64::from(0.2f32))]
        );
    }

    #[test]
    fn a_bin_value_kestrel_refuses_names_the_file_and_record() {
        let mut params = Params::default();
        let b = log(&[("ATC_RLL_KP", -5.0)]);
        let e = apply_bin(&mut params, &b, Path::new("f.bin"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.bin: PARM record at byte "), "{e}");
    }
}
