//! The SBUS driver on the receiver model's byte stream and on a capture constructed from the
//! protocol description; pilot input lost on the failsafe flag and on a silent stream. The
//! round-trip and fuzz properties are in `uart_fuzz.rs`.

use kestrel_device_models::sbus::{SbusState, us_to_raw};
use kestrel_drivers::sbus::{
    LostReason, SBUS_FRAME_LEN, SbusFrame, SbusParser, SbusReceiver, sbus_raw_to_us,
};

const TIMEOUT_US: u64 = 500_000;

fn parse_all(bytes: &[u8]) -> (Vec<SbusFrame>, SbusParser) {
    let mut p = SbusParser::new();
    (p.feed_vec(bytes), p)
}

/// Not a recording from a receiver (none was at hand): a frame laid out by hand from the
/// protocol description with Python's integer packing, channels 172, 992, 1811, 992, then 200
/// to 1300 in steps of 100, ch17 on, the frame-lost flag set.
const CAPTURE: [u8; 25] = [
    0x0f, 0xac, 0x00, 0xdf, 0xc4, 0xc1, 0x87, 0x0c, 0x96, 0x40, 0x86, 0x3e, 0x58, 0xe2, 0x15, 0xc8,
    0x08, 0x87, 0x3e, 0x26, 0xc2, 0x92, 0xa2, 0x05, 0x00,
];

#[test]
fn a_capture_built_from_the_spec_decodes_to_its_channels_and_flags() {
    let (frames, p) = parse_all(&CAPTURE);
    assert_eq!(frames.len(), 1);
    let f = frames[0];
    let mut want = vec![172, 992, 1811, 992];
    want.extend((200..1400).step_by(100));
    assert_eq!(f.raw.to_vec(), want);
    assert!(f.ch17 && !f.ch18 && f.frame_lost && !f.failsafe);
    assert_eq!(p.counters().frames, 1);
    assert_eq!(p.counters().bad_frames, 0);
}

#[test]
fn channels_scale_to_microseconds_as_ardupilot_does() {
    // AP_RCProtocol_SBUS: raw 200..1800 is 1000..2000 µs, offset 875, integer arithmetic.
    assert_eq!(sbus_raw_to_us(200), 1000);
    assert_eq!(sbus_raw_to_us(1800), 2000);
    assert_eq!(sbus_raw_to_us(1000), 1500);
    assert_eq!(sbus_raw_to_us(0), 875);
    assert_eq!(sbus_raw_to_us(2047), 2154);
    assert_eq!(sbus_raw_to_us(172), 982);
    assert_eq!(sbus_raw_to_us(1811), 2006);
    let (frames, _) = parse_all(&CAPTURE);
    let us = frames[0].channels_us();
    assert_eq!(us.count, 18);
    assert_eq!(&us.us[..4], &[982, 1495, 2006, 1495]);
    // The digital channels as ArduPilot reports them.
    assert_eq!((us.us[16], us.us[17]), (1998, 998));
}

#[test]
fn the_model_inverts_the_scaling_for_every_stick_position() {
    for us in 875..=2154u16 {
        assert_eq!(sbus_raw_to_us(us_to_raw(us)), us, "{us} µs");
    }
}

#[test]
fn garbage_and_a_truncated_frame_before_good_frames_are_skipped_and_counted() {
    let good = SbusState::all(1000).encode();
    let mut stream = vec![0x00, 0xFF, 0x0F, 0x12, 0x0F]; // noise holding two false headers
    stream.extend_from_slice(&good[..10]); // a frame cut short by a reconnect
    for _ in 0..3 {
        stream.extend_from_slice(&good);
    }
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames.len(), 3);
    assert!(frames.iter().all(|f| f.raw == [1000; 16]));
    let c = p.counters();
    assert_eq!(c.frames, 3);
    assert!(c.bad_frames >= 1, "{c:?}");
    assert!(c.skipped_bytes >= 1, "{c:?}");
}

#[test]
fn a_wrong_footer_or_set_unused_flag_bits_refuse_the_frame() {
    let mut bad_footer = SbusState::all(1000).encode();
    bad_footer[24] = 0x04; // an SBUS2 telemetry slot: not a plain SBUS frame
    let mut bad_flags = SbusState::all(1000).encode();
    bad_flags[23] |= 0x40;
    for bad in [bad_footer, bad_flags] {
        let (frames, p) = parse_all(&bad);
        assert!(frames.is_empty());
        assert_eq!(p.counters().bad_frames, 1);
    }
}

#[test]
fn the_failsafe_flag_is_pilot_input_lost_at_once_and_a_good_frame_recovers() {
    let mut rx = SbusReceiver::new(TIMEOUT_US);
    assert_eq!(
        rx.pilot_input(0).unwrap_err().reason,
        LostReason::NeverReceived
    );
    rx.feed(1_000, &SbusState::all(1000).encode());
    assert_eq!(rx.pilot_input(1_000).unwrap().us[0], 1500);
    let mut fs = SbusState::all(1000);
    fs.failsafe = true;
    rx.feed(15_000, &fs.encode());
    let lost = rx.pilot_input(15_000).unwrap_err();
    assert_eq!(lost.reason, LostReason::ReceiverFailsafe);
    assert_eq!(
        lost.to_string(),
        "SBUS: pilot input lost: the receiver reports failsafe"
    );
    rx.feed(29_000, &SbusState::all(1200).encode());
    assert_eq!(rx.pilot_input(29_000).unwrap().us[0], sbus_raw_to_us(1200));
}

#[test]
fn frame_lost_alone_is_not_failsafe_but_a_throttle_at_the_bottom_of_the_range_is() {
    let mut rx = SbusReceiver::new(TIMEOUT_US);
    let mut lost_frame = SbusState::all(1000);
    lost_frame.frame_lost = true;
    rx.feed(0, &lost_frame.encode());
    assert!(rx.pilot_input(0).is_ok());
    // ArduPilot: a first-four channel at 875 µs (raw 0) is no stick position.
    let mut zero = SbusState::all(1000);
    zero.raw[2] = 0;
    rx.feed(7_000, &zero.encode());
    assert_eq!(
        rx.pilot_input(7_000).unwrap_err().reason,
        LostReason::ReceiverFailsafe
    );
}

#[test]
fn a_stream_that_stops_is_pilot_input_lost_after_the_timeout() {
    let mut rx = SbusReceiver::new(TIMEOUT_US);
    rx.feed(100_000, &SbusState::all(1000).encode());
    assert!(rx.pilot_input(100_000 + TIMEOUT_US).is_ok());
    let lost = rx.pilot_input(100_001 + TIMEOUT_US).unwrap_err();
    assert_eq!(
        lost.reason,
        LostReason::Timeout {
            silent_us: TIMEOUT_US + 1
        }
    );
    // Garbage is no frame: it does not keep the input alive.
    rx.feed(700_000, &[0x0F; 60]);
    assert!(rx.pilot_input(700_000).is_err());
}

#[test]
fn the_parser_holds_at_most_one_frame_whatever_comes_in() {
    let mut p = SbusParser::new();
    let mut most = 0;
    for _ in 0..100 {
        p.feed(&CAPTURE[..24], |_| {});
        most = most.max(p.buffered());
    }
    assert!(most <= SBUS_FRAME_LEN, "{most} bytes held");
}
