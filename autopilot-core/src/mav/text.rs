//! What the vehicle says in words: STATUSTEXT chunking (MAVLink 2), the version banner, and
//! ArduCopter's wording for refused modes.
//!
//! STATUSTEXT carries 50 bytes. A longer text goes out as MAVLink 2 defines it: chunks that
//! share a non-zero `id`, `chunk_seq` 0, 1, 2…, every chunk but the last exactly 50 bytes, the
//! last one shorter (NUL-terminated), so MAVProxy and pymavlink-based tools put it back
//! together. A text of up to 50 bytes goes out as before, in one message with `id` 0.

use crate::Mode;
use mavlink::dialects::ardupilotmega::{CopterMode, MavSeverity, STATUSTEXT_DATA};

/// Bytes in one STATUSTEXT.
pub const CHUNK: usize = 50;
/// Longest text sent, bytes (longer ones are cut at a character boundary): four chunks,
/// enough for every text the vehicle builds, and a bound on what one event may queue.
pub const MAX_TEXT: usize = 4 * CHUNK;

/// Ids for chunked texts: non-zero, so a receiver can tell the chunks of one text from
/// another's.
#[derive(Debug, Clone, Default)]
pub struct TextIds {
    last: u16,
}

impl TextIds {
    /// The next id (1…65535, then 1 again).
    pub fn take(&mut self) -> u16 {
        self.last = self.last.checked_add(1).unwrap_or(1);
        self.last
    }
}

/// `text` cut to at most `max` bytes at a character boundary.
fn cut(text: &str, max: usize) -> &str {
    if text.len() <= max {
        return text;
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

/// The STATUSTEXTs that carry `text`; `ids` gives the chunk id when it needs more than one.
pub fn statustexts(severity: MavSeverity, text: &str, ids: &mut TextIds) -> Vec<STATUSTEXT_DATA> {
    let text = cut(text, MAX_TEXT);
    let message = |bytes: &[u8], id: u16, chunk_seq: u8| {
        let mut t = [0u8; CHUNK];
        t[..bytes.len()].copy_from_slice(bytes);
        STATUSTEXT_DATA {
            severity,
            text: t.into(),
            id,
            chunk_seq,
        }
    };
    if text.len() <= CHUNK {
        return vec![message(text.as_bytes(), 0, 0)];
    }
    let id = ids.take();
    let mut out = Vec::new();
    let mut rest = text;
    while !rest.is_empty() {
        let piece = cut(rest, CHUNK);
        rest = &rest[piece.len()..];
        let mut bytes = piece.as_bytes().to_vec();
        // A chunk shorter than 50 bytes ends the text for a receiver: one cut short by a
        // character boundary is padded with spaces when more follows.
        if !rest.is_empty() {
            bytes.resize(CHUNK, b' ');
        }
        out.push(message(&bytes, id, out.len() as u8));
    }
    // Exactly 50 bytes in the last chunk: an empty chunk says the text ended.
    if text.len().is_multiple_of(CHUNK) {
        out.push(message(&[], id, out.len() as u8));
    }
    out
}

/// The workspace version and the git commit built from (empty without git).
pub fn git_hash() -> &'static str {
    env!("KESTREL_GIT_HASH")
}

/// The firmware line of the banner, as ArduCopter's "ArduCopter V4.5.7 (abcdef12)".
pub fn firmware_string() -> String {
    let version = format!("Kestrel V{}", env!("CARGO_PKG_VERSION"));
    match git_hash() {
        "" => version,
        hash => format!("{version} ({hash})"),
    }
}

/// What ArduCopter sends at boot, on a parameter download and when asked for its version
/// (MAVProxy's `version` shows these lines): the firmware and the frame.
pub fn banner() -> Vec<String> {
    // FRAME_CLASS 1 / FRAME_TYPE 1 are the only frame built; ArduCopter's wording.
    vec![firmware_string(), "Frame: QUAD/X".to_owned()]
}

/// ArduCopter's modes by the dialect's COPTER_MODE and their names as pymavlink's
/// `mode_mapping_acm` spells them.
const COPTER_MODES: [(CopterMode, &str); 26] = {
    use CopterMode as C;
    [
        (C::COPTER_MODE_STABILIZE, "STABILIZE"),
        (C::COPTER_MODE_ACRO, "ACRO"),
        (C::COPTER_MODE_ALT_HOLD, "ALT_HOLD"),
        (C::COPTER_MODE_AUTO, "AUTO"),
        (C::COPTER_MODE_GUIDED, "GUIDED"),
        (C::COPTER_MODE_LOITER, "LOITER"),
        (C::COPTER_MODE_RTL, "RTL"),
        (C::COPTER_MODE_CIRCLE, "CIRCLE"),
        (C::COPTER_MODE_LAND, "LAND"),
        (C::COPTER_MODE_DRIFT, "DRIFT"),
        (C::COPTER_MODE_SPORT, "SPORT"),
        (C::COPTER_MODE_FLIP, "FLIP"),
        (C::COPTER_MODE_AUTOTUNE, "AUTOTUNE"),
        (C::COPTER_MODE_POSHOLD, "POSHOLD"),
        (C::COPTER_MODE_BRAKE, "BRAKE"),
        (C::COPTER_MODE_THROW, "THROW"),
        (C::COPTER_MODE_AVOID_ADSB, "AVOID_ADSB"),
        (C::COPTER_MODE_GUIDED_NOGPS, "GUIDED_NOGPS"),
        (C::COPTER_MODE_SMART_RTL, "SMART_RTL"),
        (C::COPTER_MODE_FLOWHOLD, "FLOWHOLD"),
        (C::COPTER_MODE_FOLLOW, "FOLLOW"),
        (C::COPTER_MODE_ZIGZAG, "ZIGZAG"),
        (C::COPTER_MODE_SYSTEMID, "SYSTEMID"),
        (C::COPTER_MODE_AUTOROTATE, "AUTOROTATE"),
        (C::COPTER_MODE_AUTO_RTL, "AUTO_RTL"),
        (C::COPTER_MODE_TURTLE, "TURTLE"),
    ]
};

/// ArduCopter's mode names by number (pymavlink's `mode_mapping_acm`), for refusals of modes
/// ArduCopter has and Kestrel does not.
pub fn arducopter_mode_name(number: u32) -> Option<&'static str> {
    COPTER_MODES
        .iter()
        .find(|(mode, _)| *mode as u32 == number)
        .map(|&(_, name)| name)
}

