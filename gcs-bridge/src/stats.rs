//! Counters per endpoint and per source (sysid, compid) behind it, and their two renderings: a
//! line per endpoint for logs and a JSON document for the stats socket.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::framing::{FramingStats, Header};
use crate::qos::{Class, QueueDrops};
use crate::routing::Address;

/// Why a frame was dropped (see [`Drops`] for what each means).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DropReason {
    /// [`Drops::filtered_in`].
    FilteredIn,
    /// [`Drops::filtered_out`].
    FilteredOut,
    /// [`Drops::unsigned`].
    Unsigned,
    /// [`Drops::bad_signature`].
    BadSignature,
    /// [`Drops::replay`].
    Replay,
    /// [`Drops::duplicate`].
    Duplicate,
    /// [`Drops::no_route`].
    NoRoute,
    /// [`Drops::spoofed`].
    Spoofed,
    /// [`Drops::queue_full`], with the class of the frame shed.
    QueueFull(Class),
    /// [`Drops::link_down`].
    LinkDown,
    /// [`Drops::send_failed`].
    SendFailed,
}

/// Frames dropped at an endpoint, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Drops {
    /// Blocked by the endpoint's inbound filter.
    pub filtered_in: u64,
    /// Blocked by the endpoint's outbound filter.
    pub filtered_out: u64,
    /// Unsigned where the signing policy requires a signature.
    pub unsigned: u64,
    /// Signature did not match the key.
    pub bad_signature: u64,
    /// Signature timestamp replayed or stale.
    pub replay: u64,
    /// The same frame already arrived over another link within the de-dup window.
    pub duplicate: u64,
    /// Addressed to a system not seen behind any other link.
    pub no_route: u64,
    /// From a learned peer (UDP server sender, TCP server client) claiming a source that
    /// lives behind a configured link.
    pub spoofed: u64,
    /// Dropped from the outgoing queue (full), by class.
    pub queue_full: QueueDrops,
    /// Queued for a link that then went down.
    pub link_down: u64,
    /// Frames in datagrams the socket refused (its send buffer was full).
    pub send_failed: u64,
}

impl Drops {
    /// Counts one frame dropped for `reason`.
    pub fn count(&mut self, reason: DropReason) {
        let n = match reason {
            DropReason::FilteredIn => &mut self.filtered_in,
            DropReason::FilteredOut => &mut self.filtered_out,
            DropReason::Unsigned => &mut self.unsigned,
            DropReason::BadSignature => &mut self.bad_signature,
            DropReason::Replay => &mut self.replay,
            DropReason::Duplicate => &mut self.duplicate,
            DropReason::NoRoute => &mut self.no_route,
            DropReason::Spoofed => &mut self.spoofed,
            DropReason::QueueFull(class) => return self.queue_full.count(class),
            DropReason::LinkDown => &mut self.link_down,
            DropReason::SendFailed => &mut self.send_failed,
        };
        *n += 1;
    }
}

/// Counters of one source at one endpoint: what came in from it there, and which of its
/// frames were dropped there, coming in or going out.
///
/// In C order, what every frame from it updates first (the counters, the last sequence
/// number), so that is one cache line; the drops below it are read only when one happens.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[repr(C)]
pub struct SourceStats {
    /// Frames received from it.
    pub frames: u64,
    /// Bytes received from it.
    pub bytes: u64,
    /// Frames missing according to its sequence numbers.
    pub seq_lost: u64,
    #[serde(skip)]
    last_seq: Option<u8>,
    /// Frames that failed their CRC check and whose header named this source (a corrupt
    /// frame's header may be corrupt too, so this may name a source that does not exist).
    pub crc_errors: u64,
    /// Its frames dropped at this endpoint, by reason: inbound reasons for frames it sent in
    /// here, outbound ones for frames of it that were going out here.
    pub drops: Drops,
}

