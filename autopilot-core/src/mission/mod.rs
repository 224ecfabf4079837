//! The mission store (docs/autopilot-core.md, Missions): three lists, MISSION, FENCE and RALLY,
//! as MAVLink mission items, every one checked before it is kept. Item 0 of MISSION is home's
//! slot, as ArduPilot's: a download gives the current home there and an upload's item 0 is not
//! stored. A list is replaced whole ([`Store::replace`]) or not at all, so an interrupted or
//! refused upload leaves the old one. Plain data: no clock, no file; the shell stores
//! [`Store::file_text`] and hands back what it read to [`Store::from_file`].
//!
//! [`wpl`] and [`plan`] read and write the mission files of MAVProxy / Mission Planner
//! (`QGC WPL 110`) and QGroundControl (`.plan`).

// The *_INT frames are deprecated in the XML; QGC and MAVProxy still send them.
#![allow(deprecated)]

pub mod auto;
pub mod plan;
pub mod wpl;

pub use plan::MissionSet;

use mavlink::dialects::ardupilotmega::{MavCmd, MavFrame, MavMissionResult};

/// ArduPilot keeps as many items as its storage holds; these caps keep the store bounded
/// (MISSION counts home).
pub const MISSION_CAP: usize = 700;
/// Fence items at most (vertices, circles, the return point).
pub const FENCE_CAP: usize = 200;
/// Rally points at most.
pub const RALLY_CAP: usize = 100;

/// One of the three lists (MAV_MISSION_TYPE).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MissionType {
    /// MAV_MISSION_TYPE_MISSION (0): what AUTO flies, item 0 home.
    Mission,
    /// MAV_MISSION_TYPE_FENCE (1).
    Fence,
    /// MAV_MISSION_TYPE_RALLY (2).
    Rally,
}

impl MissionType {
    /// The three, in wire order.
    pub const ALL: [MissionType; 3] =
        [MissionType::Mission, MissionType::Fence, MissionType::Rally];

    /// The MAV_MISSION_TYPE value.
    pub fn wire(self) -> u8 {
        self as u8
    }

    /// From a MAV_MISSION_TYPE value (ALL, 255, and others: None).
    pub fn of_wire(v: u8) -> Option<MissionType> {
        Self::ALL.get(usize::from(v)).copied()
    }

    /// Lower-case name, for texts and the store file.
    pub fn name(self) -> &'static str {
        match self {
            MissionType::Mission => "mission",
            MissionType::Fence => "fence",
            MissionType::Rally => "rally",
        }
    }

    /// Items the list holds at most.
    pub fn cap(self) -> usize {
        match self {
            MissionType::Mission => MISSION_CAP,
            MissionType::Fence => FENCE_CAP,
            MissionType::Rally => RALLY_CAP,
        }
    }
}

/// One mission item as MISSION_ITEM_INT carries it (seq is its index in the list).
#[derive(Debug, Clone, Copy)]
pub struct Item {
    /// MAV_CMD.
    pub command: u16,
    /// MAV_FRAME.
    pub frame: u8,
    /// param1..param4 (NaN only where [`check_item`] allows it: a yaw "unchanged").
    pub params: [f32; 4],
    /// Latitude, degrees × 10⁷ in a global frame; param5 otherwise.
    pub x: i32,
    /// Longitude, degrees × 10⁷ in a global frame; param6 otherwise.
    pub y: i32,
    /// Altitude, m (AMSL or above home, as `frame` says); param7.
    pub z: f32,
    /// Continue to the next item when this one completes.
    pub autocontinue: bool,
}

/// Equal when every field is the same bit pattern: a NaN yaw equals itself, so a round trip
/// can be asserted.
impl PartialEq for Item {
    fn eq(&self, o: &Item) -> bool {
        self.command == o.command
            && self.frame == o.frame
            && self.params.map(f32::to_bits) == o.params.map(f32::to_bits)
            && self.x == o.x
            && self.y == o.y
            && self.z.to_bits() == o.z.to_bits()
            && self.autocontinue == o.autocontinue
    }
}

impl Item {
    /// A NAV_WAYPOINT at a point (frame GLOBAL, z AMSL): home's slot.
    pub fn home(lat_e7: i32, lon_e7: i32, alt_m: f32) -> Item {
        Item {
            command: cmd::NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL as u8,
            params: [0.0; 4],
            x: lat_e7,
            y: lon_e7,
            z: alt_m,
            autocontinue: true,
        }
    }
}

