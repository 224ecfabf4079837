//! Honeywell HMC5883L 3-axis magnetometer over I2C (datasheet 900405 rev E).
//!
//! Identity registers A/B/C read "H43"; the data registers come in the order X, Z, Y
//! (big-endian); an axis whose ADC overflowed reads −4096, which is reported as an error
//! naming the axis, never scaled into a field. Output in gauss, chip axes.

use embedded_hal::i2c::I2c;

use crate::error::{Chip, Device, Error};

pub const ADDRESS: u8 = 0x1E;

pub mod reg {
    pub const CONFIG_A: u8 = 0x00;
    pub const CONFIG_B: u8 = 0x01;
    pub const MODE: u8 = 0x02;
    pub const DATA_X_MSB: u8 = 0x03;
    pub const STATUS: u8 = 0x09;
    pub const ID_A: u8 = 0x0A;
}

pub const IDENTITY: [u8; 3] = *b"H43";
/// The value an overflowed axis reads.
pub const OVERFLOW: i16 = -4096;
/// STATUS RDY.
pub const STATUS_RDY: u8 = 0x01;
/// MODE: continuous measurement.
pub const MODE_CONTINUOUS: u8 = 0x00;

/// Gain (CONFIG_B GN bits 7:5): the field range and the LSB per gauss.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gain {
    Ga0_88 = 0,
    Ga1_3 = 1,
    Ga1_9 = 2,
    Ga2_5 = 3,
    Ga4_0 = 4,
    Ga4_7 = 5,
    Ga5_6 = 6,
    Ga8_1 = 7,
}

impl Gain {
    /// Digital resolution, LSB per gauss (datasheet table 9).
    pub fn lsb_per_gauss(self) -> f64 {
        [1370.0, 1090.0, 820.0, 660.0, 440.0, 390.0, 330.0, 230.0][self as usize]
    }

    pub fn config_b(self) -> u8 {
        (self as u8) << 5
    }
}

/// Output rate in continuous mode (CONFIG_A DO bits 4:2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rate {
    Hz15 = 4,
    Hz30 = 5,
    Hz75 = 6,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    pub gain: Gain,
    pub rate: Rate,
}

impl Default for Config {
    fn default() -> Self {
        // 1.3 Ga covers the Earth's field (≤ 0.65 G) with room for motor currents.
        Config {
            gain: Gain::Ga1_3,
            rate: Rate::Hz75,
        }
    }
}

impl Config {
    /// CONFIG_A: 8 samples averaged (MA = 3), the rate, normal measurement (MS = 0).
    pub fn config_a(&self) -> u8 {
        (3 << 5) | ((self.rate as u8) << 2)
    }
}

#[derive(Debug)]
pub struct Hmc5883l<I> {
    dev: Device<I>,
    config: Config,
}

impl<I: I2c> Hmc5883l<I> {
    /// Check "H43", set averaging, rate, gain and continuous mode, each read back.
    pub fn new(i2c: I, config: Config) -> Result<Self, Error> {
        let mut dev = Device::new(i2c, ADDRESS, Chip::Hmc5883l);
        let mut id = [0u8; 3];
        dev.read_regs(reg::ID_A, &mut id)?;
        dev.identity(reg::ID_A, &id, &IDENTITY)?;
        dev.write_checked(reg::CONFIG_A, config.config_a())?;
        dev.write_checked(reg::CONFIG_B, config.gain.config_b())?;
        dev.write_checked(reg::MODE, MODE_CONTINUOUS)?;
        Ok(Hmc5883l { dev, config })
    }

    /// STATUS RDY: a new measurement is in the data registers.
    pub fn data_ready(&mut self) -> Result<bool, Error> {
        Ok(self.dev.read_reg(reg::STATUS)? & STATUS_RDY != 0)
    }

    /// The field in gauss, chip axes [X, Y, Z]. Reads all six data registers in one burst:
    /// the chip holds new data back until all six were read.
    pub fn read_gauss(&mut self) -> Result<[f64; 3], Error> {
        let mut b = [0u8; 6];
        self.dev.read_regs(reg::DATA_X_MSB, &mut b)?;
        let word = |i: usize| i16::from_be_bytes([b[2 * i], b[2 * i + 1]]);
        // Register order X, Z, Y.
        let (x, z, y) = (word(0), word(1), word(2));
        let lsb = self.config.gain.lsb_per_gauss();
        let mut out = [0.0; 3];
        for (slot, (raw, axis)) in out.iter_mut().zip([(x, "X"), (y, "Y"), (z, "Z")]) {
            if raw == OVERFLOW {
                return Err(self.dev.overflow(axis));
            }
            *slot = f64::from(raw) / lsb;
        }
        Ok(out)
    }

    pub fn release(self) -> I {
        self.dev.i2c
    }
}
