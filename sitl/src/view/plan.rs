//! The vehicle's plan for the view: its mission and its fence, downloaded over the telemetry
//! link with the mission protocol as a ground station does (MISSION_REQUEST_LIST →
//! MISSION_COUNT → MISSION_REQUEST_INT per item → MISSION_ITEM_INT → MISSION_ACK), and again
//! whenever MISSION_CURRENT's plan id of that list changes (an upload from any ground station);
//! the fence parameters (FENCE_ENABLE, FENCE_TYPE, FENCE_RADIUS, FENCE_ALT_MAX) read with
//! PARAM_REQUEST_READ and taken from any PARAM_VALUE that names them.
//!
//! A plain state machine: [`PlanReader::handle`] and [`PlanReader::poll`] take the messages
//! and the time and give what to send; the reader thread (`super::mavlink`) does the I/O.

// MISSION_ITEM_INT and MISSION_REQUEST_INT are deprecated in the XML; ArduPilot and QGC use them.
#![allow(deprecated)]

use std::time::{Duration, Instant};

use autopilot_core::fence::{Zone, Zones};
use autopilot_core::mav::{ITEM_RETRIES, ITEM_TIMEOUT_US};
use autopilot_core::mission::{Item, MissionType, cmd, is_global};
use autopilot_core::nav::GeoPoint;
use mavlink::dialects::ardupilotmega::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_INT_DATA,
    MISSION_REQUEST_LIST_DATA, MavFrame, MavMessage, MavMissionResult, MavMissionType,
    PARAM_REQUEST_READ_DATA, PARAM_VALUE_DATA,
};

use super::schema::{FenceCircle, FencePolygon, FenceShape, Plan};

/// The fence parameters read, in [`FenceParams`]' order.
const FENCE_PARAMS: [&str; 4] = [
    "FENCE_ENABLE",
    "FENCE_TYPE",
    "FENCE_RADIUS",
    "FENCE_ALT_MAX",
];
/// How often the fence parameters are read again (a PARAM_SET on another link is broadcast
/// and taken at once; this catches the rest, and a vehicle that restarted).
const PARAMS_EVERY: Duration = Duration::from_secs(2);
/// After a download gave up, how long before the list is asked for again.
const BACKOFF: Duration = Duration::from_secs(5);
/// FENCE_TYPE's bits (ArduCopter's): maximum altitude, circle about home.
const FENCE_TYPE_ALT_MAX: u8 = 1;
const FENCE_TYPE_CIRCLE: u8 = 2;

/// The store's kind of each list read, in the readers' order (MISSION, FENCE).
const STORE_KINDS: [MissionType; 2] = [MissionType::Mission, MissionType::Fence];

/// One list being downloaded.
#[derive(Debug)]
struct Download {
    /// MISSION_COUNT's count and plan id, once heard.
    count: Option<(u16, u32)>,
    items: Vec<Item>,
    asked_at: Instant,
    retries: u8,
}

/// One list's state: what is shown, what the vehicle says it has.
#[derive(Debug)]
struct List {
    kind: MavMissionType,
    /// The plan id of the items shown; None before the first download.
    shown_id: Option<u32>,
    /// The plan id MISSION_CURRENT gave last.
    latest_id: Option<u32>,
    items: Vec<Item>,
    download: Option<Download>,
    not_before: Option<Instant>,
}

impl List {
    fn new(kind: MavMissionType) -> List {
        List {
            kind,
            shown_id: None,
            latest_id: None,
            items: Vec::new(),
            download: None,
            not_before: None,
        }
    }

    fn wanted(&self, now: Instant) -> bool {
        let stale = match (self.shown_id, self.latest_id) {
            (None, _) => true,
            (Some(shown), Some(latest)) => shown != latest,
            (Some(_), None) => false,
        };
        stale && self.download.is_none() && self.not_before.is_none_or(|t| now >= t)
    }
}

/// FENCE_ENABLE, FENCE_TYPE, FENCE_RADIUS, FENCE_ALT_MAX as last heard.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
struct FenceParams([Option<f32>; 4]);

