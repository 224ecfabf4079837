//! MAV_CMD_PREFLIGHT_CALIBRATION for the IMU and barometer, as ArduCopter answers it
//! (GCS_MAVLINK::_handle_command_preflight_calibration, AP_InertialSensor, AP_AccelCal), and
//! the 6-position accelerometer calibration's ACCELCAL_VEHICLE_POS exchange that
//! QGroundControl and MAVProxy drive (docs/autopilot-mavlink.md, "Sensor calibration").
//!
//! The quick calibrations (gyro, barometer, level, simple accelerometer) read the last still
//! second of raw samples and answer at once; the 6-position one asks for each position (a
//! STATUSTEXT "Place vehicle … and press any key." and, every second, COMMAND_LONG
//! MAV_CMD_ACCELCAL_VEHICLE_POS to the GCS), samples it once the GCS confirms and the vehicle is
//! still, and fits. Results go through the parameter table's set path and one ParamsChanged
//! (the shell's crash-safe write), only on success: a cancel or a timeout leaves the old ones.

use super::frame::{Frame, Payload};
use super::{Event, Services, params};
use crate::Micros;
use crate::calibration::{self, Motion, StillDetector, accel, imu};
use crate::params::Id;
use crate::sensors::SensorInputs;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;
use nalgebra::Vector3;

/// ACCELCAL_VEHICLE_POS_SUCCESS / _FAILED, the GCS's cue that the calibration ended.
pub const POS_SUCCESS: u32 = AccelcalVehiclePos::ACCELCAL_VEHICLE_POS_SUCCESS as u32;
/// See [`POS_SUCCESS`].
pub const POS_FAILED: u32 = AccelcalVehiclePos::ACCELCAL_VEHICLE_POS_FAILED as u32;
/// How often a position (or the result) is asked again, s (AP_AccelCal's 1000 ms).
const REQUEST_EVERY_S: f64 = 1.0;
/// How long a position waits for the GCS's confirmation before the calibration fails, s (the
/// GCS gone or the user away).
pub const POSITION_TIMEOUT_S: f64 = 30.0;
/// How long a confirmed position may take to be still for a second, s.
pub const SAMPLE_TIMEOUT_S: f64 = 10.0;
/// How many times the result is sent after the end (AP_AccelCal sends it on every second; a
/// GCS that missed the first few still hears it).
const RESULT_REPORTS: u8 = 10;
/// The boot gyro calibration gives up after this long without a still second, s.
const BOOT_GYRO_GIVE_UP_S: f64 = 10.0;

/// Where a 6-position calibration is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Asking for `step`, since then; the last request at.
    Waiting {
        since: Micros,
        asked: Option<Micros>,
    },
    /// Confirmed at: sampling once still.
    Sampling { since: Micros },
}

/// A 6-position calibration in progress.
#[derive(Debug, Clone, PartialEq)]
struct SixPosition {
    /// The link of the GCS that started it: the requests go there.
    link: usize,
    /// The position asked for, 1..=6.
    step: u8,
    phase: Phase,
    /// Raw accelerometer means of the positions done.
    samples: Vec<Vector3<f64>>,
    /// The text prompts and the COMMAND_ACK confirmation (MAVProxy, old QGC) until the GCS
    /// answers with ACCELCAL_VEHICLE_POS (AP_AccelCal's `_use_gcs_snoop`).
    snoop: bool,
    /// A prompt was sent: a COMMAND_ACK now confirms the position.
    waiting_ack: bool,
}

/// The calibrations' state in the services.
#[derive(Debug, Clone, Default)]
pub struct State {
    still: StillDetector,
    baro_pa: Option<f64>,
    boot_gyro_done: bool,
    six: Option<SixPosition>,
    /// The last result to repeat: (link, position code, reports left, next at).
    result: Option<(usize, u32, u8, Micros)>,
}

