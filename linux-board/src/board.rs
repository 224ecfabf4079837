//! The board: every device the board file names, opened and checked, read as one body-frame
//! sample per loop, with the motor outputs behind the channel map and the PWM limits.
//!
//! Generic over the I2C bus and the UART byte source, and opened through a [`Platform`] that
//! says how a path becomes a bus or a UART: [`LinuxPlatform`] (feature `linux`) opens
//! `/dev/i2c-N` with `linux-embedded-hal` and the tty with the drivers' termios2 UART, polled;
//! [`SimPlatform`] hands out clones of a simulated bus (`kestrel_device_models::SharedBus`) and
//! either [`ByteQueue`]s or pseudo-terminal slaves opened with that same UART, so
//! hardware-level SITL runs this same code over the register models.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use embedded_hal::delay::DelayNs;
use embedded_hal::i2c::I2c;
use kestrel_drivers::crsf::{CrsfCounters, CrsfReceiver};
use kestrel_drivers::hmc5883l::{self, Hmc5883l};
use kestrel_drivers::ina2xx::{BatteryReading, Ina2xx};
use kestrel_drivers::mpu6050::{self, ImuSample, Mpu6050};
use kestrel_drivers::ms5611::{self, Ms5611};
use kestrel_drivers::pca9685::{self, Pca9685};
use kestrel_drivers::qmc5883l::{self, Qmc5883l};
use kestrel_drivers::sbus::{PilotInputLost, RcChannels, SbusCounters, SbusReceiver};
use kestrel_drivers::sysfs_pwm::SysfsPwm;
use kestrel_drivers::ubx::{self, ConfigAcks, NavPvt, UbxCounters, UbxMessage, UbxParser};
use nalgebra::{Matrix3, Vector3};

use crate::board_file::{BoardConfig, CompassKind, Line, PwmBackend, RcProtocol};

/// A device that did not open, or an output that could not be written: the board file, the
/// line that names the device, the device, and why, on one line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}:{line}: {device}: {detail}", file.display())]
pub struct BoardError {
    pub file: PathBuf,
    pub line: usize,
    /// What the board file calls it and where it is (`imu on /dev/i2c-1`).
    pub device: String,
    pub detail: String,
}

/// A UART's bytes, as the board reads them: never waits.
pub trait ByteSource {
    /// Append every byte that arrived since the last call.
    fn read_available(&mut self, out: &mut Vec<u8>) -> Result<(), String>;
    /// Queue bytes for the device (the GPS's configuration).
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), String>;
}

/// What a UART carries, which sets its line (baud, parity, stop bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UartLine {
    Sbus,
    Crsf,
    Gps { baud: u32 },
}

/// How the paths of a board file become buses and UARTs.
pub trait Platform {
    type I2c: I2c;
    type Uart: ByteSource;
    /// One handle on the bus at `path` per device (the kernel, or the model's mutex, keeps
    /// one transfer at a time).
    fn open_i2c(&mut self, path: &Path) -> Result<Self::I2c, String>;
    fn open_uart(&mut self, path: &Path, line: UartLine) -> Result<Self::Uart, String>;
    /// The start-up waits the drivers need (100 ms MPU6050 reset, 2.8 ms MS5611 PROM reload).
    fn delay(&mut self) -> impl DelayNs;
    /// Where the board file's sysfs PWM root is (a directory laid out like it in tests).
    fn sysfs_root(&self, root: &Path) -> PathBuf {
        root.to_path_buf()
    }
}

/// In-memory UART: the device side pushes bytes, the board reads them; what the board writes
/// is kept for the device side to take.
#[derive(Debug, Clone, Default)]
pub struct ByteQueue {
    to_board: Arc<Mutex<Vec<u8>>>,
    from_board: Arc<Mutex<Vec<u8>>>,
}

impl ByteQueue {
    /// Bytes the device sends.
    pub fn push(&self, bytes: &[u8]) {
        lock(&self.to_board).extend_from_slice(bytes);
    }

