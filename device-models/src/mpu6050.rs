//! MPU-6050 register model (register map RM-MPU-6000A-00 rev 4.2).
//!
//! Modelled: WHO_AM_I, DEVICE_RESET to the power-on values (SLEEP set), SLEEP, the full-scale
//! selections of GYRO_CONFIG / ACCEL_CONFIG, the sample rate (8 kHz or 1 kHz gyro output rate
//! by DLPF_CFG, divided by 1 + SMPLRT_DIV), the data registers updated at that rate, the
//! 1024-byte FIFO filled at that rate with the FIFO_EN selection in register order (oldest
//! bytes overwritten when full, FIFO_OFLOW_INT set in INT_STATUS if enabled in INT_ENABLE,
//! INT_STATUS cleared on read), USER_CTRL FIFO_EN / FIFO_RESET, FIFO_COUNT, FIFO_R_W (reads
//! pop without moving the pointer; an empty FIFO repeats the last byte), INT_PIN_CFG bypass,
//! and register auto-increment everywhere else. Not modelled: the filter's response (samples
//! are the state at the last `advance`), noise, self-test, the DMP, the auxiliary I2C master,
//! FSYNC, interrupts on the INT pin.

use std::collections::VecDeque;

use embedded_hal::i2c::{ErrorKind, Operation};

use crate::{BusDevice, Cadence, PhysicalState, Sensed, i2c_model, registers};

pub const WHO_AM_I: u8 = 0x75;
const SMPLRT_DIV: u8 = 0x19;
const CONFIG: u8 = 0x1A;
const GYRO_CONFIG: u8 = 0x1B;
const ACCEL_CONFIG: u8 = 0x1C;
const FIFO_EN: u8 = 0x23;
const INT_PIN_CFG: u8 = 0x37;
const INT_ENABLE: u8 = 0x38;
const INT_STATUS: u8 = 0x3A;
const ACCEL_XOUT_H: u8 = 0x3B;
const USER_CTRL: u8 = 0x6A;
const PWR_MGMT_1: u8 = 0x6B;
const FIFO_COUNT_H: u8 = 0x72;
const FIFO_COUNT_L: u8 = 0x73;
const FIFO_R_W: u8 = 0x74;

const FIFO_CAPACITY: usize = 1024;
const G: f64 = 9.80665;

#[derive(Debug, Clone)]
pub struct Mpu6050Model {
    address: u8,
    regs: [u8; 128],
    pointer: u8,
    fifo: VecDeque<u8>,
    last_fifo_byte: u8,
    sensed: Sensed,
    /// The sample clock (restarted on a rate change or wake-up).
    cadence: Cadence,
}

impl Mpu6050Model {
    /// A chip at `address` (0x68 or 0x69) after power-on: asleep, all defaults.
    pub fn new(address: u8) -> Self {
        let mut m = Mpu6050Model {
            address,
            regs: [0; 128],
            pointer: 0,
            fifo: VecDeque::with_capacity(FIFO_CAPACITY),
            last_fifo_byte: 0,
            sensed: Sensed::default(),
            cadence: Cadence::default(),
        };
        m.power_on_reset();
        m
    }

    fn power_on_reset(&mut self) {
        self.regs = [0; 128];
        self.regs[PWR_MGMT_1 as usize] = 0x40;
        self.regs[WHO_AM_I as usize] = 0x68;
        self.fifo.clear();
    }

    /// The sample rate in effect, Hz.
    pub fn sample_rate_hz(&self) -> f64 {
        let dlpf = self.regs[CONFIG as usize] & 0x07;
        let base = if dlpf == 0 || dlpf == 7 {
            8000.0
        } else {
            1000.0
        };
        base / (1.0 + f64::from(self.regs[SMPLRT_DIV as usize]))
    }

    pub fn asleep(&self) -> bool {
        self.regs[PWR_MGMT_1 as usize] & 0x40 != 0
    }

    pub fn fifo_len(&self) -> usize {
        self.fifo.len()
    }

    /// Put a value straight into a register, bypassing the bus (tests: a chip that answers
    /// a wrong WHO_AM_I, a corrupted configuration).
    pub fn poke(&mut self, register: u8, value: u8) {
        self.regs[usize::from(register & 0x7F)] = value;
    }

    fn lsb_per_g(&self) -> f64 {
        16384.0 / f64::from(1u16 << ((self.regs[ACCEL_CONFIG as usize] >> 3) & 3))
    }

    fn lsb_per_dps(&self) -> f64 {
        // The datasheet's table, not 131/2^FS_SEL: ±2000 °/s is 16.4, not 16.375.
        [131.0, 65.5, 32.8, 16.4][usize::from((self.regs[GYRO_CONFIG as usize] >> 3) & 3)]
    }

