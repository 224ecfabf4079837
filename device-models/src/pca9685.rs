//! PCA9685 register model (NXP datasheet rev 4), read back as pulse widths.
//!
//! Modelled: power-on values (MODE1 = 0x11: SLEEP and ALLCALL; MODE2 = 0x04; PRE_SCALE = 30;
//! every LEDn_OFF_H full off), MODE1 AI (without it the pointer stays put), SLEEP (outputs
//! stop), RESTART (set when SLEEP is written while PWM runs; after wake-up the outputs stay
//! stopped until a 1 is written to RESTART), PRE_SCALE writable only while asleep (floor 3),
//! LEDn_ON/OFF at 0x06 + 4n with the full-on / full-off bits (full off wins), ALL_LED_ON/OFF
//! at 0xFA..0xFD written to every channel and read as 0. Not modelled: the 500 µs oscillator
//! start-up, the external clock, output inversion, subaddresses and ALLCALL, OE.

use embedded_hal::i2c::{ErrorKind, Operation};

use crate::{BusDevice, PhysicalState, i2c_model, registers};

pub const DEFAULT_ADDRESS: u8 = 0x40;
const MODE1: u8 = 0x00;
const PRE_SCALE: u8 = 0xFE;
const RESTART: u8 = 0x80;
const AI: u8 = 0x20;
const SLEEP: u8 = 0x10;

#[derive(Debug, Clone)]
pub struct Pca9685Model {
    address: u8,
    regs: [u8; 256],
    pointer: u8,
    /// PWM generation is running (awake, and restarted if a restart was pending).
    running: bool,
    oscillator_hz: f64,
}

impl Pca9685Model {
    pub fn new(address: u8) -> Self {
        let mut regs = [0u8; 256];
        regs[0x00] = 0x11;
        regs[0x01] = 0x04;
        regs[PRE_SCALE as usize] = 0x1E;
        for ch in 0..16 {
            regs[0x06 + 4 * ch + 3] = 0x10;
        }
        Pca9685Model {
            address,
            regs,
            pointer: 0,
            running: false,
            oscillator_hz: 25e6,
        }
    }

    pub fn prescale(&self) -> u8 {
        self.regs[PRE_SCALE as usize]
    }

    pub fn asleep(&self) -> bool {
        self.regs[MODE1 as usize] & SLEEP != 0
    }

    /// The PWM frequency in effect, Hz.
    pub fn frequency_hz(&self) -> f64 {
        self.oscillator_hz / (4096.0 * (f64::from(self.prescale()) + 1.0))
    }

    /// The high time of channel `n`'s output, µs: 0 when full off, asleep or not restarted.
    pub fn pulse_width_us(&self, channel: usize) -> f64 {
        let base = 0x06 + 4 * channel;
        let r = &self.regs[base..base + 4];
        let on = u16::from_le_bytes([r[0], r[1] & 0x0F]);
        let off = u16::from_le_bytes([r[2], r[3] & 0x0F]);
        let period_us = 1e6 / self.frequency_hz();
        if !self.running || r[3] & 0x10 != 0 {
            0.0
        } else if r[1] & 0x10 != 0 {
            period_us
        } else {
            f64::from((off + 4096 - on) % 4096) / 4096.0 * period_us
        }
    }

    /// Every channel's pulse width, µs.
    pub fn pulse_widths_us(&self) -> [f64; 16] {
        core::array::from_fn(|ch| self.pulse_width_us(ch))
    }
}

impl registers::Registers for Pca9685Model {
    fn pointer(&mut self) -> &mut u8 {
        &mut self.pointer
    }

    fn read_register(&mut self, register: u8) -> u8 {
        match register {
            0xFA..=0xFD => 0,
            r => self.regs[usize::from(r)],
        }
    }

    fn write_register(&mut self, register: u8, value: u8) {
        match register {
            MODE1 => {
                let old = self.regs[0];
                let mut new = value & !RESTART;
                if value & SLEEP != 0 {
                    if self.running {
                        new |= RESTART;
                    } else {
                        new |= old & RESTART;
                    }
                    self.running = false;
                } else if old & RESTART != 0 {
                    // Awake with a restart pending: writing 1 to RESTART resumes and clears it.
                    if value & RESTART != 0 {
                        self.running = true;
                    } else {
                        new |= RESTART;
                    }
                } else {
                    self.running = true;
                }
                self.regs[0] = new;
            }
            PRE_SCALE => {
                if self.asleep() {
                    self.regs[PRE_SCALE as usize] = value.max(3);
                }
            }
            0xFA..=0xFD => {
                let offset = usize::from(register - 0xFA);
                for ch in 0..16 {
                    self.regs[0x06 + 4 * ch + offset] = value;
                }
            }
            0x46..=0xF9 => {} // reserved
            r => self.regs[usize::from(r)] = value,
        }
    }

    fn next(&self, register: u8, _reading: bool) -> u8 {
        if self.regs[0] & AI == 0 {
            register
        } else {
            register.wrapping_add(1)
        }
    }
}

impl BusDevice for Pca9685Model {
    fn address(&self) -> u8 {
        self.address
    }

    fn transfer(&mut self, operations: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        registers::transfer(self, operations)
    }

    fn advance(&mut self, _state: &PhysicalState) {}
}

i2c_model!(Pca9685Model);
