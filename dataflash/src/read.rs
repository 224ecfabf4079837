//! Reading: records out of a log's bytes, formats learnt from its FMT records as they come.
//! Bytes that are not a record are skipped and counted (the reader finds the next head); a
//! record cut off by the end of the bytes ends the reading there.

use std::collections::HashMap;
use std::sync::Arc;

use crate::HEAD;
use crate::format::{FMT, field_size};

/// A field's value as read. `c`, `C`, `e`, `E` come as `Float` divided by 100 and `L` as
/// `Float` degrees, as pymavlink's DFReader gives them.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A signed integer type.
    Int(i64),
    /// An unsigned integer type.
    UInt(u64),
    /// A float, a double or a scaled integer.
    Float(f64),
    /// Text, up to its first NUL.
    Str(String),
    /// An int16[32].
    Array(Vec<i16>),
}

impl Value {
    /// The value as a number (text and arrays: None).
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(i) => Some(*i as f64),
            Value::UInt(u) => Some(*u as f64),
            Value::Float(x) => Some(*x),
            Value::Str(_) | Value::Array(_) => None,
        }
    }

    /// The value as text (numbers: None).
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }
}

/// A message type as a log declared it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Declared {
    /// Type byte.
    pub id: u8,
    /// Name.
    pub name: String,
    /// Type characters.
    pub types: String,
    /// Labels.
    pub labels: Vec<String>,
    /// The record length the FMT declares (head included).
    pub len: usize,
    /// Whether `types` fits `len`: if not, its records are skipped whole, unread.
    pub readable: bool,
}

/// One record.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Byte offset of its head in the log.
    pub offset: usize,
    /// Its type.
    pub format: Arc<Declared>,
    /// One value per field.
    pub values: Vec<Value>,
}

impl Record {
    /// The type's name.
    pub fn name(&self) -> &str {
        &self.format.name
    }

    /// The value of the field labelled `label`.
    pub fn get(&self, label: &str) -> Option<&Value> {
        let i = self.format.labels.iter().position(|l| l == label)?;
        self.values.get(i)
    }

    /// The numeric value of the field labelled `label`.
    pub fn f64(&self, label: &str) -> Option<f64> {
        self.get(label)?.as_f64()
    }
}

/// The records of a log, in order.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    formats: HashMap<u8, Arc<Declared>>,
    skipped: usize,
    cut: bool,
}

impl<'a> Reader<'a> {
    /// A reader over a whole log, or any prefix of one.
    pub fn new(bytes: &'a [u8]) -> Reader<'a> {
        let fmt = Declared {
            id: FMT.id,
            name: FMT.name.to_string(),
            types: FMT.types.to_string(),
            labels: FMT.label_list().map(str::to_string).collect(),
            len: FMT.record_len(),
            readable: true,
        };
        Reader {
            bytes,
            pos: 0,
            formats: HashMap::from([(FMT.id, Arc::new(fmt))]),
            skipped: 0,
            cut: false,
        }
    }

    /// Bytes skipped so far because they were not a record of a known type.
    pub fn skipped(&self) -> usize {
        self.skipped
    }

    /// Whether the reading ended on a record cut off by the end of the bytes.
    pub fn cut_off(&self) -> bool {
        self.cut
    }

    /// Where the reading is: after the last whole record once it has ended.
    pub fn position(&self) -> usize {
        self.pos
    }

    /// The type declared for `id` so far.
    pub fn format(&self, id: u8) -> Option<&Declared> {
        self.formats.get(&id).map(|f| f.as_ref())
    }

    fn learn(&mut self, r: &Record) {
        let text = |i: usize| {
            r.values
                .get(i)
                .and_then(Value::as_str)
                .unwrap_or("")
                .to_string()
        };
        let (Some(id), Some(len)) = (
            r.values.first().and_then(Value::as_f64),
            r.values.get(1).and_then(Value::as_f64),
        ) else {
            return;
        };
        let (id, len) = (id as u8, len as usize);
        let types = text(3);
        let computed = types
            .chars()
            .try_fold(3usize, |n, c| field_size(c).map(|s| n + s));
        // FMT's own layout is fixed: a log cannot redeclare it.
        if id == FMT.id || len < 3 {
            return;
        }
        let labels = text(4)
            .split(',')
            .filter(|l| !l.is_empty())
            .map(str::to_string)
            .collect();
        let declared = Declared {
            id,
            name: text(2),
            readable: computed.is_some_and(|c| c <= len),
            types,
            labels,
            len,
        };
        self.formats.insert(id, Arc::new(declared));
    }
}

impl Iterator for Reader<'_> {
    type Item = Record;

    fn next(&mut self) -> Option<Record> {
        loop {
            let rest = &self.bytes[self.pos..];
            if rest.len() < 3 {
                self.cut = !rest.is_empty();
                return None;
            }
            let known = if rest[..2] == HEAD {
                self.formats.get(&rest[2]).cloned()
            } else {
                None
            };
            let Some(format) = known else {
                self.pos += 1;
                self.skipped += 1;
                continue;
            };
            if rest.len() < format.len {
                self.cut = true;
                return None;
            }
            let offset = self.pos;
            self.pos += format.len;
            if !format.readable {
                continue;
            }
            let values = decode(&format.types, &rest[3..format.len]);
            let r = Record {
                offset,
                format,
                values,
            };
            if r.format.id == FMT.id {
                self.learn(&r);
            }
            return Some(r);
        }
    }
}

/// The fields of a payload that holds them all (checked by `Declared::readable`).
fn decode(types: &str, mut p: &[u8]) -> Vec<Value> {
    let mut out = Vec::with_capacity(types.len());
    for ch in types.chars() {
        let size = field_size(ch).unwrap_or(0);
        let (b, rest) = p.split_at(size);
        p = rest;
        out.push(value(ch, b));
    }
    out
}

fn value(ch: char, b: &[u8]) -> Value {
    macro_rules! le {
        ($t:ty) => {
            <$t>::from_le_bytes(b.try_into().expect("sized by field_size"))
        };
    }
    match ch {
        'b' => Value::Int(le!(i8) as i64),
        'B' | 'M' => Value::UInt(le!(u8) as u64),
        'h' => Value::Int(le!(i16) as i64),
        'H' => Value::UInt(le!(u16) as u64),
        'i' => Value::Int(le!(i32) as i64),
        'I' => Value::UInt(le!(u32) as u64),
        'q' => Value::Int(le!(i64)),
        'Q' => Value::UInt(le!(u64)),
        'c' => Value::Float(le!(i16) as f64 / 100.0),
        'C' => Value::Float(le!(u16) as f64 / 100.0),
        'e' => Value::Float(le!(i32) as f64 / 100.0),
        'E' => Value::Float(le!(u32) as f64 / 100.0),
        'L' => Value::Float(le!(i32) as f64 * 1e-7),
        'f' => Value::Float(le!(f32) as f64),
        'd' => Value::Float(le!(f64)),
        'a' => Value::Array(
            b.chunks_exact(2)
                .map(|c| i16::from_le_bytes([c[0], c[1]]))
                .collect(),
        ),
        _ => {
            let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
            Value::Str(String::from_utf8_lossy(&b[..end]).into_owned())
        }
    }
}
