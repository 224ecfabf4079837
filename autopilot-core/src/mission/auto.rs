//! AUTO's mission executor (ArduCopter's AP_Mission and mode_auto): which item is flown, when
//! it is done, what comes next. Plain data, no clock and no store: the caller hands in the
//! time, the [`Vehicle`] and the MISSION items (item 0 home's slot, as [`super::Store::items`]
//! or [`super::read_file`] give them), and publishes the [`AutoEvent`]s it gets back. The
//! vehicle flies the targets this sets ([`Vehicle::set_auto_target`]).
//!
//! Use, by `mav::Services` (which owns the store) or a scenario runner (a bare `Vehicle` and
//! the items of a mission file, home's slot first):
//!
//! ```ignore
//! let mut auto = Auto::default();
//! // Armed in GUIDED on the ground with a position:
//! Auto::check_entry(&vehicle, &items)?;          // why AUTO may not be entered, if not
//! vehicle.try_set_mode(Mode::Auto)?;
//! auto.start(&items, 0, 0)?;                     // MISSION_START: all of it
//! loop {
//!     for e in auto.step(now, &mut vehicle, &items) { /* AutoEvent::Reached(seq), ... */ }
//!     vehicle.step(now, &sensors);               // after the executor, every control step
//! }
//! ```
//!
//! Semantics (ArduCopter's): the nav commands (NAV_*) are flown one at a time; the DO_ and
//! CONDITION_ commands after a nav command run while it flies, in order, a CONDITION_DELAY
//! holding back the ones after it; those not run when the nav command completes are dropped.
//! DO_JUMP is taken while looking for the next nav command. Entered landed (armed or not),
//! AUTO waits for [`Auto::start`] (MAV_CMD_MISSION_START) or a raised pilot throttle; entered
//! in the air it resumes at once. At the end of a mission that did not land, the vehicle
//! holds where the last item left it (ArduCopter: loiter), still in AUTO.

use super::{Item, cmd, is_global};
use crate::estimator::wrap_pi;
use crate::nav::GeoPoint;
use crate::params::Id;
use crate::vehicle::{AutoTarget, Vehicle};
use crate::{Micros, Mode};
use mavlink::dialects::ardupilotmega::{MavFrame, MavSeverity};
use nalgebra::{Vector2, Vector3};
use std::collections::VecDeque;
use std::f64::consts::TAU;

/// NAV_LOITER_TURNS' angular rate, rad/s (ArduCopter's CIRCLE_RATE default, 20 deg/s), held
/// by the vehicle to what WPNAV_SPEED and WPNAV_ACCEL allow on the radius.
pub const CIRCLE_RATE: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// A NAV_LOITER_TURNS radius below this is flown as a hold at the centre for the time the
/// turns take at [`CIRCLE_RATE`], m.
pub const CIRCLE_RADIUS_MIN: f64 = 1.0;

/// WP_YAW_BEHAVIOR's faces-the-waypoint turns only for a leg at least this long, m
/// (ArduCopter's WPNAV_YAW_DIST_MIN).
const YAW_DIST_MIN: f64 = 2.0;

/// WP_YAW_BEHAVIOR 3 follows the course above this ground speed, m/s.
const YAW_COURSE_SPEED_MIN: f64 = 1.0;

/// A raised throttle (above this) starts a mission waiting on the ground.
const THROTTLE_START: f64 = 0.05;

/// What the executor did this step, for the caller to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum AutoEvent {
    /// The mission began (or resumed) flying: MISSION_CURRENT's state ACTIVE.
    Started,
    /// This item is now the current nav item (MISSION_CURRENT.seq).
    Current(u16),
    /// This nav item completed (MISSION_ITEM_REACHED; "Reached command #N" said already).
    Reached(u16),
    /// DO_SET_HOME moved the vehicle's home here, m NED about the filter's origin.
    HomeSet(Vector3<f64>),
    /// A STATUSTEXT in ArduCopter's words ("Mission: 2 WP", "Reached command #2").
    Text(MavSeverity, String),
    /// The last item is done (MISSION_CURRENT's state COMPLETE).
    Finished,
    /// AUTO left, or the vehicle disarmed, before the end (state PAUSED; it resumes there).
    Stopped,
}

/// Where the current nav command is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Flying to its point (a waypoint, a loiter's point, a circle's edge, a landing's point).
    Going,
    /// At a waypoint or loiter point since then, for its hold time.
    Holding(Micros),
    /// LOITER_UNLIM at its point: never completes.
    Forever,
    /// Circling (LOITER_TURNS).
    Circling,
    /// Climbing (TAKEOFF).
    Climbing,
    /// Descending to land, or RTL: done when disarmed on the ground.
    Landing,
}

#[derive(Debug, Clone, PartialEq)]
struct Running {
    /// The nav item flown.
    nav: u16,
    phase: Phase,
    /// The item's point, m NED.
    point: Vector3<f64>,
    /// DO_ / CONDITION_ items still to run, in order.
    queue: VecDeque<u16>,
    /// A CONDITION_DELAY holds the queue until then.
    delay_until: Option<Micros>,
}

