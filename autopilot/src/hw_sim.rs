//! Hardware-level SITL: the Linux board backend (the same drivers, scaling, orientation and
//! channel map a flight uses) over `kestrel-device-models`' register models, the models fed
//! each step from the plant through the physics link, in lockstep exactly as
//! [`PhysicsLink`] runs it (this wraps it, it does not copy it).
//!
//! Per step: the link's sample (the plant's IMU, field, pressure, GPS and battery, FRD) is
//! turned into each chip's axes (`Rotation::rotate_inverse` of the board file's orientation)
//! and the bus advanced to it; the SBUS/CRSF and UBX byte streams are pushed into the board's
//! UARTs; the board reads its drivers; the core's outputs go to the PCA9685 model, and the
//! pulse widths read back from its registers are what the plant is sent.
//!
//! The UARTs are pseudo-terminals, one per UART the board file names: the models write their
//! bytes (SBUS/CRSF frames, UBX NAV-PVT) to the master, and the board opens the slave's path
//! with the drivers' termios2 UART, polled, exactly as it opens `/dev/ttyAMA0` on a flight
//! board. A pty's bytes reach the slave when the kernel's work queue moves them, not at the
//! write, so left alone which step sees a GPS epoch would depend on the host's load and
//! `--speed N` runs would stop being bit-identical. So after writing a step's bytes hw-sim
//! waits (bounded: [`DELIVERY_TIMEOUT`], then an error naming the pty) until the slave's
//! input queue (`FIONREAD` on hw-sim's own descriptor of the slave: the queue is the tty's)
//! holds them, and only then does the board read: every step reads exactly its bytes.
//! What a pty cannot show: baud, parity and stop bits are stored, never applied (no line).

use anyhow::{Result, bail};
use autopilot_core::board::{Board as CoreBoard, Reading, Sample};
use autopilot_core::{GpsFixType, GpsSample, Micros, MotorOutputs};
use kestrel_device_models::gnss::{GnssFix, GnssState};
use kestrel_device_models::hmc5883l::Hmc5883lModel;
use kestrel_device_models::ina2xx::{Chip, Ina2xxModel};
use kestrel_device_models::mpu6050::Mpu6050Model;
use kestrel_device_models::ms5611::Ms5611Model;
use kestrel_device_models::pca9685::Pca9685Model;
use kestrel_device_models::qmc5883l::Qmc5883lModel;
use kestrel_device_models::sbus::SbusState;
use kestrel_device_models::ubx::UbxReceiver;
use kestrel_device_models::{Bus, PhysicalState, SharedBus, Slot, crsf, sbus};
use kestrel_drivers::ina2xx::Ina2xxKind;
use kestrel_drivers::uart;
use kestrel_linux_board::board::{PtySlave, SimPlatform, TtyUart};
use kestrel_linux_board::board_file::{CompassKind, PwmBackend, RcProtocol};
use kestrel_linux_board::core_board::reading_of;
use kestrel_linux_board::{Board, BoardConfig, BoardError, Rotation};
use nalgebra::Vector3;
use std::collections::HashMap;
use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::physics::PhysicsLink;

/// The simulated pilot's transmitter until the plant has one switched on (`sitl ctl rc`):
/// sticks centred, throttle low (what a pilot holds before arming), so the board's receiver
/// has a link and the core no radio failsafe; MAVLink overrides win on their channels as on a
/// real vehicle. Once the plant's reply carries its `rc` key, that is what goes on the wire.
const RC_US: [u16; 16] = {
    let mut ch = [1500u16; 16];
    ch[2] = 1000;
    ch
};

/// SBUS sends a frame every 14 ms (its "normal" speed), CRSF every 4 ms (250 Hz).
const SBUS_PERIOD_US: u64 = 14_000;
const CRSF_PERIOD_US: u64 = 4_000;

/// The board's temperature when the plant's reply gives none to this layer (the MS5611's
/// compensation is exercised; its pressure does not depend on the value).
const BOARD_TEMPERATURE_C: f64 = 25.0;

/// Earth's field in NED, gauss, when the plant models no magnetometer (the models' default:
/// 0.49 G, 66° down, north).
const FIELD_NED_GAUSS: [f64; 3] = [0.2, 0.0, 0.45];

/// How long a step's bytes may take to reach the slave's input queue: the kernel moves them
/// in microseconds; a second means the pty is stuck (its reader gone, its queue full).
const DELIVERY_TIMEOUT: Duration = Duration::from_secs(1);

/// What ends hardware-level SITL: the plant's link, the board over the models (a driver
/// refusing a model is a bug in one of them, worth stopping for), or a pty that did not
/// deliver (which would make the run depend on the host).
#[derive(Debug)]
pub enum HwSimError {
    Link(std::io::Error),
    Board(BoardError),
    Pty(String),
}

