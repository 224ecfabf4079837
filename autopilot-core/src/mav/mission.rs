//! The MAVLink mission protocol over the [`crate::mission::Store`] (docs/design.md §11),
//! ArduCopter's behaviour: upload MISSION_COUNT → MISSION_REQUEST_INT per item (re-sent after
//! [`ITEM_TIMEOUT_US`], [`ITEM_RETRIES`] times, then MISSION_ACK OPERATION_CANCELLED) →
//! MISSION_ACK; every item checked as it comes and the list as a whole at the end, the store
//! replaced only then. Download: MISSION_REQUEST_LIST → MISSION_COUNT → items on request
//! (MISSION_REQUEST_INT → MISSION_ITEM_INT, the legacy MISSION_REQUEST → MISSION_ITEM, as
//! ArduPilot answers MAVProxy and older tools), item 0 the current home. MISSION_ITEM_INT and
//! MISSION_ITEM are read raw: rust-mavlink refuses a command or frame its dialect lacks, and
//! such an item must get MAV_MISSION_UNSUPPORTED, not silence.

// MISSION_ITEM and the *_INT frames are deprecated in the XML; ArduPilot, QGC and MAVProxy use them.
#![allow(deprecated)]

use super::frame::{Frame, Payload};
use super::{Event, Services};
use crate::Micros;
use crate::mission::auto::{Auto, AutoEvent};
use crate::mission::{self, Item, MissionType, Notice, Progress, Refusal};
use crate::nav::GeoPoint;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;

/// Time without the requested item before it is asked for again (the protocol's default).
pub const ITEM_TIMEOUT_US: u64 = 1_500_000;
/// Requests re-sent for one item before the upload is cancelled.
pub const ITEM_RETRIES: u8 = 5;

/// An upload in progress: items staged here until the last one is in.
#[derive(Debug, Clone)]
pub(super) struct Upload {
    link: usize,
    from: (u8, u8),
    kind: MissionType,
    count: u16,
    items: Vec<Item>,
    requested_at: Micros,
    retries: u8,
}

/// A MISSION_ITEM(_INT) as read from its raw payload.
struct RawItem {
    seq: u16,
    target: (u8, u8),
    mission_type: u8,
    item: Item,
}

fn mission_type_enum(kind: MissionType) -> MavMissionType {
    match kind {
        MissionType::Mission => MavMissionType::MAV_MISSION_TYPE_MISSION,
        MissionType::Fence => MavMissionType::MAV_MISSION_TYPE_FENCE,
        MissionType::Rally => MavMissionType::MAV_MISSION_TYPE_RALLY,
    }
}

/// MAV_MISSION_TYPE from its byte (an unknown one answered as MISSION's).
fn wire_type(v: u8) -> MavMissionType {
    match MissionType::of_wire(v) {
        Some(k) => mission_type_enum(k),
        None if v == MavMissionType::MAV_MISSION_TYPE_ALL as u8 => {
            MavMissionType::MAV_MISSION_TYPE_ALL
        }
        None => MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

fn f32_at(p: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}

/// MISSION_ITEM_INT (x, y i32) or MISSION_ITEM (x, y f32 degrees in a global frame). Both
/// lay out: param1..4 f32 0..16, x 16, y 20, z f32 24, seq u16 28, command u16 30,
/// target_system 32, target_component 33, frame 34, current 35, autocontinue 36,
/// mission_type 37 (an extension: 0 when trimmed). None: a float coordinate that is not a
/// number or not on the Earth, with its result.
fn raw_item(f: &Frame, int: bool) -> (RawItem, Option<Refusal>) {
    let p = f.payload_padded(MISSION_ITEM_INT_DATA::ENCODED_LEN);
    let frame = p[34];
    let mut refusal = None;
    let (x, y) = if int {
        let i = |at: usize| i32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]]);
        (i(16), i(20))
    } else {
        let scale = if mission::is_global(frame) { 1e7 } else { 1.0 };
        let fixed = |v: f32, r: MavMissionResult| {
            let s = (f64::from(v) * scale).round();
            if s.is_finite() && s.abs() <= f64::from(i32::MAX) {
                Ok(s as i32)
            } else {
                Err(Refusal {
                    result: r,
                    why: format!("coordinate {v}"),
                })
            }
        };
        let x = fixed(
            f32_at(&p, 16),
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X,
        );
        let y = fixed(
            f32_at(&p, 20),
            MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y,
        );
        match (x, y) {
            (Ok(x), Ok(y)) => (x, y),
            (Err(e), _) | (_, Err(e)) => {
                refusal = Some(e);
                (0, 0)
            }
        }
    };
    let item = Item {
        command: u16::from_le_bytes([p[30], p[31]]),
        frame,
        params: [f32_at(&p, 0), f32_at(&p, 4), f32_at(&p, 8), f32_at(&p, 12)],
        x,
        y,
        z: f32_at(&p, 24),
        autocontinue: p[36] != 0,
    };
    (
        RawItem {
            seq: u16::from_le_bytes([p[28], p[29]]),
            target: (p[32], p[33]),
            mission_type: p[37],
            item,
        },
        refusal,
    )
}

