//! A message type: its number, name, field types, labels, units and multipliers, as
//! ArduPilot's `LogStructure` declares them.

/// A message type. The strings are ArduPilot's: `types` one character per field (see
/// [`field_size`]), `labels` comma-separated, `units` and `mults` one character per field
/// (`units::UNITS`, `units::MULTS`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Format {
    /// The type byte of its records (128 is FMT's own).
    pub id: u8,
    /// The name, at most 4 characters.
    pub name: &'static str,
    /// One type character per field, at most 16.
    pub types: &'static str,
    /// Field names, comma-separated, at most 64 characters.
    pub labels: &'static str,
    /// One unit character per field.
    pub units: &'static str,
    /// One multiplier character per field.
    pub mults: &'static str,
}

/// Why a [`Format`] is not one a reader can take.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FormatError {
    /// A string is longer than its FMT field holds.
    #[error("{name}: {what} is {len} characters, at most {max}")]
    TooLong {
        /// The format's name.
        name: String,
        /// Which string.
        what: &'static str,
        /// Its length.
        len: usize,
        /// The most the FMT record holds.
        max: usize,
    },
    /// A type character that is not one of the format's.
    #[error("{name}: unknown field type {ch:?}")]
    UnknownType {
        /// The format's name.
        name: String,
        /// The character.
        ch: char,
    },
    /// A unit or multiplier character that is not one of `units::UNITS` / `units::MULTS`.
    #[error("{name}: unknown {what} character {ch:?}")]
    UnknownUnit {
        /// The format's name.
        name: String,
        /// "unit" or "multiplier".
        what: &'static str,
        /// The character.
        ch: char,
    },
    /// Two formats of one log share an id or a name.
    #[error("{name}: id {id} or its name is another format's")]
    Duplicate {
        /// The format's name.
        name: String,
        /// Its id.
        id: u8,
    },
    /// Labels, units or multipliers do not number one per field.
    #[error("{name}: {types} fields but {labels} labels, {units} units, {mults} multipliers")]
    Count {
        /// The format's name.
        name: String,
        /// Fields by the types string.
        types: usize,
        /// Labels.
        labels: usize,
        /// Unit characters.
        units: usize,
        /// Multiplier characters.
        mults: usize,
    },
}

/// The bytes a field of type `ch` takes, or `None` for a character that is not a type.
///
/// ArduPilot's: `a` int16[32], `b` int8, `B` uint8, `h` int16, `H` uint16, `i` int32, `I`
/// uint32, `f` float, `d` double, `n` char[4], `N` char[16], `Z` char[64], `c` int16 ×100,
/// `C` uint16 ×100, `e` int32 ×100, `E` uint32 ×100, `L` int32 latitude/longitude ×1e7, `M`
/// uint8 flight mode, `q` int64, `Q` uint64.
pub fn field_size(ch: char) -> Option<usize> {
    Some(match ch {
        'b' | 'B' | 'M' => 1,
        'h' | 'H' | 'c' | 'C' => 2,
        'i' | 'I' | 'e' | 'E' | 'L' | 'f' | 'n' => 4,
        'd' | 'q' | 'Q' => 8,
        'N' => 16,
        'a' => 64,
        'Z' => 64,
        _ => return None,
    })
}

/// The payload length of `types`, or the first character that is not a type.
pub fn payload_len(types: &str) -> Result<usize, char> {
    types
        .chars()
        .try_fold(0, |n, c| field_size(c).map(|s| n + s).ok_or(c))
}

impl Format {
    /// The whole record's length: head, type byte and payload.
    ///
    /// # Panics
    /// On a type character that is not one; [`Format::check`] says so first.
    pub fn record_len(&self) -> usize {
        3 + payload_len(self.types).expect("a checked format")
    }

    /// The labels, in field order.
    pub fn label_list(&self) -> impl Iterator<Item = &'static str> {
        self.labels.split(',')
    }

    /// Whether a reader can take this format: lengths within the FMT record's fields, known
    /// types, one label, unit and multiplier per field.
    pub fn check(&self) -> Result<(), FormatError> {
        let name = || self.name.to_string();
        for (what, len, max) in [
            ("the name", self.name.len(), 4),
            ("the types", self.types.len(), 16),
            ("the labels", self.labels.len(), 64),
        ] {
            if len > max {
                return Err(FormatError::TooLong {
                    name: name(),
                    what,
                    len,
                    max,
                });
            }
        }
        if let Err(ch) = payload_len(self.types) {
            return Err(FormatError::UnknownType { name: name(), ch });
        }
        let n = self.types.len();
        let (labels, units, mults) = (
            self.label_list().count(),
            self.units.len(),
            self.mults.len(),
        );
        if labels != n || units != n || mults != n {
            return Err(FormatError::Count {
                name: name(),
                types: n,
                labels,
                units,
                mults,
            });
        }
        if let Some(ch) = self.units.chars().find(|c| !crate::units::is_unit(*c)) {
            let what = "unit";
            return Err(FormatError::UnknownUnit {
                name: name(),
                what,
                ch,
            });
        }
        if let Some(ch) = self.mults.chars().find(|c| !crate::units::is_mult(*c)) {
            let what = "multiplier";
            return Err(FormatError::UnknownUnit {
                name: name(),
                what,
                ch,
            });
        }
        Ok(())
    }
}

/// FMT, the format of formats (type 128, 89 bytes).
pub const FMT: Format = Format {
    id: 128,
    name: "FMT",
    types: "BBnNZ",
    labels: "Type,Length,Name,Format,Columns",
    units: "-b---",
    mults: "-----",
};

/// UNIT: a unit character and its name.
pub const UNIT: Format = Format {
    id: 177,
    name: "UNIT",
    types: "QbZ",
    labels: "TimeUS,Id,Label",
    units: "s--",
    mults: "F--",
};

/// MULT: a multiplier character and its value.
pub const MULT: Format = Format {
    id: 178,
    name: "MULT",
    types: "Qbd",
    labels: "TimeUS,Id,Mult",
    units: "s--",
    mults: "F--",
};

/// FMTU: the unit and multiplier characters of a type's fields.
pub const FMTU: Format = Format {
    id: 180,
    name: "FMTU",
    types: "QBNN",
    labels: "TimeUS,FmtType,UnitIds,MultIds",
    units: "s---",
    mults: "F---",
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_formats_have_ardupilots_lengths() {
        assert_eq!(FMT.record_len(), 89);
        assert_eq!(UNIT.record_len(), 76);
        assert_eq!(MULT.record_len(), 20);
        assert_eq!(FMTU.record_len(), 44);
        for f in [FMT, UNIT, MULT, FMTU] {
            f.check().unwrap();
        }
    }

    #[test]
    fn check_names_what_is_wrong() {
        let bad = Format {
            id: 200,
            name: "BAD",
            types: "Qx",
            labels: "TimeUS,X",
            units: "s-",
            mults: "F-",
        };
        assert_eq!(
            bad.check(),
            Err(FormatError::UnknownType {
                name: "BAD".into(),
                ch: 'x'
            })
        );
        let short = Format {
            labels: "TimeUS",
            types: "Qf",
            ..bad
        };
        assert!(matches!(
            short.check(),
            Err(FormatError::Count { labels: 1, .. })
        ));
    }
}
