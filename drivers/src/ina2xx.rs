//! INA219 / INA226 battery monitor (TI current/power monitors with a high-side shunt), over
//! `embedded_hal::i2c::I2c`.
//!
//! Registers are 16 bits, big-endian; a register is read by writing its pointer then reading
//! two bytes. The calibration register sets the current LSB: the chip computes
//! `current = shunt · CAL / 4096` (INA219) or `/ 2048` (INA226), so with the shunt resistance
//! `R` and the LSB `max current / 32768` the datasheets give `CAL = trunc(0.04096 / (LSB · R))`
//! (INA219, shunt LSB 10 µV) and `CAL = trunc(0.00512 / (LSB · R))` (INA226, shunt LSB
//! 2.5 µV); the driver then uses the LSB the truncated CAL really gives. Power LSB is 20 × (INA219)
//! or 25 × (INA226) the current LSB. Bus voltage LSB is 4 mV (INA219, bits 15..3) or 1.25 mV.
//!
//! What the device says is checked: the INA226 must read manufacturer id 0x5449 ("TI") and die
//! id 0x226x; the INA219 has no id register, so after a reset its configuration register must
//! read the datasheet default 0x399F (the INA226's: 0x4127); the calibration must read back as
//! written; a math overflow flag makes the reading an error rather than a value.

use embedded_hal::i2c::I2c;
use thiserror::Error;

/// Configuration register.
pub const REG_CONFIG: u8 = 0x00;
/// Shunt voltage register.
pub const REG_SHUNT: u8 = 0x01;
/// Bus voltage register.
pub const REG_BUS: u8 = 0x02;
/// Power register.
pub const REG_POWER: u8 = 0x03;
/// Current register.
pub const REG_CURRENT: u8 = 0x04;
/// Calibration register.
pub const REG_CALIBRATION: u8 = 0x05;
/// INA226 mask/enable register (bit 2: math overflow).
pub const REG_MASK_ENABLE: u8 = 0x06;
/// INA226 manufacturer id register.
pub const REG_MANUFACTURER_ID: u8 = 0xFE;
/// INA226 die id register.
pub const REG_DIE_ID: u8 = 0xFF;
/// INA226 manufacturer id: "TI".
pub const INA226_MANUFACTURER_ID: u16 = 0x5449;
/// INA226 die id, bits 15..4 (bits 3..0 are the revision).
pub const INA226_DIE_ID: u16 = 0x226;
/// Configuration bit 15: reset.
pub const CONFIG_RESET: u16 = 0x8000;
/// INA219 configuration after reset: 32 V range, ±320 mV shunt (PGA /8), 12-bit, continuous.
pub const INA219_CONFIG_DEFAULT: u16 = 0x399F;
/// INA226 configuration after reset: 1 average, 1.1 ms conversions, continuous.
pub const INA226_CONFIG_DEFAULT: u16 = 0x4127;
/// What the driver writes to the INA226: 16 averages, 1.1 ms bus and shunt conversions,
/// continuous (a 35 ms window: battery current is filtered, not sampled).
pub const INA226_CONFIG: u16 = 0x4527;

/// Which chip.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ina2xxKind {
    /// INA219: 26 V, ±320 mV shunt range, no id register.
    Ina219,
    /// INA226: 36 V, ±81.92 mV shunt range, manufacturer and die id.
    Ina226,
}

impl std::fmt::Display for Ina2xxKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Ina2xxKind::Ina219 => "INA219",
            Ina2xxKind::Ina226 => "INA226",
        })
    }
}

impl Ina2xxKind {
    /// Shunt voltage LSB, V.
    pub fn shunt_lsb_v(self) -> f64 {
        match self {
            Ina2xxKind::Ina219 => 10e-6,
            Ina2xxKind::Ina226 => 2.5e-6,
        }
    }

    /// Largest shunt voltage the chip measures, V.
    pub fn shunt_range_v(self) -> f64 {
        match self {
            Ina2xxKind::Ina219 => 0.32,
            Ina2xxKind::Ina226 => 0.08192,
        }
    }

    /// The datasheet constant of the calibration formula (0.04096 or 0.00512).
    pub fn cal_constant(self) -> f64 {
        match self {
            Ina2xxKind::Ina219 => 0.04096,
            Ina2xxKind::Ina226 => 0.00512,
        }
    }

    /// Power LSB as a multiple of the current LSB.
    pub fn power_lsb_ratio(self) -> f64 {
        match self {
            Ina2xxKind::Ina219 => 20.0,
            Ina2xxKind::Ina226 => 25.0,
        }
    }