/// MAV_CMD numbers the store knows.
pub mod cmd {
    use mavlink::dialects::ardupilotmega::MavCmd as C;
    pub const NAV_WAYPOINT: u16 = C::MAV_CMD_NAV_WAYPOINT as u16;
    pub const NAV_LOITER_UNLIM: u16 = C::MAV_CMD_NAV_LOITER_UNLIM as u16;
    pub const NAV_LOITER_TURNS: u16 = C::MAV_CMD_NAV_LOITER_TURNS as u16;
    pub const NAV_LOITER_TIME: u16 = C::MAV_CMD_NAV_LOITER_TIME as u16;
    pub const NAV_RETURN_TO_LAUNCH: u16 = C::MAV_CMD_NAV_RETURN_TO_LAUNCH as u16;
    pub const NAV_LAND: u16 = C::MAV_CMD_NAV_LAND as u16;
    pub const NAV_TAKEOFF: u16 = C::MAV_CMD_NAV_TAKEOFF as u16;
    pub const NAV_SPLINE_WAYPOINT: u16 = C::MAV_CMD_NAV_SPLINE_WAYPOINT as u16;
    pub const CONDITION_DELAY: u16 = C::MAV_CMD_CONDITION_DELAY as u16;
    pub const CONDITION_YAW: u16 = C::MAV_CMD_CONDITION_YAW as u16;
    pub const DO_JUMP: u16 = C::MAV_CMD_DO_JUMP as u16;
    pub const DO_CHANGE_SPEED: u16 = C::MAV_CMD_DO_CHANGE_SPEED as u16;
    pub const DO_SET_HOME: u16 = C::MAV_CMD_DO_SET_HOME as u16;
    pub const FENCE_RETURN_POINT: u16 = C::MAV_CMD_NAV_FENCE_RETURN_POINT as u16;
    pub const FENCE_POLYGON_INCLUSION: u16 = C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION as u16;
    pub const FENCE_POLYGON_EXCLUSION: u16 = C::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION as u16;
    pub const FENCE_CIRCLE_INCLUSION: u16 = C::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION as u16;
    pub const FENCE_CIRCLE_EXCLUSION: u16 = C::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION as u16;
    pub const NAV_RALLY_POINT: u16 = C::MAV_CMD_NAV_RALLY_POINT as u16;
}

/// How a command uses its item: needs a point (a global frame), and whether param4 is a yaw
/// that NaN leaves unchanged (MAVLink's convention; QGC sends NaN there).
#[derive(Clone, Copy)]
struct Shape {
    command: MavCmd,
    positional: bool,
    nan_yaw: bool,
}

const fn shape(command: MavCmd, positional: bool, nan_yaw: bool) -> Shape {
    Shape {
        command,
        positional,
        nan_yaw,
    }
}

/// What each list takes: the commands the vehicle flies (ArduCopter's subset the issue names;
/// NAV_SPLINE_WAYPOINT is not flown, so it is refused).
fn shapes(kind: MissionType) -> &'static [Shape] {
    use MavCmd::*;
    const MISSION: &[Shape] = &[
        shape(MAV_CMD_NAV_TAKEOFF, false, true),
        shape(MAV_CMD_NAV_WAYPOINT, true, true),
        shape(MAV_CMD_NAV_LOITER_TIME, true, false),
        shape(MAV_CMD_NAV_LOITER_TURNS, true, false),
        shape(MAV_CMD_NAV_LOITER_UNLIM, true, true),
        shape(MAV_CMD_NAV_RETURN_TO_LAUNCH, false, false),
        shape(MAV_CMD_NAV_LAND, false, true),
        shape(MAV_CMD_DO_CHANGE_SPEED, false, false),
        shape(MAV_CMD_DO_JUMP, false, false),
        shape(MAV_CMD_DO_SET_HOME, false, false),
        shape(MAV_CMD_CONDITION_DELAY, false, false),
        shape(MAV_CMD_CONDITION_YAW, false, false),
    ];
    const FENCE: &[Shape] = &[
        shape(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, true, false),
        shape(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, true, false),
        shape(MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, true, false),
        shape(MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, true, false),
        shape(MAV_CMD_NAV_FENCE_RETURN_POINT, true, false),
    ];
    const RALLY: &[Shape] = &[shape(MAV_CMD_NAV_RALLY_POINT, true, false)];
    match kind {
        MissionType::Mission => MISSION,
        MissionType::Fence => FENCE,
        MissionType::Rally => RALLY,
    }
}

/// The MAV_CMD of a stored item's command (every stored command is in the dialect).
pub fn command_enum(kind: MissionType, command: u16) -> Option<MavCmd> {
    shapes(kind)
        .iter()
        .find(|s| s.command as u16 == command)
        .map(|s| s.command)
}

