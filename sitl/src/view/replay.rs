//! Recorded runs as frames for the page: a scenario CSV (`sitl scenario --csv`), the
//! trajectory a scenario just flew, a `.tlog` or an on-board DataFlash `.bin`. Frames are thinned to one per [`REPLAY_PERIOD_S`]; the
//! page plays them itself (play, pause, speed, seek).

use std::path::{Path, PathBuf};

use autopilot_core::Mode;
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavComponent, MavMessage, MavType,
};

use super::schema::{Estimate, Frame, Truth};
use super::state::Telemetry;
use crate::binlog;
use crate::calibrate::table::{Table, TableError};
use crate::scenario::trajectory::Sample;

/// Time between two replay frames, s (50 per second, the live rate).
pub const REPLAY_PERIOD_S: f64 = 0.02;

/// Why a file cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Unreadable.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not a format the view reads.
    #[error(
        "{file}: not a run the view reads: a scenario CSV (a header starting `t_s,`, from `sitl \
         scenario --csv`), a telemetry log (`.tlog`) or an on-board DataFlash log{}",
        .hint
    )]
    UnknownFormat {
        /// The file.
        file: PathBuf,
        /// What else it may be.
        hint: String,
    },
    /// A CSV line that is not what the header says (cut short, not numbers).
    #[error(transparent)]
    Csv(#[from] TableError),
    /// A `.tlog` record that is not a frame (names its byte offset).
    #[error("{file}: record at byte {offset}: {reason}")]
    Record {
        /// The file.
        file: PathBuf,
        /// Byte offset of the record.
        offset: usize,
        /// What is wrong.
        reason: String,
    },
    /// A `.bin` that is not a DataFlash log, or a record without a field it needs.
    #[error(transparent)]
    Bin(#[from] crate::binlog::BinError),
    /// Nothing to show.
    #[error("{file}: no samples to replay")]
    Empty {
        /// The file.
        file: PathBuf,
    },
}

/// The scenario CSV's columns the replay reads, in this order.
const CSV_COLUMNS: [&str; 24] = [
    "t_s",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "roll_est_deg",
    "pitch_est_deg",
    "yaw_est_deg",
    "roll_target_deg",
    "pitch_target_deg",
    "yaw_target_deg",
    "pwm1_us",
    "pwm2_us",
    "pwm3_us",
    "pwm4_us",
    "north_m",
    "east_m",
    "altitude_m",
    "vn_m_s",
    "ve_m_s",
    "vd_m_s",
    "mode",
    "armed",
    "altitude_est_m",
    "altitude_target_m",
];

/// Reads a replay file: a DataFlash log by its content, a `.tlog` by its name, a scenario CSV
/// by its header.
pub fn read(path: &Path) -> Result<Vec<Frame>, ReplayError> {
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
        file: path.to_owned(),
        source,
    })?;
    let unknown = |hint: &str| ReplayError::UnknownFormat {
        file: path.to_owned(),
        hint: hint.to_owned(),
    };
    let ext = |e: &str| path.extension().is_some_and(|x| x.eq_ignore_ascii_case(e));
    let frames = if binlog::is_dataflash(&bytes) || ext("bin") {
        parse_bin(&bytes, path)?
    } else if ext("tlog") {
        parse_tlog(&bytes, path)?
    } else {
        let text = std::str::from_utf8(&bytes).map_err(|_| unknown(" (it is not text)"))?;
        if !text.trim_start().starts_with("t_s,") {
            return Err(unknown(""));
        }
        parse_csv(text, path)?
    };
    if frames.is_empty() {
        return Err(ReplayError::Empty {
            file: path.to_owned(),
        });
    }
    Ok(frames)
}

/// Parses a scenario CSV; `file` names it in errors (a cut-off line names its line).
pub fn parse_csv(text: &str, file: &Path) -> Result<Vec<Frame>, ReplayError> {
    let table = Table::parse(text, file, &CSV_COLUMNS)?;
    table.require_increasing(0, "t_s")?;
    let samples = table.rows.iter().map(|(_, r)| sample_of_row(r));
    Ok(thin(samples))
}

