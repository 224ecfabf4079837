//! The CRSF driver on the receiver model's byte stream and on captures constructed from the
//! protocol description: channels and link statistics, CRC and length errors counted, resync;
//! pilot input lost on a silent stream and on uplink link quality 0. The round-trip and fuzz
//! properties are in `uart_fuzz.rs`.

use kestrel_device_models::crsf::{self as model, LinkState};
use kestrel_drivers::crsf::{
    CrsfFrame, CrsfParser, CrsfReceiver, LinkStatistics, crc8_dvb_s2, crsf_raw_to_us,
};
use kestrel_drivers::sbus::LostReason;

const TIMEOUT_US: u64 = 500_000;

fn parse_all(bytes: &[u8]) -> (Vec<CrsfFrame>, CrsfParser) {
    let mut p = CrsfParser::new();
    (p.feed_vec(bytes), p)
}

/// Not recordings from a receiver (none was at hand): frames laid out by hand from the protocol
/// description with Python's integer packing and a bitwise CRC-8/DVB-S2. Channels 992, 992,
/// 172, 992, 1811, 172, then 992 (sticks centred, throttle low, two switches at the ends).
const CAPTURE_RC: [u8; 26] = [
    0xc8, 0x18, 0x16, 0xe0, 0x03, 0x1f, 0x2b, 0xc0, 0x37, 0x71, 0x56, 0x80, 0x0f, 0x7c, 0xe0, 0x03,
    0x1f, 0xf8, 0xc0, 0x07, 0x3e, 0xf0, 0x81, 0x0f, 0x7c, 0xf6,
];
/// LINK_STATISTICS: RSSI −60 / −72 dBm, LQ 100 %, SNR 9 dB, antenna 0, RF mode 4, power 3,
/// downlink −55 dBm, 98 %, −3 dB.
const CAPTURE_LINK: [u8; 14] = [
    0xc8, 0x0c, 0x14, 0x3c, 0x48, 0x64, 0x09, 0x00, 0x04, 0x03, 0x37, 0x62, 0xfd, 0xf1,
];

fn link(lq: u8) -> LinkState {
    LinkState {
        rssi_ant1_dbm: -60,
        rssi_ant2_dbm: -72,
        link_quality: lq,
        snr_db: 9,
        active_antenna: 0,
        rf_mode: 4,
        tx_power: 3,
        downlink_rssi_dbm: -55,
        downlink_link_quality: 98,
        downlink_snr_db: -3,
    }
}

#[test]
fn the_crc_is_crc8_dvb_s2() {
    // The catalogue's check value of CRC-8/DVB-S2.
    assert_eq!(crc8_dvb_s2(b"123456789"), 0xBC);
    assert_eq!(model::crc8(b"123456789"), 0xBC);
}

#[test]
fn captures_built_from_the_spec_decode() {
    let mut stream = CAPTURE_RC.to_vec();
    stream.extend(CAPTURE_LINK);
    let (frames, p) = parse_all(&stream);
    let mut want = [992u16; 16];
    want[2] = 172;
    want[4] = 1811;
    want[5] = 172;
    assert_eq!(frames[0], CrsfFrame::RcChannels(want));
    assert_eq!(
        frames[1],
        CrsfFrame::LinkStatistics(LinkStatistics {
            uplink_rssi_ant1_dbm: -60,
            uplink_rssi_ant2_dbm: -72,
            uplink_link_quality: 100,
            uplink_snr_db: 9,
            active_antenna: 0,
            rf_mode: 4,
            uplink_tx_power: 3,
            downlink_rssi_dbm: -55,
            downlink_link_quality: 98,
            downlink_snr_db: -3,
        })
    );
    assert_eq!(p.counters().frames, 2);
    // The model writes the same bytes from the same values.
    assert_eq!(model::rc_channels(&want), CAPTURE_RC);
    assert_eq!(model::link_statistics(&link(100)), CAPTURE_LINK);
}

#[test]
fn channels_scale_to_microseconds_as_ardupilot_does() {
    // AP_RCProtocol_CRSF: TICKS_TO_US(x) = (x - 992) * 5 / 8 + 1500, as raw * 5 / 8 + 880.
    assert_eq!(crsf_raw_to_us(172), 987);
    assert_eq!(crsf_raw_to_us(992), 1500);
    assert_eq!(crsf_raw_to_us(1811), 2011);
    for us in 880..=2159u16 {
        assert_eq!(crsf_raw_to_us(model::us_to_raw(us)), us, "{us} µs");
    }
}

