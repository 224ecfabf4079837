//! The MAVLink 2 signing policy of the vehicle and the bridge, as mavlink.io's
//! `guide/message_signing` means it: once a key is set, a frame is accepted only with a valid
//! signature and a timestamp newer than its stream's last one, except for a short allow-list of
//! messages that radios and ground stations send unsigned.
//!
//! Pure state, no clock: the caller passes its own notion of "now" in signing units.

use std::collections::HashMap;
use std::path::Path;

use mavlink::MessageData;
#[allow(deprecated)]
use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, RADIO_DATA, RADIO_STATUS_DATA};
use sha2::{Digest, Sha256};

/// Length of a MAVLink 2 signature trailer: link id, 48-bit timestamp, 48-bit signature.
pub const TRAILER_LEN: usize = 13;
/// Incompatibility flag of a signed frame.
pub const IFLAG_SIGNED: u8 = 0x01;
/// A new stream may start at most a minute behind our clock (10 µs units), as the guide says.
pub const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Streams remembered at most; the stalest is forgotten first (memory stays bounded even if a
/// key holder sends from every link id, system and component).
pub const MAX_STREAMS: usize = 1024;

/// The message the guide names as the one to accept unsigned: radios inject their own
/// RADIO_STATUS and cannot sign it.
pub const RADIO_STATUS: u32 = RADIO_STATUS_DATA::ID;
/// ArduPilot's older radio report, injected unsigned by the same radios.
#[allow(deprecated)]
pub const RADIO: u32 = RADIO_DATA::ID;
/// HEARTBEAT: accepted unsigned only so that a link shows who is on it; it must never count as
/// a GCS (the failsafe) — callers tell by [`Verdict::Unauthenticated`].
pub const HEARTBEAT: u32 = HEARTBEAT_DATA::ID;

/// The vehicle's allow-list: RADIO_STATUS (the guide) and HEARTBEAT (link display only).
pub const VEHICLE_UNSIGNED: [u32; 2] = [RADIO_STATUS, HEARTBEAT];
/// The bridge's default allow-list: what radios inject unsigned.
pub const RADIO_UNSIGNED: [u32; 2] = [RADIO_STATUS, RADIO];

/// Why a key file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The file could not be read.
    #[error("cannot read key file {path}: {source}")]
    Read {
        /// The key file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is empty.
    #[error("key file {0} is empty")]
    Empty(String),
}

/// A 32-byte MAVLink 2 signing key. Its `Debug` never shows the bytes.
#[derive(Clone, PartialEq, Eq)]
pub struct Key(pub [u8; 32]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the secret, not even in debug logs.
        f.write_str("Key(..)")
    }
}

impl Key {
    /// The all-zero key: what SETUP_SIGNING sends to switch signing off.
    pub fn is_zero(&self) -> bool {
        self.0 == [0; 32]
    }

    /// Reads a key file: exactly 32 raw bytes, or 64 hex digits, or else a passphrase whose
    /// SHA-256 is the key (what MAVProxy's `signing setup` and pymavlink scripts use).
    pub fn from_file(path: &Path) -> Result<Key, KeyError> {
        let name = path.display().to_string();
        let data = std::fs::read(path).map_err(|source| KeyError::Read {
            path: name.clone(),
            source,
        })?;
        Key::from_bytes(&data).ok_or(KeyError::Empty(name))
    }

    /// A key from a key file's contents (see [`Key::from_file`]); None if it is blank.
    pub fn from_bytes(data: &[u8]) -> Option<Key> {
        if let Ok(raw) = <[u8; 32]>::try_from(data) {
            return Some(Key(raw));
        }
        let text = String::from_utf8_lossy(data);
        let text = text.trim();
        if text.is_empty() {
            return None;
        }
        Some(crate::key::parse_hex(text).map_or_else(|| Key::from_passphrase(text), Key))
    }

    /// The key of a passphrase: its SHA-256.
    pub fn from_passphrase(passphrase: &str) -> Key {
        Key(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// The 6-byte signature of `parts` laid end to end: everything before the signature value
    /// in a signed frame (header from STX, payload, CRC, link id, timestamp).
    pub fn sign(&self, parts: &[&[u8]]) -> [u8; 6] {
        let mut h = Sha256::new();
        h.update(self.0);
        for part in parts {
            h.update(part);
        }
        let digest = h.finalize();
        let mut sig = [0u8; 6];
        sig.copy_from_slice(&digest[..6]);
        sig
    }
}

/// What the policy needs of one frame, whatever framer found it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameView<'a> {
    /// Message id.
    pub msgid: u32,
    /// Sender's system id.
    pub sysid: u8,
    /// Sender's component id.
    pub compid: u8,
    /// The incompatibility flag [`IFLAG_SIGNED`] is set.
    pub signed: bool,
    /// The whole frame from its start marker, with its trailer when signed.
    pub bytes: &'a [u8],
}

/// The signature trailer of a signed frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Trailer {
    /// The sender's link id.
    pub link_id: u8,
    /// 10 µs units since 2015-01-01, 48 bits.
    pub timestamp: u64,
    /// First 48 bits of the SHA-256.
    pub value: [u8; 6],
}

