//! The board over the register models: the GY-86, a PCA9685 and an INA226 on one simulated
//! `/dev/i2c-1`, SBUS and u-blox bytes on in-memory UARTs. The same `Board::open` and
//! `Board::read` a flight runs, with the drivers unchanged; a known physical state in the
//! chips' axes reads back in the body frame after each sensor's rotation.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use kestrel_device_models::gnss::GnssState;
use kestrel_device_models::ina2xx::{Chip as InaChip, Ina2xxModel};
use kestrel_device_models::mpu6050::Mpu6050Model;
use kestrel_device_models::pca9685::Pca9685Model;
use kestrel_device_models::sbus::{SbusState, us_to_raw};
use kestrel_device_models::ubx::UbxReceiver;
use kestrel_device_models::{Bus, PhysicalState, SharedBus, Slot};
use kestrel_drivers::sbus::LostReason;
use kestrel_linux_board::board::{ByteQueue, SimPlatform};
use kestrel_linux_board::{Board, BoardConfig, Rotation};

const G: f64 = 9.80665;
const ACCEL_LSB: f64 = G / 4096.0;
const GYRO_LSB: f64 = 1.0 / 16.4 * std::f64::consts::PI / 180.0;
const MAG_LSB: f64 = 1.0 / 1090.0;

fn shipped(name: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../boards")
        .join(name);
    std::fs::read_to_string(p).unwrap()
}

/// The 1-based line of the shipped PCA9685 board that starts with `prefix`.
fn line(prefix: &str) -> usize {
    shipped("gy86-pca9685.toml")
        .lines()
        .position(|l| l.starts_with(prefix))
        .unwrap()
        + 1
}

