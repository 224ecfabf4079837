//! The I2C chip drivers' one error type, and the one place a bus error becomes it.
//!
//! Every variant names the chip and its bus address, so a board start-up that fails says which
//! device was wrong ("MS5611 at 0x77: PROM CRC-4 ..."), not only that something was.

use core::fmt;

use embedded_hal::i2c::{Error as _, ErrorKind, I2c};

/// Which chip an error is about (printed as the datasheet names it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chip {
    Mpu6050,
    Ms5611,
    Hmc5883l,
    Qmc5883l,
    Pca9685,
}

impl fmt::Display for Chip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Chip::Mpu6050 => "MPU6050",
            Chip::Ms5611 => "MS5611",
            Chip::Hmc5883l => "HMC5883L",
            Chip::Qmc5883l => "QMC5883L",
            Chip::Pca9685 => "PCA9685",
        })
    }
}

/// What went wrong talking to an I2C chip. Not generic over the bus error: the bus error's
/// kind and its debug text are kept, so the board shell can hold any driver's error as one type.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    #[error("{chip} at 0x{address:02x}: I2C transfer failed: {kind} ({detail})")]
    Bus {
        chip: Chip,
        address: u8,
        kind: ErrorKind,
        detail: String,
    },
    #[error(
        "{chip} at 0x{address:02x}: identity register 0x{register:02x} reads {found}, expected {expected} (wrong chip or wrong address)"
    )]
    Identity {
        chip: Chip,
        address: u8,
        register: u8,
        found: String,
        expected: String,
    },
    #[error(
        "{chip} at 0x{address:02x}: PROM CRC-4 is 0x{computed:x} over the coefficients but the PROM stores 0x{stored:x} (corrupt calibration)"
    )]
    Crc {
        chip: Chip,
        address: u8,
        stored: u8,
        computed: u8,
    },
    #[error(
        "{chip} at 0x{address:02x}: register 0x{register:02x} reads back 0x{found:02x} after writing 0x{wrote:02x} (configuration did not take)"
    )]
    Readback {
        chip: Chip,
        address: u8,
        register: u8,
        wrote: u8,
        found: u8,
    },
    #[error(
        "{chip} at 0x{address:02x}: FIFO overflowed (INT_STATUS FIFO_OFLOW): samples were lost; the FIFO was reset"
    )]
    FifoOverflow { chip: Chip, address: u8 },
    #[error(
        "{chip} at 0x{address:02x}: FIFO_COUNT reads {count}, more than the 1024-byte FIFO holds"
    )]
    FifoCount { chip: Chip, address: u8, count: u16 },
    #[error(
        "{chip} at 0x{address:02x}: measurement overflow on the {axis} axis (field beyond the range)"
    )]
    Overflow {
        chip: Chip,
        address: u8,
        axis: &'static str,
    },
    #[error("{chip} at 0x{address:02x}: {what}")]
    Implausible {
        chip: Chip,
        address: u8,
        what: String,
    },
    #[error("{chip}: invalid configuration: {reason}")]
    Config { chip: Chip, reason: String },
}

/// A chip at an address on a bus: the register reads and writes every driver makes, each
/// failure turned into an [`Error`] that names the chip.
#[derive(Debug)]
pub(crate) struct Device<I> {
    pub i2c: I,
    pub address: u8,
    pub chip: Chip,
}

impl<I: I2c> Device<I> {
    pub fn new(i2c: I, address: u8, chip: Chip) -> Self {
        Device { i2c, address, chip }
    }

    fn bus(&self, e: I::Error) -> Error {
        Error::Bus {
            chip: self.chip,
            address: self.address,
            kind: e.kind(),
            detail: format!("{e:?}"),
        }
    }

    /// One write transfer of raw bytes (a register pointer and the data after it).
    pub fn write(&mut self, bytes: &[u8]) -> Result<(), Error> {
        let address = self.address;
        self.i2c.write(address, bytes).map_err(|e| self.bus(e))
    }

    pub fn write_reg(&mut self, register: u8, value: u8) -> Result<(), Error> {
        self.write(&[register, value])
    }

    /// A burst read from `register` on (the chip's auto-increment does the rest).
    pub fn read_regs(&mut self, register: u8, buf: &mut [u8]) -> Result<(), Error> {
        let address = self.address;
        self.i2c
            .write_read(address, &[register], buf)
            .map_err(|e| self.bus(e))
    }

    pub fn read_reg(&mut self, register: u8) -> Result<u8, Error> {
        let mut b = [0];
        self.read_regs(register, &mut b)?;
        Ok(b[0])
    }

    /// Write a register and read it back: a chip that does not keep what it was told is not
    /// the chip the driver thinks it talks to, or not a working one.
    pub fn write_checked(&mut self, register: u8, value: u8) -> Result<(), Error> {
        self.write_reg(register, value)?;
        self.expect_reg(register, value)
    }

    /// Read a register and compare it with what was written.
    pub fn expect_reg(&mut self, register: u8, wrote: u8) -> Result<(), Error> {
        let found = self.read_reg(register)?;
        if found != wrote {
            return Err(Error::Readback {
                chip: self.chip,
                address: self.address,
                register,
                wrote,
                found,
            });
        }
        Ok(())
    }

    pub fn identity(&self, register: u8, found: &[u8], expected: &[u8]) -> Result<(), Error> {
        if found == expected {
            return Ok(());
        }
        let hex = |b: &[u8]| {
            b.iter()
                .map(|x| format!("0x{x:02x}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        Err(Error::Identity {
            chip: self.chip,
            address: self.address,
            register,
            found: hex(found),
            expected: hex(expected),
        })
    }

    pub fn implausible(&self, what: String) -> Error {
        Error::Implausible {
            chip: self.chip,
            address: self.address,
            what,
        }
    }

    pub fn overflow(&self, axis: &'static str) -> Error {
        Error::Overflow {
            chip: self.chip,
            address: self.address,
            axis,
        }
    }
}
