//! The on-board flight log's content: a sans-I/O recorder that, every step, turns what the
//! vehicle did into whole ArduPilot DataFlash records ([`kestrel_dataflash`]). The shell
//! (`autopilot/`) writes them to files; this module decides what goes in and when a file
//! starts and stops.

pub mod formats;

/// What one step hands the on-board log writer (the shell).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LogOutput {
    /// Open a new log file before writing `bytes` (`bytes` then begins with the file's header:
    /// FMT/UNIT/MULT/FMTU, then PARM of every parameter, then the records).
    pub start: Option<LogStart>,
    /// Whole DataFlash records, in order.
    pub bytes: Vec<u8>,
    /// Close the file after writing `bytes` (disarmed with LOG_FILE_DSRMROT, logging turned off).
    pub stop: bool,
}

/// How the new file is to be kept (from the parameters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogStart {
    /// LOG_MAX_FILES: file numbers run 1..=max_files, then from 1 again.
    pub max_files: u32,
    /// LOG_FILE_MB_FREE in bytes: old logs are removed to keep this much free; if even then
    /// it is not, logging stops (with a STATUSTEXT).
    pub free_floor_bytes: u64,
}

mod records;

use crate::loop_stats::LoopWindow;
use crate::mav::Services;
use crate::params::{Id, Params};
use crate::{Micros, Mode, MotorOutputs};
use kestrel_dataflash::{Field, Writer, write};

/// ArduCopter's LOG_BITMASK bits the recorder reads.
pub mod bits {
    /// ATT, RATE (and PID*) at the loop rate.
    pub const ATTITUDE_FAST: u32 = 1 << 0;
    /// ATT, RATE (and PID*) at 10 Hz.
    pub const ATTITUDE_MED: u32 = 1 << 1;
    /// GPS per epoch.
    pub const GPS: u32 = 1 << 2;
    /// PM per loop-statistics window.
    pub const PM: u32 = 1 << 3;
    /// CTUN (and PIDA) at 10 Hz.
    pub const CTUN: u32 = 1 << 4;
    /// RCIN at 10 Hz.
    pub const RCIN: u32 = 1 << 6;
    /// IMU at 25 Hz, BARO at 10 Hz.
    pub const IMU: u32 = 1 << 7;
    /// CMD: the mission at file start and on every change.
    pub const CMD: u32 = 1 << 8;
    /// BAT at 10 Hz.
    pub const CURRENT: u32 = 1 << 9;
    /// RCOU at 10 Hz, at the loop rate with ATTITUDE_FAST.
    pub const RCOUT: u32 = 1 << 10;
    /// PIDR, PIDP, PIDY with the attitude records.
    pub const PID: u32 = 1 << 12;
    /// MAG at 10 Hz.
    pub const COMPASS: u32 = 1 << 13;
    /// IMU at the loop rate.
    pub const IMU_FAST: u32 = 1 << 18;
}

/// ArduPilot's LogEvent ids the recorder writes.
pub mod event {
    /// LogEvent::ARMED.
    pub const ARMED: u8 = 10;
    /// LogEvent::DISARMED.
    pub const DISARMED: u8 = 11;
    /// LogEvent::LAND_COMPLETE.
    pub const LAND_COMPLETE: u8 = 18;
    /// LogEvent::NOT_LANDED.
    pub const NOT_LANDED: u8 = 28;
}

/// ArduPilot's LogErrorSubsystem numbers and codes the recorder writes.
pub mod error {
    /// LogErrorSubsystem::FAILSAFE_RADIO.
    pub const FAILSAFE_RADIO: u8 = 5;
    /// LogErrorSubsystem::FAILSAFE_BATT.
    pub const FAILSAFE_BATT: u8 = 6;
    /// LogErrorSubsystem::FAILSAFE_GCS.
    pub const FAILSAFE_GCS: u8 = 8;
    /// LogErrorCode::FAILSAFE_RESOLVED.
    pub const RESOLVED: u8 = 0;
    /// LogErrorCode::FAILSAFE_OCCURRED.
    pub const OCCURRED: u8 = 1;
}

/// How long records go on after disarming, µs (ArduPilot's HAL_LOGGER_ARM_PERSIST, 15 s);
/// LOG_FILE_DSRMROT closes the file when it ends.
pub const ARM_PERSIST_US: u64 = 15_000_000;
/// ATTITUDE_MED, CTUN, RCIN, RCOU, BARO, MAG, BAT, POS: one record per 100 ms of vehicle time.
pub const MED_PERIOD_US: u64 = 100_000;
/// IMU without IMU_FAST: one record per 40 ms (ArduCopter's 25 Hz logging loop).
pub const IMU_PERIOD_US: u64 = 40_000;

