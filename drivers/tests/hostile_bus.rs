//! Whatever a bus answers (a wrong chip, a floating line, a glitch), the drivers return a
//! value or an error naming the chip; they never panic and never return a non-finite value.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use common::{NoDelay, at};
use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, Operation};
use kestrel_device_models::{Bus, SharedBus};
use kestrel_drivers::{hmc5883l, mpu6050, ms5611, pca9685, qmc5883l};
use proptest::prelude::*;

/// The real chips, but once armed every byte read is XORed with noise: a driver that started
/// cleanly then reads garbage in its data path (FIFO counts, ADC results, data registers).
struct Corrupted {
    inner: SharedBus,
    noise: Vec<u8>,
    i: usize,
    armed: Arc<AtomicBool>,
}

impl ErrorType for Corrupted {
    type Error = ErrorKind;
}

impl I2c for Corrupted {
    fn transaction(&mut self, address: u8, ops: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        self.inner.transaction(address, ops)?;
        if self.armed.load(Ordering::Relaxed) {
            for op in ops {
                if let Operation::Read(buf) = op {
                    for b in buf.iter_mut() {
                        *b ^= self.noise[self.i % self.noise.len()];
                        self.i += 1;
                    }
                }
            }
        }
        Ok(())
    }
}

/// A bus whose every read byte comes from a script (cycled), and whose transfers fail where
/// the script says.
struct Scripted {
    bytes: Vec<u8>,
    fail_every: usize,
    n: usize,
}

impl ErrorType for Scripted {
    type Error = ErrorKind;
}

impl I2c for Scripted {
    fn transaction(&mut self, _address: u8, ops: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        self.n += 1;
        if self.fail_every > 0 && self.n.is_multiple_of(self.fail_every) {
            return Err(ErrorKind::Bus);
        }
        for op in ops {
            if let Operation::Read(buf) = op {
                for b in buf.iter_mut() {
                    *b = self.bytes[self.n % self.bytes.len()];
                    self.n += 1;
                }
            }
        }
        Ok(())
    }
}

fn finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn drivers_never_panic_on_a_hostile_bus(
        bytes in proptest::collection::vec(any::<u8>(), 1..64),
        fail_every in 0usize..20,
    ) {
        let bus = || Scripted { bytes: bytes.clone(), fail_every, n: 0 };

        if let Ok(mut imu) = mpu6050::Mpu6050::new(bus(), mpu6050::Config::default(), &mut NoDelay) {
            let mut out = Vec::new();
            for _ in 0..4 {
                let _ = imu.read_fifo(&mut out);
                if let Ok(t) = imu.read_temperature() { prop_assert!(t.is_finite()); }
            }
            prop_assert!(out.iter().all(|s| finite(&s.accel_mps2) && finite(&s.gyro_rads)));
        }
        if let Ok(mut baro) = ms5611::Ms5611::new(bus(), ms5611::Config::default(), &mut NoDelay) {
            for k in 0..40u64 {
                if let Ok(Some(s)) = baro.poll(k * 2500) {
                    prop_assert!(s.pressure_pa.is_finite() && s.temperature_c.is_finite());
                }
            }
        }
        if let Ok(mut mag) = hmc5883l::Hmc5883l::new(bus(), hmc5883l::Config::default())
            && let Ok(g) = mag.read_gauss()
        {
            prop_assert!(finite(&g));
        }
        if let Ok(mut mag) = qmc5883l::Qmc5883l::new(bus(), qmc5883l::Config::default())
            && let Ok(Some(s)) = mag.read()
        {
            prop_assert!(finite(&s.gauss));
        }
        if let Ok(mut pwm) = pca9685::Pca9685::new(bus(), pca9685::Config::default(), &mut NoDelay) {
            let _ = pwm.set_pulses_us(0, &[1000.0, 1500.0, 2000.0, f64::NAN]);
            let _ = pwm.all_off();
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn data_paths_survive_garbage_after_a_clean_start(
        noise in proptest::collection::vec(any::<u8>(), 1..48),
    ) {
        let (bus, _) = Bus::gy86();
        let shared = bus.shared();
        let armed = Arc::new(AtomicBool::new(false));
        let corrupted = || Corrupted {
            inner: shared.clone(),
            noise: noise.clone(),
            i: 0,
            armed: armed.clone(),
        };
        let cfg = mpu6050::Config { i2c_bypass: true, ..Default::default() };
        let mut imu = mpu6050::Mpu6050::new(corrupted(), cfg, &mut NoDelay).unwrap();
        let mut mag = hmc5883l::Hmc5883l::new(corrupted(), hmc5883l::Config::default()).unwrap();
        let mut baro =
            ms5611::Ms5611::new(corrupted(), ms5611::Config::default(), &mut NoDelay).unwrap();
        armed.store(true, Ordering::Relaxed);
        let mut out = Vec::new();
        for k in 1..=40u64 {
            shared.advance(&at(k * 2500));
            let _ = imu.read_fifo(&mut out);
            if let Ok(g) = mag.read_gauss() {
                prop_assert!(finite(&g));
            }
            if let Ok(Some(s)) = baro.poll(k * 2500) {
                prop_assert!((1000.0..=120_000.0).contains(&s.pressure_pa));
            }
        }
        prop_assert!(out.iter().all(|s| finite(&s.accel_mps2) && finite(&s.gyro_rads)));
    }
}
