//! The bridge's core: takes each frame a link received through its endpoint's policy (inbound
//! filter, signing, de-dup), logs it, routes it and hands it to the destinations' outbound
//! filters and queues. No sockets and no clock: the shell passes time in and does the I/O.

use std::time::{Duration, Instant};

use serde::Serialize;

use crate::filter::{Direction, Filter};
use crate::framing::{Frame, FramingStats, Header, MessageTable, Scanned};
use crate::qos::{Class, Pop, QosQueue};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{RADIO_STATUS_DATA, SETUP_SIGNING_DATA};

use crate::routing::{Address, Dedup, LinkId, Router};
use crate::signing::{Verdict, Verifier, signing_time};
use crate::stats::{DropReason, EndpointStats};
use crate::tlog::{Tlog, TlogStats};

/// RADIO_STATUS, sent by SiK-style radios about their own buffer.
const RADIO_STATUS: u32 = RADIO_STATUS_DATA::ID;
/// SETUP_SIGNING: a secret key in clear text.
const SETUP_SIGNING: u32 = SETUP_SIGNING_DATA::ID;
/// RADIO_STATUS.txbuf: uint16 rxerrors, uint16 fixed, then rssi, remrssi, txbuf.
const TXBUF_OFFSET: usize = 6;

/// Index of an endpoint in the hub.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct EndpointId(pub usize);

/// The outgoing queue a stream link gets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QueueSettings {
    /// Bytes the queue may hold.
    pub capacity: usize,
    /// Byte budget per second, if limited.
    pub rate: Option<f64>,
}

/// What an endpoint applies to its traffic.
#[derive(Debug, Default)]
pub struct Policy {
    /// Routing group: endpoints in one group are parallel links to the same place.
    pub group: Option<u32>,
    /// Filters in and out.
    pub filter: Filter,
    /// Required signatures on inbound traffic, if any.
    pub verifier: Option<Verifier>,
}

/// In C order, what a frame from it reads first (its flags, then its counters), so that is in
/// the first cache lines and the policy's rule lists after it.
#[derive(Debug)]
#[repr(C, align(64))]
struct Endpoint {
    /// Frames in need no check at all: `open.0` and no signatures required.
    plain_in: bool,
    /// The policy's filters pass everything in / out (the usual case): the per-frame path
    /// skips them without reading their six rule lists, each a cache miss at a radio's rates.
    open: (bool, bool),
    stats: EndpointStats,
    name: String,
    policy: Policy,
    queue: QueueSettings,
    links: usize,
}

impl Endpoint {
    /// Notes what the per-frame path may skip for the endpoint's policy.
    fn note_policy(&mut self) {
        self.open = self.policy.filter.is_open();
        self.plain_in = self.open.0 && self.policy.verifier.is_none();
    }

    /// Whether a frame out to it passes without a look at its policy: no outbound filter and no
    /// signing (whose key SETUP_SIGNING would carry in clear).
    fn plain_out(&self) -> bool {
        self.open.1 && self.policy.verifier.is_none()
    }

    /// The inbound policy's verdict on a frame (filter, then signature): why it is dropped, if
    /// it is. Only for endpoints that are not `plain_in`.
    #[cold]
    #[inline(never)]
    fn refuses(&mut self, frame: &Frame<'_>, wall: Duration) -> Option<DropReason> {
        if !self.open.0 && !self.policy.filter.passes(Direction::In, &frame.header) {
            return Some(DropReason::FilteredIn);
        }
        let v = self.policy.verifier.as_mut()?;
        match v.check(frame, signing_time(wall)) {
            Verdict::Signed | Verdict::Unauthenticated => None,
            Verdict::Unsigned => Some(DropReason::Unsigned),
            Verdict::BadSignature => Some(DropReason::BadSignature),
            Verdict::Replay => Some(DropReason::Replay),
        }
    }

    /// Whether the outbound policy passes a frame. Only for links that are not `plain_out`.
    #[cold]
    #[inline(never)]
    fn sends(&self, h: &Header) -> bool {
        // SETUP_SIGNING carries the key in clear: never onto a link that needs signing.
        let leaks_key = h.msgid == SETUP_SIGNING && self.policy.verifier.is_some();
        !leaks_key && (self.open.1 || self.policy.filter.passes(Direction::Out, h))
    }
}

