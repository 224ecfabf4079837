//! The HMC5883L and QMC5883L drivers on their register models.

mod common;

use common::{at, one};
use embedded_hal_mock::eh1::i2c::{Mock, Transaction};
use kestrel_device_models::PhysicalState;
use kestrel_device_models::hmc5883l::Hmc5883lModel;
use kestrel_device_models::qmc5883l::Qmc5883lModel;
use kestrel_drivers::hmc5883l::{self, Gain, Hmc5883l};
use kestrel_drivers::qmc5883l::{self, Qmc5883l};
use kestrel_drivers::{Chip, Error};

fn field(t_us: u64, gauss: [f64; 3]) -> PhysicalState {
    PhysicalState {
        magnetic_field_gauss: gauss,
        ..at(t_us)
    }
}

#[test]
fn hmc5883l_round_trip_within_one_lsb_in_xyz_order() {
    let (bus, _) = one(Hmc5883lModel::new());
    let mut mag = Hmc5883l::new(bus.clone(), hmc5883l::Config::default()).unwrap();
    // Distinct per axis, so the chip's X, Z, Y register order is caught if mixed up.
    let g = [0.21, -0.04, -0.43];
    bus.advance(&field(20_000, g));
    assert!(mag.data_ready().unwrap());
    let got = mag.read_gauss().unwrap();
    let lsb = 1.0 / 1090.0;
    for i in 0..3 {
        assert!((got[i] - g[i]).abs() <= lsb, "{got:?} vs {g:?}");
    }
    assert!(
        !mag.data_ready().unwrap(),
        "RDY clears once the six registers were read"
    );
}

#[test]
fn hmc5883l_overflow_names_the_axis() {
    let (bus, _) = one(Hmc5883lModel::new());
    let mut mag = Hmc5883l::new(bus.clone(), hmc5883l::Config::default()).unwrap();
    // 2.5 G on Y is beyond the 1.3 Ga gain's ±2048 counts (±1.88 G): the chip writes −4096.
    bus.advance(&field(20_000, [0.2, 2.5, -0.4]));
    let err = mag.read_gauss().unwrap_err();
    assert!(
        matches!(
            err,
            Error::Overflow {
                chip: Chip::Hmc5883l,
                axis: "Y",
                ..
            }
        ),
        "{err:?}"
    );
    // At the 4.7 Ga gain the same field reads.
    let cfg = hmc5883l::Config {
        gain: Gain::Ga4_7,
        ..Default::default()
    };
    let mut mag = Hmc5883l::new(bus.clone(), cfg).unwrap();
    bus.advance(&field(40_000, [0.2, 2.5, -0.4]));
    let got = mag.read_gauss().unwrap();
    assert!((got[1] - 2.5).abs() <= 1.0 / 390.0, "{got:?}");
}

#[test]
fn hmc5883l_wrong_identity_is_refused() {
    let (bus, slot) = one(Hmc5883lModel::new());
    bus.lock()
        .device_mut(slot)
        .poke(hmc5883l::reg::ID_A + 2, b'4');
    let err = Hmc5883l::new(bus, hmc5883l::Config::default()).unwrap_err();
    assert!(
        matches!(
            err,
            Error::Identity {
                chip: Chip::Hmc5883l,
                register: 0x0A,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("expected 0x48 0x34 0x33"), "{err}");
}

/// Start-up on the wire: identity, then each configuration register written and read back.
#[test]
fn hmc5883l_init_sequence() {
    let a = 0x1E;
    let expectations = [
        Transaction::write_read(a, vec![0x0A], b"H43".to_vec()),
        Transaction::write(a, vec![0x00, 0x78]),
        Transaction::write_read(a, vec![0x00], vec![0x78]),
        Transaction::write(a, vec![0x01, 0x20]),
        Transaction::write_read(a, vec![0x01], vec![0x20]),
        Transaction::write(a, vec![0x02, 0x00]),
        Transaction::write_read(a, vec![0x02], vec![0x00]),
    ];
    let mut mock = Mock::new(&expectations);
    Hmc5883l::new(&mut mock, hmc5883l::Config::default()).unwrap();
    mock.done();
}

#[test]
fn qmc5883l_round_trip_within_one_lsb() {
    let (bus, _) = one(Qmc5883lModel::new());
    let mut mag = Qmc5883l::new(bus.clone(), qmc5883l::Config::default()).unwrap();
    assert_eq!(mag.read().unwrap(), None, "no measurement yet");
    let g = [0.31, -0.12, -0.52];
    bus.advance(&field(10_000, g));
    let s = mag.read().unwrap().expect("DRDY after one 100 Hz period");
    for (got, want) in s.gauss.iter().zip(g) {
        assert!((got - want).abs() <= 1.0 / 3000.0, "{s:?}");
    }
    assert!(!s.skipped);
    assert_eq!(mag.read().unwrap(), None, "DRDY cleared by the read");
    // Three periods without a read: the chip flags the skipped data (DOR).
    bus.advance(&field(40_000, g));
    assert!(mag.read().unwrap().unwrap().skipped);
}

#[test]
fn qmc5883l_overflow_and_identity() {
    let (bus, slot) = one(Qmc5883lModel::new());
    let mut mag = Qmc5883l::new(bus.clone(), qmc5883l::Config::default()).unwrap();
    // 12 G is beyond what ±8 G at 3000 LSB/G holds in an i16.
    bus.advance(&field(10_000, [12.0, 0.0, 0.0]));
    let err = mag.read().unwrap_err();
    assert!(
        matches!(
            err,
            Error::Overflow {
                chip: Chip::Qmc5883l,
                ..
            }
        ),
        "{err:?}"
    );
    // Back in range, the next measurement clears OVL.
    bus.advance(&field(20_000, [0.2, 0.0, -0.4]));
    assert!(mag.read().unwrap().is_some());

    bus.lock()
        .device_mut(slot)
        .poke(qmc5883l::reg::CHIP_ID, 0x00);
    let err = Qmc5883l::new(bus, qmc5883l::Config::default()).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("QMC5883L at 0x0d: identity register 0x0d reads 0x00"),
        "{err}"
    );
}
