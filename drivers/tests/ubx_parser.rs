//! The UBX driver on the receiver model's NAV-PVT stream (from a physical state), on frames
//! built from the protocol description, and the configuration it sends. The round-trip and
//! fuzz properties are in `uart_fuzz.rs`.

use kestrel_device_models::gnss::{GnssFix, GnssState};
use kestrel_device_models::ubx::{UbxReceiver, ubx_frame};
use kestrel_drivers::ubx::{
    ConfigAcks, FixType, NavPvt, UbxError, UbxMessage, UbxParser, config_frames, frame,
};

fn parse_all(bytes: &[u8]) -> (Vec<UbxMessage>, UbxParser) {
    let mut p = UbxParser::new();
    (p.feed_vec(bytes), p)
}

fn pvts(messages: &[UbxMessage]) -> Vec<NavPvt> {
    messages
        .iter()
        .filter_map(|m| match m {
            UbxMessage::NavPvt(p) => Some(*p),
            _ => None,
        })
        .collect()
}

fn flying() -> GnssState {
    GnssState {
        time_us: 12_345_678,
        latitude_deg: 47.397_742_1,
        longitude_deg: 8.545_594_3,
        altitude_msl_m: 488.123,
        geoid_separation_m: 47.5,
        velocity_ned_mps: [3.25, -1.5, -0.75],
        fix: GnssFix::Fix3D,
        satellites: 14,
        h_acc_m: 0.9,
        v_acc_m: 1.6,
        s_acc_mps: 0.21,
        pdop: 1.23,
    }
}

const RX: UbxReceiver = UbxReceiver {
    tow_at_boot_ms: 302_400_000,
};

#[test]
fn nav_pvt_from_the_model_decodes_to_the_state_in_si_units() {
    let (messages, p) = parse_all(&RX.nav_pvt(&flying()));
    let pvt = pvts(&messages)[0];
    assert_eq!(pvt.itow_ms, 302_400_000 + 12_345);
    assert_eq!(pvt.fix, FixType::Fix3D);
    assert!(pvt.fix_ok && pvt.is_3d_fix());
    assert_eq!(pvt.num_sv, 14);
    // Wire resolution: 1e-7 deg, 1 mm, 1 mm/s.
    assert!((pvt.latitude_deg - 47.397_742_1).abs() < 1e-7);
    assert!((pvt.longitude_deg - 8.545_594_3).abs() < 1e-7);
    assert!((pvt.height_msl_m - 488.123).abs() < 1e-3);
    assert!((pvt.height_ellipsoid_m - 535.623).abs() < 1e-3);
    for (got, want) in pvt.velocity_ned_mps.iter().zip([3.25, -1.5, -0.75]) {
        assert!((got - want).abs() < 1e-3, "{got} vs {want}");
    }
    assert!((pvt.h_acc_m - 0.9).abs() < 1e-3 && (pvt.v_acc_m - 1.6).abs() < 1e-3);
    assert!((pvt.s_acc_mps - 0.21).abs() < 1e-3 && (pvt.pdop - 1.23).abs() < 1e-9);
    assert_eq!(p.counters().frames, 1);
}

#[test]
fn a_frame_built_from_the_spec_decodes() {
    // Not a recording from a receiver: a NAV-PVT payload laid out by hand at the offsets of the
    // u-blox protocol description, framed by the driver's own writer.
    let mut payload = [0u8; 92];
    payload[0..4].copy_from_slice(&1000u32.to_le_bytes()); // iTOW
    payload[20] = 2; // 2D fix
    payload[21] = 0x00; // gnssFixOK clear
    payload[23] = 5; // numSV
    payload[24..28].copy_from_slice(&(-1_225_000_000i32).to_le_bytes()); // lon −122.5°
    payload[28..32].copy_from_slice(&(377_000_000i32).to_le_bytes()); // lat 37.7°
    payload[36..40].copy_from_slice(&(-12_000i32).to_le_bytes()); // hMSL −12 m
    payload[56..60].copy_from_slice(&(250i32).to_le_bytes()); // velD 0.25 m/s
    let (messages, _) = parse_all(&frame(0x01, 0x07, &payload));
    let pvt = pvts(&messages)[0];
    assert_eq!(
        (pvt.itow_ms, pvt.fix, pvt.num_sv),
        (1000, FixType::Fix2D, 5)
    );
    assert!(!pvt.fix_ok && !pvt.is_3d_fix());
    assert!((pvt.longitude_deg + 122.5).abs() < 1e-9 && (pvt.latitude_deg - 37.7).abs() < 1e-9);
    assert!((pvt.height_msl_m + 12.0).abs() < 1e-9);
    assert!((pvt.velocity_ned_mps[2] - 0.25).abs() < 1e-9);
    // The model's frame writer and the driver's agree byte for byte.
    assert_eq!(ubx_frame(0x01, 0x07, &payload), frame(0x01, 0x07, &payload));
}

