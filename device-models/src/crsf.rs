//! A CRSF receiver's byte stream (TBS Crossfire, ExpressLRS): RC_CHANNELS_PACKED and
//! LINK_STATISTICS frames addressed to the flight controller.
//!
//! Written from the protocol description, independently of the driver's parser: the CRC here
//! is table-driven, the channels packed bit by bit.

/// Address of the flight controller, the first byte of every frame a receiver sends it.
pub const ADDR_FLIGHT_CONTROLLER: u8 = 0xC8;

const CRC_TABLE: [u8; 256] = {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut k = 0;
        while k < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ 0xD5
            } else {
                c << 1
            };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
};

/// CRC-8/DVB-S2 (polynomial 0xD5) by table.
pub fn crc8(bytes: &[u8]) -> u8 {
    bytes
        .iter()
        .fold(0u8, |crc, &b| CRC_TABLE[usize::from(crc ^ b)])
}

/// A whole frame to the flight controller: address, length, `frame_type`, `payload`, CRC.
pub fn frame(frame_type: u8, payload: &[u8]) -> Vec<u8> {
    let mut out = vec![
        ADDR_FLIGHT_CONTROLLER,
        (payload.len() + 2) as u8,
        frame_type,
    ];
    out.extend_from_slice(payload);
    out.push(crc8(&out[2..]));
    out
}

/// RC_CHANNELS_PACKED (0x16) for 16 raw 11-bit channels.
pub fn rc_channels(raw: &[u16; 16]) -> Vec<u8> {
    let mut payload = [0u8; 22];
    crate::sbus::pack_11bit(raw, &mut payload);
    frame(0x16, &payload)
}

/// What a receiver reports in LINK_STATISTICS.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkState {
    /// Uplink RSSI, antenna 1, dBm (≤ 0).
    pub rssi_ant1_dbm: i16,
    /// Uplink RSSI, antenna 2, dBm (≤ 0).
    pub rssi_ant2_dbm: i16,
    /// Uplink link quality, %.
    pub link_quality: u8,
    /// Uplink SNR, dB.
    pub snr_db: i8,
    /// Active antenna, 0 or 1.
    pub active_antenna: u8,
    /// RF mode.
    pub rf_mode: u8,
    /// Transmitter power index.
    pub tx_power: u8,
    /// Downlink RSSI, dBm (≤ 0).
    pub downlink_rssi_dbm: i16,
    /// Downlink link quality, %.
    pub downlink_link_quality: u8,
    /// Downlink SNR, dB.
    pub downlink_snr_db: i8,
}

fn minus_dbm(dbm: i16) -> u8 {
    (-dbm).clamp(0, 255) as u8
}

/// LINK_STATISTICS (0x14): RSSI go on the wire as −dBm.
pub fn link_statistics(s: &LinkState) -> Vec<u8> {
    frame(
        0x14,
        &[
            minus_dbm(s.rssi_ant1_dbm),
            minus_dbm(s.rssi_ant2_dbm),
            s.link_quality,
            s.snr_db as u8,
            s.active_antenna,
            s.rf_mode,
            s.tx_power,
            minus_dbm(s.downlink_rssi_dbm),
            s.downlink_link_quality,
            s.downlink_snr_db as u8,
        ],
    )
}

/// The raw CRSF value for a pulse of `us` µs, the inverse of ArduPilot's µs = raw · 5 / 8 + 880
/// (the smallest raw that scales to `us`), clamped to 0..=2047.
pub fn us_to_raw(us: u16) -> u16 {
    (u32::from(us.saturating_sub(880)) * 8)
        .div_ceil(5)
        .min(2047) as u16
}
