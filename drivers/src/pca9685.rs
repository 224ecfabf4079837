//! NXP PCA9685 16-channel 12-bit PWM controller over I2C (datasheet rev 4), driving ESCs.
//!
//! Own driver rather than the `pwm-pca9685` crate: that crate (1.0, embedded-hal 1.0) takes
//! counts, not pulse widths, so the µs → counts scaling that depends on the prescale would
//! live outside it anyway; it writes MODE1 and PRE_SCALE without reading them back, so a chip
//! that is absent behind a bus that acknowledges, or a PRE_SCALE write lost because the
//! oscillator was running, goes unnoticed; and it pulls `maybe-async-cfg` and `nb` in for an
//! async mode a 400 Hz Linux loop does not use. What is needed is ~150 lines: MODE1 SLEEP →
//! PRE_SCALE → wake → RESTART (datasheet §7.3.1.1), auto-increment, LEDn at 0x06 + 4n.

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;

use crate::error::{Chip, Device, Error};

pub const DEFAULT_ADDRESS: u8 = 0x40;
/// The internal oscillator, Hz.
pub const INTERNAL_OSCILLATOR_HZ: f64 = 25e6;
pub const CHANNELS: usize = 16;
/// Counts per PWM period.
pub const COUNTS: u16 = 4096;

pub mod reg {
    pub const MODE1: u8 = 0x00;
    pub const MODE2: u8 = 0x01;
    pub const LED0_ON_L: u8 = 0x06;
    pub const ALL_LED_ON_L: u8 = 0xFA;
    pub const ALL_LED_OFF_H: u8 = 0xFD;
    pub const PRE_SCALE: u8 = 0xFE;
}

/// MODE1 bits.
pub const RESTART: u8 = 0x80;
pub const AI: u8 = 0x20;
pub const SLEEP: u8 = 0x10;
/// MODE2 OUTDRV: totem-pole outputs, what an ESC's signal input wants.
pub const OUTDRV: u8 = 0x04;
/// LEDn_ON_H / LEDn_OFF_H bit 4: full on / full off.
pub const FULL: u8 = 0x10;

/// LEDn_ON_L of channel `n`.
pub fn led_on_l(channel: u8) -> u8 {
    reg::LED0_ON_L + 4 * channel
}

/// PRE_SCALE for a PWM frequency: round(osc / (4096 · f)) − 1 (datasheet eq. 1); the chip
/// accepts 3..=255, about 24..1526 Hz on the internal oscillator.
pub fn prescale(oscillator_hz: f64, pwm_hz: f64) -> Result<u8, Error> {
    let value = (oscillator_hz / (f64::from(COUNTS) * pwm_hz)).round() - 1.0;
    if !(3.0..=255.0).contains(&value) {
        return Err(Error::Config {
            chip: Chip::Pca9685,
            reason: format!(
                "{pwm_hz} Hz needs PRE_SCALE {value}, outside 3..=255 (about 24..1526 Hz)"
            ),
        });
    }
    Ok(value as u8)
}

/// The PWM frequency a prescale actually gives, Hz.
pub fn frequency_hz(oscillator_hz: f64, prescale: u8) -> f64 {
    oscillator_hz / (f64::from(COUNTS) * (f64::from(prescale) + 1.0))
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    pub address: u8,
    pub pwm_hz: f64,
    /// Measured oscillator frequency: boards' 25 MHz parts run a few % off, which moves
    /// every pulse width by as much; calibrate with a scope and put the figure here.
    pub oscillator_hz: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            address: DEFAULT_ADDRESS,
            pwm_hz: 400.0,
            oscillator_hz: INTERNAL_OSCILLATOR_HZ,
        }
    }
}

#[derive(Debug)]
pub struct Pca9685<I> {
    dev: Device<I>,
    oscillator_hz: f64,
    prescale: u8,
}

