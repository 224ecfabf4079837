//! The UART devices' byte streams: [`StreamParser`], the bounded window and scan loop the SBUS
//! and CRSF parsers share (UBX uses the `ublox` crate's parser), and (feature `linux`)
//! [`Uart`], the device opened raw.
//!
//! A parser holds at most one frame: each byte goes into a window of the protocol's largest
//! frame, and the protocol's [`Scanner`] consumes from the front what it can decide (a byte
//! that starts no frame, a window that is no frame, dropped one byte at a time so a frame
//! starting inside it is still found, or a whole frame). Memory is bounded whatever comes in.
//!
//! [`Uart`] is a `std::io::Read` / `Write` over the tty whose reads wait at most `VTIME`: a
//! short timeout for a reader thread, or none (`read_timeout_ds: 0`, what the board polls
//! each loop, on hardware and over hw-sim's pseudo-terminals). `kestrel_mavlink::serial` is not
//! reused: it is built on tokio's `AsyncFd` and knows only the standard bauds, while SBUS
//! (100 000) and CRSF (420 000) need arbitrary rates, set here with `termios2` / `BOTHER`, and
//! SBUS needs even parity and two stop bits. Inversion is not a termios setting: SBUS needs a
//! hardware inverter on the RX line (or a UART whose device tree enables RX inversion).

#[cfg(feature = "linux")]
pub use tty::{Parity, Pty, Uart, UartConfig, UartError};

/// The bytes a streaming parser holds, never more than its protocol's largest frame.
#[derive(Clone, Debug)]
pub struct Window {
    buf: Vec<u8>,
    cap: usize,
}

impl Window {
    fn new(cap: usize) -> Window {
        Window {
            buf: Vec::with_capacity(cap),
            cap,
        }
    }

    /// The bytes held, oldest first.
    pub fn bytes(&self) -> &[u8] {
        &self.buf
    }

    /// Drops the `n` oldest bytes.
    pub fn drop_front(&mut self, n: usize) {
        self.buf.drain(..n);
    }

    /// Drops everything.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    fn push(&mut self, b: u8) {
        // A scanner consumes a full window; this only guards the bound if one did not.
        if self.buf.len() == self.cap {
            self.buf.remove(0);
        }
        self.buf.push(b);
    }
}

/// One protocol's framing rules for [`StreamParser`].
pub trait Scanner {
    /// What a frame decodes to.
    type Frame;
    /// What the scanner counts.
    type Counters: Copy;
    /// The largest frame, bytes: the window's size.
    const MAX_FRAME: usize;
    /// Consumes from the front of `window` what can be decided and returns the next frame, or
    /// `None` when more bytes are needed. Must consume a full window.
    fn scan(&mut self, window: &mut Window) -> Option<Self::Frame>;
    /// The counts so far.
    fn counters(&self) -> Self::Counters;
}

/// A streaming parser: bytes in, frames out, at most one frame buffered.
#[derive(Clone, Debug)]
pub struct StreamParser<S> {
    window: Window,
    scanner: S,
}

impl<S: Scanner + Default> Default for StreamParser<S> {
    fn default() -> Self {
        StreamParser::new()
    }
}

impl<S: Scanner + Default> StreamParser<S> {
    /// An empty parser.
    pub fn new() -> StreamParser<S> {
        StreamParser {
            window: Window::new(S::MAX_FRAME),
            scanner: S::default(),
        }
    }
}

impl<S: Scanner> StreamParser<S> {
    /// What the parser has seen so far.
    pub fn counters(&self) -> S::Counters {
        self.scanner.counters()
    }

    /// Feeds bytes; `on_frame` gets every frame they complete, in order.
    pub fn feed(&mut self, bytes: &[u8], mut on_frame: impl FnMut(S::Frame)) {
        for &b in bytes {
            self.window.push(b);
            while let Some(frame) = self.scanner.scan(&mut self.window) {
                on_frame(frame);
            }
        }
    }

    /// Feeds bytes and returns the frames they complete.
    pub fn feed_vec(&mut self, bytes: &[u8]) -> Vec<S::Frame> {
        let mut out = Vec::new();
        self.feed(bytes, |f| out.push(f));
        out
    }

    /// Bytes held waiting for the rest of a frame (never more than `S::MAX_FRAME`).
    pub fn buffered(&self) -> usize {
        self.window.bytes().len()
    }
}

/// The raw UART (feature `linux`).
#[cfg(feature = "linux")]
mod tty {
    use std::fs::{File, OpenOptions};
    use std::io::{self, Read, Write};
    use std::os::fd::AsRawFd;
    use std::os::unix::fs::OpenOptionsExt;
    use std::path::{Path, PathBuf};