/// Every mode the core flies, in number order.
pub fn modes() -> Vec<Mode> {
    (0..=u8::MAX as u32)
        .filter_map(|n| Mode::try_from(n).ok())
        .collect()
}

/// "STABILIZE 0, ALT_HOLD 2, …": the modes a user may ask for.
pub fn mode_list() -> String {
    modes()
        .iter()
        .map(|m| format!("{} {}", m.name(), m.number()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The refusal of mode `number` (`shown` as the request wrote it), in ArduCopter's words:
/// "Mode change to RTL failed: …" for a mode ArduCopter has, "No such mode 99" otherwise;
/// both name the modes Kestrel flies.
pub fn mode_refused(number: Option<u32>, shown: &str) -> String {
    match number.and_then(arducopter_mode_name) {
        Some(name) => format!(
            "Mode change to {name} failed: not built in Kestrel (modes: {})",
            mode_list()
        ),
        None => format!("No such mode {shown} (Kestrel modes: {})", mode_list()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copter_mode_names_are_the_dialects_without_its_prefix() {
        for (mode, name) in COPTER_MODES {
            assert_eq!(format!("{mode:?}"), format!("COPTER_MODE_{name}"));
        }
        assert_eq!(arducopter_mode_name(6), Some("RTL"));
        assert_eq!(arducopter_mode_name(20), Some("GUIDED_NOGPS"));
        assert_eq!(arducopter_mode_name(8), None);
    }

    fn joined(chunks: &[STATUSTEXT_DATA]) -> String {
        let mut bytes = Vec::new();
        for c in chunks {
            let t: &[u8] = &c.text[..];
            bytes.extend(t.iter().take_while(|&&b| b != 0));
        }
        String::from_utf8(bytes).unwrap()
    }

    #[test]
    fn chunks_share_an_id_and_the_last_is_short() {
        let mut ids = TextIds::default();
        let sev = MavSeverity::MAV_SEVERITY_INFO;
        let short = statustexts(sev, "hello", &mut ids);
        assert_eq!((short.len(), short[0].id, short[0].chunk_seq), (1, 0, 0));
        for len in [51, 99, 100, 101, 150, MAX_TEXT, MAX_TEXT + 7] {
            let text: String = (0..len).map(|i| (b'a' + (i % 26) as u8) as char).collect();
            let c = statustexts(sev, &text, &mut ids);
            let id = c[0].id;
            assert_ne!(id, 0);
            for (k, m) in c.iter().enumerate() {
                assert_eq!((m.id, m.chunk_seq as usize), (id, k), "{len}");
            }
            let last: &[u8] = &c.last().unwrap().text[..];
            assert!(last.contains(&0), "{len}: the last chunk ends in NUL");
            assert_eq!(joined(&c), &text[..len.min(MAX_TEXT)], "{len}");
        }
    }

    #[test]
    fn multibyte_characters_are_never_split() {
        let mut ids = TextIds::default();
        let text = format!("{}é{}", "x".repeat(49), "y".repeat(60));
        let c = statustexts(MavSeverity::MAV_SEVERITY_INFO, &text, &mut ids);
        let first: &[u8] = &c[0].text[..];
        assert_eq!(first.len(), CHUNK);
        assert!(std::str::from_utf8(first).is_ok());
        assert!(joined(&c).contains('é'));
    }

    #[test]
    fn refusals_name_the_mode_as_arducopter_does() {
        assert!(mode_refused(Some(6), "6").starts_with("Mode change to RTL failed: "));
        let none = mode_refused(Some(99), "99");
        assert!(none.starts_with("No such mode 99"), "{none}");
        assert!(none.contains("GUIDED_NOGPS 20"), "{none}");
    }
}