    /// Everything the board wrote so far.
    pub fn take_written(&self) -> Vec<u8> {
        std::mem::take(&mut *lock(&self.from_board))
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl ByteSource for ByteQueue {
    fn read_available(&mut self, out: &mut Vec<u8>) -> Result<(), String> {
        out.append(&mut lock(&self.to_board));
        Ok(())
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), String> {
        lock(&self.from_board).extend_from_slice(bytes);
        Ok(())
    }
}

/// What stands behind a board file's UART path in [`SimPlatform`]: how the board opens it.
pub trait SimPort {
    type Uart: ByteSource;
    fn open(&self, line: UartLine) -> Result<Self::Uart, String>;
}

/// In-process: the board gets a clone of the queue (the board's unit tests).
impl SimPort for ByteQueue {
    type Uart = ByteQueue;

    fn open(&self, _line: UartLine) -> Result<ByteQueue, String> {
        Ok(self.clone())
    }
}

/// The board over simulated buses and UARTs: each path the board file names must have been
/// attached, else it is as absent as a missing `/dev/i2c-N`. The UARTs are [`ByteQueue`]s
/// (in-process) or, feature `linux`, [`PtySlave`]s (pseudo-terminals, opened with the
/// flight's termios2 UART: what hw-sim uses).
#[derive(Debug, Clone, Default)]
pub struct SimPlatform<I, U = ByteQueue> {
    pub buses: HashMap<PathBuf, I>,
    pub uarts: HashMap<PathBuf, U>,
    pub sysfs_root: Option<PathBuf>,
}

/// Start-up waits are simulated time the models do not need.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoDelay;

impl DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}

impl<I: I2c + Clone, U: SimPort> Platform for SimPlatform<I, U> {
    type I2c = I;
    type Uart = U::Uart;

    fn open_i2c(&mut self, path: &Path) -> Result<I, String> {
        self.buses
            .get(path)
            .cloned()
            .ok_or_else(|| "no such bus (No such file or directory)".to_string())
    }

    fn open_uart(&mut self, path: &Path, line: UartLine) -> Result<U::Uart, String> {
        self.uarts
            .get(path)
            .ok_or_else(|| "no such UART (No such file or directory)".to_string())?
            .open(line)
    }

    fn delay(&mut self) -> impl DelayNs {
        NoDelay
    }

    fn sysfs_root(&self, root: &Path) -> PathBuf {
        self.sysfs_root
            .clone()
            .unwrap_or_else(|| root.to_path_buf())
    }
}

#[cfg(feature = "linux")]
pub use linux::{LinuxPlatform, PtySlave, TtyUart};

#[cfg(feature = "linux")]
mod linux {
    use std::io::{ErrorKind, Read, Write};
    use std::path::{Path, PathBuf};

    use embedded_hal::delay::DelayNs;
    use kestrel_drivers::uart::{Uart, UartConfig};

    use super::{ByteSource, Platform, SimPort, UartLine};

    /// The real board: `/dev/i2c-N` through `linux-embedded-hal`, the termios2 UART.
    #[derive(Debug, Default)]
    pub struct LinuxPlatform;

    impl Platform for LinuxPlatform {
        type I2c = linux_embedded_hal::I2cdev;
        type Uart = TtyUart;

        fn open_i2c(&mut self, path: &Path) -> Result<Self::I2c, String> {
            linux_embedded_hal::I2cdev::new(path).map_err(|e| format!("cannot open: {e}"))
        }

        fn open_uart(&mut self, path: &Path, line: UartLine) -> Result<TtyUart, String> {
            TtyUart::open(path, line)
        }

        fn delay(&mut self) -> impl DelayNs {
            linux_embedded_hal::Delay
        }
    }

    /// The tty's input queue is 4 KiB (N_TTY_BUF_SIZE): one read of this size drains it.
    const READ_CHUNK: usize = 4096;