impl std::fmt::Display for HwSimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HwSimError::Link(e) => write!(f, "physics link: {e}"),
            HwSimError::Board(e) => write!(f, "{e}"),
            HwSimError::Pty(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for HwSimError {}

impl From<std::io::Error> for HwSimError {
    fn from(e: std::io::Error) -> Self {
        HwSimError::Link(e)
    }
}

impl From<BoardError> for HwSimError {
    fn from(e: BoardError) -> Self {
        HwSimError::Board(e)
    }
}

/// How the simulated breakout is mounted on the simulated frame: the GY-86 as the shipped
/// board file describes it (components up, X forward: chip Z up, so ROLL_180 for the MPU6050
/// and the HMC5883L drawn parallel to it). This is the hardware's fact, not the board file's
/// claim: a board file that gets it wrong must read wrong here, as it would on the frame.
const MOUNTING: &str = "ROLL_180";

/// One UART's pseudo-terminal: the device model's end (the master, non-blocking) and
/// hw-sim's own descriptor of the slave, whose `FIONREAD` is what the board's read will get.
struct Pty {
    /// The board file's UART and what it carries, for errors (`rc (SBUS) /dev/ttyAMA0`).
    what: String,
    master: File,
    slave: OwnedFd,
    path: PathBuf,
    scratch: Vec<u8>,
}

fn os_check(r: libc::c_int) -> std::io::Result<libc::c_int> {
    if r < 0 {
        Err(std::io::Error::last_os_error())
    } else {
        Ok(r)
    }
}

impl Pty {
    fn open(what: String) -> Result<Pty> {
        let uart::Pty {
            master,
            slave,
            path,
        } = uart::Pty::open().map_err(|e| anyhow::anyhow!("{what}: openpty: {e}"))?;
        // Non-blocking: a full pty must not hang the step (`send` bounds the wait instead).
        let m = master.as_raw_fd();
        // SAFETY: plain fcntl calls on an fd open for the whole block.
        unsafe {
            let flags = os_check(libc::fcntl(m, libc::F_GETFL))?;
            os_check(libc::fcntl(m, libc::F_SETFL, flags | libc::O_NONBLOCK))?;
        }
        Ok(Pty {
            what,
            master,
            slave,
            path,
            scratch: vec![0; 4096],
        })
    }

    fn error(&self, detail: impl std::fmt::Display) -> HwSimError {
        HwSimError::Pty(format!(
            "{} pty {}: {detail}",
            self.what,
            self.path.display()
        ))
    }

    /// Bytes in the slave's input queue: written to the master, moved by the kernel, not yet
    /// read by the board.
    fn queued(&self) -> Result<usize, HwSimError> {
        let mut n: libc::c_int = 0;
        // SAFETY: FIONREAD writes one c_int; the fd is open.
        os_check(unsafe { libc::ioctl(self.slave.as_raw_fd(), libc::FIONREAD, &mut n) })
            .map_err(|e| self.error(format_args!("FIONREAD: {e}")))?;
        Ok(n as usize)
    }

    /// Writes `bytes` to the master and returns once the slave's input queue holds them, so
    /// the board's next read gets them all, whatever the host's load.
    fn send(&mut self, bytes: &[u8]) -> Result<(), HwSimError> {
        let want = self.queued()? + bytes.len();
        let deadline = Instant::now() + DELIVERY_TIMEOUT;
        let (mut sent, mut polls) = (0, 0u32);
        loop {
            while sent < bytes.len() {
                match self.master.write(&bytes[sent..]) {
                    Ok(n) => sent += n,
                    Err(e)
                        if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) =>
                    {
                        break;
                    }
                    Err(e) => return Err(self.error(format_args!("write: {e}"))),
                }
            }
            let queued = self.queued()?;
            if sent == bytes.len() && queued >= want {
                return Ok(());
            }
            if Instant::now() > deadline {
                return Err(self.error(format_args!(
                    "{sent} of {} bytes written, {queued} of {want} in the slave's input queue \
                     after {DELIVERY_TIMEOUT:?} (is the board reading it?)",
                    bytes.len()
                )));
            }
            if sent == bytes.len() && queued == 0 {
                // Sleep in the kernel until the worker has moved them (the slave turns
                // readable): spinning on FIONREAD cost ~20 yields a frame on a loaded host.
                let mut fd = libc::pollfd {
                    fd: self.slave.as_raw_fd(),
                    events: libc::POLLIN,
                    revents: 0,
                };
                // SAFETY: one pollfd, valid for the call.
                os_check(unsafe { libc::poll(&mut fd, 1, 10) })
                    .or_else(|e| match e.kind() {
                        ErrorKind::Interrupted => Ok(0),
                        _ => Err(e),
                    })
                    .map_err(|e| self.error(format_args!("poll: {e}")))?;
            } else {
                // Part there (or the master full): the rest follows within a few yields.
                polls += 1;
                if polls < 64 {
                    std::thread::yield_now();
                } else {
                    std::thread::sleep(Duration::from_micros(50));
                }
            }
        }
    }

    /// Drops what the board wrote (the GPS's configuration, which the model does not answer:
    /// the board only reads it as "not configured yet"), so its writes never fill the pty.
    fn discard_written(&mut self) -> Result<(), HwSimError> {
        loop {
            match self.master.read(&mut self.scratch) {
                Ok(0) => return Ok(()),
                Ok(_) => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(()),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.error(format_args!("read: {e}"))),
            }
        }
    }
}

