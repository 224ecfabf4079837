//! The compass calibration over MAVLink, as ArduPilot's AP_Compass_Calibration drives
//! [`crate::calibration::compass::Calibrator`]: MAV_CMD_DO_START_MAG_CAL (param1 compass mask,
//! 0 all; param2 retry; param3 autosave; param4 delay, s; param5 autoreboot), refused while
//! armed; MAV_CMD_DO_ACCEPT_MAG_CAL and MAV_CMD_DO_CANCEL_MAG_CAL (param1 mask); MAG_CAL_PROGRESS
//! while it runs and MAG_CAL_REPORT once it has a result, on the EXTRA3 stream as ArduCopter
//! sends them. The result goes to COMPASS_OFS/DIA/ODI only on accept (or at once with
//! autosave), through the parameter write every PARAM_SET takes, and the vehicle applies it at
//! the next step: no reboot, so autoreboot has nothing to do. A cancel, a failed fit, a stalled
//! or timed-out run, or the GCS lost while it runs leave the old parameters (and file) as they
//! were. Kestrel has one compass, compass 0.

use super::{Event, Services, params as mavparams};
use crate::Micros;
use crate::calibration::compass::{Calibrator, MGAUSS_PER_GAUSS, Settings, Status};
use crate::params::{Id, Params};
use crate::sensors::SensorInputs;
use mavlink::dialects::ardupilotmega::*;
use num_traits::FromPrimitive;

/// MAV_CMD_DO_START_MAG_CAL.
pub(super) const START: u16 = MavCmd::MAV_CMD_DO_START_MAG_CAL as u16;
/// MAV_CMD_DO_ACCEPT_MAG_CAL.
pub(super) const ACCEPT: u16 = MavCmd::MAV_CMD_DO_ACCEPT_MAG_CAL as u16;
/// MAV_CMD_DO_CANCEL_MAG_CAL.
pub(super) const CANCEL: u16 = MavCmd::MAV_CMD_DO_CANCEL_MAG_CAL as u16;

/// The parameters a result is saved to, in the order of the fit's vectors.
const OFS: [&str; 3] = ["COMPASS_OFS_X", "COMPASS_OFS_Y", "COMPASS_OFS_Z"];
const DIA: [&str; 3] = ["COMPASS_DIA_X", "COMPASS_DIA_Y", "COMPASS_DIA_Z"];
const ODI: [&str; 3] = ["COMPASS_ODI_X", "COMPASS_ODI_Y", "COMPASS_ODI_Z"];

/// The compass calibration's state on the MAVLink side.
#[derive(Debug, Clone, Default)]
pub struct MagCal {
    cal: Calibrator,
    /// Save the result without waiting for an accept (param3).
    autosave: bool,
    /// The result was saved (MAG_CAL_REPORT.autosaved).
    saved: bool,
    /// A GCS heartbeat had been heard when it started: losing it cancels the calibration.
    watch_gcs: bool,
}

impl MagCal {
    /// Started and not finished: arming is refused meanwhile.
    pub fn is_calibrating(&self) -> bool {
        self.cal.status().is_calibrating()
    }

    /// The calibrator (its status, fit and progress).
    pub fn calibrator(&self) -> &Calibrator {
        &self.cal
    }

    fn cal_mask(&self) -> u8 {
        u8::from(self.cal.status() != Status::NotStarted)
    }

    fn status(&self) -> MagCalStatus {
        MagCalStatus::from_u8(self.cal.status() as u8).unwrap_or(MagCalStatus::MAG_CAL_FAILED)
    }

    /// MAG_CAL_PROGRESS while it runs (None otherwise).
    pub fn progress(&self) -> Option<MavMessage> {
        self.is_calibrating().then(|| {
            MavMessage::MAG_CAL_PROGRESS(MAG_CAL_PROGRESS_DATA {
                compass_id: 0,
                cal_mask: self.cal_mask(),
                cal_status: self.status(),
                attempt: self.cal.attempt(),
                completion_pct: self.cal.completion_pct() as u8,
                completion_mask: self.cal.completion_mask(),
                // ArduPilot sends no direction either.
                direction_x: 0.0,
                direction_y: 0.0,
                direction_z: 0.0,
            })
        })
    }

    /// MAG_CAL_REPORT once there is a result, until it is accepted or cancelled.
    pub fn report(&self) -> Option<MavMessage> {
        self.cal.status().has_report().then(|| {
            let f = self.cal.fit();
            MavMessage::MAG_CAL_REPORT(MAG_CAL_REPORT_DATA {
                compass_id: 0,
                cal_mask: self.cal_mask(),
                cal_status: self.status(),
                autosaved: u8::from(self.saved),
                fitness: self.cal.fitness() as f32,
                ofs_x: f.offsets.x as f32,
                ofs_y: f.offsets.y as f32,
                ofs_z: f.offsets.z as f32,
                diag_x: f.diagonals.x as f32,
                diag_y: f.diagonals.y as f32,
                diag_z: f.diagonals.z as f32,
                offdiag_x: f.offdiagonals.x as f32,
                offdiag_y: f.offdiagonals.y as f32,
                offdiag_z: f.offdiagonals.z as f32,
                // The orientation is not checked (COMPASS_AUTO_ROT is not built): as mounted.
                orientation_confidence: 0.0,
                old_orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_NONE,
                new_orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_NONE,
                // No scale to the World Magnetic Model's field (ArduPilot's 0 without a fix).
                scale_factor: 0.0,
            })
        })
    }
}