    /// The 14 data-register bytes (accel, temperature, gyro) for the current state.
    fn measurement(&self) -> [u8; 14] {
        let clamp = |x: f64| x.round().clamp(-32768.0, 32767.0) as i16;
        let s = &self.sensed.state;
        let mut out = [0u8; 14];
        for i in 0..3 {
            let a = clamp(s.specific_force_mps2[i] / G * self.lsb_per_g());
            let w = clamp(s.body_rate_rads[i].to_degrees() * self.lsb_per_dps());
            out[2 * i..2 * i + 2].copy_from_slice(&a.to_be_bytes());
            out[8 + 2 * i..10 + 2 * i].copy_from_slice(&w.to_be_bytes());
        }
        let t = clamp((s.temperature_c - 36.53) * 340.0);
        out[6..8].copy_from_slice(&t.to_be_bytes());
        out
    }

    fn sample(&mut self) {
        let m = self.measurement();
        self.regs[ACCEL_XOUT_H as usize..ACCEL_XOUT_H as usize + 14].copy_from_slice(&m);
        self.regs[INT_STATUS as usize] |= 0x01 & self.regs[INT_ENABLE as usize];
        let fifo_on = self.regs[USER_CTRL as usize] & 0x40 != 0;
        if !fifo_on {
            return;
        }
        let en = self.regs[FIFO_EN as usize];
        // Register order: ACCEL (bit 3), TEMP (bit 7), XG, YG, ZG (bits 6, 5, 4).
        let push = |range: core::ops::Range<usize>, fifo: &mut VecDeque<u8>| -> bool {
            let mut overflowed = false;
            for &b in &m[range] {
                if fifo.len() == FIFO_CAPACITY {
                    fifo.pop_front();
                    overflowed = true;
                }
                fifo.push_back(b);
            }
            overflowed
        };
        let mut overflow = false;
        for (bit, range) in [(3, 0..6), (7, 6..8), (6, 8..10), (5, 10..12), (4, 12..14)] {
            if en & (1 << bit) != 0 {
                overflow |= push(range, &mut self.fifo);
            }
        }
        if overflow {
            self.regs[INT_STATUS as usize] |= 0x10 & self.regs[INT_ENABLE as usize];
        }
    }
}

impl registers::Registers for Mpu6050Model {
    fn pointer(&mut self) -> &mut u8 {
        &mut self.pointer
    }

    fn read_register(&mut self, register: u8) -> u8 {
        match register {
            INT_STATUS => core::mem::take(&mut self.regs[INT_STATUS as usize]),
            FIFO_COUNT_H => (self.fifo.len() >> 8) as u8,
            FIFO_COUNT_L => self.fifo.len() as u8,
            FIFO_R_W => {
                if let Some(b) = self.fifo.pop_front() {
                    self.last_fifo_byte = b;
                }
                self.last_fifo_byte
            }
            r if r < 0x80 => self.regs[r as usize],
            _ => 0,
        }
    }

    fn write_register(&mut self, register: u8, value: u8) {
        match register {
            WHO_AM_I | INT_STATUS | FIFO_COUNT_H | FIFO_COUNT_L => {}
            0x3B..=0x60 => {} // sensor and external-sensor data: read-only
            PWR_MGMT_1 if value & 0x80 != 0 => self.power_on_reset(),
            SMPLRT_DIV | CONFIG | PWR_MGMT_1 => {
                self.regs[register as usize] = value;
                self.cadence
                    .restart(self.sensed.time_us, 1e6 / self.sample_rate_hz());
            }
            USER_CTRL => {
                // FIFO_RESET clears the FIFO while it is disabled, and clears itself.
                if value & 0x04 != 0 && self.regs[USER_CTRL as usize] & 0x40 == 0 {
                    self.fifo.clear();
                }
                self.regs[USER_CTRL as usize] = value & !0x07;
            }
            FIFO_R_W => {}
            r if r < 0x80 => self.regs[r as usize] = value,
            _ => {}
        }
    }

    fn next(&self, register: u8, _reading: bool) -> u8 {
        if register == FIFO_R_W {
            FIFO_R_W
        } else {
            register.wrapping_add(1) & 0x7F
        }
    }
}

impl BusDevice for Mpu6050Model {
    fn address(&self) -> u8 {
        self.address
    }

    fn transfer(&mut self, operations: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        registers::transfer(self, operations)
    }

    fn advance(&mut self, state: &PhysicalState) {
        self.sensed.update(state);
        let t = self.sensed.time_us;
        let period_us = 1e6 / self.sample_rate_hz();
        if self.asleep() {
            self.cadence.restart(t, period_us);
            return;
        }
        let due = self.cadence.due(t, period_us);
        // A caller stepping slower than the FIFO fills: only the last FIFO's worth of samples
        // can survive, so only those are made (the overflow flag is still raised).
        for _ in 0..due.min(FIFO_CAPACITY as u64 + 1) {
            self.sample();
        }
    }

    fn bypass_enabled(&self) -> bool {
        self.regs[INT_PIN_CFG as usize] & 0x02 != 0 && self.regs[USER_CTRL as usize] & 0x20 == 0
    }
}

i2c_model!(Mpu6050Model);
