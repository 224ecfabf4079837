//! Signing policy of an endpoint: traffic from it must carry a valid MAVLink 2 signature
//! (mavlink.io `message_signing`), checked with a key read from a file; the bridge never sends
//! the key anywhere and forwards signed frames byte for byte.
//!
//! The policy itself is the vehicle's: [`kestrel_mavlink::signing::Policy`] (key, signature
//! check, per-stream replay protection, allow-list, counters). This module only hands it the
//! bridge's frames.

use kestrel_mavlink::signing::Policy;
pub use kestrel_mavlink::signing::{Key, KeyError, RADIO_UNSIGNED, Verdict, signing_time};

use crate::framing::Frame;

/// Checks the frames arriving from one endpoint.
#[derive(Debug)]
pub struct Verifier {
    policy: Policy,
}

impl Verifier {
    /// A verifier with a key and the message ids let through unsigned (radios inject their
    /// own RADIO_STATUS unsigned).
    pub fn new(key: Key, accept_unsigned: Vec<u32>) -> Self {
        Verifier {
            policy: Policy::new(key, &accept_unsigned),
        }
    }

    /// Judges a frame; `now` is the wall clock in signing units (10 µs since 2015-01-01).
    /// [`Verdict::Signed`] and [`Verdict::Unauthenticated`] (allow-listed) pass.
    pub fn check(&mut self, frame: &Frame<'_>, now: u64) -> Verdict {
        self.policy.check(&frame.view(), now)
    }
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
            Verdict::Signed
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
    fn radios_pass_unsigned_but_only_as_unauthenticated() {
        let key = Key::from_passphrase("secret");
        let mut v = Verifier::new(key, RADIO_UNSIGNED.to_vec());
        let radio = crate::framing::tests::frame_of(
            mavlink::MavlinkVersion::V2,
            51,
            0,
            &mavlink::dialects::ardupilotmega::MavMessage::RADIO_STATUS(Default::default()),
        );
        let v1 = verdict(&mut v, &radio, 1);
        assert!(v1.accepted() && !v1.authenticated(), "{v1:?}");
        // A spoofed heartbeat is not on the bridge's list: a GCS link needs it signed.
        let hb = crate::framing::tests::heartbeat(1, 0);
        assert_eq!(verdict(&mut v, &hb, 1), Verdict::Unsigned);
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