/// One link as the per-frame path reads it: small and in one dense list ([`Links`]), so a
/// frame to three stations reads a few cache lines of it, not a hash map's control bytes and
/// buckets per lookup, nor each destination's endpoint.
#[derive(Debug)]
struct Link {
    id: LinkId,
    endpoint: u32,
    /// The shell's number for a datagram link, handed back with each frame for it (see
    /// [`Hub::set_sink`]).
    sink: Option<u32>,
    /// Its endpoint's [`Endpoint::plain_out`], kept here (and renewed with the policy).
    plain_out: bool,
    /// Frames routed from it: how much MAVLink it speaks (peer tables keep the talkers).
    frames: u64,
    /// Frames and bytes sent on it as a datagram link, not yet in its endpoint's `tx_*`
    /// counters: added there when it closes and in every [`Hub::report`].
    tx: (u64, u64),
    /// A stream link's outgoing queue (boxed: large, and never read for a datagram link).
    queue: Option<Box<QosQueue>>,
}

/// The links, sorted by id: ids only grow, so a new link goes at the end, and a lookup is a
/// binary search of a few entries.
#[derive(Debug, Default)]
struct Links(Vec<Link>);

impl Links {
    #[inline]
    fn position(&self, id: LinkId) -> Option<usize> {
        self.0.binary_search_by_key(&id, |l| l.id).ok()
    }

    #[inline]
    fn get(&self, id: LinkId) -> Option<&Link> {
        self.position(id).map(|i| &self.0[i])
    }

    #[inline]
    fn get_mut(&mut self, id: LinkId) -> Option<&mut Link> {
        self.position(id).map(|i| &mut self.0[i])
    }

    fn push(&mut self, link: Link) {
        debug_assert!(self.0.last().is_none_or(|l| l.id < link.id));
        self.0.push(link);
    }

    fn remove(&mut self, id: LinkId) -> Option<Link> {
        let link = self.0.remove(self.position(id)?);
        // A flood of peers that has gone must not leave its table's memory behind.
        if self.0.capacity() > 64 && self.0.len() < self.0.capacity() / 4 {
            self.0.shrink_to(self.0.len() * 2);
        }
        Some(link)
    }

    fn of(&self, ep: usize) -> impl Iterator<Item = &Link> {
        self.0.iter().filter(move |l| l.endpoint as usize == ep)
    }
}

/// One endpoint's counters as rendered for the stats socket.
#[derive(Debug, Serialize)]
pub struct EndpointReport {
    /// Its name.
    pub name: String,
    /// Live links (UDP peers, TCP clients, an open device).
    pub links: usize,
    /// Bytes waiting in its queues.
    pub queued_bytes: usize,
    /// Its counters.
    #[serde(flatten)]
    pub stats: EndpointStats,
}

/// Everything the stats socket shows.
#[derive(Debug, Serialize)]
pub struct Report {
    /// Per endpoint.
    pub endpoints: Vec<EndpointReport>,
    /// The tlog writer's counters, if logging.
    pub tlog: Option<TlogStats>,
}

/// The routing core.
///
/// In C order, the fields a forwarded frame reads first: in the compiler's order they sat
/// beside the large, rarely read ones (the de-dup map and the tlog writer inline, now boxed)
/// and a lone frame read them from more cache lines.
#[derive(Debug)]
#[repr(C)]
pub struct Hub {
    links: Links,
    endpoints: Vec<Option<Endpoint>>,
    table: &'static MessageTable,
    dedup: Option<Box<Dedup>>,
    tlog: Option<Box<Tlog>>,
    /// When the per-source counters were last aged ([`Hub::age_sources`]), and a second
    /// after: until then a frame's clock is only compared with it.
    aged_at: Option<(Instant, Instant)>,
    router: Router,
    woken: Vec<LinkId>,
    /// Something reads the wall clock (a signature check, the tlog): without, the shell skips
    /// reading it per batch.
    wall_clock: bool,
    next_link: u32,
}

impl Hub {
    /// An empty hub; `dedup` is the de-duplication window, if any.
    pub fn new(dedup: Option<Duration>, tlog: Option<Tlog>) -> Self {
        Hub {
            table: MessageTable::get(),
            router: Router::default(),
            dedup: dedup.map(|w| Box::new(Dedup::new(w))),
            tlog: tlog.map(Box::new),
            endpoints: Vec::new(),
            links: Links::default(),
            next_link: 0,
            woken: Vec::new(),
            wall_clock: false,
            aged_at: None,
        }
        .with_wall_clock()
    }

