//! The MS5611 driver on its command model: the datasheet example through the model, the
//! conversion cycle a 400 Hz loop polls without waiting, the CRC and ADC-read failures.

mod common;

use common::{NoDelay, at, one};
use embedded_hal::i2c::I2c;
use embedded_hal_mock::eh1::i2c::{Mock, Transaction};
use kestrel_device_models::PhysicalState;
use kestrel_device_models::ms5611::{DATASHEET_C, Ms5611Model};
use kestrel_drivers::ms5611::{self, Calibration, Config, Ms5611, Osr};
use kestrel_drivers::{Chip, Error};

fn state(t_us: u64, pressure_pa: f64, temperature_c: f64) -> PhysicalState {
    PhysicalState {
        static_pressure_pa: pressure_pa,
        temperature_c,
        ..at(t_us)
    }
}

/// Poll as a 400 Hz loop does (every 2.5 ms) until a sample comes, returning it and the
/// number of polls it took.
fn poll_until_sample(
    baro: &mut Ms5611<kestrel_device_models::SharedBus>,
    bus: &kestrel_device_models::SharedBus,
    t_us: &mut u64,
    p: f64,
    temp: f64,
) -> (ms5611::BaroSample, u32) {
    for polls in 1..100 {
        *t_us += 2500;
        bus.advance(&state(*t_us, p, temp));
        if let Some(s) = baro.poll(*t_us).unwrap() {
            return (s, polls);
        }
    }
    panic!("no sample in 100 polls");
}

#[test]
fn model_counts_for_the_datasheet_example_compensate_to_it() {
    // The datasheet's typical values: 1000.09 mbar at 20.07 °C.
    let model = Ms5611Model::new(0x77);
    let (d1, d2) = model.raw_counts(100_009.0, 20.07);
    let cal = Calibration { c: DATASHEET_C };
    assert_eq!(ms5611::compensate(&cal, d1, d2), (2007, 100_009));
    // and D1 lands within a few counts of the datasheet's D1 = 9085466
    assert!((i64::from(d1) - 9_085_466).abs() < 300, "{d1}");
}

#[test]
fn round_trip_within_one_lsb_warm_cold_and_very_cold() {
    // 1 Pa (0.01 mbar) and 0.01 °C are the chip's output resolution; −10 °C and −30 °C take
    // the second-order branches (below 20 °C, below −15 °C).
    for (p, temp) in [
        (101_325.0, 25.0),
        (89_876.0, -10.0),
        (70_000.0, -30.0),
        (120_000.0, 60.0),
    ] {
        let (bus, _) = one(Ms5611Model::new(0x77));
        let mut baro = Ms5611::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
        let mut t = 0;
        let (s, _) = poll_until_sample(&mut baro, &bus, &mut t, p, temp);
        assert!(
            (s.pressure_pa - p).abs() <= 1.0,
            "{p} Pa at {temp} °C: {s:?}"
        );
        assert!(
            (s.temperature_c - temp).abs() <= 0.01,
            "{p} Pa at {temp} °C: {s:?}"
        );
    }
}

#[test]
fn a_400hz_loop_is_never_held_and_samples_come_at_the_conversion_rate() {
    let (bus, _) = one(Ms5611Model::new(0x77));
    let cfg = Config {
        osr: Osr::Osr4096,
        pressure_per_temperature: 4,
        ..Config::default()
    };
    let mut baro = Ms5611::new(bus.clone(), cfg, &mut NoDelay).unwrap();
    let mut samples = 0;
    let mut polls_with_nothing = 0;
    // One simulated second polled every 2.5 ms: each poll returns at once (it is a state
    // machine, nothing in it waits); a result is read only once 9.04 ms have passed.
    for k in 0..400u64 {
        let t = k * 2500;
        bus.advance(&state(t, 100_000.0, 20.0));
        match baro.poll(t).unwrap() {
            Some(s) => {
                samples += 1;
                assert_eq!(s.time_us, t);
            }
            None => polls_with_nothing += 1,
        }
    }
    // A conversion takes 4 polls (10 ms ≥ 9.04 ms); 4 pressures per temperature: 5
    // conversions of 10 ms per 4 samples → 80 Hz.
    assert!((78..=82).contains(&samples), "{samples}");
    assert_eq!(samples + polls_with_nothing, 400);
}