impl SourceStats {
    fn record(&mut self, seq: u8, len: usize) {
        self.frames += 1;
        self.bytes += len as u64;
        if let Some(last) = self.last_seq {
            self.seq_lost += u64::from(seq.wrapping_sub(last).wrapping_sub(1));
        }
        self.last_seq = Some(seq);
    }
}

/// Everything counted at one endpoint, all its links together.
///
/// In C order, what a forwarded frame updates first (its counters, the source table), so a
/// frame reads one or two cache lines of it, not five.
#[derive(Clone, Debug, Default, Serialize)]
#[repr(C)]
pub struct EndpointStats {
    /// Frames received and accepted for routing.
    pub rx_frames: u64,
    /// Bytes of those frames.
    pub rx_bytes: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Bytes sent.
    pub tx_bytes: u64,
    /// What framing found in the bytes received.
    pub framing: FramingStats,
    /// Sorted by address, with the epoch each was last active in. A sorted list, not a map:
    /// looked up for every frame, and behind a link there are one to a few sources, where a
    /// binary search of the list is a fraction of a B-tree's entry.
    #[serde(skip)]
    by_source: Vec<SourceEntry>,
    #[serde(skip)]
    epoch: u32,
    /// Drops by reason.
    pub drops: Drops,
    /// Per source, keyed "sysid/compid".
    pub sources: BTreeMap<String, SourceStats>,
    /// Sources not in `sources`: beyond [`MAX_SOURCES`] or aged out after [`SOURCE_AGE`]
    /// seconds without a frame or a drop. With them, the sources' drops add up to `drops`.
    pub other_sources: SourceStats,
}

/// One source's counters in [`EndpointStats`]' table: its address and the epoch it was last
/// active in beside the counters a frame updates.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct SourceEntry {
    addr: Address,
    seen: u32,
    stats: SourceStats,
}

/// Sources an endpoint keeps counters for one by one; more go into `other_sources`. Any
/// sender can name 65,536 sources in as many frames.
pub const MAX_SOURCES: usize = 256;
/// Ticks of [`EndpointStats::age_sources`] (seconds) a source is kept without activity.
pub const SOURCE_AGE: u32 = 60;

impl SourceStats {
    fn merge(&mut self, o: &SourceStats) {
        self.frames += o.frames;
        self.bytes += o.bytes;
        self.seq_lost += o.seq_lost;
        self.crc_errors += o.crc_errors;
        let (d, od) = (&mut self.drops, &o.drops);
        d.filtered_in += od.filtered_in;
        d.filtered_out += od.filtered_out;
        d.unsigned += od.unsigned;
        d.bad_signature += od.bad_signature;
        d.replay += od.replay;
        d.duplicate += od.duplicate;
        d.no_route += od.no_route;
        d.spoofed += od.spoofed;
        d.queue_full.control += od.queue_full.control;
        d.queue_full.protocol += od.queue_full.protocol;
        d.queue_full.stream += od.queue_full.stream;
        d.link_down += od.link_down;
        d.send_failed += od.send_failed;
    }
}

impl EndpointStats {
    /// Counts a frame received from a source behind this endpoint (before any policy).
    #[inline]
    pub fn record_source(&mut self, h: &Header, len: usize) {
        match self.index(h.source()) {
            Some(i) => self.by_source[i].stats.record(h.seq, len),
            None => self.record_other(h.seq, len),
        }
    }

    #[cold]
    #[inline(never)]
    fn record_other(&mut self, seq: u8, len: usize) {
        self.other_sources.record(seq, len);
        // The overflow mixes sources: their sequence numbers say nothing about loss.
        self.other_sources.last_seq = None;
    }

    /// Where `source` is in the table, marked active; added if new and there is room.
    #[inline]
    fn index(&mut self, source: Address) -> Option<usize> {
        match self.by_source.binary_search_by_key(&source, |e| e.addr) {
            Ok(i) => {
                self.by_source[i].seen = self.epoch;
                Some(i)
            }
            Err(i) => self.add_source(source, i),
        }
    }

