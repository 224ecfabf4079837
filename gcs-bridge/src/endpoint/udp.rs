//! Batched UDP I/O: `recvmmsg` takes up to a batch of datagrams per system call and `sendmmsg`
//! sends everything routed from one input batch in one call per socket. At 100k+ frames/s the
//! per-datagram system call is what a router spends its CPU on.

use std::io;
use std::mem::{size_of, zeroed};
use std::net::{SocketAddr, SocketAddrV4, SocketAddrV6};
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, Instant};

use std::os::fd::{FromRawFd, OwnedFd};

use super::{Admit, BATCHES_PER_TURN, Clock, PeerTable, Shared, Shell, holds_a_frame};
use crate::hub::EndpointId;
use crate::routing::{Address, LinkId};

/// Datagrams taken per `recvmmsg`.
pub const BATCH: usize = 32;
/// Largest datagram kept whole; MAVLink senders put one or a few frames in a datagram.
const DATAGRAM_MAX: usize = 4096;
/// Socket buffers asked for, so bursts (and this process losing the CPU for a while) wait in
/// the kernel rather than being dropped there: 8 MiB holds about 10,000 small datagrams.
const SOCKET_BUFFER: libc::c_int = 8 << 20;

/// The UDP thread's system calls made directly (the `syscall` instruction, or `syscall(2)` on
/// other architectures) instead of through libc's wrappers: those are pthread cancellation
/// points, and in a process of more than one thread (this one and tokio's) every call brackets
/// itself with an enable and a disable of asynchronous cancellation, about 30 instructions a
/// call and five calls a lone frame (mavlink-router, one thread, skips them); `syscall(2)`
/// itself is another call through the GOT into libc, a cache line or two of a lone frame.
/// Nothing here is ever cancelled. Same arguments, results and `errno`.
mod sys {
    use std::ptr::null;

    /// System call `n` with up to six arguments; -1 with `errno` set on failure, as libc's.
    #[cfg(all(target_os = "linux", target_arch = "x86_64"))]
    #[inline(always)]
    unsafe fn call(n: libc::c_long, a: [usize; 6]) -> isize {
        let r: isize;
        // SAFETY: the caller's, as for the system call; the kernel clobbers rcx and r11 only
        // and uses no user stack.
        unsafe {
            std::arch::asm!(
                "syscall",
                inlateout("rax") n as isize => r,
                in("rdi") a[0], in("rsi") a[1], in("rdx") a[2],
                in("r10") a[3], in("r8") a[4], in("r9") a[5],
                lateout("rcx") _, lateout("r11") _,
                options(nostack),
            );
        }
        failed(r)
    }

    /// [`call`] on aarch64 (`svc 0`, the number in x8).
    #[cfg(all(target_os = "linux", target_arch = "aarch64"))]
    #[inline(always)]
    unsafe fn call(n: libc::c_long, a: [usize; 6]) -> isize {
        let r: isize;
        // SAFETY: the caller's, as for the system call; the kernel preserves every register but
        // x0 and uses no user stack.
        unsafe {
            std::arch::asm!(
                "svc 0",
                in("x8") n,
                inlateout("x0") a[0] => r,
                in("x1") a[1], in("x2") a[2], in("x3") a[3], in("x4") a[4], in("x5") a[5],
                options(nostack),
            );
        }
        failed(r)
    }

    /// [`call`] elsewhere, through libc's `syscall(2)`.
    #[cfg(not(all(
        target_os = "linux",
        any(target_arch = "x86_64", target_arch = "aarch64")
    )))]
    #[inline(always)]
    unsafe fn call(n: libc::c_long, a: [usize; 6]) -> isize {
        // SAFETY: the caller's, as for the system call.
        unsafe { libc::syscall(n, a[0], a[1], a[2], a[3], a[4], a[5]) as isize }
    }

    /// The kernel's result as libc gives it: -4095..-1 is `-errno`, set in `errno`, and -1.
    #[cfg(all(
        target_os = "linux",
        any(target_arch = "x86_64", target_arch = "aarch64")
    ))]
    #[inline(always)]
    fn failed(r: isize) -> isize {
        if (-4095..0).contains(&r) {
            set_errno(-r as libc::c_int);
            return -1;
        }
        r
    }

    #[cold]
    #[inline(never)]
    fn set_errno(e: libc::c_int) {
        // SAFETY: the calling thread's own errno.
        unsafe { *libc::__errno_location() = e };
    }

    /// `sendmsg(2)`.
    pub unsafe fn sendmsg(fd: libc::c_int, msg: *const libc::msghdr, flags: libc::c_int) -> isize {
        // SAFETY: the caller's, as for libc::sendmsg.
        unsafe {
            call(
                libc::SYS_sendmsg,
                [fd as usize, msg as usize, flags as usize, 0, 0, 0],
            )
        }
    }

    /// `send(2)` on a connected socket (`sendto` with no address).
    pub unsafe fn send(fd: libc::c_int, buf: &[u8], flags: libc::c_int) -> isize {
        let to = null::<libc::sockaddr>() as usize;
        let a = [
            fd as usize,
            buf.as_ptr() as usize,
            buf.len(),
            flags as usize,
            to,
            0,
        ];
        // SAFETY: the caller's; the buffer is alive for the call.
        unsafe { call(libc::SYS_sendto, a) }
    }

    /// `sendmmsg(2)`.
    pub unsafe fn sendmmsg(
        fd: libc::c_int,
        msgs: *mut libc::mmsghdr,
        n: libc::c_uint,
        flags: libc::c_int,
    ) -> libc::c_int {
        let a = [fd as usize, msgs as usize, n as usize, flags as usize, 0, 0];
        // SAFETY: the caller's, as for libc::sendmmsg.
        unsafe { call(libc::SYS_sendmmsg, a) as libc::c_int }
    }

    /// `recvfrom(2)` into `buf`, the sender's address into `addr`.
    pub unsafe fn recvfrom(
        fd: libc::c_int,
        buf: &mut [u8],
        flags: libc::c_int,
        addr: *mut libc::sockaddr_storage,
        addrlen: *mut libc::socklen_t,
    ) -> isize {
        let a = [
            fd as usize,
            buf.as_mut_ptr() as usize,
            buf.len(),
            flags as usize,
            addr as usize,
            addrlen as usize,
        ];
        // SAFETY: the caller's, as for libc::recvfrom.
        unsafe { call(libc::SYS_recvfrom, a) }
    }

    /// `recvmmsg(2)` without a timeout.
    pub unsafe fn recvmmsg(
        fd: libc::c_int,
        msgs: *mut libc::mmsghdr,
        n: libc::c_uint,
        flags: libc::c_int,
    ) -> libc::c_int {
        let timeout = null::<libc::timespec>() as usize;
        let a = [
            fd as usize,
            msgs as usize,
            n as usize,
            flags as usize,
            timeout,
            0,
        ];
        // SAFETY: the caller's, as for libc::recvmmsg; no timeout.
        unsafe { call(libc::SYS_recvmmsg, a) as libc::c_int }
    }

    /// `epoll_wait(2)`, as `epoll_pwait` with no signal mask (the only form every
    /// architecture has).
    pub unsafe fn epoll_wait(
        epfd: libc::c_int,
        events: *mut libc::epoll_event,
        max: libc::c_int,
        timeout: libc::c_int,
    ) -> libc::c_int {
        // The kernel's sigset_t, checked only when a mask is given.
        const SIGSET_SIZE: usize = 8;
        let mask = null::<libc::sigset_t>() as usize;
        let a = [
            epfd as usize,
            events as usize,
            max as usize,
            timeout as usize,
            mask,
            SIGSET_SIZE,
        ];
        // SAFETY: the caller's, as for libc::epoll_wait.
        unsafe { call(libc::SYS_epoll_pwait, a) as libc::c_int }
    }
}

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