#[derive(Debug, Clone, PartialEq, Default)]
enum State {
    /// Not in AUTO.
    #[default]
    Idle,
    /// In AUTO, landed or disarmed: waiting for MISSION_START or the throttle.
    Waiting,
    Running(Running),
    /// The mission ended; holding (or landed).
    Done,
}

/// The mission executor; `Default` is one outside AUTO, to start at the first item.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Auto {
    state: State,
    /// MISSION_START asked for the mission to fly.
    start_requested: bool,
    /// Where it starts or resumes (0: the first item after home).
    resume: u16,
    /// The last item to fly (0: to the end).
    last: u16,
    /// DO_JUMP items and the times each has jumped.
    jumps: Vec<(u16, u32)>,
}

/// ArduPilot's name of a command in "Mission: N Name" (AP_Mission's `type()`).
fn type_name(command: u16) -> &'static str {
    match command {
        cmd::NAV_WAYPOINT => "WP",
        cmd::NAV_TAKEOFF => "Takeoff",
        cmd::NAV_LAND => "Land",
        cmd::NAV_RETURN_TO_LAUNCH => "RTL",
        cmd::NAV_LOITER_UNLIM => "LoitUnlim",
        cmd::NAV_LOITER_TIME => "LoitTime",
        cmd::NAV_LOITER_TURNS => "LoitTurns",
        cmd::DO_JUMP => "Jump",
        cmd::DO_CHANGE_SPEED => "ChangeSpeed",
        cmd::DO_SET_HOME => "SetHome",
        cmd::CONDITION_DELAY => "CondDelay",
        cmd::CONDITION_YAW => "CondYaw",
        _ => "?",
    }
}

/// A navigation command (one the vehicle flies to completion); the rest are DO_ and
/// CONDITION_ commands and DO_JUMP.
pub fn is_nav(command: u16) -> bool {
    matches!(
        command,
        cmd::NAV_WAYPOINT
            | cmd::NAV_TAKEOFF
            | cmd::NAV_LAND
            | cmd::NAV_RETURN_TO_LAUNCH
            | cmd::NAV_LOITER_UNLIM
            | cmd::NAV_LOITER_TIME
            | cmd::NAV_LOITER_TURNS
    )
}

/// The frames whose altitude is above mean sea level (the rest are above home).
fn is_amsl(frame: u8) -> bool {
    frame == MavFrame::MAV_FRAME_GLOBAL as u8 || frame == MavFrame::MAV_FRAME_GLOBAL_INT as u8
}

/// Home's height, m up in the filter's datum (the datum itself before home).
fn home_height(v: &Vehicle) -> f64 {
    v.home_ned().map_or(0.0, |h| -h.z)
}

/// Where the vehicle is, m NED, by what its loops fly on (the estimate, or the truth with
/// EST_TRUTH).
fn here(v: &Vehicle) -> Vector3<f64> {
    let p = v
        .auto_target()
        .1
        .position
        .unwrap_or_else(|| v.nav().solution().position_ned.xy());
    Vector3::new(p.x, p.y, -v.status().height)
}

/// An item's height, m up in the filter's datum: AMSL frames from the origin's altitude, the
/// others above home; None for an AMSL height with no origin.
fn item_height(v: &Vehicle, it: &Item) -> Option<f64> {
    if is_amsl(it.frame) {
        v.nav().origin().map(|o| f64::from(it.z) - o.altitude_m)
    } else {
        Some(home_height(v) + f64::from(it.z))
    }
}

/// An item's point, m NED, as ArduCopter reads a location: latitude and longitude 0 (or a
/// non-global frame) mean here, altitude 0 the current height.
fn item_point(v: &Vehicle, it: &Item) -> Option<Vector3<f64>> {
    let now = here(v);
    let xy = if is_global(it.frame) && !(it.x == 0 && it.y == 0) {
        let o = v.nav().origin()?;
        let p = GeoPoint {
            latitude_deg: f64::from(it.x) * 1e-7,
            longitude_deg: f64::from(it.y) * 1e-7,
            altitude_m: o.altitude_m,
        };
        p.ned_from(&o).xy()
    } else {
        now.xy()
    };
    let height = if it.z == 0.0 {
        -now.z
    } else {
        item_height(v, it)?
    };
    Some(Vector3::new(xy.x, xy.y, -height))
}

/// The bearing from `from` to `to`, rad from north.
fn bearing(from: Vector2<f64>, to: Vector2<f64>) -> f64 {
    let d = to - from;
    d.y.atan2(d.x)
}

impl Auto {
    /// Why AUTO may not be entered with this mission now (ArduCopter's ModeAuto::init): no
    /// item after home, or armed on the ground and the first nav command not a take-off
    /// ("Missing Takeoff Cmd"). The position check is the vehicle's (`Vehicle::mode_allowed`).
    pub fn check_entry(v: &Vehicle, items: &[Item]) -> Result<(), String> {
        if items.len() <= 1 {
            return Err("no mission".into());
        }
        if v.is_armed() && v.is_landed() {
            let first = items.iter().skip(1).find(|it| is_nav(it.command));
            if first.is_none_or(|it| it.command != cmd::NAV_TAKEOFF) {
                return Err("Missing Takeoff Cmd".into());
            }
        }
        Ok(())
    }