#[test]
fn bad_prom_crc_is_refused_naming_the_chip() {
    let mut model = Ms5611Model::new(0x77);
    // One flipped bit in C3: the stored CRC no longer matches.
    let c3 = model.prom()[3];
    model.poke_prom(3, c3 ^ 0x0100);
    let (bus, _) = one(model);
    let err = Ms5611::new(bus, Config::default(), &mut NoDelay).unwrap_err();
    assert!(
        matches!(
            err,
            Error::Crc {
                chip: Chip::Ms5611,
                address: 0x77,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string().starts_with("MS5611 at 0x77: PROM CRC-4"),
        "{err}"
    );
}

#[test]
fn a_zero_adc_read_is_an_error_and_the_cycle_restarts() {
    let (bus, _) = one(Ms5611Model::new(0x77));
    let mut baro = Ms5611::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    assert!(baro.poll(0).unwrap().is_none()); // D2 started
    // A brown-out resets the chip mid-conversion: its ADC read then answers 0.
    bus.clone().write(0x77, &[ms5611::CMD_RESET]).unwrap();
    bus.advance(&at(10_000));
    let err = baro.poll(10_000).unwrap_err();
    assert!(err.to_string().contains("returned 0"), "{err}");
    // The next polls start over and give a sample again.
    let mut t = 10_000;
    let (s, _) = poll_until_sample(&mut baro, &bus, &mut t, 101_325.0, 15.0);
    assert!((s.pressure_pa - 101_325.0).abs() <= 1.0);
}

/// Start-up on the wire: reset, then the eight PROM words at 0xA0, 0xA2, .. 0xAE.
#[test]
fn init_sequence_is_reset_then_prom() {
    let prom = *Ms5611Model::new(0x77).prom();
    let mut expectations = vec![Transaction::write(0x77, vec![0x1E])];
    for (i, w) in prom.iter().enumerate() {
        expectations.push(Transaction::write_read(
            0x77,
            vec![0xA0 + 2 * i as u8],
            w.to_be_bytes().to_vec(),
        ));
    }
    // Then one poll starts a D2 conversion at OSR 4096 (0x58).
    expectations.push(Transaction::write(0x77, vec![0x58]));
    let mut mock = Mock::new(&expectations);
    let mut baro = Ms5611::new(&mut mock, Config::default(), &mut NoDelay).unwrap();
    assert_eq!(baro.calibration().c, DATASHEET_C);
    assert!(baro.poll(0).unwrap().is_none());
    baro.release();
    mock.done();
}

#[test]
fn the_age_of_a_sample_dates_the_air_it_measured() {
    // The air thins by 4 Pa every 2.5 ms poll (a fast climb): the pressure a sample reports is
    // the one of its conversion's start, which its age names (10 ms at OSR 4096 polled at
    // 400 Hz), not the one of the poll that read it.
    let (bus, _) = one(Ms5611Model::new(0x77));
    let mut baro = Ms5611::new(bus.clone(), Config::default(), &mut NoDelay).unwrap();
    let air = |t_us: u64| 101_000.0 - 4.0 * (t_us / 2500) as f64;
    let mut t = 0;
    let mut samples = 0;
    while samples < 10 {
        t += 2500;
        bus.advance(&state(t, air(t), 20.0));
        if let Some(s) = baro.poll(t).unwrap() {
            let age = s.age_us(t);
            assert_eq!(age, 10_000, "{s:?}");
            assert!(
                (s.pressure_pa - air(t - age)).abs() <= 1.0,
                "{s:?} age {age}"
            );
            assert!((s.pressure_pa - air(t)).abs() >= 15.0, "{s:?}");
            samples += 1;
        }
    }
}