#[test]
fn checksum_failures_out_of_range_fields_and_noise_are_counted_and_skipped() {
    let good = RX.nav_pvt(&flying());
    let mut bad_ck = good.clone();
    bad_ck[40] ^= 0x10;
    let mut bad_fix = RX.nav_pvt_payload(&flying());
    bad_fix[20] = 9; // no such fix type
    let mut bad_lat = RX.nav_pvt_payload(&flying());
    bad_lat[28..32].copy_from_slice(&(950_000_000i32).to_le_bytes()); // 95°
    let mut stream =
        b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n".to_vec();
    stream.extend_from_slice(&bad_ck);
    stream.extend(frame(0x01, 0x07, &bad_fix));
    stream.extend(frame(0x01, 0x07, &bad_lat));
    stream.extend_from_slice(&[0xB5, 0x62, 0x01, 0x07, 0xFF, 0xFF]); // 65535 bytes declared
    stream.extend(frame(0x0A, 0x04, &[0u8; 40])); // MON-VER: not used
    stream.extend_from_slice(&good);
    let (messages, p) = parse_all(&stream);
    assert_eq!(pvts(&messages).len(), 1);
    let c = p.counters();
    assert!(c.checksum_errors >= 1, "{c:?}");
    assert_eq!(c.invalid_frames, 2, "{c:?}");
    assert_eq!(c.ignored_frames, 1, "{c:?}");
}

#[test]
fn a_corrupted_length_does_not_swallow_the_frames_after_it() {
    // A sync pair with a long declared length: the parser waits for it, the checksum fails,
    // and the solutions that arrived meanwhile must still come out.
    for declared in [200u16, 900, 4000] {
        let mut stream = vec![0xB5, 0x62, 0x01, 0x07];
        stream.extend_from_slice(&declared.to_le_bytes());
        let mut state = flying();
        for i in 0..12 {
            state.time_us = i * 100_000;
            stream.extend(RX.nav_pvt(&state));
        }
        let (messages, p) = parse_all(&stream);
        assert_eq!(
            pvts(&messages).len(),
            12,
            "declared {declared}: {:?}",
            p.counters()
        );
    }
}

#[test]
fn the_configuration_is_the_documented_bytes() {
    let frames = config_frames(5).unwrap();
    // CFG-RATE 200 ms, navRate 1, GPS time: the widely published 5 Hz command.
    assert_eq!(
        frames[1],
        [
            0xB5, 0x62, 0x06, 0x08, 0x06, 0x00, 0xC8, 0x00, 0x01, 0x00, 0x01, 0x00, 0xDE, 0x6A
        ]
    );
    // CFG-MSG NAV-PVT at 1 per solution on the current port.
    assert_eq!(
        frames[2],
        [
            0xB5, 0x62, 0x06, 0x01, 0x03, 0x00, 0x01, 0x07, 0x01, 0x13, 0x51
        ]
    );
    // CFG-VALSET, RAM: CFG-RATE-MEAS = 200 ms, CFG-MSGOUT-UBX_NAV_PVT_UART1 = 1.
    assert_eq!(
        &frames[0][..19],
        &[
            0xB5, 0x62, 0x06, 0x8A, 0x0F, 0x00, 0x00, 0x01, 0x00, 0x00, 0x01, 0x00, 0x21, 0x30,
            0xC8, 0x00, 0x07, 0x00, 0x91
        ]
    );
    let ten = config_frames(10).unwrap();
    assert_eq!(&ten[1][6..8], &100u16.to_le_bytes());
    assert_eq!(config_frames(4), Err(UbxError::Rate(4)));
    assert_eq!(config_frames(20), Err(UbxError::Rate(20)));
}

#[test]
fn the_receivers_acks_decide_whether_it_is_configured() {
    let answer = |valset: bool, legacy: bool| {
        let mut bytes = RX.ack(0x06, 0x8A, valset);
        bytes.extend(RX.ack(0x06, 0x08, legacy));
        bytes.extend(RX.ack(0x06, 0x01, legacy));
        let (messages, _) = parse_all(&bytes);
        let mut acks = ConfigAcks::default();
        messages.iter().for_each(|m| acks.record(m));
        acks.outcome()
    };
    // An M10 takes the VALSET and refuses the legacy messages; an M8 the other way round.
    assert_eq!(answer(true, false), Ok(true));
    assert_eq!(answer(false, true), Ok(true));
    let refused = answer(false, false).unwrap_err();
    assert_eq!(refused, UbxError::Refused);
    assert!(refused.to_string().starts_with("u-blox GPS:"));
    assert_eq!(ConfigAcks::default().outcome(), Ok(false));
}
