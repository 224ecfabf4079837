//! Signing keys as text: 64 hex digits (a bridge key file, the autopilot's signing file), and
//! the autopilot's signing file itself (`HEXKEY TIMESTAMP`, the key and the last timestamp
//! used, so a restart never reuses a timestamp).

/// A key of 64 hex digits (either case), or None.
pub fn parse_hex(text: &str) -> Option<[u8; 32]> {
    // Digits only: `from_str_radix` alone would take "+f" as a byte.
    if text.len() != 64 || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let mut key = [0u8; 32];
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(key)
}

/// The key as 64 lower-case hex digits.
pub fn to_hex(key: &[u8; 32]) -> String {
    key.iter().map(|b| format!("{b:02x}")).collect()
}

/// Why a signing file was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// Not two words.
    #[error("expected `HEXKEY TIMESTAMP`")]
    Format,
    /// The first word is not a key.
    #[error("the key must be 64 hex digits")]
    Key,
    /// The second word is not a number.
    #[error("timestamp is not a number")]
    Timestamp,
}

/// The key and timestamp of a signing file's text.
pub fn parse_state(text: &str) -> Result<([u8; 32], u64), StateError> {
    let mut words = text.split_whitespace();
    let (Some(key), Some(timestamp)) = (words.next(), words.next()) else {
        return Err(StateError::Format);
    };
    let key = parse_hex(key).ok_or(StateError::Key)?;
    let timestamp = timestamp.parse().map_err(|_| StateError::Timestamp)?;
    Ok((key, timestamp))
}

/// A signing file's text for `key` and `timestamp`; [`parse_state`] reads it back.
pub fn format_state(key: &[u8; 32], timestamp: u64) -> String {
    format!("{} {timestamp}\n", to_hex(key))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_keys_round_trip_and_anything_else_is_refused() {
        let key: [u8; 32] = std::array::from_fn(|i| (i * 37) as u8);
        assert_eq!(parse_hex(&to_hex(&key)), Some(key));
        assert_eq!(parse_hex(&"0A".repeat(32)), Some([10; 32]));
        assert_eq!(parse_hex(&"0a".repeat(31)), None);
        assert_eq!(parse_hex(&"0a".repeat(33)), None);
        assert_eq!(parse_hex(&"zz".repeat(32)), None);
        // Signs are not digits, though `from_str_radix` takes them.
        assert_eq!(parse_hex(&format!("+a{}", "00".repeat(31))), None);
        // 64 bytes of multi-byte characters must not panic on a cut character.
        assert_eq!(parse_hex(&"é".repeat(32)), None);
    }

    #[test]
    fn the_signing_file_round_trips_and_names_what_is_wrong() {
        let key = [0xab; 32];
        let text = format_state(&key, 123_456);
        assert_eq!(text, format!("{} 123456\n", "ab".repeat(32)));
        assert_eq!(parse_state(&text), Ok((key, 123_456)));
        assert_eq!(parse_state(""), Err(StateError::Format));
        assert_eq!(parse_state(&"ab".repeat(32)), Err(StateError::Format));
        assert_eq!(parse_state("abc 12"), Err(StateError::Key));
        assert_eq!(
            parse_state(&format!("{} soon", "ab".repeat(32))),
            Err(StateError::Timestamp)
        );
    }
}
