//! The INA219 / INA226 register model against the datasheets, through `embedded_hal::i2c::I2c`
//! and without the driver.

use embedded_hal::i2c::{Error, ErrorKind, I2c, NoAcknowledgeSource};
use kestrel_device_models::ina2xx::{Chip, Ina2xxModel};

fn reg(m: &mut Ina2xxModel, r: u8) -> u16 {
    let mut b = [0u8; 2];
    m.write_read(0x40, &[r], &mut b).unwrap();
    u16::from_be_bytes(b)
}

fn set(m: &mut Ina2xxModel, r: u8, v: u16) {
    let [hi, lo] = v.to_be_bytes();
    m.write(0x40, &[r, hi, lo]).unwrap();
}

#[test]
fn another_address_is_not_acknowledged() {
    let mut m = Ina2xxModel::new(Chip::Ina226, 0x40, 0.002);
    let err = m.write(0x41, &[0]).unwrap_err();
    assert_eq!(
        err.kind(),
        ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)
    );
}

#[test]
fn power_on_and_reset_give_the_datasheet_defaults() {
    let mut m = Ina2xxModel::new(Chip::Ina219, 0x40, 0.1);
    assert_eq!(reg(&mut m, 0x00), 0x399F);
    set(&mut m, 0x05, 4096);
    set(&mut m, 0x00, 0x019F);
    assert_eq!(reg(&mut m, 0x00), 0x019F);
    set(&mut m, 0x00, 0x8000);
    assert_eq!((reg(&mut m, 0x00), reg(&mut m, 0x05)), (0x399F, 0));
    let mut m = Ina2xxModel::new(Chip::Ina226, 0x40, 0.002);
    assert_eq!(reg(&mut m, 0x00), 0x4127);
    assert_eq!((reg(&mut m, 0xFE), reg(&mut m, 0xFF)), (0x5449, 0x2260));
}

#[test]
fn the_ina219_computes_current_and_power_from_the_calibration() {
    // 0.1 Ω, 2 A, 12 V: shunt 200 mV = 20 000 × 10 µV; CAL 4096 → current 20 000;
    // bus 12 V / 4 mV = 3000 in bits 15..3 with CNVR; power 20 000 × 3000 / 5000 = 12 000.
    let mut m = Ina2xxModel::new(Chip::Ina219, 0x40, 0.1);
    m.volts = 12.0;
    m.amps = 2.0;
    assert_eq!(reg(&mut m, 0x04), 0, "no current before calibration");
    set(&mut m, 0x05, 4096);
    assert_eq!(reg(&mut m, 0x01), 20_000);
    assert_eq!(reg(&mut m, 0x02), 3000 << 3 | 0b10);
    assert_eq!(reg(&mut m, 0x04), 20_000);
    assert_eq!(reg(&mut m, 0x03), 12_000);
    // Bit 0 of the INA219 calibration reads 0; shunt registers ignore writes.
    set(&mut m, 0x05, 4097);
    assert_eq!(reg(&mut m, 0x05), 4096);
    set(&mut m, 0x01, 0);
    assert_eq!(reg(&mut m, 0x01), 20_000);
    // Past ±320 mV the shunt clips and OVF sets.
    m.amps = 4.0;
    assert_eq!(reg(&mut m, 0x01), 32_000);
    assert_eq!(reg(&mut m, 0x02) & 1, 1);
}

#[test]
fn the_ina226_computes_current_and_power_from_the_calibration() {
    // 2 mΩ, −5 A (charging), 16.8 V: shunt −10 mV = −4000 × 2.5 µV; CAL 5120 → current
    // −4000 × 5120 / 2048 = −10 000; bus 16.8 V / 1.25 mV = 13 440; power 10 000 × 13 440 /
    // 20 000 = 6720.
    let mut m = Ina2xxModel::new(Chip::Ina226, 0x40, 0.002);
    m.volts = 16.8;
    m.amps = -5.0;
    set(&mut m, 0x05, 5120);
    assert_eq!(reg(&mut m, 0x01) as i16, -4000);
    assert_eq!(reg(&mut m, 0x02), 13_440);
    assert_eq!(reg(&mut m, 0x04) as i16, -10_000);
    assert_eq!(reg(&mut m, 0x03), 6720);
    assert_eq!(reg(&mut m, 0x06) & 0x4, 0);
    m.amps = 45.0; // 90 mV: past ±81.92 mV
    assert_eq!(reg(&mut m, 0x06) & 0x4, 0x4);
}

#[test]
fn a_long_read_repeats_the_register_and_a_pointer_write_selects_it() {
    let mut m = Ina2xxModel::new(Chip::Ina226, 0x40, 0.002);
    m.write(0x40, &[0xFE]).unwrap();
    let mut b = [0u8; 4];
    m.read(0x40, &mut b).unwrap();
    assert_eq!(b, [0x54, 0x49, 0x54, 0x49]);
}