    /// A UART read in the loop, polled: the drivers' [`Uart`] with no read timeout, so a read
    /// takes what the kernel holds and never waits (one system call per UART per loop; 2.5 ms
    /// of SBUS or 115 200 baud is ~30 bytes, far inside the kernel's buffer). No reader
    /// thread: what a read returns depends only on what reached the tty before it, which is
    /// what lets hw-sim make it deterministic over a pseudo-terminal.
    #[derive(Debug)]
    pub struct TtyUart {
        uart: Uart,
        buf: Vec<u8>,
    }

    impl TtyUart {
        /// Opens `path` with the drivers' termios2 UART, framed for `line`, polled.
        pub fn open(path: &Path, line: UartLine) -> Result<TtyUart, String> {
            let config = match line {
                UartLine::Sbus => UartConfig::SBUS,
                UartLine::Crsf => UartConfig::CRSF,
                UartLine::Gps { baud } => UartConfig::gps(baud),
            };
            let uart = Uart::open(path, config.polled()).map_err(|e| e.to_string())?;
            Ok(TtyUart {
                uart,
                buf: vec![0; READ_CHUNK],
            })
        }
    }

    impl ByteSource for TtyUart {
        fn read_available(&mut self, out: &mut Vec<u8>) -> Result<(), String> {
            // Bounded: a device faster than the loop cannot keep it here.
            for _ in 0..4 {
                match self.uart.read(&mut self.buf) {
                    Ok(n) => {
                        out.extend_from_slice(&self.buf[..n]);
                        if n < self.buf.len() {
                            return Ok(());
                        }
                    }
                    Err(e)
                        if matches!(e.kind(), ErrorKind::Interrupted | ErrorKind::WouldBlock) =>
                    {
                        return Ok(());
                    }
                    Err(e) => return Err(format!("read: {e}")),
                }
            }
            Ok(())
        }

        fn write_all(&mut self, bytes: &[u8]) -> Result<(), String> {
            self.uart
                .write_all(bytes)
                .map_err(|e| format!("write: {e}"))
        }
    }

    /// A pseudo-terminal's slave for [`super::SimPlatform`]: the board opens it by its path
    /// with the flight's [`TtyUart`], as it opens `/dev/ttyAMA0` on a board.
    #[derive(Debug, Clone)]
    pub struct PtySlave(pub PathBuf);

    impl SimPort for PtySlave {
        type Uart = TtyUart;

        fn open(&self, line: UartLine) -> Result<TtyUart, String> {
            TtyUart::open(&self.0, line)
        }
    }
}

// ---- the sample ----

/// The IMU's samples since the last read, averaged, in the body frame FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    pub gyro_rads: [f64; 3],
    /// Specific force, m/s² (−9.81 on z at rest, level).
    pub accel_mps2: [f64; 3],
    /// How many FIFO samples the average is over.
    pub samples: usize,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroReading {
    pub pressure_pa: f64,
    pub temperature_c: f64,
    /// The pressure's age at the read, s: since the driver started its conversion (the
    /// navigation filter fuses it at its measurement time).
    pub age_s: f64,
}

/// What one [`Board::read`] found. `None`: nothing new from that device since the last read
/// (or it failed this time: see [`Board::take_complaint`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardSample {
    /// The caller's clock at the read, µs.
    pub time_us: u64,
    pub imu: Option<ImuReading>,
    /// A conversion finished.
    pub baro: Option<BaroReading>,
    /// A new measurement, gauss, body frame FRD.
    pub mag_gauss: Option<[f64; 3]>,
    /// A NAV-PVT frame arrived.
    pub gps: Option<NavPvt>,
    pub battery: Option<BatteryReading>,
    /// `None` when the board has no receiver; otherwise the channels (µs) or why there are none.
    pub rc: Option<Result<RcChannels, PilotInputLost>>,
}

enum Compass<I> {
    Hmc(Hmc5883l<I>),
    Qmc(Qmc5883l<I>),
}