impl FenceParams {
    /// Takes a PARAM_VALUE that names one of them (a finite value); whether it changed one.
    fn take(&mut self, p: &PARAM_VALUE_DATA) -> bool {
        let name = p.param_id.to_str().unwrap_or("");
        match FENCE_PARAMS.iter().position(|n| *n == name) {
            Some(k) if p.param_value.is_finite() && self.0[k] != Some(p.param_value) => {
                self.0[k] = Some(p.param_value);
                true
            }
            _ => false,
        }
    }
}

/// MISSION_ITEM_INT as the mission store holds an item.
fn item_of(i: &MISSION_ITEM_INT_DATA) -> Item {
    Item {
        command: i.command as u16,
        frame: i.frame as u8,
        params: [i.param1, i.param2, i.param3, i.param4],
        x: i.x,
        y: i.y,
        z: i.z,
        autocontinue: i.autocontinue != 0,
    }
}

/// The mission and fence of one vehicle, as its own link says.
#[derive(Debug)]
pub struct PlanReader {
    /// This reader's MAVLink identity (system, component): requests come from it, and only
    /// answers addressed to it are taken.
    me: (u8, u8),
    /// The vehicle's (system, component), once heard.
    vehicle: Option<(u8, u8)>,
    lists: [List; 2],
    params: FenceParams,
    params_asked: Option<Instant>,
    revision: u32,
}

impl PlanReader {
    /// A reader that speaks as `me`.
    pub fn new(me: (u8, u8)) -> PlanReader {
        PlanReader {
            me,
            vehicle: None,
            lists: [
                List::new(MavMissionType::MAV_MISSION_TYPE_MISSION),
                List::new(MavMissionType::MAV_MISSION_TYPE_FENCE),
            ],
            params: FenceParams::default(),
            params_asked: None,
            revision: 0,
        }
    }

    /// Bumped whenever what [`PlanReader::plan`] gives changes.
    pub fn revision(&self) -> u32 {
        self.revision
    }

    /// Forget everything: the vehicle restarted or another took its place.
    pub fn reset(&mut self) {
        let had =
            self.lists.iter().any(|l| !l.items.is_empty()) || self.params != FenceParams::default();
        *self = PlanReader {
            revision: self.revision + u32::from(had),
            ..PlanReader::new(self.me)
        };
    }

    /// A message from the vehicle (`from`: its system and component): what to send back.
    pub fn handle(&mut self, from: (u8, u8), msg: &MavMessage, now: Instant) -> Vec<MavMessage> {
        self.vehicle.get_or_insert(from);
        let mut out = Vec::new();
        match msg {
            MavMessage::MISSION_CURRENT(c) => {
                self.lists[0].latest_id = Some(c.mission_id);
                self.lists[1].latest_id = Some(c.fence_id);
            }
            MavMessage::MISSION_COUNT(c) if self.for_me(c.target_system, c.target_component) => {
                self.on_count(c, now, &mut out)
            }
            MavMessage::MISSION_ITEM_INT(i) if self.for_me(i.target_system, i.target_component) => {
                self.on_item(i, now, &mut out)
            }
            MavMessage::PARAM_VALUE(p) if self.params.take(p) => self.revision += 1,
            _ => {}
        }
        out.extend(self.poll(now));
        out
    }