/// A trajectory sample from a row of [`CSV_COLUMNS`].
fn sample_of_row(r: &[f64]) -> Sample {
    Sample {
        t: r[0],
        attitude_deg: [r[1], r[2], r[3]],
        estimate_deg: [r[4], r[5], r[6]],
        target_deg: [r[7], r[8], r[9]],
        pwm_us: [r[10], r[11], r[12], r[13]],
        position_ned_m: [r[14], r[15], -r[16]],
        altitude_m: r[16],
        velocity_ned_m_s: [r[17], r[18], r[19]],
        mode: r[20] as u32,
        armed: r[21] != 0.0,
        altitude_est_m: r[22],
        altitude_target_m: r[23],
        ..Sample::default()
    }
}

/// The frames of a flown trajectory, one per [`REPLAY_PERIOD_S`].
pub fn from_samples(samples: &[Sample]) -> Vec<Frame> {
    thin(samples.iter().copied())
}

fn thin(samples: impl Iterator<Item = Sample>) -> Vec<Frame> {
    let mut frames: Vec<Frame> = Vec::new();
    for s in samples {
        if frames
            .last()
            .is_none_or(|f| s.t >= f.t_s + REPLAY_PERIOD_S - 1e-9)
        {
            frames.push(frame_of(&s));
        }
    }
    frames
}

/// The frame a sample shows (vehicle 0; the scenario records no rotor speeds, wind or
/// battery).
fn frame_of(s: &Sample) -> Frame {
    // The position's down from the true altitude, as the scenario records no down column.
    let position = [s.position_ned_m[0], s.position_ned_m[1], -s.altitude_m];
    let est_position = [s.position_est_m[0], s.position_est_m[1], -s.altitude_est_m];
    Frame {
        vehicle: 0,
        t_s: s.t,
        truth: Truth {
            position_ned_m: position,
            velocity_ned_m_s: s.velocity_ned_m_s,
            attitude_deg: s.attitude_deg,
        },
        estimate: Some(Estimate {
            attitude_deg: s.estimate_deg,
            position_ned_m: est_position
                .iter()
                .all(|v| v.is_finite())
                .then_some(est_position),
        }),
        target_attitude_deg: Some(s.target_deg),
        rotor_rad_s: None,
        pwm_us: s.pwm_us,
        mode: Mode::try_from(s.mode).ok().map(|m| m.name().to_owned()),
        armed: s.armed,
        wind_ned_m_s: None,
        battery_v: None,
        battery_pct: None,
        plan_revision: 0,
    }
}

/// Frames from a vehicle's own log (`.tlog`, `.bin`): what the vehicle believed, drawn as the
/// vehicle (`truth` holds its estimate; `estimate` is null), one frame per
/// [`REPLAY_PERIOD_S`] of its attitude records; the other records set what follows them.
#[derive(Default)]
struct LogFrames {
    frames: Vec<Frame>,
    now: Frame,
}

impl LogFrames {
    fn attitude(&mut self, t_s: f64, attitude_deg: [f64; 3]) {
        self.now.t_s = t_s;
        self.now.truth.attitude_deg = attitude_deg;
        if self
            .frames
            .last()
            .is_none_or(|f| t_s >= f.t_s + REPLAY_PERIOD_S - 1e-9)
        {
            self.frames.push(self.now.clone());
        }
    }
}

/// Whether a HEARTBEAT is a vehicle's (pymavlink's rule): not a ground station's, a gimbal's,
/// an ADS-B receiver's or a companion computer's, nor one that names no autopilot.
fn is_vehicle(h: &HEARTBEAT_DATA, compid: u8) -> bool {
    let other = [
        MavType::MAV_TYPE_GCS,
        MavType::MAV_TYPE_GIMBAL,
        MavType::MAV_TYPE_ADSB,
        MavType::MAV_TYPE_ONBOARD_CONTROLLER,
    ];
    compid != MavComponent::MAV_COMP_ID_GIMBAL as u8
        && !other.contains(&h.mavtype)
        && h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
}

