//! The CRSF receiver model's frames against the protocol description, without the driver.

use kestrel_device_models::crsf::{
    LinkState, crc8, frame, link_statistics, rc_channels, us_to_raw,
};

#[test]
fn the_crc_is_crc8_dvb_s2() {
    // The catalogue's check value of CRC-8/DVB-S2 (poly 0xD5, init 0).
    assert_eq!(crc8(b"123456789"), 0xBC);
    assert_eq!(crc8(&[]), 0);
}

#[test]
fn a_frame_is_address_length_type_payload_crc() {
    let f = frame(0x29, &[1, 2, 3]);
    assert_eq!(&f[..6], &[0xC8, 5, 0x29, 1, 2, 3]);
    assert_eq!(f[6], crc8(&[0x29, 1, 2, 3]));
}

#[test]
fn rc_channels_are_24_byte_frames_of_16_packed_channels() {
    let f = rc_channels(&[0x7FF; 16]);
    assert_eq!(f.len(), 26);
    assert_eq!((f[0], f[1], f[2]), (0xC8, 24, 0x16));
    assert!(f[3..25].iter().all(|&b| b == 0xFF));
    let f = rc_channels(&[0; 16]);
    assert!(f[3..25].iter().all(|&b| b == 0));
}

#[test]
fn link_statistics_put_rssi_as_minus_dbm_and_snr_signed() {
    let f = link_statistics(&LinkState {
        rssi_ant1_dbm: -60,
        rssi_ant2_dbm: -130,
        link_quality: 100,
        snr_db: -5,
        active_antenna: 1,
        rf_mode: 2,
        tx_power: 1,
        downlink_rssi_dbm: 10, // impossible positive dBm: clamped to 0
        downlink_link_quality: 50,
        downlink_snr_db: 7,
    });
    assert_eq!((f[0], f[1], f[2]), (0xC8, 12, 0x14));
    assert_eq!(&f[3..13], &[60, 130, 100, 0xFB, 1, 2, 1, 0, 50, 7]);
}

#[test]
fn pulse_widths_map_to_the_raw_values_ardupilot_reads_back() {
    // ArduPilot: µs = raw * 5 / 8 + 880; TBS: 172 → 988 µs nominal, 992 → 1500, 1811 → 2012.
    assert_eq!(us_to_raw(1500), 992);
    for us in [880u16, 988, 1500, 2011, 2159] {
        assert_eq!(
            u32::from(us_to_raw(us)) * 5 / 8 + 880,
            u32::from(us),
            "{us} µs"
        );
    }
}