/// A receiver parser's counts, by protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RcCounters {
    Sbus(SbusCounters),
    Crsf(CrsfCounters),
}

enum Receiver {
    Sbus(SbusReceiver),
    Crsf(CrsfReceiver),
}

enum Outputs<I> {
    Pca9685(Pca9685<I>),
    Sysfs(SysfsPwm),
}

/// The battery is read at 10 Hz: five register reads per loop at 400 Hz would load the bus
/// for a value that changes slowly.
const BATTERY_PERIOD_US: u64 = 100_000;

/// Bounded: a device failing every loop must not grow memory.
fn complain(list: &mut Vec<String>, what: String) {
    if list.len() < 16 {
        list.push(what);
    }
}

/// A Linux flight board's devices.
pub struct Board<I: I2c, U: ByteSource> {
    file: PathBuf,
    i2c_path: PathBuf,
    imu: Mpu6050<I>,
    imu_rotation: Matrix3<f64>,
    baro: Option<Ms5611<I>>,
    compass: Option<(Compass<I>, Matrix3<f64>)>,
    battery: Option<(Ina2xx<I>, u64)>,
    rc: Option<(Receiver, U)>,
    gps: Option<(UbxParser, ConfigAcks, U)>,
    outputs: Outputs<I>,
    pwm_line: Line,
    channels: [u32; 4],
    pwm_min: f64,
    pwm_max: f64,
    imu_buf: Vec<ImuSample>,
    bytes: Vec<u8>,
    complaints: Vec<String>,
}

impl<I: I2c, U: ByteSource> std::fmt::Debug for Board<I, U> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Board")
            .field("file", &self.file)
            .field("i2c", &self.i2c_path)
            .finish_non_exhaustive()
    }
}