    /// MAV_CMD_MISSION_START: fly items `first` ..= `last` (`first` 0: from the current item,
    /// or the first after home; `last` 0: to the end). Refused (nothing changes) for items
    /// the mission does not have. Takes effect in AUTO and armed (at once, from the ground
    /// too); before that, when it is.
    pub fn start(&mut self, items: &[Item], first: u16, last: u16) -> Result<(), String> {
        let n = items.len();
        if n <= 1 {
            return Err("no mission".into());
        }
        let ok = |s: u16| s == 0 || usize::from(s) < n;
        if !ok(first) || !ok(last) || (last != 0 && first > last) {
            return Err(format!("items {first}..{last} not in the mission"));
        }
        if first != 0 {
            self.resume = first;
        }
        self.last = last;
        self.start_requested = true;
        if self.state == State::Done {
            // A finished mission starts over (ArduPilot's start_or_resume).
            self.resume = first.max(1);
            self.jumps.clear();
            self.state = State::Waiting;
        }
        Ok(())
    }

    /// MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: fly `seq` next (at once when flying).
    /// False for an item the mission does not have.
    pub fn set_current(&mut self, items: &[Item], seq: u16) -> bool {
        if seq == 0 || usize::from(seq) >= items.len() {
            return false;
        }
        self.resume = seq;
        match self.state {
            State::Running(_) => {
                // Taken at the next step, from where the vehicle is.
                self.state = State::Waiting;
                self.start_requested = true;
            }
            State::Done => self.state = State::Waiting,
            _ => {}
        }
        true
    }

    /// Flying the mission (not waiting, not finished).
    pub fn is_running(&self) -> bool {
        matches!(self.state, State::Running(_))
    }

    /// The nav item being flown, if one is.
    pub fn current(&self) -> Option<u16> {
        match &self.state {
            State::Running(r) => Some(r.nav),
            _ => None,
        }
    }

    /// One step, before the vehicle's: follow the mode, run the DO_ items due, judge the nav
    /// item, start the next. `items` must be the list [`Auto::start`] saw (a new upload
    /// restarts it: the caller makes a new `Auto`).
    pub fn step(&mut self, now: Micros, v: &mut Vehicle, items: &[Item]) -> Vec<AutoEvent> {
        let mut ev = Vec::new();
        if v.mode() != Mode::Auto {
            if let State::Running(r) = &self.state {
                self.resume = r.nav;
                ev.push(AutoEvent::Stopped);
            }
            if self.state == State::Done {
                self.resume = 0;
                self.jumps.clear();
            }
            self.state = State::Idle;
            self.start_requested = false;
            return ev;
        }
        if items.len() <= 1 {
            // The mission was cleared: hold there.
            if self.is_running() {
                let _ = v.set_auto_target(AutoTarget::Hold);
                ev.push(AutoEvent::Stopped);
            }
            self.state = State::Done;
            return ev;
        }
        match &self.state {
            State::Idle => {
                // Entered in the air: fly on at once (ArduCopter's AUTO from a flying mode).
                self.state = State::Waiting;
                if v.is_armed() && !v.is_landed() {
                    self.start_requested = true;
                }
            }
            // Disarmed mid-mission (not by a landing it flew): it resumes here.
            State::Running(_) if !v.is_armed() && !self.landing() => {
                self.resume = self.current().unwrap_or(0);
                self.state = State::Waiting;
                self.start_requested = false;
                ev.push(AutoEvent::Stopped);
                return ev;
            }
            _ => {}
        }
        if self.state == State::Waiting {
            let throttle = v.pilot_input().throttle > THROTTLE_START;
            if !(v.is_armed() && (self.start_requested || throttle && v.is_landed())) {
                return ev;
            }
            self.start_requested = false;
            let from = if self.resume == 0 { 1 } else { self.resume };
            ev.push(AutoEvent::Started);
            self.advance(v, items, usize::from(from), &mut ev);
        }
        if let State::Running(_) = self.state {
            self.run_queue(now, v, items, &mut ev);
            self.judge(now, v, items, &mut ev);
        }
        ev
    }

    fn landing(&self) -> bool {
        matches!(&self.state, State::Running(r) if r.phase == Phase::Landing)
    }

    fn last_index(&self, items: &[Item]) -> usize {
        if self.last == 0 {
            items.len() - 1
        } else {
            usize::from(self.last).min(items.len() - 1)
        }
    }

