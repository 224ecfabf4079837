//! The GY-86 breakout on one shared bus: the MPU6050 at 0x68 with the HMC5883L behind its
//! I2C bypass, the MS5611 at 0x77, all three drivers polled by one 400 Hz loop.

mod common;

use common::{NoDelay, at};
use embedded_hal::i2c::{ErrorKind, NoAcknowledgeSource};
use kestrel_device_models::{Bus, PhysicalState};
use kestrel_drivers::hmc5883l::{self, Hmc5883l};
use kestrel_drivers::mpu6050::{self, Mpu6050};
use kestrel_drivers::ms5611::{self, Ms5611};
use kestrel_drivers::{Chip, Error};

#[test]
fn the_compass_answers_only_once_the_imu_bypass_is_on() {
    let (bus, _) = Bus::gy86();
    let bus = bus.shared();
    let err = Hmc5883l::new(bus.clone(), hmc5883l::Config::default()).unwrap_err();
    assert!(
        matches!(
            err,
            Error::Bus {
                chip: Chip::Hmc5883l,
                address: 0x1E,
                kind: ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address),
                ..
            }
        ),
        "{err:?}"
    );
    let cfg = mpu6050::Config {
        i2c_bypass: true,
        ..Default::default()
    };
    let _imu = Mpu6050::new(bus.clone(), cfg, &mut NoDelay).unwrap();
    Hmc5883l::new(bus, hmc5883l::Config::default()).expect("behind the bypass now");
}

#[test]
fn one_loop_reads_all_three_at_their_rates() {
    let (bus, _) = Bus::gy86();
    let bus = bus.shared();
    let cfg = mpu6050::Config {
        i2c_bypass: true,
        ..Default::default()
    };
    let mut imu = Mpu6050::new(bus.clone(), cfg, &mut NoDelay).unwrap();
    let mut mag = Hmc5883l::new(bus.clone(), hmc5883l::Config::default()).unwrap();
    let mut baro = Ms5611::new(bus.clone(), ms5611::Config::default(), &mut NoDelay).unwrap();
    let (mut imu_n, mut mag_n, mut baro_n) = (0, 0, 0);
    let mut samples = Vec::new();
    // One simulated second of a climb at 1 m/s (≈ 12 Pa/s) with a yaw rate.
    for k in 1..=400u64 {
        let t = k * 2500;
        let s = PhysicalState {
            body_rate_rads: [0.0, 0.0, 0.3],
            static_pressure_pa: 101_325.0 - 12.0 * t as f64 / 1e6,
            ..at(t)
        };
        bus.advance(&s);
        samples.clear();
        imu_n += imu.read_fifo(&mut samples).unwrap();
        for x in &samples {
            assert!((x.accel_mps2[2] - 9.80665).abs() < 0.003);
            assert!((x.gyro_rads[2] - 0.3).abs() < 0.002);
        }
        if mag.data_ready().unwrap() {
            let g = mag.read_gauss().unwrap();
            assert!((g[2] + 0.45).abs() <= 1.0 / 1090.0, "{g:?}");
            mag_n += 1;
        }
        if let Some(b) = baro.poll(t).unwrap() {
            assert!((b.pressure_pa - s.static_pressure_pa).abs() < 2.0, "{b:?}");
            baro_n += 1;
        }
    }
    assert_eq!(imu_n, 1000, "1 kHz FIFO");
    assert!((74..=76).contains(&mag_n), "75 Hz compass: {mag_n}");
    assert!((78..=82).contains(&baro_n), "OSR 4096 barometer: {baro_n}");
}
