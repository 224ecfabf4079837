//! MAVLink 2 signing on the vehicle (docs/design.md §11): the shared policy of
//! [`kestrel_mavlink::signing`] (which frames pass, replay protection, counters) around the
//! timestamp we sign with. The key and timestamp are persisted by the shell from
//! [`super::Event::SigningChanged`].
//!
//! With a key set, only a frame signed with it may act; RADIO_STATUS and HEARTBEAT pass
//! unsigned for display, and an unsigned HEARTBEAT never counts as a GCS. A lost key is
//! recovered on the vehicle: delete its key file (the parameter file + `.signing`) and restart.

use super::frame::Frame;
pub use kestrel_mavlink::signing::Verdict;
use kestrel_mavlink::signing::{FrameView, Key, Policy, VEHICLE_UNSIGNED};

/// Persist the signing timestamp at least this often (µs of vehicle time).
pub const PERSIST_EVERY_US: u64 = 30_000_000;
/// A refusal is announced by STATUSTEXT at most this often (µs of vehicle time), so that a
/// flood of unsigned frames does not become a flood of texts on the shared link.
pub const SAY_REFUSAL_EVERY_US: u64 = 5_000_000;

/// A key and the timestamp to resume signing from. Its `Debug` never shows the key.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SigningKey {
    /// The shared secret.
    pub key: [u8; 32],
    /// 10 µs units since 2015-01-01.
    pub timestamp: u64,
}

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SigningKey")
            .field("key", &Key(self.key))
            .field("timestamp", &self.timestamp)
            .finish()
    }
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
    /// Unsigned frames let in from the allow-list (for display only).
    pub unauthenticated: u64,
}

/// The vehicle's signing state.
#[derive(Debug, Clone, Default)]
pub struct Signing {
    policy: Option<Policy>,
    /// Our clock, 10 µs units since 2015: max(boot base + vehicle time, last used + 1).
    timestamp: u64,
    base: u64,
    /// Frames judged since boot (kept across key changes).
    pub counters: SigningCounters,
    /// The counters before the current key.
    before: SigningCounters,
    /// When a refusal was last announced (µs of vehicle time).
    said_at: Option<u64>,
}

impl Signing {
    /// Signing state at boot; `wall_base` is the wall clock at boot in 10 µs units since 2015
    /// (the shell reads it; 0 if unknown).
    pub fn new(stored: Option<SigningKey>, wall_base: u64) -> Signing {
        let base = wall_base.max(stored.map_or(0, |s| s.timestamp));
        Signing {
            policy: stored
                .map(|s| Key(s.key))
                .filter(|k| !k.is_zero())
                .map(|k| Policy::new(k, &VEHICLE_UNSIGNED)),
            timestamp: base,
            base,
            ..Signing::default()
        }
    }

    /// Whether a key is set.
    pub fn enabled(&self) -> bool {
        self.policy.is_some()
    }

    /// The key, if any.
    pub fn key(&self) -> Option<&[u8; 32]> {
        self.policy.as_ref().map(|p| &p.key().0)
    }

    /// Install a key (the all-zero key switches signing off); returns the state to persist.
    /// Whether the sender may do so is the caller's judgement.
    pub fn setup(&mut self, key: [u8; 32], initial_timestamp: u64) -> Option<SigningKey> {
        self.before = self.counters;
        let key = Key(key);
        if key.is_zero() {
            self.policy = None;
            return None;
        }
        self.timestamp = self.timestamp.max(initial_timestamp);
        self.base = self.base.max(initial_timestamp);
        let k = key.0;
        self.policy = Some(Policy::new(key, &VEHICLE_UNSIGNED));
        Some(SigningKey {
            key: k,
            timestamp: self.timestamp,
        })
    }

    /// The state to persist now, if a key is set.
    pub fn persistent(&self) -> Option<SigningKey> {
        self.key().map(|&key| SigningKey {
            key,
            timestamp: self.timestamp,
        })
    }

    /// The timestamp for the next outgoing frame at vehicle time `now_us`.
    pub fn next_timestamp(&mut self, now_us: u64) -> u64 {
        self.timestamp = (self.timestamp + 1).max(self.base + now_us / 10);
        self.timestamp
    }

    /// Judge an incoming frame (and count it); None when no key is set (everything may act).
    pub fn check(&mut self, f: &Frame) -> Option<Verdict> {
        let policy = self.policy.as_mut()?;
        let view = FrameView {
            msgid: f.msgid,
            sysid: f.sysid,
            compid: f.compid,
            signed: f.signature.is_some(),
            bytes: &f.bytes,
        };
        let verdict = policy.check(&view, self.timestamp);
        let (b, c) = (self.before, policy.counters);
        self.counters = SigningCounters {
            unsigned: b.unsigned + c.unsigned,
            bad_signature: b.bad_signature + c.bad_signature,
            replay: b.replay + c.replay,
            unauthenticated: b.unauthenticated + c.unauthenticated,
        };
        if verdict == Verdict::Signed {
            // Our clock follows accepted frames (mavlink.io signing rules).
            self.timestamp = self.timestamp.max(policy.latest());
        }
        Some(verdict)
    }

    /// Whether a refusal at `now_us` should be announced (at most once per
    /// [`SAY_REFUSAL_EVERY_US`]); marks it said.
    pub fn say_refusal(&mut self, now_us: u64) -> bool {
        if self
            .said_at
            .is_some_and(|t| now_us < t + SAY_REFUSAL_EVERY_US)
        {
            return false;
        }
        self.said_at = Some(now_us);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn debug_never_shows_the_key() {
        let stored = SigningKey {
            key: [0xAB; 32],
            timestamp: 5,
        };
        let signing = Signing::new(Some(stored), 0);
        for text in [
            format!("{stored:?}"),
            format!("{stored:#?}"),
            format!("{signing:?}"),
            format!("{:?}", super::super::Event::SigningChanged(Some(stored))),
        ] {
            assert!(
                !text.contains("171") && !text.to_lowercase().contains("ab, "),
                "{text}"
            );
        }
    }

    #[test]
    fn refusals_are_announced_at_most_every_few_seconds() {
        let mut s = Signing::default();
        assert!(s.say_refusal(0));
        assert!(!s.say_refusal(SAY_REFUSAL_EVERY_US - 1));
        assert!(s.say_refusal(SAY_REFUSAL_EVERY_US));
    }
}