/// What the simulated transmitter and receiver send: frames with the link up (always, in a
/// flight), the receiver's failsafe flag (SBUS; CRSF has none and goes silent), or nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RcLink {
    Up,
    #[cfg_attr(not(test), allow(dead_code))]
    Failsafe,
    #[cfg_attr(not(test), allow(dead_code))]
    Silent,
}

/// The board over the device models, fed by the plant.
pub struct HwSim {
    link: PhysicsLink,
    config: BoardConfig,
    bus: SharedBus,
    pca: Slot<Pca9685Model>,
    ina: Option<Slot<Ina2xxModel>>,
    platform: SimPlatform<SharedBus, PtySlave>,
    rc: Option<(RcProtocol, Pty)>,
    rc_link: RcLink,
    gps: Option<Pty>,
    /// Opened at the first plant sample, once the models stand at the plant's time (a model
    /// advanced from 0 to a plant that has run for minutes would overflow its FIFO first).
    board: Option<Board<SharedBus, TtyUart>>,
    held_gps: Option<GpsSample>,
    /// The plant's last field and pressure: it samples them at its own rates (50 Hz baro),
    /// while a chip senses all the time, so between the plant's samples the chip senses the
    /// last one, not a fallback.
    held_field: Option<Vector3<f64>>,
    /// The plant's last pressure and the true height it was sampled at, m.
    held_pressure: Option<(f64, f64)>,
    last_epoch: Option<u32>,
    next_rc_us: u64,
    ubx: UbxReceiver,
}

impl HwSim {
    /// The board `config` describes, over models of its chips, with `link` as the plant.
    /// Only the PCA9685 output backend can be simulated (sysfs PWM is files, not a bus).
    pub fn new(config: BoardConfig, link: PhysicsLink) -> Result<HwSim> {
        let mut bus = Bus::new();
        let mpu = bus.attach(Mpu6050Model::new(config.imu.address));
        if let Some(c) = &config.compass {
            match c.kind {
                CompassKind::Hmc5883l => {
                    bus.attach_behind(Hmc5883lModel::new(), mpu);
                }
                CompassKind::Qmc5883l => {
                    bus.attach(Qmc5883lModel::new());
                }
            }
        }
        if let Some(b) = &config.baro {
            bus.attach(Ms5611Model::new(b.address));
        }
        let pca = match &config.pwm.backend {
            PwmBackend::Pca9685 { address, .. } => bus.attach(Pca9685Model::new(*address)),
            PwmBackend::Sysfs { .. } => bail!(
                "{}:{}: --hw-sim models a PCA9685, not sysfs PWM",
                config.file.display(),
                config.pwm.line.0
            ),
        };
        let ina = config.battery.as_ref().map(|b| {
            let chip = match b.kind {
                Ina2xxKind::Ina219 => Chip::Ina219,
                Ina2xxKind::Ina226 => Chip::Ina226,
            };
            bus.attach(Ina2xxModel::new(chip, b.address, b.shunt_ohms))
        });
        let bus = bus.shared();
        // The board file's UART path stands for the pty's slave, as a missing `/dev/ttyS0`
        // would on a board if the file named another.
        let mut uarts = HashMap::new();
        let rc = match &config.rc {
            None => None,
            Some(r) => {
                let name = match r.protocol {
                    RcProtocol::Sbus => "SBUS",
                    RcProtocol::Crsf => "CRSF",
                };
                let pty = Pty::open(format!("rc ({name}) {}", r.uart.display()))?;
                uarts.insert(r.uart.clone(), PtySlave(pty.path.clone()));
                Some((r.protocol, pty))
            }
        };
        let gps = match &config.gps {
            None => None,
            Some(g) => {
                let pty = Pty::open(format!("gps (u-blox) {}", g.uart.display()))?;
                uarts.insert(g.uart.clone(), PtySlave(pty.path.clone()));
                Some(pty)
            }
        };
        let platform = SimPlatform {
            buses: HashMap::from([(config.i2c.clone(), bus.clone())]),
            uarts,
            sysfs_root: None,
        };
        Ok(HwSim {
            link,
            config,
            bus,
            pca,
            ina,
            platform,
            rc,
            rc_link: RcLink::Up,
            gps,
            board: None,
            held_gps: None,
            held_field: None,
            held_pressure: None,
            last_epoch: None,
            next_rc_us: 0,
            ubx: UbxReceiver { tow_at_boot_ms: 0 },
        })
    }

    /// For the exit line.
    pub fn summary(&self) -> String {
        self.link.summary()
    }