impl<I: I2c, U: ByteSource> Board<I, U> {
    /// Open every device `config` names, through `platform`, checking each chip's identity
    /// (the drivers do). The outputs are opened last, held off: if anything fails before,
    /// no output has been touched; the error names the device, the board file and its line.
    pub fn open<P>(config: &BoardConfig, platform: &mut P) -> Result<Board<I, U>, BoardError>
    where
        P: Platform<I2c = I, Uart = U>,
    {
        let i2c = &config.i2c;
        let fail = |line: Line, device: String| {
            let file = config.file.clone();
            move |detail: String| BoardError {
                file,
                line: line.0,
                device,
                detail: detail.replace('\n', " "),
            }
        };
        let on_bus = |what: &str| format!("{what} on {}", i2c.display());
        let open_bus = |platform: &mut P, line: Line, what: &str| {
            platform
                .open_i2c(i2c)
                .map_err(fail(line, format!("I2C bus {} ({what})", i2c.display())))
        };

        // The IMU first: the HMC5883L answers only once its bypass is on.
        let imu_bus = open_bus(platform, config.i2c_line, "imu")?;
        let bypass = matches!(config.compass.map(|c| c.kind), Some(CompassKind::Hmc5883l));
        let imu = Mpu6050::new(
            imu_bus,
            mpu6050::Config {
                address: config.imu.address,
                sample_rate_hz: config.imu.sample_rate_hz,
                dlpf: config.imu.dlpf,
                i2c_bypass: bypass,
            },
            &mut platform.delay(),
        )
        .map_err(|e| fail(config.imu.line, on_bus("imu"))(e.to_string()))?;

        let baro = match &config.baro {
            None => None,
            Some(b) => {
                let bus = open_bus(platform, config.i2c_line, "baro")?;
                let cfg = ms5611::Config {
                    address: b.address,
                    osr: b.osr,
                    ..Default::default()
                };
                Some(
                    Ms5611::new(bus, cfg, &mut platform.delay())
                        .map_err(|e| fail(b.line, on_bus("baro"))(e.to_string()))?,
                )
            }
        };

        let compass = match &config.compass {
            None => None,
            Some(m) => {
                let bus = open_bus(platform, config.i2c_line, "compass")?;
                let dev = match m.kind {
                    CompassKind::Hmc5883l => {
                        Hmc5883l::new(bus, hmc5883l::Config::default()).map(Compass::Hmc)
                    }
                    CompassKind::Qmc5883l => {
                        Qmc5883l::new(bus, qmc5883l::Config::default()).map(Compass::Qmc)
                    }
                }
                .map_err(|e| fail(m.line, on_bus("compass"))(e.to_string()))?;
                Some((dev, m.orientation.matrix()))
            }
        };

        let battery = match &config.battery {
            None => None,
            Some(b) => {
                let bus = open_bus(platform, config.i2c_line, "battery")?;
                let dev = Ina2xx::new(bus, b.address, b.kind, b.shunt_ohms, b.max_amps)
                    .map_err(|e| fail(b.line, on_bus("battery"))(e.to_string()))?;
                Some((dev, 0))
            }
        };

        let rc = match &config.rc {
            None => None,
            Some(r) => {
                let (line, receiver) = match r.protocol {
                    RcProtocol::Sbus => (
                        UartLine::Sbus,
                        Receiver::Sbus(SbusReceiver::new(r.timeout_us)),
                    ),
                    RcProtocol::Crsf => (
                        UartLine::Crsf,
                        Receiver::Crsf(CrsfReceiver::new(r.timeout_us)),
                    ),
                };
                let name = match r.protocol {
                    RcProtocol::Sbus => "SBUS",
                    RcProtocol::Crsf => "CRSF",
                };
                let uart = platform.open_uart(&r.uart, line).map_err(fail(
                    r.line,
                    format!("rc ({name}) UART {}", r.uart.display()),
                ))?;
                Some((receiver, uart))
            }
        };

        let gps = match &config.gps {
            None => None,
            Some(g) => {
                let device = format!("gps (u-blox) UART {}", g.uart.display());
                let mut uart = platform
                    .open_uart(&g.uart, UartLine::Gps { baud: g.baud })
                    .map_err(fail(g.line, device.clone()))?;
                // Both configuration dialects; the answers are read with the data.
                let frames = ubx::config_frames(g.rate_hz)
                    .map_err(|e| fail(g.line, device.clone())(e.to_string()))?;
                for f in frames {
                    uart.write_all(&f).map_err(fail(g.line, device.clone()))?;
                }
                Some((UbxParser::new(), ConfigAcks::default(), uart))
            }
        };

        // Last: the outputs. Both backends start every channel off.
        let pwm = &config.pwm;
        let outputs = match &pwm.backend {
            PwmBackend::Pca9685 {
                address,
                oscillator_hz,
            } => {
                let bus = open_bus(platform, pwm.line, "pwm")?;
                let cfg = pca9685::Config {
                    address: *address,
                    pwm_hz: pwm.frequency_hz,
                    oscillator_hz: *oscillator_hz,
                };
                Outputs::Pca9685(
                    Pca9685::new(bus, cfg, &mut platform.delay())
                        .map_err(|e| fail(pwm.line, on_bus("pwm (PCA9685)"))(e.to_string()))?,
                )
            }
            PwmBackend::Sysfs { root, chip } => {
                let root = platform.sysfs_root(root);
                let out =
                    SysfsPwm::open(&root, *chip, &pwm.channels, pwm.frequency_hz.round() as u32)
                        .map_err(|e| {
                            fail(pwm.line, format!("pwm (sysfs) pwmchip{chip}"))(e.to_string())
                        })?;
                Outputs::Sysfs(out)
            }
        };

        Ok(Board {
            file: config.file.clone(),
            i2c_path: config.i2c.clone(),
            imu,
            imu_rotation: config.imu.orientation.matrix(),
            baro,
            compass,
            battery,
            rc,
            gps,
            outputs,
            pwm_line: pwm.line,
            channels: pwm.channels,
            pwm_min: config.motors.pwm_min,
            pwm_max: config.motors.pwm_max,
            imu_buf: Vec::with_capacity(64),
            bytes: Vec::with_capacity(512),
            complaints: Vec::new(),
        })
    }