    /// Whether [`Hub::take`] reads its `wall` argument (signing, tlog): if not, it may be zero.
    pub fn reads_wall_clock(&self) -> bool {
        self.wall_clock
    }

    fn with_wall_clock(mut self) -> Self {
        self.note_wall_clock();
        self
    }

    fn note_wall_clock(&mut self) {
        self.wall_clock = self.tlog.is_some()
            || self
                .endpoints
                .iter()
                .flatten()
                .any(|e| e.policy.verifier.is_some());
    }

    /// The dialect table, for framing.
    pub fn table(&self) -> &'static MessageTable {
        self.table
    }

    /// Registers an endpoint.
    pub fn add_endpoint(&mut self, name: &str, policy: Policy, queue: QueueSettings) -> EndpointId {
        let mut e = Endpoint {
            name: name.to_string(),
            open: (true, true),
            plain_in: true,
            policy,
            queue,
            stats: EndpointStats::default(),
            links: 0,
        };
        e.note_policy();
        self.endpoints.push(Some(e));
        self.note_wall_clock();
        EndpointId(self.endpoints.len() - 1)
    }

    /// Replaces an endpoint's policy and queue settings (config reload); live links keep their
    /// queued frames but take the new budget.
    pub fn set_policy(
        &mut self,
        ep: EndpointId,
        policy: Policy,
        queue: QueueSettings,
        now: Instant,
    ) {
        let Some(e) = self.endpoints[ep.0].as_mut() else {
            return;
        };
        e.policy = policy;
        e.queue = queue;
        e.note_policy();
        let plain_out = e.plain_out();
        self.note_wall_clock();
        for link in self
            .links
            .0
            .iter_mut()
            .filter(|l| l.endpoint as usize == ep.0)
        {
            link.plain_out = plain_out;
            if let Some(q) = &mut link.queue {
                q.set_rate(queue.rate, now);
            }
        }
    }

    /// Removes an endpoint and all its links, returning the links and their sinks.
    pub fn remove_endpoint(&mut self, ep: EndpointId) -> Vec<(LinkId, Option<u32>)> {
        let links: Vec<(LinkId, Option<u32>)> =
            self.links.of(ep.0).map(|l| (l.id, l.sink)).collect();
        for &(id, _) in &links {
            self.remove_link(id);
        }
        self.endpoints[ep.0] = None;
        self.note_wall_clock();
        links
    }

    fn endpoint(&mut self, ep: usize) -> &mut Endpoint {
        self.endpoints[ep]
            .as_mut()
            .expect("links only exist on live endpoints")
    }

    /// Opens a link on an endpoint; `queued` links (streams) get an outgoing queue, datagram
    /// links are written by the shell directly.
    pub fn add_link(&mut self, ep: EndpointId, queued: bool, now: Instant) -> LinkId {
        self.open_link(ep, queued, true, now)
    }

    /// Opens a link learned from a peer (a UDP server's sender, a TCP server's client): it may
    /// not claim a source that lives behind a configured link (see [`Router::route`]).
    pub fn add_peer_link(&mut self, ep: EndpointId, queued: bool, now: Instant) -> LinkId {
        self.open_link(ep, queued, false, now)
    }

    fn open_link(&mut self, ep: EndpointId, queued: bool, fixed: bool, now: Instant) -> LinkId {
        let id = LinkId(self.next_link);
        self.next_link += 1;
        let e = self.endpoint(ep.0);
        e.links += 1;
        let queue = queued.then(|| Box::new(QosQueue::new(e.queue.capacity, e.queue.rate, now)));
        let group = e.policy.group;
        let plain_out = e.plain_out();
        self.links.push(Link {
            id,
            endpoint: ep.0 as u32,
            sink: None,
            plain_out,
            frames: 0,
            tx: (0, 0),
            queue,
        });
        if fixed {
            self.router.add_link(id, group);
        } else {
            self.router.add_peer_link(id, group);
        }
        id
    }

    /// Keeps `sink` with a datagram link, opaque to the hub: the shell's own index of where the
    /// link's datagrams go, passed to `send` with every frame for it, so the shell finds the
    /// socket and address without a map lookup per destination per frame.
    pub fn set_sink(&mut self, id: LinkId, sink: u32) {
        if let Some(l) = self.links.get_mut(id) {
            l.sink = Some(sink);
        }
    }

    /// The sink kept with a link, if it is open and has one.
    pub fn sink(&self, id: LinkId) -> Option<u32> {
        self.links.get(id)?.sink
    }

    /// Frames routed from a link so far (0 for a link not open).
    pub fn link_frames(&self, id: LinkId) -> u64 {
        self.links.get(id).map_or(0, |l| l.frames)
    }

    /// Closes a link; frames still queued for it are counted as dropped.
    pub fn remove_link(&mut self, id: LinkId) {
        let Some(mut link) = self.links.remove(id) else {
            return;
        };
        self.router.remove_link(id);
        let e = self.endpoint(link.endpoint as usize);
        e.links -= 1;
        e.stats.tx_frames += link.tx.0;
        e.stats.tx_bytes += link.tx.1;
        if let Some(q) = &mut link.queue {
            for source in q.clear() {
                e.stats.count_drop(source, DropReason::LinkDown);
            }
        }
    }

    fn link_stats(&mut self, id: LinkId) -> Option<&mut EndpointStats> {
        let ep = self.links.get(id)?.endpoint;
        Some(&mut self.endpoint(ep as usize).stats)
    }

    /// Adds the counters a link's framer gathered since the last call.
    pub fn add_framing(&mut self, id: LinkId, f: &FramingStats) {
        if let Some(stats) = self.link_stats(id) {
            stats.add_framing(f);
        }
    }

    /// Counts a frame from `source` that the shell could not send on a datagram link.
    pub fn count_send_failed(&mut self, id: LinkId, source: Address) {
        if let Some(stats) = self.link_stats(id) {
            stats.count_drop(source, DropReason::SendFailed);
        }
    }

    /// Takes what framing found on a link: a frame goes through [`Hub::handle`], a CRC error is
    /// counted against the source its header claims.
    pub fn take(
        &mut self,
        origin: LinkId,
        found: Scanned<'_>,
        now: Instant,
        wall: Duration,
        send: &mut impl FnMut(LinkId, Option<u32>, &Frame<'_>),
    ) {
        match found {
            Scanned::Frame(f) => self.handle(origin, &f, now, wall, send),
            Scanned::CrcError(claimed) => {
                if let Some(stats) = self.link_stats(origin) {
                    stats.count_crc_error(claimed);
                }
            }
        }
    }

    /// Takes one received frame through policy and routing. Datagram destinations get the frame
    /// through `send`, with their sink ([`Hub::set_sink`]); stream destinations get it queued (see [`Hub::take_woken`]). Every drop is
    /// counted at its endpoint against the frame's source.
    pub fn handle(
        &mut self,
        origin: LinkId,
        frame: &Frame<'_>,
        now: Instant,
        wall: Duration,
        send: &mut impl FnMut(LinkId, Option<u32>, &Frame<'_>),
    ) {
        let Some(link) = self.links.get_mut(origin) else {
            return;
        };
        let h = frame.header;
        let source = h.source();
        if h.msgid == RADIO_STATUS
            && let Some(q) = &mut link.queue
        {
            q.on_radio_status(frame.payload_byte(TXBUF_OFFSET));
        }
        let Some(e) = self.endpoints[link.endpoint as usize].as_mut() else {
            return;
        };
        e.stats.record_source(&h, frame.bytes.len());
        if !e.plain_in
            && let Some(reason) = e.refuses(frame, wall)
        {
            return e.stats.count_drop(source, reason);
        }
        if let Some(d) = &mut self.dedup
            && d.is_duplicate(frame.bytes, now)
        {
            return e.stats.count_drop(source, DropReason::Duplicate);
        }
        let target = frame.target(self.table);
        let Some(targets) = self.router.route(origin, source, target) else {
            // A stranger's frame claiming a source of a configured link (a forged vehicle).
            return e.stats.count_drop(source, DropReason::Spoofed);
        };
        e.stats.rx_frames += 1;
        e.stats.rx_bytes += frame.bytes.len() as u64;
        if let Some(t) = &mut self.tlog {
            t.record(frame, wall.as_micros() as u64, now);
        }
        link.frames += 1;
        if targets.is_empty() && target.0 != 0 {
            // Addressed to a system no link has (yet): say so, or it looks like loss.
            e.stats.count_drop(source, DropReason::NoRoute);
        }
        for &to in targets {
            let Some(link) = self.links.get_mut(to) else {
                continue;
            };
            if !link.plain_out {
                let Some(e) = self.endpoints[link.endpoint as usize].as_mut() else {
                    continue;
                };
                if !e.sends(&h) {
                    e.stats.count_drop(source, DropReason::FilteredOut);
                    continue;
                }
            }
            match &mut link.queue {
                Some(q) => {
                    let Some(e) = self.endpoints[link.endpoint as usize].as_mut() else {
                        continue;
                    };
                    let stats = &mut e.stats;
                    let queued = q.push(frame.bytes, Class::of(h.msgid), source, |from, class| {
                        stats.count_drop(from, DropReason::QueueFull(class))
                    });
                    if queued && !self.woken.contains(&to) {
                        self.woken.push(to);
                    }
                }
                None => {
                    link.tx.0 += 1;
                    link.tx.1 += frame.bytes.len() as u64;
                    send(to, link.sink, frame);
                }
            }
        }
    }

    /// Whether [`Hub::take_woken`] has any.
    #[inline]
    pub fn has_woken(&self) -> bool {
        !self.woken.is_empty()
    }

    /// Stream links that got frames queued since the last call (their writers need a wake-up).
    pub fn take_woken(&mut self) -> std::vec::Drain<'_, LinkId> {
        self.woken.drain(..)
    }

    /// The next frame a stream link's writer may send at `now`.
    pub fn pop(&mut self, id: LinkId, now: Instant) -> Pop {
        let Some(link) = self.links.get_mut(id) else {
            return Pop::Empty;
        };
        let Some(q) = &mut link.queue else {
            return Pop::Empty;
        };
        let pop = q.pop(now);
        if let Pop::Frame(f) = &pop {
            let ep = link.endpoint as usize;
            let stats = &mut self.endpoint(ep).stats;
            stats.tx_frames += 1;
            stats.tx_bytes += f.len() as u64;
        }
        pop
    }

    /// Ages the per-source counters by the whole seconds since they were last aged: sources
    /// silent for a minute are folded into each endpoint's `other` counters, so the tables
    /// shrink when sources go. Called with the clock a frame's read already took (and before
    /// a report), not from a timer: a timer would wake the bridge every second at a radio's
    /// rates, when a frame comes every 20 ms anyway; while nothing arrives the tables cannot
    /// grow.
    #[inline]
    pub fn age_sources(&mut self, now: Instant) {
        if let Some((_, due)) = self.aged_at
            && now < due
        {
            return;
        }
        self.age_sources_due(now);
    }

    #[cold]
    #[inline(never)]
    fn age_sources_due(&mut self, now: Instant) {
        let second = Duration::from_secs(1);
        let Some((since, _)) = self.aged_at else {
            self.aged_at = Some((now, now + second));
            return;
        };
        let secs = now.saturating_duration_since(since).as_secs();
        let at = since + Duration::from_secs(secs);
        self.aged_at = Some((at, at + second));
        if secs == 0 {
            return;
        }
        let ticks = u32::try_from(secs).unwrap_or(u32::MAX);
        for e in self.endpoints.iter_mut().flatten() {
            e.stats.age_sources(ticks);
        }
    }

    /// Flushes the tlog (periodically and at shutdown).
    pub fn flush_logs(&mut self) {
        if let Some(t) = &mut self.tlog {
            t.flush();
        }
    }

    /// Closes the tlog (shutdown).
    pub fn close_logs(&mut self) {
        if let Some(t) = &mut self.tlog {
            t.close();
        }
    }

    /// Replaces the tlog writer (config reload).
    pub fn set_tlog(&mut self, tlog: Option<Tlog>) {
        self.close_logs();
        self.tlog = tlog.map(Box::new);
    }

    /// Replaces the de-dup window (config reload).
    pub fn set_dedup(&mut self, window: Option<Duration>) {
        self.dedup = window.map(|w| Box::new(Dedup::new(w)));
    }

    /// All counters.
    pub fn report(&self) -> Report {
        let endpoints = self
            .endpoints
            .iter()
            .enumerate()
            .filter_map(|(i, e)| Some((i, e.as_ref()?)))
            .map(|(i, e)| {
                let queued_bytes = self
                    .links
                    .of(i)
                    .filter_map(|l| l.queue.as_deref())
                    .map(QosQueue::queued_bytes)
                    .sum();
                let mut stats = e.stats.snapshot();
                for l in self.links.of(i) {
                    stats.tx_frames += l.tx.0;
                    stats.tx_bytes += l.tx.1;
                }
                EndpointReport {
                    name: e.name.clone(),
                    links: e.links,
                    queued_bytes,
                    stats,
                }
            })
            .collect();
        Report {
            endpoints,
            tlog: self.tlog.as_ref().map(|t| t.stats),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::Rule;
    use crate::framing::tests::{command, heartbeat};
    use crate::framing::{StreamFramer, scan_events};
    use crate::signing::Key;
    use crate::signing::tests::sign_frame;

    const DATAGRAM: QueueSettings = QueueSettings {
        capacity: 0,
        rate: None,
    };

    struct Fixture {
        hub: Hub,
        sent: Vec<(LinkId, Vec<u8>)>,
        now: Instant,
    }

    impl Fixture {
        fn new(dedup: Option<Duration>) -> Self {
            Fixture {
                hub: Hub::new(dedup, None),
                sent: Vec::new(),
                now: Instant::now(),
            }
        }

        fn link(&mut self, name: &str, policy: Policy) -> LinkId {
            let ep = self.hub.add_endpoint(name, policy, DATAGRAM);
            self.hub.add_link(ep, false, self.now)
        }

        fn inject(&mut self, from: LinkId, bytes: &[u8]) -> Vec<LinkId> {
            self.sent.clear();
            let (hub, sent, now) = (&mut self.hub, &mut self.sent, self.now);
            let wall = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap();
            scan_events(
                bytes,
                true,
                hub.table(),
                &mut FramingStats::default(),
                |found| {
                    hub.take(from, found, now, wall, &mut |to, _, f| {
                        sent.push((to, f.bytes.to_vec()))
                    })
                },
            );
            self.sent.iter().map(|(l, _)| *l).collect()
        }

        fn stats(&self, name: &str) -> EndpointStats {
            let r = self.hub.report();
            r.endpoints
                .into_iter()
                .find(|e| e.name == name)
                .unwrap()
                .stats
        }
    }

    #[test]
    fn commands_reach_the_vehicle_and_acks_only_their_station() {
        let mut fx = Fixture::new(None);
        let vehicle = fx.link("vehicle", Policy::default());
        let gcs: Vec<_> = (0..3)
            .map(|i| fx.link(&format!("gcs{i}"), Policy::default()))
            .collect();
        assert_eq!(fx.inject(vehicle, &heartbeat(1, 0)), gcs);
        for (i, &g) in gcs.iter().enumerate() {
            fx.inject(g, &heartbeat(250 + i as u8, 0));
        }
        assert_eq!(fx.inject(gcs[1], &command(251, (1, 1))), vec![vehicle]);
        assert!(fx.inject(gcs[1], &command(251, (7, 1))).is_empty());
        assert_eq!(fx.stats("gcs1").drops.no_route, 1);
        // The vehicle's answer addressed to station 1.
        let ack = command(1, (251, 1));
        assert_eq!(fx.inject(vehicle, &ack), vec![gcs[1]]);
        assert_eq!(fx.sent[0].1, ack);
    }

    #[test]
    fn inbound_and_outbound_filters_drop_and_count() {
        let mut fx = Fixture::new(None);
        let vehicle = fx.link("vehicle", Policy::default());
        let mut out = Filter::default();
        out.outbound.msg_id = Rule {
            allow: vec![],
            block: vec![0],
        };
        let quiet = fx.link(
            "quiet",
            Policy {
                filter: out,
                ..Default::default()
            },
        );
        let mut inb = Filter::default();
        inb.inbound.src_sys = Rule {
            allow: vec![1],
            block: vec![],
        };
        let strict = fx.link(
            "strict",
            Policy {
                filter: inb,
                ..Default::default()
            },
        );
        assert_eq!(fx.inject(vehicle, &heartbeat(1, 0)), vec![strict]);
        assert_eq!(fx.stats("quiet").drops.filtered_out, 1);
        // Counted where it was dropped, against the vehicle that sent it.
        let at_quiet = fx.stats("quiet");
        assert_eq!(at_quiet.source(1, 1).unwrap().drops.filtered_out, 1);
        assert_eq!(at_quiet.source(1, 1).unwrap().frames, 0);
        assert!(fx.inject(strict, &heartbeat(9, 0)).is_empty());
        assert_eq!(fx.stats("strict").drops.filtered_in, 1);
        assert_eq!(
            fx.stats("strict").source(9, 1).unwrap().drops.filtered_in,
            1
        );
        assert_eq!(fx.inject(quiet, &command(9, (0, 0))), vec![vehicle, strict]);
    }

    #[test]
    fn dedup_forwards_a_frame_from_redundant_links_once() {
        let mut fx = Fixture::new(Some(Duration::from_millis(200)));
        let group = |g| Policy {
            group: Some(g),
            ..Default::default()
        };
        let radio = fx.link("radio", group(1));
        let lte = fx.link("lte", group(1));
        let gcs = fx.link("gcs", Policy::default());
        let hb = heartbeat(1, 5);
        assert_eq!(fx.inject(radio, &hb), vec![gcs]);
        assert!(fx.inject(lte, &hb).is_empty());
        assert_eq!(fx.stats("lte").drops.duplicate, 1);
        // Without de-dup the copy goes through again.
        let mut plain = Fixture::new(None);
        let (radio, lte, gcs) = (
            plain.link("radio", group(1)),
            plain.link("lte", group(1)),
            plain.link("gcs", Policy::default()),
        );
        assert_eq!(plain.inject(radio, &hb), vec![gcs]);
        assert_eq!(plain.inject(lte, &hb), vec![gcs]);
    }

    #[test]
    fn signing_policy_drops_unsigned_commands_and_passes_signed_ones() {
        let key = Key::from_passphrase("kestrel");
        let mut fx = Fixture::new(None);
        let vehicle = fx.link("vehicle", Policy::default());
        let radio = fx.link(
            "radio",
            Policy {
                verifier: Some(Verifier::new(key.clone(), vec![RADIO_STATUS])),
                ..Default::default()
            },
        );
        fx.inject(vehicle, &heartbeat(1, 0));
        let cmd = command(255, (1, 1));
        assert!(fx.inject(radio, &cmd).is_empty());
        assert_eq!(fx.stats("radio").drops.unsigned, 1);
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap();
        let signed = sign_frame(&cmd, &key, signing_time(wall));
        assert_eq!(fx.inject(radio, &signed), vec![vehicle]);
        // Forwarded byte for byte, signature and all.
        assert_eq!(fx.sent[0].1, signed);
        // A key sent from the vehicle's side never goes out over the signed link.
        let setup = crate::framing::tests::frame_of(
            mavlink::MavlinkVersion::V2,
            1,
            1,
            &mavlink::dialects::ardupilotmega::MavMessage::SETUP_SIGNING(Default::default()),
        );
        assert!(fx.inject(vehicle, &setup).is_empty());
        assert_eq!(fx.stats("radio").drops.filtered_out, 1);
    }

    #[test]
    fn stream_links_queue_and_count_what_they_send() {
        let mut fx = Fixture::new(None);
        let vehicle = fx.link("vehicle", Policy::default());
        let ep = fx.hub.add_endpoint(
            "radio",
            Policy::default(),
            QueueSettings {
                capacity: 4096,
                rate: None,
            },
        );
        let radio = fx.hub.add_link(ep, true, fx.now);
        assert!(fx.inject(vehicle, &heartbeat(1, 0)).is_empty());
        assert_eq!(fx.hub.take_woken().collect::<Vec<_>>(), vec![radio]);
        let Pop::Frame(f) = fx.hub.pop(radio, fx.now) else {
            panic!("queued frame")
        };
        assert_eq!(&*f, &heartbeat(1, 0)[..]);
        assert_eq!(fx.stats("radio").tx_frames, 1);
        let mut framer = StreamFramer::default();
        let mut n = 0;
        framer.feed(&f, fx.hub.table(), |_| n += 1);
        assert_eq!(n, 1);
        // Frames still queued when the link goes down are counted as such.
        fx.inject(vehicle, &heartbeat(1, 1));
        fx.hub.remove_link(radio);
        assert_eq!(fx.stats("radio").drops.link_down, 1);
        assert_eq!(fx.stats("radio").source(1, 1).unwrap().drops.link_down, 1);
    }

    #[test]
    fn a_reloaded_policy_applies_to_the_links_already_open() {
        let mut fx = Fixture::new(None);
        let vehicle = fx.link("vehicle", Policy::default());
        let ep = fx.hub.add_endpoint("gcs", Policy::default(), DATAGRAM);
        let gcs = fx.hub.add_link(ep, false, fx.now);
        assert_eq!(fx.inject(vehicle, &heartbeat(1, 0)), vec![gcs]);
        let mut out = Filter::default();
        out.outbound.msg_id = Rule {
            allow: vec![],
            block: vec![0],
        };
        let quiet = Policy {
            filter: out,
            ..Default::default()
        };
        fx.hub.set_policy(ep, quiet, DATAGRAM, fx.now);
        assert!(fx.inject(vehicle, &heartbeat(1, 1)).is_empty());
        assert_eq!(fx.stats("gcs").drops.filtered_out, 1);
        // And open again.
        fx.hub.set_policy(ep, Policy::default(), DATAGRAM, fx.now);
        assert_eq!(fx.inject(vehicle, &heartbeat(1, 2)), vec![gcs]);
    }

    #[test]
    fn datagram_sends_count_at_their_endpoint_while_open_and_after_closing() {
        let mut fx = Fixture::new(None);
        let vehicle = fx.link("vehicle", Policy::default());
        let ep = fx.hub.add_endpoint("gcs", Policy::default(), DATAGRAM);
        let peers = [
            fx.hub.add_peer_link(ep, false, fx.now),
            fx.hub.add_peer_link(ep, false, fx.now),
        ];
        let hb = heartbeat(1, 0);
        assert_eq!(fx.inject(vehicle, &hb), peers);
        fx.inject(vehicle, &heartbeat(1, 1));
        let sent = |fx: &Fixture| {
            let s = fx.stats("gcs");
            (s.tx_frames, s.tx_bytes)
        };
        let bytes = 2 * 2 * hb.len() as u64;
        assert_eq!(sent(&fx), (4, bytes));
        // A peer that goes keeps what it sent in its endpoint's counters.
        fx.hub.remove_link(peers[0]);
        assert_eq!(sent(&fx), (4, bytes));
        assert_eq!(fx.inject(vehicle, &heartbeat(1, 2)), vec![peers[1]]);
        assert_eq!(sent(&fx), (5, bytes + hb.len() as u64));
    }

    #[test]
    fn a_full_queue_counts_what_it_sheds_against_each_frames_source() {
        let mut fx = Fixture::new(None);
        let vehicles = [
            fx.link("v1", Policy::default()),
            fx.link("v2", Policy::default()),
        ];
        let ep = fx.hub.add_endpoint(
            "radio",
            Policy::default(),
            QueueSettings {
                capacity: 0,
                rate: None,
            },
        );
        fx.hub.add_link(ep, true, fx.now);
        // The queue holds one longest frame: as many heartbeats as fit in it, then each new one
        // sheds the oldest, whoever sent it.
        let per_frame = heartbeat(1, 0).len();
        let fit = crate::framing::MAX_FRAME_LEN / per_frame;
        for seq in 0..fit as u8 + 3 {
            fx.inject(vehicles[0], &heartbeat(1, seq));
        }
        fx.inject(vehicles[1], &heartbeat(2, 0));
        let radio = fx.stats("radio");
        assert_eq!(radio.drops.queue_full.control, 4);
        assert_eq!(radio.source(1, 1).unwrap().drops.queue_full.control, 4);
        assert!(
            radio.source(2, 1).is_none(),
            "sysid 2's frame was queued, not shed"
        );
    }

    #[test]
    fn a_crc_error_counts_against_the_source_its_header_claims() {
        let mut fx = Fixture::new(None);
        let vehicle = fx.link("vehicle", Policy::default());
        fx.link("gcs", Policy::default());
        let mut bad = heartbeat(7, 0);
        bad[12] ^= 0xFF;
        assert!(fx.inject(vehicle, &bad).is_empty());
        let stats = fx.stats("vehicle");
        let claimed = stats.source(7, 1).unwrap();
        assert_eq!(claimed.crc_errors, 1);
        assert_eq!(claimed.frames, 0);
        let json = serde_json::to_value(&stats).unwrap();
        assert_eq!(json["sources"]["7/1"]["crc_errors"], 1);
    }

    #[test]
    fn sources_age_by_the_seconds_frames_bring_however_often_they_come() {
        let mut fx = Fixture::new(None);
        let vehicle = fx.link("vehicle", Policy::default());
        fx.link("gcs", Policy::default());
        fx.hub.age_sources(fx.now);
        fx.inject(vehicle, &heartbeat(7, 0));
        let at = |ms| fx.now + Duration::from_millis(ms);
        // A radio's frames age the tables 50 times a second: that is still one second.
        for _ in 0..100 {
            fx.hub.age_sources(at(59_900));
        }
        assert!(fx.stats("vehicle").source(7, 1).is_some(), "silent 59.9 s");
        fx.hub.age_sources(at(60_100));
        let stats = fx.stats("vehicle");
        assert!(stats.source(7, 1).is_none(), "silent a minute: folded");
        assert_eq!(stats.other_sources.frames, 1);
    }
}
