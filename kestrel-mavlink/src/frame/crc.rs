//! MAVLink's checksum: CRC-16/MCRF4XX (X.25's polynomial 0x1021, reflected, initial 0xFFFF, no
//! final xor) over the frame after its start byte, then the message's CRC_EXTRA byte.
//!
//! Byte by byte, without a table (MAVLink's own `crc_accumulate`): about 11 instructions a
//! byte, 250 for a 24-byte frame. rust-mavlink's `calculate_crc` goes through crc-any bit by
//! bit (about 300); two 256-entry tables, two bytes a step, took about 100, but at a radio's
//! rates the tables are not in the cache when a frame comes, and a 24-byte frame's lookups read
//! 12 of their 16 lines one miss after the other (each index depends on the last): the bridge's
//! lone frame touched 24 cache lines fewer without them (a 16-entry table of nibbles, one line,
//! took more instructions than the shifts).

/// One byte's step, without a table: MAVLink's `crc_accumulate`, the register's low byte
/// xored with the byte, spread by shifts.
#[inline]
fn step(crc: u16, b: u8) -> u16 {
    let t = b ^ (crc as u8);
    let t = u16::from(t ^ (t << 4));
    (crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)
}

/// The CRC a frame carries: over `data` (length byte to the payload's end), then `extra`.
#[inline]
pub fn frame_crc(data: &[u8], extra: u8) -> u16 {
    step(data.iter().fold(0xFFFF, |crc, &b| step(crc, b)), extra)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_rust_mavlink_on_every_length_and_extra() {
        // A pseudo-random byte string: every prefix length up to a full v2 frame, with several
        // CRC_EXTRA values.
        let data: Vec<u8> = (0u32..300)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for len in 0..data.len() {
            for extra in [0u8, 1, 50, 124, 137, 255] {
                assert_eq!(
                    frame_crc(&data[..len], extra),
                    mavlink::calculate_crc(&data[..len], extra),
                    "length {len}, extra {extra}"
                );
            }
        }
    }

    #[test]
    fn the_standard_check_value() {
        // CRC-16/MCRF4XX of "123456789" is 0x6F91; the extra byte is one more step.
        let crc = b"12345678".iter().fold(0xFFFF, |c, &b| step(c, b));
        assert_eq!(step(crc, b'9'), 0x6F91);
        assert_eq!(frame_crc(b"12345678", b'9'), 0x6F91);
    }
}
