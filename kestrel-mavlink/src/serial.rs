//! The serial link of both programs (feature `serial`): a device opened raw and non-blocking
//! with the baud set, driven by tokio's `AsyncFd` (no extra thread, no extra crate), and
//! [`Reopener`], which opens the path again when the device comes back (a `/dev/serial/by-id`
//! link reappears when the radio is plugged back in).
//!
//! A vanished device shows up as a read or write error (EIO, or a read of 0 bytes: end of
//! file); the caller then drops the port and asks the [`Reopener`] for the next one.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::task::{Context, Poll, ready};
use std::time::Duration;

use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// The termios speed of `baud`, one of [`crate::endpoint::SERIAL_BAUDS`].
fn speed(baud: u32) -> io::Result<libc::speed_t> {
    Ok(match baud {
        1200 => libc::B1200,
        2400 => libc::B2400,
        4800 => libc::B4800,
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115200 => libc::B115200,
        230400 => libc::B230400,
        460800 => libc::B460800,
        500000 => libc::B500000,
        576000 => libc::B576000,
        921600 => libc::B921600,
        1000000 => libc::B1000000,
        1152000 => libc::B1152000,
        1500000 => libc::B1500000,
        2000000 => libc::B2000000,
        2500000 => libc::B2500000,
        3000000 => libc::B3000000,
        3500000 => libc::B3500000,
        4000000 => libc::B4000000,
        _ => {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("unsupported baud rate {baud}"),
            ));
        }
    })
}

fn check(r: libc::c_int) -> io::Result<libc::c_int> {
    if r < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(r)
    }
}

/// An open serial port.
pub struct SerialPort {
    fd: AsyncFd<OwnedFd>,
}

impl std::fmt::Debug for SerialPort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SerialPort(fd {})", self.fd.as_raw_fd())
    }
}

impl SerialPort {
    /// Opens `path` raw (8N1, no echo, no line editing, no flow control) at `baud`. Must be
    /// called inside a tokio runtime (the port registers with its reactor).
    pub fn open(path: &Path, baud: u32) -> io::Result<SerialPort> {
        let speed = speed(baud)?;
        let cpath = std::ffi::CString::new(path.as_os_str().as_bytes())
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        // SAFETY: cpath is NUL-terminated; the fd returned is owned below.
        let raw = check(unsafe {
            libc::open(
                cpath.as_ptr(),
                libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC,
            )
        })?;
        // SAFETY: raw was just opened and nothing else owns it.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: termios is plain data; tcgetattr fills it for an open tty.
        let mut tio: libc::termios = unsafe { std::mem::zeroed() };
        check(unsafe { libc::tcgetattr(fd.as_raw_fd(), &mut tio) })?;
        // SAFETY: tio is a valid termios.
        unsafe {
            libc::cfmakeraw(&mut tio);
            check(libc::cfsetspeed(&mut tio, speed))?;
        }
        tio.c_cflag |= libc::CLOCAL | libc::CREAD;
        tio.c_cflag &= !libc::CRTSCTS;
        // SAFETY: fd is an open tty and tio a valid termios.
        check(unsafe { libc::tcsetattr(fd.as_raw_fd(), libc::TCSANOW, &tio) })?;
        // SAFETY: the OwnedFd moves into the AsyncFd and stays open for its whole life.
        let fd = unsafe { AsyncFd::register(fd) }?;
        Ok(SerialPort { fd })
    }
}

fn syscall_len(r: isize) -> io::Result<usize> {
    if r < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(r as usize)
    }
}

impl AsyncRead for SerialPort {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        loop {
            let mut guard = ready!(self.fd.poll_read_ready(cx))?;
            let unfilled = buf.initialize_unfilled();
            let r = guard.try_io(|fd| {
                // SAFETY: reading into an initialised buffer of the stated length.
                syscall_len(unsafe {
                    libc::read(fd.as_raw_fd(), unfilled.as_mut_ptr().cast(), unfilled.len())
                })
            });
            match r {
                Ok(Ok(0)) => {
                    // A tty never reports end of file while its device lives; 0 here means the
                    // other end is gone, which the caller must see as an error to reopen.
                    return Poll::Ready(Err(io::ErrorKind::UnexpectedEof.into()));
                }
                Ok(Ok(n)) => {
                    buf.advance(n);
                    return Poll::Ready(Ok(()));
                }
                Ok(Err(e)) => return Poll::Ready(Err(e)),
                Err(_would_block) => continue,
            }
        }
    }
}

