//! MS5611-01BA03 command model (datasheet DA5611-01BA03, AN520), as ArduPilot's SIM_MS5611:
//! the raw D1/D2 counts are what the chip's own calibration maps back to the simulated
//! pressure and temperature.
//!
//! Modelled: the commands (reset, PROM read of eight words with a valid CRC-4, D1/D2
//! conversion at each OSR, ADC read), conversion timing (an ADC read before the datasheet's
//! maximum conversion time, or a second read of one result, returns 0, as the chip does),
//! a conversion started while another runs is ignored. The counts are computed from the
//! state at the conversion's start. Not modelled: the 2.8 ms PROM reload after reset, ADC
//! noise, the SPI interface.

use embedded_hal::i2c::{ErrorKind, Operation};

use crate::{BusDevice, PhysicalState, Sensed, i2c_model};

/// The datasheet's example coefficients C1..C6 (its "typical values").
pub const DATASHEET_C: [u16; 6] = [40127, 36924, 23317, 23282, 33464, 28312];

/// Maximum conversion time per OSR (256, 512, 1024, 2048, 4096), µs.
pub const CONVERSION_US: [u64; 5] = [600, 1170, 2280, 4540, 9040];

#[derive(Debug, Clone)]
pub struct Ms5611Model {
    address: u8,
    prom: [u16; 8],
    sensed: Sensed,
    /// The running conversion: when it is done, its result.
    converting: Option<(u64, u32)>,
    /// A finished, not yet read result.
    result: Option<u32>,
    /// The command register: what an I2C read returns (ADC or a PROM word).
    command: u8,
    prom_word: Option<usize>,
}

/// AN520's CRC-4 over the PROM words (word 7's low nibble excluded). The model needs it to
/// make a PROM that a driver accepts, and tests to make one it must refuse.
pub fn prom_crc4(prom: &[u16; 8]) -> u8 {
    let bytes = prom.iter().enumerate().flat_map(|(i, &w)| {
        let w = if i == 7 { w & 0xFF00 } else { w };
        w.to_be_bytes()
    });
    let mut rem: u16 = 0;
    for byte in bytes {
        rem ^= u16::from(byte);
        for _ in 0..8 {
            let carry = rem & 0x8000 != 0;
            rem <<= 1;
            if carry {
                rem ^= 0x3000;
            }
        }
    }
    (rem >> 12) as u8
}

impl Ms5611Model {
    /// A chip at `address` (0x77 or 0x76) with the datasheet's example calibration.
    pub fn new(address: u8) -> Self {
        Self::with_calibration(address, DATASHEET_C, 0x0001)
    }

    /// A chip with calibration `c` (C1..C6) and factory word 0; word 7 gets a serial code and
    /// a correct CRC-4.
    pub fn with_calibration(address: u8, c: [u16; 6], factory: u16) -> Self {
        let mut prom = [0u16; 8];
        prom[0] = factory;
        prom[1..7].copy_from_slice(&c);
        prom[7] = 0x5A50;
        prom[7] |= u16::from(prom_crc4(&prom));
        Ms5611Model {
            address,
            prom,
            sensed: Sensed::default(),
            converting: None,
            result: None,
            command: 0,
            prom_word: None,
        }
    }

    pub fn prom(&self) -> &[u16; 8] {
        &self.prom
    }

    /// Overwrite a PROM word (tests: a corrupted calibration the CRC must catch).
    pub fn poke_prom(&mut self, word: usize, value: u16) {
        self.prom[word] = value;
    }

