//! The mission protocol with no mission store (docs/design.md §11): downloads report zero items
//! of the requested mission_type, CLEAR_ALL is acknowledged, uploads are refused.

use super::Services;
use mavlink::dialects::ardupilotmega::*;

impl Services {
    fn mission_ack(&mut self, link: usize, to: (u8, u8), t: MavMissionType, r: MavMissionResult) {
        self.reply(
            link,
            &MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: to.0,
                target_component: to.1,
                mavtype: r,
                mission_type: t,
                opaque_id: 0,
            }),
        );
    }

    pub(super) fn mission_request_list(
        &mut self,
        link: usize,
        to: (u8, u8),
        m: &MISSION_REQUEST_LIST_DATA,
    ) {
        // The same mission_type as asked: QGC drops a MISSION_COUNT of another type.
        self.reply(
            link,
            &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 0,
                target_system: to.0,
                target_component: to.1,
                mission_type: m.mission_type,
                opaque_id: 0,
            }),
        );
    }

    pub(super) fn mission_clear_all(
        &mut self,
        link: usize,
        to: (u8, u8),
        m: &MISSION_CLEAR_ALL_DATA,
    ) {
        self.mission_ack(
            link,
            to,
            m.mission_type,
            MavMissionResult::MAV_MISSION_ACCEPTED,
        );
    }

    pub(super) fn mission_upload(&mut self, link: usize, to: (u8, u8), m: &MISSION_COUNT_DATA) {
        let result = if m.count == 0 {
            MavMissionResult::MAV_MISSION_ACCEPTED
        } else {
            MavMissionResult::MAV_MISSION_UNSUPPORTED
        };
        self.mission_ack(link, to, m.mission_type, result);
    }

    pub(super) fn mission_no_item(&mut self, link: usize, to: (u8, u8), t: MavMissionType) {
        self.mission_ack(link, to, t, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE);
    }
}