    /// The next nav item from `from` on, following DO_JUMPs (and counting them), with the DO_
    /// items crossed since the last jump; None past the end. Err: jumps that never reach a
    /// nav item.
    fn next_nav(
        &mut self,
        items: &[Item],
        from: usize,
    ) -> Result<Option<(usize, VecDeque<u16>)>, String> {
        let last = self.last_index(items);
        let mut i = from;
        let mut crossed = VecDeque::new();
        // Each pass through a jump counts it; a forever jump between DO items only would spin.
        for _ in 0..4 * items.len() + 8 {
            if i == 0 || i > last {
                return Ok(None);
            }
            let it = &items[i];
            if is_nav(it.command) {
                return Ok(Some((i, crossed)));
            }
            if it.command == cmd::DO_JUMP {
                let (target, repeat) = (it.params[0], it.params[1]);
                let seq = i as u16;
                let done = self
                    .jumps
                    .iter()
                    .find(|(s, _)| *s == seq)
                    .map_or(0, |(_, n)| *n);
                if repeat < 0.0 || f64::from(done) < f64::from(repeat) {
                    match self.jumps.iter_mut().find(|(s, _)| *s == seq) {
                        Some((_, n)) => *n += 1,
                        None => self.jumps.push((seq, 1)),
                    }
                    i = target as usize;
                    crossed.clear();
                } else {
                    i += 1;
                }
                continue;
            }
            crossed.push_back(i as u16);
            i += 1;
        }
        Err("Mission: jumps without a nav command".into())
    }

    /// Start the next nav item from `from` on, or finish.
    fn advance(&mut self, v: &mut Vehicle, items: &[Item], from: usize, ev: &mut Vec<AutoEvent>) {
        match self.next_nav(items, from) {
            Ok(Some((nav, mut queue))) => {
                // The DO_ items after the nav item run while it flies.
                let last = self.last_index(items);
                let mut k = nav + 1;
                while k <= last && !is_nav(items[k].command) && items[k].command != cmd::DO_JUMP {
                    queue.push_back(k as u16);
                    k += 1;
                }
                self.start_nav(v, items, nav, queue, ev);
            }
            Ok(None) => self.finish(v, ev),
            Err(why) => {
                ev.push(AutoEvent::Text(MavSeverity::MAV_SEVERITY_WARNING, why));
                self.finish(v, ev);
            }
        }
    }

    fn finish(&mut self, v: &mut Vehicle, ev: &mut Vec<AutoEvent>) {
        if v.is_armed() {
            // MIS_DONE_BEHAVE 0 / ArduCopter's loiter: hold where the last item left it.
            let _ = v.set_auto_target(AutoTarget::Hold);
        }
        self.state = State::Done;
        self.resume = 0;
        self.jumps.clear();
        ev.push(AutoEvent::Text(
            MavSeverity::MAV_SEVERITY_INFO,
            "Mission complete".into(),
        ));
        ev.push(AutoEvent::Finished);
    }

    fn start_nav(
        &mut self,
        v: &mut Vehicle,
        items: &[Item],
        nav: usize,
        queue: VecDeque<u16>,
        ev: &mut Vec<AutoEvent>,
    ) {
        let it = items[nav];
        let seq = nav as u16;
        ev.push(AutoEvent::Current(seq));
        ev.push(AutoEvent::Text(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("Mission: {seq} {}", type_name(it.command)),
        ));
        let wp_radius = v.params().get(Id::WpnavRadius) * 0.01;
        let yaw_behavior = v.params().get(Id::WpYawBehavior) as u8;
        let pos = here(v);
        let Some(point) = item_point(v, &it) else {
            ev.push(AutoEvent::Text(
                MavSeverity::MAV_SEVERITY_WARNING,
                format!("Mission: {seq} needs a position origin"),
            ));
            self.finish(v, ev);
            return;
        };
        let (target, phase) = match it.command {
            cmd::NAV_TAKEOFF => {
                let h = item_height(v, &it).unwrap_or(-pos.z);
                (AutoTarget::Takeoff(h), Phase::Climbing)
            }
            cmd::NAV_WAYPOINT => {
                let radius = if it.params[1] > 0.0 {
                    f64::from(it.params[1])
                } else {
                    wp_radius
                };
                (AutoTarget::Waypoint { to: point, radius }, Phase::Going)
            }
            cmd::NAV_LOITER_UNLIM | cmd::NAV_LOITER_TIME => (
                AutoTarget::Waypoint {
                    to: point,
                    radius: wp_radius,
                },
                Phase::Going,
            ),
            cmd::NAV_LOITER_TURNS => {
                let radius = f64::from(it.params[2].abs());
                let to = if radius < CIRCLE_RADIUS_MIN {
                    point
                } else {
                    // The circle's edge nearest the vehicle (north of the centre if on it).
                    let rel = pos.xy() - point.xy();
                    let dir = if rel.norm() > 0.1 {
                        rel / rel.norm()
                    } else {
                        Vector2::new(1.0, 0.0)
                    };
                    let e = point.xy() + dir * radius;
                    Vector3::new(e.x, e.y, point.z)
                };
                (
                    AutoTarget::Waypoint {
                        to,
                        radius: wp_radius,
                    },
                    Phase::Going,
                )
            }
            cmd::NAV_RETURN_TO_LAUNCH => {
                if yaw_behavior == 1
                    && let Some(h) = v.home_ned()
                {
                    v.set_yaw_goal(bearing(pos.xy(), h.xy()), 0.0);
                }
                (AutoTarget::Rtl, Phase::Landing)
            }
            cmd::NAV_LAND => {
                if is_global(it.frame) && !(it.x == 0 && it.y == 0) {
                    // To the point at the current height first, then down.
                    let to = Vector3::new(point.x, point.y, pos.z);
                    (
                        AutoTarget::Waypoint {
                            to,
                            radius: wp_radius,
                        },
                        Phase::Going,
                    )
                } else {
                    (AutoTarget::Land(None), Phase::Landing)
                }
            }
            _ => unreachable!("next_nav returns nav commands only"),
        };
        if let AutoTarget::Waypoint { to, .. } = target
            && matches!(yaw_behavior, 1 | 2)
            && (to.xy() - pos.xy()).norm() >= YAW_DIST_MIN
        {
            v.set_yaw_goal(bearing(pos.xy(), to.xy()), 0.0);
        }
        if let Err(e) = v.set_auto_target(target) {
            ev.push(AutoEvent::Text(
                MavSeverity::MAV_SEVERITY_WARNING,
                format!("Mission: {seq} not flown: {e}"),
            ));
            self.finish(v, ev);
            return;
        }
        self.state = State::Running(Running {
            nav: seq,
            phase,
            point,
            queue,
            delay_until: None,
        });
    }