    /// What the chips sense for the plant's sample `s`, each in its own axes.
    fn physical(&mut self, s: &Sample) -> PhysicalState {
        let mounting = Rotation::from_name(MOUNTING).expect("a rotation ArduPilot names");
        let (imu, compass) = (mounting, mounting);
        let d = PhysicalState::default();
        let arr = |v: Vector3<f64>| [v.x, v.y, v.z];
        self.held_field = s.sensors.mag.or(self.held_field);
        let height = s.sensors.truth.map_or(0.0, |t| -t.position_ned.z);
        if let Some(p) = s.sensors.baro_pressure_pa {
            self.held_pressure = Some((p, height));
        }
        let field = self.held_field.or_else(|| {
            s.sensors
                .truth
                .map(|t| t.attitude.inverse() * Vector3::from(FIELD_NED_GAUSS))
        });
        // Between the plant's barometer samples (50 Hz) the chip senses the air the frame is
        // in now: the plant's last pressure (its noise and weather kept) moved by the ISA
        // ratio for the height flown since. Holding it instead made every MS5611 pressure
        // up to 20 ms older than the chip's own conversion delay.
        let pressure = self
            .held_pressure
            .map(|(p, h0)| p * isa_ratio(h0, height))
            .or_else(|| {
                // ISA from the true height above the origin when the plant models no barometer.
                s.sensors
                    .truth
                    .map(|t| 101_325.0 * isa_ratio(0.0, -t.position_ned.z))
            });
        PhysicalState {
            time_us: s.time.0,
            specific_force_mps2: s
                .sensors
                .accel
                .map_or(d.specific_force_mps2, |a| imu.rotate_inverse(arr(a))),
            body_rate_rads: s
                .sensors
                .gyro
                .map_or(d.body_rate_rads, |g| imu.rotate_inverse(arr(g))),
            magnetic_field_gauss: field
                .map_or(d.magnetic_field_gauss, |m| compass.rotate_inverse(arr(m))),
            static_pressure_pa: pressure.unwrap_or(d.static_pressure_pa),
            temperature_c: BOARD_TEMPERATURE_C,
        }
    }

    /// The receiver's and the GPS's bytes due by `now_us`, in the board's UARTs when this
    /// returns.
    fn feed_uarts(&mut self, now_us: u64, s: &Sample) -> Result<(), HwSimError> {
        if let Some((protocol, pty)) = &mut self.rc {
            let period = match protocol {
                RcProtocol::Sbus => SBUS_PERIOD_US,
                RcProtocol::Crsf => CRSF_PERIOD_US,
            };
            if now_us >= self.next_rc_us {
                self.next_rc_us = now_us + period;
                // The plant's transmitter once it has one on, else the constant one.
                let (link, us) = match self.link.rc() {
                    None => (self.rc_link, RC_US),
                    Some(rc) => (
                        match rc.link {
                            physics_link::RcLink::Up => RcLink::Up,
                            physics_link::RcLink::Failsafe => RcLink::Failsafe,
                            physics_link::RcLink::Silent => RcLink::Silent,
                        },
                        std::array::from_fn(|i| rc.channels.get(i).copied().unwrap_or(0)),
                    ),
                };
                let frame = match (protocol, link) {
                    (_, RcLink::Silent) | (RcProtocol::Crsf, RcLink::Failsafe) => None,
                    (RcProtocol::Sbus, link) => {
                        let mut f = SbusState::all(0);
                        f.raw = us.map(sbus::us_to_raw);
                        f.failsafe = link == RcLink::Failsafe;
                        Some(f.encode().to_vec())
                    }
                    (RcProtocol::Crsf, _) => Some(crsf::rc_channels(&us.map(crsf::us_to_raw))),
                };
                if let Some(frame) = frame {
                    pty.send(&frame)?;
                }
            }
        }
        if let Some(pty) = &mut self.gps
            && let Some(g) = &s.sensors.gps
            && self.last_epoch != Some(g.time_of_week_ms)
        {
            self.last_epoch = Some(g.time_of_week_ms);
            // At the GPS's rate, not every step: the board writes only its configuration (at
            // the open), far less than the pty holds, and a read per step would cost a
            // system call 400 times a second for nothing.
            pty.discard_written()?;
            pty.send(&self.ubx.nav_pvt(&gnss_of(g)))?;
        }
        Ok(())
    }
}

/// ISA pressure at `to` m over that at `from` m (the troposphere's law, as the plant's baro).
fn isa_ratio(from: f64, to: f64) -> f64 {
    let p = |h: f64| (1.0 - 2.25577e-5 * h).powf(5.25588);
    p(to) / p(from)
}

/// The plant's GPS solution as the receiver model's state (its time of week from the plant's).
fn gnss_of(g: &GpsSample) -> GnssState {
    GnssState {
        time_us: u64::from(g.time_of_week_ms) * 1000,
        latitude_deg: g.latitude_deg,
        longitude_deg: g.longitude_deg,
        altitude_msl_m: g.altitude_msl_m,
        geoid_separation_m: 0.0,
        velocity_ned_mps: [g.velocity_ned.x, g.velocity_ned.y, g.velocity_ned.z],
        fix: match g.fix {
            GpsFixType::NoFix => GnssFix::NoFix,
            GpsFixType::Fix2d => GnssFix::Fix2D,
            GpsFixType::Fix3d => GnssFix::Fix3D,
        },
        satellites: g.satellites,
        h_acc_m: g.horizontal_accuracy_m,
        v_acc_m: g.vertical_accuracy_m,
        s_acc_mps: g.speed_accuracy_mps,
        pdop: g.hdop,
    }
}