/// A command's name without the MAV_CMD_ prefix (any the dialect knows), or its number.
pub fn command_name(command: u16) -> String {
    use num_traits::FromPrimitive;
    MavCmd::from_u16(command).map_or_else(
        || command.to_string(),
        |c| format!("{c:?}").trim_start_matches("MAV_CMD_").to_owned(),
    )
}

/// Frames an item may use; the terrain frames are refused (no terrain data).
const FRAMES: [MavFrame; 5] = [
    MavFrame::MAV_FRAME_GLOBAL,
    MavFrame::MAV_FRAME_MISSION,
    MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MavFrame::MAV_FRAME_GLOBAL_INT,
    MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
];

/// The MAV_FRAME of a stored frame.
pub fn frame_enum(frame: u8) -> Option<MavFrame> {
    FRAMES.iter().copied().find(|f| *f as u8 == frame)
}

/// x and y are a latitude and longitude × 10⁷ in this frame.
pub fn is_global(frame: u8) -> bool {
    frame_enum(frame).is_some_and(|f| f != MavFrame::MAV_FRAME_MISSION)
}

/// Why an item or a list was refused: the protocol's result and a text for the STATUSTEXT.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// MISSION_ACK's result.
    pub result: MavMissionResult,
    /// What is wrong, naming the item.
    pub why: String,
}

fn refuse(result: MavMissionResult, why: String) -> Refusal {
    Refusal { result, why }
}

/// One item on its own: a command this list takes, a frame the vehicle flies, finite
/// parameters (NaN only as an unchanged yaw), a point on the Earth.
pub fn check_item(kind: MissionType, seq: usize, it: &Item) -> Result<(), Refusal> {
    use MavMissionResult::*;
    let Some(shape) = shapes(kind).iter().find(|s| s.command as u16 == it.command) else {
        return Err(refuse(
            MAV_MISSION_UNSUPPORTED,
            format!(
                "{} item {seq}: command {} not supported",
                kind.name(),
                command_name(it.command)
            ),
        ));
    };
    let name = command_name(it.command);
    if frame_enum(it.frame).is_none() || (shape.positional && !is_global(it.frame)) {
        return Err(refuse(
            MAV_MISSION_UNSUPPORTED_FRAME,
            format!(
                "{} item {seq} ({name}): frame {} not supported",
                kind.name(),
                it.frame
            ),
        ));
    }
    const PARAM_RESULTS: [MavMissionResult; 4] = [
        MAV_MISSION_INVALID_PARAM1,
        MAV_MISSION_INVALID_PARAM2,
        MAV_MISSION_INVALID_PARAM3,
        MAV_MISSION_INVALID_PARAM4,
    ];
    for (i, p) in it.params.iter().enumerate() {
        let nan_ok = i == 3 && shape.nan_yaw && p.is_nan();
        if !p.is_finite() && !nan_ok {
            return Err(refuse(
                PARAM_RESULTS[i],
                format!("{} item {seq} ({name}): param{} is {p}", kind.name(), i + 1),
            ));
        }
    }
    if kind == MissionType::Mission {
        check_flyable(seq, it)?;
    }
    if !it.z.is_finite() || it.z.abs() > 100_000.0 {
        return Err(refuse(
            MAV_MISSION_INVALID_PARAM7,
            format!("{} item {seq} ({name}): altitude {} m", kind.name(), it.z),
        ));
    }
    if is_global(it.frame) {
        if it.x.unsigned_abs() > 900_000_000 {
            return Err(refuse(
                MAV_MISSION_INVALID_PARAM5_X,
                format!(
                    "{} item {seq} ({name}): latitude {} out of range",
                    kind.name(),
                    f64::from(it.x) * 1e-7
                ),
            ));
        }
        if it.y.unsigned_abs() > 1_800_000_000 {
            return Err(refuse(
                MAV_MISSION_INVALID_PARAM6_Y,
                format!(
                    "{} item {seq} ({name}): longitude {} out of range",
                    kind.name(),
                    f64::from(it.y) * 1e-7
                ),
            ));
        }
    }
    Ok(())
}

