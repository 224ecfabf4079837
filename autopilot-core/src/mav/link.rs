//! One MAVLink link as the services see it: its framer, sequence number, the replies waiting to
//! go out, the telemetry schedule, a parameter download in progress, and — on a serial link —
//! the byte budget that keeps it under 80 % of the line rate; and the peer table of a udpin link.

use super::frame::{Framer, FramingCounters, Payload, UNKNOWN_IDS};
use super::telemetry::Schedule;
use crate::Micros;
use kestrel_mavlink::frame::MessageTable;
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

/// Replies queued at most per link; older ones are dropped (and counted) beyond this.
const QUEUE_CAP: usize = 512;
/// Share of the line rate a serial link may use.
const BUDGET_SHARE: f64 = 0.8;

/// How a link carries bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Carrier {
    /// Each call to `handle` is one datagram (UDP).
    Datagram,
    /// A byte stream without a rate limit (TCP).
    Stream,
    /// A serial line at this baud rate: a byte stream with a budget of 80 % of baud/10 bytes/s.
    Serial(u32),
}

/// A link's static description.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkConfig {
    /// For logs and STATUSTEXT (e.g. the connection string).
    pub name: String,
    /// How it carries bytes.
    pub carrier: Carrier,
    /// SETUP_SIGNING is accepted on it (a local or wired link).
    pub trusted: bool,
}

/// Counters of one link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// What the framer found and skipped.
    pub framing: FramingCounters,
    /// Frames with a good CRC whose payload did not decode.
    pub undecodable: u64,
    /// Frames addressed to another system or component.
    pub not_for_us: u64,
    /// Replies dropped because the queue was full.
    pub queue_overflow: u64,
    /// Frames sent.
    pub sent: u64,
    /// Bytes sent.
    pub sent_bytes: u64,
}

/// One link's state.
#[derive(Debug, Clone)]
pub struct Link {
    /// Static description.
    pub config: LinkConfig,
    /// Incoming framing per peer (0 for a single stream or for datagrams).
    framers: BTreeMap<u64, Framer>,
    /// Counters of framers of peers that left.
    closed: FramingCounters,
    /// Outgoing sequence number.
    pub seq: u8,
    /// Replies and announcements, served before streams.
    pub replies: VecDeque<Payload>,
    /// Telemetry rates of this link.
    pub schedule: Schedule,
    /// Next index of a parameter download in progress.
    pub param_cursor: Option<usize>,
    /// Counters.
    pub counters: LinkCounters,
    budget: f64,
    budget_at: Option<Micros>,
}

impl Link {
    /// A fresh link.
    pub fn new(config: LinkConfig) -> Link {
        Link {
            config,
            framers: BTreeMap::new(),
            closed: FramingCounters::default(),
            seq: 0,
            replies: VecDeque::new(),
            schedule: Schedule::default(),
            param_cursor: None,
            counters: LinkCounters::default(),
            budget: 0.0,
            budget_at: None,
        }
    }

    /// The framer of one peer.
    pub fn framer(&mut self, peer: u64) -> &mut Framer {
        self.framers.entry(peer).or_default()
    }

    /// Forget a peer's framer, keeping its counts.
    pub fn close_peer(&mut self, peer: u64) {
        if let Some(f) = self.framers.remove(&peer) {
            self.closed += f.counters;
        }
    }

    /// Framing counters over all peers, past and present.
    pub fn framing_counters(&self) -> FramingCounters {
        self.framers
            .values()
            .fold(self.closed, |acc, f| acc + f.counters)
    }

    /// Queue a reply; a full queue drops its oldest entry.
    pub fn queue(&mut self, msg: Payload) {
        if self.replies.len() >= QUEUE_CAP {
            self.replies.pop_front();
            self.counters.queue_overflow += 1;
        }
        self.replies.push_back(msg);
    }

