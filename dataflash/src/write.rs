//! Writing: the header every log starts with and one record at a time, into a caller's
//! buffer (no I/O, no allocation beyond the buffer's growth).

use crate::HEAD;
use crate::format::{FMT, FMTU, Format, FormatError, MULT, UNIT, field_size};
use crate::units::{MULTS, UNITS};

/// A field's value as the caller has it; the record's type character says how it is stored.
///
/// Integer types take `U` or `I` (saturated to the type) or `F` (rounded, NaN as 0); `c`, `C`,
/// `e`, `E` take `F` in the unit and store ×100, `L` takes `F` degrees and stores ×1e7 (an
/// integer is stored as it is); `f`, `d` take any number; `n`, `N`, `Z` take `S` (cut to the
/// field, zero-padded); `a` takes `A`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Field<'a> {
    /// An unsigned integer.
    U(u64),
    /// A signed integer.
    I(i64),
    /// A real number.
    F(f64),
    /// Text.
    S(&'a str),
    /// An int16[32] array (shorter: zero-filled).
    A(&'a [i16]),
}

/// Why a record could not be written: the caller's fields do not fit its format.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WriteError {
    /// Not one field per type character.
    #[error("{name}: {given} fields for {expected}")]
    Count {
        /// The format's name.
        name: &'static str,
        /// Fields given.
        given: usize,
        /// Fields in the format.
        expected: usize,
    },
    /// Text for a number, a number for text, or an array for anything else.
    #[error("{name}: field {index} ({label}) cannot be stored as {ch:?}")]
    Kind {
        /// The format's name.
        name: &'static str,
        /// Field index.
        index: usize,
        /// Field label.
        label: &'static str,
        /// Its type character.
        ch: char,
    },
}

/// A log's set of message types: writes the header and checks each record against its
/// format.
#[derive(Debug, Clone)]
pub struct Writer {
    formats: Vec<Format>,
}

impl Writer {
    /// A writer for `formats` (FMT, UNIT, MULT and FMTU are added first); each is checked, and
    /// two with one id or one name are refused.
    pub fn new(formats: &[Format]) -> Result<Writer, FormatError> {
        let mut all = vec![FMT, UNIT, MULT, FMTU];
        for f in formats {
            f.check()?;
            if all.iter().any(|g| g.id == f.id || g.name == f.name) {
                let name = f.name.to_string();
                return Err(FormatError::Duplicate { name, id: f.id });
            }
            all.push(*f);
        }
        Ok(Writer { formats: all })
    }

    /// Every format, the header's four first.
    pub fn formats(&self) -> &[Format] {
        &self.formats
    }

    /// The head of a log: an FMT per type, then UNIT and MULT records, then an FMTU per type,
    /// stamped `time_us`, as ArduPilot starts a file.
    pub fn header(&self, time_us: u64, out: &mut Vec<u8>) {
        for f in &self.formats {
            let len = f.record_len() as u64;
            self.put(
                out,
                &FMT,
                &[
                    Field::U(f.id as u64),
                    Field::U(len),
                    Field::S(f.name),
                    Field::S(f.types),
                    Field::S(f.labels),
                ],
            );
        }
        for (ch, label) in UNITS {
            let id = Field::I(*ch as u8 as i8 as i64);
            self.put(out, &UNIT, &[Field::U(time_us), id, Field::S(label)]);
        }
        for (ch, mult) in MULTS {
            let id = Field::I(*ch as u8 as i8 as i64);
            self.put(out, &MULT, &[Field::U(time_us), id, Field::F(*mult)]);
        }
        for f in &self.formats {
            self.put(
                out,
                &FMTU,
                &[
                    Field::U(time_us),
                    Field::U(f.id as u64),
                    Field::S(f.units),
                    Field::S(f.mults),
                ],
            );
        }
    }

    /// The header's own records cannot fail: their fields are this module's.
    fn put(&self, out: &mut Vec<u8>, f: &Format, fields: &[Field]) {
        record(out, f, fields).expect("a header record fits its format");
    }
}

/// Appends one record of format `f` to `out`; on an error nothing is appended.
pub fn record(out: &mut Vec<u8>, f: &Format, fields: &[Field]) -> Result<(), WriteError> {
    let expected = f.types.len();
    if fields.len() != expected {
        return Err(WriteError::Count {
            name: f.name,
            given: fields.len(),
            expected,
        });
    }
    let start = out.len();
    out.extend_from_slice(&HEAD);
    out.push(f.id);
    for (index, ((ch, field), label)) in f.types.chars().zip(fields).zip(f.label_list()).enumerate()
    {
        if !put_field(out, ch, *field) {
            out.truncate(start);
            return Err(WriteError::Kind {
                name: f.name,
                index,
                label,
                ch,
            });
        }
    }
    Ok(())
}

/// A number as an i64 (F rounded and saturated, NaN as 0), or None for text and arrays.
fn as_int(field: Field, scale: f64) -> Option<i128> {
    match field {
        Field::U(u) => Some(u as i128),
        Field::I(i) => Some(i as i128),
        Field::F(x) if x.is_nan() => Some(0),
        Field::F(x) => Some((x * scale).round().clamp(i64::MIN as f64, u64::MAX as f64) as i128),
        Field::S(_) | Field::A(_) => None,
    }
}

fn as_real(field: Field) -> Option<f64> {
    match field {
        Field::U(u) => Some(u as f64),
        Field::I(i) => Some(i as f64),
        Field::F(x) => Some(x),
        Field::S(_) | Field::A(_) => None,
    }
}

/// Stores one field; false if the value is not of a kind the type takes.
fn put_field(out: &mut Vec<u8>, ch: char, field: Field) -> bool {
    macro_rules! int {
        ($t:ty, $scale:expr) => {{
            let scale = if matches!(field, Field::F(_)) {
                $scale
            } else {
                1.0
            };
            match as_int(field, scale) {
                Some(v) => {
                    let v = v.clamp(<$t>::MIN as i128, <$t>::MAX as i128) as $t;
                    out.extend_from_slice(&v.to_le_bytes());
                    true
                }
                None => false,
            }
        }};
    }
    match ch {
        'b' => int!(i8, 1.0),
        'B' | 'M' => int!(u8, 1.0),
        'h' => int!(i16, 1.0),
        'H' => int!(u16, 1.0),
        'i' => int!(i32, 1.0),
        'I' => int!(u32, 1.0),
        'q' => int!(i64, 1.0),
        'Q' => int!(u64, 1.0),
        'c' => int!(i16, 100.0),
        'C' => int!(u16, 100.0),
        'e' => int!(i32, 100.0),
        'E' => int!(u32, 100.0),
        'L' => int!(i32, 1e7),
        'f' => match as_real(field) {
            Some(x) => {
                out.extend_from_slice(&(x as f32).to_le_bytes());
                true
            }
            None => false,
        },
        'd' => match as_real(field) {
            Some(x) => {
                out.extend_from_slice(&x.to_le_bytes());
                true
            }
            None => false,
        },
        'n' | 'N' | 'Z' => match field {
            Field::S(s) => {
                let size = field_size(ch).unwrap_or(0);
                let bytes = &s.as_bytes()[..s.len().min(size)];
                out.extend_from_slice(bytes);
                out.resize(out.len() + size - bytes.len(), 0);
                true
            }
            _ => false,
        },
        'a' => match field {
            Field::A(a) => {
                for i in 0..32 {
                    out.extend_from_slice(&a.get(i).copied().unwrap_or(0).to_le_bytes());
                }
                true
            }
            _ => false,
        },
        _ => false,
    }
}