/// Replace the first line starting with `from`.
fn edit(text: &str, from: &str, to: &str) -> String {
    let mut done = false;
    let lines: Vec<String> = text
        .lines()
        .map(|l| {
            if !done && l.starts_with(from) {
                done = true;
                to.to_string()
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(done, "no line {from:?}");
    lines.join("\n") + "\n"
}

/// The shipped PCA9685 board with the compass turned YAW_90 and the motors on outputs
/// 2, 0, 3, 1, so neither the rotations nor the channel map is the identity.
fn test_board() -> BoardConfig {
    let text = shipped("gy86-pca9685.toml");
    let text = edit(
        &text,
        "orientation = \"ROLL_180\"",
        "orientation = \"ROLL_180\"",
    );
    // The second orientation line is the compass's.
    let at = text.rfind("orientation = \"ROLL_180\"").unwrap();
    let text = format!(
        "{}orientation = \"YAW_90\"{}",
        &text[..at],
        &text[at + "orientation = \"ROLL_180\"".len()..]
    );
    let text = edit(&text, "channels = [0, 1, 2, 3]", "channels = [2, 0, 3, 1]");
    BoardConfig::parse(Path::new("boards/test.toml"), &text).unwrap()
}

struct Rig {
    bus: SharedBus,
    mpu: Slot<Mpu6050Model>,
    pca: Slot<Pca9685Model>,
    ina: Slot<Ina2xxModel>,
    rc: ByteQueue,
    gps: ByteQueue,
    platform: SimPlatform<SharedBus>,
}

fn rig() -> Rig {
    let (mut bus, gy86) = Bus::gy86();
    let pca = bus.attach(Pca9685Model::new(0x40));
    let ina = bus.attach(Ina2xxModel::new(InaChip::Ina226, 0x41, 0.001));
    let bus = bus.shared();
    let (rc, gps) = (ByteQueue::default(), ByteQueue::default());
    let platform = SimPlatform {
        buses: HashMap::from([(PathBuf::from("/dev/i2c-1"), bus.clone())]),
        uarts: HashMap::from([
            (PathBuf::from("/dev/ttyAMA0"), rc.clone()),
            (PathBuf::from("/dev/ttyS0"), gps.clone()),
        ]),
        sysfs_root: None,
    };
    Rig {
        bus,
        mpu: gy86.mpu6050,
        pca,
        ina,
        rc,
        gps,
        platform,
    }
}

/// The state in the chips' axes (every chip on the bus senses the same one).
fn state(t_us: u64) -> PhysicalState {
    PhysicalState {
        time_us: t_us,
        specific_force_mps2: [1.5, -2.0, 9.0],
        body_rate_rads: [0.1, -0.25, 0.4],
        magnetic_field_gauss: [0.21, 0.05, -0.43],
        static_pressure_pa: 97_000.0,
        temperature_c: 24.0,
    }
}

fn close(what: &str, got: [f64; 3], want: [f64; 3], lsb: f64) {
    for i in 0..3 {
        assert!(
            (got[i] - want[i]).abs() <= lsb,
            "{what}[{i}]: got {got:?}, want {want:?} (1 LSB = {lsb})"
        );
    }
}

#[test]
fn a_known_state_reads_back_in_the_body_frame_through_each_sensors_rotation() {
    let mut r = rig();
    r.bus.lock().device_mut(r.ina).volts = 15.2;
    r.bus.lock().device_mut(r.ina).amps = 12.5;
    let cfg = test_board();
    let mut board = Board::open(&cfg, &mut r.platform).unwrap();
    assert_eq!(board.imu_period_us(), 1000.0);

    let chip = state(0);
    let accel = Rotation::ROLL_180.rotate(chip.specific_force_mps2);
    let gyro = Rotation::ROLL_180.rotate(chip.body_rate_rads);
    let mag = Rotation::YAW_90.rotate(chip.magnetic_field_gauss);
    // ROLL_180 and YAW_90 written out, so the test does not only repeat the code's matrix.
    assert_eq!(accel, [1.5, 2.0, -9.0]);
    assert_eq!(mag, [-0.05, 0.21, -0.43]);

    let (mut imu_n, mut baro_n, mut mag_n, mut bat_n) = (0, 0, 0, 0);
    for k in 1..=400u64 {
        let t = k * 2500;
        r.bus.advance(&state(t));
        let s = board.read(t);
        assert_eq!(s.time_us, t);
        if let Some(imu) = s.imu {
            close("accel", imu.accel_mps2, accel, ACCEL_LSB);
            close("gyro", imu.gyro_rads, gyro, GYRO_LSB);
            imu_n += imu.samples;
        }
        if let Some(b) = s.baro {
            assert!((b.pressure_pa - 97_000.0).abs() <= 1.0, "{b:?}");
            assert!((b.temperature_c - 24.0).abs() <= 0.01, "{b:?}");
            baro_n += 1;
        }
        if let Some(m) = s.mag_gauss {
            close("mag", m, mag, MAG_LSB);
            mag_n += 1;
        }
        if let Some(b) = s.battery {
            assert!((b.bus_volts - 15.2).abs() <= 1.25e-3, "{b:?}");
            assert!(
                (b.current_amps - 12.5).abs() <= 60.0 / 32768.0 * 1.01,
                "{b:?}"
            );
            bat_n += 1;
        }
        assert!(board.take_complaint().is_none());
    }
    assert_eq!(imu_n, 1000, "every FIFO sample of one second");
    assert!((78..=82).contains(&baro_n), "{baro_n}");
    assert!((74..=76).contains(&mag_n), "{mag_n}");
    assert_eq!(bat_n, 10, "10 Hz");
}

#[test]
fn motor_outputs_read_back_from_the_pca9685_through_the_channel_map_and_clamped() {
    let mut r = rig();
    let mut board = Board::open(&test_board(), &mut r.platform).unwrap();
    // Open leaves every output off.
    assert_eq!(r.bus.lock().device(r.pca).pulse_widths_us(), [0.0; 16]);
    board
        .write_motors(&[1100.0, 1520.0, 2500.0, f64::NAN])
        .unwrap();
    let pca = r.bus.lock();
    let m = pca.device(r.pca);
    assert!(
        (m.frequency_hz() - 406.9).abs() < 0.1,
        "{}",
        m.frequency_hz()
    );
    let count_us = 1e6 / m.frequency_hz() / 4096.0;
    // motor 1 → output 2, motor 2 → 0, motor 3 → 3 (2500 clamped to MOT_PWM_MAX 2000),
    // motor 4 → 1 (NaN is MOT_PWM_MIN 1000).
    for (out, want) in [(2, 1100.0), (0, 1520.0), (3, 2000.0), (1, 1000.0)] {
        let got = m.pulse_width_us(out);
        assert!(
            (got - want).abs() <= count_us,
            "output {out}: {got} µs, want {want}"
        );
    }
    for out in 4..16 {
        assert_eq!(m.pulse_width_us(out), 0.0, "output {out} unused");
    }
    drop(pca);
    board.write_motors(&[0.0, 900.0, 1000.0, 1999.0]).unwrap();
    assert!((r.bus.lock().device(r.pca).pulse_width_us(2) - 1000.0).abs() <= count_us);
    board.motors_off().unwrap();
    assert_eq!(r.bus.lock().device(r.pca).pulse_widths_us(), [0.0; 16]);
    board.motors_off().unwrap();
}

#[test]
fn sbus_gives_channels_then_pilot_input_lost_on_failsafe_and_on_silence() {
    let mut r = rig();
    let mut board = Board::open(&test_board(), &mut r.platform).unwrap();
    let lost = |s: kestrel_linux_board::BoardSample| s.rc.unwrap().unwrap_err().reason;
    assert_eq!(lost(board.read(1000)), LostReason::NeverReceived);
    let mut frame = SbusState::all(us_to_raw(1500));
    frame.raw[2] = us_to_raw(1100);
    r.rc.push(&frame.encode());
    let ch = board.read(10_000).rc.unwrap().unwrap();
    assert_eq!((ch.us[0], ch.us[2]), (1500, 1100));
    // Still good within RC_FS_TIMEOUT, lost after it.
    assert!(board.read(400_000).rc.unwrap().is_ok());
    assert!(matches!(
        lost(board.read(600_000)),
        LostReason::Timeout { .. }
    ));
    frame.failsafe = true;
    r.rc.push(&frame.encode());
    assert_eq!(lost(board.read(610_000)), LostReason::ReceiverFailsafe);
}

#[test]
fn the_gps_is_configured_at_open_and_nav_pvt_arrives_as_a_fix() {
    let mut r = rig();
    let mut board = Board::open(&test_board(), &mut r.platform).unwrap();
    let written = r.gps.take_written();
    assert_eq!(
        &written[..2],
        &[0xB5, 0x62],
        "UBX configuration sent at open"
    );
    assert!(board.read(1000).gps.is_none());
    let gnss = GnssState::fixed_at(47.397742, 8.545594, 488.0);
    r.gps
        .push(&UbxReceiver { tow_at_boot_ms: 0 }.nav_pvt(&gnss));
    let p = board.read(2000).gps.expect("a NAV-PVT");
    assert!((p.latitude_deg - 47.397742).abs() < 1e-7);
    assert!((p.longitude_deg - 8.545594).abs() < 1e-7);
    assert!(p.is_3d_fix());
    assert!(board.read(3000).gps.is_none(), "one frame, one solution");
}

/// Nothing on the PCA9685 has been written: it is still asleep with every output at its
/// power-on value.
fn untouched(r: &Rig) {
    let bus = r.bus.lock();
    let m = bus.device(r.pca);
    assert!(m.asleep(), "PCA9685 woken before every device opened");
    assert_eq!(m.pulse_widths_us(), [0.0; 16]);
}

#[test]
fn a_wrong_who_am_i_names_the_imu_the_file_and_the_line_and_writes_no_output() {
    let mut r = rig();
    r.bus.lock().device_mut(r.mpu).poke(0x75, 0x70);
    let err = Board::open(&test_board(), &mut r.platform).unwrap_err();
    let text = err.to_string();
    assert_eq!(
        text,
        format!(
            "boards/test.toml:{}: imu on /dev/i2c-1: MPU6050 at 0x68: identity register 0x75 reads 0x70, expected 0x68 (wrong chip or wrong address)",
            line("address = 0x68")
        )
    );
    untouched(&r);
}

#[test]
fn a_uart_that_does_not_open_names_it_and_writes_no_output() {
    let mut r = rig();
    r.platform.uarts.remove(Path::new("/dev/ttyS0"));
    let err = Board::open(&test_board(), &mut r.platform).unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with(&format!(
            "boards/test.toml:{}: gps (u-blox) UART /dev/ttyS0: ",
            line("uart = \"/dev/ttyS0\"")
        )),
        "{text}"
    );
    assert!(!text.contains('\n'));
    untouched(&r);
}

#[test]
fn a_missing_chip_names_it() {
    // A GY-86 alone: no PCA9685 and no INA226 answer.
    let (bus, _) = Bus::gy86();
    let mut platform = SimPlatform {
        buses: HashMap::from([(PathBuf::from("/dev/i2c-1"), bus.shared())]),
        uarts: HashMap::from([
            (PathBuf::from("/dev/ttyAMA0"), ByteQueue::default()),
            (PathBuf::from("/dev/ttyS0"), ByteQueue::default()),
        ]),
        sysfs_root: None,
    };
    let err = Board::open(&test_board(), &mut platform).unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with(&format!(
            "boards/test.toml:{}: battery on /dev/i2c-1: INA226 at 0x41: ",
            line("address = 0x41")
        )),
        "{text}"
    );
}

#[cfg(feature = "linux")]
#[test]
fn a_board_naming_dev_i2c_99_fails_with_one_line_naming_it_and_its_line() {
    use kestrel_linux_board::board::LinuxPlatform;
    assert!(!Path::new("/dev/i2c-99").exists());
    let text = edit(
        &shipped("gy86-pca9685.toml"),
        "i2c = ",
        "i2c = \"/dev/i2c-99\"",
    );
    let cfg = BoardConfig::parse(Path::new("boards/gy86-pca9685.toml"), &text).unwrap();
    let err = Board::open(&cfg, &mut LinuxPlatform).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "boards/gy86-pca9685.toml:{}: I2C bus /dev/i2c-99 (imu): cannot open: No such file or directory (os error 2)",
            line("i2c = ")
        )
    );
}