/// What the parameters say about logging.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Settings {
    bitmask: u32,
    log_disarmed: bool,
    disarm_rotate: bool,
    enabled: bool,
    start: LogStart,
}

impl Settings {
    fn of(p: &Params) -> Settings {
        Settings {
            bitmask: p.get(Id::LogBitmask) as u32,
            log_disarmed: p.get(Id::LogDisarmed) != 0.0,
            disarm_rotate: p.get(Id::LogFileDsrmrot) != 0.0,
            enabled: p.get(Id::LogBackendType) != 0.0,
            start: LogStart {
                max_files: p.get(Id::LogMaxFiles) as u32,
                free_floor_bytes: p.get(Id::LogFileMbFree) as u64 * 1024 * 1024,
            },
        }
    }

    fn on(&self, bit: u32) -> bool {
        self.bitmask & bit != 0
    }
}

/// The recorder: stepped with vehicle time after each control step, it appends the step's
/// records and says when a file starts and stops. No clock, no I/O; the same steps give the
/// same bytes.
#[derive(Debug, Clone)]
pub struct FlightLog {
    writer: Writer,
    settings: Settings,
    /// A file is open.
    open: bool,
    armed: bool,
    landed: bool,
    disarmed_at: Option<Micros>,
    mode: Option<Mode>,
    /// Parameter values as last logged.
    params: Vec<f64>,
    /// Last 10 Hz and 25 Hz slot written, and the GPS epoch.
    med_slot: Option<u64>,
    imu_slot: Option<u64>,
    gps_epoch: Option<u32>,
    failsafes: [bool; 3],
    mission_len: Option<usize>,
    /// Bytes of the last step, to size the next step's buffer at once.
    last_len: usize,
}

impl FlightLog {
    /// A recorder for a vehicle with these parameters.
    pub fn new(params: &Params) -> FlightLog {
        FlightLog {
            writer: Writer::new(formats::all()).expect("the format table is checked by a test"),
            settings: Settings::of(params),
            open: false,
            armed: false,
            landed: true,
            disarmed_at: None,
            mode: None,
            params: (0..params.len())
                .filter_map(|i| params.by_index(i).map(|(_, v)| v))
                .collect(),
            med_slot: None,
            imu_slot: None,
            gps_epoch: None,
            failsafes: [false; 3],
            mission_len: None,
            last_len: 0,
        }
    }

    /// A file is open.
    pub fn is_open(&self) -> bool {
        self.open
    }

    /// One step at `now`, after the services stepped and polled: `outputs` are what went to
    /// the motors, `window` the loop window that closed (PM).
    pub fn step(
        &mut self,
        now: Micros,
        services: &mut Services,
        outputs: &MotorOutputs,
        window: Option<&LoopWindow>,
    ) -> LogOutput {
        let texts = services.take_log_texts();
        let mut out = LogOutput {
            bytes: Vec::with_capacity(self.last_len),
            ..LogOutput::default()
        };
        self.settings = Settings::of(services.vehicle().params());
        let armed = services.vehicle().is_armed();
        self.track_arming(now, armed);
        if !self.settings.enabled {
            out.stop = std::mem::replace(&mut self.open, false);
            self.armed = armed;
            return out;
        }
        if !self.wanted(now, armed) {
            // LOG_FILE_DSRMROT: the file closes once the persist time after disarming is over.
            if self.open && self.settings.disarm_rotate {
                out.stop = true;
                self.open = false;
            }
            self.armed = armed;
            return out;
        }
        let mut rec = records::Recorder {
            buf: &mut out.bytes,
            now,
            services,
            settings: self.settings,
        };
        if !self.open {
            self.open = true;
            out.start = Some(self.settings.start);
            self.writer.header(now.0, rec.buf);
            rec.all_params();
            self.params = (0..rec.services.vehicle().params().len())
                .filter_map(|i| rec.services.vehicle().params().by_index(i).map(|(_, v)| v))
                .collect();
            self.mode = None;
            self.mission_len = None;
        }
        self.events(&mut rec, armed, &texts);
        self.periodic(&mut rec, outputs, window);
        self.armed = armed;
        self.last_len = self.last_len.max(out.bytes.len());
        out
    }

    fn track_arming(&mut self, now: Micros, armed: bool) {
        if self.armed && !armed {
            self.disarmed_at = Some(now);
        } else if armed {
            self.disarmed_at = None;
        }
    }