/// What AUTO (`auto.rs`) cannot fly, refused at upload so nothing accepted is skipped: the
/// parameters of each command as ArduCopter reads them.
fn check_flyable(seq: usize, it: &Item) -> Result<(), Refusal> {
    use MavMissionResult::*;
    let p = it.params;
    let name = command_name(it.command);
    let bad = |i: usize, what: &str| {
        let result = [
            MAV_MISSION_INVALID_PARAM1,
            MAV_MISSION_INVALID_PARAM2,
            MAV_MISSION_INVALID_PARAM3,
            MAV_MISSION_INVALID_PARAM4,
        ][i];
        Err(refuse(
            result,
            format!(
                "mission item {seq} ({name}): param{} {} {what}",
                i + 1,
                p[i]
            ),
        ))
    };
    let unsupported = |why: String| {
        Err(refuse(
            MAV_MISSION_UNSUPPORTED,
            format!("mission item {seq} ({name}): {why}"),
        ))
    };
    match it.command {
        cmd::NAV_WAYPOINT if p[0] < 0.0 => bad(0, "s: a hold time is not negative"),
        cmd::NAV_WAYPOINT if p[1] < 0.0 => bad(1, "m: an acceptance radius is not negative"),
        cmd::NAV_LOITER_TIME if p[0] < 0.0 => bad(0, "s: a loiter time is not negative"),
        cmd::NAV_LOITER_TURNS if p[0] < 0.0 => bad(0, "turns: not negative"),
        cmd::NAV_LOITER_TURNS if p[2].abs() > 1000.0 => bad(2, "m: radius above 1000 m"),
        cmd::CONDITION_DELAY if p[0] < 0.0 => bad(0, "s: a delay is not negative"),
        cmd::CONDITION_YAW if !(0.0..=360.0).contains(&p[0]) => bad(0, "deg: 0 to 360"),
        cmd::CONDITION_YAW if p[1] < 0.0 => bad(1, "deg/s: not negative"),
        cmd::CONDITION_YAW if p[3] != 0.0 && p[3] != 1.0 => bad(3, "(0 absolute, 1 relative)"),
        // Climb and descent speeds (speed types 2 and 3) are not built.
        cmd::DO_CHANGE_SPEED if p[0] != 0.0 && p[0] != 1.0 => {
            unsupported(format!("speed type {} (0 or 1 only)", p[0]))
        }
        cmd::DO_CHANGE_SPEED if p[1] > 0.0 && !(0.2..=20.0).contains(&p[1]) => {
            bad(1, "m/s: 0.2 to 20 (or -1: unchanged)")
        }
        cmd::DO_SET_HOME if p[0] != 0.0 && p[0] != 1.0 => bad(0, "(1 here, 0 the item's point)"),
        cmd::DO_SET_HOME if p[0] == 0.0 && (!is_global(it.frame) || it.x == 0 && it.y == 0) => {
            unsupported("a home at no point (param1 0 needs a latitude and longitude)".into())
        }
        _ => Ok(()),
    }
}

/// A whole list (items as stored, MISSION's item 0 home's slot, not checked): every item,
/// fence polygons of at least 3 consecutive vertices whose param1 says how many, DO_JUMPs to
/// an item that exists. Err carries the item's index.
pub fn check_list(kind: MissionType, items: &[Item]) -> Result<(), Refusal> {
    use MavMissionResult::*;
    if items.len() > kind.cap() {
        return Err(refuse(
            MAV_MISSION_NO_SPACE,
            format!(
                "{}: {} items, at most {} fit",
                kind.name(),
                items.len(),
                kind.cap()
            ),
        ));
    }
    let first = usize::from(kind == MissionType::Mission);
    for (seq, it) in items.iter().enumerate().skip(first) {
        check_item(kind, seq, it)?;
    }
    match kind {
        MissionType::Mission => check_jumps(items),
        MissionType::Fence => check_polygons(items),
        MissionType::Rally => Ok(()),
    }
}

fn check_jumps(items: &[Item]) -> Result<(), Refusal> {
    for (seq, it) in items.iter().enumerate().skip(1) {
        if it.command != cmd::DO_JUMP {
            continue;
        }
        let target = it.params[0];
        let repeat = it.params[1];
        let exists = target.fract() == 0.0 && target >= 1.0 && (target as usize) < items.len();
        if !exists || target as usize == seq {
            return Err(refuse(
                MavMissionResult::MAV_MISSION_INVALID_PARAM1,
                format!("mission item {seq} (DO_JUMP): no item {target} to jump to"),
            ));
        }
        if repeat.fract() != 0.0 || repeat < -1.0 {
            return Err(refuse(
                MavMissionResult::MAV_MISSION_INVALID_PARAM2,
                format!("mission item {seq} (DO_JUMP): repeat {repeat}"),
            ));
        }
    }
    Ok(())
}

fn is_vertex(command: u16) -> bool {
    command == cmd::FENCE_POLYGON_INCLUSION || command == cmd::FENCE_POLYGON_EXCLUSION
}