#[cfg(feature = "linux")]
#[test]
fn the_shipped_board_on_a_machine_without_dev_i2c_1_fails_naming_it() {
    if Path::new("/dev/i2c-1").exists() {
        return; // a real board: nothing to show here
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/gy86-pca9685.toml");
    let err = Board::open_linux(&path).unwrap_err().to_string();
    let want = format!(
        "gy86-pca9685.toml:{}: I2C bus /dev/i2c-1 (imu): cannot open: No such file or directory (os error 2)",
        line("i2c = ")
    );
    assert!(err.ends_with(&want), "{err}");
    assert!(!err.contains('\n'));
}

#[test]
fn the_sysfs_board_writes_pulses_in_nanoseconds_through_its_channel_map() {
    let dir = tempfile::tempdir().unwrap();
    let chip = dir.path().join("pwmchip0");
    std::fs::create_dir_all(&chip).unwrap();
    std::fs::write(chip.join("npwm"), "4\n").unwrap();
    std::fs::write(chip.join("export"), "").unwrap();
    for ch in 0..4 {
        let d = chip.join(format!("pwm{ch}"));
        std::fs::create_dir_all(&d).unwrap();
        for a in ["period", "duty_cycle", "enable"] {
            std::fs::write(d.join(a), "0\n").unwrap();
        }
    }
    let attr = |ch: u32, a: &str| {
        std::fs::read_to_string(chip.join(format!("pwm{ch}/{a}")))
            .unwrap()
            .trim()
            .to_string()
    };
    let text = edit(
        &shipped("gy86-sysfs.toml"),
        "channels = ",
        "channels = [1, 0, 3, 2]",
    );
    let cfg = BoardConfig::parse(Path::new("boards/gy86-sysfs.toml"), &text).unwrap();
    let mut r = rig();
    r.platform.sysfs_root = Some(dir.path().to_path_buf());
    let mut board = Board::open(&cfg, &mut r.platform).unwrap();
    for ch in 0..4 {
        assert_eq!(attr(ch, "period"), "2500000");
        assert_eq!(attr(ch, "duty_cycle"), "0");
        assert_eq!(attr(ch, "enable"), "1");
    }
    board.write_motors(&[1100.0, 1250.4, 3000.0, -5.0]).unwrap();
    assert_eq!(attr(1, "duty_cycle"), "1100000");
    assert_eq!(attr(0, "duty_cycle"), "1250000");
    assert_eq!(attr(3, "duty_cycle"), "2000000");
    assert_eq!(attr(2, "duty_cycle"), "1000000");
    board.motors_off().unwrap();
    for ch in 0..4 {
        assert_eq!(attr(ch, "duty_cycle"), "0");
        assert_eq!(attr(ch, "enable"), "0");
    }
}

#[test]
fn the_sysfs_board_without_its_pwm_chip_fails_naming_it_and_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = BoardConfig::parse(
        Path::new("boards/gy86-sysfs.toml"),
        &shipped("gy86-sysfs.toml"),
    )
    .unwrap();
    let mut r = rig();
    r.platform.sysfs_root = Some(dir.path().to_path_buf());
    let err = Board::open(&cfg, &mut r.platform).unwrap_err().to_string();
    assert!(err.starts_with("boards/gy86-sysfs.toml:"), "{err}");
    assert!(err.contains("pwm (sysfs) pwmchip0: sysfs PWM"), "{err}");
    assert!(err.contains("no such PWM chip"), "{err}");
}