impl Services {
    /// The mission store (AUTO reads the items and calls [`mission::Store::reached`] through
    /// [`Services::mission_reached`]).
    pub fn mission(&self) -> &mission::Store {
        &self.mission
    }

    /// AUTO reached item `seq`: MISSION_ITEM_REACHED to every GCS at the next poll (and
    /// MISSION_CURRENT COMPLETE after the last). False if there is no such item.
    pub fn mission_reached(&mut self, seq: u16) -> bool {
        self.mission.reached(seq)
    }

    /// AUTO started, left or finished the mission (MISSION_CURRENT's mission_state).
    pub fn mission_progress(&mut self, p: Progress) {
        self.mission.set_progress(p);
    }

    /// The store file's text (the shell writes it next to the parameters).
    pub fn mission_file(&self) -> String {
        self.mission.file_text()
    }

    /// The store from the file the shell read at start; on error the store stays empty and
    /// the error (with its line) is returned for the shell to report.
    pub fn load_mission(&mut self, bytes: &[u8]) -> Result<(), mission::FileError> {
        self.mission = mission::Store::from_file(bytes)?;
        Ok(())
    }

    /// MISSION_ACK; an accepted upload or clear carries the list's new plan id.
    fn mission_ack(&mut self, link: usize, to: (u8, u8), t: MavMissionType, r: MavMissionResult) {
        let opaque_id = match MissionType::of_wire(t as u8) {
            Some(kind) if r == MavMissionResult::MAV_MISSION_ACCEPTED => self.mission.plan_id(kind),
            _ => 0,
        };
        self.reply(
            link,
            &MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: to.0,
                target_component: to.1,
                mavtype: r,
                mission_type: t,
                opaque_id,
            }),
        );
    }

    /// A mission_type we do not keep (ALL where one list is meant, or unknown).
    fn mission_unsupported(&mut self, link: usize, to: (u8, u8), t: MavMissionType) {
        self.mission_ack(link, to, t, MavMissionResult::MAV_MISSION_UNSUPPORTED);
    }

    /// MISSION_CURRENT now: seq, total (items after home; UINT16_MAX with none, as MAVLink
    /// asks) and mission_state.
    pub(super) fn mission_current(&self) -> MISSION_CURRENT_DATA {
        let n = self.mission.count(MissionType::Mission);
        let state = match self.mission.progress() {
            _ if n <= 1 => MissionState::MISSION_STATE_NO_MISSION,
            Progress::NotStarted => MissionState::MISSION_STATE_NOT_STARTED,
            Progress::Active => MissionState::MISSION_STATE_ACTIVE,
            Progress::Paused => MissionState::MISSION_STATE_PAUSED,
            Progress::Complete => MissionState::MISSION_STATE_COMPLETE,
        };
        MISSION_CURRENT_DATA {
            seq: self.mission.current(),
            total: if n <= 1 { u16::MAX } else { n - 1 },
            mission_state: state,
            // 1 in AUTO (ArduCopter's mode 3), whose mission this is.
            mission_mode: u8::from(self.vehicle.mode().number() == 3),
            mission_id: self.mission.plan_id(MissionType::Mission),
            fence_id: self.mission.plan_id(MissionType::Fence),
            rally_points_id: self.mission.plan_id(MissionType::Rally),
        }
    }

    /// Each poll: a request re-sent or the upload cancelled on its timeout; the store's
    /// notices (MISSION_ITEM_REACHED, MISSION_CURRENT on change) to every link.
    pub(super) fn mission_poll(&mut self, now: Micros) {
        let due = self
            .upload
            .as_ref()
            .filter(|u| now.0.saturating_sub(u.requested_at.0) >= ITEM_TIMEOUT_US)
            .map(|u| (u.retries, u.link, u.from, u.kind, u.items.len()));
        match due {
            Some((retries, link, from, kind, seq)) if retries >= ITEM_RETRIES => {
                self.upload = None;
                self.mission_ack(
                    link,
                    from,
                    mission_type_enum(kind),
                    MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                );
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!(
                        "Mission upload timed out at {} item {seq}; old {} kept",
                        kind.name(),
                        kind.name()
                    ),
                );
            }
            Some(_) => {
                if let Some(u) = &mut self.upload {
                    u.retries += 1;
                    u.requested_at = now;
                }
                self.request_item();
            }
            None => {}
        }
        for n in self.mission.take_notices() {
            match n {
                Notice::Reached(seq) => self.broadcast(&MavMessage::MISSION_ITEM_REACHED(
                    MISSION_ITEM_REACHED_DATA { seq },
                )),
                Notice::Current => {
                    let m = MavMessage::MISSION_CURRENT(self.mission_current());
                    self.broadcast(&m);
                }
            }
        }
    }

    fn request_item(&mut self) {
        let Some(u) = &self.upload else { return };
        let (link, from) = (u.link, u.from);
        let msg = MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: u.items.len() as u16,
            target_system: from.0,
            target_component: from.1,
            mission_type: mission_type_enum(u.kind),
        });
        self.reply(link, &msg);
    }

    /// A refusal: MISSION_ACK with its result to the sender, the reason to every GCS.
    fn mission_refused(&mut self, link: usize, to: (u8, u8), t: MavMissionType, r: &Refusal) {
        self.mission_ack(link, to, t, r.result);
        self.say(
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!("Mission refused: {}", r.why),
        );
    }

    pub(super) fn mission_request_list(
        &mut self,
        link: usize,
        to: (u8, u8),
        m: &MISSION_REQUEST_LIST_DATA,
    ) {
        let Some(kind) = MissionType::of_wire(m.mission_type as u8) else {
            self.mission_unsupported(link, to, m.mission_type);
            return;
        };
        // The same mission_type as asked: QGC drops a MISSION_COUNT of another type.
        self.reply(
            link,
            &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: self.mission.count(kind),
                target_system: to.0,
                target_component: to.1,
                mission_type: m.mission_type,
                opaque_id: self.mission.plan_id(kind),
            }),
        );
    }

    /// Item `seq` of a list as sent: MISSION's item 0 is the current home when known.
    fn item_to_send(&self, kind: MissionType, seq: u16) -> Option<Item> {
        let it = *self.mission.items(kind).get(usize::from(seq))?;
        Some(match (kind, seq, self.home) {
            (MissionType::Mission, 0, Some(h)) => Item::home(
                (h.latitude_deg * 1e7).round() as i32,
                (h.longitude_deg * 1e7).round() as i32,
                h.altitude_m as f32,
            ),
            _ => it,
        })
    }

    /// MISSION_REQUEST_INT (`int`) or the legacy MISSION_REQUEST of a download.
    pub(super) fn mission_request(
        &mut self,
        link: usize,
        to: (u8, u8),
        seq: u16,
        t: MavMissionType,
        int: bool,
    ) {
        let item =
            MissionType::of_wire(t as u8).and_then(|k| Some((k, self.item_to_send(k, seq)?)));
        let Some((kind, it)) = item else {
            self.mission_ack(link, to, t, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE);
            return;
        };
        let command = mission::command_enum(kind, it.command).unwrap_or_default();
        let frame = mission::frame_enum(it.frame).unwrap_or_default();
        let current = u8::from(kind == MissionType::Mission && seq == self.mission.current());
        let msg = MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            param1: it.params[0],
            param2: it.params[1],
            param3: it.params[2],
            param4: it.params[3],
            x: it.x,
            y: it.y,
            z: it.z,
            seq,
            command,
            target_system: to.0,
            target_component: to.1,
            frame,
            current,
            autocontinue: u8::from(it.autocontinue),
            mission_type: t,
        });
        let mut p: Payload = (&msg).into();
        if !int {
            // MISSION_ITEM has MISSION_ITEM_INT's layout but x and y as f32 degrees.
            let scale = if mission::is_global(it.frame) {
                1e-7
            } else {
                1.0
            };
            p.bytes.resize(MISSION_ITEM_INT_DATA::ENCODED_LEN, 0);
            p.bytes[16..20].copy_from_slice(&((f64::from(it.x) * scale) as f32).to_le_bytes());
            p.bytes[20..24].copy_from_slice(&((f64::from(it.y) * scale) as f32).to_le_bytes());
            p.msgid = MISSION_ITEM_DATA::ID;
        }
        self.links[link].queue(p);
    }

    pub(super) fn mission_clear_all(
        &mut self,
        link: usize,
        to: (u8, u8),
        m: &MISSION_CLEAR_ALL_DATA,
    ) {
        let kinds: Vec<MissionType> = match MissionType::of_wire(m.mission_type as u8) {
            Some(k) => vec![k],
            None if m.mission_type == MavMissionType::MAV_MISSION_TYPE_ALL => {
                MissionType::ALL.to_vec()
            }
            None => {
                self.mission_unsupported(link, to, m.mission_type);
                return;
            }
        };
        for k in kinds {
            self.mission.clear(k);
        }
        self.events.push(Event::MissionChanged);
        self.mission_ack(
            link,
            to,
            m.mission_type,
            MavMissionResult::MAV_MISSION_ACCEPTED,
        );
    }

    /// MISSION_COUNT: an upload starts (a new one from the same sender restarts it; another
    /// sender's while one runs is DENIED, as ArduPilot's "upload already in progress").
    pub(super) fn mission_upload(
        &mut self,
        now: Micros,
        link: usize,
        to: (u8, u8),
        m: &MISSION_COUNT_DATA,
    ) {
        let t = m.mission_type;
        let Some(kind) = MissionType::of_wire(t as u8) else {
            self.mission_unsupported(link, to, t);
            return;
        };
        if let Some(u) = &self.upload
            && (u.link, u.from) != (link, to)
        {
            self.mission_ack(link, to, t, MavMissionResult::MAV_MISSION_DENIED);
            self.tell(
                link,
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mission upload already in progress",
            );
            return;
        }
        if usize::from(m.count) > kind.cap() {
            self.upload = None;
            let r = Refusal {
                result: MavMissionResult::MAV_MISSION_NO_SPACE,
                why: format!(
                    "{} of {} items, at most {} fit",
                    kind.name(),
                    m.count,
                    kind.cap()
                ),
            };
            self.mission_refused(link, to, t, &r);
            return;
        }
        self.upload = Some(Upload {
            link,
            from: to,
            kind,
            count: m.count,
            items: Vec::with_capacity(usize::from(m.count)),
            requested_at: now,
            retries: 0,
        });
        if m.count == 0 {
            self.finish_upload();
        } else {
            self.request_item();
        }
    }

    /// MISSION_ITEM_INT (`int`) or MISSION_ITEM of an upload, read raw.
    pub(super) fn mission_item_frame(&mut self, now: Micros, link: usize, f: &Frame, int: bool) {
        let (raw, refusal) = raw_item(f, int);
        if !self.for_us(Some(raw.target.0), Some(raw.target.1)) {
            self.links[link].counters.not_for_us += 1;
            return;
        }
        let from = (f.sysid, f.compid);
        let t = wire_type(raw.mission_type);
        let Some((kind, expected)) = self
            .upload
            .as_ref()
            .filter(|u| (u.link, u.from) == (link, from))
            .map(|u| (u.kind, u.items.len() as u16))
        else {
            // No upload of ours: ArduPilot answers so the GCS stops sending.
            self.mission_ack(link, from, t, MavMissionResult::MAV_MISSION_ERROR);
            return;
        };
        if MissionType::of_wire(raw.mission_type) != Some(kind) {
            self.mission_ack(
                link,
                from,
                t,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            );
            return;
        }
        if raw.seq != expected {
            // A duplicate or a gap: ArduPilot says so and keeps waiting for the item it asked
            // for (the retry timer asks again); nothing is stored out of order.
            self.mission_ack(
                link,
                from,
                t,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
            );
            self.tell(
                link,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!(
                    "Mission upload: got {} item {} while expecting {expected}",
                    kind.name(),
                    raw.seq
                ),
            );
            return;
        }
        // Home's slot is not kept (ArduPilot writes the current home there): not checked.
        let home_slot = kind == MissionType::Mission && raw.seq == 0;
        let verdict = match refusal {
            Some(r) if !home_slot => Err(Refusal {
                why: format!(
                    "{} item {} ({}): {}",
                    kind.name(),
                    raw.seq,
                    mission::command_name(raw.item.command),
                    r.why
                ),
                ..r
            }),
            _ if home_slot => Ok(()),
            _ => mission::check_item(kind, usize::from(raw.seq), &raw.item),
        };
        if let Err(r) = verdict {
            self.upload = None;
            self.mission_refused(link, from, t, &r);
            return;
        }
        let Some(u) = self.upload.as_mut() else {
            return;
        };
        u.items.push(raw.item);
        u.retries = 0;
        u.requested_at = now;
        if u.items.len() == usize::from(u.count) {
            self.finish_upload();
        } else {
            self.request_item();
        }
    }

    /// The last item is in: the list checked whole and stored, or refused with the old kept.
    fn finish_upload(&mut self) {
        let Some(u) = self.upload.take() else { return };
        let t = mission_type_enum(u.kind);
        match self.mission.replace(u.kind, u.items) {
            Ok(()) => {
                if u.kind == MissionType::Mission {
                    // A new mission is flown from its start (in the air: at once).
                    self.auto = Auto::default();
                }
                self.events.push(Event::MissionChanged);
                self.mission_ack(u.link, u.from, t, MavMissionResult::MAV_MISSION_ACCEPTED);
            }
            Err(r) => self.mission_refused(u.link, u.from, t, &r),
        }
    }

    /// A GCS's MISSION_ACK: one that is not ACCEPTED during its own upload cancels it.
    pub(super) fn mission_gcs_ack(&mut self, link: usize, from: (u8, u8), m: &MISSION_ACK_DATA) {
        if m.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED
            && self
                .upload
                .as_ref()
                .is_some_and(|u| (u.link, u.from) == (link, from))
        {
            self.upload = None;
        }
    }

    /// MISSION_SET_CURRENT: ArduPilot answers with MISSION_CURRENT (sent on change; an
    /// item that does not exist gets the unchanged one and a STATUSTEXT).
    pub(super) fn mission_set_current(&mut self, link: usize, seq: u16) {
        if self.mission.set_current(seq) {
            let items = self.mission.items(MissionType::Mission);
            self.auto.set_current(items, seq);
        } else {
            self.tell(
                link,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Mission: no item {seq} to make current"),
            );
            let m = MavMessage::MISSION_CURRENT(self.mission_current());
            self.reply(link, &m);
        }
    }

    /// MAV_CMD_DO_SET_MISSION_CURRENT: param1 the item, param2 1 resets the mission's
    /// progress (ArduPilot: DENIED for an item that does not exist).
    pub(super) fn do_set_mission_current(&mut self, seq: f32, reset: f32) -> MavResult {
        let valid = seq.fract() == 0.0 && (0.0..=f32::from(u16::MAX)).contains(&seq);
        if !valid || !self.mission.set_current(seq as u16) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let items = self.mission.items(MissionType::Mission);
        self.auto.set_current(items, seq as u16);
        if reset == 1.0 {
            self.mission.set_progress(Progress::NotStarted);
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Before each vehicle step: AUTO's executor on the store's mission, its events
    /// published (MISSION_CURRENT, MISSION_ITEM_REACHED, STATUSTEXT, HOME_POSITION).
    pub(super) fn fly_mission(&mut self, now: Micros) {
        let items = self.mission.items(MissionType::Mission);
        let events = self.auto.step(now, &mut self.vehicle, items);
        for e in events {
            match e {
                AutoEvent::Started => self.mission.set_progress(Progress::Active),
                AutoEvent::Current(seq) => {
                    if seq != self.mission.current() {
                        self.mission.set_current(seq);
                    }
                }
                AutoEvent::Reached(seq) => {
                    self.mission.reached(seq);
                }
                AutoEvent::HomeSet(ned) => {
                    if let Some(o) = self.vehicle.nav().origin() {
                        let home: GeoPoint = o.offset(&ned);
                        self.set_home(home, true);
                    }
                }
                AutoEvent::Text(severity, text) => self.say(severity, &text),
                AutoEvent::Finished => self.mission.set_progress(Progress::Complete),
                AutoEvent::Stopped => self.mission.set_progress(Progress::Paused),
            }
        }
    }

    /// Why AUTO may not be entered now (no mission; armed on the ground without a take-off
    /// first), for the mode change's refusal.
    pub(super) fn auto_refusal(&self) -> Option<String> {
        Auto::check_entry(&self.vehicle, self.mission.items(MissionType::Mission)).err()
    }

    /// MAV_CMD_MISSION_START: param1 the first item, param2 the last (0: from the current
    /// item / to the end); switches to AUTO (refused as a mode change is) and starts the
    /// mission, from the ground too (ArduCopter's auto_armed). DENIED: no such items, or AUTO
    /// refused.
    pub(super) fn mission_start(&mut self, first: f32, last: f32) -> MavResult {
        let item = |v: f32| {
            (v.is_finite() && v.fract() == 0.0 && (0.0..=f32::from(u16::MAX)).contains(&v))
                .then_some(v as u16)
        };
        let (Some(first), Some(last)) = (item(first), item(last)) else {
            return MavResult::MAV_RESULT_DENIED;
        };
        if !self.change_mode(crate::Mode::Auto) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let items = self.mission.items(MissionType::Mission);
        match self.auto.start(items, first, last) {
            Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
            Err(why) => {
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Mission start refused: {why}"),
                );
                MavResult::MAV_RESULT_DENIED
            }
        }
    }
}
