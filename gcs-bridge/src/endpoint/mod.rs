//! The imperative shell around the hub, on two OS threads sharing it behind one lock
//! (`Arc<Mutex<Shell>>`): the UDP sockets of every endpoint are served by a thread of their own
//! that blocks in `epoll_wait` and reads with `recvmmsg` (`udp`), outside tokio; stream links
//! (serial, TCP) are tokio tasks on a single-threaded runtime. Reads are framed and routed at
//! once by whichever thread read them; datagram destinations are written by it too (no hop
//! through a channel), stream destinations are queued and their writer task is woken through
//! its `Notify` (from the UDP thread, a cross-thread wake-up of the runtime).

pub mod udp;

use std::collections::HashMap;
use std::io;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::Notify;
use tokio::task::JoinHandle;

use crate::config::EndpointUrl;
use crate::framing::{FramingStats, Scanned, StreamFramer, scan_events};
use crate::hub::{EndpointId, Hub};
use crate::qos::Pop;
use crate::routing::{LinkId, LinkMap};
use kestrel_mavlink::endpoint::Address;
use kestrel_mavlink::serial::Reopener;
use udp::{Outbox, Sockets, UdpDest, udp_endpoint};

/// How often a missing serial device is looked for again.
const SERIAL_RETRY: Duration = Duration::from_millis(200);
/// TCP client reconnect backoff bounds.
const TCP_BACKOFF_MIN: Duration = Duration::from_millis(250);
const TCP_BACKOFF_MAX: Duration = Duration::from_secs(5);
/// Receive batches the UDP thread takes from one socket before serving the others.
const BATCHES_PER_TURN: usize = 8;
/// A stream writer hands the kernel up to this much per write.
const WRITE_CHUNK: usize = 4096;

/// State shared by the UDP thread and the endpoint tasks.
pub struct Shell {
    /// The routing core.
    pub hub: Hub,
    udp: Sinks,
    wakers: LinkMap<Arc<Notify>>,
    outbox: Outbox,
    /// Frames sent straight from [`Shell::ingest`] that the kernel refused, counted after it.
    refused: Vec<(LinkId, kestrel_mavlink::frame::Address)>,
    sockets: Sockets,
}

/// The shell as the threads and tasks hold it.
pub type Shared = Arc<Mutex<Shell>>;

