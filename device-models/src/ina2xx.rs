//! Register-level model of an INA219 or INA226 current/power monitor on I2C, fed by the
//! battery's volts and amps (TI datasheets SBOS448 and SBOS547).
//!
//! Datasheet behaviour: 16-bit big-endian registers behind a pointer register (a one-byte write
//! sets the pointer, a three-byte write sets a register, a read returns the register the
//! pointer names, again on every further two bytes); the reset bit restores the defaults and
//! clears the calibration; shunt and bus voltages quantised to their LSBs and clipped to the
//! range (the INA219 then sets its math overflow bit OVF, the INA226 its mask/enable OVF);
//! current = shunt × CAL / 4096 (INA219) or / 2048 (INA226); power = current × bus / 5000 or
//! / 20000 (register values); read-only registers ignore writes; the INA226 answers its
//! manufacturer (0x5449) and die (0x2260) id. Another address gets a NACK on the address.

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};

/// Which chip the model is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Chip {
    /// INA219.
    Ina219,
    /// INA226.
    Ina226,
}

/// The model's bus error: the `embedded_hal` kind it stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("INA2xx model: {0:?}")]
pub struct Ina2xxBusError(pub ErrorKind);

impl embedded_hal::i2c::Error for Ina2xxBusError {
    fn kind(&self) -> ErrorKind {
        self.0
    }
}

/// An INA219 or INA226 at one address.
#[derive(Clone, Debug)]
pub struct Ina2xxModel {
    chip: Chip,
    address: u8,
    shunt_ohms: f64,
    /// Battery voltage, V: what the bus voltage register measures.
    pub volts: f64,
    /// Current through the shunt, A (positive: out of the battery).
    pub amps: f64,
    pointer: u8,
    config: u16,
    calibration: u16,
    mask_enable: u16,
}

impl Ina2xxModel {
    /// A chip at `address` with a `shunt_ohms` shunt, in its power-on state.
    pub fn new(chip: Chip, address: u8, shunt_ohms: f64) -> Ina2xxModel {
        let mut m = Ina2xxModel {
            chip,
            address,
            shunt_ohms,
            volts: 0.0,
            amps: 0.0,
            pointer: 0,
            config: 0,
            calibration: 0,
            mask_enable: 0,
        };
        m.reset();
        m
    }

    fn reset(&mut self) {
        self.config = match self.chip {
            Chip::Ina219 => 0x399F,
            Chip::Ina226 => 0x4127,
        };
        self.calibration = 0;
        self.mask_enable = 0;
    }

    /// The shunt register and whether it clipped.
    fn shunt_raw(&self) -> (i16, bool) {
        let (lsb, range) = match self.chip {
            Chip::Ina219 => (10e-6, 0.32),
            Chip::Ina226 => (2.5e-6, 0.08192),
        };
        let v = self.amps * self.shunt_ohms;
        let clipped = v.abs() > range;
        let raw = (v.clamp(-range, range) / lsb).round();
        (raw.clamp(-32768.0, 32767.0) as i16, clipped)
    }

    /// The bus register's voltage count (INA219: before the shift into bits 15..3).
    fn bus_count(&self) -> u16 {
        let (lsb, max) = match self.chip {
            Chip::Ina219 => (4e-3, 0x1FFF as f64),
            Chip::Ina226 => (1.25e-3, 0x7FFF as f64),
        };
        (self.volts / lsb).round().clamp(0.0, max) as u16
    }

    fn current_raw(&self) -> i64 {
        let (shunt, _) = self.shunt_raw();
        let div = match self.chip {
            Chip::Ina219 => 4096,
            Chip::Ina226 => 2048,
        };
        i64::from(shunt) * i64::from(self.calibration) / div
    }

    fn overflow(&self) -> bool {
        let current = self.current_raw();
        self.shunt_raw().1 || !(-32768..=32767).contains(&current)
    }

    fn register(&self, reg: u8) -> u16 {
        match reg {
            0x00 => self.config,
            0x01 => self.shunt_raw().0 as u16,
            0x02 => match self.chip {
                // Bit 1 CNVR: a conversion is always ready (continuous mode); bit 0 OVF.
                Chip::Ina219 => self.bus_count() << 3 | 0b10 | u16::from(self.overflow()),
                Chip::Ina226 => self.bus_count(),
            },
            0x03 => {
                let current = self.current_raw().clamp(-32768, 32767).unsigned_abs();
                let div = match self.chip {
                    Chip::Ina219 => 5000,
                    Chip::Ina226 => 20000,
                };
                (current * u64::from(self.bus_count()) / div).min(0xFFFF) as u16
            }
            0x04 => self.current_raw().clamp(-32768, 32767) as i16 as u16,
            0x05 => self.calibration,
            0x06 if self.chip == Chip::Ina226 => {
                // Bit 3 CVRF (conversion ready), bit 2 OVF.
                self.mask_enable & 0xFC13 | 0b1000 | u16::from(self.overflow()) << 2
            }
            0xFE if self.chip == Chip::Ina226 => 0x5449,
            0xFF if self.chip == Chip::Ina226 => 0x2260,
            _ => 0,
        }
    }

    fn write_register(&mut self, reg: u8, value: u16) {
        match reg {
            0x00 if value & 0x8000 != 0 => self.reset(),
            0x00 => {
                self.config = match self.chip {
                    Chip::Ina219 => value & 0x3FFF,
                    // Bits 14..12 read 100 whatever is written.
                    Chip::Ina226 => value & 0x0FFF | 0x4000,
                }
            }
            0x05 => {
                self.calibration = match self.chip {
                    Chip::Ina219 => value & 0xFFFE,
                    Chip::Ina226 => value & 0x7FFF,
                }
            }
            0x06 if self.chip == Chip::Ina226 => self.mask_enable = value,
            _ => {}
        }
    }
}

impl ErrorType for Ina2xxModel {
    type Error = Ina2xxBusError;
}

impl I2c for Ina2xxModel {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), Self::Error> {
        if address != self.address {
            return Err(Ina2xxBusError(ErrorKind::NoAcknowledge(
                NoAcknowledgeSource::Address,
            )));
        }
        for op in operations {
            match op {
                Operation::Write(bytes) => match **bytes {
                    [] => {}
                    [reg] => self.pointer = reg,
                    [reg, hi, lo, ..] => {
                        self.pointer = reg;
                        self.write_register(reg, u16::from_be_bytes([hi, lo]));
                    }
                    // A pointer and half a register: the chip keeps the pointer only.
                    [reg, _] => self.pointer = reg,
                },
                Operation::Read(buf) => {
                    let value = self.register(self.pointer).to_be_bytes();
                    for (i, b) in buf.iter_mut().enumerate() {
                        *b = value[i % 2];
                    }
                }
            }
        }
        Ok(())
    }
}

/// On a [`crate::Bus`] with the other chips (a board's battery monitor shares its I2C bus);
/// the volts and amps are set on the model, not from a [`crate::PhysicalState`].
impl crate::BusDevice for Ina2xxModel {
    fn address(&self) -> u8 {
        self.address
    }

    fn transfer(&mut self, operations: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        let address = self.address;
        self.transaction(address, operations).map_err(|e| e.0)
    }

    fn advance(&mut self, _state: &crate::PhysicalState) {}
}