/// One frame in one datagram from `fd` to `dest` (every send at light load): `send` on a
/// connected socket, else `sendmsg` with the address and the header on the stack, without the
/// batch call's vectors. Returns 1 if the kernel took it. (Inlined: a call, its prologue and
/// stack frame three times a lone frame were more cache lines than the send itself.)
#[inline]
pub(super) fn send_one(fd: RawFd, bytes: &[u8], dest: &UdpDest) -> usize {
    if !dest.connected {
        return send_to(fd, bytes, dest);
    }
    // No address (see `UdpDest::connected`), so no header to build either.
    loop {
        // SAFETY: a plain send of a live buffer.
        if unsafe { sys::send(fd, bytes, libc::MSG_DONTWAIT) } >= 0 {
            return 1;
        }
        if !interrupted() {
            return 0;
        }
    }
}

/// [`send_one`] to an address.
#[inline(never)]
fn send_to(fd: RawFd, bytes: &[u8], dest: &UdpDest) -> usize {
    let mut iov = libc::iovec {
        iov_base: bytes.as_ptr() as *mut libc::c_void,
        iov_len: bytes.len(),
    };
    // SAFETY: plain data, all-zero is valid.
    let mut sin: libc::sockaddr_in = unsafe { zeroed() };
    let mut sin6: libc::sockaddr_in6 = unsafe { zeroed() };
    // SAFETY: as above.
    let mut msg: libc::msghdr = unsafe { zeroed() };
    match &dest.addr {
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
        let r = unsafe { sys::sendmsg(fd, &msg, libc::MSG_DONTWAIT) };
        if r >= 0 {
            return 1;
        }
        // A full send buffer (or an unreachable peer) refuses it: counted, never retried.
        if !interrupted() {
            return 0;
        }
    }
}

/// Whether the system call that just failed was interrupted by a signal (and is retried).
/// Out of line: a send that fails is rare, and inlined the compiler reads `errno`'s address
/// ahead of every send, one more cache line of a lone frame.
#[cold]
#[inline(never)]
fn interrupted() -> bool {
    io::Error::last_os_error().kind() == io::ErrorKind::Interrupted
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
        libc::AF_INET6 => Some(from_sockaddr_v6(ss)),
        _ => None,
    }
}