/// Takes the shell's lock. A panic under it aborts the process (the UDP thread's does, see
/// `udp::start`), so a poisoned lock only means a test's panic: the state is still usable.
pub fn lock(shared: &Shared) -> MutexGuard<'_, Shell> {
    shared.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Shell {
    /// A shell around a hub, with its UDP thread started (serving no socket yet).
    pub fn new(hub: Hub) -> io::Result<Shared> {
        let shared = Arc::new(Mutex::new(Shell {
            hub,
            udp: Sinks::default(),
            wakers: LinkMap::default(),
            outbox: Outbox::new(udp::COALESCE_MAX),
            refused: Vec::new(),
            sockets: Sockets::new()?,
        }));
        udp::start(&shared)?;
        Ok(shared)
    }

    /// Frames `data` received on `link` and routes every frame in it. `datagram` data ends
    /// with its last byte; stream data goes through the link's framer.
    ///
    /// `alone`: the datagram is the only one its read took, so a frame that is all of it has
    /// nothing to share a datagram with: it goes to each UDP destination at once, as it came,
    /// without the outbox's copy and bookkeeping (most of a lone frame's send cost). Anything
    /// else waits in the outbox for [`Shell::flush`].
    fn ingest(
        &mut self,
        link: LinkId,
        data: &[u8],
        framer: Option<&mut StreamFramer>,
        clock: Clock,
        alone: bool,
    ) {
        self.hub.age_sources(clock.now);
        let Shell {
            hub,
            udp,
            outbox,
            refused,
            ..
        } = self;
        let table = hub.table();
        let mut route = |found: Scanned<'_>| {
            hub.take(link, found, clock.now, clock.wall, &mut |to, sink, f| {
                if let Some(dest) = sink.and_then(|s| udp.get(s)) {
                    if alone && f.bytes.len() == data.len() {
                        if udp::send_one(dest.fd, f.bytes, dest) == 0 {
                            refused.push((to, f.header.source()));
                        }
                    } else {
                        outbox.push(to, *dest, f.bytes, f.header.source());
                    }
                }
            })
        };
        match framer {
            Some(framer) => {
                let before = framer.stats;
                framer.feed_events(data, table, &mut route);
                let delta = diff(&framer.stats, &before);
                hub.add_framing(link, &delta);
            }
            None => {
                let mut stats = FramingStats::default();
                scan_events(data, true, table, &mut stats, &mut route);
                hub.add_framing(link, &stats);
            }
        }
        if !refused.is_empty() {
            count_refused(hub, refused);
        }
    }

    /// Sends what the last reads routed to datagram links and wakes stream writers.
    #[inline]
    fn flush(&mut self) {
        let Shell { hub, outbox, .. } = self;
        outbox.flush(|link, source| hub.count_send_failed(link, source));
        if hub.has_woken() {
            self.wake_writers();
        }
    }

    #[inline(never)]
    fn wake_writers(&mut self) {
        for link in self.hub.take_woken() {
            if let Some(w) = self.wakers.get(&link) {
                w.notify_one();
            }
        }
    }

    /// A datagram link: `fixed` for a UDP client's one peer, else a UDP server's learned peer.
    fn add_udp_link(&mut self, ep: EndpointId, dest: UdpDest, fixed: bool, now: Instant) -> LinkId {
        let link = if fixed {
            self.hub.add_link(ep, false, now)
        } else {
            self.hub.add_peer_link(ep, false, now)
        };
        let sink = self.udp.insert(dest);
        self.hub.set_sink(link, sink);
        link
    }

    fn remove_link(&mut self, link: LinkId) {
        self.forget_sink(link);
        self.hub.remove_link(link);
        self.wakers.remove(&link);
        shrink(&mut self.wakers);
    }

    /// Frees a datagram link's sink (before the hub forgets the link).
    fn forget_sink(&mut self, link: LinkId) {
        if let Some(sink) = self.hub.sink(link) {
            self.udp.remove(sink);
        }
    }
}

/// Counts the frames [`Shell::ingest`] sent directly that the kernel refused.
#[cold]
#[inline(never)]
fn count_refused(hub: &mut Hub, refused: &mut Vec<(LinkId, kestrel_mavlink::frame::Address)>) {
    for (to, source) in refused.drain(..) {
        hub.count_send_failed(to, source);
    }
}

/// Where the datagram links' frames go, by the sink number the hub keeps with each link
/// ([`Hub::set_sink`]): an index, so a frame's destinations cost no map lookups. Free slots are
/// reused, so it holds at most as many as were ever open at once.
#[derive(Default)]
struct Sinks {
    slots: Vec<Option<UdpDest>>,
    free: Vec<u32>,
}

impl Sinks {
    fn insert(&mut self, dest: UdpDest) -> u32 {
        match self.free.pop() {
            Some(i) => {
                self.slots[i as usize] = Some(dest);
                i
            }
            None => {
                self.slots.push(Some(dest));
                (self.slots.len() - 1) as u32
            }
        }
    }

    fn get(&self, sink: u32) -> Option<&UdpDest> {
        self.slots.get(sink as usize)?.as_ref()
    }

    fn remove(&mut self, sink: u32) {
        if let Some(slot) = self.slots.get_mut(sink as usize)
            && slot.take().is_some()
        {
            self.free.push(sink);
        }
    }

    /// Empties every slot without reusing any: a link the hub still holds finds nothing.
    fn clear(&mut self) {
        self.slots.iter_mut().for_each(|s| *s = None);
        self.free.clear();
    }
}

/// Gives a map's memory back once most of it is unused (after a flood of peers has gone).
fn shrink<K: std::hash::Hash + Eq, V, S: std::hash::BuildHasher>(map: &mut HashMap<K, V, S>) {
    if map.capacity() > 64 && map.len() < map.capacity() / 4 {
        map.shrink_to(map.len() * 2);
    }
}