    /// Requests due at `now`: a download started, a request re-sent, the parameters read.
    pub fn poll(&mut self, now: Instant) -> Vec<MavMessage> {
        let Some(vehicle) = self.vehicle else {
            return Vec::new();
        };
        let mut out = Vec::new();
        if self
            .params_asked
            .is_none_or(|t| now.duration_since(t) >= PARAMS_EVERY)
        {
            self.params_asked = Some(now);
            out.extend(FENCE_PARAMS.iter().map(|name| {
                MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system: vehicle.0,
                    target_component: vehicle.1,
                    param_id: (*name).into(),
                })
            }));
        }
        let busy = self.lists.iter().any(|l| l.download.is_some());
        if let Some(k) = (0..2).find(|&k| !busy && self.lists[k].wanted(now)) {
            self.lists[k].download = Some(Download {
                count: None,
                items: Vec::new(),
                asked_at: now,
                retries: 0,
            });
            out.push(self.request(k, vehicle));
        }
        for k in 0..2 {
            self.retry(k, vehicle, now, &mut out);
        }
        out
    }

    /// Re-sends list `k`'s last request after the protocol's timeout, or gives up.
    fn retry(&mut self, k: usize, vehicle: (u8, u8), now: Instant, out: &mut Vec<MavMessage>) {
        let list = &mut self.lists[k];
        let Some(d) = &mut list.download else { return };
        if now.duration_since(d.asked_at) < Duration::from_micros(ITEM_TIMEOUT_US) {
            return;
        }
        if d.retries >= ITEM_RETRIES {
            tracing::debug!(
                "3-D view: the vehicle stopped answering the {:?} download",
                list.kind
            );
            list.download = None;
            list.not_before = Some(now + BACKOFF);
            return;
        }
        d.retries += 1;
        d.asked_at = now;
        out.push(self.request(k, vehicle));
    }

    /// What list `k`'s download asks for next: the list, or its next item.
    fn request(&self, k: usize, vehicle: (u8, u8)) -> MavMessage {
        let list = &self.lists[k];
        match &list.download {
            Some(Download {
                count: Some(_),
                items,
                ..
            }) => MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: items.len() as u16,
                target_system: vehicle.0,
                target_component: vehicle.1,
                mission_type: list.kind,
            }),
            _ => MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                target_system: vehicle.0,
                target_component: vehicle.1,
                mission_type: list.kind,
            }),
        }
    }

    fn for_me(&self, system: u8, component: u8) -> bool {
        (system, component) == self.me
    }

    fn list_of(&self, kind: MavMissionType) -> Option<usize> {
        self.lists
            .iter()
            .position(|l| l.kind == kind && l.download.is_some())
    }

    fn on_count(&mut self, c: &MISSION_COUNT_DATA, now: Instant, out: &mut Vec<MavMessage>) {
        let Some(k) = self.list_of(c.mission_type) else {
            return;
        };
        let Some(d) = self.lists[k].download.as_mut() else {
            return;
        };
        if d.count.is_some() {
            return;
        }
        if usize::from(c.count) > STORE_KINDS[k].cap() {
            // More items than an autopilot keeps: not asked for one by one.
            tracing::debug!(
                "3-D view: a {:?} of {} items refused",
                c.mission_type,
                c.count
            );
            self.lists[k].download = None;
            self.lists[k].not_before = Some(now + BACKOFF);
            return;
        }
        d.count = Some((c.count, c.opaque_id));
        d.asked_at = now;
        d.retries = 0;
        self.next(k, out);
    }

    fn on_item(&mut self, i: &MISSION_ITEM_INT_DATA, now: Instant, out: &mut Vec<MavMessage>) {
        let Some(k) = self.list_of(i.mission_type) else {
            return;
        };
        let Some(d) = self.lists[k].download.as_mut() else {
            return;
        };
        if d.count.is_none() || usize::from(i.seq) != d.items.len() {
            return;
        }
        d.items.push(item_of(i));
        d.asked_at = now;
        d.retries = 0;
        self.next(k, out);
    }

    /// After a count or an item: the next item asked for, or the list complete.
    fn next(&mut self, k: usize, out: &mut Vec<MavMessage>) {
        let Some(vehicle) = self.vehicle else { return };
        let list = &mut self.lists[k];
        let Some(Download {
            count: Some((n, id)),
            items,
            ..
        }) = &list.download
        else {
            return;
        };
        if items.len() < usize::from(*n) {
            out.push(self.request(k, vehicle));
            return;
        }
        let (id, items) = (*id, items.clone());
        out.push(MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: vehicle.0,
            target_component: vehicle.1,
            mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
            mission_type: list.kind,
            opaque_id: id,
        }));
        list.download = None;
        list.not_before = None;
        // A vehicle without plan ids (0) is taken to have what its MISSION_CURRENT said.
        list.shown_id = Some(if id == 0 {
            list.latest_id.unwrap_or(0)
        } else {
            id
        });
        if list.items != items {
            list.items = items;
            self.revision += 1;
        }
    }

    /// The plan as the page draws it, NED about `home` (the plant's home, which the view's
    /// positions are relative to).
    pub fn plan(&self, home: &GeoPoint) -> Plan {
        let [mission, fence] = [&self.lists[0].items, &self.lists[1].items];
        shape(self.revision, mission, fence, &self.params, home)
    }
}