impl FrameView<'_> {
    /// The trailer, if the frame is signed and long enough to carry one.
    pub fn trailer(&self) -> Option<Trailer> {
        if !self.signed || self.bytes.len() < TRAILER_LEN + 1 {
            return None;
        }
        let t = &self.bytes[self.bytes.len() - TRAILER_LEN..];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&t[1..7]);
        Some(Trailer {
            link_id: t[0],
            timestamp: u64::from_le_bytes(ts),
            value: t[7..13].try_into().expect("6 bytes"),
        })
    }
}

/// What the policy says of one frame. Two verdicts accept it: the caller must tell them apart
/// ([`Verdict::authenticated`]): only a signed frame may act.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Accepted because signed with the key, and fresh.
    Signed,
    /// Accepted unsigned because its message is on the allow-list: display it, forward it,
    /// never let it act (a HEARTBEAT accepted this way is not a GCS).
    Unauthenticated,
    /// Refused: not signed, and not on the allow-list.
    Unsigned,
    /// Refused: the signature does not match the key (or the trailer is cut).
    BadSignature,
    /// Refused: the timestamp does not move forward for its stream, or a new stream starts
    /// more than [`NEW_STREAM_WINDOW`] behind our clock.
    Replay,
}

impl Verdict {
    /// The frame may be processed (displayed, forwarded).
    pub fn accepted(self) -> bool {
        matches!(self, Verdict::Signed | Verdict::Unauthenticated)
    }

    /// The frame was signed with the key: it may act.
    pub fn authenticated(self) -> bool {
        self == Verdict::Signed
    }
}

/// What the policy judged, by verdict.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Accepted, signed.
    pub signed: u64,
    /// Accepted unsigned from the allow-list.
    pub unauthenticated: u64,
    /// Refused unsigned.
    pub unsigned: u64,
    /// Refused, bad signature.
    pub bad_signature: u64,
    /// Refused, replayed or stale.
    pub replay: u64,
}

/// The policy of one key: which frames pass, replay state, counters.
#[derive(Debug, Clone)]
pub struct Policy {
    key: Key,
    allow_unsigned: Vec<u32>,
    /// Latest timestamp per (link id, sysid, compid).
    streams: HashMap<(u8, u8, u8), u64>,
    /// Latest timestamp accepted from anyone.
    latest: u64,
    /// What was judged.
    pub counters: Counters,
}

impl Policy {
    /// A policy checking with `key`, letting the message ids of `allow_unsigned` in unsigned
    /// (see [`VEHICLE_UNSIGNED`], [`RADIO_UNSIGNED`]).
    pub fn new(key: Key, allow_unsigned: &[u32]) -> Policy {
        Policy {
            key,
            allow_unsigned: allow_unsigned.to_vec(),
            streams: HashMap::new(),
            latest: 0,
            counters: Counters::default(),
        }
    }

    /// The key.
    pub fn key(&self) -> &Key {
        &self.key
    }

    /// The latest timestamp accepted from any stream.
    pub fn latest(&self) -> u64 {
        self.latest
    }

    /// Judges a frame and counts the verdict; `now` is the caller's clock in signing units
    /// (10 µs since 2015-01-01): a new stream may start at most a minute behind it.
    pub fn check(&mut self, frame: &FrameView<'_>, now: u64) -> Verdict {
        let verdict = self.judge(frame, now);
        let c = &mut self.counters;
        match verdict {
            Verdict::Signed => c.signed += 1,
            Verdict::Unauthenticated => c.unauthenticated += 1,
            Verdict::Unsigned => c.unsigned += 1,
            Verdict::BadSignature => c.bad_signature += 1,
            Verdict::Replay => c.replay += 1,
        }
        verdict
    }

    fn judge(&mut self, frame: &FrameView<'_>, now: u64) -> Verdict {
        if !frame.signed {
            return if self.allow_unsigned.contains(&frame.msgid) {
                Verdict::Unauthenticated
            } else {
                Verdict::Unsigned
            };
        }
        let Some(t) = frame.trailer() else {
            return Verdict::BadSignature;
        };
        let covered = &frame.bytes[..frame.bytes.len() - 6];
        if self.key.sign(&[covered]) != t.value {
            return Verdict::BadSignature;
        }
        let stream = (t.link_id, frame.sysid, frame.compid);
        let fresh = match self.streams.get(&stream) {
            Some(&last) => t.timestamp > last,
            None => t.timestamp + NEW_STREAM_WINDOW >= self.latest.max(now),
        };
        if !fresh {
            return Verdict::Replay;
        }
        if self.streams.len() >= MAX_STREAMS && !self.streams.contains_key(&stream) {
            let stalest = self
                .streams
                .iter()
                .min_by_key(|(_, ts)| **ts)
                .map(|(k, _)| *k);
            if let Some(k) = stalest {
                self.streams.remove(&k);
            }
        }
        self.streams.insert(stream, t.timestamp);
        self.latest = self.latest.max(t.timestamp);
        Verdict::Signed
    }
}