/// A compass mask parameter as ArduPilot reads it: 0..=255 (0: every compass), else refused.
fn mask(v: f32) -> Option<u8> {
    (v.is_finite() && (0.0..=255.0).contains(&v)).then_some(v as u8)
}

impl Services {
    /// MAV_CMD_DO_START_MAG_CAL.
    pub(super) fn start_mag_cal(&mut self, now: Micros, p: [f32; 7]) -> MavResult {
        if self.vehicle.is_armed() {
            self.say(
                MavSeverity::MAV_SEVERITY_NOTICE,
                "Disarm to allow compass calibration",
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        let Some(m) = mask(p[0]) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        // Compass 0 is the only one: a mask without it names compasses that are not there.
        if m != 0 && m & 1 == 0 {
            return MavResult::MAV_RESULT_FAILED;
        }
        if self.sensors.mag.is_none() {
            self.say(
                MavSeverity::MAV_SEVERITY_ERROR,
                "Compass cal: no compass samples",
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        let delay = if p[3].is_finite() {
            f64::from(p[3]).clamp(0.0, 60.0)
        } else {
            0.0
        };
        let settings = Settings::new(self.vehicle.params(), p[1] != 0.0, delay);
        let m = &mut self.magcal;
        m.autosave = p[2] != 0.0;
        m.saved = false;
        m.watch_gcs = self.failsafe.gcs_last_heard().is_some();
        m.cal.start(now, settings);
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// MAV_CMD_DO_ACCEPT_MAG_CAL: a successful result is saved (once); a calibration still
    /// running or failed is FAILED. Either way the calibration stops, as ArduPilot's.
    pub(super) fn accept_mag_cal(&mut self, p: [f32; 7]) -> MavResult {
        let Some(m) = mask(p[0]) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        if m != 0 && m & 1 == 0 {
            // Only other compasses named: nothing of ours to accept.
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        let status = self.magcal.cal.status();
        let ok = match status {
            Status::NotStarted => true,
            Status::Success => self.magcal.saved || self.save_mag_cal(),
            _ => false,
        };
        self.magcal.cal.stop();
        self.magcal.saved = false;
        if ok {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_FAILED
        }
    }

    /// MAV_CMD_DO_CANCEL_MAG_CAL: stopped, nothing saved.
    pub(super) fn cancel_mag_cal(&mut self, p: [f32; 7]) -> MavResult {
        let Some(m) = mask(p[0]) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        if m == 0 || m & 1 != 0 {
            self.magcal.cal.stop();
            self.magcal.saved = false;
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Every step, with the raw samples: the calibrator takes the raw field, runs one fit
    /// iteration, announces a failure; autosave saves a success; the GCS lost cancels.
    pub(super) fn magcal_step(&mut self, now: Micros, raw: &SensorInputs) {
        let status = self.magcal.cal.status();
        if status == Status::NotStarted {
            return;
        }
        let pending = status.is_calibrating() || (status == Status::Success && !self.magcal.saved);
        if pending && self.magcal.watch_gcs && self.gcs_silent(now) {
            self.magcal.cal.stop();
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Compass calibration cancelled: GCS lost",
            );
            return;
        }
        if let Some(m) = raw.mag {
            self.magcal.cal.sample(now, m * MGAUSS_PER_GAUSS);
        }
        if let Some(text) = self.magcal.cal.update(now) {
            self.say(MavSeverity::MAV_SEVERITY_ERROR, &text);
        }
        if self.magcal.cal.status() == Status::Success && self.magcal.autosave && !self.magcal.saved
        {
            self.magcal.saved = self.save_mag_cal();
        }
    }

    /// No GCS heartbeat for FS_GCS_TIMEOUT.
    fn gcs_silent(&self, now: Micros) -> bool {
        let timeout = self.vehicle.params().get(Id::FsGcsTimeout);
        self.failsafe
            .gcs_last_heard()
            .is_none_or(|t| now.secs_since(t) > timeout)
    }

    /// The pre-arm check of a calibration in progress (ArduPilot's words).
    pub(super) fn magcal_prearm(&self) -> Option<&'static str> {
        self.magcal
            .is_calibrating()
            .then_some("Compass calibration running")
    }

    /// The result to COMPASS_OFS/DIA/ODI, all or none (a value out of a parameter's range
    /// refuses the lot), announced as PARAM_VALUEs and written to the parameter file.
    fn save_mag_cal(&mut self) -> bool {
        let f = *self.magcal.cal.fit();
        let values: Vec<(&str, f64)> = OFS
            .iter()
            .zip(f.offsets.iter())
            .chain(DIA.iter().zip(f.diagonals.iter()))
            .chain(ODI.iter().zip(f.offdiagonals.iter()))
            .map(|(n, v)| (*n, *v))
            .collect();
        let mut trial = self.vehicle.params().clone();
        if let Some(e) = values.iter().find_map(|(n, v)| trial.set(n, *v).err()) {
            self.say(
                MavSeverity::MAV_SEVERITY_ERROR,
                &format!("Compass cal not saved: {e}"),
            );
            return false;
        }
        for (n, v) in &values {
            // Checked on the copy above: it cannot be refused now.
            let _ = self.vehicle.set_param(n, *v);
        }
        self.vehicle.realign_heading();
        self.events.push(Event::ParamsChanged);
        for (n, _) in &values {
            if let Some(msg) =
                Params::lookup(n).and_then(|(i, _)| mavparams::value(self.vehicle.params(), i))
            {
                self.broadcast(&msg);
            }
        }
        true
    }
}