/// [`from_sockaddr`] of an IPv6 sender, out of line: the IPv4 read's code stays compact.
#[inline(never)]
fn from_sockaddr_v6(ss: &libc::sockaddr_storage) -> SocketAddr {
    // SAFETY: the caller saw the family say the storage holds a sockaddr_in6.
    let sin6 = unsafe { &*(ss as *const _ as *const libc::sockaddr_in6) };
    SocketAddr::V6(SocketAddrV6::new(
        sin6.sin6_addr.s6_addr.into(),
        u16::from_be(sin6.sin6_port),
        sin6.sin6_flowinfo,
        sin6.sin6_scope_id,
    ))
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

/// Receive buffers for one `recvmmsg` call, kept from call to call: a call allocates nothing,
/// and touches only the headers the previous call filled (a lone datagram costs one header,
/// not a rewrite of all [`BATCH`]: on a cold cache that is most of a light-load read).
pub struct RecvBatch {
    data: Vec<u8>,
    addrs: Vec<libc::sockaddr_storage>,
    iovs: Vec<libc::iovec>,
    msgs: Vec<libc::mmsghdr>,
    filled: usize,
    /// The length of the datagram a lone read took, which is in `lone_data` (not the
    /// headers' buffers) with its sender in `lone_addr`.
    lone: Option<usize>,
    /// A lone read's sender and datagram, kept in the batch itself, on the stack of the thread
    /// that reads: a light load's read touches the pages its thread touches anyway, where the
    /// batch's header, vector and name buffers are three more cold pages for the kernel to
    /// walk to (after milliseconds asleep, a TLB miss each).
    lone_addr: libc::sockaddr_storage,
    lone_data: [u8; DATAGRAM_MAX],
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
            lone: None,
            // SAFETY: as above.
            lone_addr: unsafe { zeroed() },
            lone_data: [0; DATAGRAM_MAX],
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
    /// Takes whatever datagrams are waiting (up to [`BATCH`]) without blocking. (Out of line:
    /// a light load never reads this way.)
    #[inline(never)]
    pub fn recv(&mut self, fd: RawFd) -> io::Result<usize> {
        // The kernel overwrote the name length of each header it filled with the sender's;
        // the others are as set up.
        for m in &mut self.msgs[..self.filled] {
            m.msg_hdr.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        }
        // SAFETY: every header points at live buffers of the stated sizes.
        let n = unsafe {
            sys::recvmmsg(
                fd,
                self.msgs.as_mut_ptr(),
                BATCH as libc::c_uint,
                libc::MSG_DONTWAIT,
            )
        };
        self.lone = None;
        if n < 0 {
            self.filled = 0;
            return Err(io::Error::last_os_error());
        }
        self.filled = n as usize;
        Ok(self.filled)
    }

    /// Takes one waiting datagram, without blocking, into the batch's own lone buffer: the read
    /// of a light load. `recvmmsg` after the datagram it took tries for the next (`EAGAIN`) and offers the
    /// CPU between the two (the kernel's `cond_resched` in its loop), so a lone datagram's read
    /// could wait behind whatever its arrival woke; one `recvfrom` is one receive, as
    /// mavlink-router's, and it names only a buffer and an address (in [`RecvBatch`] itself),
    /// not a header with its vector for the kernel to read first.
    pub fn recv_one(&mut self, fd: RawFd) -> io::Result<usize> {
        let mut namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        // SAFETY: a buffer and a name of the stated sizes, both in `self`.
        let r = unsafe {
            sys::recvfrom(
                fd,
                &mut self.lone_data,
                libc::MSG_DONTWAIT,
                &mut self.lone_addr,
                &mut namelen,
            )
        };
        if r < 0 {
            self.filled = 0;
            self.lone = None;
            return Err(io::Error::last_os_error());
        }
        self.lone = Some(r as usize);
        self.filled = 1;
        Ok(1)
    }

    /// The datagrams of the last call, with their senders.
    pub fn datagrams(&self) -> impl Iterator<Item = (&[u8], Option<SocketAddr>)> {
        (0..self.filled).map(|i| {
            if let Some(len) = self.lone {
                return (&self.lone_data[..len], from_sockaddr(&self.lone_addr));
            }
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
    /// `fd` is connected to `addr` (a UDP client's): sends name no address, so the kernel
    /// takes the route the socket cached at `connect`; with an address it looks the route up
    /// again for every datagram, as for an unconnected socket.
    pub connected: bool,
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
    /// The last frame copied in: its address (compared, never dereferenced), length, range.
    last_frame: Option<(usize, usize, std::ops::Range<usize>)>,
    datagrams: Vec<Datagram>,
    used: usize,
    scratch: SendScratch,
}

/// The `sendmmsg` arguments of one run, kept from flush to flush so a flush allocates nothing.
#[derive(Default)]
struct SendScratch {
    addrs: Vec<(libc::sockaddr_storage, libc::socklen_t)>,
    iovs: Vec<libc::iovec>,
    msgs: Vec<libc::mmsghdr>,
}

// SAFETY: the pointers in the headers are written by `send_run` just before its system call,
// pointing into the outbox's own buffers, and not read after it: whichever thread holds the
// outbox (under the shell's lock) rewrites them first.
unsafe impl Send for SendScratch {}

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
            scratch: SendScratch::default(),
        }
    }

    /// Queues one frame from `source` for one peer. (Out of line: a lone frame never comes
    /// here, and its code would spread the direct path's over more cache lines.)
    #[inline(never)]
    pub fn push(&mut self, link: LinkId, dest: UdpDest, bytes: &[u8], source: Address) {
        // The hub hands the same frame to every destination in turn: copy it once. (The
        // content check keeps a caller that reuses one buffer for new frames correct.)
        let range = match &self.last_frame {
            Some((ptr, len, range))
                if *ptr == bytes.as_ptr() as usize
                    && *len == bytes.len()
                    && self.data[range.clone()] == *bytes =>
            {
                range.clone()
            }
            _ => {
                let start = self.data.len();
                self.data.extend_from_slice(bytes);
                let range = start..self.data.len();
                self.last_frame = Some((bytes.as_ptr() as usize, bytes.len(), range.clone()));
                range
            }
        };
        // The datagram still open for more frames is the link's latest (a link has one
        // destination), among the last few: a batch routes its frames to the same links in
        // the same order, so it is at most one datagram per destination back. Searched, not
        // kept in a map: a lone frame's three pushes paid more for the map's inserts than
        // the search costs; past the window a frame starts a datagram of its own.
        let recent = self.used.saturating_sub(SEND_BATCH);
        if let Some(i) = self.datagrams[recent..self.used]
            .iter()
            .rposition(|d| d.link == link)
            .map(|i| recent + i)
        {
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
        self.used += 1;
    }

    /// Sends everything queued; calls `failed` with the link and source of each frame in a
    /// datagram the kernel refused.
    #[inline]
    pub fn flush(&mut self, failed: impl FnMut(LinkId, Address)) {
        // Nothing queued (a lone frame went out directly): nothing to send or reset either.
        if self.used > 0 {
            self.flush_queued(failed);
        }
    }

    #[inline(never)]
    fn flush_queued(&mut self, mut failed: impl FnMut(LinkId, Address)) {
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
            return send_one(fd, &data[r.clone()], &one.dest);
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
            if grams[i].dest.connected {
                m.msg_hdr.msg_name = std::ptr::null_mut();
                m.msg_hdr.msg_namelen = 0;
            } else {
                m.msg_hdr.msg_name =
                    (&addrs[i].0 as *const libc::sockaddr_storage) as *mut libc::c_void;
                m.msg_hdr.msg_namelen = addrs[i].1;
            }
            m.msg_hdr.msg_iov = iovs[at..].as_mut_ptr();
            m.msg_hdr.msg_iovlen = grams[i].parts.len();
            at += grams[i].parts.len();
        }
        let mut done = 0;
        while done < n {
            // SAFETY: headers point at live addresses and data for the duration of the call.
            let r = unsafe {
                sys::sendmmsg(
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
            if interrupted() {
                continue;
            }
            // A full send buffer (or an unreachable peer) refuses the rest of this run; a
            // datagram is never cut, only counted as not sent.
            break;
        }
        done
    }
}

/// How many ready sockets one `epoll_wait` reports.
const EVENTS: usize = 16;

/// One UDP endpoint's socket as the UDP thread serves it: a UDP server (`fixed == None`: peers
/// learned from traffic, each its own link, expired after `peer_timeout` of silence) or a UDP
/// client (one link to a fixed address).
struct Socket {
    name: String,
    sock: std::net::UdpSocket,
    fixed: Option<LinkId>,
    peers: PeerTable,
    peer_timeout: Duration,
    /// When the peer table must next be looked at: set while it holds peers.
    expiry: Option<Instant>,
    /// From when a read counts as far from the last ([`LIGHT_GAP`] after it): kept as a
    /// deadline, so a read compares two instants instead of subtracting them.
    light_from: Option<Instant>,
    /// The load is light (the last read took one datagram, [`LIGHT_GAP`] or more after the
    /// one before): the next read is [`RecvBatch::recv_one`], not a batch.
    light: bool,
}

/// Reads further apart than this are a light load (a radio's 50 to 1,000 frames/s), read one
/// datagram a call; closer ones are read in batches. A burst after a quiet spell costs one
/// lone read before the batches start.
const LIGHT_GAP: Duration = Duration::from_micros(500);

/// Whether a read of `n` datagrams at `now` leaves the load light, `light_from` being
/// [`LIGHT_GAP`] after the read before it.
fn is_light(n: usize, light_from: Option<Instant>, now: Instant) -> bool {
    n == 1 && light_from.is_some_and(|at| now >= at)
}

/// The UDP sockets of every endpoint, by endpoint, and the epoll set the UDP thread waits on.
/// The thread is told of nothing: a socket is added to and removed from the epoll set by
/// whoever holds the shell's lock (`epoll_ctl` is safe beside a thread in `epoll_wait`), and an
/// event for an endpoint removed meanwhile finds no socket (endpoint ids are never reused).
pub struct Sockets {
    epoll: OwnedFd,
    by_endpoint: Vec<Option<Box<Socket>>>,
}

impl Sockets {
    /// An empty set.
    pub fn new() -> io::Result<Sockets> {
        // SAFETY: plain system call; the descriptor is owned from here on.
        let fd = unsafe { libc::epoll_create1(libc::EPOLL_CLOEXEC) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: a fresh descriptor nobody else owns.
        let epoll = unsafe { OwnedFd::from_raw_fd(fd) };
        Ok(Sockets {
            epoll,
            by_endpoint: Vec::new(),
        })
    }

    fn take(&mut self, ep: EndpointId) -> Option<Box<Socket>> {
        self.by_endpoint.get_mut(ep.0)?.take()
    }

    fn put(&mut self, ep: EndpointId, s: Box<Socket>) {
        if self.by_endpoint.len() <= ep.0 {
            self.by_endpoint.resize_with(ep.0 + 1, || None);
        }
        self.by_endpoint[ep.0] = Some(s);
    }

    fn unwatch(&self, s: &Socket) {
        // SAFETY: both descriptors are open; DEL ignores the event argument.
        unsafe {
            libc::epoll_ctl(
                self.epoll.as_raw_fd(),
                libc::EPOLL_CTL_DEL,
                s.sock.as_raw_fd(),
                std::ptr::null_mut(),
            )
        };
    }
}

impl Shell {
    /// Hands a bound socket to the UDP thread. A client's one link is opened here.
    fn add_udp_socket(
        &mut self,
        ep: EndpointId,
        name: &str,
        sock: std::net::UdpSocket,
        client: Option<SocketAddr>,
        peer_timeout: Duration,
    ) -> io::Result<()> {
        let fd = sock.as_raw_fd();
        // Level-triggered: a socket left readable after its turn is reported again at once, so
        // a turn may end without the read that would say `EAGAIN`.
        let mut ev = libc::epoll_event {
            events: libc::EPOLLIN as u32,
            u64: ep.0 as u64,
        };
        // SAFETY: both descriptors are open and the event is plain data.
        if unsafe {
            libc::epoll_ctl(
                self.sockets.epoll.as_raw_fd(),
                libc::EPOLL_CTL_ADD,
                fd,
                &mut ev,
            )
        } < 0
        {
            return Err(io::Error::last_os_error());
        }
        let fixed = client.map(|addr| {
            let dest = UdpDest {
                fd,
                addr,
                connected: true,
            };
            self.add_udp_link(ep, dest, true, Instant::now())
        });
        self.sockets.put(
            ep,
            Box::new(Socket {
                name: name.to_string(),
                sock,
                fixed,
                peers: PeerTable::default(),
                peer_timeout,
                expiry: None,
                light_from: None,
                light: false,
            }),
        );
        Ok(())
    }

    /// Takes an endpoint's socket back from the UDP thread and closes it (its links are the
    /// hub's to remove).
    pub(super) fn remove_udp_socket(&mut self, ep: EndpointId) {
        if let Some(s) = self.sockets.take(ep) {
            self.sockets.unwatch(&s);
        }
    }

    /// Closes every UDP socket (shutdown); the hub keeps the endpoints and their counters.
    pub(super) fn close_udp_sockets(&mut self) {
        for i in 0..self.sockets.by_endpoint.len() {
            self.remove_udp_socket(EndpointId(i));
        }
        self.udp.clear();
    }

    /// Reads and routes what is waiting on an endpoint's socket: up to [`BATCHES_PER_TURN`]
    /// batches, or one if it held a lone datagram. Says whether a peer joined.
    fn serve_socket(&mut self, ep: EndpointId, batch: &mut RecvBatch) -> bool {
        // Out of the set while served, so its peer table and the rest of the shell are
        // borrowed apart; nobody else can look for it meanwhile (the lock is held).
        let Some(mut s) = self.sockets.take(ep) else {
            return false;
        };
        let joined = self.read_socket(ep, &mut s, batch);
        // Back into the slot it left, which nothing removes meanwhile: no resize to check.
        self.sockets.by_endpoint[ep.0] = Some(s);
        joined
    }

    fn read_socket(&mut self, ep: EndpointId, s: &mut Socket, batch: &mut RecvBatch) -> bool {
        let mut joined = false;
        let fd = s.sock.as_raw_fd();
        for turn in 0..BATCHES_PER_TURN {
            // A short batch is read again rather than taken as the end: under load more
            // datagrams have arrived while it was routed, and reading them now is cheaper than
            // a trip through `epoll_wait` for each batch.
            let read = if s.light {
                batch.recv_one(fd)
            } else {
                batch.recv(fd)
            };
            let n = match read {
                Ok(n) => n,
                Err(e) => {
                    read_failed(e);
                    return joined;
                }
            };
            let clock = Clock::read(&self.hub);
            s.light = is_light(n, s.light_from, clock.now);
            s.light_from = Some(clock.now + LIGHT_GAP);
            for (data, from) in batch.datagrams() {
                let (link, peer) = match (s.fixed, from) {
                    (Some(link), _) => (link, None),
                    (None, Some(addr)) => match s.peers.heard(&addr, clock.now) {
                        Some((link, due)) => (link, due.then_some(addr)),
                        None => match self.join_peer(ep, s, addr, data, clock.now) {
                            Some(link) => {
                                joined = true;
                                (link, None)
                            }
                            None => continue,
                        },
                    },
                    (None, None) => continue,
                };
                // Whether it spoke is asked only about learned peers whose count of seconds
                // would move (once a second), not on every datagram.
                let before = peer.map(|_| self.hub.link_frames(link));
                self.ingest(link, data, None, clock, n == 1);
                if let (Some(addr), Some(before)) = (peer, before)
                    && self.hub.link_frames(link) > before
                {
                    s.peers.spoke(&addr, clock.now);
                }
            }
            self.flush();
            if n == 1 && turn == 0 {
                // A lone datagram: nothing else was waiting when it was read, and one that came
                // since keeps the socket readable for the next `epoll_wait`.
                return joined;
            }
        }
        joined
    }

    /// A datagram from an address the server has no peer for: the sender becomes one if it
    /// sent MAVLink and the table has room (or a place to free). Out of line, as every rare
    /// branch of the read, so the lone frame's code stays on few cache lines.
    #[cold]
    #[inline(never)]
    fn join_peer(
        &mut self,
        ep: EndpointId,
        s: &mut Socket,
        addr: SocketAddr,
        data: &[u8],
        now: Instant,
    ) -> Option<LinkId> {
        // A port scan or stray packet must not become a peer that gets all the telemetry: a
        // peer is who sent a MAVLink frame.
        if !holds_a_frame(data, self.hub.table()) {
            return None;
        }
        let name = s.name.as_str();
        match s.peers.admit(now) {
            Admit::Room => {}
            Admit::Evict(old, link) => {
                tracing::info!("{name}: udp peer {old} evicted for {addr} (table full)");
                s.peers.remove(&old);
                self.remove_link(link);
            }
            Admit::Refuse => {
                tracing::debug!("{name}: udp peer table full, {addr} refused");
                return None;
            }
        }
        tracing::info!("{name}: udp peer {addr} joined");
        let dest = UdpDest {
            fd: s.sock.as_raw_fd(),
            addr,
            connected: false,
        };
        let link = self.add_udp_link(ep, dest, false, now);
        s.peers.insert(addr, link, now);
        s.expiry.get_or_insert(now + s.peer_timeout);
        Some(link)
    }

    /// Expires the silent peers of every UDP server whose table is due at `now`; returns when
    /// the next one is due.
    #[inline(never)]
    fn expire_peers(&mut self, now: Instant) -> Option<Instant> {
        let mut next: Option<Instant> = None;
        for i in 0..self.sockets.by_endpoint.len() {
            let ep = EndpointId(i);
            let Some(mut s) = self.sockets.take(ep) else {
                continue;
            };
            if s.expiry.is_some_and(|at| at <= now) {
                for (addr, link) in s.peers.expire(now, s.peer_timeout) {
                    tracing::info!(
                        "{}: udp peer {addr} expired after {:?} of silence",
                        s.name,
                        s.peer_timeout
                    );
                    self.remove_link(link);
                }
                // Never in the past (the wait is in milliseconds): a peer at its deadline has
                // gone.
                s.expiry = s
                    .peers
                    .next_expiry(s.peer_timeout)
                    .map(|t| t.max(now + Duration::from_millis(1)));
            }
            if let Some(at) = s.expiry {
                next = Some(next.map_or(at, |n| n.min(at)));
            }
            self.sockets.put(ep, s);
        }
        next
    }
}

/// Starts the UDP thread: it blocks in `epoll_wait` over every UDP socket, and each wake-up is
/// one `recvmmsg` and the sends of what it routed, under the shell's lock.
///
/// Why a thread of its own, not tokio tasks: at a radio's rates every frame comes alone, 2 to 20
/// ms after the last, onto caches the rest of the machine has emptied, and a lone frame through
/// tokio's driver and scheduler (park, event dispatch, waker, task poll, the `select!`) cost
/// about 2,000 instructions on top of the routing, a third of the bridge's work per frame and
/// what kept its added latency behind mavlink-router's one epoll loop. Stream links stay on
/// tokio; a frame for one is queued and its writer woken across threads (`Notify`), which is
/// the rare direction at a radio's rates (one radio, several UDP stations).
pub(super) fn start(shared: &Shared) -> io::Result<()> {
    let epoll = super::lock(shared).sockets.epoll.as_raw_fd();
    let timer = Timer::new(epoll)?;
    let shared = shared.clone();
    std::thread::Builder::new()
        .name("udp".into())
        .spawn(move || {
            let served = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                serve(&shared, epoll, timer)
            }));
            if served.is_err() {
                // A bridge that silently stopped routing UDP would look alive to a supervisor
                // (systemd): end it instead (the panic has been printed).
                std::process::abort();
            }
        })?;
    Ok(())
}

/// A read that took nothing: `EAGAIN` ends the turn quietly; others (ECONNREFUSED for an
/// earlier datagram) are not fatal either, only logged.
#[cold]
#[inline(never)]
fn read_failed(e: io::Error) {
    if e.kind() != io::ErrorKind::WouldBlock {
        tracing::debug!("udp receive: {e}");
    }
}

/// The epoll token of the UDP thread's timer (endpoint tokens are their ids, never this high).
const TIMER: u64 = u64::MAX;

/// The UDP thread's one timer, for the earliest peer expiry: a `timerfd` in the epoll set, set
/// only when that deadline moves, so `epoll_wait` itself waits without a timeout, as
/// mavlink-router's does. (A timeout there arms a kernel timer on every wait, and on a virtual
/// machine programming the timer can mean a trip to the hypervisor, once per frame.)
struct Timer(OwnedFd);

impl Timer {
    fn new(epoll: RawFd) -> io::Result<Timer> {
        // SAFETY: plain system call; the descriptor is owned from here on.
        let fd = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: a fresh descriptor nobody else owns.
        let timer = Timer(unsafe { OwnedFd::from_raw_fd(fd) });
        let mut ev = libc::epoll_event {
            events: libc::EPOLLIN as u32,
            u64: TIMER,
        };
        // SAFETY: both descriptors are open and the event is plain data.
        if unsafe { libc::epoll_ctl(epoll, libc::EPOLL_CTL_ADD, fd, &mut ev) } < 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(timer)
    }

    /// Fires at `at` (`CLOCK_MONOTONIC`, `Instant`'s clock), or never.
    #[inline(never)]
    fn set(&self, at: Option<Instant>) {
        // A zero value disarms: a deadline reached already fires in a nanosecond.
        let left = at.map_or(Duration::ZERO, |at| {
            at.saturating_duration_since(Instant::now())
                .max(Duration::from_nanos(1))
        });
        let spec = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            it_value: libc::timespec {
                tv_sec: left.as_secs() as libc::time_t,
                tv_nsec: left.subsec_nanos().into(),
            },
        };
        // SAFETY: the descriptor is open and the value is plain data.
        unsafe { libc::timerfd_settime(self.0.as_raw_fd(), 0, &spec, std::ptr::null_mut()) };
    }

    /// Takes the expiration count, so the level-triggered set stops reporting it.
    #[inline(never)]
    fn clear(&self) {
        let mut n = [0u8; 8];
        // SAFETY: reads at most 8 bytes into the buffer.
        unsafe { libc::read(self.0.as_raw_fd(), n.as_mut_ptr().cast(), n.len()) };
    }
}

