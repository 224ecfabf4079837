//! ArduPilot DataFlash `.bin` logs as the paper's tools read them: recognised by content, read
//! through `kestrel-dataflash` by label (never by position), every complaint naming the file and
//! the record's byte offset. What a partial or dirty file cost is said once, as warnings.

use std::path::{Path, PathBuf};

use kestrel_dataflash::{HEAD, Reader, Record};

/// FMT's type byte: a DataFlash log's first record is always an FMT.
const FMT_ID: u8 = 128;

/// Why a `.bin` was refused.
#[derive(Debug, thiserror::Error)]
pub enum BinError {
    /// The bytes do not start as a DataFlash log does.
    #[error("{file}: not a DataFlash log (no FMT record at byte 0)")]
    NotDataflash {
        /// The file.
        file: PathBuf,
    },
    /// A record lacks what the reader needs.
    #[error("{file}: {name} record at byte {offset}: {reason}")]
    Record {
        /// The file.
        file: PathBuf,
        /// The record's type name.
        name: String,
        /// Byte offset of its head.
        offset: usize,
        /// What is wrong.
        reason: String,
    },
}

/// Whether `bytes` start as a DataFlash log: the record head `0xA3 0x95` and FMT's type byte.
pub fn is_dataflash(bytes: &[u8]) -> bool {
    bytes.len() >= 3 && bytes[..2] == HEAD && bytes[2] == FMT_ID
}

/// Calls `each` on every record of the log `bytes` (`file` names it); an `Err(reason)` from
/// `each` refuses the file at that record. Returns the warnings: a cut-off end, skipped bytes.
pub fn for_each(
    bytes: &[u8],
    file: &Path,
    mut each: impl FnMut(&Record) -> Result<(), String>,
) -> Result<Vec<String>, BinError> {
    if !is_dataflash(bytes) {
        return Err(BinError::NotDataflash {
            file: file.to_owned(),
        });
    }
    let mut reader = Reader::new(bytes);
    let mut first_skip = None;
    let mut expected_at = 0;
    while let Some(record) = reader.next() {
        if record.offset > expected_at && first_skip.is_none() {
            first_skip = Some(expected_at);
        }
        expected_at = reader.position();
        each(&record).map_err(|reason| BinError::Record {
            file: file.to_owned(),
            name: record.name().to_owned(),
            offset: record.offset,
            reason,
        })?;
    }
    // Skipped bytes after the last whole record, before the cut, have no record to show them.
    if reader.skipped() > 0 && first_skip.is_none() {
        first_skip = Some(expected_at);
    }
    let mut warnings = Vec::new();
    if reader.cut_off() {
        warnings.push(format!(
            "{}: cut off in a record after byte {}: read up to there",
            file.display(),
            reader.position()
        ));
    }
    if let Some(at) = first_skip {
        warnings.push(format!(
            "{}: {} bytes that are not records skipped, the first at byte {at}",
            file.display(),
            reader.skipped()
        ));
    }
    Ok(warnings)
}

/// The number labelled `label` of `record`, or why not.
pub fn field(record: &Record, label: &str) -> Result<f64, String> {
    match record.f64(label) {
        Some(v) if v.is_finite() => Ok(v),
        Some(v) => Err(format!("{label} is {v}")),
        None => Err(format!("no numeric field `{label}`")),
    }
}

/// A record's `TimeUS` in seconds.
pub fn time_s(record: &Record) -> Result<f64, String> {
    field(record, "TimeUS").map(|us| us / 1e6)
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_dataflash::{Field, Format, Writer, write};

    const ATT: Format = Format {
        id: 35,
        name: "ATT",
        types: "Qcc",
        labels: "TimeUS,Roll,Pitch",
        units: "sdd",
        mults: "F--",
    };

    fn log() -> Vec<u8> {
        let mut out = Vec::new();
        Writer::new(&[ATT]).unwrap().header(0, &mut out);
        for k in 0..3u64 {
            let f = [Field::U(k * 2500), Field::F(1.0), Field::F(-2.0)];
            write::record(&mut out, &ATT, &f).unwrap();
        }
        out
    }

    #[test]
    fn a_cut_and_dirty_log_reads_its_whole_records_and_says_what_it_lost() {
        let mut bytes = log();
        let whole = bytes.len();
        bytes.insert(whole - ATT.record_len(), 0x55);
        bytes.truncate(bytes.len() - 3);
        let mut times = Vec::new();
        let warnings = for_each(&bytes, Path::new("f.bin"), |r| {
            if r.name() == "ATT" {
                times.push(time_s(r)?);
            }
            Ok(())
        })
        .unwrap();
        assert_eq!(times, [0.0, 0.0025]);
        assert_eq!(warnings.len(), 2, "{warnings:?}");
        assert!(warnings[0].starts_with("f.bin: cut off"), "{warnings:?}");
        let skip = format!("the first at byte {}", whole - ATT.record_len());
        assert!(warnings[1].ends_with(&skip), "{warnings:?}");
    }

    #[test]
    fn a_missing_label_and_a_foreign_file_are_refused_with_file_and_offset() {
        let bytes = log();
        let e = for_each(&bytes, Path::new("f.bin"), |r| match r.name() {
            "ATT" => field(r, "Yaw").map(drop),
            _ => Ok(()),
        })
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("f.bin: ATT record at byte "), "{e}");
        assert!(e.ends_with("no numeric field `Yaw`"), "{e}");
        let e = for_each(b"t_s,pwm1\n", Path::new("g.bin"), |_| Ok(())).unwrap_err();
        assert!(
            e.to_string().starts_with("g.bin: not a DataFlash log"),
            "{e}"
        );
    }
}