    /// Run the DO_ / CONDITION_ items that are due.
    fn run_queue(&mut self, now: Micros, v: &mut Vehicle, items: &[Item], ev: &mut Vec<AutoEvent>) {
        let State::Running(r) = &mut self.state else {
            return;
        };
        loop {
            if let Some(t) = r.delay_until {
                if now < t {
                    return;
                }
                r.delay_until = None;
            }
            let Some(seq) = r.queue.pop_front() else {
                return;
            };
            let it = items[usize::from(seq)];
            ev.push(AutoEvent::Text(
                MavSeverity::MAV_SEVERITY_INFO,
                format!("Mission: {seq} {}", type_name(it.command)),
            ));
            let p = it.params.map(f64::from);
            match it.command {
                cmd::CONDITION_DELAY => {
                    r.delay_until = Some(Micros(now.0 + (p[0].max(0.0) * 1e6) as u64));
                }
                // param2 > 0 is a speed; −1 and 0 leave it (ArduCopter).
                cmd::DO_CHANGE_SPEED if p[1] > 0.0 => {
                    v.set_speed(p[1]);
                }
                cmd::DO_SET_HOME => {
                    let home = if p[0] == 1.0 {
                        Some(here(v))
                    } else {
                        item_point(v, &it)
                    };
                    if let Some(h) = home
                        && v.set_home_ned(h)
                    {
                        ev.push(AutoEvent::HomeSet(h));
                    }
                }
                cmd::CONDITION_YAW => {
                    let yaw_now = v.nav().solution().attitude.euler_angles().2;
                    let heading = if p[3] == 1.0 {
                        let dir = if p[2] < 0.0 { -1.0 } else { 1.0 };
                        yaw_now + dir * p[0].to_radians()
                    } else {
                        p[0].to_radians()
                    };
                    v.set_yaw_goal(wrap_pi(heading), p[1].max(0.0).to_radians());
                }
                _ => {}
            }
        }
    }

