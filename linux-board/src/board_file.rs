//! The board file, `boards/NAME.toml`: which devices a flight board has and where.
//!
//! Parsed with spans so every refusal names the file and the line (`boards/x.toml:12: imu.address
//! 0x99 is not an MPU6050 address (0x68 or 0x69)`); unknown keys are refused; every number is
//! checked finite and in range before a device is opened. The grammar is in `docs/boards.md`.

use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

use crate::rotation::Rotation;

/// A board file that cannot be used: the file, the line, and why (one line).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}:{line}: {message}", file.display())]
pub struct BoardFileError {
    pub file: PathBuf,
    /// 1-based; 0 when the file could not be read at all.
    pub line: usize,
    pub message: String,
}

// ---- what the file says (serde, with spans) ----

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    board: Spanned<RawBoard>,
    imu: Spanned<RawImu>,
    baro: Option<Spanned<RawBaro>>,
    compass: Option<Spanned<RawCompass>>,
    pwm: Spanned<RawPwm>,
    motors: Option<Spanned<RawMotors>>,
    rc: Option<Spanned<RawRc>>,
    gps: Option<Spanned<RawGps>>,
    battery: Option<Spanned<RawBattery>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBoard {
    name: Option<Spanned<String>>,
    i2c: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawImu {
    kind: Spanned<String>,
    address: Spanned<i64>,
    orientation: Option<Spanned<RawRotation>>,
    sample_rate_hz: Option<Spanned<i64>>,
    dlpf_hz: Option<Spanned<i64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBaro {
    kind: Spanned<String>,
    address: Spanned<i64>,
    osr: Option<Spanned<i64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCompass {
    kind: Spanned<String>,
    address: Option<Spanned<i64>>,
    orientation: Option<Spanned<RawRotation>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPwm {
    backend: Spanned<String>,
    address: Option<Spanned<i64>>,
    frequency_hz: Spanned<Number>,
    oscillator_hz: Option<Spanned<Number>>,
    sysfs_root: Option<Spanned<String>>,
    chip: Option<Spanned<i64>>,
    channels: Spanned<Vec<Spanned<i64>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotors {
    pwm_min: Option<Spanned<Number>>,
    pwm_max: Option<Spanned<Number>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRc {
    protocol: Spanned<String>,
    uart: Spanned<String>,
    timeout_ms: Option<Spanned<i64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGps {
    kind: Spanned<String>,
    uart: Spanned<String>,
    baud: Spanned<i64>,
    rate_hz: Option<Spanned<i64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBattery {
    kind: Spanned<String>,
    address: Spanned<i64>,
    shunt_ohms: Spanned<Number>,
    max_amps: Spanned<Number>,
}

/// A rotation by name or by ArduPilot's number.
#[derive(Deserialize)]
#[serde(untagged)]
enum RawRotation {
    Number(i64),
    Name(String),
}

/// An integer or a float where a real number is asked for (`400` and `400.0` alike).
#[derive(Deserialize, Clone, Copy)]
#[serde(untagged)]
enum Number {
    Int(i64),
    Float(f64),
}

impl Number {
    fn value(self) -> f64 {
        match self {
            Number::Int(i) => i as f64,
            Number::Float(f) => f,
        }
    }
}

// ---- what the board is (checked) ----

/// Where a setting is in the board file, for the errors the devices give when they open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Line(pub usize);

#[derive(Debug, Clone, PartialEq)]
pub struct BoardConfig {
    /// The board file as it was named (errors print it so).
    pub file: PathBuf,
    pub name: Option<String>,
    /// The I2C bus every chip is on (`/dev/i2c-1`).
    pub i2c: PathBuf,
    pub i2c_line: Line,
    pub imu: ImuConfig,
    pub baro: Option<BaroConfig>,
    pub compass: Option<CompassConfig>,
    pub pwm: PwmConfig,
    pub motors: MotorRange,
    pub rc: Option<RcConfig>,
    pub gps: Option<GpsConfig>,
    pub battery: Option<BatteryConfig>,
}

/// The MPU6050.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuConfig {
    pub address: u8,
    /// Chip axes → body FRD.
    pub orientation: Rotation,
    pub sample_rate_hz: u32,
    pub dlpf: kestrel_drivers::mpu6050::Dlpf,
    pub line: Line,
}

/// The MS5611.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroConfig {
    pub address: u8,
    pub osr: kestrel_drivers::ms5611::Osr,
    pub line: Line,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CompassKind {
    /// At 0x1E behind the MPU6050's I2C bypass (the GY-86).
    Hmc5883l,
    /// At 0x0D on the bus.
    Qmc5883l,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompassConfig {
    pub kind: CompassKind,
    /// Chip axes → body FRD.
    pub orientation: Rotation,
    pub line: Line,
}

#[derive(Debug, Clone, PartialEq)]
pub enum PwmBackend {
    Pca9685 {
        address: u8,
        oscillator_hz: f64,
    },
    /// `root/pwmchipN` (`/sys/class/pwm` on a board).
    Sysfs {
        root: PathBuf,
        chip: u32,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct PwmConfig {
    pub backend: PwmBackend,
    pub frequency_hz: f64,
    /// Motor 1..4 (ArduCopter's motor numbers) → output channel.
    pub channels: [u32; 4],
    pub line: Line,
}

/// `MOT_PWM_MIN` / `MOT_PWM_MAX` defaults for this board, µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorRange {
    pub pwm_min: f64,
    pub pwm_max: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RcProtocol {
    Sbus,
    Crsf,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RcConfig {
    pub protocol: RcProtocol,
    pub uart: PathBuf,
    /// Pilot input lost after this long without a good frame (ArduPilot's `RC_FS_TIMEOUT`).
    pub timeout_us: u64,
    pub line: Line,
}

#[derive(Debug, Clone, PartialEq)]
pub struct GpsConfig {
    pub uart: PathBuf,
    pub baud: u32,
    pub rate_hz: u32,
    pub line: Line,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryConfig {
    pub kind: kestrel_drivers::ina2xx::Ina2xxKind,
    pub address: u8,
    pub shunt_ohms: f64,
    pub max_amps: f64,
    pub line: Line,
}

// ---- parsing ----

struct Checker<'a> {
    file: &'a Path,
    text: &'a str,
}

impl Checker<'_> {
    fn line_of(&self, span: Range<usize>) -> usize {
        let at = span.start.min(self.text.len());
        self.text[..at].bytes().filter(|&b| b == b'\n').count() + 1
    }

    fn err<T>(&self, span: Range<usize>, message: impl Into<String>) -> Result<T, BoardFileError> {
        Err(BoardFileError {
            file: self.file.to_path_buf(),
            line: self.line_of(span),
            message: message.into(),
        })
    }

    fn int<T: TryFrom<i64>>(
        &self,
        v: &Spanned<i64>,
        what: &str,
        range: std::ops::RangeInclusive<i64>,
    ) -> Result<T, BoardFileError> {
        let x = *v.get_ref();
        if !range.contains(&x) {
            return self.err(
                v.span(),
                format!("{what} {x} is outside {}..={}", range.start(), range.end()),
            );
        }
        T::try_from(x).or_else(|_| self.err(v.span(), format!("{what} {x} does not fit")))
    }

    fn real(
        &self,
        v: &Spanned<Number>,
        what: &str,
        lo: f64,
        hi: f64,
    ) -> Result<f64, BoardFileError> {
        let x = v.get_ref().value();
        if !x.is_finite() {
            return self.err(v.span(), format!("{what} {x} is not a finite number"));
        }
        if !(lo..=hi).contains(&x) {
            return self.err(v.span(), format!("{what} {x} is outside {lo}..={hi}"));
        }
        Ok(x)
    }

    fn address(
        &self,
        v: &Spanned<i64>,
        what: &str,
        chip: &str,
        allowed: &[u8],
    ) -> Result<u8, BoardFileError> {
        let x = *v.get_ref();
        match allowed.iter().find(|&&a| i64::from(a) == x) {
            Some(&a) => Ok(a),
            None => {
                let list: Vec<String> = allowed.iter().map(|a| format!("0x{a:02x}")).collect();
                let shown = if (0..=0xFF).contains(&x) {
                    format!("0x{x:02x}")
                } else {
                    x.to_string()
                };
                self.err(
                    v.span(),
                    format!(
                        "{what} {shown} is not an {chip} address ({})",
                        list.join(" or ")
                    ),
                )
            }
        }
    }

    fn rotation(
        &self,
        v: &Option<Spanned<RawRotation>>,
        what: &str,
    ) -> Result<Rotation, BoardFileError> {
        let Some(v) = v else {
            return Ok(Rotation::NONE);
        };
        let found = match v.get_ref() {
            RawRotation::Number(n) => Rotation::from_number(*n).ok_or(format!(
                "{what} {n} is not one of ArduPilot's fixed rotations (0..=43)"
            )),
            RawRotation::Name(s) => Rotation::from_name(s).ok_or(format!(
                "{what} {s:?} is not one of ArduPilot's rotations (ROLL_180, YAW_90, ... or their numbers)"
            )),
        };
        found.or_else(|m| self.err(v.span(), m))
    }

    fn kind<'k>(
        &self,
        v: &Spanned<String>,
        what: &str,
        allowed: &[&'k str],
    ) -> Result<&'k str, BoardFileError> {
        let s = v.get_ref().to_ascii_lowercase();
        allowed.iter().find(|&&a| a == s).copied().map_or_else(
            || {
                self.err(
                    v.span(),
                    format!(
                        "{what} {:?} is not one of {}",
                        v.get_ref(),
                        allowed.join(", ")
                    ),
                )
            },
            Ok,
        )
    }

    /// The value named by `v` among `options` (the names, lower case).
    fn choose<T: Copy>(
        &self,
        v: &Spanned<String>,
        what: &str,
        options: &[(&str, T)],
    ) -> Result<T, BoardFileError> {
        let names: Vec<&str> = options.iter().map(|o| o.0).collect();
        let name = self.kind(v, what, &names)?;
        Ok(options
            .iter()
            .find(|o| o.0 == name)
            .map(|o| o.1)
            .expect("kind() returned one of the names"))
    }

    fn path(&self, v: &Spanned<String>, what: &str) -> Result<PathBuf, BoardFileError> {
        let s = v.get_ref();
        if s.is_empty() || s.contains('\0') || !s.starts_with('/') {
            return self.err(v.span(), format!("{what} {s:?} is not an absolute path"));
        }
        Ok(PathBuf::from(s))
    }
}

/// The optional sections, each checked alone.
impl Checker<'_> {
    fn baro(&self, r: &RawBaro) -> Result<BaroConfig, BoardFileError> {
        self.kind(&r.kind, "baro.kind", &["ms5611"])?;
        let address = self.address(&r.address, "baro.address", "MS5611", &[0x76, 0x77])?;
        use kestrel_drivers::ms5611::Osr;
        let osr = match &r.osr {
            None => Osr::Osr4096,
            Some(v) => match *v.get_ref() {
                256 => Osr::Osr256,
                512 => Osr::Osr512,
                1024 => Osr::Osr1024,
                2048 => Osr::Osr2048,
                4096 => Osr::Osr4096,
                x => {
                    return self.err(
                                v.span(),
                                format!(
                                    "baro.osr {x} is not an MS5611 oversampling ratio (256, 512, 1024, 2048 or 4096)"
                                ),
                            );
                }
            },
        };
        Ok(BaroConfig {
            address,
            osr,
            line: Line(self.line_of(r.address.span())),
        })
    }

    fn compass(&self, r: &RawCompass) -> Result<CompassConfig, BoardFileError> {
        let kind = self.choose(
            &r.kind,
            "compass.kind",
            &[
                ("hmc5883l", CompassKind::Hmc5883l),
                ("qmc5883l", CompassKind::Qmc5883l),
            ],
        )?;
        // Both chips have one fixed address; the key is there to be checked against it.
        let (chip, fixed) = match kind {
            CompassKind::Hmc5883l => ("HMC5883L", kestrel_drivers::hmc5883l::ADDRESS),
            CompassKind::Qmc5883l => ("QMC5883L", kestrel_drivers::qmc5883l::ADDRESS),
        };
        if let Some(a) = &r.address {
            self.address(a, "compass.address", chip, &[fixed])?;
        }
        let line = r.address.as_ref().map_or(r.kind.span(), |a| a.span());
        Ok(CompassConfig {
            kind,
            orientation: self.rotation(&r.orientation, "compass.orientation")?,
            line: Line(self.line_of(line)),
        })
    }

    fn rc(&self, r: &RawRc) -> Result<RcConfig, BoardFileError> {
        let protocol = self.choose(
            &r.protocol,
            "rc.protocol",
            &[("sbus", RcProtocol::Sbus), ("crsf", RcProtocol::Crsf)],
        )?;
        let timeout_ms = match &r.timeout_ms {
            None => 500,
            Some(v) => self.int::<u64>(v, "rc.timeout_ms", 100..=5000)?,
        };
        Ok(RcConfig {
            protocol,
            uart: self.path(&r.uart, "rc.uart")?,
            timeout_us: timeout_ms * 1000,
            line: Line(self.line_of(r.uart.span())),
        })
    }

    fn gps(&self, r: &RawGps) -> Result<GpsConfig, BoardFileError> {
        self.kind(&r.kind, "gps.kind", &["ublox"])?;
        let baud = *r.baud.get_ref();
        if ![9600, 19200, 38400, 57600, 115200, 230400, 460800].contains(&baud) {
            return self.err(
                        r.baud.span(),
                        format!(
                            "gps.baud {baud} is not a u-blox port rate (9600, 19200, 38400, 57600, 115200, 230400, 460800)"
                        ),
                    );
        }
        let rate_hz = match &r.rate_hz {
            None => 5,
            Some(v) => self.int::<u32>(v, "gps.rate_hz", 5..=10)?,
        };
        Ok(GpsConfig {
            uart: self.path(&r.uart, "gps.uart")?,
            baud: baud as u32,
            rate_hz,
            line: Line(self.line_of(r.uart.span())),
        })
    }

    fn battery(&self, r: &RawBattery) -> Result<BatteryConfig, BoardFileError> {
        use kestrel_drivers::ina2xx::Ina2xxKind;
        let kind = self.choose(
            &r.kind,
            "battery.kind",
            &[
                ("ina219", Ina2xxKind::Ina219),
                ("ina226", Ina2xxKind::Ina226),
            ],
        )?;
        // A0/A1 pick one of 16 addresses from 0x40 on (both chips).
        let address = self.int::<u8>(&r.address, "battery.address", 0x40..=0x4F)?;
        let shunt_ohms = self.real(&r.shunt_ohms, "battery.shunt_ohms", 1e-5, 10.0)?;
        let max_amps = self.real(&r.max_amps, "battery.max_amps", 0.01, 500.0)?;
        if let Err(why) = kind.calibration(shunt_ohms, max_amps) {
            return self.err(r.max_amps.span(), format!("battery: {why}"));
        }
        Ok(BatteryConfig {
            kind,
            address,
            shunt_ohms,
            max_amps,
            line: Line(self.line_of(r.address.span())),
        })
    }
}

impl BoardConfig {
    /// Read and check `path`.
    pub fn load(path: &Path) -> Result<BoardConfig, BoardFileError> {
        let text = std::fs::read_to_string(path).map_err(|e| BoardFileError {
            file: path.to_path_buf(),
            line: 0,
            message: format!("cannot read the board file: {e}"),
        })?;
        BoardConfig::parse(path, &text)
    }

    /// Check `text`, the contents of the board file `file` (named in every error).
    pub fn parse(file: &Path, text: &str) -> Result<BoardConfig, BoardFileError> {
        let c = Checker { file, text };
        let raw: RawFile = toml::from_str(text).or_else(|e: toml::de::Error| {
            // toml's own text spans several lines (a snippet and a caret): keep its message.
            let message = e
                .message()
                .lines()
                .next()
                .unwrap_or("invalid TOML")
                .to_string();
            c.err(e.span().unwrap_or(0..0), message)
        })?;

        let board = raw.board.get_ref();
        let i2c = c.path(&board.i2c, "board.i2c")?;
        let i2c_line = Line(c.line_of(board.i2c.span()));
        let name = board.name.as_ref().map(|n| n.get_ref().clone());

        let imu = {
            let r = raw.imu.get_ref();
            c.kind(&r.kind, "imu.kind", &["mpu6050"])?;
            let address = c.address(&r.address, "imu.address", "MPU6050", &[0x68, 0x69])?;
            let orientation = c.rotation(&r.orientation, "imu.orientation")?;
            use kestrel_drivers::mpu6050::Dlpf;
            let dlpf = match &r.dlpf_hz {
                None => Dlpf::Hz98,
                Some(v) => match *v.get_ref() {
                    256 | 260 => Dlpf::Hz256,
                    188 => Dlpf::Hz188,
                    98 => Dlpf::Hz98,
                    42 => Dlpf::Hz42,
                    20 => Dlpf::Hz20,
                    10 => Dlpf::Hz10,
                    5 => Dlpf::Hz5,
                    x => {
                        return c.err(
                            v.span(),
                            format!(
                                "imu.dlpf_hz {x} is not an MPU6050 filter (256, 188, 98, 42, 20, 10 or 5)"
                            ),
                        );
                    }
                },
            };
            let sample_rate_hz = match &r.sample_rate_hz {
                None => 1000,
                Some(v) => c.int::<u32>(v, "imu.sample_rate_hz", 400..=8000)?,
            };
            let cfg = kestrel_drivers::mpu6050::Config {
                address,
                sample_rate_hz,
                dlpf,
                i2c_bypass: false,
            };
            if let Err(e) = cfg.sample_rate_divider() {
                let span = r
                    .sample_rate_hz
                    .as_ref()
                    .map_or(raw.imu.span(), |v| v.span());
                return c.err(span, format!("imu.sample_rate_hz: {e}"));
            }
            ImuConfig {
                address,
                orientation,
                sample_rate_hz,
                dlpf,
                line: Line(c.line_of(r.address.span())),
            }
        };

        let baro = raw.baro.as_ref().map(|x| c.baro(x.get_ref())).transpose()?;

        let compass = raw
            .compass
            .as_ref()
            .map(|x| c.compass(x.get_ref()))
            .transpose()?;

        let pwm = {
            let r = raw.pwm.get_ref();
            let backend = match c.kind(&r.backend, "pwm.backend", &["pca9685", "sysfs"])? {
                "pca9685" => {
                    for (key, v) in [("pwm.chip", r.chip.as_ref().map(|v| v.span()))]
                        .into_iter()
                        .chain([("pwm.sysfs_root", r.sysfs_root.as_ref().map(|v| v.span()))])
                    {
                        if let Some(span) = v {
                            return c.err(span, format!("{key} is for the sysfs backend"));
                        }
                    }
                    let Some(a) = &r.address else {
                        return c.err(r.backend.span(), "pwm.address is missing (0x40..=0x7f)");
                    };
                    let address = c.int::<u8>(a, "pwm.address", 0x40..=0x7F)?;
                    // 0x70 is the PCA9685's all-call address, answered by every one on the bus.
                    if address == 0x70 {
                        return c.err(a.span(), "pwm.address 0x70 is the PCA9685 all-call address");
                    }
                    let oscillator_hz = match &r.oscillator_hz {
                        None => kestrel_drivers::pca9685::INTERNAL_OSCILLATOR_HZ,
                        Some(v) => c.real(v, "pwm.oscillator_hz", 20e6, 30e6)?,
                    };
                    PwmBackend::Pca9685 {
                        address,
                        oscillator_hz,
                    }
                }
                _ => {
                    for (key, v) in [
                        ("pwm.address", r.address.as_ref().map(|v| v.span())),
                        (
                            "pwm.oscillator_hz",
                            r.oscillator_hz.as_ref().map(|v| v.span()),
                        ),
                    ] {
                        if let Some(span) = v {
                            return c.err(span, format!("{key} is for the pca9685 backend"));
                        }
                    }
                    let root = match &r.sysfs_root {
                        None => PathBuf::from("/sys/class/pwm"),
                        Some(v) => c.path(v, "pwm.sysfs_root")?,
                    };
                    let Some(chip) = &r.chip else {
                        return c.err(r.backend.span(), "pwm.chip is missing (the N of pwmchipN)");
                    };
                    PwmBackend::Sysfs {
                        root,
                        chip: c.int::<u32>(chip, "pwm.chip", 0..=255)?,
                    }
                }
            };
            // Plain PWM ESCs take 50..490 Hz; above that a 2 ms pulse no longer fits.
            let frequency_hz = c.real(&r.frequency_hz, "pwm.frequency_hz", 50.0, 490.0)?;
            let max_channel = match backend {
                PwmBackend::Pca9685 { .. } => 15,
                PwmBackend::Sysfs { .. } => 1023,
            };
            let list = r.channels.get_ref();
            if list.len() != 4 {
                return c.err(
                    r.channels.span(),
                    format!(
                        "pwm.channels has {} entries: a quad needs 4 (motor 1..4 → output)",
                        list.len()
                    ),
                );
            }
            let mut channels = [0u32; 4];
            for (i, v) in list.iter().enumerate() {
                channels[i] = c.int::<u32>(v, &format!("pwm.channels[{i}]"), 0..=max_channel)?;
                if channels[..i].contains(&channels[i]) {
                    return c.err(
                        v.span(),
                        format!(
                            "pwm.channels[{i}] output {} is already motor {}",
                            channels[i],
                            channels[..i]
                                .iter()
                                .position(|&x| x == channels[i])
                                .unwrap_or(0)
                                + 1
                        ),
                    );
                }
            }
            PwmConfig {
                backend,
                frequency_hz,
                channels,
                line: Line(c.line_of(r.backend.span())),
            }
        };

        let motors = {
            let (mut pwm_min, mut pwm_max) = (1000.0, 2000.0);
            if let Some(m) = &raw.motors {
                let r = m.get_ref();
                if let Some(v) = &r.pwm_min {
                    pwm_min = c.real(v, "motors.pwm_min", 800.0, 2200.0)?;
                }
                if let Some(v) = &r.pwm_max {
                    pwm_max = c.real(v, "motors.pwm_max", 800.0, 2200.0)?;
                }
                if pwm_min >= pwm_max {
                    let at = r.pwm_max.as_ref().or(r.pwm_min.as_ref());
                    return c.err(
                        at.map_or(m.span(), |v| v.span()),
                        format!("motors.pwm_min {pwm_min} is not below motors.pwm_max {pwm_max}"),
                    );
                }
            }
            // The PCA9685 runs at what its prescale gives (490 Hz asked is 509 Hz had).
            let had_hz = match pwm.backend {
                PwmBackend::Pca9685 { oscillator_hz, .. } => {
                    use kestrel_drivers::pca9685;
                    match pca9685::prescale(oscillator_hz, pwm.frequency_hz) {
                        Ok(p) => pca9685::frequency_hz(oscillator_hz, p),
                        Err(e) => {
                            return c.err(raw.pwm.get_ref().frequency_hz.span(), e.to_string());
                        }
                    }
                }
                PwmBackend::Sysfs { .. } => pwm.frequency_hz,
            };
            let period_us = 1e6 / had_hz;
            if pwm_max >= period_us {
                return c.err(
                    raw.pwm.get_ref().frequency_hz.span(),
                    format!(
                        "pwm.frequency_hz {} runs at {had_hz:.1} Hz, a {period_us:.0} µs period: the {pwm_max} µs pulse of motors.pwm_max does not fit",
                        pwm.frequency_hz
                    ),
                );
            }
            MotorRange { pwm_min, pwm_max }
        };

        let rc = raw.rc.as_ref().map(|x| c.rc(x.get_ref())).transpose()?;

        let gps = raw.gps.as_ref().map(|x| c.gps(x.get_ref())).transpose()?;

        let battery = raw
            .battery
            .as_ref()
            .map(|x| c.battery(x.get_ref()))
            .transpose()?;

        // Two chips at one address on one bus would answer together.
        let mut taken: HashMap<u8, (&str, Range<usize>)> = HashMap::new();
        let mut claim = |address: u8, who: &'static str, span: Range<usize>| {
            if let Some((other, at)) = taken.get(&address) {
                return c.err(
                    span,
                    format!(
                        "{who} 0x{address:02x} is also {other}'s address (line {}) on {}",
                        c.line_of(at.clone()),
                        i2c.display()
                    ),
                );
            }
            taken.insert(address, (who, span));
            Ok(())
        };
        claim(imu.address, "imu.address", raw.imu.get_ref().address.span())?;
        if let (Some(b), Some(raw_b)) = (&baro, &raw.baro) {
            claim(b.address, "baro.address", raw_b.get_ref().address.span())?;
        }
        if let (Some(m), Some(raw_m)) = (&compass, &raw.compass) {
            let a = match m.kind {
                CompassKind::Hmc5883l => kestrel_drivers::hmc5883l::ADDRESS,
                CompassKind::Qmc5883l => kestrel_drivers::qmc5883l::ADDRESS,
            };
            claim(a, "compass.kind", raw_m.get_ref().kind.span())?;
        }
        if let PwmBackend::Pca9685 { address, .. } = pwm.backend {
            let span = raw
                .pwm
                .get_ref()
                .address
                .as_ref()
                .map_or(0..0, |a| a.span());
            claim(address, "pwm.address", span)?;
        }
        if let (Some(b), Some(raw_b)) = (&battery, &raw.battery) {
            claim(b.address, "battery.address", raw_b.get_ref().address.span())?;
        }

        Ok(BoardConfig {
            file: file.to_path_buf(),
            name,
            i2c,
            i2c_line,
            imu,
            baro,
            compass,
            pwm,
            motors,
            rc,
            gps,
            battery,
        })
    }
}
