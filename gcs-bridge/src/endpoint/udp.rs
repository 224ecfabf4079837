//! Batched UDP I/O: `recvmmsg` takes up to a batch of datagrams per system call and `sendmmsg`
//! sends everything routed from one input batch in one call per socket. At 100k+ frames/s the
//! per-datagram system call is what a router spends its CPU on.

use std::io;
use std::mem::{size_of, zeroed};
use std::net::{SocketAddr, SocketAddrV4, SocketAddrV6};
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, Instant};

use tokio::io::Interest;
use tokio::io::unix::AsyncFd;

use super::{Admit, BATCHES_PER_TURN, Clock, PeerTable, SPOKE_SECOND, Shared, holds_a_frame};
use crate::hub::EndpointId;
use crate::routing::{Address, LinkId, LinkMap};

/// Datagrams taken per `recvmmsg`.
pub const BATCH: usize = 32;
/// Largest datagram kept whole; MAVLink senders put one or a few frames in a datagram.
const DATAGRAM_MAX: usize = 4096;
/// Socket buffers asked for, so bursts (and this process losing the CPU for a while) wait in
/// the kernel rather than being dropped there: 8 MiB holds about 10,000 small datagrams.
const SOCKET_BUFFER: libc::c_int = 8 << 20;

fn to_sockaddr(addr: &SocketAddr) -> (libc::sockaddr_storage, libc::socklen_t) {
    // SAFETY: sockaddr_storage is plain data; all-zero is a valid value.
    let mut ss: libc::sockaddr_storage = unsafe { zeroed() };
    let len = match addr {
        SocketAddr::V4(a) => {
            // SAFETY: sockaddr_storage is large and aligned enough for any sockaddr.
            let sin = unsafe { &mut *(&mut ss as *mut _ as *mut libc::sockaddr_in) };
            sin.sin_family = libc::AF_INET as libc::sa_family_t;
            sin.sin_port = a.port().to_be();
            sin.sin_addr.s_addr = u32::from(*a.ip()).to_be();
            size_of::<libc::sockaddr_in>()
        }
        SocketAddr::V6(a) => {
            // SAFETY: as above.
            let sin6 = unsafe { &mut *(&mut ss as *mut _ as *mut libc::sockaddr_in6) };
            sin6.sin6_family = libc::AF_INET6 as libc::sa_family_t;
            sin6.sin6_port = a.port().to_be();
            sin6.sin6_addr.s6_addr = a.ip().octets();
            sin6.sin6_flowinfo = a.flowinfo();
            sin6.sin6_scope_id = a.scope_id();
            size_of::<libc::sockaddr_in6>()
        }
    };
    (ss, len as libc::socklen_t)
}

/// One frame in one datagram from `fd` to `to` (every send at light load): `sendmsg` with the
/// address and the header on the stack, without the batch call's vectors. Returns 1 if the
/// kernel took it.
fn send_one(fd: RawFd, bytes: &[u8], to: &SocketAddr) -> usize {
    let mut iov = libc::iovec {
        iov_base: bytes.as_ptr() as *mut libc::c_void,
        iov_len: bytes.len(),
    };
    // SAFETY: plain data, all-zero is valid.
    let mut sin: libc::sockaddr_in = unsafe { zeroed() };
    let mut sin6: libc::sockaddr_in6 = unsafe { zeroed() };
    // SAFETY: as above.
    let mut msg: libc::msghdr = unsafe { zeroed() };
    match to {
        SocketAddr::V4(a) => {
            sin.sin_family = libc::AF_INET as libc::sa_family_t;
            sin.sin_port = a.port().to_be();
            sin.sin_addr.s_addr = u32::from(*a.ip()).to_be();
            msg.msg_name = (&mut sin as *mut libc::sockaddr_in).cast();
            msg.msg_namelen = size_of::<libc::sockaddr_in>() as libc::socklen_t;
        }
        SocketAddr::V6(a) => {
            sin6.sin6_family = libc::AF_INET6 as libc::sa_family_t;
            sin6.sin6_port = a.port().to_be();
            sin6.sin6_addr.s6_addr = a.ip().octets();
            sin6.sin6_flowinfo = a.flowinfo();
            sin6.sin6_scope_id = a.scope_id();
            msg.msg_name = (&mut sin6 as *mut libc::sockaddr_in6).cast();
            msg.msg_namelen = size_of::<libc::sockaddr_in6>() as libc::socklen_t;
        }
    }
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    loop {
        // SAFETY: the header points at the address and the frame, alive for the call.
        let r = unsafe { libc::sendmsg(fd, &msg, libc::MSG_DONTWAIT) };
        if r >= 0 {
            return 1;
        }
        // A full send buffer (or an unreachable peer) refuses it: counted, never retried.
        if io::Error::last_os_error().kind() != io::ErrorKind::Interrupted {
            return 0;
        }
    }
}