/// Peers a UDP server keeps at once. Routing cost grows with links, and anyone can make a peer
/// with one datagram from a new port.
pub const MAX_UDP_PEERS: usize = 64;
/// A peer heard speaking MAVLink in this many distinct seconds is established: a newcomer
/// never evicts it while it keeps talking. Seconds, not frames: one datagram can hold twenty
/// frames, but nobody can fake having been around.
const ESTABLISHED_SECONDS: u32 = 3;
/// An established peer silent this long may be evicted for a newcomer when the table is full.
const EVICTABLE_SILENCE: Duration = Duration::from_secs(3);
/// The unit of a peer's speaking time: a datagram counts a new second this long after the last.
const SPOKE_SECOND: Duration = Duration::from_secs(1);

#[derive(Clone, Copy)]
struct Peer {
    link: LinkId,
    /// Last datagram (keeps it from expiring).
    last: Instant,
    /// Last datagram that held a routed MAVLink frame.
    spoke: Instant,
    /// `spoke` + [`SPOKE_SECOND`]: a datagram from then on counts a new second. Kept, so the
    /// per-datagram check is a comparison, not a subtraction of two clock readings.
    next_second: Instant,
    /// Distinct seconds it was heard speaking MAVLink in.
    seconds: u32,
}

/// A UDP server's peer table: who sent MAVLink from which address, bounded by
/// [`MAX_UDP_PEERS`], favouring the peers that have spoken MAVLink the longest.
///
/// A list searched from the front, not a hash map: it is looked up for every datagram, holds
/// one to a few stations in use and never more than [`MAX_UDP_PEERS`], and SipHash of the
/// address (the map's, needed for keys a stranger picks) cost more than the whole search of a
/// few entries (about 290 instructions of a lone frame's 3,800).
#[derive(Default)]
pub struct PeerTable {
    peers: Vec<(SocketAddr, Peer)>,
}

/// What [`PeerTable::admit`] decided for a newcomer.
#[derive(Debug, PartialEq, Eq)]
pub enum Admit {
    /// Room for it.
    Room,
    /// The table is full: evict this peer first.
    Evict(SocketAddr, LinkId),
    /// The table is full of established, live peers: refuse the newcomer.
    Refuse,
}

impl PeerTable {
    fn get_mut(&mut self, addr: &SocketAddr) -> Option<&mut Peer> {
        self.peers
            .iter_mut()
            .find(|(a, _)| a == addr)
            .map(|(_, p)| p)
    }

    /// The peer at `addr`, marked heard at `now`.
    pub fn touch(&mut self, addr: &SocketAddr, now: Instant) -> Option<LinkId> {
        let p = self.get_mut(addr)?;
        p.last = now;
        Some(p.link)
    }

    /// Records that the peer's datagram at `now` held MAVLink that was routed.
    pub fn spoke(&mut self, addr: &SocketAddr, now: Instant) {
        if let Some(p) = self.get_mut(addr)
            && now >= p.next_second
        {
            p.spoke = now;
            p.next_second = now + SPOKE_SECOND;
            p.seconds = p.seconds.saturating_add(1);
        }
    }

    /// Whether a newcomer gets a place: the victim is the peer heard speaking in the fewest
    /// seconds, the longest silent among equals; it goes unless it is established and has
    /// spoken within [`EVICTABLE_SILENCE`].
    pub fn admit(&self, now: Instant) -> Admit {
        if self.peers.len() < MAX_UDP_PEERS {
            return Admit::Room;
        }
        let victim = self
            .peers
            .iter()
            .min_by_key(|(_, p)| (p.seconds.min(ESTABLISHED_SECONDS), p.spoke));
        match victim {
            Some((addr, p))
                if p.seconds < ESTABLISHED_SECONDS
                    || now.saturating_duration_since(p.spoke) >= EVICTABLE_SILENCE =>
            {
                Admit::Evict(*addr, p.link)
            }
            _ => Admit::Refuse,
        }
    }

    /// Adds a peer (or starts an address's afresh).
    pub fn insert(&mut self, addr: SocketAddr, link: LinkId, now: Instant) {
        let peer = Peer {
            link,
            last: now,
            spoke: now,
            next_second: now + SPOKE_SECOND,
            seconds: 1,
        };
        match self.get_mut(&addr) {
            Some(p) => *p = peer,
            None => self.peers.push((addr, peer)),
        }
    }