    /// Whether the nav item is done; its next phase or the next item.
    fn judge(&mut self, now: Micros, v: &mut Vehicle, items: &[Item], ev: &mut Vec<AutoEvent>) {
        let State::Running(r) = &mut self.state else {
            return;
        };
        let it = items[usize::from(r.nav)];
        let (_, progress) = v.auto_target();
        if v.params().get(Id::WpYawBehavior) == 3.0 && r.phase == Phase::Going {
            let vel = v.nav().solution().velocity_ned.xy();
            if vel.norm() > YAW_COURSE_SPEED_MIN {
                v.set_yaw_goal(vel.y.atan2(vel.x), 0.0);
            }
        }
        let done = match (r.phase, it.command) {
            (Phase::Climbing, _) => progress.arrived,
            (Phase::Landing, _) => !v.is_armed(),
            (Phase::Going, cmd::NAV_LAND) if progress.arrived => {
                let _ = v.set_auto_target(AutoTarget::Land(Some(r.point.xy())));
                r.phase = Phase::Landing;
                false
            }
            (Phase::Going, cmd::NAV_LOITER_UNLIM) if progress.arrived => {
                let _ = v.set_auto_target(AutoTarget::Loiter(r.point));
                r.phase = Phase::Forever;
                false
            }
            (Phase::Going, cmd::NAV_LOITER_TURNS) if progress.arrived => {
                let radius = f64::from(it.params[2].abs());
                if radius < CIRCLE_RADIUS_MIN {
                    let _ = v.set_auto_target(AutoTarget::Loiter(r.point));
                    r.phase = Phase::Holding(now);
                } else {
                    let dir = if it.params[2] < 0.0 { -1.0 } else { 1.0 };
                    let _ = v.set_auto_target(AutoTarget::Circle {
                        center: r.point,
                        radius,
                        rate: dir * CIRCLE_RATE,
                    });
                    r.phase = Phase::Circling;
                }
                false
            }
            (Phase::Going, _) if progress.arrived => {
                if it.command == cmd::NAV_LOITER_TIME {
                    let _ = v.set_auto_target(AutoTarget::Loiter(r.point));
                }
                r.phase = Phase::Holding(now);
                false
            }
            (Phase::Holding(since), c) => {
                let hold = match c {
                    cmd::NAV_LOITER_TURNS => f64::from(it.params[0]) * TAU / CIRCLE_RATE,
                    _ => f64::from(it.params[0]),
                };
                now.secs_since(since) >= hold.max(0.0)
            }
            (Phase::Circling, _) => progress.circled >= f64::from(it.params[0]) * TAU,
            _ => false,
        };
        // A hold of 0 s completes in the step it is reached.
        let holding_done = matches!(r.phase, Phase::Holding(s) if s == now
            && it.command != cmd::NAV_LOITER_TURNS && it.params[0] <= 0.0);
        if done || holding_done {
            let seq = r.nav;
            ev.push(AutoEvent::Text(
                MavSeverity::MAV_SEVERITY_INFO,
                format!("Reached command #{seq}"),
            ));
            ev.push(AutoEvent::Reached(seq));
            if !v.is_armed() {
                // Landed and disarmed (RTL, LAND): the mission ends there.
                self.finish(v, ev);
                return;
            }
            self.advance(v, items, usize::from(seq) + 1, ev);
            // The next item's DO_ items may start in this step too.
            self.run_queue(now, v, items, ev);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;
    use crate::sensors::{GpsSample, SensorInputs, Truth};
    use nalgebra::UnitQuaternion;

    const DT_US: u64 = 2500;
    const REL: u8 = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT as u8;

    fn item(command: u16, params: [f32; 4], ned: (f64, f64), alt: f32) -> Item {
        let p = GeoPoint::CMAC.offset(&Vector3::new(ned.0, ned.1, 0.0));
        let (lat, lon, _) = p.to_mavlink();
        Item {
            command,
            frame: REL,
            params,
            x: lat,
            y: lon,
            z: alt,
            autocontinue: true,
        }
    }

    fn wp(n: f64, e: f64) -> Item {
        item(cmd::NAV_WAYPOINT, [0.0; 4], (n, e), 10.0)
    }

    fn with_home(rest: &[Item]) -> Vec<Item> {
        let mut v = vec![Item::home(0, 0, 0.0)];
        v.extend_from_slice(rest);
        v
    }

    /// A vehicle that flies on the truth (EST_TRUTH) over a "perfect plant": each step the
    /// truth is put where the position controller's target is, so the executor's logic is
    /// judged on its own. Armed in the air at 10 m in GUIDED, home at the origin.
    struct Rig {
        v: Vehicle,
        t: u64,
        truth: Truth,
        events: Vec<(f64, AutoEvent)>,
    }

    impl Rig {
        fn new() -> Rig {
            Rig::armed(true)
        }

        /// Armed in the air at 10 m, or on the ground (landed).
        fn armed(airborne: bool) -> Rig {
            let mut v = Vehicle::new(Params::default());
            v.set_param("EST_TRUTH", 1.0).unwrap();
            v.set_mode(Mode::Guided);
            let truth = Truth {
                attitude: UnitQuaternion::identity(),
                rates: Vector3::zeros(),
                position_ned: Vector3::new(0.0, 0.0, if airborne { -10.0 } else { 0.0 }),
                velocity_ned: Vector3::zeros(),
            };
            let mut rig = Rig {
                v,
                t: 0,
                truth,
                events: Vec::new(),
            };
            // The EKF's origin from a GPS at rest (the items are latitudes and longitudes).
            for _ in 0..800 {
                rig.plant_step();
            }
            assert!(rig.v.nav().origin().is_some());
            if airborne {
                rig.v.arm_airborne();
            } else {
                rig.v.arm(true).unwrap();
            }
            assert!(rig.v.set_home_ned(Vector3::zeros()));
            rig
        }

        fn plant_step(&mut self) {
            self.t += DT_US;
            let s = SensorInputs {
                gyro: Some(Vector3::zeros()),
                accel: Some(Vector3::new(0.0, 0.0, -9.81)),
                mag: Some(Vector3::new(0.27, -0.01, 0.04)),
                baro_pressure_pa: Some(101_325.0),
                baro_delay_s: 0.0,
                gps: Some(GpsSample::at_rest(self.t)),
                truth: Some(self.truth),
            };
            self.v.step(Micros(self.t), &s);
            if let Some(p) = self.v.status().position_target {
                let dt = DT_US as f64 * 1e-6;
                self.truth.velocity_ned = (p - self.truth.position_ned) / dt;
                self.truth.position_ned = p;
            }
        }

        fn run(&mut self, auto: &mut Auto, items: &[Item], seconds: f64) {
            for _ in 0..(seconds * 1e6 / DT_US as f64) as u64 {
                let now = Micros(self.t + DT_US);
                for e in auto.step(now, &mut self.v, items) {
                    self.events.push((now.as_secs_f64(), e));
                }
                self.plant_step();
            }
        }

        fn reached(&self) -> Vec<u16> {
            self.events
                .iter()
                .filter_map(|(_, e)| match e {
                    AutoEvent::Reached(s) => Some(*s),
                    _ => None,
                })
                .collect()
        }

        fn time_of(&self, want: &AutoEvent) -> Option<f64> {
            self.events.iter().find(|(_, e)| e == want).map(|(t, _)| *t)
        }
    }

    fn fly(items: &[Item], seconds: f64) -> Rig {
        let mut rig = Rig::new();
        let mut auto = Auto::default();
        rig.v.try_set_mode(Mode::Auto).unwrap();
        rig.run(&mut auto, items, seconds);
        rig
    }

    #[test]
    fn waypoints_are_reached_in_order_and_the_mission_ends_holding_at_the_last() {
        let items = with_home(&[wp(20.0, 0.0), wp(20.0, 20.0)]);
        let rig = fly(&items, 30.0);
        assert_eq!(rig.reached(), vec![1, 2]);
        assert!(rig.time_of(&AutoEvent::Finished).is_some());
        assert!(
            rig.events
                .iter()
                .any(|(_, e)| matches!(e, AutoEvent::Text(_, t) if t == "Mission: 2 WP"))
        );
        // MIS_DONE_BEHAVE 0: still in AUTO, holding at the last waypoint, still armed.
        assert_eq!(rig.v.mode(), Mode::Auto);
        assert!(rig.v.is_armed());
        assert_eq!(rig.v.auto_target().0, AutoTarget::Hold);
        let p = rig.truth.position_ned;
        assert!((p.xy() - Vector2::new(20.0, 20.0)).norm() < 2.0, "{p}");
        assert!((p.z + 10.0).abs() < 0.5, "{p}");
    }

    #[test]
    fn do_jump_repeats_as_many_times_as_it_says() {
        // 1 → 2, jump to 1 twice more: 1 2 1 2 1 2, then 4.
        let jump = item(cmd::DO_JUMP, [1.0, 2.0, 0.0, 0.0], (0.0, 0.0), 0.0);
        let items = with_home(&[wp(10.0, 0.0), wp(10.0, 10.0), jump, wp(0.0, 10.0)]);
        let rig = fly(&items, 80.0);
        assert_eq!(rig.reached(), vec![1, 2, 1, 2, 1, 2, 4]);
        // Repeat 0 never jumps; the counts start over when the mission does.
        let mut auto = Auto::default();
        let none = item(cmd::DO_JUMP, [1.0, 0.0, 0.0, 0.0], (0.0, 0.0), 0.0);
        let items = with_home(&[wp(10.0, 0.0), none, wp(0.0, 10.0)]);
        assert_eq!(auto.next_nav(&items, 2).unwrap().map(|n| n.0), Some(3));
        // −1 jumps forever.
        let forever = item(cmd::DO_JUMP, [1.0, -1.0, 0.0, 0.0], (0.0, 0.0), 0.0);
        let items = with_home(&[wp(10.0, 0.0), forever, wp(0.0, 10.0)]);
        for _ in 0..1000 {
            assert_eq!(auto.next_nav(&items, 2).unwrap().map(|n| n.0), Some(1));
        }
        // Jumps with no nav item between them are an error, not a hang.
        let a = item(cmd::DO_JUMP, [2.0, -1.0, 0.0, 0.0], (0.0, 0.0), 0.0);
        let b = item(cmd::DO_JUMP, [1.0, -1.0, 0.0, 0.0], (0.0, 0.0), 0.0);
        assert!(auto.next_nav(&with_home(&[a, b]), 1).is_err());
    }

    #[test]
    fn a_waypoint_holds_for_its_time_and_condition_delay_holds_back_the_do_items() {
        // Waypoint 1 with a 5 s hold; after it, a 3 s CONDITION_DELAY gates DO_CHANGE_SPEED.
        let mut first = wp(30.0, 0.0);
        first.params[0] = 5.0;
        let delay = item(cmd::CONDITION_DELAY, [3.0, 0.0, 0.0, 0.0], (0.0, 0.0), 0.0);
        let speed = item(cmd::DO_CHANGE_SPEED, [1.0, 2.0, -1.0, 0.0], (0.0, 0.0), 0.0);
        let items = with_home(&[wp(0.0, 0.0), first, delay, speed, wp(30.0, 30.0)]);
        let rig = fly(&items, 60.0);
        assert_eq!(rig.reached(), vec![1, 2, 5]);
        let text = |t: &str| {
            let want = AutoEvent::Text(MavSeverity::MAV_SEVERITY_INFO, t.into());
            rig.time_of(&want).unwrap_or_else(|| panic!("no {t:?}"))
        };
        // Arrival at 2 is when its hold starts: "Reached" (and MISSION_ITEM_REACHED) come
        // 5 s later, as ArduCopter's verify_nav_wp.
        let started_2 = text("Mission: 2 WP");
        let delay_at = text("Mission: 3 CondDelay");
        let speed_at = text("Mission: 4 ChangeSpeed");
        assert!(
            (speed_at - delay_at - 3.0).abs() < 0.01,
            "{delay_at} {speed_at}"
        );
        assert!(delay_at - started_2 < 0.01);
        let reached_2 = rig.time_of(&AutoEvent::Reached(2)).unwrap();
        // The leg of 30 m takes ≥ 30/WPNAV_SPEED; reached after the hold.
        assert!(
            reached_2 - started_2 >= 5.0 + 3.0,
            "{started_2} {reached_2}"
        );
        // The last leg flown at DO_CHANGE_SPEED's 2 m/s: ≥ 15 s for 30 m.
        let leg = rig.time_of(&AutoEvent::Reached(5)).unwrap() - reached_2;
        assert!(leg > 15.0, "{leg}");
    }

    #[test]
    fn loiter_time_holds_and_loiter_turns_circles_its_turns() {
        let lt = item(
            cmd::NAV_LOITER_TIME,
            [4.0, 0.0, 0.0, 0.0],
            (10.0, 0.0),
            10.0,
        );
        let turns = item(
            cmd::NAV_LOITER_TURNS,
            [1.0, 0.0, 8.0, 0.0],
            (10.0, 0.0),
            10.0,
        );
        let items = with_home(&[lt, turns]);
        let rig = fly(&items, 80.0);
        assert_eq!(rig.reached(), vec![1, 2]);
        let loiter = rig.time_of(&AutoEvent::Reached(1)).unwrap();
        let circle = rig.time_of(&AutoEvent::Reached(2)).unwrap() - loiter;
        // One turn of 8 m at ≤ 20°/s: at least 18 s, plus the move to the edge.
        assert!((18.0..40.0).contains(&circle), "{circle}");
        // The hold at the end is at the circle's end, on its 8 m edge.
        let d = (rig.truth.position_ned.xy() - Vector2::new(10.0, 0.0)).norm();
        assert!((d - 8.0).abs() < 1.0, "{d}");
    }

    #[test]
    fn entry_needs_a_mission_and_from_the_ground_a_take_off_first() {
        let mut v = Vehicle::new(Params::default());
        assert_eq!(
            Auto::check_entry(&v, &with_home(&[])),
            Err("no mission".into())
        );
        v.arm(true).unwrap();
        assert!(v.is_landed());
        assert_eq!(
            Auto::check_entry(&v, &with_home(&[wp(1.0, 1.0)])),
            Err("Missing Takeoff Cmd".into())
        );
        let takeoff = item(cmd::NAV_TAKEOFF, [0.0; 4], (0.0, 0.0), 10.0);
        assert_eq!(
            Auto::check_entry(&v, &with_home(&[takeoff, wp(1.0, 1.0)])),
            Ok(())
        );
        let mut auto = Auto::default();
        assert!(auto.start(&with_home(&[takeoff]), 5, 0).is_err());
    }

    #[test]
    fn landed_it_waits_for_mission_start_or_a_raised_throttle() {
        let takeoff = item(cmd::NAV_TAKEOFF, [0.0; 4], (0.0, 0.0), 10.0);
        let items = with_home(&[takeoff, wp(10.0, 0.0)]);
        for by_command in [true, false] {
            let mut rig = Rig::armed(false);
            assert!(rig.v.is_landed());
            Auto::check_entry(&rig.v, &items).unwrap();
            rig.v.try_set_mode(Mode::Auto).unwrap();
            let mut auto = Auto::default();
            rig.run(&mut auto, &items, 2.0);
            assert!(rig.events.is_empty(), "{:?}", rig.events);
            assert_eq!(rig.v.auto_target().0, AutoTarget::Hold);
            if by_command {
                auto.start(&items, 0, 0).unwrap();
            } else {
                rig.v.set_pilot_input(crate::modes::PilotInput {
                    throttle: 0.6,
                    ..Default::default()
                });
            }
            rig.run(&mut auto, &items, 0.01);
            assert_eq!(rig.events[0].1, AutoEvent::Started);
            assert_eq!(rig.events[1].1, AutoEvent::Current(1));
            assert_eq!(rig.v.auto_target().0, AutoTarget::Takeoff(10.0));
        }
    }

    #[test]
    fn wp_yaw_behavior_faces_the_waypoint_or_keeps_the_heading() {
        let items = with_home(&[wp(0.0, 30.0)]);
        for (behavior, want) in [(2.0, std::f64::consts::FRAC_PI_2), (0.0, 0.0)] {
            let mut rig = Rig::new();
            rig.v.set_param("WP_YAW_BEHAVIOR", behavior).unwrap();
            rig.v.try_set_mode(Mode::Auto).unwrap();
            let mut auto = Auto::default();
            rig.run(&mut auto, &items, 3.0);
            let yaw = rig.v.status().attitude_target.euler_angles().2;
            assert!(
                (yaw - want).abs() < 0.05,
                "WP_YAW_BEHAVIOR {behavior}: yaw {yaw}"
            );
        }
    }

    #[test]
    fn set_current_jumps_to_the_item() {
        let items = with_home(&[wp(10.0, 0.0), wp(10.0, 10.0), wp(0.0, 10.0)]);
        let mut rig = Rig::new();
        let mut auto = Auto::default();
        rig.v.try_set_mode(Mode::Auto).unwrap();
        rig.run(&mut auto, &items, 0.5);
        assert_eq!(auto.current(), Some(1));
        assert!(auto.set_current(&items, 3));
        assert!(!auto.set_current(&items, 4));
        rig.run(&mut auto, &items, 20.0);
        assert_eq!(rig.reached(), vec![3]);
    }
}