#[test]
fn crc_failures_and_bad_lengths_are_counted_and_the_next_frame_found() {
    let good = model::rc_channels(&[992; 16]);
    let mut bad_crc = good.clone();
    *bad_crc.last_mut().unwrap() ^= 0x01;
    let mut stream = vec![0x00, 0x13, 0x37]; // noise: no address byte
    stream.extend_from_slice(&[0xC8, 0x00]); // length 0: below the minimum of 2
    stream.extend_from_slice(&[0xC8, 0x3F]); // length 63: past a 64-byte frame
    stream.extend_from_slice(&bad_crc);
    stream.extend_from_slice(&good);
    stream.extend_from_slice(&good);
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames, vec![CrsfFrame::RcChannels([992; 16]); 2]);
    let c = p.counters();
    assert_eq!(c.frames, 2);
    assert!(c.crc_errors >= 1, "{c:?}");
    assert!(c.length_errors >= 2, "{c:?}");
    assert!(c.skipped_bytes >= 3, "{c:?}");
}

#[test]
fn a_frame_starting_inside_a_rejected_window_is_still_found() {
    // A stray transmitter address and a length of 4 swallow the next frame's first bytes: the
    // window fails its CRC, and only one byte may go, or that frame is lost too.
    let good = model::rc_channels(&[1500; 16]);
    let mut stream = vec![0xEE, 0x04];
    stream.extend_from_slice(&good);
    let (frames, p) = parse_all(&stream);
    assert_eq!(frames, vec![CrsfFrame::RcChannels([1500; 16])]);
    assert_eq!(p.counters().crc_errors, 1);
}

#[test]
fn a_known_type_with_the_wrong_payload_size_is_refused_even_with_a_good_crc() {
    let short = model::frame(0x16, &[0u8; 20]);
    let (frames, p) = parse_all(&short);
    assert!(frames.is_empty());
    assert_eq!(p.counters().length_errors, 1);
    // Other types pass over, counted as frames (telemetry, device pings).
    let (frames, _) = parse_all(&model::frame(0x29, &[1, 2, 3]));
    assert_eq!(frames, vec![CrsfFrame::Other { frame_type: 0x29 }]);
}

#[test]
fn a_silent_stream_is_pilot_input_lost_after_the_timeout() {
    let mut rx = CrsfReceiver::new(TIMEOUT_US);
    assert_eq!(
        rx.pilot_input(0).unwrap_err().reason,
        LostReason::NeverReceived
    );
    rx.feed(10_000, &model::rc_channels(&[992; 16]));
    assert_eq!(rx.pilot_input(10_000).unwrap().us[0], 1500);
    // Link statistics alone do not keep the pilot input alive: ELRS in failsafe stops the
    // channels but may go on with statistics.
    rx.feed(400_000, &model::link_statistics(&link(80)));
    let lost = rx.pilot_input(10_001 + TIMEOUT_US).unwrap_err();
    assert!(matches!(lost.reason, LostReason::Timeout { .. }));
    assert!(lost.to_string().starts_with("CRSF: pilot input lost"));
    assert_eq!(rx.link_statistics().unwrap().uplink_link_quality, 80);
}

#[test]
fn uplink_link_quality_zero_is_pilot_input_lost_even_with_channels() {
    let mut rx = CrsfReceiver::new(TIMEOUT_US);
    rx.feed(0, &model::rc_channels(&[992; 16]));
    rx.feed(4_000, &model::link_statistics(&link(0)));
    assert_eq!(
        rx.pilot_input(4_000).unwrap_err().reason,
        LostReason::ReceiverFailsafe
    );
    // A Crossfire receiver goes on sending its failsafe channels: still lost.
    rx.feed(8_000, &model::rc_channels(&[992; 16]));
    assert!(rx.pilot_input(8_000).is_err());
    // The link comes back.
    rx.feed(12_000, &model::link_statistics(&link(100)));
    rx.feed(16_000, &model::rc_channels(&[1200; 16]));
    assert_eq!(rx.pilot_input(16_000).unwrap().us[0], crsf_raw_to_us(1200));
}
