//! The board-file grammar: the shipped boards parse to what their comments say, and every
//! broken field is refused with the file and the line it is on.

use std::path::{Path, PathBuf};

use kestrel_drivers::ina2xx::Ina2xxKind;
use kestrel_drivers::mpu6050::Dlpf;
use kestrel_drivers::ms5611::Osr;
use kestrel_linux_board::board_file::{CompassKind, ImuConfig, Line, PwmBackend, RcProtocol};
use kestrel_linux_board::{BoardConfig, Rotation};

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../boards")
        .join(name)
}

#[test]
fn the_pca9685_board_parses_to_the_gy86_and_its_outputs() {
    let b = BoardConfig::load(&shipped("gy86-pca9685.toml")).unwrap();
    assert_eq!(b.i2c, Path::new("/dev/i2c-1"));
    assert_eq!(b.imu.address, 0x68);
    assert_eq!(b.imu.orientation, Rotation::ROLL_180);
    assert_eq!((b.imu.sample_rate_hz, b.imu.dlpf), (1000, Dlpf::Hz98));
    let baro = b.baro.unwrap();
    assert_eq!((baro.address, baro.osr), (0x77, Osr::Osr4096));
    assert_eq!(b.compass.unwrap().kind, CompassKind::Hmc5883l);
    assert_eq!(
        b.pwm.backend,
        PwmBackend::Pca9685 {
            address: 0x40,
            oscillator_hz: 25e6
        }
    );
    assert_eq!(b.pwm.frequency_hz, 400.0);
    assert_eq!(b.pwm.channels, [0, 1, 2, 3]);
    assert_eq!((b.motors.pwm_min, b.motors.pwm_max), (1000.0, 2000.0));
    let rc = b.rc.unwrap();
    assert_eq!(rc.protocol, RcProtocol::Sbus);
    assert_eq!(rc.uart, Path::new("/dev/ttyAMA0"));
    assert_eq!(rc.timeout_us, 500_000);
    let gps = b.gps.unwrap();
    assert_eq!(
        (gps.uart.as_path(), gps.baud),
        (Path::new("/dev/ttyS0"), 115_200)
    );
    let bat = b.battery.unwrap();
    assert_eq!((bat.kind, bat.address), (Ina2xxKind::Ina226, 0x41));
}

#[test]
fn the_sysfs_board_has_the_same_sensors_and_pwmchip0_channels_0_to_3() {
    let a = BoardConfig::load(&shipped("gy86-pca9685.toml")).unwrap();
    let b = BoardConfig::load(&shipped("gy86-sysfs.toml")).unwrap();
    assert_eq!(
        b.pwm.backend,
        PwmBackend::Sysfs {
            root: PathBuf::from("/sys/class/pwm"),
            chip: 0
        }
    );
    assert_eq!(b.pwm.channels, [0, 1, 2, 3]);
    assert_eq!(b.pwm.frequency_hz, 400.0);
    // The same devices; only the lines they are on differ.
    let at = Line(0);
    assert_eq!(
        ImuConfig { line: at, ..a.imu },
        ImuConfig { line: at, ..b.imu }
    );
    let baro = |c: &BoardConfig| c.baro.map(|x| (x.address, x.osr));
    assert_eq!(baro(&a), baro(&b));
    let compass = |c: &BoardConfig| c.compass.map(|x| (x.kind, x.orientation));
    assert_eq!(compass(&a), compass(&b));
    let battery = |c: &BoardConfig| {
        c.battery
            .map(|x| (x.kind, x.address, x.shunt_ohms, x.max_amps))
    };
    assert_eq!(battery(&a), battery(&b));
    let rc = |c: &BoardConfig| c.rc.clone().map(|x| (x.protocol, x.uart, x.timeout_us));
    assert_eq!(rc(&a), rc(&b));
    let gps = |c: &BoardConfig| c.gps.clone().map(|x| (x.uart, x.baud, x.rate_hz));
    assert_eq!(gps(&a), gps(&b));
}