/// Polygons as ArduPilot's AC_PolyFence_loader reads them: param1 of every vertex is the
/// polygon's vertex count, and its vertices follow one another.
fn check_polygons(items: &[Item]) -> Result<(), Refusal> {
    let invalid = |why: String| refuse(MavMissionResult::MAV_MISSION_INVALID, why);
    let mut seq = 0;
    while seq < items.len() {
        let it = &items[seq];
        if !is_vertex(it.command) {
            if (it.command == cmd::FENCE_CIRCLE_INCLUSION
                || it.command == cmd::FENCE_CIRCLE_EXCLUSION)
                && it.params[0] <= 0.0
            {
                return Err(invalid(format!(
                    "fence item {seq} ({}): radius {} m",
                    command_name(it.command),
                    it.params[0]
                )));
            }
            seq += 1;
            continue;
        }
        let n = it.params[0];
        if n.fract() != 0.0 || n < 3.0 {
            return Err(invalid(format!(
                "fence item {seq}: a polygon of {n} vertices (at least 3)"
            )));
        }
        let n = n as usize;
        for k in seq..seq + n {
            match items.get(k) {
                Some(v) if v.command == it.command && v.params[0] == it.params[0] => {}
                _ => {
                    return Err(invalid(format!(
                        "fence item {k}: polygon from item {seq} needs {n} consecutive vertices"
                    )));
                }
            }
        }
        seq += n;
    }
    Ok(())
}

/// Where AUTO is in the mission, for MISSION_CURRENT's mission_state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Progress {
    /// Not flown since the mission was loaded.
    #[default]
    NotStarted,
    /// AUTO is flying it.
    Active,
    /// AUTO left before the end.
    Paused,
    /// The last item was reached.
    Complete,
}

/// Something the protocol announces: MISSION_ITEM_REACHED, or MISSION_CURRENT on change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Notice {
    /// An item was reached (MISSION_ITEM_REACHED).
    Reached(u16),
    /// The current item, the count or the progress changed (MISSION_CURRENT now).
    Current,
}

/// The three lists, the current item and what is to be announced.
#[derive(Debug, Clone, PartialEq)]
pub struct Store {
    lists: [Vec<Item>; 3],
    current: u16,
    progress: Progress,
    notices: Vec<Notice>,
}

impl Default for Store {
    fn default() -> Store {
        Store {
            lists: [vec![Item::home(0, 0, 0.0)], Vec::new(), Vec::new()],
            current: 0,
            progress: Progress::NotStarted,
            notices: Vec::new(),
        }
    }
}

impl Store {
    /// A list; MISSION's starts with home's slot.
    pub fn items(&self, kind: MissionType) -> &[Item] {
        &self.lists[kind as usize]
    }

    /// Items in a list as MISSION_COUNT gives it (MISSION: home included, at least 1).
    pub fn count(&self, kind: MissionType) -> u16 {
        self.items(kind).len() as u16
    }

    /// The list's plan id: MISSION_CURRENT's mission_id / fence_id / rally_points_id and the
    /// opaque_id of MISSION_COUNT (a download) and of an upload's MISSION_ACK, by which a
    /// ground station tells that the plan changed without downloading it. A CRC-32 of the
    /// items (MISSION's after home's slot, which moves with home), never 0; 0 for an empty
    /// list, as MAVLink asks.
    pub fn plan_id(&self, kind: MissionType) -> u32 {
        let skip = usize::from(kind == MissionType::Mission);
        let items = self.items(kind).get(skip..).unwrap_or_default();
        if items.is_empty() {
            return 0;
        }
        let mut crc = crc_any::CRCu32::crc32();
        for it in items {
            crc.digest(&it.command.to_le_bytes());
            crc.digest(&[it.frame, u8::from(it.autocontinue)]);
            for v in it.params.iter().chain([&it.z]) {
                crc.digest(&v.to_bits().to_le_bytes());
            }
            crc.digest(&it.x.to_le_bytes());
            crc.digest(&it.y.to_le_bytes());
        }
        crc.get_crc().max(1)
    }

    /// Replace a list whole, if it passes [`check_list`]; MISSION keeps its home slot (an
    /// upload's item 0 is home's, as ArduPilot's). The current item goes back to the start.
    pub fn replace(&mut self, kind: MissionType, mut items: Vec<Item>) -> Result<(), Refusal> {
        if kind == MissionType::Mission {
            let home = self.lists[0][0];
            match items.first_mut() {
                Some(first) => *first = home,
                None => items.push(home),
            }
        }
        check_list(kind, &items)?;
        self.lists[kind as usize] = items;
        self.changed(kind);
        Ok(())
    }

    /// Empty a list (MISSION keeps home).
    pub fn clear(&mut self, kind: MissionType) {
        let home = self.lists[0][0];
        self.lists[kind as usize].clear();
        if kind == MissionType::Mission {
            self.lists[0].push(home);
        }
        self.changed(kind);
    }