#[test]
fn a_qmc5883l_board_with_crsf_reads_its_compass_and_channels() {
    use kestrel_device_models::ms5611::Ms5611Model;
    use kestrel_device_models::qmc5883l::Qmc5883lModel;
    // The QMC5883L sits on the bus itself: no bypass.
    let mut bus = Bus::new();
    bus.attach(Mpu6050Model::new(0x68));
    bus.attach(Qmc5883lModel::new());
    bus.attach(Ms5611Model::new(0x77));
    bus.attach(Pca9685Model::new(0x40));
    bus.attach(Ina2xxModel::new(InaChip::Ina226, 0x41, 0.001));
    let bus = bus.shared();
    let rc = ByteQueue::default();
    let mut platform = SimPlatform {
        buses: HashMap::from([(PathBuf::from("/dev/i2c-1"), bus.clone())]),
        uarts: HashMap::from([
            (PathBuf::from("/dev/ttyAMA0"), rc.clone()),
            (PathBuf::from("/dev/ttyS0"), ByteQueue::default()),
        ]),
        sysfs_root: None,
    };
    let text = edit(
        &shipped("gy86-pca9685.toml"),
        "kind = \"hmc5883l\"",
        "kind = \"qmc5883l\"",
    );
    let text = edit(&text, "protocol = \"sbus\"", "protocol = \"crsf\"");
    let cfg = BoardConfig::parse(Path::new("boards/q.toml"), &text).unwrap();
    let mut board = Board::open(&cfg, &mut platform).unwrap();
    let want = Rotation::ROLL_180.rotate(state(0).magnetic_field_gauss);
    let mut mags = 0;
    for k in 1..=40u64 {
        let t = k * 2500;
        bus.advance(&state(t));
        if let Some(m) = board.read(t).mag_gauss {
            // ±8 G: 3000 LSB per gauss.
            close("mag", m, want, 1.0 / 3000.0);
            mags += 1;
        }
    }
    assert!((9..=11).contains(&mags), "100 Hz for 0.1 s: {mags}");
    rc.push(&kestrel_device_models::crsf::rc_channels(&[992; 16]));
    let ch = board.read(200_000).rc.unwrap().unwrap();
    assert_eq!(ch.us[0], 1500, "CRSF 992 is 1500 µs");
}