    /// A new source at `i` in the table, if there is room (once per source: out of line).
    #[cold]
    #[inline(never)]
    fn add_source(&mut self, source: Address, i: usize) -> Option<usize> {
        if self.by_source.len() >= MAX_SOURCES {
            return None;
        }
        let e = SourceEntry {
            addr: source,
            seen: self.epoch,
            stats: SourceStats::default(),
        };
        self.by_source.insert(i, e);
        Some(i)
    }

    /// The counters of `source`, or the overflow when the table is full.
    fn entry(&mut self, source: Address) -> &mut SourceStats {
        match self.index(source) {
            Some(i) => &mut self.by_source[i].stats,
            None => &mut self.other_sources,
        }
    }

    /// `ticks` ticks of age: sources without activity for [`SOURCE_AGE`] ticks go to the
    /// overflow.
    pub fn age_sources(&mut self, ticks: u32) {
        self.epoch = self.epoch.wrapping_add(ticks.min(SOURCE_AGE));
        let epoch = self.epoch;
        let other = &mut self.other_sources;
        self.by_source.retain(|e| {
            let keep = epoch.wrapping_sub(e.seen) < SOURCE_AGE;
            if !keep {
                other.merge(&e.stats);
            }
            keep
        });
        // Sources that have gone must not leave their table's memory behind.
        if self.by_source.capacity() > 16 && self.by_source.len() < self.by_source.capacity() / 4 {
            self.by_source.shrink_to(self.by_source.len() * 2);
        }
    }

    /// Counts a frame from `source` dropped here, in the endpoint's totals and the source's.
    /// (Cold: a frame that is forwarded never comes here, and the code of the branches that
    /// drop stays out of the forwarding path's cache lines.)
    #[cold]
    #[inline(never)]
    pub fn count_drop(&mut self, source: Address, reason: DropReason) {
        self.drops.count(reason);
        self.entry(source).drops.count(reason);
    }

    /// Counts a CRC error against the source the bad frame's header claims (the endpoint's
    /// total comes with the framing counters, [`EndpointStats::add_framing`]).
    #[cold]
    #[inline(never)]
    pub fn count_crc_error(&mut self, claimed: Address) {
        self.entry(claimed).crc_errors += 1;
    }

    /// Adds framing counters gathered by a link's framer.
    pub fn add_framing(&mut self, f: &FramingStats) {
        self.framing += *f;
    }

    /// A copy fit for rendering, with the per-source table keyed by text.
    pub fn snapshot(&self) -> EndpointStats {
        let mut s = self.clone();
        s.sources = self
            .by_source
            .iter()
            .map(|e| (format!("{}/{}", e.addr.0, e.addr.1), e.stats))
            .collect();
        s
    }

    /// The per-source counters of `(sysid, compid)`.
    pub fn source(&self, sysid: u8, compid: u8) -> Option<&SourceStats> {
        let i = self
            .by_source
            .binary_search_by_key(&(sysid, compid), |e| e.addr)
            .ok()?;
        Some(&self.by_source[i].stats)
    }