/// The shipped PCA9685 board with the line starting `from` replaced by `to`, and the line
/// the error must name.
fn broken(from: &str, to: &str) -> (String, usize) {
    let text = std::fs::read_to_string(shipped("gy86-pca9685.toml")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with(from))
        .unwrap_or_else(|| panic!("no line starting {from:?}"));
    lines[at] = to.to_string();
    // The error is on the replacement's last line (an added key).
    (lines.join("\n") + "\n", at + 1 + to.matches('\n').count())
}

#[test]
fn every_bad_field_is_refused_naming_the_file_and_its_line() {
    // (line to replace, replacement, what the message must say)
    let table: &[(&str, &str, &str)] = &[
        (
            "address = 0x68",
            "address = 0x99",
            "imu.address 0x99 is not an MPU6050 address (0x68 or 0x69)",
        ),
        (
            "kind = \"mpu6050\"",
            "kind = \"mpu9250\"",
            "imu.kind \"mpu9250\" is not one of mpu6050",
        ),
        (
            "orientation = \"ROLL_180\"",
            "orientation = \"ROLL_181\"",
            "imu.orientation \"ROLL_181\" is not one of ArduPilot's rotations",
        ),
        (
            "orientation = \"ROLL_180\"",
            "orientation = 44",
            "imu.orientation 44 is not one of ArduPilot's fixed rotations",
        ),
        (
            "sample_rate_hz = 1000",
            "sample_rate_hz = 300",
            "imu.sample_rate_hz 300 is outside 400..=8000",
        ),
        (
            "sample_rate_hz = 1000",
            "sample_rate_hz = 600",
            "does not divide the 1000 Hz gyro output rate",
        ),
        (
            "dlpf_hz = 98",
            "dlpf_hz = 100",
            "imu.dlpf_hz 100 is not an MPU6050 filter",
        ),
        (
            "dlpf_hz = 98",
            "dlpf_hz = 98\nfilter = 3",
            "unknown field `filter`",
        ),
        (
            "address = 0x77",
            "address = 0x78",
            "baro.address 0x78 is not an MS5611 address (0x76 or 0x77)",
        ),
        (
            "osr = 4096",
            "osr = 8192",
            "baro.osr 8192 is not an MS5611 oversampling ratio",
        ),
        (
            "kind = \"hmc5883l\"",
            "kind = \"ak8963\"",
            "compass.kind \"ak8963\" is not one of hmc5883l, qmc5883l",
        ),
        (
            "backend = \"pca9685\"",
            "backend = \"dshot\"",
            "pwm.backend \"dshot\" is not one of pca9685, sysfs",
        ),
        (
            "address = 0x40",
            "address = 0x70",
            "pwm.address 0x70 is the PCA9685 all-call address",
        ),
        (
            "address = 0x40",
            "address = 0x77",
            "pwm.address 0x77 is also baro.address's address",
        ),
        (
            "frequency_hz = 400",
            "frequency_hz = nan",
            "pwm.frequency_hz NaN is not a finite number",
        ),
        (
            "frequency_hz = 400",
            "frequency_hz = inf",
            "pwm.frequency_hz inf is not a finite number",
        ),
        (
            "frequency_hz = 400",
            "frequency_hz = 1000",
            "pwm.frequency_hz 1000 is outside 50..=490",
        ),
        (
            "frequency_hz = 400",
            "frequency_hz = 490",
            "runs at 508.6 Hz, a 1966 µs period",
        ),
        (
            "channels = [0, 1, 2, 3]",
            "channels = [0, 1, 2]",
            "pwm.channels has 3 entries",
        ),
        (
            "channels = [0, 1, 2, 3]",
            "channels = [0, 1, 1, 3]",
            "pwm.channels[2] output 1 is already motor 2",
        ),
        (
            "channels = [0, 1, 2, 3]",
            "channels = [0, 1, 2, 16]",
            "pwm.channels[3] 16 is outside 0..=15",
        ),
        (
            "pwm_min = 1000",
            "pwm_min = 700",
            "motors.pwm_min 700 is outside 800..=2200",
        ),
        (
            "pwm_max = 2000",
            "pwm_max = 900",
            "motors.pwm_min 1000 is not below motors.pwm_max 900",
        ),
        (
            "protocol = \"sbus\"",
            "protocol = \"ppm\"",
            "rc.protocol \"ppm\" is not one of sbus, crsf",
        ),
        (
            "uart = \"/dev/ttyAMA0\"",
            "uart = \"ttyAMA0\"",
            "rc.uart \"ttyAMA0\" is not an absolute path",
        ),
        (
            "timeout_ms = 500",
            "timeout_ms = 0",
            "rc.timeout_ms 0 is outside 100..=5000",
        ),
        (
            "baud = 115200",
            "baud = 115000",
            "gps.baud 115000 is not a u-blox port rate",
        ),
        (
            "rate_hz = 5",
            "rate_hz = 20",
            "gps.rate_hz 20 is outside 5..=10",
        ),
        (
            "kind = \"ina226\"",
            "kind = \"ina260\"",
            "battery.kind \"ina260\" is not one of ina219, ina226",
        ),
        (
            "address = 0x41",
            "address = 0x50",
            "battery.address 80 is outside 64..=79",
        ),
        (
            "shunt_ohms = 0.001",
            "shunt_ohms = -0.001",
            "battery.shunt_ohms -0.001 is outside",
        ),
        ("max_amps = 60", "max_amps = 200", "battery: "),
        ("i2c = \"/dev/i2c-1\"", "i2c = 1", "invalid type"),
        (
            "name = \"gy86-pca9685\"",
            "name = \"gy86-pca9685\"\nspeed = 3",
            "unknown field `speed`",
        ),
        ("[battery]", "[batery]", "unknown field `batery`"),
        ("[rc]", "[rc", "unclosed table, expected `]`"),
    ];
    let file = Path::new("boards/x.toml");
    for (from, to, says) in table {
        let (text, line) = broken(from, to);
        let err = BoardConfig::parse(file, &text).expect_err(to);
        let shown = err.to_string();
        assert_eq!(err.line, line, "{to:?}: {shown}");
        assert!(
            shown.starts_with(&format!("boards/x.toml:{line}: ")),
            "{to:?}: {shown}"
        );
        assert!(shown.contains(says), "{to:?}: {shown}");
        assert!(!shown.contains('\n'), "one line: {shown:?}");
    }
}