    use thiserror::Error;

    /// Parity.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub enum Parity {
        /// No parity bit.
        None,
        /// Even parity.
        Even,
    }

    /// How a UART is framed.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub struct UartConfig {
        /// Baud rate (any rate: set through `BOTHER`).
        pub baud: u32,
        /// Parity.
        pub parity: Parity,
        /// Stop bits, 1 or 2.
        pub stop_bits: u8,
        /// How long a read waits for the first byte, tenths of a second (termios `VTIME`,
        /// 0..=255). 0 is a polled read: it returns at once with what the tty holds (0 bytes if
        /// none), so the flight loop reads its UARTs in line without a thread.
        pub read_timeout_ds: u8,
    }

    impl UartConfig {
        /// SBUS: 100 000 baud 8E2.
        pub const SBUS: UartConfig = UartConfig {
            baud: crate::sbus::SBUS_BAUD,
            parity: Parity::Even,
            stop_bits: 2,
            read_timeout_ds: 1,
        };
        /// CRSF: 420 000 baud 8N1.
        pub const CRSF: UartConfig = UartConfig {
            baud: crate::crsf::CRSF_BAUD,
            parity: Parity::None,
            stop_bits: 1,
            read_timeout_ds: 1,
        };

        /// The same line with polled reads (`read_timeout_ds` 0): a read never waits.
        pub fn polled(self) -> UartConfig {
            UartConfig {
                read_timeout_ds: 0,
                ..self
            }
        }

        /// A u-blox GPS at `baud` 8N1.
        pub fn gps(baud: u32) -> UartConfig {
            UartConfig {
                baud,
                parity: Parity::None,
                stop_bits: 1,
                read_timeout_ds: 1,
            }
        }
    }

    /// A UART that would not open or configure, naming the device.
    #[derive(Debug, Error)]
    #[error("UART {path}: {what}: {source}")]
    pub struct UartError {
        /// The device.
        pub path: PathBuf,
        /// The step that failed.
        pub what: &'static str,
        /// Why.
        pub source: io::Error,
    }

    /// A pseudo-terminal: what a UART is tested on (`tests/uart_pty.rs`) and what hw-sim's
    /// device models write to (`autopilot/src/hw_sim.rs`), the slave opened as a [`Uart`] by
    /// its path.
    #[derive(Debug)]
    pub struct Pty {
        /// The device's end.
        pub master: File,
        /// A descriptor of the slave held by the opener: it keeps the pty up until a [`Uart`]
        /// has its own, and its `FIONREAD` is the slave's input queue (the tty's, shared).
        pub slave: std::os::fd::OwnedFd,
        /// The slave's path (`/dev/pts/N`).
        pub path: PathBuf,
    }

    impl Pty {
        /// A new pseudo-terminal (`openpty`), both descriptors close-on-exec, the slave raw so
        /// that nothing is echoed or edited before a [`Uart`] configures it.
        pub fn open() -> io::Result<Pty> {
            use std::os::fd::{FromRawFd, OwnedFd};
            let (mut master, mut slave) = (-1, -1);
            // SAFETY: openpty writes two fds; the name, termios and winsize pointers may be
            // null.
            check(unsafe {
                libc::openpty(
                    &mut master,
                    &mut slave,
                    std::ptr::null_mut(),
                    std::ptr::null(),
                    std::ptr::null(),
                )
            })?;
            // SAFETY: both fds were just returned open and are owned here from now on.
            let (master, slave) =
                unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
            let (m, s) = (master.as_raw_fd(), slave.as_raw_fd());
            // SAFETY: fcntl and termios calls on fds open for the whole block; termios is
            // plain data the kernel fills.
            unsafe {
                let mut t: libc::termios = std::mem::zeroed();
                check(libc::tcgetattr(s, &mut t))?;
                libc::cfmakeraw(&mut t);
                check(libc::tcsetattr(s, libc::TCSANOW, &t))?;
                for fd in [m, s] {
                    check(libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC))?;
                }
            }
            let path = std::fs::read_link(format!("/proc/self/fd/{s}"))?;
            Ok(Pty {
                master: File::from(master),
                slave,
                path,
            })
        }
    }

    /// An open, configured UART.
    #[derive(Debug)]
    pub struct Uart {
        file: File,
        path: PathBuf,
    }

    fn check(r: libc::c_int) -> io::Result<()> {
        if r < 0 {
            Err(io::Error::last_os_error())
        } else {
            Ok(())
        }
    }

    impl Uart {
        /// Opens `path` raw (no echo, no line editing, no CR/LF translation, no flow control, no
        /// signals from ^C) with `config`, and checks that the driver took the settings.
        pub fn open(path: &Path, config: UartConfig) -> Result<Uart, UartError> {
            let fail = |what| {
                move |source| UartError {
                    path: path.to_path_buf(),
                    what,
                    source,
                }
            };
            if config.baud == 0 || !(1..=2).contains(&config.stop_bits) {
                return Err(fail("configuration")(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("{config:?}"),
                )));
            }
            let file = OpenOptions::new()
                .read(true)
                .write(true)
                // Non-blocking for the open only: a UART without carrier would block it until
                // CLOCAL is set below.
                .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
                .open(path)
                .map_err(fail("open"))?;
            let fd = file.as_raw_fd();
            // SAFETY: termios2 is plain data; fd is open for the whole block; the kernel writes
            // the struct on TCGETS2 and reads it on TCSETS2.
            unsafe {
                let mut t: libc::termios2 = std::mem::zeroed();
                check(libc::ioctl(fd, libc::TCGETS2, &mut t)).map_err(fail("TCGETS2"))?;
                t.c_iflag &= !(libc::IGNBRK
                    | libc::BRKINT
                    | libc::PARMRK
                    | libc::ISTRIP
                    | libc::INLCR
                    | libc::IGNCR
                    | libc::ICRNL
                    | libc::IXON
                    | libc::IXOFF
                    | libc::IXANY
                    | libc::INPCK);
                t.c_oflag &= !libc::OPOST;
                t.c_lflag &=
                    !(libc::ECHO | libc::ECHONL | libc::ICANON | libc::ISIG | libc::IEXTEN);
                t.c_cflag &= !(libc::CSIZE
                    | libc::PARENB
                    | libc::PARODD
                    | libc::CSTOPB
                    | libc::CRTSCTS
                    | libc::CBAUD);
                t.c_cflag |= libc::CS8 | libc::CREAD | libc::CLOCAL | libc::BOTHER;
                if config.parity == Parity::Even {
                    // Check parity and drop bytes that fail it: a corrupted SBUS byte is better
                    // lost (the frame is then refused) than passed on.
                    t.c_cflag |= libc::PARENB;
                    t.c_iflag |= libc::INPCK | libc::IGNPAR;
                }
                if config.stop_bits == 2 {
                    t.c_cflag |= libc::CSTOPB;
                }
                t.c_ispeed = config.baud;
                t.c_ospeed = config.baud;
                t.c_cc[libc::VMIN] = 0;
                t.c_cc[libc::VTIME] = config.read_timeout_ds;
                check(libc::ioctl(fd, libc::TCSETS2, &t)).map_err(fail("TCSETS2"))?;
                let mut back: libc::termios2 = std::mem::zeroed();
                check(libc::ioctl(fd, libc::TCGETS2, &mut back)).map_err(fail("TCGETS2"))?;
                if back.c_lflag & (libc::ICANON | libc::ECHO | libc::ISIG) != 0
                    || back.c_iflag & (libc::ICRNL | libc::IXON) != 0
                {
                    return Err(fail("raw mode")(io::Error::other(
                        "the driver kept line editing on",
                    )));
                }
                // A real UART reports the rate it could make; a pseudo-terminal keeps what it was
                // given. A rate off by more than 2 % would garble every frame.
                let got = u64::from(back.c_ispeed);
                let want = u64::from(config.baud);
                if got.abs_diff(want) * 50 > want {
                    return Err(fail("baud")(io::Error::other(format!(
                        "asked for {want} baud, the driver set {got}"
                    ))));
                }
                check(libc::tcflush(fd, libc::TCIFLUSH)).map_err(fail("flush"))?;
                // Exclusive: a second opener (a login getty left on the port) would take bytes.
                check(libc::ioctl(fd, libc::TIOCEXCL)).map_err(fail("TIOCEXCL"))?;
                // Blocking reads from here on, bounded by VTIME (none at all with VTIME 0).
                let flags = libc::fcntl(fd, libc::F_GETFL);
                check(flags).map_err(fail("F_GETFL"))?;
                check(libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK))
                    .map_err(fail("F_SETFL"))?;
            }
            Ok(Uart {
                file,
                path: path.to_path_buf(),
            })
        }

        /// The device path.
        pub fn path(&self) -> &Path {
            &self.path
        }
    }

    impl Read for Uart {
        /// Up to `buf.len()` bytes; 0 when nothing arrived within the read timeout (not end of
        /// file: a UART has none).
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            self.file.read(buf)
        }
    }

    impl Write for Uart {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.file.write(buf)
        }

        fn flush(&mut self) -> io::Result<()> {
            // SAFETY: the fd is open; tcdrain only waits for the output queue.
            check(unsafe { libc::tcdrain(self.file.as_raw_fd()) })
        }
    }
}
