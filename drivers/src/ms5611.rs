//! TE MEAS MS5611-01BA03 barometer over I2C (datasheet DA5611-01BA03, application note AN520).
//!
//! The chip converts on command and its conversions take up to 9.04 ms (OSR 4096), longer than
//! a 400 Hz loop's 2.5 ms: [`Ms5611::poll`] is a state machine the loop calls with the current
//! time; it starts a conversion, returns at once, and reads the result on a later call once the
//! datasheet's maximum conversion time has passed. The PROM's calibration is checked with the
//! CRC-4 of AN520 before a single value is computed from it.

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;

use crate::error::{Chip, Device, Error};

/// CSB low: 0x77 (0x76 with CSB high).
pub const DEFAULT_ADDRESS: u8 = 0x77;

pub const CMD_RESET: u8 = 0x1E;
pub const CMD_CONVERT_D1: u8 = 0x40;
pub const CMD_CONVERT_D2: u8 = 0x50;
pub const CMD_ADC_READ: u8 = 0x00;
pub const CMD_PROM_READ: u8 = 0xA0;

/// Oversampling ratio: resolution against conversion time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Osr {
    Osr256 = 0,
    Osr512 = 1,
    Osr1024 = 2,
    Osr2048 = 3,
    Osr4096 = 4,
}

impl Osr {
    /// The command offset added to 0x40 / 0x50.
    pub fn command_offset(self) -> u8 {
        2 * self as u8
    }

    /// The datasheet's maximum conversion time, µs.
    pub fn max_conversion_us(self) -> u64 {
        match self {
            Osr::Osr256 => 600,
            Osr::Osr512 => 1170,
            Osr::Osr1024 => 2280,
            Osr::Osr2048 => 4540,
            Osr::Osr4096 => 9040,
        }
    }
}

/// The factory calibration C1..C6 (PROM words 1..6).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Calibration {
    pub c: [u16; 6],
}

/// The CRC-4 of AN520 over the eight PROM words (the CRC nibble in word 7 masked out).
pub fn crc4(prom: &[u16; 8]) -> u8 {
    let mut words = *prom;
    words[7] &= 0xFF00;
    let mut rem: u16 = 0;
    for cnt in 0..16 {
        let w = words[cnt >> 1];
        rem ^= if cnt % 2 == 1 { w & 0x00FF } else { w >> 8 };
        for _ in 0..8 {
            rem = if rem & 0x8000 != 0 {
                (rem << 1) ^ 0x3000
            } else {
                rem << 1
            };
        }
    }
    ((rem >> 12) & 0x000F) as u8
}

/// One compensated reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    /// Static pressure, Pa (the chip's 0.01 mbar unit).
    pub pressure_pa: f64,
    /// Temperature, °C.
    pub temperature_c: f64,
    /// The time of the call that finished the pressure conversion, µs (the caller's clock).
    pub time_us: u64,
    /// The time of the call that started it (the D1 command), µs: the pressure is the air's
    /// then (see [`BaroSample::age_us`]).
    pub conversion_start_us: u64,
}

impl BaroSample {
    /// The pressure's age at `now_us`, µs: from the D1 command, not the conversion's middle.
    /// The driver knows that instant exactly (it sent the command) and the device model, as
    /// ArduPilot's SIM_MS5611, takes the pressure there; the chip's sigma-delta ADC averages
    /// over the conversion, so on hardware the mean age is about half a conversion (4.1 ms at
    /// OSR 4096) less, which the filter's EK3_HGT_DELAY cannot take back but which is within
    /// a covariance step (10 ms).
    pub fn age_us(&self, now_us: u64) -> u64 {
        now_us.saturating_sub(self.conversion_start_us)
    }
}