/// `epoll_wait` failed: a signal is no error; anything else is logged, and the thread backs off.
#[cold]
#[inline(never)]
fn wait_failed() {
    let e = io::Error::last_os_error();
    if e.kind() != io::ErrorKind::Interrupted {
        tracing::error!("udp: epoll_wait: {e}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn serve(shared: &Shared, epoll: RawFd, timer: Timer) {
    let mut batch = RecvBatch::default();
    // SAFETY: plain data, all-zero is valid.
    let mut events: [libc::epoll_event; EVENTS] = unsafe { zeroed() };
    let mut deadline: Option<Instant> = None;
    loop {
        // SAFETY: the buffer holds EVENTS events; the epoll descriptor lives as long as the
        // shell, which this thread holds.
        let n = unsafe { sys::epoll_wait(epoll, events.as_mut_ptr(), EVENTS as libc::c_int, -1) };
        if n < 0 {
            wait_failed();
            continue;
        }
        let mut sh = super::lock(shared);
        let mut joined = false;
        let mut due = false;
        for ev in &events[..n as usize] {
            if ev.u64 == TIMER {
                timer.clear();
                due = true;
            } else {
                joined |= sh.serve_socket(EndpointId(ev.u64 as usize), &mut batch);
            }
        }
        // Peers join on this thread only, so every peer deadline is known here: looked at again
        // when one joined or the earliest is due, not on every frame.
        if joined || due {
            let next = sh.expire_peers(Instant::now());
            if next != deadline {
                timer.set(next);
                deadline = next;
            }
        }
    }
}

/// A UDP endpoint: binds its socket (and connects a client's to its one peer) and hands it to
/// the UDP thread, which serves it from then on; the task stays pending as the endpoint's
/// handle (stopping it is `forget_endpoint`, which takes the socket back).
pub(super) async fn udp_endpoint(
    shared: &Shared,
    ep: EndpointId,
    name: &str,
    local: SocketAddr,
    client: Option<SocketAddr>,
    peer_timeout: Duration,
) -> io::Result<()> {
    let sock = bind_std(local)?;
    if let Some(peer) = client {
        // A client talks to one peer: connected, the kernel drops everyone else's datagrams
        // (a stranger's forged frames behind the vehicle's link changed its routes).
        sock.connect(peer)?;
    }
    tracing::info!("{name}: listening on udp {}", sock.local_addr()?);
    super::lock(shared).add_udp_socket(ep, name, sock, client, peer_timeout)?;
    std::future::pending().await
}

impl PeerTable {
    /// [`PeerTable::touch`] that also says whether [`PeerTable::spoke`] would count a new second
    /// at `now`: one lookup per datagram instead of two.
    fn heard(&mut self, addr: &SocketAddr, now: Instant) -> Option<(LinkId, bool)> {
        let p = self.get_mut(addr)?;
        p.last = now;
        Some((p.link, now >= p.next_second))
    }

    /// When the peer heard least recently will have been silent for `timeout`, if any.
    fn next_expiry(&self, timeout: Duration) -> Option<Instant> {
        self.peers.iter().map(|(_, p)| p.last + timeout).min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::config::EndpointUrl;
    use crate::framing::tests::heartbeat;
    use crate::hub::{Hub, Policy, QueueSettings};
    use std::io::Read;

    const DATAGRAM: QueueSettings = QueueSettings {
        capacity: 0,
        rate: None,
    };
    const STREAM: QueueSettings = QueueSettings {
        capacity: 1 << 16,
        rate: None,
    };

    /// Takes a batch of datagrams, waiting up to 2 s for the first.
    fn recv(sock: &std::net::UdpSocket, batch: &mut RecvBatch) {
        let until = Instant::now() + Duration::from_secs(2);
        while !matches!(batch.recv(sock.as_raw_fd()), Ok(n) if n > 0) {
            assert!(Instant::now() < until, "nothing received");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn links(shared: &Shared, name: &str) -> usize {
        let report = super::super::lock(shared).hub.report();
        report
            .endpoints
            .iter()
            .find(|e| e.name == name)
            .unwrap()
            .links
    }

    /// Waits up to 3 s for `ok`.
    fn eventually(mut ok: impl FnMut() -> bool) -> bool {
        let until = Instant::now() + Duration::from_secs(3);
        while !ok() {
            if Instant::now() > until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        true
    }

    /// A shell with a UDP server `in` (peers expire after `timeout`); returns it, the server's
    /// address and the `in` endpoint.
    fn shell_with_server(timeout: Duration) -> (Shared, SocketAddr) {
        let shared = Shell::new(Hub::new(None, None)).unwrap();
        let server = bind_std("127.0.0.1:0".parse().unwrap()).unwrap();
        let at = server.local_addr().unwrap();
        let mut sh = super::super::lock(&shared);
        let ep = sh.hub.add_endpoint("in", Policy::default(), DATAGRAM);
        sh.add_udp_socket(ep, "in", server, None, timeout).unwrap();
        drop(sh);
        (shared, at)
    }

    /// A station behind a `udpout` endpoint "out" of the shell, reading with a 2 s timeout.
    fn station_behind(shared: &Shared) -> std::net::UdpSocket {
        let station = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        station
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let client = bind_std("127.0.0.1:0".parse().unwrap()).unwrap();
        let to = station.local_addr().unwrap();
        client.connect(to).unwrap();
        let mut sh = super::super::lock(shared);
        let ep = sh.hub.add_endpoint("out", Policy::default(), DATAGRAM);
        sh.add_udp_socket(ep, "out", client, Some(to), Duration::from_secs(5))
            .unwrap();
        station
    }

    #[test]
    fn the_udp_thread_forwards_every_lone_frame_and_expires_silent_peers() {
        // A radio's frames come one datagram at a time: each must go out at once, also one that
        // arrives while the last is routed (a turn that reads one datagram ends without the
        // read that would say EAGAIN; the level-triggered epoll set must report the next). And
        // a silent peer is forgotten on the thread's own deadline, with no traffic to wake it.
        let timeout = Duration::from_millis(300);
        let (shared, server) = shell_with_server(timeout);
        let station = station_behind(&shared);
        let radio = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut buf = [0u8; 2048];
        for seq in 0..20u8 {
            let mut sent = heartbeat(1, seq);
            radio.send_to(&sent, server).unwrap();
            if seq % 2 == 0 {
                // One right behind it: read with it or on the next wake-up.
                let next = heartbeat(1, seq + 100);
                radio.send_to(&next, server).unwrap();
                sent.extend_from_slice(&next);
            }
            let mut got = Vec::new();
            while got.len() < sent.len() {
                let n = station.recv(&mut buf).expect("frame forwarded within 2 s");
                got.extend_from_slice(&buf[..n]);
            }
            assert_eq!(got, sent);
        }
        assert_eq!(links(&shared, "in"), 1);
        assert!(
            eventually(|| links(&shared, "in") == 0),
            "the silent peer was not expired"
        );
        // The radio is learned again on its next frame.
        radio.send_to(&heartbeat(1, 1), server).unwrap();
        assert!(station.recv(&mut buf).is_ok());
        assert_eq!(links(&shared, "in"), 1);
    }

    #[test]
    fn a_frame_read_on_the_udp_thread_wakes_a_tcp_clients_writer() {
        // Stream links stay on tokio: a frame routed to one by the UDP thread is queued and its
        // writer woken across threads.
        let (shared, server) = shell_with_server(Duration::from_secs(10));
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let tcp: SocketAddr = ([127, 0, 0, 1], port).into();
        let ep = super::super::lock(&shared)
            .hub
            .add_endpoint("tcp", Policy::default(), STREAM);
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let local = tokio::task::LocalSet::new();
        let _task = local.enter();
        let _server = super::super::spawn(
            &shared,
            ep,
            "tcp".into(),
            EndpointUrl::TcpIn(tcp),
            Duration::from_secs(10),
        );
        // The runtime runs on this thread while the test waits in another.
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let checker = {
            let shared = shared.clone();
            std::thread::spawn(move || {
                let mut stream = (0..300)
                    .find_map(|_| {
                        std::thread::sleep(Duration::from_millis(10));
                        std::net::TcpStream::connect(tcp).ok()
                    })
                    .expect("tcp server up");
                stream
                    .set_read_timeout(Some(Duration::from_secs(2)))
                    .unwrap();
                assert!(eventually(|| links(&shared, "tcp") == 1));
                let radio = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
                for seq in 0..10u8 {
                    let f = heartbeat(1, seq);
                    radio.send_to(&f, server).unwrap();
                    let mut got = vec![0u8; f.len()];
                    stream
                        .read_exact(&mut got)
                        .expect("frame on tcp within 2 s");
                    assert_eq!(got, f);
                    // Alone, with the writer idle again.
                    std::thread::sleep(Duration::from_millis(20));
                }
                done_tx.send(()).unwrap();
            })
        };
        local.block_on(&rt, async {
            while done_rx.try_recv().is_err() && !checker.is_finished() {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        });
        checker.join().unwrap();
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
        {
            let a = bind_std("127.0.0.1:0".parse().unwrap()).unwrap();
            let b = bind_std("127.0.0.1:0".parse().unwrap()).unwrap();
            let dest = UdpDest {
                fd: a.as_raw_fd(),
                addr: b.local_addr().unwrap(),
                connected: false,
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
                recv(&b, &mut batch);
                got.extend(batch.datagrams().map(|(d, from)| (d.to_vec(), from)));
            }
            assert_eq!(got[4].0, vec![4; 10]);
            assert_eq!(got[0].1, Some(a.local_addr().unwrap()));
            // Coalesced: frames for one peer share a datagram up to the limit, in order.
            let mut out = Outbox::new(25);
            for i in 0..5u8 {
                out.push(LinkId(0), dest, &[i; 10], (i, 1));
            }
            out.flush(|_, _| failed += 1);
            let mut got = Vec::new();
            while got.len() < 3 {
                recv(&b, &mut batch);
                got.extend(batch.datagrams().map(|(d, _)| d.to_vec()));
            }
            assert_eq!(got[0], [[0u8; 10], [1; 10]].concat());
            assert_eq!(got[2], vec![4; 10]);
        }
    }

    #[test]
    fn a_lone_read_takes_one_datagram_with_its_sender_and_leaves_the_rest() {
        let a = bind_std("127.0.0.1:0".parse().unwrap()).unwrap();
        let b = bind_std("127.0.0.1:0".parse().unwrap()).unwrap();
        let mut batch = RecvBatch::default();
        for i in 0..3u8 {
            a.send_to(&[i; 7], b.local_addr().unwrap()).unwrap();
        }
        recv(&b, &mut batch);
        let first = batch.datagrams().count();
        for i in 10..12u8 {
            a.send_to(&[i; 9], b.local_addr().unwrap()).unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
        // The batch filled before is not reported again: one datagram, the first waiting.
        assert_eq!(batch.recv_one(b.as_raw_fd()).unwrap(), 1);
        let got: Vec<_> = batch.datagrams().map(|(d, f)| (d.to_vec(), f)).collect();
        if first == 3 {
            assert_eq!(got, vec![(vec![10; 9], Some(a.local_addr().unwrap()))]);
        }
        assert_eq!(batch.recv_one(b.as_raw_fd()).unwrap(), 1);
        assert_eq!(batch.datagrams().next().unwrap().0.len(), 9);
        assert!(
            batch
                .recv_one(b.as_raw_fd())
                .is_err_and(|e| e.kind() == io::ErrorKind::WouldBlock)
        );
        assert_eq!(batch.datagrams().count(), 0);
        // A batch read after a lone one reports the batch, not the last lone datagram.
        a.send_to(&[1; 5], b.local_addr().unwrap()).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(batch.recv_one(b.as_raw_fd()).unwrap(), 1);
        assert_eq!(batch.datagrams().next().unwrap().0, [1; 5]);
        for i in 20..22u8 {
            a.send_to(&[i; 3], b.local_addr().unwrap()).unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
        recv(&b, &mut batch);
        let got: Vec<_> = batch.datagrams().map(|(d, _)| d.to_vec()).collect();
        assert_eq!(got, vec![vec![20; 3], vec![21; 3]]);
    }

    #[test]
    fn reads_are_lone_only_for_lone_datagrams_far_apart() {
        let t0 = Instant::now();
        assert!(
            !is_light(1, None, t0),
            "the first read says nothing of the load"
        );
        let after = Some(t0 + LIGHT_GAP);
        assert!(is_light(1, after, t0 + LIGHT_GAP));
        assert!(
            !is_light(1, after, t0 + LIGHT_GAP / 2),
            "close behind the last"
        );
        assert!(!is_light(2, after, t0 + LIGHT_GAP * 4), "two were waiting");
    }

    #[test]
    fn a_burst_after_a_light_load_is_forwarded_whole_and_in_order() {
        // Lone frames far apart switch the server to one-datagram reads; a burst behind them
        // must still all go through, in order, as the reads go back to batches.
        let (shared, server) = shell_with_server(Duration::from_secs(5));
        let station = station_behind(&shared);
        let radio = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut sent = Vec::new();
        for seq in 0..8u8 {
            let f = heartbeat(1, seq);
            radio.send_to(&f, server).unwrap();
            sent.extend_from_slice(&f);
            std::thread::sleep(Duration::from_millis(3));
        }
        for seq in 8..208u8 {
            let f = heartbeat(1, seq);
            radio.send_to(&f, server).unwrap();
            sent.extend_from_slice(&f);
        }
        // Frames of a batch for one station may share a datagram: compared as bytes.
        let mut buf = [0u8; 4096];
        let mut got = Vec::new();
        while got.len() < sent.len() {
            let n = station
                .recv(&mut buf)
                .expect("every frame forwarded within 2 s");
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, sent);
    }
}
