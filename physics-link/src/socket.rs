//! The one socket helper both ends of the link share: receive a datagram, polling briefly
//! before blocking. In lockstep each side waits on the other every frame; a blocking receive
//! pays a scheduler wake-up (several µs) twice per frame, which at `--speed max` costs more
//! than the physics and the controller together. Polling for a short window catches the reply
//! without that wake-up; past the window (a paced or silent peer) the receive blocks as usual.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// How long [`recv_from`] polls before it blocks: several round trips at full speed, and a
/// small share of a 400 Hz frame (2.5 ms) when the plant is paced to the wall clock.
pub const POLL_WINDOW: Duration = Duration::from_micros(60);

/// `socket.recv_from`, polling for up to `window` first, then blocking under the socket's
/// read timeout. The socket is left in blocking mode.
pub fn recv_from(
    socket: &UdpSocket,
    buf: &mut [u8],
    window: Duration,
) -> std::io::Result<(usize, SocketAddr)> {
    if !window.is_zero() {
        socket.set_nonblocking(true)?;
        let start = Instant::now();
        let polled = loop {
            match socket.recv_from(buf) {
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if start.elapsed() >= window {
                        break None;
                    }
                    // Let the peer (and our own other threads) run on a busy machine.
                    std::thread::yield_now();
                }
                other => break Some(other),
            }
        };
        socket.set_nonblocking(false)?;
        if let Some(r) = polled {
            return r;
        }
    }
    socket.recv_from(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_datagram_already_there_is_taken_and_a_silent_peer_times_out() {
        let a = UdpSocket::bind("127.0.0.1:0").unwrap();
        let b = UdpSocket::bind("127.0.0.1:0").unwrap();
        a.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        b.send_to(b"frame", a.local_addr().unwrap()).unwrap();
        let mut buf = [0u8; 16];
        let (n, from) = recv_from(&a, &mut buf, POLL_WINDOW).unwrap();
        assert_eq!((&buf[..n], from), (&b"frame"[..], b.local_addr().unwrap()));
        let e = recv_from(&a, &mut buf, POLL_WINDOW).unwrap_err();
        assert!(matches!(
            e.kind(),
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
        ));
        // Still blocking with its timeout afterwards.
        assert!(!a.read_timeout().unwrap().unwrap().is_zero());
    }
}