    /// The raw counts (D1, D2) for a pressure (Pa) and temperature (°C): the inverse of the
    /// datasheet's compensation with the second-order terms.
    pub fn raw_counts(&self, pressure_pa: f64, temperature_c: f64) -> (u32, u32) {
        let [c1, c2, c3, c4, c5, c6] = self.prom_c().map(f64::from);
        let target = (temperature_c * 100.0).clamp(-4000.0, 8500.0);
        // TEMP = 2000 + dT·C6/2^23 above 20 °C; below it T2 = dT²/2^31 is subtracted too:
        // solve the quadratic for dT there.
        let b = c6 / 2f64.powi(23);
        let dt = if target >= 2000.0 {
            (target - 2000.0) / b
        } else {
            let a = 1.0 / 2f64.powi(31);
            // a·dT² − b·dT + (target − 2000) = 0, the root near the first-order one.
            (b - (b * b - 4.0 * a * (target - 2000.0)).sqrt()) / (2.0 * a)
        };
        // The chip's output truncates (TEMP and P are floors of integer shifts): the smallest
        // count that reaches the value makes the value read back as given.
        let d2 = (dt + c5 * 256.0).ceil().clamp(1.0, 16_777_215.0);
        let dt = d2 - c5 * 256.0;
        let temp = 2000.0 + dt * c6 / 2f64.powi(23);
        let mut off = c2 * 65536.0 + c4 * dt / 128.0;
        let mut sens = c1 * 32768.0 + c3 * dt / 256.0;
        if temp < 2000.0 {
            let below = (temp - 2000.0).powi(2);
            let (mut off2, mut sens2) = (2.5 * below, 1.25 * below);
            if temp < -1500.0 {
                let very = (temp + 1500.0).powi(2);
                off2 += 7.0 * very;
                sens2 += 5.5 * very;
            }
            off -= off2;
            sens -= sens2;
        }
        // P = (D1·SENS/2^21 − OFF)/2^15 with P in 0.01 mbar = Pa.
        let d1 = ((pressure_pa * 32768.0 + off) * 2f64.powi(21) / sens)
            .ceil()
            .clamp(1.0, 16_777_215.0);
        (d1 as u32, d2 as u32)
    }

    fn prom_c(&self) -> [u16; 6] {
        let mut c = [0; 6];
        c.copy_from_slice(&self.prom[1..7]);
        c
    }

    fn finish_due(&mut self) {
        if let Some((done_us, value)) = self.converting
            && self.sensed.time_us >= done_us
        {
            self.result = Some(value);
            self.converting = None;
        }
    }

    fn command(&mut self, cmd: u8) {
        self.command = cmd;
        self.prom_word = None;
        match cmd {
            0x1E => {
                self.converting = None;
                self.result = None;
            }
            0x40..=0x48 | 0x50..=0x58 if cmd & 1 == 0 => {
                if self.converting.is_some() {
                    return;
                }
                let osr = usize::from((cmd & 0x0F) / 2);
                let (d1, d2) = self.raw_counts(
                    self.sensed.state.static_pressure_pa,
                    self.sensed.state.temperature_c,
                );
                let value = if cmd < 0x50 { d1 } else { d2 };
                self.result = None;
                self.converting = Some((self.sensed.time_us + CONVERSION_US[osr], value));
            }
            0xA0..=0xAE if cmd & 1 == 0 => self.prom_word = Some(usize::from((cmd - 0xA0) / 2)),
            _ => {}
        }
    }

    fn read(&mut self, buf: &mut [u8]) {
        let bytes: Vec<u8> = match self.prom_word {
            Some(w) => self.prom[w].to_be_bytes().to_vec(),
            None if self.command == 0x00 => {
                // Read once; before the conversion ends (or twice) the chip answers 0.
                self.finish_due();
                let v = self.result.take().unwrap_or(0);
                v.to_be_bytes()[1..].to_vec()
            }
            None => vec![0; 3],
        };
        for (i, b) in buf.iter_mut().enumerate() {
            *b = bytes.get(i).copied().unwrap_or(0);
        }
    }
}

impl BusDevice for Ms5611Model {
    fn address(&self) -> u8 {
        self.address
    }

    fn transfer(&mut self, operations: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        for op in operations.iter_mut() {
            match op {
                Operation::Write(bytes) => {
                    if let Some(&cmd) = bytes.first() {
                        self.command(cmd);
                    }
                }
                Operation::Read(buf) => self.read(buf),
            }
        }
        Ok(())
    }

    fn advance(&mut self, state: &PhysicalState) {
        self.sensed.update(state);
        self.finish_due();
    }
}

i2c_model!(Ms5611Model);
