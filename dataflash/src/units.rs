//! ArduPilot's unit and multiplier characters (`LogStructure.h`'s `log_Units` and
//! `log_Multipliers`), written as UNIT and MULT records at the head of every log.

/// Unit characters and their names.
pub const UNITS: &[(char, &str)] = &[
    ('-', ""),
    ('?', "UNKNOWN"),
    ('A', "A"),
    ('a', "Ah"),
    ('d', "deg"),
    ('b', "B"),
    ('B', "B/s"),
    ('k', "deg/s"),
    ('D', "deglatitude"),
    ('e', "deg/s/s"),
    ('E', "rad/s"),
    ('G', "Gauss"),
    ('h', "degheading"),
    ('i', "A.s"),
    ('J', "W.s"),
    ('L', "rad/s/s"),
    ('m', "m"),
    ('n', "m/s"),
    ('N', "N"),
    ('o', "m/s/s"),
    ('O', "degC"),
    ('%', "%"),
    ('S', "satellites"),
    ('s', "s"),
    ('q', "rpm"),
    ('r', "rad"),
    ('U', "deglongitude"),
    ('u', "ppm"),
    ('v', "V"),
    ('P', "Pa"),
    ('w', "Ohm"),
    ('W', "Watt"),
    ('X', "W.h"),
    ('Y', "us"),
    ('z', "Hz"),
    ('#', "instance"),
];

/// Multiplier characters and their values (`-`: none, a string or a flag).
pub const MULTS: &[(char, f64)] = &[
    ('-', 0.0),
    ('?', 1.0),
    ('2', 1e2),
    ('1', 1e1),
    ('0', 1e0),
    ('A', 1e-1),
    ('B', 1e-2),
    ('C', 1e-3),
    ('D', 1e-4),
    ('E', 1e-5),
    ('F', 1e-6),
    ('G', 1e-7),
    ('I', 1e-9),
    ('!', 3.6),
    ('/', 3600.0),
];

/// Whether `ch` is a unit character.
pub fn is_unit(ch: char) -> bool {
    UNITS.iter().any(|(c, _)| *c == ch)
}

/// Whether `ch` is a multiplier character.
pub fn is_mult(ch: char) -> bool {
    MULTS.iter().any(|(c, _)| *c == ch)
}
