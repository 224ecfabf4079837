//! The MPU6050 driver on its register model, on the register map's scalings, and on a mock
//! bus for the failures a model does not make.

mod common;

use common::{NoDelay, at, one};
use embedded_hal::i2c::{ErrorKind, NoAcknowledgeSource};
use embedded_hal_mock::eh1::i2c::{Mock, Transaction};
use kestrel_device_models::PhysicalState;
use kestrel_device_models::mpu6050::Mpu6050Model;
use kestrel_drivers::mpu6050::{self, Config, Dlpf, ImuSample, Mpu6050, reg};
use kestrel_drivers::{Chip, Error};

const ACCEL_LSB: f64 = 9.80665 / 4096.0;
const GYRO_LSB: f64 = (1.0f64 / 16.4) * std::f64::consts::PI / 180.0;

#[test]
fn register_map_scalings() {
    // 4096 LSB/g at ±8 g, 16.4 LSB/(°/s) at ±2000 °/s: 1 g on X, −1 g on Z, 100 °/s on Y.
    let mut rec = [0u8; 12];
    rec[0..2].copy_from_slice(&4096i16.to_be_bytes());
    rec[4..6].copy_from_slice(&(-4096i16).to_be_bytes());
    rec[8..10].copy_from_slice(&1640i16.to_be_bytes());
    let s = ImuSample::from_fifo_bytes(&rec);
    assert!((s.accel_mps2[0] - 9.80665).abs() < 1e-12);
    assert!((s.accel_mps2[2] + 9.80665).abs() < 1e-12);
    assert!((s.gyro_rads[1] - 100f64.to_radians()).abs() < 1e-12);
    assert_eq!(s.gyro_rads[0], 0.0);
    // Temperature = raw/340 + 36.53 °C: raw 0 is 36.53 °C, raw −3751 is 25.5 °C.
    assert!((mpu6050::temperature_c(0) - 36.53).abs() < 1e-12);
    assert!((mpu6050::temperature_c(-3751) - 25.5).abs() < 0.01);
}

#[test]
fn fifo_round_trip_within_one_lsb() {
    let (bus, _) = one(Mpu6050Model::new(0x68));
    let mut imu = Mpu6050::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    let state = PhysicalState {
        time_us: 10_000,
        specific_force_mps2: [1.234, -2.5, 9.3],
        body_rate_rads: [0.5, -1.75, 3.0],
        ..at(0)
    };
    bus.advance(&state);
    let mut out = Vec::new();
    // 1 kHz for 10 ms.
    assert_eq!(imu.read_fifo(&mut out).unwrap(), 10, "{out:?}");
    for s in &out {
        for i in 0..3 {
            assert!((s.accel_mps2[i] - state.specific_force_mps2[i]).abs() <= ACCEL_LSB);
            assert!((s.gyro_rads[i] - state.body_rate_rads[i]).abs() <= GYRO_LSB);
        }
    }
    // Nothing new until time moves.
    assert_eq!(imu.read_fifo(&mut out).unwrap(), 0);
    // The data registers and the temperature hold the same state.
    let (latest, temp) = imu.read_registers().unwrap();
    assert!((latest.accel_mps2[1] + 2.5).abs() <= ACCEL_LSB);
    assert!((temp - state.temperature_c).abs() <= 1.0 / 340.0);
    assert!((imu.read_temperature().unwrap() - state.temperature_c).abs() <= 1.0 / 340.0);
}

#[test]
fn sample_rate_follows_dlpf_and_divider() {
    // 400 Hz needs the 8 kHz gyro rate (DLPF off): divider 19.
    let cfg = Config {
        sample_rate_hz: 400,
        dlpf: Dlpf::Hz256,
        ..Config::default()
    };
    assert_eq!(cfg.sample_rate_divider().unwrap(), 19);
    let (bus, _) = one(Mpu6050Model::new(0x68));
    let mut imu = Mpu6050::new(bus.clone(), cfg, &mut NoDelay).unwrap();
    let mut out = Vec::new();
    let mut total = 0;
    // A 400 Hz loop reading once a period for one simulated second gets 400 samples.
    for k in 1..=400u64 {
        bus.advance(&at(k * 2500));
        total += imu.read_fifo(&mut out).unwrap();
    }
    assert_eq!(total, 400);
    // 500 Hz with the 1 kHz (filtered) rate: divider 1; 400 Hz does not divide 1 kHz.
    let cfg = Config {
        sample_rate_hz: 500,
        ..Config::default()
    };
    assert_eq!(cfg.sample_rate_divider().unwrap(), 1);
    let bad = Config {
        sample_rate_hz: 400,
        dlpf: Dlpf::Hz42,
        ..Config::default()
    };
    let err = bad.sample_rate_divider().unwrap_err();
    assert!(err.to_string().contains("does not divide"), "{err}");
    let slow = Config {
        sample_rate_hz: 200,
        ..Config::default()
    };
    assert!(matches!(
        slow.sample_rate_divider(),
        Err(Error::Config {
            chip: Chip::Mpu6050,
            ..
        })
    ));
}