#[test]
fn a_missing_section_or_key_is_refused() {
    let text = std::fs::read_to_string(shipped("gy86-pca9685.toml")).unwrap();
    let cut = |section: &str| {
        let start = text.find(section).unwrap();
        let end = text[start + 1..]
            .find("\n[")
            .map_or(text.len(), |e| start + 1 + e);
        format!("{}{}", &text[..start], &text[end..])
    };
    let file = Path::new("boards/x.toml");
    let err = BoardConfig::parse(file, &cut("[imu]")).unwrap_err();
    assert!(err.to_string().contains("missing field `imu`"), "{err}");
    let err = BoardConfig::parse(file, &cut("[pwm]")).unwrap_err();
    assert!(err.to_string().contains("missing field `pwm`"), "{err}");
    // Optional sections may go.
    let b = BoardConfig::parse(file, &cut("[battery]")).unwrap();
    assert!(b.battery.is_none());
    let b = BoardConfig::parse(file, &cut("[gps]")).unwrap();
    assert!(b.gps.is_none());
}

#[test]
fn rotations_are_taken_by_number_and_by_parameter_spelling() {
    let file = Path::new("boards/x.toml");
    let (text, _) = broken("orientation = \"ROLL_180\"", "orientation = 10");
    assert_eq!(
        BoardConfig::parse(file, &text).unwrap().imu.orientation,
        Rotation::ROLL_180_YAW_90
    );
    let (text, _) = broken(
        "orientation = \"ROLL_180\"",
        "orientation = \"Roll180Yaw90\"",
    );
    assert_eq!(
        BoardConfig::parse(file, &text).unwrap().imu.orientation,
        Rotation::ROLL_180_YAW_90
    );
}

#[test]
fn an_unreadable_board_file_names_itself() {
    let err = BoardConfig::load(Path::new("boards/none.toml")).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("boards/none.toml:0: cannot read the board file"),
        "{err}"
    );
}