/// A plan read off a recorded link (a `.tlog`): the lists the vehicle sent whoever downloaded
/// them (the last complete one of each), the fence parameters it reported, and the place its
/// positions are about (GPS_GLOBAL_ORIGIN, else HOME_POSITION, else the mission's home slot).
#[derive(Debug, Default)]
pub struct PlanLog {
    /// Per list: the items of the download under way, by seq.
    partial: [Vec<Option<Item>>; 2],
    lists: [Vec<Item>; 2],
    params: FenceParams,
    origin: Option<GeoPoint>,
    home: Option<GeoPoint>,
}

impl PlanLog {
    /// One message of the vehicle's.
    pub fn observe(&mut self, msg: &MavMessage) {
        let list = |t: MavMissionType| match t {
            MavMissionType::MAV_MISSION_TYPE_MISSION => Some(0),
            MavMissionType::MAV_MISSION_TYPE_FENCE => Some(1),
            _ => None,
        };
        match msg {
            MavMessage::MISSION_COUNT(c) => {
                if let Some(k) = list(c.mission_type) {
                    // A hostile count is held to what the store keeps.
                    let cap = STORE_KINDS[k].cap();
                    self.partial[k] = vec![None; usize::from(c.count).min(cap)];
                    if c.count == 0 {
                        self.lists[k].clear();
                    }
                }
            }
            MavMessage::MISSION_ITEM_INT(i) => {
                let Some(k) = list(i.mission_type) else {
                    return;
                };
                let Some(slot) = self.partial[k].get_mut(usize::from(i.seq)) else {
                    return;
                };
                *slot = Some(item_of(i));
                if self.partial[k].iter().all(Option::is_some) {
                    self.lists[k] = self.partial[k].iter().flatten().copied().collect();
                }
            }
            MavMessage::PARAM_VALUE(p) => {
                self.params.take(p);
            }
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                self.origin = Some(geo(o.latitude, o.longitude, o.altitude));
            }
            MavMessage::HOME_POSITION(h) => {
                self.home = Some(geo(h.latitude, h.longitude, h.altitude));
            }
            _ => {}
        }
    }

    /// The plan (revision 1), or none when nothing places it.
    pub fn plan(&self) -> Plan {
        let [mission, fence] = [&self.lists[0], &self.lists[1]];
        let slot = mission
            .first()
            .filter(|h| is_global(h.frame) && !(h.x == 0 && h.y == 0))
            .map(|h| geo(h.x, h.y, (f64::from(h.z) * 1e3) as i32));
        match self.origin.or(self.home).or(slot) {
            Some(about) => shape(1, mission, fence, &self.params, &about),
            None => Plan::default(),
        }
    }
}

/// A point from MAVLink's degrees × 10⁷ and millimetres.
fn geo(lat_e7: i32, lon_e7: i32, alt_mm: i32) -> GeoPoint {
    GeoPoint {
        latitude_deg: f64::from(lat_e7) * 1e-7,
        longitude_deg: f64::from(lon_e7) * 1e-7,
        altitude_m: f64::from(alt_mm) * 1e-3,
    }
}