#[test]
fn wrong_who_am_i_is_refused_naming_the_chip() {
    let (bus, slot) = one(Mpu6050Model::new(0x68));
    // An MPU6500 answers 0x70 at the same register.
    bus.lock().device_mut(slot).poke(reg::WHO_AM_I, 0x70);
    let err = Mpu6050::new(bus, Config::default(), &mut NoDelay).unwrap_err();
    assert!(
        matches!(
            err,
            Error::Identity {
                chip: Chip::Mpu6050,
                register: 0x75,
                ..
            }
        ),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.starts_with("MPU6050 at 0x68") && text.contains("0x70"),
        "{text}"
    );
}

#[test]
fn absent_chip_is_a_nack_naming_the_chip() {
    // The chip is strapped to 0x68 (AD0 low); the board file says 0x69.
    let (bus, _) = one(Mpu6050Model::new(0x68));
    let cfg = Config {
        address: 0x69,
        ..Config::default()
    };
    let err = Mpu6050::new(bus, cfg, &mut NoDelay).unwrap_err();
    match &err {
        Error::Bus {
            chip,
            address,
            kind,
            ..
        } => {
            assert_eq!((*chip, *address), (Chip::Mpu6050, 0x69));
            assert_eq!(
                *kind,
                ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(
        err.to_string()
            .starts_with("MPU6050 at 0x69: I2C transfer failed"),
        "{err}"
    );
}

#[test]
fn fifo_overflow_is_reported_then_recovers() {
    let (bus, slot) = one(Mpu6050Model::new(0x68));
    let mut imu = Mpu6050::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    // A loop stalled for 100 ms at 1 kHz: 1200 bytes into a 1024-byte FIFO.
    bus.advance(&at(100_000));
    let mut out = Vec::new();
    let err = imu.read_fifo(&mut out).unwrap_err();
    assert!(
        matches!(
            err,
            Error::FifoOverflow {
                chip: Chip::Mpu6050,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(out.is_empty(), "no sample from an overflowed FIFO");
    assert!(err.to_string().contains("FIFO overflowed"));
    // The driver reset the FIFO: the next period's samples come through aligned.
    assert_eq!(bus.lock().device(slot).fifo_len(), 0);
    let tilted = PhysicalState {
        time_us: 105_000,
        specific_force_mps2: [4.0, 0.0, 8.0],
        ..at(0)
    };
    bus.advance(&tilted);
    assert_eq!(imu.read_fifo(&mut out).unwrap(), 5);
    assert!(
        out.iter()
            .all(|s| (s.accel_mps2[0] - 4.0).abs() <= ACCEL_LSB)
    );
}

#[test]
fn bypass_is_set_only_when_asked() {
    let (bus, slot) = one(Mpu6050Model::new(0x68));
    let _imu = Mpu6050::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    use kestrel_device_models::BusDevice;
    assert!(!bus.lock().device(slot).bypass_enabled());
    let cfg = Config {
        i2c_bypass: true,
        ..Config::default()
    };
    let _imu = Mpu6050::new(bus.clone(), cfg, &mut NoDelay).unwrap();
    assert!(bus.lock().device(slot).bypass_enabled());
}

/// The configuration burst is read back: a chip that does not keep the ±2000 °/s range
/// (here GYRO_CONFIG reads 0x00, ±250 °/s) would scale every rate 8× wrong.
#[test]
fn range_that_does_not_take_is_refused() {
    let a = 0x68;
    let expectations = [
        Transaction::write_read(a, vec![reg::WHO_AM_I], vec![0x68]),
        Transaction::write(a, vec![reg::PWR_MGMT_1, 0x80]),
        Transaction::write(a, vec![reg::PWR_MGMT_1, 0x01]),
        Transaction::write_read(a, vec![reg::PWR_MGMT_1], vec![0x01]),
        Transaction::write(a, vec![reg::SMPLRT_DIV, 0, Dlpf::Hz98 as u8, 0x18, 0x10]),
        Transaction::write_read(a, vec![reg::SMPLRT_DIV], vec![0, 2, 0x00, 0x10]),
    ];
    let mut mock = Mock::new(&expectations);
    let err = Mpu6050::new(&mut mock, Config::default(), &mut NoDelay).unwrap_err();
    mock.done();
    assert_eq!(
        err,
        Error::Readback {
            chip: Chip::Mpu6050,
            address: 0x68,
            register: reg::GYRO_CONFIG,
            wrote: 0x18,
            found: 0x00
        }
    );
}