/// Compensated (TEMP in 0.01 °C, P in 0.01 mbar) from raw D1, D2: the datasheet's first-order
/// calculation and its second-order correction below 20 °C (and below −15 °C).
pub fn compensate(cal: &Calibration, d1: u32, d2: u32) -> (i32, i32) {
    let [c1, c2, c3, c4, c5, c6] = cal.c.map(i64::from);
    let (d1, d2) = (i64::from(d1), i64::from(d2));
    let dt = d2 - (c5 << 8);
    let mut temp = 2000 + ((dt * c6) >> 23);
    let mut off = (c2 << 16) + ((c4 * dt) >> 7);
    let mut sens = (c1 << 15) + ((c3 * dt) >> 8);
    if temp < 2000 {
        let t2 = (dt * dt) >> 31;
        let below = (temp - 2000) * (temp - 2000);
        let mut off2 = 5 * below / 2;
        let mut sens2 = 5 * below / 4;
        if temp < -1500 {
            let very = (temp + 1500) * (temp + 1500);
            off2 += 7 * very;
            sens2 += 11 * very / 2;
        }
        temp -= t2;
        off -= off2;
        sens -= sens2;
    }
    let p = (((d1 * sens) >> 21) - off) >> 15;
    (temp as i32, p as i32)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Nothing started (after new, or after an error).
    Idle,
    /// A temperature conversion started at this time.
    Temperature { since_us: u64 },
    /// A pressure conversion started at this time.
    Pressure { since_us: u64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    pub address: u8,
    pub osr: Osr,
    /// Pressure conversions per temperature conversion (the temperature changes slowly;
    /// ArduPilot's driver reads it about one time in five).
    pub pressure_per_temperature: u8,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            address: DEFAULT_ADDRESS,
            osr: Osr::Osr4096,
            pressure_per_temperature: 4,
        }
    }
}

#[derive(Debug)]
pub struct Ms5611<I> {
    dev: Device<I>,
    config: Config,
    calibration: Calibration,
    phase: Phase,
    d2: Option<u32>,
    pressure_since_temperature: u8,
}

impl<I: I2c> Ms5611<I> {
    /// Reset, wait the 2.8 ms PROM reload, read PROM words 0..7 and check their CRC-4.
    pub fn new(i2c: I, config: Config, delay: &mut impl DelayNs) -> Result<Self, Error> {
        if config.pressure_per_temperature == 0 {
            return Err(Error::Config {
                chip: Chip::Ms5611,
                reason: "pressure_per_temperature must be at least 1".into(),
            });
        }
        let mut dev = Device::new(i2c, config.address, Chip::Ms5611);
        dev.write(&[CMD_RESET])?;
        delay.delay_us(2800);
        let mut prom = [0u16; 8];
        for (i, word) in prom.iter_mut().enumerate() {
            let mut b = [0u8; 2];
            dev.read_regs(CMD_PROM_READ + 2 * i as u8, &mut b)?;
            *word = u16::from_be_bytes(b);
        }
        let stored = (prom[7] & 0x000F) as u8;
        let computed = crc4(&prom);
        // An all-zero or all-ones PROM passes some CRCs trivially; neither is a calibrated chip.
        let blank = prom[1..7].iter().all(|&w| w == 0) || prom[1..7].iter().all(|&w| w == 0xFFFF);
        if stored != computed || blank {
            return Err(Error::Crc {
                chip: Chip::Ms5611,
                address: config.address,
                stored,
                computed,
            });
        }
        let mut c = [0u16; 6];
        c.copy_from_slice(&prom[1..7]);
        Ok(Ms5611 {
            dev,
            config,
            calibration: Calibration { c },
            phase: Phase::Idle,
            d2: None,
            pressure_since_temperature: 0,
        })
    }

    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// Advance the conversion cycle; never waits. Returns a sample when a pressure conversion
    /// finished on this call. A conversion that reads 0 (the chip's answer to a read before its
    /// conversion ended, or after a reset) is an error, and the cycle restarts.
    pub fn poll(&mut self, now_us: u64) -> Result<Option<BaroSample>, Error> {
        let result = self.step(now_us);
        if result.is_err() {
            self.phase = Phase::Idle;
        }
        result
    }

    fn step(&mut self, now_us: u64) -> Result<Option<BaroSample>, Error> {
        let wait = self.config.osr.max_conversion_us();
        match self.phase {
            Phase::Idle => {
                self.start_temperature(now_us)?;
                Ok(None)
            }
            Phase::Temperature { since_us } => {
                if now_us.saturating_sub(since_us) < wait {
                    return Ok(None);
                }
                self.d2 = Some(self.read_adc("D2 (temperature)")?);
                self.start_pressure(now_us)?;
                Ok(None)
            }
            Phase::Pressure { since_us } => {
                if now_us.saturating_sub(since_us) < wait {
                    return Ok(None);
                }
                let d1 = self.read_adc("D1 (pressure)")?;
                let d2 = self
                    .d2
                    .expect("a pressure conversion follows a temperature one");
                self.pressure_since_temperature += 1;
                if self.pressure_since_temperature >= self.config.pressure_per_temperature {
                    self.start_temperature(now_us)?;
                } else {
                    self.start_pressure(now_us)?;
                }
                self.sample(d1, d2, since_us, now_us).map(Some)
            }
        }
    }