    /// A list was replaced or cleared: MISSION starts over; MISSION_CURRENT (which carries
    /// every list's plan id) is announced either way.
    fn changed(&mut self, kind: MissionType) {
        if kind == MissionType::Mission {
            self.restart();
        } else {
            self.notices.push(Notice::Current);
        }
    }

    fn restart(&mut self) {
        self.current = 0;
        self.progress = Progress::NotStarted;
        self.notices.push(Notice::Current);
    }

    /// The current MISSION item (0 before one is set or flown).
    pub fn current(&self) -> u16 {
        self.current
    }

    /// Make `seq` the current item (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT); false if
    /// there is no such item after home.
    pub fn set_current(&mut self, seq: u16) -> bool {
        if seq == 0 || seq >= self.count(MissionType::Mission) {
            return false;
        }
        self.current = seq;
        if self.progress == Progress::Complete {
            self.progress = Progress::NotStarted;
        }
        self.notices.push(Notice::Current);
        true
    }

    /// Where AUTO is.
    pub fn progress(&self) -> Progress {
        self.progress
    }

    /// AUTO's progress changed (it started, left, finished): MISSION_CURRENT says so.
    pub fn set_progress(&mut self, p: Progress) {
        if p != self.progress {
            self.progress = p;
            self.notices.push(Notice::Current);
        }
    }

    /// AUTO reached item `seq`: MISSION_ITEM_REACHED to every GCS; the last item completes
    /// the mission. False for an item that does not exist.
    pub fn reached(&mut self, seq: u16) -> bool {
        let count = self.count(MissionType::Mission);
        if seq == 0 || seq >= count {
            return false;
        }
        self.notices.push(Notice::Reached(seq));
        if seq + 1 == count {
            self.set_progress(Progress::Complete);
        }
        true
    }

    /// What to announce since the last call.
    pub fn take_notices(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.notices)
    }

    /// The store file: a header line, then one line per item, `TYPE SEQ FRAME COMMAND P1 P2
    /// P3 P4 X Y Z AUTOCONTINUE`, floats in Rust's shortest round-trip form (NaN as `NaN`).
    pub fn file_text(&self) -> String {
        let mut s = String::from(FILE_HEADER);
        s.push('\n');
        for kind in MissionType::ALL {
            for (seq, it) in self.items(kind).iter().enumerate() {
                s.push_str(&format!(
                    "{} {seq} {} {} {:?} {:?} {:?} {:?} {} {} {:?} {}\n",
                    kind.name(),
                    it.frame,
                    it.command,
                    it.params[0],
                    it.params[1],
                    it.params[2],
                    it.params[3],
                    it.x,
                    it.y,
                    it.z,
                    u8::from(it.autocontinue)
                ));
            }
        }
        s
    }

    /// A store from its file; the first problem (a line that does not parse, an item out of
    /// order, a list [`check_list`] refuses) is the error, with its line.
    pub fn from_file(bytes: &[u8]) -> Result<Store, FileError> {
        let text = std::str::from_utf8(bytes).map_err(|e| FileError {
            line: 1 + bytes[..e.valid_up_to()]
                .iter()
                .filter(|&&b| b == b'\n')
                .count(),
            reason: format!("byte {} is not UTF-8", e.valid_up_to()),
        })?;
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, h)) if h.trim() == FILE_HEADER => {}
            _ => {
                return Err(FileError {
                    line: 1,
                    reason: format!("expected the header {FILE_HEADER:?}"),
                });
            }
        }
        let mut lists: [Vec<Item>; 3] = Default::default();
        let mut last_line = [1usize; 3];
        for (n, raw) in lines {
            let line = n + 1;
            if raw.trim().is_empty() {
                continue;
            }
            let err = |reason: String| FileError { line, reason };
            let f: Vec<&str> = raw.split_whitespace().collect();
            if f.len() != 12 {
                return Err(err(format!("{} fields, expected 12", f.len())));
            }
            let kind = MissionType::ALL
                .into_iter()
                .find(|k| k.name() == f[0])
                .ok_or_else(|| err(format!("unknown list {:?}", f[0])))?;
            let num = |i: usize| -> Result<f32, FileError> {
                f[i].parse::<f32>()
                    .map_err(|_| err(format!("field {} {:?} is not a number", i + 1, f[i])))
            };
            let int = |i: usize| -> Result<i64, FileError> {
                f[i].parse::<i64>()
                    .map_err(|_| err(format!("field {} {:?} is not an integer", i + 1, f[i])))
            };
            let list = &mut lists[kind as usize];
            if int(1)? != list.len() as i64 {
                return Err(err(format!("{} item {} out of order", kind.name(), f[1])));
            }
            let (frame, command, x, y, ac) = (int(2)?, int(3)?, int(8)?, int(9)?, int(11)?);
            let range = |v: i64, lo: i64, hi: i64, what: &str| {
                if (lo..=hi).contains(&v) {
                    Ok(v)
                } else {
                    Err(err(format!("{what} {v} out of range")))
                }
            };
            list.push(Item {
                command: range(command, 0, i64::from(u16::MAX), "command")? as u16,
                frame: range(frame, 0, 255, "frame")? as u8,
                params: [num(4)?, num(5)?, num(6)?, num(7)?],
                x: range(x, i64::from(i32::MIN), i64::from(i32::MAX), "x")? as i32,
                y: range(y, i64::from(i32::MIN), i64::from(i32::MAX), "y")? as i32,
                z: num(10)?,
                autocontinue: range(ac, 0, 1, "autocontinue")? == 1,
            });
            last_line[kind as usize] = line;
        }
        let mut store = Store::default();
        for kind in MissionType::ALL {
            let items = std::mem::take(&mut lists[kind as usize]);
            if kind == MissionType::Mission && items.is_empty() {
                continue;
            }
            if kind == MissionType::Mission {
                store.lists[0][0] = items[0];
            }
            let line = last_line[kind as usize];
            store.replace(kind, items).map_err(|r| FileError {
                line,
                reason: r.why,
            })?;
        }
        store.notices.clear();
        Ok(store)
    }
}

