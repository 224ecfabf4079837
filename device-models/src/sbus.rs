//! An SBUS receiver's byte stream: what a receiver puts on its SBUS pin, from the channels the
//! simulated pilot holds and the link state (failsafe, frame lost).
//!
//! Written from the protocol description, not from the driver's decoder (the channel bits are
//! laid one at a time here, shifted words there), so a round trip through the driver checks two
//! readings of the format rather than one twice.

/// The state one SBUS frame carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SbusState {
    /// 16 proportional channels, raw 11-bit values (0..=2047; higher bits are dropped).
    pub raw: [u16; 16],
    /// Digital channel 17.
    pub ch17: bool,
    /// Digital channel 18.
    pub ch18: bool,
    /// The receiver missed a frame from the transmitter.
    pub frame_lost: bool,
    /// The receiver lost the link (real receivers then send their failsafe channel values).
    pub failsafe: bool,
}

impl SbusState {
    /// Every channel at `raw`, flags clear.
    pub fn all(raw: u16) -> SbusState {
        SbusState {
            raw: [raw; 16],
            ch17: false,
            ch18: false,
            frame_lost: false,
            failsafe: false,
        }
    }

    /// The 25 bytes of this frame: `0x0F`, 22 channel bytes, flags, `0x00`.
    pub fn encode(&self) -> [u8; 25] {
        let mut out = [0u8; 25];
        out[0] = 0x0F;
        pack_11bit(&self.raw, &mut out[1..23]);
        out[23] = u8::from(self.ch17)
            | u8::from(self.ch18) << 1
            | u8::from(self.frame_lost) << 2
            | u8::from(self.failsafe) << 3;
        out
    }
}

/// The raw SBUS value a receiver sends for a pulse of `us` µs, the inverse of ArduPilot's
/// µs = raw · 1000 / 1600 + 875 (the smallest raw that scales to `us`), clamped to 0..=2047.
pub fn us_to_raw(us: u16) -> u16 {
    let above = u32::from(us.saturating_sub(875));
    (above * 1600).div_ceil(1000).min(2047) as u16
}

/// Packs 16 channels of 11 bits into 22 bytes, least significant bit first (the layout SBUS
/// and CRSF share), one bit at a time.
pub fn pack_11bit(raw: &[u16; 16], out: &mut [u8]) {
    for (ch, &value) in raw.iter().enumerate() {
        for bit in 0..11 {
            if value >> bit & 1 == 1 {
                let pos = ch * 11 + bit;
                out[pos / 8] |= 1 << (pos % 8);
            }
        }
    }
}