/// Parses a telemetry log: ATTITUDE (on its `time_boot_ms`), ATTITUDE_TARGET,
/// LOCAL_POSITION_NED, SERVO_OUTPUT_RAW, HEARTBEAT and SYS_STATUS of the vehicle, the sender
/// of the log's first vehicle HEARTBEAT; what others sent (a ground station's or companion's
/// HEARTBEAT would show their mode 0, STABILIZE, disarmed) and what came before it are skipped.
pub fn parse_tlog(bytes: &[u8], file: &Path) -> Result<Vec<Frame>, ReplayError> {
    let mut log = LogFrames::default();
    let mut telemetry = Telemetry::default();
    let mut vehicle = None;
    crate::tlog::for_each_from(bytes, |from, msg| {
        if let MavMessage::HEARTBEAT(h) = &msg
            && vehicle.is_none()
            && is_vehicle(h, from.1)
        {
            vehicle = Some(from);
        }
        if vehicle != Some(from) {
            return;
        }
        match &msg {
            MavMessage::ATTITUDE(a) => {
                let deg = [a.roll, a.pitch, a.yaw].map(|r| f64::from(r).to_degrees());
                log.attitude(f64::from(a.time_boot_ms) / 1e3, deg);
            }
            MavMessage::SERVO_OUTPUT_RAW(s) => {
                log.now.pwm_us =
                    [s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw].map(f64::from);
            }
            MavMessage::SYS_STATUS(s) => {
                log.now.battery_v =
                    (s.voltage_battery != u16::MAX).then(|| f64::from(s.voltage_battery) / 1e3);
                log.now.battery_pct =
                    (s.battery_remaining >= 0).then(|| f64::from(s.battery_remaining));
            }
            _ => {}
        }
        super::mavlink::apply(&mut telemetry, &msg);
        log.now.mode.clone_from(&telemetry.mode);
        log.now.armed = telemetry.armed;
        log.now.target_attitude_deg = telemetry.target_attitude_deg;
        if let MavMessage::LOCAL_POSITION_NED(p) = &msg {
            log.now.truth.position_ned_m = [p.x, p.y, p.z].map(f64::from);
            log.now.truth.velocity_ned_m_s = [p.vx, p.vy, p.vz].map(f64::from);
        }
    })
    .map_err(|e| ReplayError::Record {
        file: file.to_owned(),
        offset: e.offset,
        reason: e.reason,
    })?;
    Ok(log.frames)
}

