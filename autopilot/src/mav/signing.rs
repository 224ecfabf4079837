//! MAVLink 2 signing policy (mavlink-notes §3): which frames pass, replay protection, and the
//! timestamp we sign with. The key and timestamp are persisted by the shell from
//! [`super::Event::SigningChanged`].

use super::frame::Frame;
use std::collections::HashMap;

/// HEARTBEAT and RADIO_STATUS pass unsigned, like MAVProxy's whitelist.
const ALWAYS_UNSIGNED_OK: [u32; 2] = [0, 109];
/// The messages that change the vehicle and are refused unsigned once a key is set.
const NEED_SIGNATURE: [u32; 4] = [76, 75, 23, 82];
/// A new signed stream may start at most a minute behind our clock (10 µs units).
const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Persist the signing timestamp at least this often (µs of vehicle time).
pub const PERSIST_EVERY_US: u64 = 30_000_000;

/// A key and the timestamp to resume signing from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SigningKey {
    /// The shared secret.
    pub key: [u8; 32],
    /// 10 µs units since 2015-01-01.
    pub timestamp: u64,
}

/// What the policy says about one incoming frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Process it.
    Accept,
    /// Drop it: unsigned, and one of the messages that need a signature.
    Unsigned,
    /// Drop it: the signature does not match the key.
    BadSignature,
    /// Drop it: the timestamp is not newer than the stream's last one, or too old.
    Replay,
}

/// Counters of refused frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SigningCounters {
    /// Unsigned frames refused.
    pub unsigned: u64,
    /// Badly signed frames.
    pub bad_signature: u64,
    /// Replayed or stale frames.
    pub replay: u64,
}

/// The vehicle's signing state.
#[derive(Debug, Clone, Default)]
pub struct Signing {
    key: Option<[u8; 32]>,
    /// Our clock, 10 µs units since 2015: max(boot base + vehicle time, last used + 1).
    timestamp: u64,
    base: u64,
    streams: HashMap<(u8, u8, u8), u64>,
    /// What was refused.
    pub counters: SigningCounters,
}

impl Signing {
    /// Signing state at boot; `wall_base` is the wall clock at boot in 10 µs units since 2015
    /// (the shell reads it; 0 if unknown).
    pub fn new(stored: Option<SigningKey>, wall_base: u64) -> Signing {
        let base = wall_base.max(stored.map_or(0, |s| s.timestamp));
        Signing {
            key: stored.map(|s| s.key),
            timestamp: base,
            base,
            ..Signing::default()
        }
    }

    /// Whether a key is set.
    pub fn enabled(&self) -> bool {
        self.key.is_some()
    }

    /// The key, if any.
    pub fn key(&self) -> Option<&[u8; 32]> {
        self.key.as_ref()
    }

    /// Install a key (an all-zero key with timestamp 0 switches signing off); returns the
    /// state to persist.
    pub fn setup(&mut self, key: [u8; 32], initial_timestamp: u64) -> Option<SigningKey> {
        if key == [0; 32] && initial_timestamp == 0 {
            self.key = None;
            self.streams.clear();
            return None;
        }
        self.key = Some(key);
        self.timestamp = self.timestamp.max(initial_timestamp);
        self.base = self.base.max(initial_timestamp);
        self.streams.clear();
        Some(SigningKey {
            key,
            timestamp: self.timestamp,
        })
    }

    /// The state to persist now, if a key is set.
    pub fn persistent(&self) -> Option<SigningKey> {
        self.key.map(|key| SigningKey {
            key,
            timestamp: self.timestamp,
        })
    }

    /// The timestamp for the next outgoing frame at vehicle time `now_us`.
    pub fn next_timestamp(&mut self, now_us: u64) -> u64 {
        self.timestamp = (self.timestamp + 1).max(self.base + now_us / 10);
        self.timestamp
    }

    /// Judge an incoming frame (and count refusals).
    pub fn check(&mut self, f: &Frame) -> Verdict {
        let Some(key) = self.key else {
            return Verdict::Accept;
        };
        let verdict = match f.signature {
            None if ALWAYS_UNSIGNED_OK.contains(&f.msgid) || !NEED_SIGNATURE.contains(&f.msgid) => {
                Verdict::Accept
            }
            None => Verdict::Unsigned,
            Some(_) if !f.signature_valid(&key) => Verdict::BadSignature,
            Some(s) => {
                let stream = (s.link_id, f.sysid, f.compid);
                let fresh = match self.streams.get(&stream) {
                    Some(&last) => s.timestamp > last,
                    None => s.timestamp + NEW_STREAM_WINDOW >= self.timestamp,
                };
                if fresh {
                    self.streams.insert(stream, s.timestamp);
                    // Our clock follows accepted frames (mavlink.io signing rules).
                    self.timestamp = self.timestamp.max(s.timestamp);
                    Verdict::Accept
                } else {
                    Verdict::Replay
                }
            }
        };
        match verdict {
            Verdict::Unsigned => self.counters.unsigned += 1,
            Verdict::BadSignature => self.counters.bad_signature += 1,
            Verdict::Replay => self.counters.replay += 1,
            Verdict::Accept => {}
        }
        verdict
    }
}