/// The plan the page draws from a mission and a fence list and the fence parameters, NED about
/// `home`.
fn shape(
    revision: u32,
    mission: &[Item],
    fence: &[Item],
    params: &FenceParams,
    home: &GeoPoint,
) -> Plan {
    Plan {
        revision,
        waypoints_ned_m: waypoints(mission, home),
        fence: fence_shape(fence, params, home),
    }
}

fn fence_shape(items: &[Item], params: &FenceParams, home: &GeoPoint) -> FenceShape {
    let [enable, kind, radius, alt_max] = params.0;
    let enabled = enable.is_some_and(|v| v >= 0.5);
    let kind = kind.map_or(0, |v| v as u8);
    let mut shape = FenceShape {
        enabled,
        home_radius_m: radius
            .filter(|r| enabled && kind & FENCE_TYPE_CIRCLE != 0 && *r > 0.0)
            .map(f64::from),
        alt_max_m: alt_max
            .filter(|a| enabled && kind & FENCE_TYPE_ALT_MAX != 0 && *a > 0.0)
            .map(f64::from),
        ..FenceShape::default()
    };
    // The vehicle checked its zones on upload; a log or a link may still carry what no
    // drawing can place.
    let finite = |v: &nalgebra::Vector2<f64>| v.x.is_finite() && v.y.is_finite();
    for zone in Zones::from_items(items, home).zones() {
        match zone {
            Zone::Polygon { vertices, .. } if !vertices.iter().all(finite) => {}
            Zone::Circle { centre, radius, .. } if !(finite(centre) && *radius > 0.0) => {}
            Zone::Polygon {
                inclusion,
                vertices,
            } => shape.polygons.push(FencePolygon {
                inclusion: *inclusion,
                vertices_ne_m: vertices.iter().map(|v| [v.x, v.y]).collect(),
            }),
            Zone::Circle {
                inclusion,
                centre,
                radius,
            } => shape.circles.push(FenceCircle {
                inclusion: *inclusion,
                centre_ne_m: [centre.x, centre.y],
                radius_m: *radius,
            }),
        }
    }
    shape
}

/// The mission's places, NED about `home`, m, in flying order: its navigation items after
/// home's slot, as ArduCopter reads a location (latitude and longitude 0 or a frame that is not
/// global: where the last one was; an AMSL frame's height from `home`'s altitude). RTL goes back
/// over home at the height it was flown at.
fn waypoints(items: &[Item], home: &GeoPoint) -> Vec<[f64; 3]> {
    let mut out: Vec<[f64; 3]> = Vec::new();
    for it in items.iter().skip(1) {
        let last = out.last().copied().unwrap_or([0.0, 0.0, 0.0]);
        let point = match it.command {
            cmd::NAV_RETURN_TO_LAUNCH => [0.0, 0.0, last[2]],
            c if places(c) => {
                let [n, e] = if is_global(it.frame) && !(it.x == 0 && it.y == 0) {
                    let p = GeoPoint {
                        latitude_deg: f64::from(it.x) * 1e-7,
                        longitude_deg: f64::from(it.y) * 1e-7,
                        altitude_m: home.altitude_m,
                    };
                    let ne = p.ned_from(home);
                    [ne.x, ne.y]
                } else {
                    [last[0], last[1]]
                };
                let amsl = it.frame == MavFrame::MAV_FRAME_GLOBAL as u8
                    || it.frame == MavFrame::MAV_FRAME_GLOBAL_INT as u8;
                let up = f64::from(it.z) - if amsl { home.altitude_m } else { 0.0 };
                let down = if it.z == 0.0 && it.command != cmd::NAV_LAND {
                    last[2]
                } else {
                    -up
                };
                [
                    n,
                    e,
                    if it.command == cmd::NAV_LAND {
                        0.0
                    } else {
                        down
                    },
                ]
            }
            _ => continue,
        };
        if point.iter().all(|v| v.is_finite()) {
            out.push(point);
        }
    }
    out
}

