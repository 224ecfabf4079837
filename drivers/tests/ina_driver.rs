//! The INA219 / INA226 driver on the register model, with the calibration worked as the
//! datasheets do it.

use embedded_hal::i2c::{ErrorKind, NoAcknowledgeSource};
use kestrel_device_models::ina2xx::{Chip, Ina2xxModel};
use kestrel_drivers::ina2xx::{Ina2xx, Ina2xxError, Ina2xxKind};

const ADDR: u8 = 0x40;

#[test]
fn calibration_follows_the_datasheet_formula() {
    // INA219 on the common breakout: 0.1 Ω, so 3.2 A at the ±320 mV range; LSB 3.2 A / 32768
    // = 97.66 µA, CAL = trunc(0.04096 / (97.66 µA · 0.1 Ω)) = 4194, and the LSB that CAL
    // really gives is 0.04096 / (4194 · 0.1 Ω).
    let (cal, lsb) = Ina2xxKind::Ina219.calibration(0.1, 3.2).unwrap();
    assert_eq!(cal, 4194);
    assert!((lsb - 0.04096 / 419.4).abs() < 1e-15);
    // A current one step past the range is refused, naming it.
    let err = Ina2xxKind::Ina219.calibration(0.1, 3.2768).unwrap_err();
    assert_eq!(
        err,
        "3.2768 A through 0.1 Ω is 327.7 mV, past the 320.00 mV shunt range"
    );
    // INA226 with a 2 mΩ shunt and 16.384 A: 500 µA LSB, CAL = 0.00512 / (500 µA · 2 mΩ) = 5120.
    let (cal, lsb) = Ina2xxKind::Ina226.calibration(0.002, 16.384).unwrap();
    assert_eq!(cal, 5120);
    assert!((lsb - 500e-6).abs() < 1e-12);
    // A current whose shunt voltage the chip cannot measure is refused.
    let err = Ina2xxKind::Ina226.calibration(0.002, 60.0).unwrap_err();
    assert!(err.contains("shunt range"), "{err}");
    assert!(Ina2xxKind::Ina219.calibration(0.0, 1.0).is_err());
}

#[test]
fn the_ina226_reads_the_batterys_volts_amps_and_watts() {
    let mut model = Ina2xxModel::new(Chip::Ina226, ADDR, 0.002);
    model.volts = 12.0;
    model.amps = 10.0;
    let mut ina = Ina2xx::new(model, ADDR, Ina2xxKind::Ina226, 0.002, 16.384).unwrap();
    let r = ina.read().unwrap();
    assert!((r.bus_volts - 12.0).abs() < 1.25e-3, "{r:?}");
    assert!((r.shunt_volts - 0.020).abs() < 2.5e-6, "{r:?}");
    assert!((r.current_amps - 10.0).abs() < 500e-6, "{r:?}");
    assert!((r.power_watts - 120.0).abs() < 25.0 * 500e-6, "{r:?}");
    // Charging (current into the battery) reads negative.
    let mut model = ina.release();
    model.amps = -2.5;
    let mut ina = Ina2xx::new(model, ADDR, Ina2xxKind::Ina226, 0.002, 16.384).unwrap();
    let r = ina.read().unwrap();
    assert!((r.current_amps + 2.5).abs() < 500e-6, "{r:?}");
}

#[test]
fn the_ina219_reads_the_batterys_volts_amps_and_watts() {
    let mut model = Ina2xxModel::new(Chip::Ina219, ADDR, 0.1);
    model.volts = 11.1;
    model.amps = 1.5;
    let mut ina = Ina2xx::new(model, ADDR, Ina2xxKind::Ina219, 0.1, 3.2).unwrap();
    let r = ina.read().unwrap();
    assert!((r.bus_volts - 11.1).abs() < 4e-3, "{r:?}");
    assert!((r.current_amps - 1.5).abs() < 98e-6, "{r:?}");
    assert!((r.power_watts - 16.65).abs() < 0.01, "{r:?}");
}

#[test]
fn a_current_past_the_shunt_range_is_an_overflow_error_not_a_value() {
    let mut model = Ina2xxModel::new(Chip::Ina219, ADDR, 0.1);
    model.volts = 12.0;
    model.amps = 4.0; // 400 mV across the shunt: past ±320 mV
    let mut ina = Ina2xx::new(model, ADDR, Ina2xxKind::Ina219, 0.1, 3.2).unwrap();
    let err = ina.read().unwrap_err();
    assert!(matches!(err, Ina2xxError::Overflow { .. }));
    assert_eq!(
        err.to_string(),
        "INA219 at 0x40: math overflow (current past the calibrated range)"
    );
    let mut model = Ina2xxModel::new(Chip::Ina226, ADDR, 0.002);
    model.amps = 50.0;
    let mut ina = Ina2xx::new(model, ADDR, Ina2xxKind::Ina226, 0.002, 16.384).unwrap();
    assert!(matches!(ina.read(), Err(Ina2xxError::Overflow { .. })));
}

#[test]
fn the_wrong_chip_is_refused_by_its_identity() {
    // An INA219 where the board file says INA226: the id registers read 0.
    let model = Ina2xxModel::new(Chip::Ina219, ADDR, 0.002);
    let err = Ina2xx::new(model, ADDR, Ina2xxKind::Ina226, 0.002, 16.384).unwrap_err();
    assert!(matches!(err, Ina2xxError::Identity { .. }));
    assert!(
        err.to_string()
            .starts_with("INA226 at 0x40: manufacturer id 0x0000"),
        "{err}"
    );
    // An INA226 where the board file says INA219: its reset configuration is not 0x399F.
    let model = Ina2xxModel::new(Chip::Ina226, ADDR, 0.1);
    let err = Ina2xx::new(model, ADDR, Ina2xxKind::Ina219, 0.1, 3.2).unwrap_err();
    assert_eq!(
        err.to_string(),
        "INA219 at 0x40: configuration reads 0x4127 after reset, expected 0x399f"
    );
}

#[test]
fn no_chip_at_the_address_is_a_bus_error_naming_chip_and_address() {
    let model = Ina2xxModel::new(Chip::Ina226, 0x45, 0.002);
    let err = Ina2xx::new(model, ADDR, Ina2xxKind::Ina226, 0.002, 16.384).unwrap_err();
    match &err {
        Ina2xxError::Bus { bus_error, .. } => assert_eq!(
            embedded_hal::i2c::Error::kind(bus_error),
            ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)
        ),
        other => panic!("{other:?}"),
    }
    assert!(
        err.to_string().starts_with("INA226 at 0x40: I2C error"),
        "{err}"
    );
}