    /// Removes a peer.
    pub fn remove(&mut self, addr: &SocketAddr) {
        if let Some(i) = self.peers.iter().position(|(a, _)| a == addr) {
            self.peers.swap_remove(i);
        }
        self.give_back();
    }

    /// Removes the peers silent for `timeout`, returning their links.
    pub fn expire(&mut self, now: Instant, timeout: Duration) -> Vec<(SocketAddr, LinkId)> {
        let mut gone = Vec::new();
        self.peers.retain(|(addr, p)| {
            let alive = now.saturating_duration_since(p.last) < timeout;
            if !alive {
                gone.push((*addr, p.link));
            }
            alive
        });
        self.give_back();
        gone
    }

    /// Gives the list's memory back once most of it is unused (after a flood of peers).
    fn give_back(&mut self) {
        if self.peers.capacity() > 8 && self.peers.len() < self.peers.capacity() / 4 {
            self.peers.shrink_to(self.peers.len() * 2);
        }
    }

    /// Peers held.
    pub fn len(&self) -> usize {
        self.peers.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.peers.is_empty()
    }

    /// Memory reserved, in entries.
    pub fn capacity(&self) -> usize {
        self.peers.capacity()
    }
}

fn diff(now: &FramingStats, before: &FramingStats) -> FramingStats {
    now.since(before)
}

/// Monotonic and wall-clock time of one read, taken once per batch.
#[derive(Clone, Copy)]
struct Clock {
    now: Instant,
    wall: Duration,
}

impl Clock {
    /// Both clocks, or the wall clock as zero where nothing reads it ([`Hub::reads_wall_clock`]):
    /// at a radio's rates a batch is one frame, and the second clock read and its conversion
    /// were a few percent of it.
    fn read(hub: &Hub) -> Clock {
        let wall = if hub.reads_wall_clock() {
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .unwrap_or_default()
        } else {
            Duration::ZERO
        };
        Clock {
            now: Instant::now(),
            wall,
        }
    }
}

/// Starts an endpoint's task on the current `LocalSet`. `peer_timeout` applies to UDP servers.
pub fn spawn(
    shared: &Shared,
    ep: EndpointId,
    name: String,
    url: EndpointUrl,
    peer_timeout: Duration,
) -> JoinHandle<()> {
    let shared = shared.clone();
    tokio::task::spawn_local(async move {
        let result = match url {
            EndpointUrl::UdpIn(addr) => {
                udp_endpoint(&shared, ep, &name, addr, None, peer_timeout).await
            }
            EndpointUrl::UdpOut(to) => match resolve(&to).await {
                Ok(addr) => {
                    let local: SocketAddr = if addr.is_ipv4() {
                        "0.0.0.0:0".parse().expect("literal")
                    } else {
                        "[::]:0".parse().expect("literal")
                    };
                    udp_endpoint(&shared, ep, &name, local, Some(addr), peer_timeout).await
                }
                Err(e) => Err(e),
            },
            EndpointUrl::TcpIn(addr) => tcp_server(&shared, ep, &name, addr).await,
            EndpointUrl::TcpOut(to) => tcp_client(&shared, ep, &name, &to).await,
            EndpointUrl::Serial { device, baud } => {
                serial_endpoint(&shared, ep, &name, &device, baud).await
            }
        };
        if let Err(e) = result {
            // Only binding a listening socket and resolving a udpout name fail for good;
            // everything else retries.
            tracing::error!("{name}: {e}");
        }
    })
}

/// A udpout target: an IP, or a name resolved once (the socket is connected to it).
async fn resolve(to: &Address) -> io::Result<SocketAddr> {
    match to {
        Address::Ip(a) => Ok(*a),
        Address::Name { .. } => tokio::net::lookup_host(to.to_string())
            .await?
            .next()
            .ok_or_else(|| io::Error::other(format!("{to} resolves to no address"))),
    }
}

fn holds_a_frame(data: &[u8], table: &crate::framing::MessageTable) -> bool {
    crate::framing::holds_frame(data, table)
}