    fn start_temperature(&mut self, now_us: u64) -> Result<(), Error> {
        self.dev
            .write(&[CMD_CONVERT_D2 + self.config.osr.command_offset()])?;
        self.phase = Phase::Temperature { since_us: now_us };
        self.pressure_since_temperature = 0;
        Ok(())
    }

    fn start_pressure(&mut self, now_us: u64) -> Result<(), Error> {
        self.dev
            .write(&[CMD_CONVERT_D1 + self.config.osr.command_offset()])?;
        self.phase = Phase::Pressure { since_us: now_us };
        Ok(())
    }

    fn read_adc(&mut self, what: &str) -> Result<u32, Error> {
        let mut b = [0u8; 3];
        self.dev.read_regs(CMD_ADC_READ, &mut b)?;
        let raw = u32::from_be_bytes([0, b[0], b[1], b[2]]);
        if raw == 0 {
            return Err(self.dev.implausible(format!(
                "ADC read of {what} returned 0: the conversion had not finished (or the chip reset)"
            )));
        }
        Ok(raw)
    }

    fn sample(&self, d1: u32, d2: u32, start_us: u64, now_us: u64) -> Result<BaroSample, Error> {
        let (temp, p) = compensate(&self.calibration, d1, d2);
        // The datasheet's operating range: 10..1200 mbar, −40..85 °C.
        if !(1000..=120_000).contains(&p) || !(-4000..=8500).contains(&temp) {
            return Err(self.dev.implausible(format!(
                "compensated {:.2} mbar at {:.2} °C outside 10..1200 mbar, −40..85 °C",
                f64::from(p) / 100.0,
                f64::from(temp) / 100.0
            )));
        }
        Ok(BaroSample {
            pressure_pa: f64::from(p),
            temperature_c: f64::from(temp) / 100.0,
            time_us: now_us,
            conversion_start_us: start_us,
        })
    }

    pub fn release(self) -> I {
        self.dev.i2c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The datasheet's "typical values" example (DA5611-01BA03, pressure and temperature
    /// calculation): C1..C6, D1 = 9085466, D2 = 8569150 → 20.07 °C, 1000.09 mbar.
    #[test]
    fn datasheet_compensation_example() {
        let cal = Calibration {
            c: [40127, 36924, 23317, 23282, 33464, 28312],
        };
        assert_eq!(compensate(&cal, 9_085_466, 8_569_150), (2007, 100_009));
    }

    /// AN520's CRC-4 example PROM (0x3132 .. 0x4500) has the CRC 0xB.
    #[test]
    fn an520_crc4_example() {
        let prom = [
            0x3132, 0x3334, 0x3536, 0x3738, 0x3940, 0x4142, 0x4344, 0x4500,
        ];
        assert_eq!(crc4(&prom), 0xB);
    }

    /// Below 20 °C (here below −15 °C too) the second-order terms apply: with the example's coefficients and a D2
    /// that gives about −20 °C, the temperature is the first-order one less T2 = dT²/2^31
    /// (the datasheet's definition).
    #[test]
    fn second_order_below_20c() {
        let cal = Calibration {
            c: [40127, 36924, 23317, 23282, 33464, 28312],
        };
        let d2 = 8_569_150 - 1_200_000; // dT = −1197634 → first-order TEMP ≈ −20.4 °C
        let dt = i64::from(d2) - (33464 << 8);
        let temp1 = 2000 + ((dt * 28312) >> 23);
        assert!(temp1 < -1500, "{temp1}");
        let t2 = (dt * dt) >> 31;
        let (temp, _) = compensate(&cal, 9_085_466, d2);
        assert_eq!(i64::from(temp), temp1 - t2);
    }
}