impl CoreBoard for HwSim {
    type Error = HwSimError;

    fn monotonic(&mut self) -> Micros {
        self.link.monotonic()
    }

    fn read(&mut self) -> Result<Reading, HwSimError> {
        let s = match self.link.read()? {
            Reading::Sample(s) => s,
            other => return Ok(other),
        };
        let state = self.physical(&s);
        self.bus.advance(&state);
        if let (Some(slot), Some(p)) = (self.ina, s.power) {
            let mut bus = self.bus.lock();
            let ina = bus.device_mut(slot);
            ina.volts = p.voltage;
            ina.amps = p.current;
        }
        if self.board.is_none() {
            // Not before the plant has given each chip something true to sense: an MS5611
            // whose first conversions read a made-up sea-level pressure would set the core's
            // height datum hundreds of metres off, and every later pressure would be refused.
            let waiting = (self.config.baro.is_some() && self.held_pressure.is_none())
                || (self.config.compass.is_some() && self.held_field.is_none());
            if waiting {
                return Ok(Reading::Lost);
            }
            self.board = Some(Board::open(&self.config, &mut self.platform)?);
        }
        // After the open: the UART flushes its input when it opens, as a real one does.
        self.feed_uarts(s.time.0, &s)?;
        let board = self.board.as_mut().expect("opened above");
        let b = board.read(s.time.0);
        Ok(match reading_of(&b, &mut self.held_gps) {
            // The plant stepped for this frame: a step with no IMU data, not a resend.
            Reading::Silent => Reading::Lost,
            Reading::Sample(mut got) => {
                got.sensors.truth = s.sensors.truth;
                if s.power.is_none() {
                    // No battery in the plant: the INA model's 0 V is not a flat battery.
                    got.power = None;
                }
                Reading::Sample(got)
            }
            Reading::Lost => Reading::Lost,
        })
    }

    fn write_motors(&mut self, out: &MotorOutputs) -> Result<(), HwSimError> {
        let Some(board) = &mut self.board else {
            // Before the board opens the core only ever holds MOT_PWM_MIN.
            return Ok(self.link.write_motors(out)?);
        };
        board.write_motors(&out.pwm_us)?;
        let sent = self.pulses();
        Ok(self.link.write_motors(&sent)?)
    }

    fn motors_off(&mut self) -> Result<(), HwSimError> {
        let off = self.board.as_mut().map(Board::motors_off);
        // The plant gets what the PCA9685 holds after ALL_LED off: nothing.
        self.link.motors_off()?;
        off.transpose()?;
        Ok(())
    }

    fn source(&self) -> String {
        self.link.source()
    }

    fn take_complaint(&mut self) -> Option<String> {
        self.board
            .as_mut()
            .and_then(Board::take_complaint)
            .or_else(|| self.link.take_complaint())
    }
}