    /// Refill the byte budget for `now`; unlimited links always have room.
    pub fn refill(&mut self, now: Micros) {
        let Carrier::Serial(baud) = self.config.carrier else {
            return;
        };
        let rate = BUDGET_SHARE * f64::from(baud) / 10.0;
        // A burst of at most 50 ms worth (and at least one full frame) keeps the average honest.
        let cap = (rate * 0.05).max(300.0);
        let dt = self.budget_at.map_or(0.0, |t| now.secs_since(t).max(0.0));
        self.budget = (self.budget + rate * dt).min(cap);
        self.budget_at = Some(now);
    }

    /// Whether a frame of `len` bytes fits the budget now.
    pub fn fits(&self, len: usize) -> bool {
        !matches!(self.config.carrier, Carrier::Serial(_)) || self.budget >= len as f64
    }

    /// Account a frame of `len` bytes as sent.
    pub fn spend(&mut self, len: usize) {
        if matches!(self.config.carrier, Carrier::Serial(_)) {
            self.budget -= len as f64;
        }
        self.seq = self.seq.wrapping_add(1);
        self.counters.sent += 1;
        self.counters.sent_bytes += len as u64;
    }
}

/// Peers a udpin link answers at most.
pub const UDP_PEERS_MAX: usize = 16;
/// A udpin peer not heard from for this long is forgotten.
pub const UDP_PEER_TIMEOUT: Duration = Duration::from_secs(30);

/// Whether a datagram holds at least one MAVLink frame with a good CRC: only such a sender is
/// a peer worth answering (one-byte junk from many ports must not crowd out a GCS).
pub fn holds_frame(datagram: &[u8]) -> bool {
    kestrel_mavlink::frame::holds_frame(datagram, MessageTable::get(), UNKNOWN_IDS)
}

/// The peers a udpin link sends to: bounded, expiring, and only for senders that speak
/// MAVLink; when full, the peer heard from longest ago makes room. Plain data stepped with the
/// time of each datagram (the shell passes `Instant::now()`), so it is testable without sockets.
#[derive(Debug, Clone)]
pub struct PeerTable<A> {
    peers: Vec<(A, Instant)>,
    cap: usize,
    timeout: Duration,
    /// Peers dropped to make room for a new one.
    pub evicted: u64,
    /// Datagrams from unknown senders that held no good frame (not added).
    pub ignored: u64,
}

impl<A: PartialEq + Copy> PeerTable<A> {
    /// An empty table of at most `cap` peers, each kept `timeout` after it was last heard.
    pub fn new(cap: usize, timeout: Duration) -> Self {
        PeerTable {
            peers: Vec::with_capacity(cap),
            cap: cap.max(1),
            timeout,
            evicted: 0,
            ignored: 0,
        }
    }

    /// A datagram from `from` at `now`; `speaks_mavlink`: it held a frame with a good CRC.
    /// Only such datagrams add or refresh a peer.
    pub fn heard(&mut self, from: A, now: Instant, speaks_mavlink: bool) {
        if !speaks_mavlink {
            self.ignored += 1;
            return;
        }
        if let Some(p) = self.peers.iter_mut().find(|(a, _)| *a == from) {
            p.1 = now;
            return;
        }
        self.expire(now);
        if self.peers.len() >= self.cap
            && let Some(oldest) = (0..self.peers.len()).min_by_key(|&i| self.peers[i].1)
        {
            self.peers.swap_remove(oldest);
            self.evicted += 1;
        }
        self.peers.push((from, now));
    }

    /// Forget peers not heard from within the timeout.
    pub fn expire(&mut self, now: Instant) {
        let timeout = self.timeout;
        self.peers
            .retain(|(_, seen)| now.saturating_duration_since(*seen) < timeout);
    }

    /// The peers to send to at `now` (expired ones dropped first).
    pub fn current(&mut self, now: Instant) -> impl Iterator<Item = &A> {
        self.expire(now);
        self.peers.iter().map(|(a, _)| a)
    }

    /// Number of peers held.
    pub fn len(&self) -> usize {
        self.peers.len()
    }

    /// No peer held.
    pub fn is_empty(&self) -> bool {
        self.peers.is_empty()
    }
}