    /// The IMU's FIFO sample period, µs: what the loop is paced by.
    pub fn imu_period_us(&self) -> f64 {
        self.imu.sample_period_us()
    }

    /// The GPS's answer to its configuration: `Some(true)` configured, `Some(false)` refused,
    /// `None` not (yet) answered or no GPS.
    pub fn gps_configured(&self) -> Option<bool> {
        self.gps
            .as_ref()
            .and_then(|(_, acks, _)| acks.outcome().ok())
    }

    /// What the receiver's parser has counted (`None` without a receiver): frames taken,
    /// refused, and bytes skipped looking for one, so a noisy or hostile line shows.
    pub fn rc_counters(&self) -> Option<RcCounters> {
        self.rc.as_ref().map(|(r, _)| match r {
            Receiver::Sbus(r) => RcCounters::Sbus(r.counters()),
            Receiver::Crsf(r) => RcCounters::Crsf(r.counters()),
        })
    }

    /// What the GPS's UBX parser has counted (`None` without a GPS).
    pub fn gps_counters(&self) -> Option<UbxCounters> {
        self.gps.as_ref().map(|(p, _, _)| p.counters())
    }

    /// A device that failed since the last call, on one line each, oldest first.
    pub fn take_complaint(&mut self) -> Option<String> {
        if self.complaints.is_empty() {
            None
        } else {
            Some(self.complaints.remove(0))
        }
    }

    /// Everything new at `now_us` (the caller's monotonic clock, µs): the IMU's FIFO averaged,
    /// each sensor turned into the body frame. Never waits; a device that fails gives `None`
    /// this time and a complaint.
    pub fn read(&mut self, now_us: u64) -> BoardSample {
        let mut sample = BoardSample {
            time_us: now_us,
            imu: None,
            baro: None,
            mag_gauss: None,
            gps: None,
            battery: None,
            rc: None,
        };

        self.imu_buf.clear();
        match self.imu.read_fifo(&mut self.imu_buf) {
            Ok(0) => {}
            Ok(n) => {
                let mut gyro = Vector3::zeros();
                let mut accel = Vector3::zeros();
                for s in &self.imu_buf {
                    gyro += Vector3::from(s.gyro_rads);
                    accel += Vector3::from(s.accel_mps2);
                }
                let k = 1.0 / n as f64;
                let gyro = self.imu_rotation * gyro * k;
                let accel = self.imu_rotation * accel * k;
                sample.imu = Some(ImuReading {
                    gyro_rads: gyro.into(),
                    accel_mps2: accel.into(),
                    samples: n,
                });
            }
            Err(e) => complain(&mut self.complaints, format!("imu: {e}")),
        }

        if let Some(baro) = &mut self.baro {
            match baro.poll(now_us) {
                Ok(Some(b)) => {
                    sample.baro = Some(BaroReading {
                        pressure_pa: b.pressure_pa,
                        temperature_c: b.temperature_c,
                        age_s: b.age_us(now_us) as f64 * 1e-6,
                    })
                }
                Ok(None) => {}
                Err(e) => complain(&mut self.complaints, format!("baro: {e}")),
            }
        }

        if let Some((compass, rotation)) = &mut self.compass {
            let got = match compass {
                Compass::Hmc(m) => match m.data_ready() {
                    Ok(true) => m.read_gauss().map(Some),
                    Ok(false) => Ok(None),
                    Err(e) => Err(e),
                },
                Compass::Qmc(m) => m.read().map(|s| s.map(|s| s.gauss)),
            };
            match got {
                Ok(Some(g)) => sample.mag_gauss = Some((*rotation * Vector3::from(g)).into()),
                Ok(None) => {}
                Err(e) => complain(&mut self.complaints, format!("compass: {e}")),
            }
        }

        if let Some((ina, next_us)) = &mut self.battery
            && now_us >= *next_us
        {
            *next_us = now_us + BATTERY_PERIOD_US;
            match ina.read() {
                Ok(b) => sample.battery = Some(b),
                Err(e) => {
                    let e = e.to_string();
                    complain(&mut self.complaints, format!("battery: {e}"));
                }
            }
        }

        if let Some((receiver, uart)) = &mut self.rc {
            self.bytes.clear();
            if let Err(e) = uart.read_available(&mut self.bytes) {
                complain(&mut self.complaints, format!("rc: {e}"));
            }
            sample.rc = Some(match receiver {
                Receiver::Sbus(r) => {
                    r.feed(now_us, &self.bytes);
                    r.pilot_input(now_us)
                }
                Receiver::Crsf(r) => {
                    r.feed(now_us, &self.bytes);
                    r.pilot_input(now_us)
                }
            });
        }

        if let Some((parser, acks, uart)) = &mut self.gps {
            self.bytes.clear();
            if let Err(e) = uart.read_available(&mut self.bytes) {
                complain(&mut self.complaints, format!("gps: {e}"));
            }
            parser.feed(&self.bytes, |m| match m {
                UbxMessage::NavPvt(p) => sample.gps = Some(p),
                other => acks.record(&other),
            });
        }

        sample
    }

