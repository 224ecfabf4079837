//! InvenSense MPU-6050 6-axis IMU over I2C (register map RM-MPU-6000A-00 rev 4.2).
//!
//! Fixed full scales: ±2000 °/s (16.4 LSB per °/s) and ±8 g (4096 LSB per g), the ranges a
//! multirotor's vibration and flips need. Samples come through the 1024-byte FIFO (accel then
//! gyro, 12 bytes a sample) so a loop that wakes late loses nothing; an overflow is reported,
//! never read as data, because the FIFO then no longer starts on a sample boundary.
//! Output is in the chip's axes: the board's orientation is applied by the caller.

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;

use crate::error::{Chip, Device, Error};

/// The address with AD0 low (0x69 with AD0 high).
pub const DEFAULT_ADDRESS: u8 = 0x68;

pub mod reg {
    pub const SMPLRT_DIV: u8 = 0x19;
    pub const CONFIG: u8 = 0x1A;
    pub const GYRO_CONFIG: u8 = 0x1B;
    pub const ACCEL_CONFIG: u8 = 0x1C;
    pub const FIFO_EN: u8 = 0x23;
    pub const INT_PIN_CFG: u8 = 0x37;
    pub const INT_ENABLE: u8 = 0x38;
    pub const INT_STATUS: u8 = 0x3A;
    pub const ACCEL_XOUT_H: u8 = 0x3B;
    pub const TEMP_OUT_H: u8 = 0x41;
    pub const USER_CTRL: u8 = 0x6A;
    pub const PWR_MGMT_1: u8 = 0x6B;
    pub const FIFO_COUNT_H: u8 = 0x72;
    pub const FIFO_R_W: u8 = 0x74;
    pub const WHO_AM_I: u8 = 0x75;
}

/// PWR_MGMT_1: DEVICE_RESET.
pub const DEVICE_RESET: u8 = 0x80;
/// PWR_MGMT_1: CLKSEL = 1, the X gyro's PLL (the register map recommends it over the 8 MHz
/// internal oscillator), SLEEP clear.
pub const CLOCK_PLL_X_GYRO: u8 = 0x01;
/// GYRO_CONFIG FS_SEL = 3: ±2000 °/s.
pub const GYRO_FS_2000: u8 = 3 << 3;
/// ACCEL_CONFIG AFS_SEL = 2: ±8 g.
pub const ACCEL_FS_8G: u8 = 2 << 3;
/// FIFO_EN: XG, YG, ZG and ACCEL.
pub const FIFO_ACCEL_GYRO: u8 = 0x78;
/// USER_CTRL bits.
pub const USER_FIFO_EN: u8 = 0x40;
pub const USER_FIFO_RESET: u8 = 0x04;
/// INT_PIN_CFG I2C_BYPASS_EN: the auxiliary bus (a GY-86's HMC5883L) joins the host bus.
pub const I2C_BYPASS_EN: u8 = 0x02;
/// INT_ENABLE / INT_STATUS bits.
pub const FIFO_OFLOW: u8 = 0x10;
pub const DATA_RDY: u8 = 0x01;

/// 16.4 LSB per °/s at ±2000 °/s.
pub const GYRO_LSB_PER_DPS: f64 = 16.4;
/// 4096 LSB per g at ±8 g.
pub const ACCEL_LSB_PER_G: f64 = 4096.0;
/// Standard gravity, the g of the accelerometer's scale.
pub const G: f64 = 9.80665;
/// Bytes of one FIFO sample: accel X, Y, Z then gyro X, Y, Z, big-endian i16 each.
pub const FIFO_SAMPLE_BYTES: usize = 12;
/// The FIFO's size.
pub const FIFO_BYTES: u16 = 1024;

/// Digital low-pass filter setting (CONFIG DLPF_CFG): accelerometer / gyro bandwidth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dlpf {
    /// 260 / 256 Hz; the gyro samples at 8 kHz.
    Hz256 = 0,
    Hz188 = 1,
    Hz98 = 2,
    Hz42 = 3,
    Hz20 = 4,
    Hz10 = 5,
    Hz5 = 6,
}