impl<I: I2c> Pca9685<I> {
    /// Sleep with every output off, set and read back the prescale, wake, wait the 500 µs the
    /// oscillator needs, restart. Outputs stay off until a pulse is written.
    pub fn new(i2c: I, config: Config, delay: &mut impl DelayNs) -> Result<Self, Error> {
        let prescale = prescale(config.oscillator_hz, config.pwm_hz)?;
        let mut dev = Device::new(i2c, config.address, Chip::Pca9685);
        // PRE_SCALE is only written while SLEEP is set; MODE1 read back is the identity check
        // this chip allows (it has no ID register).
        dev.write_reg(reg::MODE1, SLEEP | AI)?;
        // RESTART reads 1 if PWM was running when SLEEP was set (a previous run): not an error.
        let mode1 = dev.read_reg(reg::MODE1)?;
        if mode1 & !RESTART != SLEEP | AI {
            return Err(Error::Readback {
                chip: Chip::Pca9685,
                address: config.address,
                register: reg::MODE1,
                wrote: SLEEP | AI,
                found: mode1,
            });
        }
        dev.write_checked(reg::MODE2, OUTDRV)?;
        dev.write(&[reg::ALL_LED_ON_L, 0, 0, 0, FULL])?;
        dev.write_checked(reg::PRE_SCALE, prescale)?;
        dev.write_reg(reg::MODE1, AI)?;
        delay.delay_us(500);
        let mode1 = dev.read_reg(reg::MODE1)?;
        if mode1 & RESTART != 0 {
            // PWM was running before the sleep: writing RESTART resumes it (§7.3.1.1).
            dev.write_reg(reg::MODE1, AI | RESTART)?;
        }
        let mode1 = dev.read_reg(reg::MODE1)?;
        if mode1 & (SLEEP | AI | RESTART) != AI {
            return Err(Error::Readback {
                chip: Chip::Pca9685,
                address: config.address,
                register: reg::MODE1,
                wrote: AI,
                found: mode1,
            });
        }
        Ok(Pca9685 {
            dev,
            oscillator_hz: config.oscillator_hz,
            prescale,
        })
    }

    pub fn prescale(&self) -> u8 {
        self.prescale
    }

    /// The PWM frequency in effect, Hz.
    pub fn frequency_hz(&self) -> f64 {
        frequency_hz(self.oscillator_hz, self.prescale)
    }

    /// One PWM period, µs.
    pub fn period_us(&self) -> f64 {
        1e6 / self.frequency_hz()
    }

    /// OFF count for a pulse width (ON at count 0); a pulse of a whole period or more is an
    /// error, not a full-on output.
    pub fn counts(&self, pulse_us: f64) -> Result<u16, Error> {
        let period = self.period_us();
        if !(0.0..period).contains(&pulse_us) {
            return Err(Error::Config {
                chip: Chip::Pca9685,
                reason: format!("pulse {pulse_us} µs outside 0..{period:.0} µs (one period)"),
            });
        }
        Ok(((pulse_us / period * f64::from(COUNTS)).round() as u16).min(COUNTS - 1))
    }

    /// Set channels `first..first + pulses.len()` in one auto-increment burst.
    pub fn set_pulses_us(&mut self, first: u8, pulses: &[f64]) -> Result<(), Error> {
        if usize::from(first) + pulses.len() > CHANNELS {
            return Err(Error::Config {
                chip: Chip::Pca9685,
                reason: format!(
                    "channels {first}..{} beyond 0..15",
                    usize::from(first) + pulses.len()
                ),
            });
        }
        let mut burst = Vec::with_capacity(1 + 4 * pulses.len());
        burst.push(led_on_l(first));
        for &us in pulses {
            let off = self.counts(us)?;
            let [hi, lo] = off.to_be_bytes();
            burst.extend_from_slice(&[0, 0, lo, hi]);
        }
        self.dev.write(&burst)
    }

    pub fn set_pulse_us(&mut self, channel: u8, pulse_us: f64) -> Result<(), Error> {
        self.set_pulses_us(channel, &[pulse_us])
    }

    /// One channel held low (LEDn_OFF_H full off).
    pub fn channel_off(&mut self, channel: u8) -> Result<(), Error> {
        if usize::from(channel) >= CHANNELS {
            return Err(Error::Config {
                chip: Chip::Pca9685,
                reason: format!("channel {channel} beyond 0..15"),
            });
        }
        self.dev.write(&[led_on_l(channel), 0, 0, 0, FULL])
    }

    /// Every output held low at once (ALL_LED_OFF_H full off): motors off.
    pub fn all_off(&mut self) -> Result<(), Error> {
        self.dev.write_reg(reg::ALL_LED_OFF_H, FULL)
    }

    pub fn release(self) -> I {
        self.dev.i2c
    }
}
