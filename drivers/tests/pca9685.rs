//! The PCA9685 driver: the datasheet's prescale formula, its start-up on the wire, and pulse
//! widths read back from the register model.

mod common;

use common::{NoDelay, one};
use embedded_hal_mock::eh1::i2c::{Mock, Transaction};
use kestrel_device_models::pca9685::Pca9685Model;
use kestrel_drivers::pca9685::{self, Config, Pca9685};
use kestrel_drivers::{Chip, Error};

#[test]
fn prescale_is_the_datasheet_formula() {
    // prescale = round(25 MHz / (4096 · f)) − 1: 50 Hz → 121, 400 Hz → 14; the datasheet's
    // own example, 200 Hz → 30 (0x1E, its power-on value).
    assert_eq!(pca9685::prescale(25e6, 50.0).unwrap(), 121);
    assert_eq!(pca9685::prescale(25e6, 400.0).unwrap(), 14);
    assert_eq!(pca9685::prescale(25e6, 200.0).unwrap(), 30);
    // 400 Hz asked, 406.9 Hz had: the µs → counts scaling must use the latter.
    assert!((pca9685::frequency_hz(25e6, 14) - 406.901).abs() < 1e-3);
    for hz in [10.0, 2000.0] {
        let err = pca9685::prescale(25e6, hz).unwrap_err();
        assert!(
            matches!(
                err,
                Error::Config {
                    chip: Chip::Pca9685,
                    ..
                }
            ),
            "{err:?}"
        );
    }
}

/// Start-up on the wire (datasheet §7.3.1.1): sleep with auto-increment, totem-pole, every
/// output off, prescale while asleep and read back, wake, check RESTART, check MODE1.
#[test]
fn init_sequence_sleeps_sets_prescale_and_wakes() {
    let a = 0x40;
    let expectations = [
        Transaction::write(a, vec![0x00, 0x30]),
        Transaction::write_read(a, vec![0x00], vec![0x30]),
        Transaction::write(a, vec![0x01, 0x04]),
        Transaction::write_read(a, vec![0x01], vec![0x04]),
        Transaction::write(a, vec![0xFA, 0, 0, 0, 0x10]),
        Transaction::write(a, vec![0xFE, 14]),
        Transaction::write_read(a, vec![0xFE], vec![14]),
        Transaction::write(a, vec![0x00, 0x20]),
        // PWM was running before (RESTART reads 1): write RESTART to resume.
        Transaction::write_read(a, vec![0x00], vec![0xA0]),
        Transaction::write(a, vec![0x00, 0xA0]),
        Transaction::write_read(a, vec![0x00], vec![0x20]),
    ];
    let mut mock = Mock::new(&expectations);
    let pwm = Pca9685::new(&mut mock, Config::default(), &mut NoDelay).unwrap();
    assert_eq!(pwm.prescale(), 14);
    pwm.release();
    mock.done();
}

#[test]
fn pulse_widths_read_back_from_the_chip_within_one_count() {
    for hz in [50.0, 400.0] {
        let (bus, slot) = one(Pca9685Model::new(0x40));
        let cfg = Config {
            pwm_hz: hz,
            ..Config::default()
        };
        let mut pwm = Pca9685::new(bus.clone(), cfg, &mut NoDelay).unwrap();
        assert_eq!(
            bus.lock().device(slot).pulse_widths_us(),
            [0.0; 16],
            "off after start-up"
        );
        let pulses = [1000.0, 1234.5, 1500.0, 2000.0];
        pwm.set_pulses_us(0, &pulses).unwrap();
        pwm.set_pulse_us(7, 1100.0).unwrap();
        let one_count = pwm.period_us() / 4096.0;
        let chip = bus.lock();
        let model = chip.device(slot);
        assert_eq!(model.prescale(), pca9685::prescale(25e6, hz).unwrap());
        for (ch, want) in pulses.iter().enumerate() {
            let got = model.pulse_width_us(ch);
            assert!(
                (got - want).abs() <= one_count / 2.0 + 1e-9,
                "{hz} Hz ch{ch}: {got} vs {want}"
            );
        }
        assert!((model.pulse_width_us(7) - 1100.0).abs() <= one_count / 2.0 + 1e-9);
        assert_eq!(model.pulse_width_us(4), 0.0);
    }
}

#[test]
fn all_off_and_channel_off() {
    let (bus, slot) = one(Pca9685Model::new(0x40));
    let mut pwm = Pca9685::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    pwm.set_pulses_us(0, &[1500.0; 4]).unwrap();
    pwm.channel_off(2).unwrap();
    assert_eq!(bus.lock().device(slot).pulse_width_us(2), 0.0);
    assert!(bus.lock().device(slot).pulse_width_us(1) > 1400.0);
    pwm.all_off().unwrap();
    assert_eq!(bus.lock().device(slot).pulse_widths_us(), [0.0; 16]);
    // A pulse written after all-off drives again.
    pwm.set_pulse_us(0, 1200.0).unwrap();
    assert!(bus.lock().device(slot).pulse_width_us(0) > 1100.0);
}

#[test]
fn restart_after_a_previous_run_drives_again() {
    // A previous process left PWM running; a new start sleeps (RESTART goes 1), wakes and
    // must write RESTART, or the chip keeps its outputs stopped.
    let (bus, slot) = one(Pca9685Model::new(0x40));
    let mut first = Pca9685::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    first.set_pulse_us(0, 1500.0).unwrap();
    first.release();
    let mut second = Pca9685::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    assert_eq!(
        bus.lock().device(slot).pulse_width_us(0),
        0.0,
        "all off during start-up"
    );
    second.set_pulse_us(0, 1300.0).unwrap();
    let got = bus.lock().device(slot).pulse_width_us(0);
    assert!((got - 1300.0).abs() < 1.0, "{got}");
}

#[test]
fn bad_pulses_and_channels_are_refused() {
    let (bus, _) = one(Pca9685Model::new(0x40));
    let mut pwm = Pca9685::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    // At 406.9 Hz one period is 2457.6 µs.
    assert!(pwm.set_pulse_us(0, 2500.0).is_err());
    assert!(pwm.set_pulse_us(0, -1.0).is_err());
    assert!(pwm.set_pulses_us(14, &[1000.0; 3]).is_err());
    assert!(pwm.channel_off(16).is_err());
    // Nothing answers at 0x41.
    let cfg = Config {
        address: 0x41,
        ..Config::default()
    };
    let err = Pca9685::new(bus.clone(), cfg, &mut NoDelay).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("PCA9685 at 0x41: I2C transfer failed"),
        "{err}"
    );
}
