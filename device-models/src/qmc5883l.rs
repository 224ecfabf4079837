//! QMC5883L register model (QST datasheet rev C).
//!
//! Modelled: chip ID 0xFF at 0x0D, CONTROL_1 mode (standby / continuous), output rate and
//! range (12000 or 3000 LSB per gauss), data X, Y, Z little-endian saturated at the i16 limits
//! with STATUS OVL set while out of range, DRDY (set by a measurement, cleared by reading any
//! data register), DOR (a measurement overwrote unread data; cleared by reading the data),
//! CONTROL_2 SOFT_RST and ROL_PNT (pointer rolls over from 0x06 to 0x00), auto-increment
//! elsewhere. Not modelled: oversampling, the temperature registers' offset, noise.

use embedded_hal::i2c::{ErrorKind, Operation};

use crate::{BusDevice, Cadence, PhysicalState, Sensed, i2c_model, registers};

pub const ADDRESS: u8 = 0x0D;
const RATE_HZ: [f64; 4] = [10.0, 50.0, 100.0, 200.0];

#[derive(Debug, Clone)]
pub struct Qmc5883lModel {
    regs: [u8; 14],
    pointer: u8,
    sensed: Sensed,
    cadence: Cadence,
    /// Data registers read since the last measurement.
    unread: bool,
}

impl Default for Qmc5883lModel {
    fn default() -> Self {
        Self::new()
    }
}

impl Qmc5883lModel {
    pub fn new() -> Self {
        let mut m = Qmc5883lModel {
            regs: [0; 14],
            pointer: 0,
            sensed: Sensed::default(),
            cadence: Cadence::default(),
            unread: false,
        };
        m.soft_reset();
        m
    }

    fn soft_reset(&mut self) {
        self.regs = [0; 14];
        self.regs[0x0D] = 0xFF;
        self.unread = false;
    }

    pub fn poke(&mut self, register: u8, value: u8) {
        self.regs[usize::from(register) % 14] = value;
    }

    fn continuous(&self) -> bool {
        self.regs[0x09] & 0x03 == 0x01
    }

    fn period_us(&self) -> f64 {
        1e6 / RATE_HZ[usize::from((self.regs[0x09] >> 2) & 3)]
    }

    fn measure(&mut self) {
        let lsb = if (self.regs[0x09] >> 4) & 3 == 1 {
            3000.0
        } else {
            12000.0
        };
        let mut overflow = false;
        for (i, g) in self.sensed.state.magnetic_field_gauss.iter().enumerate() {
            let c = (g * lsb).round();
            overflow |= !(-32768.0..=32767.0).contains(&c);
            let v = c.clamp(-32768.0, 32767.0) as i16;
            self.regs[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes());
        }
        let mut status = self.regs[0x06] | 0x01;
        if self.unread {
            status |= 0x04;
        }
        status = if overflow {
            status | 0x02
        } else {
            status & !0x02
        };
        self.regs[0x06] = status;
        self.unread = true;
    }
}

impl registers::Registers for Qmc5883lModel {
    fn pointer(&mut self) -> &mut u8 {
        &mut self.pointer
    }

    fn read_register(&mut self, register: u8) -> u8 {
        let r = usize::from(register);
        if r <= 5 {
            self.regs[0x06] &= !0x05;
            self.unread = false;
        }
        self.regs.get(r).copied().unwrap_or(0)
    }

    fn write_register(&mut self, register: u8, value: u8) {
        match register {
            0x09 => {
                self.regs[0x09] = value;
                self.cadence.restart(self.sensed.time_us, self.period_us());
            }
            0x0A if value & 0x80 != 0 => self.soft_reset(),
            0x0A => self.regs[0x0A] = value,
            0x0B => self.regs[0x0B] = value,
            _ => {}
        }
    }

    fn next(&self, register: u8, _reading: bool) -> u8 {
        let roll = self.regs[0x0A] & 0x40 != 0;
        match register {
            0x06 if roll => 0x00,
            r if r >= 0x0D => 0x00,
            r => r + 1,
        }
    }
}

impl BusDevice for Qmc5883lModel {
    fn address(&self) -> u8 {
        ADDRESS
    }

    fn transfer(&mut self, operations: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        registers::transfer(self, operations)
    }

    fn advance(&mut self, state: &PhysicalState) {
        self.sensed.update(state);
        if !self.continuous() {
            return;
        }
        let due = self.cadence.due(self.sensed.time_us, self.period_us());
        // More than one due: the earlier ones overwrote each other unread.
        if due >= 2 && !self.unread {
            self.measure();
        }
        if due >= 1 {
            self.measure();
        }
    }
}

i2c_model!(Qmc5883lModel);
