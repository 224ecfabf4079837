//! The SBUS receiver model's frames against the protocol description, without the driver.

use kestrel_device_models::sbus::{SbusState, us_to_raw};

/// Channel `ch` read back from a frame bit by bit, least significant first.
fn channel(frame: &[u8; 25], ch: usize) -> u16 {
    (0..11)
        .map(|bit| {
            let pos = ch * 11 + bit;
            u16::from(frame[1 + pos / 8] >> (pos % 8) & 1) << bit
        })
        .sum()
}

#[test]
fn a_frame_is_header_22_channel_bytes_flags_and_footer() {
    let mut s = SbusState::all(0);
    s.raw[0] = 0x7FF;
    let f = s.encode();
    assert_eq!((f[0], f[24]), (0x0F, 0x00));
    // Channel 1 all ones fills byte 1 and the low 3 bits of byte 2.
    assert_eq!((f[1], f[2], f[3]), (0xFF, 0x07, 0x00));
    assert_eq!(f[23], 0);
}

#[test]
fn the_flags_sit_in_byte_23_as_the_protocol_numbers_them() {
    let flag = |set: fn(&mut SbusState)| {
        let mut s = SbusState::all(1000);
        set(&mut s);
        s.encode()[23]
    };
    assert_eq!(flag(|s| s.ch17 = true), 0x01);
    assert_eq!(flag(|s| s.ch18 = true), 0x02);
    assert_eq!(flag(|s| s.frame_lost = true), 0x04);
    assert_eq!(flag(|s| s.failsafe = true), 0x08);
}

#[test]
fn every_channel_lands_in_its_own_11_bits() {
    let mut s = SbusState::all(0);
    for (i, v) in s.raw.iter_mut().enumerate() {
        *v = (i as u16 * 131 + 7) & 0x7FF;
    }
    let f = s.encode();
    for (i, &v) in s.raw.iter().enumerate() {
        assert_eq!(channel(&f, i), v, "channel {i}");
    }
}

#[test]
fn pulse_widths_map_to_the_raw_values_ardupilot_reads_back() {
    // ArduPilot: µs = raw * 1000 / 1600 + 875.
    let back = |raw: u16| u32::from(raw) * 1000 / 1600 + 875;
    for us in [875u16, 1000, 1100, 1500, 1900, 2000, 2154] {
        assert_eq!(back(us_to_raw(us)), u32::from(us), "{us} µs");
    }
    assert_eq!(us_to_raw(1000), 200);
    assert_eq!(us_to_raw(2000), 1800);
    assert_eq!(us_to_raw(500), 0);
    assert_eq!(us_to_raw(3000), 2047);
}