impl HwSim {
    /// Motor 1..4 as the PCA9685's registers hold them (0 for an output off or asleep).
    fn pulses(&self) -> MotorOutputs {
        let bus = self.bus.lock();
        let widths = bus.device(self.pca).pulse_widths_us();
        MotorOutputs {
            pwm_us: self.config.pwm.channels.map(|c| widths[c as usize]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use physics_link::ServoPacket;
    use std::net::UdpSocket;
    use std::time::Duration;

    /// A reply of a frame lying level at `t` s, rolling at `p` rad/s, on a 12.3 V battery.
    fn reply(t: f64, p: f64) -> Vec<u8> {
        format!(
            r#"{{"timestamp":{t},"imu":{{"gyro":[{p},0,0],"accel_body":[0,0,-9.81]}},"position":[0,0,0],"velocity":[0,0,0],"quaternion":[1,0,0,0],"battery":{{"voltage":12.3,"current":4.0}},"mag":[0.2,0,0.45],"baro":{{"pressure":100000.0,"temperature":20.0}}}}"#
        )
        .into_bytes()
    }

    fn rig() -> (HwSim, UdpSocket) {
        let plant = UdpSocket::bind("127.0.0.1:0").unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        client.connect(plant.local_addr().unwrap()).unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        let link = PhysicsLink::new(client, plant.local_addr().unwrap(), 400).unwrap();
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../boards/gy86-pca9685.toml");
        let config = BoardConfig::load(std::path::Path::new(file)).unwrap();
        (HwSim::new(config, link).unwrap(), plant)
    }

    /// The plant's side of one lockstep step: the frame it got, then its reply.
    fn step(plant: &UdpSocket, sim: &mut HwSim, reply: &[u8]) -> (Reading, [u16; 4]) {
        let plant = plant.try_clone().unwrap();
        let reply = reply.to_vec();
        let answer = std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            let (n, from) = plant.recv_from(&mut buf).unwrap();
            let p = ServoPacket::decode(&buf[..n]).unwrap();
            plant.send_to(&reply, from).unwrap();
            [p.pwm[0], p.pwm[1], p.pwm[2], p.pwm[3]]
        });
        let r = sim.read().unwrap();
        (r, answer.join().unwrap())
    }

    #[test]
    fn the_plant_is_sensed_through_the_drivers_and_sent_what_the_pca9685_holds() {
        let (mut sim, plant) = rig();
        // The board opens at the first reply: its FIFO is empty, a step without data.
        let (r, sent) = step(&plant, &mut sim, &reply(1.0, 0.5));
        assert_eq!(r, Reading::Lost);
        assert_eq!(sent, [0; 4]);
        let core = MotorOutputs {
            pwm_us: [1234.4, 1500.0, 1777.7, 1000.0],
        };
        sim.write_motors(&core).unwrap();
        let (r, sent) = step(&plant, &mut sim, &reply(1.0025, 0.5));
        // What went to the plant is the PCA9685's registers read back (counts of 2.46 ms / 4096
        // at 406.9 Hz), not the core's numbers rounded.
        let held = sim.pulses().pwm_us;
        assert_eq!(sent, [1234, 1500, 1778, 1000], "{held:?}");
        assert!(
            held.iter().zip(core.pwm_us).any(|(h, c)| *h != c),
            "{held:?}"
        );
        let Reading::Sample(s) = r else {
            panic!("a sample: {r:?}")
        };
        // Through the chips' axes (ROLL_180) and back: FRD again, within an LSB or so.
        let a = s.sensors.accel.unwrap();
        let g = s.sensors.gyro.unwrap();
        assert!((a - Vector3::new(0.0, 0.0, -9.81)).norm() < 0.01, "{a:?}");
        assert!((g - Vector3::new(0.5, 0.0, 0.0)).norm() < 0.002, "{g:?}");
        assert_eq!(s.time, Micros(1_002_500));
        assert!(s.sensors.truth.is_some());
        // motors_off: ALL_LED off, and the plant is sent nothing.
        sim.motors_off().unwrap();
        assert_eq!(sim.pulses().pwm_us, [0.0; 4]);
    }

    #[test]
    fn sbus_baro_and_compass_reach_the_core_through_their_drivers() {
        let (mut sim, plant) = rig();
        step(&plant, &mut sim, &reply(1.0, 0.0));
        sim.write_motors(&MotorOutputs {
            pwm_us: [1000.0; 4],
        })
        .unwrap();
        let mut t = 1.0025;
        let (mut pilot, mut pressure, mut field) = (None, None, None);
        for _ in 0..8 {
            if let (Reading::Sample(s), _) = step(&plant, &mut sim, &reply(t, 0.0)) {
                pilot = s.pilot.or(pilot);
                pressure = s.sensors.baro_pressure_pa.or(pressure);
                field = s.sensors.mag.or(field);
            }
            sim.write_motors(&MotorOutputs {
                pwm_us: [1000.0; 4],
            })
            .unwrap();
            t += 0.0025;
        }
        let Some(autopilot_core::board::RcInput::Channels(ch)) = pilot else {
            panic!("channels: {pilot:?}")
        };
        assert_eq!(pressure, Some(100_000.0));
        // The HMC5883L's 1/1090 G steps at its default gain.
        let field = field.expect("a compass sample");
        assert!(
            (field - Vector3::new(0.2, 0.0, 0.45)).norm() < 2e-3,
            "{field:?}"
        );
        // SBUS's 11-bit steps: within a microsecond of the transmitter's.
        assert!(
            ch[2].abs_diff(1000) <= 1 && ch[0].abs_diff(1500) <= 1,
            "{ch:?}"
        );
    }

    /// `n` lockstep steps of 2.5 ms from `*t`, the core holding MOT_PWM_MIN; every reading.
    fn fly(plant: &UdpSocket, sim: &mut HwSim, t: &mut f64, n: usize) -> Vec<Reading> {
        (0..n)
            .map(|_| {
                let (r, _) = step(plant, sim, &reply(*t, 0.0));
                sim.write_motors(&MotorOutputs {
                    pwm_us: [1000.0; 4],
                })
                .unwrap();
                *t += 0.0025;
                r
            })
            .collect()
    }

    /// The core's pilot input in each sample that has one.
    fn pilots(readings: &[Reading]) -> Vec<RcInput> {
        readings
            .iter()
            .filter_map(|r| match r {
                Reading::Sample(s) => s.pilot,
                _ => None,
            })
            .collect()
    }

    use autopilot_core::board::RcInput;

    #[test]
    fn an_sbus_failsafe_flag_and_a_silent_receiver_over_the_pty_are_the_cores_pilot_input_lost() {
        let (mut sim, plant) = rig();
        let mut t = 1.0;
        // 50 ms: channels, never lost.
        let up = pilots(&fly(&plant, &mut sim, &mut t, 20));
        assert!(up.len() >= 19, "{up:?}");
        assert!(
            up.iter().all(|p| matches!(p, RcInput::Channels(_))),
            "{up:?}"
        );
        // The receiver's failsafe flag: lost at its first frame (within one 14 ms period).
        sim.rc_link = RcLink::Failsafe;
        let fs = pilots(&fly(&plant, &mut sim, &mut t, 8));
        assert_eq!(fs.last(), Some(&RcInput::Lost), "{fs:?}");
        assert!(fs.iter().take(6).any(|p| *p == RcInput::Lost), "{fs:?}");
        // Link back: channels again.
        sim.rc_link = RcLink::Up;
        let back = pilots(&fly(&plant, &mut sim, &mut t, 8));
        assert!(
            matches!(back.last(), Some(RcInput::Channels(_))),
            "{back:?}"
        );
        // The stream stops: channels until RC_FS_TIMEOUT (500 ms, the board file), then lost.
        sim.rc_link = RcLink::Silent;
        let silent = pilots(&fly(&plant, &mut sim, &mut t, 240));
        let first_lost = silent
            .iter()
            .position(|p| *p == RcInput::Lost)
            .expect("lost");
        assert!(
            (190..=206).contains(&first_lost),
            "lost after {first_lost} steps"
        );
        assert!(silent[first_lost..].iter().all(|p| *p == RcInput::Lost));
        let Some(kestrel_linux_board::board::RcCounters::Sbus(c)) =
            sim.board.as_ref().unwrap().rc_counters()
        else {
            panic!("an SBUS receiver")
        };
        assert_eq!((c.bad_frames, c.skipped_bytes), (0, 0), "{c:?}");
    }

    /// `n` steps whose replies carry the plant's transmitter `rc` (a JSON object).
    fn fly_rc(plant: &UdpSocket, sim: &mut HwSim, t: &mut f64, n: usize, rc: &str) -> Vec<RcInput> {
        let readings: Vec<Reading> = (0..n)
            .map(|_| {
                let mut r = String::from_utf8(reply(*t, 0.0)).unwrap();
                r.truncate(r.len() - 1);
                r.push_str(&format!(r#","rc":{rc}}}"#));
                let (got, _) = step(plant, sim, r.as_bytes());
                sim.write_motors(&MotorOutputs {
                    pwm_us: [1000.0; 4],
                })
                .unwrap();
                *t += 0.0025;
                got
            })
            .collect();
        pilots(&readings)
    }

    #[test]
    fn the_plants_transmitter_goes_through_the_sbus_bytes_its_failsafe_and_silence_too() {
        let (mut sim, plant) = rig();
        let mut t = 1.0;
        let sticks = r#"{"link":"up","channels":[1100,1900,1250,1500,1800]}"#;
        let up = fly_rc(&plant, &mut sim, &mut t, 20, sticks);
        let Some(RcInput::Channels(ch)) = up.last() else {
            panic!("{up:?}")
        };
        // SBUS's 11-bit steps: within a microsecond of the plant's sticks; the channels the
        // transmitter does not send go out at SBUS's lowest pulse.
        for (got, want) in ch.iter().zip([1100u16, 1900, 1250, 1500, 1800]) {
            assert!(got.abs_diff(want) <= 1, "{ch:?}");
        }
        assert!(ch[5] < 900, "{ch:?}");
        let fs = fly_rc(&plant, &mut sim, &mut t, 8, r#"{"link":"failsafe"}"#);
        assert_eq!(fs.last(), Some(&RcInput::Lost), "{fs:?}");
        fly_rc(&plant, &mut sim, &mut t, 8, sticks);
        let silent = fly_rc(&plant, &mut sim, &mut t, 240, r#"{"link":"silent"}"#);
        assert_eq!(
            silent.last(),
            Some(&RcInput::Lost),
            "RC_FS_TIMEOUT after silence"
        );
    }

    /// xorshift64: the same hostile bytes every run.
    fn noise(state: &mut u64, n: usize) -> Vec<u8> {
        (0..n)
            .map(|_| {
                *state ^= *state << 13;
                *state ^= *state >> 7;
                *state ^= *state << 17;
                (*state >> 24) as u8
            })
            .collect()
    }

    #[test]
    fn hostile_bytes_and_truncated_frames_on_the_ptys_are_counted_and_skipped_and_the_board_flies_on()
     {
        let (mut sim, plant) = rig();
        let mut t = 1.0;
        fly(&plant, &mut sim, &mut t, 4);
        let counters = |sim: &HwSim| {
            let board = sim.board.as_ref().unwrap();
            let Some(kestrel_linux_board::board::RcCounters::Sbus(c)) = board.rc_counters() else {
                panic!("an SBUS receiver")
            };
            (c, board.gps_counters().unwrap())
        };
        let (rc0, gps0) = counters(&sim);
        let mut seed = 0x9E37_79B9_7F4A_7C15;
        let (mut junk, mut frames_sent, mut fixes_sent) = (0u64, 0u64, 0u64);
        let mut readings = Vec::new();
        for i in 0..120u32 {
            // Between the receiver's frames: random bytes (no 0x0F: SBUS has no checksum, so a
            // random header and footer 24 bytes apart are a frame to any receiver, ArduPilot's
            // too), or the first 11 bytes of a frame cut off.
            let (_, pty) = sim.rc.as_mut().unwrap();
            let bytes: Vec<u8> = if i % 3 == 0 {
                let mut f = SbusState::all(1700).encode().to_vec();
                f.truncate(11);
                f
            } else {
                noise(&mut seed, 17)
                    .into_iter()
                    .filter(|b| *b != 0x0F)
                    .collect()
            };
            junk += bytes.len() as u64;
            pty.send(&bytes).unwrap();
            // On the GPS (this plant has none): noise every step, a NAV-PVT cut off after 40
            // bytes, and five steps later a whole one.
            let mut state = GnssState::fixed_at(-35.36, 149.16, 584.0);
            state.time_us = u64::from(i) * 1000;
            let pvt = sim.ubx.nav_pvt(&state);
            let gps = sim.gps.as_mut().unwrap();
            gps.send(&noise(&mut seed, 29)).unwrap();
            match i % 10 {
                0 => gps.send(&pvt[..40]).unwrap(),
                5 => {
                    gps.send(&pvt).unwrap();
                    fixes_sent += 1;
                }
                _ => {}
            }
            let before = sim.next_rc_us;
            readings.extend(fly(&plant, &mut sim, &mut t, 1));
            frames_sent += u64::from(sim.next_rc_us != before);
        }
        // Flying on: an IMU sample every step, the pilot never lost, the channels the
        // transmitter's (not the cut frame's 1700).
        assert!(readings.iter().all(|r| matches!(r, Reading::Sample(_))));
        let p = pilots(&readings);
        assert_eq!(p.len(), readings.len());
        for pilot in &p {
            let RcInput::Channels(ch) = pilot else {
                panic!("lost under noise: {p:?}")
            };
            assert!(
                ch[0].abs_diff(1500) <= 1 && ch[2].abs_diff(1000) <= 1,
                "{ch:?}"
            );
        }
        let (rc, gps) = counters(&sim);
        // Every real frame taken, every cut one refused, every other byte skipped.
        assert_eq!(rc.frames - rc0.frames, frames_sent, "{rc:?}");
        assert_eq!(rc.bad_frames - rc0.bad_frames, 40, "{rc:?}");
        assert_eq!(
            rc.skipped_bytes - rc0.skipped_bytes + rc.bad_frames - rc0.bad_frames,
            junk,
            "{rc:?}"
        );
        // The GPS: every cut frame a checksum error, and the fixes after it still arrive.
        assert_eq!(gps.checksum_errors - gps0.checksum_errors, 12, "{gps:?}");
        assert_eq!(gps.frames - gps0.frames, fixes_sent, "{gps:?}");
        let last = readings.iter().rev().find_map(|r| match r {
            Reading::Sample(s) => s.sensors.gps,
            _ => None,
        });
        assert_eq!(last.map(|g| g.time_of_week_ms), Some(115), "{last:?}");
    }

    #[test]
    fn every_byte_sent_is_in_the_slaves_queue_when_send_returns_so_each_read_gets_its_steps_bytes()
    {
        use kestrel_linux_board::board::{ByteSource, UartLine};
        let mut pty = Pty::open("rc (SBUS) /dev/ttyAMA0".into()).unwrap();
        let mut uart = TtyUart::open(&pty.path, UartLine::Sbus).unwrap();
        let mut got = Vec::new();
        for i in 0..500u16 {
            // Two writes in one step (as noise then a frame): the kernel moves each on its
            // own, and a read between the two moves would see only the first.
            let mut f = SbusState::all(i);
            f.failsafe = i % 2 == 0;
            let frame = f.encode();
            pty.send(&frame[..7]).unwrap();
            pty.send(&frame[7..]).unwrap();
            assert_eq!(pty.queued().unwrap(), 25, "step {i}");
            got.clear();
            uart.read_available(&mut got).unwrap();
            assert_eq!(got, frame, "step {i}");
        }
    }

    #[test]
    fn a_pty_nobody_reads_is_an_error_naming_it_not_a_hang() {
        let mut pty = Pty::open("rc (SBUS) /dev/ttyAMA0".into()).unwrap();
        let started = Instant::now();
        // More than the slave's 4 KiB input queue can hold.
        let err = pty.send(&[0x55; 8192]).unwrap_err().to_string();
        assert!(started.elapsed() < Duration::from_secs(3));
        let path = pty.path.display().to_string();
        assert!(
            err.starts_with(&format!("rc (SBUS) /dev/ttyAMA0 pty {path}: ")),
            "{err}"
        );
        assert!(err.contains("is the board reading it?"), "{err}");
    }
}