    /// Bus voltage of a raw bus register, V.
    pub fn bus_volts(self, raw: u16) -> f64 {
        match self {
            Ina2xxKind::Ina219 => f64::from(raw >> 3) * 4e-3,
            Ina2xxKind::Ina226 => f64::from(raw) * 1.25e-3,
        }
    }

    /// The largest calibration value the register holds (INA219 bit 0 and INA226 bit 15
    /// read as 0).
    fn cal_max(self) -> u16 {
        match self {
            Ina2xxKind::Ina219 => 0xFFFE,
            Ina2xxKind::Ina226 => 0x7FFF,
        }
    }

    fn config_default(self) -> u16 {
        match self {
            Ina2xxKind::Ina219 => INA219_CONFIG_DEFAULT,
            Ina2xxKind::Ina226 => INA226_CONFIG_DEFAULT,
        }
    }

    /// The calibration register for `shunt_ohms` and `max_current_a`, and the current LSB it
    /// gives, A. Refuses a shunt and current whose voltage the chip cannot measure.
    pub fn calibration(self, shunt_ohms: f64, max_current_a: f64) -> Result<(u16, f64), String> {
        if !(shunt_ohms.is_finite() && shunt_ohms > 0.0) {
            return Err(format!("shunt resistance {shunt_ohms} Ω is not positive"));
        }
        if !(max_current_a.is_finite() && max_current_a > 0.0) {
            return Err(format!("maximum current {max_current_a} A is not positive"));
        }
        let full_scale = shunt_ohms * max_current_a;
        // The tolerance lets the range itself through (0.1 Ω · 3.2 A is 0.32000000000000006).
        if full_scale > self.shunt_range_v() * (1.0 + 1e-9) {
            return Err(format!(
                "{max_current_a} A through {shunt_ohms} Ω is {:.1} mV, past the {:.2} mV shunt range",
                full_scale * 1e3,
                self.shunt_range_v() * 1e3
            ));
        }
        let lsb = max_current_a / 32768.0;
        // The epsilon keeps a quotient that is an integer on paper (4096 for 0.1 Ω and a 100 µA
        // LSB) from truncating to one below through rounding.
        let cal = (self.cal_constant() / (lsb * shunt_ohms) + 1e-6).trunc();
        let cal = if self == Ina2xxKind::Ina219 {
            cal - cal % 2.0
        } else {
            cal
        };
        if !(1.0..=f64::from(self.cal_max())).contains(&cal) {
            return Err(format!(
                "calibration {cal} for {shunt_ohms} Ω and {max_current_a} A does not fit the register"
            ));
        }
        let cal = cal as u16;
        Ok((cal, self.cal_constant() / (f64::from(cal) * shunt_ohms)))
    }
}

/// An INA219/INA226 error, naming the chip and its address.
#[derive(Debug, Error)]
pub enum Ina2xxError<E: std::fmt::Debug> {
    /// The bus failed.
    #[error("{chip} at 0x{address:02x}: I2C error: {bus_error:?}")]
    Bus {
        /// The chip.
        chip: Ina2xxKind,
        /// Its address.
        address: u8,
        /// The bus's error.
        bus_error: E,
    },
    /// The identity registers say another chip is there.
    #[error("{chip} at 0x{address:02x}: {what}")]
    Identity {
        /// The chip.
        chip: Ina2xxKind,
        /// Its address.
        address: u8,
        /// What was read.
        what: String,
    },
    /// The calibration cannot be set.
    #[error("{chip} at 0x{address:02x}: {what}")]
    Calibration {
        /// The chip.
        chip: Ina2xxKind,
        /// Its address.
        address: u8,
        /// Why.
        what: String,
    },
    /// The chip flags a math overflow: the current or power exceeds its registers.
    #[error("{chip} at 0x{address:02x}: math overflow (current past the calibrated range)")]
    Overflow {
        /// The chip.
        chip: Ina2xxKind,
        /// Its address.
        address: u8,
    },
}

/// One battery reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatteryReading {
    /// Bus (battery) voltage, V.
    pub bus_volts: f64,
    /// Shunt voltage, V.
    pub shunt_volts: f64,
    /// Current, A (positive: out of the battery).
    pub current_amps: f64,
    /// Power, W, as the chip computes it.
    pub power_watts: f64,
}

/// An INA219 or INA226 on an I2C bus.
#[derive(Debug)]
pub struct Ina2xx<I> {
    i2c: I,
    address: u8,
    kind: Ina2xxKind,
    current_lsb_a: f64,
}

