//! ArduPilot's DataFlash log format (the `.bin` files pymavlink's DFReader, `mavlogdump.py`,
//! MAVExplorer and UAV Log Viewer read), without I/O: bytes in, bytes out.
//!
//! A log is a sequence of records, each `0xA3 0x95`, a type byte and a fixed-length payload
//! laid out by that type's FMT record (itself type 128, known to every reader). UNIT and MULT
//! records name the unit and multiplier characters; an FMTU record per type gives each
//! field's unit and multiplier. A file cut off anywhere reads up to its last whole record.
//!
//! - [`format`]: a message type ([`Format`]) and the field type characters.
//! - [`units`]: ArduPilot's unit and multiplier characters.
//! - [`write`]: the header (FMT, UNIT, MULT, FMTU) and records from [`write::Field`]s.
//! - [`read`]: a [`read::Reader`] over a file's bytes.

pub mod format;
pub mod read;
pub mod units;
pub mod write;

pub use format::{Format, FormatError};
pub use read::{Reader, Record, Value};
pub use write::{Field, Writer};

/// The two bytes every record starts with.
pub const HEAD: [u8; 2] = [0xA3, 0x95];