/// Runs one stream link (serial device, TCP connection) until it fails: reads are framed and
/// routed, queued frames are written whole, never cut.
async fn session<S: AsyncRead + AsyncWrite>(
    io: S,
    link: LinkId,
    shared: &Shared,
) -> io::Result<()> {
    let notify = Arc::new(Notify::new());
    lock(shared).wakers.insert(link, notify.clone());
    let (mut rd, mut wr) = tokio::io::split(io);
    let mut framer = StreamFramer::default();
    let mut buf = vec![0u8; 4096];
    let mut pending: Vec<u8> = Vec::with_capacity(WRITE_CHUNK + crate::framing::MAX_FRAME_LEN);
    let mut written = 0;
    loop {
        let mut deadline = None;
        if written == pending.len() {
            pending.clear();
            written = 0;
            let now = Instant::now();
            let mut sh = lock(shared);
            while pending.len() < WRITE_CHUNK {
                match sh.hub.pop(link, now) {
                    Pop::Frame(f) => pending.extend_from_slice(&f),
                    Pop::WaitUntil(at) => {
                        deadline = Some(at);
                        break;
                    }
                    Pop::Empty => break,
                }
            }
        }
        let idle = written == pending.len();
        tokio::select! {
            n = rd.read(&mut buf) => {
                let n = n?;
                if n == 0 {
                    return Err(io::ErrorKind::UnexpectedEof.into());
                }
                let mut sh = lock(shared);
                let clock = Clock::read(&sh.hub);
                sh.ingest(link, &buf[..n], Some(&mut framer), clock, false);
                sh.flush();
            }
            // `write` (not `write_all`) is cancel-safe: what it reports written is kept track
            // of here, so a frame is finished on the next turn, never dropped half-sent.
            n = wr.write(&pending[written..]), if !idle => written += n?,
            _ = notify.notified(), if idle => {}
            _ = tokio::time::sleep_until(deadline.unwrap_or_else(Instant::now).into()), if idle && deadline.is_some() => {}
        }
    }
}

/// Runs `session` on a freshly opened link and closes the link afterwards.
async fn run_link<S: AsyncRead + AsyncWrite>(
    shared: &Shared,
    ep: EndpointId,
    io: S,
    fixed: bool,
) -> io::Result<()> {
    let now = Instant::now();
    let link = if fixed {
        lock(shared).hub.add_link(ep, true, now)
    } else {
        // A TCP server's client is whoever connected: a learned peer.
        lock(shared).hub.add_peer_link(ep, true, now)
    };
    let result = session(io, link, shared).await;
    lock(shared).remove_link(link);
    result
}

async fn serial_endpoint(
    shared: &Shared,
    ep: EndpointId,
    name: &str,
    path: &std::path::Path,
    baud: u32,
) -> io::Result<()> {
    let mut dev = Reopener::new(name, path, baud, SERIAL_RETRY);
    loop {
        // Waits while the radio is unplugged, saying so once.
        if let Some(port) = dev.open(|| true).await {
            let end = run_link(shared, ep, port, true).await;
            tracing::warn!(
                "{name}: {} lost ({}), waiting for it to return",
                path.display(),
                describe(&end)
            );
        }
        tokio::time::sleep(SERIAL_RETRY).await;
    }
}

fn describe(end: &io::Result<()>) -> String {
    match end {
        Ok(()) => "closed".into(),
        Err(e) => e.to_string(),
    }
}