/// Where in a mission file a problem is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// 1-based line (`QGC WPL 110`).
    Line(usize),
    /// JSON path, e.g. `mission.items[2].params[4]` (`.plan`).
    Path(String),
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Line(n) => write!(f, "line {n}"),
            Location::Path(p) => write!(f, "{p}"),
        }
    }
}

/// A mission file that cannot be read: the file, where, and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {at}: {reason}")]
pub struct FormatError {
    /// The file's name, as the caller gave it.
    pub file: String,
    /// Where.
    pub at: Location,
    /// What is wrong.
    pub reason: String,
}

/// Read a mission file of either format: `QGC WPL 110` text when it starts so, else a
/// QGroundControl `.plan`; every list checked as an upload would be.
pub fn read_file(file: &str, text: &str) -> Result<MissionSet, FormatError> {
    if text.trim_start().starts_with("QGC WPL") {
        Ok(MissionSet {
            mission: wpl::read(file, text)?,
            ..MissionSet::default()
        })
    } else {
        plan::read(file, text)
    }
}

/// The store file's first line.
pub const FILE_HEADER: &str = "# kestrel mission store v1";

/// A store file that cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {reason}")]
pub struct FileError {
    /// 1-based line.
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(lat: f64, lon: f64, alt: f32) -> Item {
        Item {
            command: cmd::NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT as u8,
            params: [0.0, 0.0, 0.0, f32::NAN],
            x: (lat * 1e7) as i32,
            y: (lon * 1e7) as i32,
            z: alt,
            autocontinue: true,
        }
    }

    fn vertex(n: f32, lat: f64) -> Item {
        Item {
            command: cmd::FENCE_POLYGON_INCLUSION,
            frame: 0,
            params: [n, 0.0, 0.0, 0.0],
            ..wp(lat, 149.0, 0.0)
        }
    }

    /// Home's slot and two waypoints.
    fn two_waypoints() -> Store {
        let mut s = Store::default();
        let items = vec![
            wp(0.0, 0.0, 0.0),
            wp(-35.0, 149.0, 10.0),
            wp(-35.1, 149.0, 10.0),
        ];
        s.replace(MissionType::Mission, items).unwrap();
        s
    }

    #[test]
    fn read_file_tells_the_two_formats_apart() {
        let wpl = read_file(
            "a",
            include_str!("../../../examples/missions/square.waypoints"),
        )
        .unwrap();
        let plan = read_file("b", include_str!("../../../examples/missions/square.plan")).unwrap();
        assert_eq!(wpl.mission.len(), plan.mission.len());
        assert!(wpl.fence.is_empty() && !plan.fence.is_empty());
        let e = read_file("c.plan", "{\"fileType\": \"Plan\"}").unwrap_err();
        assert_eq!(e.to_string(), "c.plan: mission: missing");
    }

    #[test]
    fn the_file_round_trips_every_list() {
        let mut s = two_waypoints();
        s.replace(
            MissionType::Fence,
            vec![vertex(3.0, -35.0), vertex(3.0, -35.1), vertex(3.0, -35.2)],
        )
        .unwrap();
        let back = Store::from_file(s.file_text().as_bytes()).unwrap();
        for k in MissionType::ALL {
            assert_eq!(back.items(k), s.items(k), "{k:?}");
        }
    }

