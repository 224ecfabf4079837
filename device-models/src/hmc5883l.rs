//! HMC5883L register model (datasheet 900405 rev E).
//!
//! Modelled: identity "H43", CONFIG_A output rate (continuous mode) and CONFIG_B gain, MODE
//! continuous / single (back to idle after one measurement) / idle, data registers X, Z, Y
//! big-endian with −4096 for an axis beyond the gain's ±2048 counts, STATUS RDY (set by a new
//! measurement, cleared once the data were read) and LOCK (new data held back from the first
//! data-register read until all six were read), pointer auto-increment (invalid addresses
//! read 0, writes to them are ignored).
//! Not modelled: averaging, self-test bias, high-speed I2C, noise.

use embedded_hal::i2c::{ErrorKind, Operation};

use crate::{BusDevice, Cadence, PhysicalState, Sensed, i2c_model, registers};

pub const ADDRESS: u8 = 0x1E;
const LSB_PER_GAUSS: [f64; 8] = [1370.0, 1090.0, 820.0, 660.0, 440.0, 390.0, 330.0, 230.0];
/// Output rates of CONFIG_A DO = 0..6, Hz.
const RATE_HZ: [f64; 7] = [0.75, 1.5, 3.0, 7.5, 15.0, 30.0, 75.0];

#[derive(Debug, Clone)]
pub struct Hmc5883lModel {
    regs: [u8; 13],
    pointer: u8,
    sensed: Sensed,
    cadence: Cadence,
    /// Data registers read since the lock was taken (bit per register 3..=8).
    read_mask: u8,
    /// A measurement made while locked, placed when the lock is released.
    pending: Option<[u8; 6]>,
}

impl Default for Hmc5883lModel {
    fn default() -> Self {
        Self::new()
    }
}

impl Hmc5883lModel {
    /// Power-on values: 15 Hz, gain 1.3 Ga, single-measurement mode (MODE = 0x01).
    pub fn new() -> Self {
        let mut regs = [0u8; 13];
        regs[0] = 0x10;
        regs[1] = 0x20;
        regs[2] = 0x01;
        regs[10..13].copy_from_slice(b"H43");
        Hmc5883lModel {
            regs,
            pointer: 0,
            sensed: Sensed::default(),
            cadence: Cadence::default(),
            read_mask: 0,
            pending: None,
        }
    }

    pub fn poke(&mut self, register: u8, value: u8) {
        self.regs[usize::from(register) % 13] = value;
    }

    fn mode(&self) -> u8 {
        self.regs[2] & 0x03
    }

    fn locked(&self) -> bool {
        self.read_mask != 0
    }

    fn measure(&mut self) {
        let lsb = LSB_PER_GAUSS[usize::from(self.regs[1] >> 5)];
        let f = self.sensed.state.magnetic_field_gauss;
        let count = |g: f64| {
            let c = (g * lsb).round();
            if (-2048.0..=2047.0).contains(&c) {
                c as i16
            } else {
                -4096
            }
        };
        let (x, y, z) = (count(f[0]), count(f[1]), count(f[2]));
        let mut data = [0u8; 6];
        data[0..2].copy_from_slice(&x.to_be_bytes());
        data[2..4].copy_from_slice(&z.to_be_bytes());
        data[4..6].copy_from_slice(&y.to_be_bytes());
        if self.locked() {
            self.pending = Some(data);
        } else {
            self.place(data);
        }
        if self.mode() == 0x01 {
            self.regs[2] = (self.regs[2] & !0x03) | 0x03;
        }
    }

    fn place(&mut self, data: [u8; 6]) {
        self.regs[3..9].copy_from_slice(&data);
        self.regs[9] |= 0x01;
    }
}

impl registers::Registers for Hmc5883lModel {
    fn pointer(&mut self) -> &mut u8 {
        &mut self.pointer
    }

    fn read_register(&mut self, register: u8) -> u8 {
        let r = usize::from(register);
        if !(3..=8).contains(&r) {
            return self.regs.get(r).copied().unwrap_or(0);
        }
        let v = self.regs[r];
        self.read_mask |= 1 << (r - 3);
        self.regs[9] |= 0x02;
        if self.read_mask == 0x3F {
            self.read_mask = 0;
            self.regs[9] &= !0x03;
            if let Some(data) = self.pending.take() {
                self.place(data);
            }
        }
        v
    }

    fn write_register(&mut self, register: u8, value: u8) {
        match register {
            0..=1 => self.regs[usize::from(register)] = value,
            2 => {
                self.regs[2] = value;
                let period = 1e6 / RATE_HZ[usize::from((self.regs[0] >> 2) & 7).min(6)];
                // Single mode measures at once (6 ms); continuous starts its cadence now.
                let first = if value & 3 == 1 { 6000.0 } else { period };
                self.cadence.restart(self.sensed.time_us, first);
            }
            _ => {}
        }
    }

    fn next(&self, register: u8, _reading: bool) -> u8 {
        // The L part's datasheet: plain increment (the older HMC5883's roll-backs 9 → 3 and
        // 12 → 0 are not in it); past 12 the addresses are invalid and read 0.
        register.wrapping_add(1)
    }
}

impl BusDevice for Hmc5883lModel {
    fn address(&self) -> u8 {
        ADDRESS
    }

    fn transfer(&mut self, operations: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        registers::transfer(self, operations)
    }

    fn advance(&mut self, state: &PhysicalState) {
        self.sensed.update(state);
        let period = 1e6 / RATE_HZ[usize::from((self.regs[0] >> 2) & 7).min(6)];
        // Only the newest of the measurements due survives in the registers.
        if self.mode() <= 1 && self.cadence.due(self.sensed.time_us, period) > 0 {
            self.measure();
        }
    }
}

i2c_model!(Hmc5883lModel);
