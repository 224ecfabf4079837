//! QST QMC5883L 3-axis magnetometer over I2C (datasheet rev C), the part most "HMC5883L"
//! boards sold since 2016 carry.
//!
//! Chip ID register 0x0D reads 0xFF; data X, Y, Z little-endian from 0x00; STATUS holds DRDY,
//! OVL (an axis saturated) and DOR (a measurement was skipped). OVL is an error naming the
//! range, never a field value. Output in gauss, chip axes.

use embedded_hal::i2c::I2c;

use crate::error::{Chip, Device, Error};

pub const ADDRESS: u8 = 0x0D;

pub mod reg {
    pub const DATA_X_LSB: u8 = 0x00;
    pub const STATUS: u8 = 0x06;
    pub const CONTROL_1: u8 = 0x09;
    pub const CONTROL_2: u8 = 0x0A;
    pub const SET_RESET_PERIOD: u8 = 0x0B;
    pub const CHIP_ID: u8 = 0x0D;
}

pub const CHIP_ID: u8 = 0xFF;
pub const STATUS_DRDY: u8 = 0x01;
pub const STATUS_OVL: u8 = 0x02;
pub const STATUS_DOR: u8 = 0x04;
/// CONTROL_2 SOFT_RST and ROL_PNT (the pointer rolls over from 0x06 to 0x00).
pub const SOFT_RST: u8 = 0x80;
pub const ROL_PNT: u8 = 0x40;
/// The SET/RESET period the datasheet recommends.
pub const SET_RESET_RECOMMENDED: u8 = 0x01;

/// Full scale (CONTROL_1 RNG bits 5:4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Range {
    /// ±2 gauss, 12000 LSB per gauss.
    G2 = 0,
    /// ±8 gauss, 3000 LSB per gauss.
    G8 = 1,
}

impl Range {
    pub fn lsb_per_gauss(self) -> f64 {
        match self {
            Range::G2 => 12000.0,
            Range::G8 => 3000.0,
        }
    }
}

/// Output data rate (CONTROL_1 ODR bits 3:2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rate {
    Hz10 = 0,
    Hz50 = 1,
    Hz100 = 2,
    Hz200 = 3,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    pub range: Range,
    pub rate: Rate,
}

impl Default for Config {
    fn default() -> Self {
        // ±8 G: motor currents near the compass push the field well beyond the Earth's 0.65 G.
        Config {
            range: Range::G8,
            rate: Rate::Hz100,
        }
    }
}

impl Config {
    /// CONTROL_1: OSR 512 (bits 7:6 = 0), range, rate, continuous mode (MODE = 01).
    pub fn control_1(&self) -> u8 {
        ((self.range as u8) << 4) | ((self.rate as u8) << 2) | 0x01
    }
}

/// One measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QmcSample {
    /// Gauss, chip axes.
    pub gauss: [f64; 3],
    /// DOR was set: a measurement between this one and the last read was lost.
    pub skipped: bool,
}

#[derive(Debug)]
pub struct Qmc5883l<I> {
    dev: Device<I>,
    config: Config,
}

impl<I: I2c> Qmc5883l<I> {
    /// Check the chip ID, soft-reset, set the SET/RESET period, pointer roll-over, range, rate
    /// and continuous mode, each read back.
    pub fn new(i2c: I, config: Config) -> Result<Self, Error> {
        let mut dev = Device::new(i2c, ADDRESS, Chip::Qmc5883l);
        let id = dev.read_reg(reg::CHIP_ID)?;
        dev.identity(reg::CHIP_ID, &[id], &[CHIP_ID])?;
        dev.write_reg(reg::CONTROL_2, SOFT_RST)?;
        dev.write_checked(reg::SET_RESET_PERIOD, SET_RESET_RECOMMENDED)?;
        dev.write_checked(reg::CONTROL_2, ROL_PNT)?;
        dev.write_checked(reg::CONTROL_1, config.control_1())?;
        Ok(Qmc5883l { dev, config })
    }

    /// Read STATUS; `None` if no new data (DRDY clear), else the field. Reading the data
    /// registers clears DRDY and DOR, so a measurement is returned once.
    pub fn read(&mut self) -> Result<Option<QmcSample>, Error> {
        let status = self.dev.read_reg(reg::STATUS)?;
        if status & STATUS_OVL != 0 {
            // Read the data anyway so the chip clears DRDY/DOR, then report the range.
            let mut b = [0u8; 6];
            self.dev.read_regs(reg::DATA_X_LSB, &mut b)?;
            return Err(self.dev.overflow(match self.config.range {
                Range::G2 => "X, Y or Z (beyond ±2 G)",
                Range::G8 => "X, Y or Z (beyond ±8 G)",
            }));
        }
        if status & STATUS_DRDY == 0 {
            return Ok(None);
        }
        let mut b = [0u8; 6];
        self.dev.read_regs(reg::DATA_X_LSB, &mut b)?;
        let lsb = self.config.range.lsb_per_gauss();
        let gauss =
            [0, 1, 2].map(|i| f64::from(i16::from_le_bytes([b[2 * i], b[2 * i + 1]])) / lsb);
        Ok(Some(QmcSample {
            gauss,
            skipped: status & STATUS_DOR != 0,
        }))
    }

    pub fn release(self) -> I {
        self.dev.i2c
    }
}
