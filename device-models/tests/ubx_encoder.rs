//! The u-blox receiver model's UBX frames against the protocol description, without the driver.

use kestrel_device_models::gnss::{GnssFix, GnssState};
use kestrel_device_models::ubx::{UbxReceiver, ubx_frame};

fn i32_at(p: &[u8], at: usize) -> i32 {
    i32::from_le_bytes(p[at..at + 4].try_into().unwrap())
}

#[test]
fn the_checksum_is_the_8_bit_fletcher_of_the_published_5_hz_cfg_rate() {
    // UBX-CFG-RATE 200 ms / 1 / GPS time, as u-blox application notes print it.
    assert_eq!(
        ubx_frame(0x06, 0x08, &[0xC8, 0x00, 0x01, 0x00, 0x01, 0x00]),
        [
            0xB5, 0x62, 0x06, 0x08, 0x06, 0x00, 0xC8, 0x00, 0x01, 0x00, 0x01, 0x00, 0xDE, 0x6A
        ]
    );
}

#[test]
fn nav_pvt_fields_sit_at_the_protocol_offsets_in_the_protocol_units() {
    let rx = UbxReceiver {
        tow_at_boot_ms: 604_799_000,
    };
    let s = GnssState {
        time_us: 2_500_000,
        latitude_deg: -33.868_8,
        longitude_deg: 151.209_3,
        altitude_msl_m: 58.25,
        geoid_separation_m: 22.0,
        velocity_ned_mps: [3.0, 4.0, -0.5],
        fix: GnssFix::Fix3D,
        satellites: 11,
        h_acc_m: 1.2,
        v_acc_m: 2.1,
        s_acc_mps: 0.35,
        pdop: 1.87,
    };
    let f = rx.nav_pvt(&s);
    assert_eq!(&f[..6], &[0xB5, 0x62, 0x01, 0x07, 92, 0]);
    let p = &f[6..98];
    // The week rolls over: 604 799 000 ms + 2 500 ms is 1 500 ms into the next week.
    assert_eq!(u32::from_le_bytes(p[0..4].try_into().unwrap()), 1_500);
    assert_eq!((p[20], p[21] & 1, p[23]), (3, 1, 11));
    assert_eq!(i32_at(p, 24), 1_512_093_000);
    assert_eq!(i32_at(p, 28), -338_688_000);
    assert_eq!(i32_at(p, 32), 80_250);
    assert_eq!(i32_at(p, 36), 58_250);
    assert_eq!((i32_at(p, 40), i32_at(p, 44)), (1_200, 2_100));
    assert_eq!(
        (i32_at(p, 48), i32_at(p, 52), i32_at(p, 56)),
        (3_000, 4_000, -500)
    );
    assert_eq!(i32_at(p, 60), 5_000); // ground speed
    assert_eq!(i32_at(p, 68), 350);
    assert_eq!(u16::from_le_bytes([p[76], p[77]]), 187);
}

#[test]
fn no_fix_clears_gnss_fix_ok() {
    let mut s = GnssState::fixed_at(0.0, 0.0, 0.0);
    s.fix = GnssFix::NoFix;
    let f = UbxReceiver { tow_at_boot_ms: 0 }.nav_pvt(&s);
    assert_eq!((f[6 + 20], f[6 + 21] & 1), (0, 0));
}

#[test]
fn acks_answer_the_message_they_acknowledge() {
    let rx = UbxReceiver { tow_at_boot_ms: 0 };
    assert_eq!(
        rx.ack(0x06, 0x8A, true),
        ubx_frame(0x05, 0x01, &[0x06, 0x8A])
    );
    assert_eq!(
        rx.ack(0x06, 0x01, false),
        ubx_frame(0x05, 0x00, &[0x06, 0x01])
    );
}