impl Dlpf {
    /// The gyro output rate that SMPLRT_DIV divides: 8 kHz without the filter, 1 kHz with it.
    pub fn gyro_output_rate_hz(self) -> u32 {
        if self == Dlpf::Hz256 { 8000 } else { 1000 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    pub address: u8,
    /// FIFO sample rate; must divide the gyro output rate (8 kHz or 1 kHz) and be ≥ 400 Hz.
    pub sample_rate_hz: u32,
    pub dlpf: Dlpf,
    /// Join the auxiliary bus to the host bus (INT_PIN_CFG I2C_BYPASS_EN), as a GY-86 needs
    /// for its HMC5883L.
    pub i2c_bypass: bool,
}

impl Default for Config {
    fn default() -> Self {
        // ArduPilot's choice for Invensense parts on a copter: 1 kHz with the 98 Hz filter
        // (its INS_GYRO_FILTER does the rest in software).
        Config {
            address: DEFAULT_ADDRESS,
            sample_rate_hz: 1000,
            dlpf: Dlpf::Hz98,
            i2c_bypass: false,
        }
    }
}

impl Config {
    /// SMPLRT_DIV for the requested rate, or why the rate cannot be had.
    pub fn sample_rate_divider(&self) -> Result<u8, Error> {
        let base = self.dlpf.gyro_output_rate_hz();
        let bad = |why: &str| Error::Config {
            chip: Chip::Mpu6050,
            reason: format!(
                "sample rate {} Hz with DLPF {:?}: {why}",
                self.sample_rate_hz, self.dlpf
            ),
        };
        if self.sample_rate_hz < 400 {
            return Err(bad("below the 400 Hz the control loop needs"));
        }
        if self.sample_rate_hz > base || !base.is_multiple_of(self.sample_rate_hz) {
            return Err(bad(&format!(
                "does not divide the {base} Hz gyro output rate"
            )));
        }
        u8::try_from(base / self.sample_rate_hz - 1).map_err(|_| bad("divider above 255"))
    }
}

/// One IMU sample in the chip's axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Specific force, m/s² (the accelerometer reads +g upward at rest).
    pub accel_mps2: [f64; 3],
    /// Angular rate, rad/s.
    pub gyro_rads: [f64; 3],
}

impl ImuSample {
    /// Scale one 12-byte FIFO record (accel X, Y, Z, gyro X, Y, Z, big-endian).
    pub fn from_fifo_bytes(b: &[u8; FIFO_SAMPLE_BYTES]) -> ImuSample {
        let word = |i: usize| f64::from(i16::from_be_bytes([b[2 * i], b[2 * i + 1]]));
        ImuSample {
            accel_mps2: [0, 1, 2].map(|i| accel_mps2(word(i))),
            gyro_rads: [3, 4, 5].map(|i| gyro_rads(word(i))),
        }
    }
}

/// Accelerometer counts at ±8 g → m/s².
pub fn accel_mps2(raw: f64) -> f64 {
    raw / ACCEL_LSB_PER_G * G
}

/// Gyro counts at ±2000 °/s → rad/s.
pub fn gyro_rads(raw: f64) -> f64 {
    (raw / GYRO_LSB_PER_DPS).to_radians()
}

/// TEMP_OUT counts → °C (register map §4.18).
pub fn temperature_c(raw: i16) -> f64 {
    f64::from(raw) / 340.0 + 36.53
}

/// The driver. Generic over the bus so the same code runs on `/dev/i2c-N` and on the model.
#[derive(Debug)]
pub struct Mpu6050<I> {
    dev: Device<I>,
    config: Config,
    /// FIFO bytes read but not yet a whole sample (a read can land mid-write of a sample).
    partial: Vec<u8>,
}

impl<I: I2c> Mpu6050<I> {
    /// Check WHO_AM_I, reset, wake on the gyro PLL, set filter, rate and ranges (read back),
    /// and start the FIFO. `delay` waits out the 100 ms reset.
    pub fn new(i2c: I, config: Config, delay: &mut impl DelayNs) -> Result<Self, Error> {
        let divider = config.sample_rate_divider()?;
        let mut dev = Device::new(i2c, config.address, Chip::Mpu6050);
        let who = dev.read_reg(reg::WHO_AM_I)?;
        // WHO_AM_I holds the upper 6 bits of the address and reads 0x68 whatever AD0 is.
        dev.identity(reg::WHO_AM_I, &[who], &[0x68])?;
        dev.write_reg(reg::PWR_MGMT_1, DEVICE_RESET)?;
        delay.delay_ms(100);
        dev.write_checked(reg::PWR_MGMT_1, CLOCK_PLL_X_GYRO)?;
        // SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG are adjacent: one burst, one read-back.
        let wanted = [divider, config.dlpf as u8, GYRO_FS_2000, ACCEL_FS_8G];
        dev.write(&[reg::SMPLRT_DIV, wanted[0], wanted[1], wanted[2], wanted[3]])?;
        let mut found = [0u8; 4];
        dev.read_regs(reg::SMPLRT_DIV, &mut found)?;
        for (i, (&w, &f)) in wanted.iter().zip(&found).enumerate() {
            // GYRO_CONFIG and ACCEL_CONFIG keep self-test bits 7:5 we do not set: compare all.
            if w != f {
                return Err(Error::Readback {
                    chip: Chip::Mpu6050,
                    address: config.address,
                    register: reg::SMPLRT_DIV + i as u8,
                    wrote: w,
                    found: f,
                });
            }
        }
        // Bypass needs the I2C master off (USER_CTRL I2C_MST_EN = 0, written below).
        let pin_cfg = if config.i2c_bypass { I2C_BYPASS_EN } else { 0 };
        dev.write_checked(reg::INT_PIN_CFG, pin_cfg)?;
        dev.write_checked(reg::INT_ENABLE, FIFO_OFLOW | DATA_RDY)?;
        let mut imu = Mpu6050 {
            dev,
            config,
            partial: Vec::with_capacity(FIFO_SAMPLE_BYTES),
        };
        imu.dev.write_checked(reg::FIFO_EN, FIFO_ACCEL_GYRO)?;
        imu.reset_fifo()?;
        Ok(imu)
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Time between FIFO samples, µs.
    pub fn sample_period_us(&self) -> f64 {
        1e6 / f64::from(self.config.sample_rate_hz)
    }

    /// Empty the FIFO and start it again on a sample boundary.
    pub fn reset_fifo(&mut self) -> Result<(), Error> {
        // FIFO_RESET only acts while the FIFO is disabled (register map §4.29).
        self.dev.write_reg(reg::USER_CTRL, 0)?;
        self.dev.write_reg(reg::USER_CTRL, USER_FIFO_RESET)?;
        self.dev.write_reg(reg::USER_CTRL, USER_FIFO_EN)?;
        self.partial.clear();
        // Reading INT_STATUS clears a stale overflow flag.
        self.dev.read_reg(reg::INT_STATUS)?;
        Ok(())
    }

    /// Bytes waiting in the FIFO (FIFO_COUNT), checked against its size.
    pub fn fifo_count(&mut self) -> Result<u16, Error> {
        let mut b = [0u8; 2];
        self.dev.read_regs(reg::FIFO_COUNT_H, &mut b)?;
        let count = u16::from_be_bytes(b);
        if count > FIFO_BYTES {
            return Err(Error::FifoCount {
                chip: Chip::Mpu6050,
                address: self.dev.address,
                count,
            });
        }
        Ok(count)
    }

    /// Append every whole sample waiting in the FIFO to `out` (oldest first) and return how
    /// many. On an overflow the FIFO is reset and `Error::FifoOverflow` returned: what was in
    /// it is no longer aligned to samples and is dropped.
    pub fn read_fifo(&mut self, out: &mut Vec<ImuSample>) -> Result<usize, Error> {
        let status = self.dev.read_reg(reg::INT_STATUS)?;
        if status & FIFO_OFLOW != 0 {
            self.reset_fifo()?;
            return Err(Error::FifoOverflow {
                chip: Chip::Mpu6050,
                address: self.dev.address,
            });
        }
        let count = usize::from(self.fifo_count()?);
        if count == 0 {
            return Ok(0);
        }
        let start = self.partial.len();
        self.partial.resize(start + count, 0);
        self.dev
            .read_regs(reg::FIFO_R_W, &mut self.partial[start..])?;
        let whole = self.partial.len() / FIFO_SAMPLE_BYTES;
        for chunk in self.partial.chunks_exact(FIFO_SAMPLE_BYTES) {
            let rec: &[u8; FIFO_SAMPLE_BYTES] = chunk.try_into().expect("chunks_exact");
            out.push(ImuSample::from_fifo_bytes(rec));
        }
        self.partial.drain(..whole * FIFO_SAMPLE_BYTES);
        Ok(whole)
    }

    /// The latest sample from the data registers (not the FIFO), with the temperature, °C.
    pub fn read_registers(&mut self) -> Result<(ImuSample, f64), Error> {
        let mut b = [0u8; 14];
        self.dev.read_regs(reg::ACCEL_XOUT_H, &mut b)?;
        let mut rec = [0u8; FIFO_SAMPLE_BYTES];
        rec[..6].copy_from_slice(&b[..6]);
        rec[6..].copy_from_slice(&b[8..]);
        let temp = temperature_c(i16::from_be_bytes([b[6], b[7]]));
        Ok((ImuSample::from_fifo_bytes(&rec), temp))
    }

    /// Die temperature, °C; outside the chip's −40..85 °C operating range it is an error
    /// (a bus returning garbage, or a chip that is not what it says).
    pub fn read_temperature(&mut self) -> Result<f64, Error> {
        let mut b = [0u8; 2];
        self.dev.read_regs(reg::TEMP_OUT_H, &mut b)?;
        let t = temperature_c(i16::from_be_bytes(b));
        if !(-45.0..=90.0).contains(&t) {
            return Err(self
                .dev
                .implausible(format!("temperature {t:.1} °C outside −40..85 °C")));
        }
        Ok(t)
    }

    pub fn release(self) -> I {
        self.dev.i2c
    }
}