    /// Records go out: armed, or LOG_DISARMED, or within the persist time after disarming.
    fn wanted(&self, now: Micros, armed: bool) -> bool {
        armed
            || self.settings.log_disarmed
            || self
                .disarmed_at
                .is_some_and(|t| now.0.saturating_sub(t.0) < ARM_PERSIST_US)
    }

    fn events(&mut self, rec: &mut records::Recorder, armed: bool, texts: &[String]) {
        let v = rec.services.vehicle();
        let (mode, landed) = (v.mode(), v.is_landed());
        if armed != self.armed {
            rec.event(if armed { event::ARMED } else { event::DISARMED });
        }
        if self.mode != Some(mode) {
            rec.mode(mode, rec.services.mode_reason());
            self.mode = Some(mode);
        }
        if armed && landed != self.landed {
            rec.event(if landed {
                event::LAND_COMPLETE
            } else {
                event::NOT_LANDED
            });
        }
        self.landed = landed;
        for t in texts {
            rec.message(t);
        }
        self.failsafe_errors(rec);
        self.changed_params(rec);
        if rec.settings.on(bits::CMD) {
            let n = rec.services.mission_items().len();
            if self.mission_len != Some(n) {
                rec.mission();
                self.mission_len = Some(n);
            }
        }
    }

    fn failsafe_errors(&mut self, rec: &mut records::Recorder) {
        let s = rec.services;
        let now = [
            s.radio_failsafe(),
            s.battery_reading()
                .is_some_and(|r| r.level != crate::mav::battery::Level::None),
            s.failsafe().gcs_lost,
        ];
        let subsystems = [
            error::FAILSAFE_RADIO,
            error::FAILSAFE_BATT,
            error::FAILSAFE_GCS,
        ];
        for k in 0..3 {
            if now[k] != self.failsafes[k] {
                let code = if now[k] {
                    error::OCCURRED
                } else {
                    error::RESOLVED
                };
                rec.error(subsystems[k], code);
            }
        }
        self.failsafes = now;
    }

    /// PARM of every parameter whose value changed since it was last logged.
    fn changed_params(&mut self, rec: &mut records::Recorder) {
        let p = rec.services.vehicle().params();
        for (i, seen) in self.params.iter_mut().enumerate() {
            if let Some((def, v)) = p.by_index(i)
                && v.to_bits() != seen.to_bits()
            {
                *seen = v;
                rec.param(def.name, v, def.default);
            }
        }
    }

    fn periodic(
        &mut self,
        rec: &mut records::Recorder,
        outputs: &MotorOutputs,
        window: Option<&LoopWindow>,
    ) {
        let s = rec.settings;
        let med_slot = rec.now.0 / MED_PERIOD_US;
        let med = self.med_slot != Some(med_slot);
        self.med_slot = Some(med_slot);
        let imu_slot = rec.now.0 / IMU_PERIOD_US;
        let imu25 = self.imu_slot != Some(imu_slot);
        self.imu_slot = Some(imu_slot);
        let attitude = s.on(bits::ATTITUDE_FAST) || (med && s.on(bits::ATTITUDE_MED));
        if attitude {
            rec.attitude(outputs);
            if s.on(bits::PID) {
                rec.pids();
            }
        }
        // RCOU goes with the attitude at the loop rate (ArduCopter logs it at 10 Hz): the
        // paper's validation replays the loop's own PWM against the logged attitude.
        if s.on(bits::RCOUT) && (med || s.on(bits::ATTITUDE_FAST)) {
            rec.rcou(outputs);
        }
        if s.on(bits::IMU_FAST) || (imu25 && s.on(bits::IMU)) {
            rec.imu();
        }
        if med {
            rec.position();
            rec.medium(&s);
        }
        if s.on(bits::GPS)
            && let Some(g) = rec.services.sensors().gps
            && self.gps_epoch != Some(g.time_of_week_ms)
        {
            self.gps_epoch = Some(g.time_of_week_ms);
            rec.gps(&g);
        }
        if let Some(w) = window.filter(|_| s.on(bits::PM)) {
            rec.pm(w);
        }
    }
}

/// A record into `buf`; the formats are checked once by a test and the fields are built per
/// call from the table, so a mismatch is a bug caught by the tests.
fn put(buf: &mut Vec<u8>, f: &kestrel_dataflash::Format, fields: &[Field]) {
    let r = write::record(buf, f, fields);
    debug_assert!(r.is_ok(), "{}: {r:?}", f.name);
}