    /// Motor 1..4 pulse widths, µs, each clamped to `MOT_PWM_MIN..=MOT_PWM_MAX` (a NaN is the
    /// minimum), written to the outputs the channel map names.
    pub fn write_motors(&mut self, pulses_us: &[f64; 4]) -> Result<(), BoardError> {
        let (lo, hi) = (self.pwm_min, self.pwm_max);
        let clamped = pulses_us.map(|p| if p.is_nan() { lo } else { p.clamp(lo, hi) });
        let result = match &mut self.outputs {
            Outputs::Pca9685(pca) => {
                let ch = self.channels;
                if (1..4).all(|i| ch[i] == ch[0] + i as u32) {
                    // Consecutive outputs: one auto-increment burst.
                    pca.set_pulses_us(ch[0] as u8, &clamped)
                } else {
                    (0..4).try_for_each(|i| pca.set_pulse_us(ch[i] as u8, clamped[i]))
                }
                .map_err(|e| e.to_string())
            }
            Outputs::Sysfs(pwm) => (0..4)
                .try_for_each(|i| pwm.set_pulse_us(i, clamped[i].round() as u32))
                .map_err(|e| e.to_string()),
        };
        result.map_err(|detail| self.output_error(detail))
    }

    /// Every output off at once (PCA9685 ALL_LED full off; sysfs duty 0 and disabled). Safe to
    /// call twice and after an error.
    pub fn motors_off(&mut self) -> Result<(), BoardError> {
        let result = match &mut self.outputs {
            Outputs::Pca9685(pca) => pca.all_off().map_err(|e| e.to_string()),
            Outputs::Sysfs(pwm) => pwm.all_off().map_err(|e| e.to_string()),
        };
        result.map_err(|detail| self.output_error(detail))
    }

    fn output_error(&self, detail: String) -> BoardError {
        let device = match &self.outputs {
            Outputs::Pca9685(_) => format!("pwm (PCA9685) on {}", self.i2c_path.display()),
            Outputs::Sysfs(_) => "pwm (sysfs)".to_string(),
        };
        BoardError {
            file: self.file.clone(),
            line: self.pwm_line.0,
            device,
            detail: detail.replace('\n', " "),
        }
    }
}

#[cfg(feature = "linux")]
impl Board<linux_embedded_hal::I2cdev, TtyUart> {
    /// Load `path` and open the real devices it names.
    pub fn open_linux(path: &Path) -> Result<Self, Box<dyn std::error::Error + Send + Sync>> {
        let config = BoardConfig::load(path)?;
        Ok(Board::open(&config, &mut LinuxPlatform)?)
    }
}