/// Why a quick calibration cannot sample now, in ArduPilot's words where it has them.
fn motion_text(m: Motion) -> String {
    match m {
        Motion::Settling => "Calibration: sensors settling, try again".to_owned(),
        // AP_InertialSensor::_init_gyro's text when the gyro means do not converge.
        Motion::Gyro(diff) => format!(
            "gyro[0] did not converge: diff={:.3} dps (expected < {:.3})",
            diff.to_degrees(),
            calibration::GYRO_CONVERGE.to_degrees()
        ),
        Motion::Accel(d) => {
            format!("Calibration: vehicle moving (accel {d:.2} m/s/s), hold it still")
        }
    }
}

/// COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS to any GCS on the link (AP_AccelCal addresses it
/// to 0/0), built raw: param1 at 0, command at 28.
fn position_request(position: u32) -> Payload {
    let mut b = vec![0u8; COMMAND_LONG_DATA::ENCODED_LEN];
    b[0..4].copy_from_slice(&(position as f32).to_le_bytes());
    b[28..30].copy_from_slice(&(MavCmd::MAV_CMD_ACCELCAL_VEHICLE_POS as u16).to_le_bytes());
    Payload {
        msgid: COMMAND_LONG_DATA::ID,
        bytes: b,
    }
}

impl Services {
    /// Every step, before the core: the raw samples into the still-detector, the boot gyro
    /// calibration (INS_GYR_CAL), the 6-position calibration's requests, sampling and timeouts.
    pub(super) fn calibration_step(&mut self, now: Micros, sensors: &SensorInputs) {
        let cal = &mut self.calibration;
        cal.still.sample(now, sensors);
        if let Some(pa) = sensors.baro_pressure_pa.filter(|p| p.is_finite()) {
            if cal.baro_pa.is_none() {
                // The boot datum, as ArduPilot's barometer calibration at start-up (volatile:
                // set, not saved).
                let _ = self.vehicle.set_param("BARO1_GND_PRESS", pa);
            }
            self.calibration.baro_pa = Some(pa);
        }
        self.boot_gyro(now);
        self.six_position_step(now);
        if let Some((link, code, left, at)) = self.calibration.result
            && now >= at
        {
            self.links[link].queue(position_request(code));
            self.calibration.result = (left > 1).then(|| {
                (
                    link,
                    code,
                    left - 1,
                    Micros(now.0 + (REQUEST_EVERY_S * 1e6) as u64),
                )
            });
        }
    }

    /// INS_GYR_CAL 1: the first still second after boot sets the gyro offsets (AP_InertialSensor
    /// at start-up); armed first, or never still, the stored offsets stay.
    fn boot_gyro(&mut self, now: Micros) {
        if self.calibration.boot_gyro_done {
            return;
        }
        if self.vehicle.params().get(Id::InsGyrCal) == 0.0 || self.vehicle.is_armed() {
            self.calibration.boot_gyro_done = true;
            return;
        }
        match self.calibration.still.still() {
            Ok(w) => {
                self.calibration.boot_gyro_done = true;
                let g = imu::gyro_offsets(&w);
                // Measured again at every boot: held, not written (a file write per boot would
                // be noise); the next write of the file, or a `gyrocal`, keeps them.
                self.store_calibration(
                    &[
                        ("INS_GYROFFS_X", g.x),
                        ("INS_GYROFFS_Y", g.y),
                        ("INS_GYROFFS_Z", g.z),
                    ],
                    false,
                );
            }
            Err(m) if now.as_secs_f64() > BOOT_GYRO_GIVE_UP_S && m != Motion::Settling => {
                self.calibration.boot_gyro_done = true;
                self.say(MavSeverity::MAV_SEVERITY_WARNING, &motion_text(m));
            }
            Err(_) => {}
        }
    }