/// The navigation commands that go to a place.
fn places(command: u16) -> bool {
    matches!(
        command,
        cmd::NAV_WAYPOINT
            | cmd::NAV_SPLINE_WAYPOINT
            | cmd::NAV_TAKEOFF
            | cmd::NAV_LAND
            | cmd::NAV_LOITER_UNLIM
            | cmd::NAV_LOITER_TIME
            | cmd::NAV_LOITER_TURNS
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        MISSION_CURRENT_DATA, MavCmd, MavParamType, PARAM_VALUE_DATA,
    };

    const ME: (u8, u8) = (255, 190);
    const VEHICLE: (u8, u8) = (1, 1);
    const HOME: GeoPoint = GeoPoint::CMAC;
    /// 10⁻⁷ degree of latitude, m.
    const M_PER_E7: f64 = 0.011_131_9;

    fn item(
        command: MavCmd,
        frame: MavFrame,
        p1: f32,
        north_m: f64,
        east_m: f64,
        z: f32,
    ) -> MISSION_ITEM_INT_DATA {
        let lat = (HOME.latitude_deg * 1e7 + north_m / M_PER_E7).round() as i32;
        let lon_scale = HOME.latitude_deg.to_radians().cos();
        let lon = (HOME.longitude_deg * 1e7 + east_m / (M_PER_E7 * lon_scale)).round() as i32;
        MISSION_ITEM_INT_DATA {
            param1: p1,
            x: if north_m == 0.0 && east_m == 0.0 {
                0
            } else {
                lat
            },
            y: if north_m == 0.0 && east_m == 0.0 {
                0
            } else {
                lon
            },
            z,
            command,
            frame,
            autocontinue: 1,
            target_system: ME.0,
            target_component: ME.1,
            ..Default::default()
        }
    }

    /// A scripted vehicle: its lists and plan ids, answering the mission protocol.
    struct Vehicle {
        lists: [Vec<MISSION_ITEM_INT_DATA>; 2],
        ids: [u32; 2],
        /// Answers dropped from the front (a lossy link).
        drop: usize,
        silent: bool,
        asked: Vec<MavMessage>,
    }

    impl Vehicle {
        fn new() -> Vehicle {
            let rel = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
            let mission = vec![
                item(
                    MavCmd::MAV_CMD_NAV_WAYPOINT,
                    MavFrame::MAV_FRAME_GLOBAL_INT,
                    0.0,
                    1.0,
                    1.0,
                    584.0,
                ),
                item(MavCmd::MAV_CMD_NAV_TAKEOFF, rel, 0.0, 0.0, 0.0, 10.0),
                item(MavCmd::MAV_CMD_NAV_WAYPOINT, rel, 0.0, 50.0, 0.0, 10.0),
                item(
                    MavCmd::MAV_CMD_NAV_WAYPOINT,
                    MavFrame::MAV_FRAME_GLOBAL_INT,
                    0.0,
                    50.0,
                    30.0,
                    600.0,
                ),
                item(
                    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
                    rel,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ),
            ];
            let g = MavFrame::MAV_FRAME_GLOBAL;
            let v = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
            let fence = vec![
                item(v, g, 3.0, 100.0, -100.0, 0.0),
                item(v, g, 3.0, 100.0, 100.0, 0.0),
                item(v, g, 3.0, -100.0, 0.0, 0.0),
                item(
                    MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                    g,
                    8.0,
                    20.0,
                    20.0,
                    0.0,
                ),
            ];
            Vehicle {
                lists: [mission, fence],
                ids: [11, 22],
                drop: 0,
                silent: false,
                asked: Vec::new(),
            }
        }

        fn kind(t: MavMissionType) -> usize {
            usize::from(t == MavMissionType::MAV_MISSION_TYPE_FENCE)
        }

        fn answer(&mut self, m: &MavMessage) -> Option<MavMessage> {
            self.asked.push(m.clone());
            let reply = match m {
                MavMessage::MISSION_REQUEST_LIST(r) => {
                    let k = Self::kind(r.mission_type);
                    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                        count: self.lists[k].len() as u16,
                        target_system: ME.0,
                        target_component: ME.1,
                        mission_type: r.mission_type,
                        opaque_id: self.ids[k],
                    })
                }
                MavMessage::MISSION_REQUEST_INT(r) => {
                    let k = Self::kind(r.mission_type);
                    let mut it = self.lists[k].get(usize::from(r.seq))?.clone();
                    it.seq = r.seq;
                    it.mission_type = r.mission_type;
                    MavMessage::MISSION_ITEM_INT(it)
                }
                _ => return None,
            };
            if self.silent {
                return None;
            }
            if self.drop > 0 {
                self.drop -= 1;
                return None;
            }
            Some(reply)
        }

        fn current(&self) -> MavMessage {
            MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                mission_id: self.ids[0],
                fence_id: self.ids[1],
                ..Default::default()
            })
        }

        fn requests_of(&self, pred: fn(&MavMessage) -> bool) -> usize {
            self.asked.iter().filter(|m| pred(m)).count()
        }
    }

    /// The vehicle's MISSION_CURRENT to the reader and every exchange it starts, polling every
    /// 100 ms for `seconds` of the reader's time from `t`.
    fn run(r: &mut PlanReader, v: &mut Vehicle, t: &mut Instant, seconds: f64) {
        let mut pending: Vec<MavMessage> = r.handle(VEHICLE, &v.current(), *t);
        let end = *t + Duration::from_secs_f64(seconds);
        while *t < end {
            while let Some(out) = pending.pop() {
                if let Some(reply) = v.answer(&out) {
                    pending.extend(r.handle(VEHICLE, &reply, *t));
                }
            }
            *t += Duration::from_millis(100);
            pending.extend(r.poll(*t));
        }
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 0.2)
    }

    #[test]
    fn the_mission_and_fence_are_downloaded_and_again_only_when_a_plan_id_changes() {
        let (mut r, mut v, mut t) = (PlanReader::new(ME), Vehicle::new(), Instant::now());
        run(&mut r, &mut v, &mut t, 1.0);
        let plan = r.plan(&HOME);
        let w = &plan.waypoints_ned_m;
        assert_eq!(w.len(), 4, "{w:?}");
        assert!(close(w[0], [0.0, 0.0, -10.0]), "take-off above home: {w:?}");
        assert!(close(w[1], [50.0, 0.0, -10.0]), "{w:?}");
        assert!(
            close(w[2], [50.0, 30.0, -16.0]),
            "AMSL 600 m is 16 m over home: {w:?}"
        );
        assert!(close(w[3], [0.0, 0.0, -16.0]), "RTL over home: {w:?}");
        let f = &plan.fence;
        assert_eq!(f.polygons.len(), 1);
        assert!(f.polygons[0].inclusion);
        assert!((f.polygons[0].vertices_ne_m[1][1] - 100.0).abs() < 0.2);
        assert_eq!(f.circles.len(), 1);
        assert!(!f.circles[0].inclusion && f.circles[0].radius_m == 8.0);
        assert!(plan.revision > 0);
        let lists =
            |v: &Vehicle| v.requests_of(|m| matches!(m, MavMessage::MISSION_REQUEST_LIST(_)));
        let acks = v.requests_of(|m| matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED));
        assert_eq!(
            (lists(&v), acks),
            (2, 2),
            "each list once, each acknowledged"
        );

        // The same ids: nothing downloaded again.
        let revision = r.revision();
        run(&mut r, &mut v, &mut t, 1.0);
        assert_eq!((lists(&v), r.revision()), (2, revision));

        // An upload elsewhere: a new mission id, only the mission downloaded again.
        v.lists[0].truncate(3);
        v.ids[0] = 12;
        run(&mut r, &mut v, &mut t, 1.0);
        assert_eq!(lists(&v), 3);
        assert_eq!(r.plan(&HOME).waypoints_ned_m.len(), 2);
        assert!(r.revision() > revision);
    }

    #[test]
    fn a_lost_answer_is_asked_again_and_a_silent_vehicle_is_given_up_then_retried() {
        let (mut r, mut v, mut t) = (PlanReader::new(ME), Vehicle::new(), Instant::now());
        v.drop = 2; // the first MISSION_COUNT and the first item
        run(&mut r, &mut v, &mut t, 5.0);
        assert_eq!(
            r.plan(&HOME).waypoints_ned_m.len(),
            4,
            "the download survived the losses"
        );

        let (mut r, mut v) = (PlanReader::new(ME), Vehicle::new());
        v.silent = true;
        // 1 request and 5 re-sends 1.5 s apart, then 5 s of rest (the fence is asked meanwhile).
        run(&mut r, &mut v, &mut t, 10.0);
        let lists = |v: &Vehicle| {
            v.requests_of(|m| {
                matches!(m, MavMessage::MISSION_REQUEST_LIST(l)
                    if l.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION)
            })
        };
        assert_eq!(lists(&v), 1 + usize::from(ITEM_RETRIES));
        v.silent = false;
        run(&mut r, &mut v, &mut t, 6.0);
        assert_eq!(
            r.plan(&HOME).waypoints_ned_m.len(),
            4,
            "asked again after the rest"
        );
    }

    #[test]
    fn a_count_beyond_the_stores_and_a_zone_no_drawing_can_place_are_left_out() {
        let (mut r, mut v, mut t) = (PlanReader::new(ME), Vehicle::new(), Instant::now());
        v.lists[0] = vec![v.lists[0][0].clone(); 60_000];
        v.lists[1][3].param1 = f32::NAN;
        run(&mut r, &mut v, &mut t, 3.0);
        let items = v.requests_of(|m| {
            matches!(m, MavMessage::MISSION_REQUEST_INT(i)
            if i.mission_type == MavMissionType::MAV_MISSION_TYPE_MISSION)
        });
        assert_eq!(items, 0, "no item of the 60,000 asked for");
        let plan = r.plan(&HOME);
        assert!(plan.waypoints_ned_m.is_empty());
        assert_eq!(
            (plan.fence.polygons.len(), plan.fence.circles.len()),
            (1, 0)
        );
    }

    #[test]
    fn the_fence_parameters_add_the_circle_about_home_and_the_ceiling_when_enabled() {
        let mut r = PlanReader::new(ME);
        let t = Instant::now();
        let param = |name: &str, v: f32| {
            MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                param_value: v,
                param_count: 1,
                param_index: 0,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            })
        };
        let asked = r.handle(VEHICLE, &param("FENCE_TYPE", 3.0), t);
        assert_eq!(
            asked
                .iter()
                .filter(|m| matches!(m, MavMessage::PARAM_REQUEST_READ(_)))
                .count(),
            4,
            "the four parameters read"
        );
        for (n, v) in [
            ("FENCE_RADIUS", 80.0),
            ("FENCE_ALT_MAX", 40.0),
            ("FENCE_ENABLE", 0.0),
        ] {
            r.handle(VEHICLE, &param(n, v), t);
        }
        let off = r.plan(&HOME).fence;
        assert_eq!(
            (off.enabled, off.home_radius_m, off.alt_max_m),
            (false, None, None)
        );
        let before = r.revision();
        r.handle(VEHICLE, &param("FENCE_ENABLE", 1.0), t);
        let on = r.plan(&HOME).fence;
        assert_eq!(
            (on.enabled, on.home_radius_m, on.alt_max_m),
            (true, Some(80.0), Some(40.0))
        );
        assert_eq!(r.revision(), before + 1);
        r.handle(VEHICLE, &param("FENCE_RADIUS", f32::NAN), t);
        assert_eq!(
            r.plan(&HOME).fence.home_radius_m,
            Some(80.0),
            "a NaN is not taken"
        );
        r.reset();
        assert_eq!(
            r.plan(&HOME).fence,
            FenceShape::default(),
            "a new vehicle: nothing known"
        );
        assert!(r.revision() > before + 1);
    }
}