impl AsyncWrite for SerialPort {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        loop {
            let mut guard = ready!(self.fd.poll_write_ready(cx))?;
            // SAFETY: writing from a live buffer of the stated length.
            match guard.try_io(|fd| {
                syscall_len(unsafe {
                    libc::write(fd.as_raw_fd(), data.as_ptr().cast(), data.len())
                })
            }) {
                Ok(r) => return Poll::Ready(r),
                Err(_would_block) => continue,
            }
        }
    }

    fn poll_flush(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

/// Opens one device path again and again: each [`Reopener::open`] waits until the device is
/// there (it may be unplugged) and says why it is not once per kind of failure, not at every
/// retry while the radio is out.
#[derive(Debug)]
pub struct Reopener {
    name: String,
    path: PathBuf,
    baud: u32,
    retry: Duration,
    said: Option<io::ErrorKind>,
}

impl Reopener {
    /// A reopener of `path` at `baud`, trying every `retry`; `name` labels its log lines.
    pub fn new(name: &str, path: &Path, baud: u32, retry: Duration) -> Reopener {
        Reopener {
            name: name.to_owned(),
            path: path.to_owned(),
            baud,
            retry,
            said: None,
        }
    }

    /// The device path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One try: the port, or None (the failure logged if it is a new kind).
    pub fn try_open(&mut self) -> Option<SerialPort> {
        match SerialPort::open(&self.path, self.baud) {
            Ok(port) => {
                tracing::info!(
                    "{}: opened {} at {} baud",
                    self.name,
                    self.path.display(),
                    self.baud
                );
                self.said = None;
                Some(port)
            }
            Err(e) => {
                if self.said != Some(e.kind()) {
                    tracing::warn!(
                        "{}: cannot open {}: {e}; retrying every {:?}",
                        self.name,
                        self.path.display(),
                        self.retry
                    );
                    self.said = Some(e.kind());
                }
                None
            }
        }
    }

    /// The port once the device opens, trying at once and then every `retry`;
    /// `between_tries` runs before each wait and ends the wait (None) by returning false.
    pub async fn open(&mut self, mut between_tries: impl FnMut() -> bool) -> Option<SerialPort> {
        loop {
            if let Some(port) = self.try_open() {
                return Some(port);
            }
            if !between_tries() {
                return None;
            }
            tokio::time::sleep(self.retry).await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    /// A pseudo-terminal: (master, the slave's path). The slave end is closed here, so the
    /// port opened on the path is the slave's only user.
    fn pty() -> (std::fs::File, PathBuf) {
        let (mut master, mut slave) = (0, 0);
        // SAFETY: openpty writes two fds; the name, termios and winsize arguments may be null.
        let r = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(r, 0, "openpty: {}", io::Error::last_os_error());
        // SAFETY: both fds were just opened and are owned here.
        let (master, slave) =
            unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        let path = std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd())).unwrap();
        drop(slave);
        (std::fs::File::from(master), path)
    }

    fn scratch() -> PathBuf {
        let dir = std::env::temp_dir().join(format!("kestrel-serial-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Points `link` (a by-id name) at `target`, as udev does when the radio is plugged in.
    fn plug(link: &Path, target: &Path) {
        let _ = std::fs::remove_file(link);
        std::os::unix::fs::symlink(target, link).unwrap();
    }

    async fn read_some(port: &mut SerialPort, want: usize) -> io::Result<Vec<u8>> {
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        while got.len() < want {
            let n = tokio::time::timeout(Duration::from_secs(5), port.read(&mut buf))
                .await
                .map_err(|_| io::Error::from(io::ErrorKind::TimedOut))??;
            got.extend_from_slice(&buf[..n]);
        }
        Ok(got)
    }

    fn master_read(master: &mut std::fs::File, want: usize) -> Vec<u8> {
        use std::io::Read;
        let mut got = vec![0u8; want];
        master.read_exact(&mut got).unwrap();
        got
    }

    #[tokio::test]
    async fn bytes_cross_a_pty_raw_both_ways() {
        use std::io::Write;
        let (mut master, path) = pty();
        let mut port = SerialPort::open(&path, 57600).unwrap();
        // Raw: every byte value arrives as sent (no echo, no CR/LF mapping, no ^C or ^D).
        let frame: Vec<u8> = (0..=255u8).collect();
        port.write_all(&frame).await.unwrap();
        assert_eq!(master_read(&mut master, frame.len()), frame);
        master.write_all(&frame).unwrap();
        assert_eq!(read_some(&mut port, frame.len()).await.unwrap(), frame);
        assert!(SerialPort::open(&path, 57601).is_err(), "an unknown baud");
    }

    #[tokio::test]
    async fn a_device_that_goes_away_is_an_error_and_reopened_when_it_returns() {
        use std::io::Write;
        let dir = scratch();
        let by_id = dir.join("usb-radio-if00");
        let (mut master, first) = pty();
        plug(&by_id, &first);
        let mut dev = Reopener::new("radio", &by_id, 57600, Duration::from_millis(20));
        let mut port = dev.open(|| true).await.expect("the device is there");
        master.write_all(b"one").unwrap();
        assert_eq!(read_some(&mut port, 3).await.unwrap(), b"one");

        // Unplugged: the port's next read fails at once instead of hanging.
        drop(master);
        let _ = std::fs::remove_file(&by_id);
        let e = read_some(&mut port, 1).await.unwrap_err();
        assert_ne!(e.kind(), io::ErrorKind::TimedOut, "{e}");
        drop(port);

        // While it is out, tries go on until told to stop.
        let mut tries = 0;
        assert!(
            dev.open(|| {
                tries += 1;
                tries < 3
            })
            .await
            .is_none()
        );
        assert_eq!(tries, 3);

        // Plugged back in (a new pty, perhaps under another device number; the by-id name is
        // the same): the reopener waits for it and the link carries bytes again.
        let (mut master, second) = pty();
        let plug_in = {
            let by_id = by_id.clone();
            tokio::spawn(async move {
                tokio::time::sleep(Duration::from_millis(100)).await;
                plug(&by_id, &second);
            })
        };
        let mut port = dev.open(|| true).await.expect("reopened");
        plug_in.await.unwrap();
        port.write_all(b"two").await.unwrap();
        assert_eq!(master_read(&mut master, 3), b"two");
        master.write_all(b"three").unwrap();
        assert_eq!(read_some(&mut port, 5).await.unwrap(), b"three");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