    /// Set calibration results together: each checked by the table first (none set if one is
    /// refused), then (`persist`) one write of the file. False if refused.
    fn store_calibration(&mut self, values: &[(&str, f64)], persist: bool) -> bool {
        let mut trial = self.vehicle.params().clone();
        for (name, v) in values {
            if let Err(e) = trial.set(name, *v) {
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Calibration refused: {e}"),
                );
                return false;
            }
        }
        for (name, v) in values {
            // Checked above on the same table: cannot fail.
            let _ = self.vehicle.set_param(name, *v);
            if let Some((i, _)) = crate::Params::lookup(name)
                && let Some(msg) = params::value(self.vehicle.params(), i)
            {
                self.broadcast(&msg);
            }
        }
        self.vehicle.imu_recalibrated();
        if persist {
            self.events.push(Event::ParamsChanged);
        }
        true
    }

    /// The 6-position exchange begins: position 1 asked of `link`.
    fn six_position_start(&mut self, now: Micros, link: usize) {
        self.calibration.six = Some(SixPosition {
            link,
            step: 1,
            phase: Phase::Waiting {
                since: now,
                asked: None,
            },
            samples: Vec::new(),
            snoop: true,
            waiting_ack: false,
        });
        self.calibration.result = None;
        self.six_position_step(now);
    }

    /// MAV_CMD_PREFLIGHT_CALIBRATION: param1 1 gyro, param3 1 barometer, param5 1 the
    /// 6-position accelerometer, 2 level (AHRS trim), 4 simple accelerometer; all zero cancels
    /// a 6-position calibration. Refused armed (TEMPORARILY_REJECTED, as ArduPilot) and while one
    /// runs; a quick one needs a still second (the 6-position one waits in each position).
    pub(super) fn preflight_calibration(
        &mut self,
        now: Micros,
        link: usize,
        p: [f32; 7],
    ) -> MavResult {
        use MavResult::*;
        if p.iter().all(|v| *v == 0.0) {
            return if self.calibration.six.is_some() {
                self.six_position_end(now, Err("Calibration cancelled"));
                MAV_RESULT_ACCEPTED
            } else {
                MAV_RESULT_DENIED
            };
        }
        let (gyro, baro, accel) = (p[0] == 1.0, p[2] == 1.0, p[4]);
        if !(gyro || baro || [1.0, 2.0, 4.0].contains(&accel)) {
            // Compass (param2, param6) and radio (param4) are not ours; the rest is not built.
            return MAV_RESULT_UNSUPPORTED;
        }
        if self.vehicle.is_armed() {
            self.say(
                MavSeverity::MAV_SEVERITY_INFO,
                "Disarm to allow calibration",
            );
            return MAV_RESULT_TEMPORARILY_REJECTED;
        }
        if self.calibration.six.is_some() {
            self.say(MavSeverity::MAV_SEVERITY_INFO, "Calibration in progress");
            return MAV_RESULT_TEMPORARILY_REJECTED;
        }
        if baro {
            return self.baro_calibration();
        }
        if accel == 1.0 && !gyro {
            // AP_AccelCal asks for each position and waits there for the vehicle to be still:
            // a hand that moves at the start is no reason to refuse.
            self.six_position_start(now, link);
            return MAV_RESULT_ACCEPTED;
        }
        let w = match self.calibration.still.still() {
            Ok(w) => w,
            Err(m) => {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, &motion_text(m));
                return MAV_RESULT_FAILED;
            }
        };
        let done = if gyro {
            let g = imu::gyro_offsets(&w);
            self.store_calibration(
                &[
                    ("INS_GYROFFS_X", g.x),
                    ("INS_GYROFFS_Y", g.y),
                    ("INS_GYROFFS_Z", g.z),
                ],
                true,
            )
        } else if accel == 2.0 {
            let cal = calibration::ImuCorrection::from_params(self.vehicle.params());
            match imu::level_trim(&w, &cal) {
                Ok((roll, pitch)) => {
                    let ok = self
                        .store_calibration(&[("AHRS_TRIM_X", roll), ("AHRS_TRIM_Y", pitch)], true);
                    if ok {
                        self.say_trim(roll, pitch);
                    }
                    ok
                }
                Err(e) => {
                    self.say(MavSeverity::MAV_SEVERITY_INFO, &e.to_string());
                    false
                }
            }
        } else if accel == 4.0 {
            match accel::simple(w.accel) {
                Ok(f) => self.store_accel(&f, (0.0, 0.0)),
                Err(e) => {
                    self.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("Calibration FAILED: {e}"),
                    );
                    false
                }
            }
        } else {
            self.six_position_start(now, link);
            true
        };
        if done {
            MAV_RESULT_ACCEPTED
        } else {
            MAV_RESULT_FAILED
        }
    }

    fn say_trim(&mut self, roll: f64, pitch: f64) {
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            &format!(
                "Trim OK: roll={:.2} pitch={:.2} yaw=0.00",
                roll.to_degrees(),
                pitch.to_degrees()
            ),
        );
    }

    fn store_accel(&mut self, f: &accel::AccelFit, trim: (f64, f64)) -> bool {
        self.store_calibration(
            &[
                ("INS_ACCOFFS_X", f.offset.x),
                ("INS_ACCOFFS_Y", f.offset.y),
                ("INS_ACCOFFS_Z", f.offset.z),
                ("INS_ACCSCAL_X", f.scale.x),
                ("INS_ACCSCAL_Y", f.scale.y),
                ("INS_ACCSCAL_Z", f.scale.z),
                ("AHRS_TRIM_X", trim.0),
                ("AHRS_TRIM_Y", trim.1),
            ],
            true,
        )
    }

    /// The barometer calibration (ArduCopter's `init_barometer`): the pressure here is the
    /// height datum, BARO1_GND_PRESS (volatile, as ArduPilot's: not written to the file).
    fn baro_calibration(&mut self) -> MavResult {
        let Some(pa) = self.calibration.baro_pa else {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Barometer calibration failed: no pressure",
            );
            return MavResult::MAV_RESULT_FAILED;
        };
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            "Updating barometer calibration",
        );
        let _ = self.vehicle.set_param("BARO1_GND_PRESS", pa);
        self.vehicle.reset_height_datum(pa);
        if let Some((i, _)) = crate::Params::lookup("BARO1_GND_PRESS")
            && let Some(msg) = params::value(self.vehicle.params(), i)
        {
            self.broadcast(&msg);
        }
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            "Barometer calibration complete",
        );
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS from the GCS: the position asked for is in place
    /// (ACCEPTED; any other FAILED, as AP_AccelCal::gcs_vehicle_position); _FAILED cancels.
    pub(super) fn accelcal_vehicle_pos(&mut self, now: Micros, position: f32) -> MavResult {
        let Some(six) = self.calibration.six.as_mut() else {
            return MavResult::MAV_RESULT_FAILED;
        };
        six.snoop = false;
        if f64::from(position) == f64::from(POS_FAILED) {
            self.six_position_end(now, Err("Calibration cancelled"));
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if matches!(six.phase, Phase::Waiting { .. }) && position == f32::from(six.step) {
            six.phase = Phase::Sampling { since: now };
            six.waiting_ack = false;
            self.calibration.still.restart();
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_FAILED
        }
    }

    /// A COMMAND_ACK from a GCS (read raw: MAVProxy's carries a position number, 1..6, as the
    /// command, which the dialect's MavCmd lacks): the older confirmation, taken when a prompt is
    /// out, the command ≤ 6 and the result 1 (AP_AccelCal::handle_command_ack).
    pub(super) fn calibration_command_ack(&mut self, now: Micros, f: &Frame) {
        let p = f.payload_padded(COMMAND_ACK_DATA::ENCODED_LEN);
        let command = u16::from_le_bytes([p[0], p[1]]);
        let result = p[2];
        let Some(six) = self.calibration.six.as_mut() else {
            return;
        };
        if !six.waiting_ack
            || command > 6
            || result != MavResult::MAV_RESULT_TEMPORARILY_REJECTED as u8
        {
            return;
        }
        if matches!(six.phase, Phase::Waiting { .. }) {
            six.waiting_ack = false;
            six.phase = Phase::Sampling { since: now };
            self.calibration.still.restart();
        }
    }

    fn six_position_step(&mut self, now: Micros) {
        let Some(six) = self.calibration.six.as_mut() else {
            return;
        };
        if self.vehicle.is_armed() {
            self.six_position_end(now, Err("Calibration FAILED"));
            return;
        }
        match six.phase {
            Phase::Waiting { since, asked } => {
                if now.secs_since(since) > POSITION_TIMEOUT_S {
                    self.six_position_end(now, Err("Calibration FAILED"));
                    return;
                }
                if asked.is_none_or(|a| now.secs_since(a) >= REQUEST_EVERY_S) {
                    let (link, step) = (six.link, six.step);
                    let first = asked.is_none();
                    six.phase = Phase::Waiting {
                        since,
                        asked: Some(now),
                    };
                    if first && six.snoop {
                        six.waiting_ack = true;
                        let place = accel::POSITIONS[usize::from(step - 1)];
                        self.say(
                            MavSeverity::MAV_SEVERITY_CRITICAL,
                            &format!("Place vehicle {place} and press any key."),
                        );
                    }
                    self.links[link].queue(position_request(u32::from(step)));
                }
            }
            Phase::Sampling { since } => match self.calibration.still.still() {
                Ok(w) if w.since >= since => {
                    let six = self.calibration.six.as_mut().expect("running");
                    six.samples.push(w.accel);
                    if six.samples.len() == accel::POSITIONS.len() {
                        self.six_position_fit(now);
                    } else {
                        six.step += 1;
                        six.phase = Phase::Waiting {
                            since: now,
                            asked: None,
                        };
                        self.six_position_step(now);
                    }
                }
                _ if now.secs_since(since) > SAMPLE_TIMEOUT_S => {
                    self.six_position_end(now, Err("Calibration FAILED"));
                }
                _ => {}
            },
        }
    }

    fn six_position_fit(&mut self, now: Micros) {
        let samples = self
            .calibration
            .six
            .as_ref()
            .map(|s| s.samples.clone())
            .unwrap_or_default();
        let fitted = accel::fit(&samples);
        let f = match fitted {
            Ok(f) => f,
            Err(e) => {
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Accel fit: {e}"),
                );
                self.six_position_end(now, Err("Calibration FAILED"));
                return;
            }
        };
        // The level position's corrected reading is the board's tilt (AP_InertialSensor's
        // `_acal_save_calibrations` sets the trim from it); past 10° the trim stays 0.
        let level = (samples[0] - f.offset).component_mul(&f.scale);
        let trim = imu::trim_of(level).unwrap_or((0.0, 0.0));
        if self.store_accel(&f, trim) {
            self.say_trim(trim.0, trim.1);
            self.six_position_end(now, Ok(()));
        } else {
            self.six_position_end(now, Err("Calibration FAILED"));
        }
    }

    /// The end of a 6-position calibration: its text (CRITICAL, as AP_AccelCal's) and the
    /// result to the GCS; a cancel sends no result (AP_AccelCal::cancel).
    fn six_position_end(&mut self, now: Micros, outcome: Result<(), &str>) {
        let Some(six) = self.calibration.six.take() else {
            return;
        };
        let (text, code) = match outcome {
            Ok(()) => ("Calibration successful", Some(POS_SUCCESS)),
            Err(t) if t == "Calibration cancelled" => (t, None),
            Err(t) => (t, Some(POS_FAILED)),
        };
        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, text);
        self.calibration.result = code.map(|c| (six.link, c, RESULT_REPORTS, now));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_position_request_is_a_command_long_for_any_gcs() {
        let p = position_request(3);
        assert_eq!(p.msgid, COMMAND_LONG_DATA::ID);
        assert_eq!(f32::from_le_bytes(p.bytes[0..4].try_into().unwrap()), 3.0);
        assert_eq!(u16::from_le_bytes([p.bytes[28], p.bytes[29]]), 42429);
        assert_eq!((p.bytes[30], p.bytes[31]), (0, 0));
    }
}