impl<I: I2c> Ina2xx<I> {
    /// Checks the chip, resets it and sets its calibration for `shunt_ohms` and
    /// `max_current_a`.
    pub fn new(
        i2c: I,
        address: u8,
        kind: Ina2xxKind,
        shunt_ohms: f64,
        max_current_a: f64,
    ) -> Result<Self, Ina2xxError<I::Error>> {
        let mut dev = Ina2xx {
            i2c,
            address,
            kind,
            current_lsb_a: 0.0,
        };
        let (cal, lsb) = kind
            .calibration(shunt_ohms, max_current_a)
            .map_err(|what| Ina2xxError::Calibration {
                chip: kind,
                address,
                what,
            })?;
        if kind == Ina2xxKind::Ina226 {
            let manufacturer = dev.read_reg(REG_MANUFACTURER_ID)?;
            let die = dev.read_reg(REG_DIE_ID)?;
            if manufacturer != INA226_MANUFACTURER_ID || die >> 4 != INA226_DIE_ID {
                return Err(dev.identity(format!(
                    "manufacturer id 0x{manufacturer:04x} / die id 0x{die:04x}, expected 0x{INA226_MANUFACTURER_ID:04x} / 0x{INA226_DIE_ID:03x}x"
                )));
            }
        }
        dev.write_reg(REG_CONFIG, CONFIG_RESET)?;
        let config = dev.read_reg(REG_CONFIG)?;
        if config != kind.config_default() {
            return Err(dev.identity(format!(
                "configuration reads 0x{config:04x} after reset, expected 0x{:04x}",
                kind.config_default()
            )));
        }
        if kind == Ina2xxKind::Ina226 {
            dev.write_reg(REG_CONFIG, INA226_CONFIG)?;
        }
        dev.write_reg(REG_CALIBRATION, cal)?;
        let read_back = dev.read_reg(REG_CALIBRATION)?;
        if read_back != cal {
            return Err(Ina2xxError::Calibration {
                chip: kind,
                address,
                what: format!("calibration reads back 0x{read_back:04x}, wrote 0x{cal:04x}"),
            });
        }
        dev.current_lsb_a = lsb;
        Ok(dev)
    }

    fn identity(&self, what: String) -> Ina2xxError<I::Error> {
        Ina2xxError::Identity {
            chip: self.kind,
            address: self.address,
            what,
        }
    }

    fn bus(&self, bus_error: I::Error) -> Ina2xxError<I::Error> {
        Ina2xxError::Bus {
            chip: self.kind,
            address: self.address,
            bus_error,
        }
    }

    fn read_reg(&mut self, reg: u8) -> Result<u16, Ina2xxError<I::Error>> {
        let mut b = [0u8; 2];
        self.i2c
            .write_read(self.address, &[reg], &mut b)
            .map_err(|e| self.bus(e))?;
        Ok(u16::from_be_bytes(b))
    }

    fn write_reg(&mut self, reg: u8, value: u16) -> Result<(), Ina2xxError<I::Error>> {
        let [hi, lo] = value.to_be_bytes();
        self.i2c
            .write(self.address, &[reg, hi, lo])
            .map_err(|e| self.bus(e))
    }

    /// The chip.
    pub fn kind(&self) -> Ina2xxKind {
        self.kind
    }

    /// The current LSB the calibration gives, A.
    pub fn current_lsb_a(&self) -> f64 {
        self.current_lsb_a
    }

    /// Reads voltage, current and power.
    pub fn read(&mut self) -> Result<BatteryReading, Ina2xxError<I::Error>> {
        let bus = self.read_reg(REG_BUS)?;
        let overflow = match self.kind {
            Ina2xxKind::Ina219 => bus & 0x0001 != 0,
            Ina2xxKind::Ina226 => self.read_reg(REG_MASK_ENABLE)? & 0x0004 != 0,
        };
        if overflow {
            return Err(Ina2xxError::Overflow {
                chip: self.kind,
                address: self.address,
            });
        }
        let shunt = self.read_reg(REG_SHUNT)? as i16;
        let current = self.read_reg(REG_CURRENT)? as i16;
        let power = self.read_reg(REG_POWER)?;
        Ok(BatteryReading {
            bus_volts: self.kind.bus_volts(bus),
            shunt_volts: f64::from(shunt) * self.kind.shunt_lsb_v(),
            current_amps: f64::from(current) * self.current_lsb_a,
            power_watts: f64::from(power) * self.current_lsb_a * self.kind.power_lsb_ratio(),
        })
    }

    /// Gives the bus back.
    pub fn release(self) -> I {
        self.i2c
    }
}