/// The wall clock in signing units: 10 µs since 2015-01-01T00:00:00Z.
pub fn signing_time(unix: std::time::Duration) -> u64 {
    const EPOCH_2015: u64 = 1_420_070_400;
    (unix.as_micros() as u64 / 10).saturating_sub(EPOCH_2015 * 100_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal signed v2 frame (the CRC is not the policy's business).
    fn frame(key: &Key, msgid: u32, sysid: u8, link_id: u8, ts: u64) -> Vec<u8> {
        let id = msgid.to_le_bytes();
        let mut f = vec![
            0xFD,
            1,
            IFLAG_SIGNED,
            0,
            0,
            sysid,
            1,
            id[0],
            id[1],
            id[2],
            42,
            0,
            0,
        ];
        f.push(link_id);
        f.extend_from_slice(&ts.to_le_bytes()[..6]);
        let sig = key.sign(&[&f]);
        f.extend_from_slice(&sig);
        f
    }

    fn view(bytes: &[u8], msgid: u32, sysid: u8) -> FrameView<'_> {
        FrameView {
            msgid,
            sysid,
            compid: 1,
            signed: bytes[2] & IFLAG_SIGNED != 0,
            bytes,
        }
    }

    #[test]
    fn debug_never_shows_the_key() {
        let key = Key([0xAB; 32]);
        for text in [format!("{key:?}"), format!("{key:#?}")] {
            assert!(!text.to_lowercase().contains("ab"), "{text}");
            assert!(!text.contains("171"), "{text}");
        }
        let p = Policy::new(key, &VEHICLE_UNSIGNED);
        let text = format!("{p:?}");
        assert!(
            !text.contains("171") && !text.to_lowercase().contains("0xab"),
            "{text}"
        );
    }

    #[test]
    fn signed_fresh_frames_pass_the_rest_is_refused_and_counted() {
        let key = Key::from_passphrase("secret");
        let mut p = Policy::new(key.clone(), &VEHICLE_UNSIGNED);
        let now = 1_000_000_000;
        let mut unsigned = frame(&key, 11, 255, 0, now);
        unsigned[2] = 0;
        assert_eq!(p.check(&view(&unsigned, 11, 255), now), Verdict::Unsigned);
        assert_eq!(
            p.check(&view(&unsigned, HEARTBEAT, 255), now),
            Verdict::Unauthenticated
        );
        assert!(!Verdict::Unauthenticated.authenticated());
        let good = frame(&key, 11, 255, 0, now);
        assert_eq!(p.check(&view(&good, 11, 255), now), Verdict::Signed);
        assert_eq!(p.check(&view(&good, 11, 255), now), Verdict::Replay);
        let wrong = frame(&Key::from_passphrase("other"), 11, 255, 0, now + 1);
        assert_eq!(p.check(&view(&wrong, 11, 255), now), Verdict::BadSignature);
        // A new stream two minutes old is stale; one 59 s old is not.
        let old = frame(&key, 11, 7, 0, now - 120 * 100_000);
        assert_eq!(p.check(&view(&old, 11, 7), now), Verdict::Replay);
        let recent = frame(&key, 11, 8, 0, now - 59 * 100_000);
        assert_eq!(p.check(&view(&recent, 11, 8), now), Verdict::Signed);
        // A cut trailer is a bad signature, not a panic.
        assert_eq!(
            p.check(&view(&good[..12], 11, 255), now),
            Verdict::BadSignature
        );
        let c = p.counters;
        assert_eq!(
            (
                c.signed,
                c.unauthenticated,
                c.unsigned,
                c.bad_signature,
                c.replay
            ),
            (2, 1, 1, 2, 2)
        );
    }

    #[test]
    fn the_stream_table_is_bounded() {
        let key = Key([1; 32]);
        let mut p = Policy::new(key.clone(), &[]);
        let now = 10_000_000;
        for i in 0..(MAX_STREAMS as u64 + 50) {
            let f = frame(&key, 11, (i % 256) as u8, (i / 256) as u8, now + i);
            assert_eq!(
                p.check(&view(&f, 11, (i % 256) as u8), now),
                Verdict::Signed
            );
        }
        assert_eq!(p.streams.len(), MAX_STREAMS);
    }

    #[test]
    fn key_bytes_take_raw_hex_or_passphrase() {
        assert_eq!(Key::from_bytes(&[7u8; 32]), Some(Key([7; 32])));
        let hex = format!("{}\n", "0a".repeat(32));
        assert_eq!(Key::from_bytes(hex.as_bytes()), Some(Key([10; 32])));
        assert_eq!(
            Key::from_bytes(b"secret\n"),
            Some(Key::from_passphrase("secret"))
        );
        assert_eq!(Key::from_bytes(b" \n"), None);
    }
}
