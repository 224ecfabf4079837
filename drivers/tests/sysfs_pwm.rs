//! The sysfs PWM driver on a temporary directory laid out like `/sys/class/pwm`. What this
//! cannot show: the kernel's own checks (EBUSY on a second export, EINVAL on a period shorter
//! than the duty cycle, the PWM hardware's rounding); the read-back catches the latter on a
//! board.

use std::fs;
use std::path::Path;

use kestrel_drivers::sysfs_pwm::{SysfsPwm, SysfsPwmError};

/// `pwmchip0` with `npwm` channels; `exported` lists channels whose `pwmN/` already exists
/// with its attributes (as the kernel creates them on export).
fn chip(root: &Path, npwm: u32, exported: &[u32]) {
    let chip = root.join("pwmchip0");
    fs::create_dir_all(&chip).unwrap();
    fs::write(chip.join("npwm"), format!("{npwm}\n")).unwrap();
    fs::write(chip.join("export"), "").unwrap();
    for ch in exported {
        let dir = chip.join(format!("pwm{ch}"));
        fs::create_dir_all(&dir).unwrap();
        for attr in ["period", "duty_cycle", "enable"] {
            fs::write(dir.join(attr), "0\n").unwrap();
        }
    }
}

fn attr(root: &Path, ch: u32, name: &str) -> String {
    fs::read_to_string(root.join(format!("pwmchip0/pwm{ch}/{name}")))
        .unwrap()
        .trim()
        .to_owned()
}

#[test]
fn open_sets_period_zero_duty_and_enable_then_pulses_are_written_in_nanoseconds() {
    let dir = tempfile::tempdir().unwrap();
    chip(dir.path(), 4, &[0, 1, 2, 3]);
    let mut pwm = SysfsPwm::open(dir.path(), 0, &[0, 1, 2, 3], 400).unwrap();
    assert_eq!(pwm.period_ns(), 2_500_000);
    assert_eq!(pwm.len(), 4);
    for ch in 0..4 {
        assert_eq!(attr(dir.path(), ch, "period"), "2500000");
        assert_eq!(attr(dir.path(), ch, "duty_cycle"), "0");
        assert_eq!(attr(dir.path(), ch, "enable"), "1");
    }
    pwm.set_pulse_us(2, 1100).unwrap();
    assert_eq!(attr(dir.path(), 2, "duty_cycle"), "1100000");
    let err = pwm.set_pulse_us(2, 2600).unwrap_err();
    assert!(
        err.to_string().contains("longer than the 2500 µs period"),
        "{err}"
    );
    pwm.all_off().unwrap();
    assert_eq!(attr(dir.path(), 2, "duty_cycle"), "0");
    assert_eq!(attr(dir.path(), 2, "enable"), "0");
}

#[test]
fn a_channel_that_does_not_appear_after_export_is_refused_with_its_path() {
    let dir = tempfile::tempdir().unwrap();
    chip(dir.path(), 4, &[0]);
    let err = SysfsPwm::open(dir.path(), 0, &[0, 1], 50).unwrap_err();
    let want = dir.path().join("pwmchip0/pwm1");
    match &err {
        SysfsPwmError::NotExported { path } => assert_eq!(path, &want),
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains(&*want.to_string_lossy()), "{err}");
    // The driver asked the kernel for it; channel 0 existed and was not exported again.
    let export = fs::read_to_string(dir.path().join("pwmchip0/export")).unwrap();
    assert_eq!(export, "1");
}

#[test]
fn a_missing_chip_a_channel_past_npwm_and_a_missing_attribute_are_errors_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let err = SysfsPwm::open(dir.path(), 0, &[0], 50).unwrap_err();
    assert!(matches!(err, SysfsPwmError::NoChip { .. }));
    assert!(
        err.to_string().contains("pwmchip0: no such PWM chip"),
        "{err}"
    );

    chip(dir.path(), 2, &[0, 1]);
    let err = SysfsPwm::open(dir.path(), 0, &[0, 2], 50).unwrap_err();
    assert!(
        err.to_string()
            .ends_with("channel 2 asked for, the chip has 2"),
        "{err}"
    );

    fs::remove_file(dir.path().join("pwmchip0/pwm1/enable")).unwrap();
    let err = SysfsPwm::open(dir.path(), 0, &[1], 50).unwrap_err();
    assert!(err.to_string().contains("pwm1/enable"), "{err}");
    // Not created: a missing attribute is an error, as on sysfs.
    assert!(!dir.path().join("pwmchip0/pwm1/enable").exists());
}

#[test]
fn a_frequency_out_of_range_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    chip(dir.path(), 1, &[0]);
    assert!(SysfsPwm::open(dir.path(), 0, &[0], 0).is_err());
    assert!(SysfsPwm::open(dir.path(), 0, &[0], 100_000).is_err());
    assert_eq!(attr(dir.path(), 0, "period"), "0");
}