async fn tcp_server(
    shared: &Shared,
    ep: EndpointId,
    name: &str,
    addr: SocketAddr,
) -> io::Result<()> {
    let listener = tokio::net::TcpListener::bind(addr).await?;
    tracing::info!("{name}: listening on tcp {}", listener.local_addr()?);
    let mut clients = tokio::task::JoinSet::new();
    loop {
        // Reap finished clients so the set does not grow with every reconnect.
        while clients.try_join_next().is_some() {}
        let (stream, peer) = match listener.accept().await {
            Ok(x) => x,
            Err(e) => {
                // Out of descriptors and the like: back off instead of spinning.
                tracing::warn!("{name}: accept: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        tracing::info!("{name}: tcp client {peer} connected");
        let shared = shared.clone();
        let name = name.to_string();
        // Owned by the set, so stopping the server (config reload) stops its clients too.
        clients.spawn_local(async move {
            let end = run_link(&shared, ep, stream, false).await;
            tracing::info!("{name}: tcp client {peer} gone ({})", describe(&end));
        });
    }
}

/// A TCP client; a name is resolved again at every connect (a station that moved is found).
async fn tcp_client(shared: &Shared, ep: EndpointId, name: &str, to: &Address) -> io::Result<()> {
    let addr = to.to_string();
    let mut backoff = TCP_BACKOFF_MIN;
    loop {
        match tokio::net::TcpStream::connect(addr.as_str()).await {
            Ok(stream) => {
                let _ = stream.set_nodelay(true);
                tracing::info!("{name}: connected to tcp {addr}");
                backoff = TCP_BACKOFF_MIN;
                let end = run_link(shared, ep, stream, true).await;
                tracing::warn!("{name}: tcp {addr} lost ({})", describe(&end));
            }
            Err(e) => {
                tracing::debug!("{name}: connect {addr}: {e}; retry in {backoff:?}");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(TCP_BACKOFF_MAX);
            }
        }
    }
}

/// Drops every trace of an endpoint's links (its task has been aborted).
pub fn forget_endpoint(shared: &Shared, ep: EndpointId) {
    let mut sh = lock(shared);
    sh.remove_udp_socket(ep);
    for (link, sink) in sh.hub.remove_endpoint(ep) {
        if let Some(sink) = sink {
            sh.udp.remove(sink);
        }
        sh.wakers.remove(&link);
    }
}

/// Stops serving UDP (shutdown): once this returns the UDP thread reads and routes nothing
/// more, so nothing reaches logs about to be closed; the endpoints' counters stay.
pub fn close_udp(shared: &Shared) {
    lock(shared).close_udp_sockets();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn a_full_peer_table_keeps_the_talkers_and_gives_memory_back() {
        // Seen: 3,000 one-datagram peers kept 10 MiB and made every frame 4 times dearer.
        let t0 = Instant::now();
        let mut t = PeerTable::default();
        // Two real stations that have been talking for ten seconds.
        let stations = [addr(14550), addr(14551)];
        for (i, a) in stations.iter().enumerate() {
            t.insert(*a, LinkId(i as u32), t0);
        }
        let mut now = t0;
        for s in 1..=10 {
            now = t0 + Duration::from_secs(s);
            for a in &stations {
                t.touch(a, now);
                t.spoke(a, now);
            }
        }
        for (next, port) in (2u32..).zip(20_000..23_000u16) {
            let at = now + Duration::from_micros(u64::from(port - 20_000) * 300);
            match t.admit(at) {
                Admit::Room => {}
                Admit::Evict(a, l) => {
                    assert!(l.0 >= 2, "a talking station was evicted");
                    t.remove(&a);
                }
                Admit::Refuse => panic!("one-datagram peers are evictable"),
            }
            // However much MAVLink a stranger's one datagram holds, it is one second.
            t.insert(addr(port), LinkId(next), at);
            t.spoke(&addr(port), at);
            assert!(t.len() <= MAX_UDP_PEERS);
        }
        assert!(t.touch(&stations[0], now).is_some());
        assert!(t.touch(&stations[1], now).is_some());
        // A table of established live peers refuses a newcomer instead ...
        let mut full = PeerTable::default();
        for i in 0..MAX_UDP_PEERS as u16 {
            full.insert(addr(i), LinkId(u32::from(i)), t0);
            for s in 1..=3 {
                full.spoke(&addr(i), t0 + Duration::from_secs(s));
            }
        }
        let t3 = t0 + Duration::from_secs(3);
        assert_eq!(full.admit(t3), Admit::Refuse);
        // ... unless one has fallen silent.
        assert!(matches!(
            full.admit(t3 + EVICTABLE_SILENCE),
            Admit::Evict(..)
        ));
        // The strangers go silent and expire; the table's memory goes with them.
        let later = now + Duration::from_secs(60);
        t.touch(&stations[0], later);
        let gone = t.expire(later, Duration::from_secs(10));
        assert_eq!(gone.len(), MAX_UDP_PEERS - 1);
        assert_eq!(t.len(), 1);
        assert!(t.capacity() < 64, "{}", t.capacity());
    }
}