fn from_sockaddr(ss: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match ss.ss_family as libc::c_int {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in.
            let sin = unsafe { &*(ss as *const _ as *const libc::sockaddr_in) };
            let ip = u32::from_be(sin.sin_addr.s_addr).into();
            Some(SocketAddr::V4(SocketAddrV4::new(
                ip,
                u16::from_be(sin.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let sin6 = unsafe { &*(ss as *const _ as *const libc::sockaddr_in6) };
            Some(SocketAddr::V6(SocketAddrV6::new(
                sin6.sin6_addr.s6_addr.into(),
                u16::from_be(sin6.sin6_port),
                sin6.sin6_flowinfo,
                sin6.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

fn set_buffer(fd: RawFd, force: libc::c_int, plain: libc::c_int) {
    let size = SOCKET_BUFFER;
    let set = |opt| {
        // SAFETY: fd is an open socket and the option value is a c_int.
        unsafe {
            libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                opt,
                &size as *const _ as *const libc::c_void,
                size_of::<libc::c_int>() as libc::socklen_t,
            )
        }
    };
    // The FORCE variant passes net.core.[rw]mem_max when privileged; otherwise take the cap.
    if set(force) != 0 {
        set(plain);
    }
}

/// Binds a non-blocking UDP socket with large kernel buffers.
pub fn bind_std(addr: SocketAddr) -> io::Result<std::net::UdpSocket> {
    let sock = std::net::UdpSocket::bind(addr)?;
    sock.set_nonblocking(true)?;
    let fd = sock.as_raw_fd();
    set_buffer(fd, libc::SO_RCVBUFFORCE, libc::SO_RCVBUF);
    set_buffer(fd, libc::SO_SNDBUFFORCE, libc::SO_SNDBUF);
    Ok(sock)
}

/// [`bind_std`], registered with tokio for reading only. Sends never wait (a datagram the
/// kernel refuses is counted), and a socket registered for writing too would wake the thread
/// each time a receiver reads one of its datagrams and so frees send-buffer space: one more
/// wake-up per frame and station.
pub fn bind(addr: SocketAddr) -> io::Result<AsyncFd<std::net::UdpSocket>> {
    // SAFETY: the socket owns its descriptor, which stays open and the same until the AsyncFd
    // (which owns the socket) is dropped.
    unsafe { AsyncFd::register_with_interest(bind_std(addr)?, Interest::READABLE) }
        .map_err(|e| e.into_parts().1)
}

/// Receive buffers for one `recvmmsg` call, kept from call to call: a call allocates nothing,
/// and touches only the headers the previous call filled (a lone datagram costs one header,
/// not a rewrite of all [`BATCH`]: on a cold cache that is most of a light-load read).
pub struct RecvBatch {
    data: Vec<u8>,
    addrs: Vec<libc::sockaddr_storage>,
    iovs: Vec<libc::iovec>,
    msgs: Vec<libc::mmsghdr>,
    filled: usize,
}

impl Default for RecvBatch {
    fn default() -> Self {
        let mut b = RecvBatch {
            data: vec![0; BATCH * DATAGRAM_MAX],
            // SAFETY (all three): plain data, all-zero is valid; pointed at the buffers below.
            addrs: vec![unsafe { zeroed() }; BATCH],
            iovs: vec![unsafe { zeroed() }; BATCH],
            msgs: vec![unsafe { zeroed() }; BATCH],
            filled: 0,
        };
        // The headers point into the vectors' heap buffers, which stay where they are when the
        // batch is moved and are never resized: set once.
        for i in 0..BATCH {
            b.iovs[i] = libc::iovec {
                iov_base: b.data[i * DATAGRAM_MAX..].as_mut_ptr().cast(),
                iov_len: DATAGRAM_MAX,
            };
            let m = &mut b.msgs[i].msg_hdr;
            m.msg_name = (&mut b.addrs[i] as *mut libc::sockaddr_storage).cast();
            m.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            m.msg_iov = &mut b.iovs[i];
            m.msg_iovlen = 1;
        }
        b
    }
}

impl RecvBatch {
    /// Takes whatever datagrams are waiting (up to [`BATCH`]) without blocking.
    pub fn recv(&mut self, fd: RawFd) -> io::Result<usize> {
        // The kernel overwrote the name length of each header it filled with the sender's;
        // the others are as set up.
        for m in &mut self.msgs[..self.filled] {
            m.msg_hdr.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        }
        // SAFETY: every header points at live buffers of the stated sizes.
        let n = unsafe {
            libc::recvmmsg(
                fd,
                self.msgs.as_mut_ptr(),
                BATCH as libc::c_uint,
                libc::MSG_DONTWAIT,
                std::ptr::null_mut(),
            )
        };
        if n < 0 {
            self.filled = 0;
            return Err(io::Error::last_os_error());
        }
        self.filled = n as usize;
        Ok(self.filled)
    }

    /// The datagrams of the last call, with their senders.
    pub fn datagrams(&self) -> impl Iterator<Item = (&[u8], Option<SocketAddr>)> {
        (0..self.filled).map(|i| {
            let start = i * DATAGRAM_MAX;
            // A datagram longer than the buffer is cut by the kernel (MSG_TRUNC): framing will
            // find its tail incomplete and count it as garbage.
            let len = self.msgs[i].msg_len as usize;
            (
                &self.data[start..start + len],
                from_sockaddr(&self.addrs[i]),
            )
        })
    }
}

/// Where a datagram link's frames go.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct UdpDest {
    /// The socket to send from.
    pub fd: RawFd,
    /// The peer.
    pub addr: SocketAddr,
}

/// One datagram being assembled: frames (ranges of the outbox's data, with their sources) for
/// one peer.
struct Datagram {
    link: LinkId,
    dest: UdpDest,
    parts: Vec<(std::ops::Range<usize>, Address)>,
    len: usize,
}

/// Datagrams routed from one input batch, sent together by [`Outbox::flush`].
///
/// Frames of one batch bound for the same peer share a datagram up to `max_datagram` bytes
/// (MAVLink readers parse every frame in a datagram): under load that divides the send calls,
/// and the receivers' wake-ups, by the batch size; at light load a batch is one frame, so
/// nothing waits for company.
pub struct Outbox {
    max_datagram: usize,
    data: Vec<u8>,
    last_frame: Option<(*const u8, usize, std::ops::Range<usize>)>,
    datagrams: Vec<Datagram>,
    used: usize,
    /// The datagram still open for more frames, per link (a link has one destination).
    open: LinkMap<usize>,
    scratch: SendScratch,
}

/// The `sendmmsg` arguments of one run, kept from flush to flush so a flush allocates nothing.
#[derive(Default)]
struct SendScratch {
    addrs: Vec<(libc::sockaddr_storage, libc::socklen_t)>,
    iovs: Vec<libc::iovec>,
    msgs: Vec<libc::mmsghdr>,
}

/// Largest coalesced datagram: one Ethernet MTU of UDP payload, so nothing is fragmented.
pub const COALESCE_MAX: usize = 1472;
/// Largest number of datagrams per `sendmmsg`.
const SEND_BATCH: usize = 64;
/// Largest number of frames in one datagram (iovecs per message).
const MAX_PARTS: usize = 64;

impl Outbox {
    /// An outbox packing up to `max_datagram` bytes per datagram (0: one frame per datagram).
    pub fn new(max_datagram: usize) -> Self {
        Outbox {
            max_datagram,
            data: Vec::new(),
            last_frame: None,
            datagrams: Vec::new(),
            used: 0,
            open: LinkMap::default(),
            scratch: SendScratch::default(),
        }
    }

    /// Queues one frame from `source` for one peer.
    pub fn push(&mut self, link: LinkId, dest: UdpDest, bytes: &[u8], source: Address) {
        // The hub hands the same frame to every destination in turn: copy it once. (The
        // content check keeps a caller that reuses one buffer for new frames correct.)
        let range = match &self.last_frame {
            Some((ptr, len, range))
                if *ptr == bytes.as_ptr()
                    && *len == bytes.len()
                    && self.data[range.clone()] == *bytes =>
            {
                range.clone()
            }
            _ => {
                let start = self.data.len();
                self.data.extend_from_slice(bytes);
                let range = start..self.data.len();
                self.last_frame = Some((bytes.as_ptr(), bytes.len(), range.clone()));
                range
            }
        };
        if let Some(&i) = self.open.get(&link) {
            let d = &mut self.datagrams[i];
            if d.len + bytes.len() <= self.max_datagram && d.parts.len() < MAX_PARTS {
                d.len += bytes.len();
                d.parts.push((range, source));
                return;
            }
        }
        if self.used == self.datagrams.len() {
            self.datagrams.push(Datagram {
                link,
                dest,
                parts: Vec::new(),
                len: 0,
            });
        }
        let d = &mut self.datagrams[self.used];
        d.link = link;
        d.dest = dest;
        d.parts.clear();
        d.parts.push((range, source));
        d.len = bytes.len();
        self.open.insert(link, self.used);
        self.used += 1;
    }

    /// Sends everything queued; calls `failed` with the link and source of each frame in a
    /// datagram the kernel refused.
    pub fn flush(&mut self, mut failed: impl FnMut(LinkId, Address)) {
        // Datagrams come in routing order; send runs from the same socket together.
        let mut i = 0;
        while i < self.used {
            let fd = self.datagrams[i].dest.fd;
            let run = self.datagrams[i..self.used]
                .iter()
                .take(SEND_BATCH)
                .take_while(|d| d.dest.fd == fd)
                .count();
            let sent = self.send_run(fd, i, run);
            for d in &self.datagrams[i + sent..i + run] {
                for &(_, source) in &d.parts {
                    failed(d.link, source);
                }
            }
            i += run;
        }
        self.used = 0;
        self.open.clear();
        self.data.clear();
        self.last_frame = None;
    }

    /// Sends datagrams `first..first + n` from `fd`; returns how many the kernel took.
    fn send_run(&mut self, fd: RawFd, first: usize, n: usize) -> usize {
        let Outbox {
            data,
            datagrams,
            scratch,
            ..
        } = self;
        let grams = &datagrams[first..first + n];
        if let [one] = grams
            && let [(r, _)] = one.parts.as_slice()
        {
            return send_one(fd, &data[r.clone()], &one.dest.addr);
        }
        let SendScratch { addrs, iovs, msgs } = scratch;
        addrs.clear();
        addrs.extend(grams.iter().map(|d| to_sockaddr(&d.dest.addr)));
        iovs.clear();
        iovs.extend(
            grams
                .iter()
                .flat_map(|d| &d.parts)
                .map(|(r, _)| libc::iovec {
                    iov_base: data[r.start..].as_ptr() as *mut libc::c_void,
                    iov_len: r.len(),
                }),
        );
        // SAFETY: plain data, all-zero is valid.
        msgs.resize(n, unsafe { zeroed() });
        let mut at = 0;
        for (i, m) in msgs.iter_mut().enumerate() {
            m.msg_hdr.msg_name =
                (&addrs[i].0 as *const libc::sockaddr_storage) as *mut libc::c_void;
            m.msg_hdr.msg_namelen = addrs[i].1;
            m.msg_hdr.msg_iov = iovs[at..].as_mut_ptr();
            m.msg_hdr.msg_iovlen = grams[i].parts.len();
            at += grams[i].parts.len();
        }
        let mut done = 0;
        while done < n {
            // SAFETY: headers point at live addresses and data for the duration of the call.
            let r = unsafe {
                libc::sendmmsg(
                    fd,
                    msgs[done..].as_mut_ptr(),
                    (n - done) as libc::c_uint,
                    libc::MSG_DONTWAIT,
                )
            };
            if r > 0 {
                done += r as usize;
                continue;
            }
            if io::Error::last_os_error().kind() == io::ErrorKind::Interrupted {
                continue;
            }
            // A full send buffer (or an unreachable peer) refuses the rest of this run; a
            // datagram is never cut, only counted as not sent.
            break;
        }
        done
    }
}

/// A UDP server (`client == None`: peers learned from traffic, each its own link, expired after
/// `peer_timeout` of silence) or a UDP client (one link to a fixed address).
///
/// Shaped by what a lone frame costs (a telemetry radio's: tens to hundreds of frames a second,
/// each datagram alone): one reactor wake-up, one `recvmmsg`, one send per destination socket,
/// and nothing else. A read that returns a single datagram ends the turn without the read that
/// would only say `EAGAIN` (the readiness is cleared instead: a datagram arriving after the read
/// is a new edge that wakes the task again), and the peer table has one timer, set for when its
/// oldest peer could have fallen silent, not a tick every second (a client has none).
pub(super) async fn udp_endpoint(
    shared: &Shared,
    ep: EndpointId,
    name: &str,
    local: SocketAddr,
    client: Option<SocketAddr>,
    peer_timeout: Duration,
) -> io::Result<()> {
    let sock = bind(local)?;
    let fd = sock.as_raw_fd();
    if let Some(peer) = client {
        // A client talks to one peer: connected, the kernel drops everyone else's datagrams
        // (a stranger's forged frames behind the vehicle's link changed its routes).
        sock.get_ref().connect(peer)?;
    }
    tracing::info!("{name}: listening on udp {}", sock.get_ref().local_addr()?);
    let fixed = client.map(|addr| {
        shared
            .borrow_mut()
            .add_udp_link(ep, UdpDest { fd, addr }, true, Instant::now())
    });
    // A peer is re-learned the moment it sends from a new port: a new address is a new link.
    let mut peers = PeerTable::default();
    let mut batch = RecvBatch::default();
    // Armed while the table holds peers; one registered timer, reset rather than re-created.
    let expiry = tokio::time::sleep(Duration::ZERO);
    tokio::pin!(expiry);
    let mut armed = false;
    loop {
        tokio::select! {
            // No random branch order per wake-up; the timer first, so a flood that keeps the
            // socket readable cannot starve the expiry.
            biased;
            () = &mut expiry, if armed => {
                let now = Instant::now();
                let mut sh = shared.borrow_mut();
                for (addr, link) in peers.expire(now, peer_timeout) {
                    tracing::info!("{name}: udp peer {addr} expired after {peer_timeout:?} of silence");
                    sh.remove_link(link);
                }
                match peers.next_expiry(peer_timeout) {
                    // Never in the past (the tick is 1 ms): a peer at its deadline has gone.
                    Some(at) => expiry.as_mut().reset(at.max(now + Duration::from_millis(1)).into()),
                    None => armed = false,
                }
            }
            // The reader's own waker slot (`poll_read_ready`), not `readable()`'s list of
            // waiters behind a lock: one task reads this socket.
            ready = std::future::poll_fn(|cx| sock.poll_read_ready(cx)) => {
                let mut ready = ready?;
                let mut drained = false;
                for turn in 0..BATCHES_PER_TURN {
                    // A short batch is read again rather than taken as the end: under load more
                    // datagrams have arrived while it was routed, and reading them now is
                    // cheaper than a trip through the reactor for each batch.
                    let n = match batch.recv(fd) {
                        Ok(n) => n,
                        Err(e) => {
                            if e.kind() == io::ErrorKind::WouldBlock {
                                ready.clear_ready();
                            } else {
                                // Others (ECONNREFUSED for an earlier datagram) are not fatal.
                                tracing::debug!("udp receive: {e}");
                            }
                            drained = true;
                            break;
                        }
                    };
                    let clock = Clock::read();
                    let mut sh = shared.borrow_mut();
                    for (data, from) in batch.datagrams() {
                        let (link, peer) = match (fixed, from) {
                            (Some(link), _) => (link, None),
                            (None, Some(addr)) => match peers.heard(&addr, clock.now) {
                                Some((link, due)) => (link, due.then_some(addr)),
                                // A port scan or stray packet must not become a peer that
                                // gets all the telemetry: a peer is who sent a MAVLink frame.
                                None if !holds_a_frame(data, sh.hub.table()) => continue,
                                None => {
                                    match peers.admit(clock.now) {
                                        Admit::Room => {}
                                        Admit::Evict(old, link) => {
                                            tracing::info!("{name}: udp peer {old} evicted for {addr} (table full)");
                                            peers.remove(&old);
                                            sh.remove_link(link);
                                        }
                                        Admit::Refuse => {
                                            tracing::debug!("{name}: udp peer table full, {addr} refused");
                                            continue;
                                        }
                                    }
                                    tracing::info!("{name}: udp peer {addr} joined");
                                    let link = sh.add_udp_link(ep, UdpDest { fd, addr }, false, clock.now);
                                    peers.insert(addr, link, clock.now);
                                    if !armed {
                                        expiry.as_mut().reset((clock.now + peer_timeout).into());
                                        armed = true;
                                    }
                                    (link, None)
                                }
                            },
                            (None, None) => continue,
                        };
                        // Whether it spoke is asked only about learned peers whose count of
                        // seconds would move (once a second), not on every datagram.
                        let before = peer.map(|_| sh.hub.link_frames(link));
                        sh.ingest(link, data, None, clock);
                        if let (Some(addr), Some(before)) = (peer, before)
                            && sh.hub.link_frames(link) > before
                        {
                            peers.spoke(&addr, clock.now);
                        }
                    }
                    sh.flush();
                    if n == 1 && turn == 0 {
                        // A lone datagram: nothing else was waiting when it was read (see above).
                        ready.clear_ready();
                        drained = true;
                        break;
                    }
                }
                // The readiness was cleared above if the socket is empty; done with it.
                drop(ready);
                // A flood on one socket must not starve the other endpoints, the stream writers
                // and the signal handlers: give them a turn (only when flooded: a yield costs a
                // trip through the scheduler that light traffic should not pay).
                if !drained {
                    tokio::task::yield_now().await;
                }
            }
        }
    }
}

impl PeerTable {
    /// [`PeerTable::touch`] that also says whether [`PeerTable::spoke`] would count a new second
    /// at `now`: one lookup per datagram instead of two.
    fn heard(&mut self, addr: &SocketAddr, now: Instant) -> Option<(LinkId, bool)> {
        let p = self.peers.get_mut(addr)?;
        p.last = now;
        Some((
            p.link,
            now.saturating_duration_since(p.spoke) >= SPOKE_SECOND,
        ))
    }

    /// When the peer heard least recently will have been silent for `timeout`, if any.
    fn next_expiry(&self, timeout: Duration) -> Option<Instant> {
        self.peers.values().map(|p| p.last + timeout).min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn runtime() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
    }

    /// Waits for datagrams and takes a batch (possibly empty: readiness can be stale).
    async fn recv(sock: &AsyncFd<std::net::UdpSocket>, batch: &mut RecvBatch) {
        let mut ready = sock.readable().await.unwrap();
        if batch.recv(sock.as_raw_fd()).is_err() {
            ready.clear_ready();
        }
    }

    #[test]
    fn a_datagram_after_a_lone_read_still_wakes_the_reader() {
        // The turn that reads one datagram clears the readiness instead of reading again until
        // EAGAIN: the next datagram must still wake the task, or a radio's frames would stall
        // until something else arrived.
        runtime().block_on(async {
            let rx = bind("127.0.0.1:0".parse().unwrap()).unwrap();
            let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            let to = rx.get_ref().local_addr().unwrap();
            let mut batch = RecvBatch::default();
            for i in 0..20u8 {
                tx.send_to(&[i; 8], to).unwrap();
                let wait = tokio::time::timeout(Duration::from_secs(2), rx.readable());
                let mut ready = wait.await.expect("woken for the datagram").unwrap();
                assert_eq!(batch.recv(rx.as_raw_fd()).unwrap(), 1);
                assert_eq!(batch.datagrams().next().unwrap().0, &[i; 8]);
                ready.clear_ready();
                if i % 2 == 0 {
                    // One that arrives between the read and the next wait.
                    tx.send_to(&[i + 100; 8], to).unwrap();
                    let wait = tokio::time::timeout(Duration::from_secs(2), rx.readable());
                    let mut ready = wait.await.expect("woken for the second datagram").unwrap();
                    assert_eq!(batch.recv(rx.as_raw_fd()).unwrap(), 1);
                    assert_eq!(batch.datagrams().next().unwrap().0, &[i + 100; 8]);
                    ready.clear_ready();
                }
            }
        });
    }

    #[test]
    fn the_peer_table_wakes_at_its_oldest_peers_deadline() {
        let t0 = Instant::now();
        let timeout = Duration::from_secs(10);
        let mut t = PeerTable::default();
        assert_eq!(t.next_expiry(timeout), None);
        let a: SocketAddr = "127.0.0.1:1".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:2".parse().unwrap();
        t.insert(a, LinkId(0), t0);
        t.insert(b, LinkId(1), t0 + Duration::from_secs(3));
        assert_eq!(t.next_expiry(timeout), Some(t0 + timeout));
        // Heard again: its deadline moves, the other is next.
        t.touch(&a, t0 + Duration::from_secs(5));
        assert_eq!(t.next_expiry(timeout), Some(t0 + Duration::from_secs(13)));
        let gone = t.expire(t0 + Duration::from_secs(13), timeout);
        assert_eq!(gone, vec![(b, LinkId(1))]);
        assert_eq!(t.next_expiry(timeout), Some(t0 + Duration::from_secs(15)));
    }

    #[test]
    fn batches_go_out_and_come_back_with_their_senders() {
        runtime().block_on(async {
            let a = bind("127.0.0.1:0".parse().unwrap()).unwrap();
            let b = bind("127.0.0.1:0".parse().unwrap()).unwrap();
            let dest = UdpDest {
                fd: a.as_raw_fd(),
                addr: b.get_ref().local_addr().unwrap(),
            };
            // Without coalescing: a datagram per frame.
            let mut out = Outbox::new(0);
            for i in 0..5u8 {
                out.push(LinkId(0), dest, &[i; 10], (i, 1));
            }
            let mut failed = 0;
            out.flush(|_, _| failed += 1);
            assert_eq!(failed, 0);
            let mut batch = RecvBatch::default();
            let mut got = Vec::new();
            while got.len() < 5 {
                recv(&b, &mut batch).await;
                got.extend(batch.datagrams().map(|(d, from)| (d.to_vec(), from)));
            }
            assert_eq!(got[4].0, vec![4; 10]);
            assert_eq!(got[0].1, Some(a.get_ref().local_addr().unwrap()));
            // Coalesced: frames for one peer share a datagram up to the limit, in order.
            let mut out = Outbox::new(25);
            for i in 0..5u8 {
                out.push(LinkId(0), dest, &[i; 10], (i, 1));
            }
            out.flush(|_, _| failed += 1);
            let mut got = Vec::new();
            while got.len() < 3 {
                recv(&b, &mut batch).await;
                got.extend(batch.datagrams().map(|(d, _)| d.to_vec()));
            }
            assert_eq!(got[0], [[0u8; 10], [1; 10]].concat());
            assert_eq!(got[2], vec![4; 10]);
        });
    }
}
