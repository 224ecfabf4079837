//! Signing policy of an endpoint: traffic from it must carry a valid MAVLink 2 signature
//! (mavlink.io `message_signing`), checked with a key read from a file; the bridge never sends
//! the key anywhere and forwards signed frames byte for byte.

use std::collections::HashMap;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::framing::{Frame, SIGNATURE_LEN};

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

/// A 32-byte MAVLink 2 signing key.
#[derive(Clone, PartialEq, Eq)]
pub struct Key(pub [u8; 32]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the secret, not even in debug logs.
        f.write_str("Key(..)")
    }
}

impl Key {
    /// Reads a key file: exactly 32 raw bytes, or 64 hex digits, or else a passphrase whose
    /// SHA-256 is the key (what MAVProxy's `signing setup` and pymavlink scripts use).
    pub fn from_file(path: &Path) -> Result<Key, KeyError> {
        let name = path.display().to_string();
        let data = std::fs::read(path).map_err(|source| KeyError::Read {
            path: name.clone(),
            source,
        })?;
        if let Ok(raw) = <[u8; 32]>::try_from(data.as_slice()) {
            return Ok(Key(raw));
        }
        let text = String::from_utf8_lossy(&data);
        let text = text.trim();
        if text.is_empty() {
            return Err(KeyError::Empty(name));
        }
        if let Some(key) = parse_hex(text) {
            return Ok(Key(key));
        }
        Ok(Key::from_passphrase(text))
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

fn parse_hex(text: &str) -> Option<[u8; 32]> {
    if text.len() != 64 {
        return None;
    }
    let mut key = [0u8; 32];
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(text.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(key)
}

/// What the policy says of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Correctly signed and fresh, or unsigned but on the allowed list.
    Accept,
    /// Not signed.
    Unsigned,
    /// The signature does not match the key.
    BadSignature,
    /// The timestamp does not move forward for its stream, or is far in the past.
    Replay,
}

/// A new stream may start at most this far (10 µs units) behind the latest time seen: 1 minute.
const MAX_NEW_STREAM_AGE: u64 = 60 * 100_000;

/// Checks the frames arriving from one endpoint.
#[derive(Debug)]
pub struct Verifier {
    key: Key,
    accept_unsigned: Vec<u32>,
    /// Latest timestamp per (link id, sysid, compid).
    streams: HashMap<(u8, u8, u8), u64>,
    /// Latest timestamp accepted from anyone: the local notion of signing time.
    latest: u64,
}

impl Verifier {
    /// A verifier with a key and the message ids let through unsigned (radios inject their
    /// own RADIO_STATUS unsigned).
    pub fn new(key: Key, accept_unsigned: Vec<u32>) -> Self {
        Verifier {
            key,
            accept_unsigned,
            streams: HashMap::new(),
            latest: 0,
        }
    }

    /// Judges a frame; `now` is the wall clock in signing units (10 µs since 2015-01-01).
    pub fn check(&mut self, frame: &Frame<'_>, now: u64) -> Verdict {
        let Some((covered, trailer)) = frame.signature_parts() else {
            return if self.accept_unsigned.contains(&frame.header.msgid) {
                Verdict::Accept
            } else {
                Verdict::Unsigned
            };
        };
        let link_id = trailer[0];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&trailer[1..7]);
        let timestamp = u64::from_le_bytes(ts);
        if self.key.sign(&[covered, &trailer[..7]]) != trailer[7..SIGNATURE_LEN] {
            return Verdict::BadSignature;
        }
        let stream = (link_id, frame.header.sysid, frame.header.compid);
        let fresh = match self.streams.get(&stream) {
            Some(&last) => timestamp > last,
            None => timestamp + MAX_NEW_STREAM_AGE >= self.latest.max(now),
        };
        if !fresh {
            return Verdict::Replay;
        }
        self.streams.insert(stream, timestamp);
        self.latest = self.latest.max(timestamp);
        Verdict::Accept
    }
}

/// The wall clock in signing units: 10 µs since 2015-01-01T00:00:00Z.
pub fn signing_time(unix: std::time::Duration) -> u64 {
    const EPOCH_2015: u64 = 1_420_070_400;
    (unix.as_micros() as u64 / 10).saturating_sub(EPOCH_2015 * 100_000)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::framing::{MessageTable, scan};

    /// Signs an unsigned v2 frame with `key`, link id 1 and `timestamp`.
    pub fn sign_frame(unsigned: &[u8], key: &Key, timestamp: u64) -> Vec<u8> {
        let mut f = unsigned.to_vec();
        f[2] |= crate::framing::IFLAG_SIGNED;
        // The CRC covers the flags byte, so it changes with the flag.
        let crc_at = f.len() - 2;
        let msgid = u32::from_le_bytes([f[7], f[8], f[9], 0]);
        let extra =
            <mavlink::dialects::ardupilotmega::MavMessage as mavlink::Message>::extra_crc(msgid);
        let crc = mavlink::calculate_crc(&f[1..crc_at], extra);
        f[crc_at..].copy_from_slice(&crc.to_le_bytes());
        f.push(1);
        f.extend_from_slice(&timestamp.to_le_bytes()[..6]);
        let sig = key.sign(&[&f]);
        f.extend_from_slice(&sig);
        f
    }

    fn verdict(v: &mut Verifier, bytes: &[u8], now: u64) -> Verdict {
        let mut out = None;
        scan(
            bytes,
            true,
            MessageTable::get(),
            &mut Default::default(),
            |f| out = Some(v.check(&f, now)),
        );
        out.expect("a frame")
    }

    #[test]
    fn accepts_good_signatures_and_rejects_the_rest() {
        let key = Key::from_passphrase("secret");
        let mut v = Verifier::new(key.clone(), vec![109]);
        let cmd = crate::framing::tests::command(255, (1, 1));
        let now = 1_000_000_000;
        assert_eq!(verdict(&mut v, &cmd, now), Verdict::Unsigned);
        assert_eq!(
            verdict(&mut v, &sign_frame(&cmd, &key, now), now),
            Verdict::Accept
        );
        // The same timestamp again is a replay.
        assert_eq!(
            verdict(&mut v, &sign_frame(&cmd, &key, now), now),
            Verdict::Replay
        );
        let wrong = Key::from_passphrase("other");
        assert_eq!(
            verdict(&mut v, &sign_frame(&cmd, &wrong, now + 1), now),
            Verdict::BadSignature
        );
        // A new stream from two minutes ago is stale.
        let old = crate::framing::tests::command(7, (1, 1));
        let two_minutes = 120 * 100_000;
        assert_eq!(
            verdict(&mut v, &sign_frame(&old, &key, now - two_minutes), now),
            Verdict::Replay
        );
    }

    #[test]
    fn key_files_take_raw_hex_or_passphrase() {
        let dir = std::env::temp_dir().join(format!("gcs-bridge-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let raw = dir.join("raw");
        std::fs::write(&raw, [7u8; 32]).unwrap();
        assert_eq!(Key::from_file(&raw).unwrap(), Key([7; 32]));
        let hex = dir.join("hex");
        std::fs::write(&hex, format!("{}\n", "0a".repeat(32))).unwrap();
        assert_eq!(Key::from_file(&hex).unwrap(), Key([10; 32]));
        let pass = dir.join("pass");
        std::fs::write(&pass, "secret\n").unwrap();
        assert_eq!(
            Key::from_file(&pass).unwrap(),
            Key::from_passphrase("secret")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