    /// One log line.
    pub fn line(&self, name: &str, links: usize) -> String {
        let d = &self.drops;
        format!(
            "{name}: links={links} rx={}f/{}B tx={}f/{}B crc_err={} unknown_id={} garbage={}B seq_lost={} \
             drop[filter_in={} filter_out={} unsigned={} bad_sig={} replay={} dup={} no_route={} spoofed={} queue_full={} link_down={} send_failed={}]",
            self.rx_frames,
            self.rx_bytes,
            self.tx_frames,
            self.tx_bytes,
            self.framing.crc_errors,
            self.framing.unknown_ids,
            self.framing.garbage_bytes,
            self.by_source.iter().map(|e| e.stats.seq_lost).sum::<u64>()
                + self.other_sources.seq_lost,
            d.filtered_in,
            d.filtered_out,
            d.unsigned,
            d.bad_signature,
            d.replay,
            d.duplicate,
            d.no_route,
            d.spoofed,
            d.queue_full.total(),
            d.link_down,
            d.send_failed,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::framing::Version;

    /// A v2 HEARTBEAT header from 1/1 with sequence 0.
    fn heartbeat_header() -> Header {
        Header {
            version: Version::V2,
            payload_len: 0,
            seq: 0,
            sysid: 1,
            compid: 1,
            msgid: 0,
            signed: false,
            known: true,
        }
    }

    #[test]
    fn sequence_gaps_count_missing_frames_across_wraparound() {
        let mut s = EndpointStats::default();
        let mut h = heartbeat_header();
        for seq in [250u8, 251, 254, 255, 2] {
            h.seq = seq;
            s.record_source(&h, 12);
        }
        let src = s.source(1, 1).unwrap();
        assert_eq!(src.frames, 5);
        assert_eq!(src.seq_lost, 4);
        let json = serde_json::to_value(s.snapshot()).unwrap();
        assert_eq!(json["sources"]["1/1"]["seq_lost"], 4);
        assert!(s.line("radio", 1).contains("seq_lost=4"));
    }

    #[test]
    fn the_source_table_is_bounded_and_shrinks_when_sources_go() {
        // Seen: 65,536 sources left 10 MiB behind for good.
        let mut s = EndpointStats::default();
        let mut h = heartbeat_header();
        for sys in 0..=255u8 {
            for comp in 0..=255u8 {
                (h.sysid, h.compid) = (sys, comp);
                s.record_source(&h, 12);
                s.count_drop((sys, comp), DropReason::NoRoute);
            }
        }
        assert_eq!(s.by_source.len(), MAX_SOURCES);
        let total = |s: &EndpointStats| {
            s.by_source.iter().map(|e| e.stats.frames).sum::<u64>() + s.other_sources.frames
        };
        assert_eq!(total(&s), 65_536);
        assert_eq!(s.other_sources.drops.no_route, 65_536 - MAX_SOURCES as u64);
        // One source stays active; the rest age out and their counts stay in the total.
        for _ in 0..SOURCE_AGE {
            (h.sysid, h.compid) = (0, 5);
            s.record_source(&h, 12);
            s.age_sources(1);
        }
        assert_eq!(s.by_source.len(), 1);
        assert_eq!(total(&s), 65_536 + u64::from(SOURCE_AGE));
        assert_eq!(s.other_sources.drops.no_route + 1, 65_536);
        let json = serde_json::to_value(s.snapshot()).unwrap();
        assert_eq!(json["other_sources"]["drops"]["no_route"], 65_535);
    }

    #[test]
    fn drops_count_in_the_endpoint_total_and_against_their_source() {
        let mut s = EndpointStats::default();
        s.count_drop((1, 1), DropReason::FilteredOut);
        s.count_drop((1, 1), DropReason::QueueFull(Class::Stream));
        s.count_drop((2, 1), DropReason::QueueFull(Class::Stream));
        s.count_drop((2, 1), DropReason::SendFailed);
        assert_eq!(s.drops.filtered_out, 1);
        assert_eq!(s.drops.queue_full.stream, 2);
        assert_eq!(s.drops.send_failed, 1);
        let one = s.source(1, 1).unwrap().drops;
        assert_eq!(
            (one.filtered_out, one.queue_full.stream, one.send_failed),
            (1, 1, 0)
        );
        let json = serde_json::to_value(s.snapshot()).unwrap();
        assert_eq!(json["sources"]["2/1"]["drops"]["queue_full"]["stream"], 1);
        assert_eq!(json["sources"]["2/1"]["drops"]["send_failed"], 1);
        assert!(s.line("radio", 1).contains("queue_full=2"));
    }
}
