//! MAVLink's standard-modes messages (development.xml): AVAILABLE_MODES (435), one per mode
//! the vehicle flies, answered to MAV_CMD_REQUEST_MESSAGE 435 (param2 0: all of them, else
//! the mode of that 1-based index); CURRENT_MODE (436) sent on every mode change and every
//! [`CURRENT_MODE_EVERY_US`] (the spec's nominal 0.5 Hz), and on request.

use super::Services;
use super::text;
use crate::{Micros, Mode};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;

/// CURRENT_MODE's low-rate broadcast, µs (the spec: nominally 0.5 Hz).
pub const CURRENT_MODE_EVERY_US: u64 = 2_000_000;
/// AVAILABLE_MODES' message id.
pub const AVAILABLE_MODES_ID: u32 = AVAILABLE_MODES_DATA::ID;
/// CURRENT_MODE's message id.
pub const CURRENT_MODE_ID: u32 = CURRENT_MODE_DATA::ID;

/// What CURRENT_MODE last said and when.
#[derive(Debug, Clone, Default)]
pub struct ModeAnnouncer {
    /// The mode last commanded by a user (DO_SET_MODE, SET_MODE), for `intended_custom_mode`.
    pub intended: Option<Mode>,
    sent: Option<(Mode, u64)>,
}

/// The standard mode a mode is, where it is one.
fn standard(mode: Mode) -> MavStandardMode {
    match mode {
        Mode::AltHold => MavStandardMode::MAV_STANDARD_MODE_ALTITUDE_HOLD,
        Mode::Land => MavStandardMode::MAV_STANDARD_MODE_LAND,
        Mode::Auto => MavStandardMode::MAV_STANDARD_MODE_MISSION,
        // As ArduCopter's: POSHOLD is the position hold, RTL the safe recovery (LOITER and
        // BRAKE have no standard mode).
        Mode::PosHold => MavStandardMode::MAV_STANDARD_MODE_POSITION_HOLD,
        Mode::Rtl => MavStandardMode::MAV_STANDARD_MODE_SAFE_RECOVERY,
        _ => MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
    }
}

/// AVAILABLE_MODES for the mode of 1-based `index`, or every mode for index 0; nothing for
/// an index past the last.
pub fn available_modes(index: u32) -> Vec<MavMessage> {
    let modes = text::modes();
    let n = modes.len() as u8;
    modes
        .iter()
        .enumerate()
        .filter(|(i, _)| index == 0 || index as usize == i + 1)
        .map(|(i, m)| {
            MavMessage::AVAILABLE_MODES(AVAILABLE_MODES_DATA {
                custom_mode: m.number(),
                properties: MavModeProperty::empty(),
                number_modes: n,
                mode_index: i as u8 + 1,
                standard_mode: standard(*m),
                mode_name: m.name().into(),
            })
        })
        .collect()
}

impl Services {
    /// CURRENT_MODE now.
    pub(super) fn current_mode(&self) -> MavMessage {
        let mode = self.vehicle.mode();
        MavMessage::CURRENT_MODE(CURRENT_MODE_DATA {
            custom_mode: mode.number(),
            intended_custom_mode: self.modes.intended.map_or(0, Mode::number),
            standard_mode: standard(mode),
        })
    }

    /// CURRENT_MODE to every link on a mode change (a GCS's, a failsafe's or LAND's end) and
    /// at the low rate.
    pub(super) fn announce_mode(&mut self, now: Micros) {
        let mode = self.vehicle.mode();
        let due = match self.modes.sent {
            None => true,
            Some((m, at)) => m != mode || now.0 >= at + CURRENT_MODE_EVERY_US,
        };
        if due {
            self.modes.sent = Some((mode, now.0));
            let m = self.current_mode();
            self.broadcast(&m);
        }
    }

    /// REQUEST_MESSAGE 435 / 436 after its ACK.
    pub(super) fn reply_modes(&mut self, link: usize, msgid: u32, index: u32) {
        let msgs = if msgid == AVAILABLE_MODES_ID {
            available_modes(index)
        } else {
            vec![self.current_mode()]
        };
        for m in &msgs {
            self.reply(link, m);
        }
    }
}