    #[test]
    fn a_corrupt_file_names_its_line() {
        let mut s = Store::default();
        s.replace(
            MissionType::Mission,
            vec![wp(0.0, 0.0, 0.0), wp(-35.36, 149.16, 10.0)],
        )
        .unwrap();
        let good = s.file_text();
        let bad = good
            .lines()
            .map(|l| {
                if l.starts_with("mission 1") {
                    "mission 1 3 16 0 0 zz"
                } else {
                    l
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        assert_eq!(Store::from_file(bad.as_bytes()).unwrap_err().line, 3);
        assert_eq!(Store::from_file(b"garbage").unwrap_err().line, 1);
        // A list the checks refuse is refused from the file too (hostile input).
        let nan = good.replace(" 10.0 1", " NaN 1");
        assert!(
            Store::from_file(nan.as_bytes())
                .unwrap_err()
                .reason
                .contains("altitude")
        );
    }

    #[test]
    fn polygons_need_three_consecutive_vertices() {
        let two = vec![vertex(2.0, -35.0), vertex(2.0, -35.1)];
        assert_eq!(
            check_list(MissionType::Fence, &two).unwrap_err().result,
            MavMissionResult::MAV_MISSION_INVALID
        );
        let mut split = vec![vertex(3.0, -35.0), vertex(3.0, -35.1)];
        split.push(Item {
            command: cmd::FENCE_CIRCLE_INCLUSION,
            params: [50.0, 0.0, 0.0, 0.0],
            ..vertex(0.0, -35.0)
        });
        split.push(vertex(3.0, -35.2));
        let e = check_list(MissionType::Fence, &split).unwrap_err();
        assert!(e.why.contains("consecutive"), "{}", e.why);
    }

    #[test]
    fn jumps_go_to_items_that_exist() {
        let jump = |to: f32| Item {
            command: cmd::DO_JUMP,
            frame: 2,
            params: [to, 1.0, 0.0, 0.0],
            x: 0,
            y: 0,
            z: 0.0,
            autocontinue: true,
        };
        let ok = vec![wp(0.0, 0.0, 0.0), wp(-35.0, 149.0, 10.0), jump(1.0)];
        assert!(check_list(MissionType::Mission, &ok).is_ok());
        let bad = vec![wp(0.0, 0.0, 0.0), wp(-35.0, 149.0, 10.0), jump(7.0)];
        assert_eq!(
            check_list(MissionType::Mission, &bad).unwrap_err().result,
            MavMissionResult::MAV_MISSION_INVALID_PARAM1
        );
    }

    #[test]
    fn what_auto_cannot_fly_is_refused_at_upload() {
        let with = |command: u16, params: [f32; 4]| Item {
            command,
            params,
            ..wp(-35.0, 149.0, 10.0)
        };
        let result = |it: Item| check_item(MissionType::Mission, 1, &it).map_err(|r| r.result);
        use MavMissionResult::*;
        assert_eq!(
            result(with(cmd::NAV_SPLINE_WAYPOINT, [0.0; 4])),
            Err(MAV_MISSION_UNSUPPORTED)
        );
        // Climb speed (type 2) is not built; ground speed is.
        assert_eq!(
            result(with(cmd::DO_CHANGE_SPEED, [2.0, 3.0, -1.0, 0.0])),
            Err(MAV_MISSION_UNSUPPORTED)
        );
        assert_eq!(
            result(with(cmd::DO_CHANGE_SPEED, [1.0, 3.0, -1.0, 0.0])),
            Ok(())
        );
        assert_eq!(
            result(with(cmd::NAV_WAYPOINT, [-1.0, 0.0, 0.0, 0.0])),
            Err(MAV_MISSION_INVALID_PARAM1)
        );
        assert_eq!(
            result(with(cmd::CONDITION_YAW, [90.0, 10.0, 1.0, 2.0])),
            Err(MAV_MISSION_INVALID_PARAM4)
        );
        let home_nowhere = Item {
            x: 0,
            y: 0,
            ..with(cmd::DO_SET_HOME, [0.0; 4])
        };
        assert_eq!(result(home_nowhere), Err(MAV_MISSION_UNSUPPORTED));
        assert_eq!(result(with(cmd::DO_SET_HOME, [1.0, 0.0, 0.0, 0.0])), Ok(()));
    }

    #[test]
    fn reached_the_last_item_completes_the_mission() {
        let mut s = two_waypoints();
        s.take_notices();
        assert!(s.reached(1));
        assert_eq!(s.progress(), Progress::NotStarted);
        assert!(s.reached(2));
        assert_eq!(s.progress(), Progress::Complete);
        assert!(!s.reached(3));
        assert_eq!(
            s.take_notices(),
            vec![Notice::Reached(1), Notice::Reached(2), Notice::Current]
        );
    }
}