/// Parses an on-board DataFlash log: ATT (attitude and its targets, on `TimeUS`), RCOU, the
/// filter's XKFK or XKF1 (position, velocity), MODE, BAT and the arming events (EV 10, 11).
pub fn parse_bin(bytes: &[u8], file: &Path) -> Result<Vec<Frame>, ReplayError> {
    let mut log = LogFrames::default();
    let get = |r: &kestrel_dataflash::Record, labels: &[&str]| -> Result<Vec<f64>, String> {
        labels.iter().map(|l| binlog::field(r, l)).collect()
    };
    let warnings = binlog::for_each(bytes, file, |r| {
        match r.name() {
            "ATT" => {
                let v = get(
                    r,
                    &["DesRoll", "Roll", "DesPitch", "Pitch", "DesYaw", "Yaw"],
                )?;
                log.now.target_attitude_deg = Some([v[0], v[2], v[4]]);
                log.attitude(binlog::time_s(r)?, [v[1], v[3], v[5]]);
            }
            "RCOU" => {
                let v = get(r, &["C1", "C2", "C3", "C4"])?;
                log.now.pwm_us = [v[0], v[1], v[2], v[3]];
            }
            "XKFK" | "XKF1" => {
                let v = get(r, &["PN", "PE", "PD", "VN", "VE", "VD"])?;
                log.now.truth.position_ned_m = [v[0], v[1], v[2]];
                log.now.truth.velocity_ned_m_s = [v[3], v[4], v[5]];
            }
            "MODE" => {
                let n = binlog::field(r, "ModeNum")?;
                log.now.mode = Some(
                    Mode::try_from(n as u32)
                        .map_or_else(|_| format!("mode {n}"), |m| m.name().into()),
                );
            }
            "BAT" => log.now.battery_v = Some(binlog::field(r, "Volt")?),
            "EV" => match binlog::field(r, "Id")? as u32 {
                10 => log.now.armed = true,
                11 => log.now.armed = false,
                _ => {}
            },
            _ => {}
        }
        Ok(())
    })?;
    for w in warnings {
        tracing::warn!("{w}");
    }
    Ok(log.frames)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::trajectory::Trajectory;

    fn csv(n: usize) -> String {
        let samples = (0..n)
            .map(|i| Sample {
                t: i as f64 * 0.0025,
                attitude_deg: [i as f64 * 0.01, 0.0, 0.0],
                mode: 0,
                armed: true,
                ..Sample::default()
            })
            .collect();
        Trajectory { samples }.to_csv()
    }

    #[test]
    fn a_scenario_csv_reads_back_thinned_to_fifty_frames_a_second() {
        let frames = parse_csv(&csv(4001), Path::new("run.csv")).unwrap();
        assert_eq!(frames.len(), 501, "10 s at 50 per second, both ends");
        assert_eq!(frames[1].t_s, 0.02);
        assert!((frames[1].truth.attitude_deg[0] - 0.08).abs() < 1e-12);
        assert_eq!(frames[0].mode.as_deref(), Some("STABILIZE"));
        assert!(frames[0].armed);
    }

    /// One `.tlog` record of `msg` from `(sysid, compid)`, stamped `k` µs.
    fn record(out: &mut Vec<u8>, k: u32, (sysid, compid): (u8, u8), msg: &MavMessage) {
        use autopilot_core::mav::frame::{Payload, Sender, encode};
        out.extend_from_slice(&u64::from(k).to_be_bytes());
        let from = Sender {
            sysid,
            compid,
            seq: k as u8,
        };
        out.extend(encode(&Payload::from(msg), from, None));
    }

    fn attitude(time_boot_ms: u32, roll_deg: f32) -> MavMessage {
        MavMessage::ATTITUDE(mavlink::dialects::ardupilotmega::ATTITUDE_DATA {
            time_boot_ms,
            roll: roll_deg.to_radians(),
            ..Default::default()
        })
    }

    fn tlog() -> Vec<u8> {
        use mavlink::dialects::ardupilotmega::{MavModeFlag, SERVO_OUTPUT_RAW_DATA};
        let mut out = Vec::new();
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 20,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            ..Default::default()
        });
        record(&mut out, 0, (1, 1), &heartbeat);
        for k in 0..100 {
            let servo = MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                servo1_raw: 1500,
                ..Default::default()
            });
            record(&mut out, 2 * k + 1, (1, 1), &servo);
            record(&mut out, 2 * k + 2, (1, 1), &attitude(10 * k, 10.0));
        }
        out
    }

    #[test]
    fn a_tlog_replays_only_the_vehicle_not_the_other_peers_of_its_link() {
        // A companion's and a ground station's HEARTBEAT (MAVProxy logs what its clients send),
        // then another vehicle's ATTITUDE, then the vehicle's.
        let mut log = tlog();
        for (from, mavtype) in [
            ((255, 191), MavType::MAV_TYPE_ONBOARD_CONTROLLER),
            ((255, 190), MavType::MAV_TYPE_GCS),
        ] {
            let h = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavtype,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                ..Default::default()
            });
            record(&mut log, 300, from, &h);
        }
        record(&mut log, 301, (2, 1), &attitude(2_000, -30.0));
        record(&mut log, 302, (1, 1), &attitude(1_000, 10.0));
        let frames = parse_tlog(&log, Path::new("f.tlog")).unwrap();
        let f = frames.last().unwrap();
        assert_eq!(
            (frames.len(), f.t_s),
            (51, 1.0),
            "vehicle 2's ATTITUDE skipped"
        );
        assert_eq!((f.mode.as_deref(), f.armed), (Some("GUIDED_NOGPS"), true));
        assert!((f.truth.attitude_deg[0] - 10.0).abs() < 1e-4);
    }

    #[test]
    fn a_tlog_replays_the_vehicles_attitude_mode_and_motors() {
        let frames = parse_tlog(&tlog(), Path::new("f.tlog")).unwrap();
        assert_eq!(frames.len(), 50, "1 s of ATTITUDE at 100 Hz, 50 frames");
        let f = &frames[10];
        assert!((f.truth.attitude_deg[0] - 10.0).abs() < 1e-4);
        assert_eq!((f.mode.as_deref(), f.armed), (Some("GUIDED_NOGPS"), true));
        assert_eq!(f.pwm_us[0], 1500.0);
        let cut = tlog();
        let e = parse_tlog(&cut[..cut.len() - 5], Path::new("f.tlog"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.tlog: record at byte "), "{e}");
        assert!(e.ends_with("truncated frame"), "{e}");
    }

    #[test]
    fn a_truncated_csv_names_its_last_line() {
        let text = csv(10);
        let cut = &text[..text.len() - 30];
        let e = parse_csv(cut, Path::new("run.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("run.csv:11: "), "{e}");
        assert!(e.contains("fields, the header has"), "{e}");
    }
}
