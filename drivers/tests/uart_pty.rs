//! The UART path for real over a pseudo-terminal: the models' byte streams written to the
//! master, read through the driver's `Uart` on the slave and parsed.
//!
//! What this covers: the open, the termios2 call with an arbitrary rate (100 000 and 420 000
//! through `BOTHER`, 8E2 and 8N1 flags), raw mode (every byte value passes: 0x03 would be ^C
//! with ISIG, 0x0D would become 0x0A with ICRNL, 0x11/0x13 would be eaten by IXON), the read
//! timeout and the parsers on the bytes as `read` chunks them. What it does not: a pty has no
//! line, so the baud rate, parity, stop bits and inversion are stored and never applied; parity
//! errors, framing errors, overruns and the timing between frames are not exercised.
#![cfg(feature = "linux")]

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use kestrel_device_models::crsf as crsf_model;
use kestrel_device_models::gnss::GnssState;
use kestrel_device_models::sbus::SbusState;
use kestrel_device_models::ubx::UbxReceiver;
use kestrel_drivers::crsf::{CrsfFrame, CrsfParser};
use kestrel_drivers::sbus::{SbusFrame, SbusParser};
use kestrel_drivers::uart::{Pty, Uart, UartConfig};
use kestrel_drivers::ubx::{UbxMessage, UbxParser};

/// A pseudo-terminal: the master end as a file, the slave's fd (held so the pty stays up until
/// the driver has its own) and the slave's path.
fn pty() -> (File, OwnedFd, PathBuf) {
    let p = Pty::open().expect("openpty");
    (p.master, p.slave, p.path)
}

/// Reads from `uart` until `want` bytes arrived or 5 s passed.
fn read_n(uart: &mut Uart, want: usize) -> Vec<u8> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut got = Vec::new();
    let mut buf = [0u8; 256];
    while got.len() < want && Instant::now() < deadline {
        let n = uart.read(&mut buf).unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    got
}

/// SBUS frames that hold every byte a cooked tty would change.
fn awkward_sbus() -> Vec<SbusState> {
    let mut states = Vec::new();
    for b in [0x03u16, 0x0D, 0x11, 0x13, 0x7F, 0x0A, 0x1C, 0x04] {
        let mut s = SbusState::all(1000);
        // Channel 0's low 8 bits are byte 1 of the frame.
        s.raw[0] = 0x400 | b;
        s.raw[5] = 0x7FF;
        s.ch17 = b % 2 == 1;
        states.push(s);
    }
    states
}

#[test]
fn sbus_frames_pass_a_raw_100000_baud_8e2_uart_unchanged() {
    let (mut master, _slave, slave) = pty();
    let mut uart = Uart::open(&slave, UartConfig::SBUS).unwrap();
    let states = awkward_sbus();
    let bytes: Vec<u8> = states.iter().flat_map(|s| s.encode()).collect();
    for b in [0x03u8, 0x0D, 0x11, 0x13] {
        assert!(bytes.contains(&b), "the stream must hold 0x{b:02x}");
    }
    master.write_all(&bytes).unwrap();
    let got = read_n(&mut uart, bytes.len());
    assert_eq!(got, bytes);
    let mut parser = SbusParser::new();
    let mut frames: Vec<SbusFrame> = Vec::new();
    parser.feed(&got, |f| frames.push(f));
    let raws: Vec<[u16; 16]> = frames.iter().map(|f| f.raw).collect();
    assert_eq!(raws, states.iter().map(|s| s.raw).collect::<Vec<_>>());
    assert_eq!(parser.counters().bad_frames, 0);
}

#[test]
fn crsf_and_ubx_streams_pass_their_uarts_and_parse() {
    let (mut master, _slave, slave) = pty();
    let mut uart = Uart::open(&slave, UartConfig::CRSF).unwrap();
    let mut bytes = crsf_model::rc_channels(&[0x0D3; 16]);
    bytes.extend(crsf_model::rc_channels(&[992; 16]));
    master.write_all(&bytes).unwrap();
    let mut parser = CrsfParser::new();
    let mut frames = Vec::new();
    parser.feed(&read_n(&mut uart, bytes.len()), |f| frames.push(f));
    assert_eq!(
        frames,
        vec![
            CrsfFrame::RcChannels([0x0D3; 16]),
            CrsfFrame::RcChannels([992; 16])
        ]
    );
    drop(uart);

    let (mut master, _slave, slave) = pty();
    let mut uart = Uart::open(&slave, UartConfig::gps(115_200)).unwrap();
    let rx = UbxReceiver { tow_at_boot_ms: 0 };
    let mut state = GnssState::fixed_at(-33.8688, 151.2093, 58.0);
    let mut bytes = Vec::new();
    for i in 0..10 {
        state.time_us = i * 200_000;
        bytes.extend(rx.nav_pvt(&state));
    }
    master.write_all(&bytes).unwrap();
    let mut parser = UbxParser::new();
    let mut itows = Vec::new();
    parser.feed(&read_n(&mut uart, bytes.len()), |m| {
        if let UbxMessage::NavPvt(p) = m {
            itows.push(p.itow_ms);
        }
    });
    assert_eq!(itows, (0..10).map(|i| i * 200).collect::<Vec<_>>());
    assert_eq!(parser.counters().checksum_errors, 0);
}

#[test]
fn a_read_with_nothing_sent_returns_after_the_timeout_with_no_bytes() {
    let (_master, _slave, slave) = pty();
    let mut uart = Uart::open(&slave, UartConfig::SBUS).unwrap();
    let started = Instant::now();
    let mut buf = [0u8; 32];
    assert_eq!(uart.read(&mut buf).unwrap(), 0);
    // VTIME = 1: a tenth of a second, not forever.
    assert!(started.elapsed() < Duration::from_secs(2));
}

#[test]
fn a_polled_read_returns_at_once_with_what_the_tty_holds() {
    let (mut master, _slave, slave) = pty();
    let mut uart = Uart::open(&slave, UartConfig::SBUS.polled()).unwrap();
    let mut buf = [0u8; 64];
    // Nothing sent: 0 bytes, without the 0.1 s VTIME wait (ten reads well inside one).
    let started = Instant::now();
    for _ in 0..10 {
        assert_eq!(uart.read(&mut buf).unwrap(), 0);
    }
    assert!(started.elapsed() < Duration::from_millis(100));
    // Sent: the bytes, once the kernel has them.
    let frame = SbusState::all(1000).encode();
    master.write_all(&frame).unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut got = Vec::new();
    while got.len() < frame.len() && Instant::now() < deadline {
        let n = uart.read(&mut buf).unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, frame);
}

#[test]
fn a_device_that_is_not_there_is_an_error_naming_it() {
    let err = Uart::open(
        std::path::Path::new("/dev/ttyKESTREL-absent"),
        UartConfig::SBUS,
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .starts_with("UART /dev/ttyKESTREL-absent: open:"),
        "{err}"
    );
    // A file that is no tty: the termios call fails, named.
    let f = tempfile::NamedTempFile::new().unwrap();
    let err = Uart::open(f.path(), UartConfig::CRSF).unwrap_err();
    assert!(err.to_string().contains(": TCGETS2:"), "{err}");
}
