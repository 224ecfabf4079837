//! The geofence and the choice of RTL's destination among home and the rally points, as
//! ArduCopter's AC_Fence, AC_PolyFence_loader and AP_Rally (docs/autopilot-core.md, Geofence
//! and rally). Plain data and pure functions: positions come in as NED metres relative to home,
//! time as an argument; the MAVLink services (and the scenario runner) hold the state and act
//! on it ([`response`]).
//!
//! Three fences, by FENCE_TYPE bit: the maximum altitude above home (1, FENCE_ALT_MAX), the
//! circle about home (2, FENCE_RADIUS) and the uploaded zones (4: the FENCE list's inclusion and
//! exclusion polygons and circles). The vehicle must be inside every inclusion zone and outside
//! every exclusion zone (ArduPilot's default intersection of the inclusion areas). A breach is
//! the fence itself, as ArduPilot's; FENCE_MARGIN is how near a fence counts as close
//! ([`Judgement::margin`]) and what the pre-arm check holds inclusion circles to.

use crate::Micros;
use crate::mission::{Item, cmd};
use crate::nav::GeoPoint;
use crate::params::{Id, Params};
use nalgebra::{Vector2, Vector3};

/// FENCE_TYPE bit: the maximum altitude above home.
pub const ALT_MAX: u8 = 1;
/// FENCE_TYPE bit: the circle of FENCE_RADIUS about home.
pub const CIRCLE: u8 = 2;
/// FENCE_TYPE bit: the uploaded inclusion and exclusion polygons and circles.
pub const POLYGON: u8 = 4;
/// Every fence type built.
pub const ALL: u8 = ALT_MAX | CIRCLE | POLYGON;

/// Once the circle or the altitude fence is breached, a new breach is only declared this much
/// further out than where the last one was (ArduCopter's AC_FENCE_CIRCLE_RADIUS_BACKUP_DISTANCE
/// and AC_FENCE_ALT_MAX_BACKUP_DISTANCE, m): a pilot who took control back is not fought for
/// every metre.
pub const BACKUP_DISTANCE_M: f64 = 20.0;
/// More than this outside the breached fence, the action is LAND whatever FENCE_ACTION says
/// (ArduCopter's AC_FENCE_GIVE_UP_DISTANCE, m).
pub const GIVE_UP_DISTANCE_M: f64 = 100.0;
/// A mode change during a breach is the pilot or GCS recovering by hand: new breaches are
/// recorded but not acted on for this long (ArduCopter's AC_FENCE_MANUAL_RECOVERY_TIME_MIN, s).
pub const MANUAL_RECOVERY_S: f64 = 10.0;

/// FENCE_ACTION, as ArduCopter's values map to what is built here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// 0: announce only.
    ReportOnly,
    /// 1 (RTL or LAND), 3 (SmartRTL or RTL or LAND: SmartRTL is not built): RTL where it can be
    /// entered (a position and home), else LAND.
    RtlOrLand,
    /// 2 (always LAND), 5 (SmartRTL or LAND).
    Land,
    /// 4: BRAKE, or LAND where BRAKE cannot be entered (no position).
    Brake,
}

impl Action {
    /// From FENCE_ACTION's value.
    pub fn of_param(v: f64) -> Action {
        match v as u8 {
            0 => Action::ReportOnly,
            2 | 5 => Action::Land,
            4 => Action::Brake,
            _ => Action::RtlOrLand,
        }
    }
}

/// The fence's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// FENCE_TYPE: which fences are configured ([`ALT_MAX`], [`CIRCLE`], [`POLYGON`]).
    pub types: u8,
    /// FENCE_ACTION.
    pub action: Action,
    /// FENCE_ALT_MAX, m above home.
    pub alt_max: f64,
    /// FENCE_RADIUS, m from home.
    pub radius: f64,
    /// FENCE_MARGIN, m.
    pub margin: f64,
}

impl Config {
    /// From the parameter table.
    pub fn of(p: &Params) -> Config {
        Config {
            types: p.get(Id::FenceType) as u8 & ALL,
            action: Action::of_param(p.get(Id::FenceAction)),
            alt_max: p.get(Id::FenceAltMax),
            radius: p.get(Id::FenceRadius),
            margin: p.get(Id::FenceMargin),
        }
    }

    /// The fences that exist (ArduPilot's `present`): the altitude and the circle when
    /// configured, the zones when configured and some are uploaded.
    pub fn present(&self, zones: &Zones) -> u8 {
        let mut mask = ALT_MAX | CIRCLE;
        if !zones.is_empty() {
            mask |= POLYGON;
        }
        self.types & mask
    }
}

/// One uploaded zone, NE metres about home.
#[derive(Debug, Clone, PartialEq)]
pub enum Zone {
    /// A polygon the vehicle must stay inside (inclusion) or out of.
    Polygon {
        /// Inclusion (true) or exclusion.
        inclusion: bool,
        /// Its vertices in order, NE about home, m; it closes by itself.
        vertices: Vec<Vector2<f64>>,
    },
    /// A circle the vehicle must stay inside (inclusion) or out of.
    Circle {
        /// Inclusion (true) or exclusion.
        inclusion: bool,
        /// Its centre, NE about home, m.
        centre: Vector2<f64>,
        /// Its radius, m.
        radius: f64,
    },
}

impl Zone {
    /// How far outside the area this zone allows, m (negative: inside it by that much).
    fn breach_distance(&self, p: Vector2<f64>) -> f64 {
        match self {
            Zone::Circle {
                inclusion,
                centre,
                radius,
            } => {
                let d = (p - centre).norm() - radius;
                if *inclusion { d } else { -d }
            }
            Zone::Polygon {
                inclusion,
                vertices,
            } => {
                let edge = distance_to_edges(vertices, p);
                let outside = !point_in_polygon(vertices, p);
                if outside == *inclusion { edge } else { -edge }
            }
        }
    }
}

/// The FENCE list's zones, NE metres about home.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Zones {
    zones: Vec<Zone>,
}

impl Zones {
    /// The zones of a FENCE list (as [`crate::mission::check_list`] passed it: polygons of at
    /// least 3 consecutive vertices, param1 their count; circles with param1 their radius, m)
    /// about `home`. The return point is kept in the list but not flown: ArduCopter's RTL goes
    /// home or to a rally point, never to it.
    pub fn from_items(items: &[Item], home: &GeoPoint) -> Zones {
        let ne = |it: &Item| {
            GeoPoint {
                latitude_deg: f64::from(it.x) * 1e-7,
                longitude_deg: f64::from(it.y) * 1e-7,
                altitude_m: home.altitude_m,
            }
            .ned_from(home)
            .xy()
        };
        let mut zones = Vec::new();
        let mut seq = 0;
        while seq < items.len() {
            let it = &items[seq];
            match it.command {
                cmd::FENCE_POLYGON_INCLUSION | cmd::FENCE_POLYGON_EXCLUSION => {
                    let n = (it.params[0].max(1.0) as usize).min(items.len() - seq);
                    zones.push(Zone::Polygon {
                        inclusion: it.command == cmd::FENCE_POLYGON_INCLUSION,
                        vertices: items[seq..seq + n].iter().map(ne).collect(),
                    });
                    seq += n;
                    continue;
                }
                cmd::FENCE_CIRCLE_INCLUSION | cmd::FENCE_CIRCLE_EXCLUSION => {
                    zones.push(Zone::Circle {
                        inclusion: it.command == cmd::FENCE_CIRCLE_INCLUSION,
                        centre: ne(it),
                        radius: f64::from(it.params[0]),
                    })
                }
                _ => {}
            }
            seq += 1;
        }
        Zones { zones }
    }

    /// The zones in list order.
    pub fn zones(&self) -> &[Zone] {
        &self.zones
    }

    /// No zone uploaded.
    pub fn is_empty(&self) -> bool {
        self.zones.is_empty()
    }

    /// How far outside the allowed area `p` (NE about home, m) is: the largest over the zones,
    /// positive outside, negative inside (the distance to the nearest boundary). None without
    /// zones.
    pub fn breach_distance(&self, p: Vector2<f64>) -> Option<f64> {
        self.zones
            .iter()
            .map(|z| z.breach_distance(p))
            .reduce(f64::max)
    }

    /// An inclusion circle no larger than `margin` (ArduPilot's pre-arm "Polygon fence margin
    /// is greater than inclusion circle radius").
    pub fn inclusion_circle_within(&self, margin: f64) -> bool {
        self.zones
            .iter()
            .any(|z| matches!(z, Zone::Circle { inclusion: true, radius, .. } if *radius < margin))
    }
}

/// Even-odd ray casting: concave polygons included; the polygon closes by itself.
fn point_in_polygon(v: &[Vector2<f64>], p: Vector2<f64>) -> bool {
    let mut inside = false;
    let mut j = v.len().wrapping_sub(1);
    for i in 0..v.len() {
        let (a, b) = (v[i], v[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Distance from `p` to the nearest edge of the closed polygon `v`, m.
fn distance_to_edges(v: &[Vector2<f64>], p: Vector2<f64>) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..v.len() {
        let (a, b) = (v[i], v[(i + 1) % v.len()]);
        let ab = b - a;
        let t = if ab.norm_squared() > 0.0 {
            ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min((a + ab * t - p).norm());
    }
    best
}

/// Where the vehicle is against the fences, one judgement: per fence how far outside it is
/// (m; negative inside), None where it cannot be told (the fence is not enabled, or no
/// position: a horizontal fence needs a horizontal position relative to home).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Judgement {
    /// Height above home minus FENCE_ALT_MAX.
    pub alt: Option<f64>,
    /// Distance from home minus FENCE_RADIUS.
    pub circle: Option<f64>,
    /// The zones' breach distance ([`Zones::breach_distance`]).
    pub polygon: Option<f64>,
    /// Within FENCE_MARGIN inside a fence, or outside it: the fences the vehicle is close to.
    pub margin: u8,
}

impl Judgement {
    /// The fences breached now.
    pub fn breached(&self) -> u8 {
        [
            (self.alt, ALT_MAX),
            (self.circle, CIRCLE),
            (self.polygon, POLYGON),
        ]
        .iter()
        .filter(|(d, _)| d.is_some_and(|d| d >= 0.0))
        .fold(0, |m, (_, bit)| m | bit)
    }

    /// The largest breach distance of the fences in `mask`, m (ArduPilot's
    /// get_breach_distance); −∞ if none of them is judged.
    pub fn distance(&self, mask: u8) -> f64 {
        [
            (self.alt, ALT_MAX),
            (self.circle, CIRCLE),
            (self.polygon, POLYGON),
        ]
        .iter()
        .filter(|(_, bit)| mask & bit != 0)
        .filter_map(|(d, _)| *d)
        .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// Judge a position against the `enabled` fences: `horizontal` NE of home (m), `height` above
/// home (m); either None when not known.
pub fn judge(
    cfg: &Config,
    zones: &Zones,
    enabled: u8,
    horizontal: Option<Vector2<f64>>,
    height: Option<f64>,
) -> Judgement {
    let on = |bit: u8| enabled & bit != 0;
    let alt = height.filter(|_| on(ALT_MAX)).map(|h| h - cfg.alt_max);
    let circle = horizontal
        .filter(|_| on(CIRCLE))
        .map(|p| p.norm() - cfg.radius);
    let polygon = horizontal
        .filter(|_| on(POLYGON))
        .and_then(|p| zones.breach_distance(p));
    let mut j = Judgement {
        alt,
        circle,
        polygon,
        margin: 0,
    };
    j.margin = [(alt, ALT_MAX), (circle, CIRCLE), (polygon, POLYGON)]
        .iter()
        .filter(|(d, _)| d.is_some_and(|d| d >= -cfg.margin))
        .fold(0, |m, (_, bit)| m | bit);
    j
}

/// ArduPilot's names of the fences in `mask`: "Circle fence", "Max Alt and Circle fences".
pub fn names(mask: u8) -> String {
    let names: Vec<&str> = [
        (ALT_MAX, "Max Alt"),
        (CIRCLE, "Circle"),
        (POLYGON, "Polygon"),
    ]
    .iter()
    .filter(|(bit, _)| mask & bit != 0)
    .map(|(_, n)| *n)
    .collect();
    let list = match names.as_slice() {
        [] => return String::new(),
        [one] => one.to_string(),
        [rest @ .., last] => format!("{} and {last}", rest.join(", ")),
    };
    if names.len() > 1 {
        format!("{list} fences")
    } else {
        format!("{list} fence")
    }
}

/// The breach state over time (ArduCopter's AC_Fence::check and record_breach): which fences
/// are breached, how often, since when; the backup fences 20 m further out; the manual
/// recovery window.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Fence {
    breaches: u8,
    count: u16,
    breach_time: Option<Micros>,
    /// Distance from home past which the circle is breached anew, m.
    circle_backup: Option<f64>,
    /// Height past which the altitude fence is breached anew, m.
    alt_backup: Option<f64>,
    recovery_from: Option<Micros>,
}

impl Fence {
    /// The fences breached (as last judged).
    pub fn breaches(&self) -> u8 {
        self.breaches
    }

    /// Breaches recorded since boot (FENCE_STATUS.breach_count).
    pub fn count(&self) -> u16 {
        self.count
    }

    /// When the current breach began (FENCE_STATUS.breach_time; kept after it clears).
    pub fn breach_time(&self) -> Option<Micros> {
        self.breach_time
    }

    fn record(&mut self, now: Micros, bit: u8) {
        if self.breaches == 0 {
            self.breach_time = Some(now);
        }
        // ArduPilot's cap, so the count never wraps.
        self.count = (self.count + 1).min(65_500);
        self.breaches |= bit;
    }

    /// A mode change (the pilot's, a GCS's, a failsafe's) during a breach of any fence starts
    /// the manual recovery window; true if it did.
    pub fn manual_recovery(&mut self, now: Micros) -> bool {
        if self.breaches & ALL == 0 {
            return false;
        }
        self.recovery_from = Some(now);
        true
    }

    /// Re-judge at `now` with `j` (judged on the `enabled` fences): the new breaches to act
    /// on. A fence not enabled is not breached; one that cannot be judged (no position) keeps
    /// its state. A circle or altitude breach is new when the fence was not breached, or past
    /// its backup fence; a zone breach when the vehicle was inside. During the manual recovery
    /// window breaches are recorded and none is returned.
    pub fn update(&mut self, now: Micros, enabled: u8, j: &Judgement) -> u8 {
        self.breaches &= enabled;
        if enabled & CIRCLE == 0 {
            self.circle_backup = None;
        }
        if enabled & ALT_MAX == 0 {
            self.alt_backup = None;
        }
        let mut new = 0;
        // Circle and altitude: how far past the fence (m) against the backup fence.
        for (bit, over) in [(CIRCLE, j.circle), (ALT_MAX, j.alt)] {
            let Some(over) = over else { continue };
            let backup = if bit == CIRCLE {
                &mut self.circle_backup
            } else {
                &mut self.alt_backup
            };
            if over >= 0.0 {
                let fresh = self.breaches & bit == 0 || backup.is_some_and(|b| over >= b);
                if fresh {
                    *backup = Some(over + BACKUP_DISTANCE_M);
                    self.record(now, bit);
                    new |= bit;
                }
            } else {
                *backup = None;
                self.breaches &= !bit;
            }
        }
        if let Some(d) = j.polygon {
            if d >= 0.0 {
                if self.breaches & POLYGON == 0 {
                    self.record(now, POLYGON);
                    new |= POLYGON;
                }
            } else {
                self.breaches &= !POLYGON;
            }
        }
        if let Some(from) = self.recovery_from {
            if now.secs_since(from) < MANUAL_RECOVERY_S {
                return 0;
            }
            self.recovery_from = None;
        }
        new
    }
}

/// What a new breach makes the vehicle do (ArduCopter's Copter::fence_check).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Response {
    /// FENCE_ACTION 0: announced only.
    Nothing,
    /// Landed with the motors at ground idle: disarm.
    Disarm,
    /// LAND where it is.
    Land,
    /// RTL where it can be entered (a position and home), else LAND.
    RtlOrLand,
    /// BRAKE, else LAND.
    Brake,
}

/// The response to the `new` breaches of judgement `j` under `cfg`: on the ground (`landed`:
/// landed and at ground idle), disarm; more than [`GIVE_UP_DISTANCE_M`] out, LAND; else
/// FENCE_ACTION. The one rule both the MAVLink services and the scenario runner act on.
pub fn response(cfg: &Config, new: u8, j: &Judgement, landed: bool) -> Response {
    match cfg.action {
        Action::ReportOnly => Response::Nothing,
        _ if landed => Response::Disarm,
        _ if j.distance(new) > GIVE_UP_DISTANCE_M => Response::Land,
        Action::RtlOrLand => Response::RtlOrLand,
        Action::Brake => Response::Brake,
        Action::Land => Response::Land,
    }
}

/// RTL's destination (AP_Rally's calc_best_rally_or_home_location): the nearest rally point
/// to `here` (NE, the frame of the points) unless every one is farther than `limit_m`
/// (RALLY_LIMIT_KM; 0 no limit); with `include_home` (RALLY_INCL_HOME) only if it is nearer
/// than home. Points and home are NED in one frame; the result is one of them.
pub fn rtl_destination(
    here: Vector2<f64>,
    home: Vector3<f64>,
    rally: &[Vector3<f64>],
    include_home: bool,
    limit_m: f64,
) -> Vector3<f64> {
    let dist = |p: &Vector3<f64>| (p.xy() - here).norm();
    let nearest = rally
        .iter()
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))
        .filter(|p| !(limit_m > 0.0 && dist(p) > limit_m));
    match nearest {
        Some(p) if !include_home || dist(p) < dist(&home) => *p,
        _ => home,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::Item;
    use mavlink::dialects::ardupilotmega::MavFrame;

    const HOME: GeoPoint = GeoPoint::CMAC;

    fn cfg(types: u8) -> Config {
        Config {
            types,
            action: Action::RtlOrLand,
            alt_max: 100.0,
            radius: 300.0,
            margin: 2.0,
        }
    }

    fn item(command: u16, p1: f32, north: f64, east: f64) -> Item {
        let (x, y, _) = HOME.offset(&Vector3::new(north, east, 0.0)).to_mavlink();
        Item {
            command,
            frame: MavFrame::MAV_FRAME_GLOBAL as u8,
            params: [p1, 0.0, 0.0, 0.0],
            x,
            y,
            z: 0.0,
            autocontinue: true,
        }
    }

    fn polygon(command: u16, ne: &[(f64, f64)]) -> Vec<Item> {
        ne.iter()
            .map(|&(n, e)| item(command, ne.len() as f32, n, e))
            .collect()
    }

    fn at(n: f64, e: f64) -> Option<Vector2<f64>> {
        Some(Vector2::new(n, e))
    }

    /// An L: the 100 m square with its north-east quarter cut out.
    fn l_shape() -> Vec<Item> {
        polygon(
            cmd::FENCE_POLYGON_INCLUSION,
            &[
                (0.0, 0.0),
                (100.0, 0.0),
                (100.0, 50.0),
                (50.0, 50.0),
                (50.0, 100.0),
                (0.0, 100.0),
            ],
        )
    }

    #[test]
    fn a_concave_inclusion_polygon_holds_its_notch_outside() {
        let zones = Zones::from_items(&l_shape(), &HOME);
        let c = cfg(POLYGON);
        let j = |n, e| judge(&c, &zones, POLYGON, at(n, e), Some(10.0));
        // Inside both arms; in the notch (inside the square's hull, outside the L); outside.
        assert_eq!(j(80.0, 20.0).breached(), 0);
        assert_eq!(j(20.0, 80.0).breached(), 0);
        let notch = j(75.0, 75.0);
        assert_eq!(notch.breached(), POLYGON);
        assert!((notch.polygon.unwrap() - 25.0).abs() < 0.05, "{notch:?}");
        assert_eq!(j(-10.0, 20.0).breached(), POLYGON);
        // Inside by 20 m: negative distance to the nearest edge.
        assert!((j(20.0, 20.0).polygon.unwrap() + 20.0).abs() < 0.05);
    }

    #[test]
    fn exclusion_zones_are_breached_inside_and_combine_with_inclusions() {
        let mut items = polygon(
            cmd::FENCE_POLYGON_EXCLUSION,
            &[(10.0, 10.0), (10.0, 30.0), (30.0, 30.0), (30.0, 10.0)],
        );
        items.push(item(cmd::FENCE_CIRCLE_EXCLUSION, 5.0, -50.0, 0.0));
        items.push(item(cmd::FENCE_CIRCLE_INCLUSION, 200.0, 0.0, 0.0));
        items.push(item(cmd::FENCE_RETURN_POINT, 0.0, 0.0, 0.0));
        let zones = Zones::from_items(&items, &HOME);
        let c = cfg(POLYGON);
        let j = |n, e| judge(&c, &zones, POLYGON, at(n, e), None);
        assert_eq!(j(0.0, 0.0).breached(), 0);
        assert_eq!(
            j(20.0, 20.0).breached(),
            POLYGON,
            "inside the exclusion square"
        );
        assert!((j(20.0, 20.0).polygon.unwrap() - 10.0).abs() < 0.05);
        assert_eq!(
            j(-52.0, 0.0).breached(),
            POLYGON,
            "inside the exclusion circle"
        );
        assert_eq!(j(-57.0, 0.0).breached(), 0);
        assert_eq!(
            j(0.0, 210.0).breached(),
            POLYGON,
            "outside the inclusion circle"
        );
        assert!((j(0.0, 210.0).polygon.unwrap() - 10.0).abs() < 0.05);
    }

    #[test]
    fn the_circle_and_the_altitude_fence_are_measured_from_home_and_the_margin_warns() {
        let zones = Zones::default();
        let c = Config {
            radius: 50.0,
            ..cfg(ALT_MAX | CIRCLE | POLYGON)
        };
        // No zones: POLYGON is not present even though configured.
        assert_eq!(c.present(&zones), ALT_MAX | CIRCLE);
        let j = |n: f64, h: f64| judge(&c, &zones, c.present(&zones), at(n, 0.0), Some(h));
        assert_eq!(j(30.0, 50.0).breached(), 0);
        assert_eq!(j(30.0, 50.0).margin, 0);
        // 1 m inside: within FENCE_MARGIN, not breached.
        assert_eq!(j(49.0, 10.0).breached(), 0);
        assert_eq!(j(49.0, 10.0).margin, CIRCLE);
        assert_eq!(j(50.5, 10.0).breached(), CIRCLE);
        assert_eq!(j(10.0, 100.0).breached(), ALT_MAX);
        assert_eq!(j(10.0, 99.0).margin, ALT_MAX);
        let both = j(60.0, 105.0);
        assert_eq!(both.breached(), ALT_MAX | CIRCLE);
        assert!((both.distance(CIRCLE | ALT_MAX) - 10.0).abs() < 1e-9);
        // Not enabled, or no position: not judged.
        assert_eq!(
            judge(&c, &zones, 0, at(60.0, 0.0), Some(200.0)).breached(),
            0
        );
        assert_eq!(judge(&c, &zones, CIRCLE, None, None).circle, None);
    }

    #[test]
    fn a_breach_is_new_once_then_again_only_20_m_further_out_or_after_coming_back() {
        let mut f = Fence::default();
        let t = |s: f64| Micros((s * 1e6) as u64);
        let circle = |d: f64| Judgement {
            circle: Some(d),
            ..Judgement::default()
        };
        assert_eq!(f.update(t(0.0), CIRCLE, &circle(-5.0)), 0);
        assert_eq!(f.update(t(1.0), CIRCLE, &circle(0.5)), CIRCLE);
        assert_eq!(f.breach_time(), Some(t(1.0)));
        assert_eq!(
            f.update(t(2.0), CIRCLE, &circle(15.0)),
            0,
            "still the same breach"
        );
        assert_eq!(
            f.update(t(3.0), CIRCLE, &circle(20.5)),
            CIRCLE,
            "the backup fence"
        );
        assert_eq!(f.count(), 2);
        assert_eq!(f.update(t(4.0), CIRCLE, &circle(-1.0)), 0);
        assert_eq!(f.breaches(), 0);
        assert_eq!(f.update(t(5.0), CIRCLE, &circle(0.1)), CIRCLE, "out again");
        // A mode change while breached: ten seconds of manual recovery.
        assert!(f.manual_recovery(t(5.5)));
        assert_eq!(f.update(t(6.0), CIRCLE, &circle(30.0)), 0);
        assert_eq!(f.breaches(), CIRCLE);
        assert_eq!(f.update(t(15.6), CIRCLE, &circle(60.0)), CIRCLE);
        // No position: the state holds. Disabled: cleared.
        assert_eq!(f.update(t(16.0), CIRCLE, &Judgement::default()), 0);
        assert_eq!(f.breaches(), CIRCLE);
        assert_eq!(f.update(t(17.0), 0, &Judgement::default()), 0);
        assert_eq!(f.breaches(), 0);
        assert!(
            !f.manual_recovery(t(18.0)),
            "nothing breached: nothing to recover"
        );
        // A zone breach is new only after the vehicle was back inside.
        let zone = |d: f64| Judgement {
            polygon: Some(d),
            ..Judgement::default()
        };
        assert_eq!(f.update(t(20.0), POLYGON, &zone(1.0)), POLYGON);
        assert_eq!(f.update(t(21.0), POLYGON, &zone(50.0)), 0);
        assert_eq!(f.update(t(22.0), POLYGON, &zone(-1.0)), 0);
        assert_eq!(f.update(t(23.0), POLYGON, &zone(1.0)), POLYGON);
    }

    #[test]
    fn fences_are_named_as_ardupilot_names_them() {
        assert_eq!(names(CIRCLE), "Circle fence");
        assert_eq!(names(ALT_MAX | CIRCLE), "Max Alt and Circle fences");
        assert_eq!(names(ALL), "Max Alt, Circle and Polygon fences");
        assert_eq!(names(0), "");
        assert_eq!(Action::of_param(3.0), Action::RtlOrLand);
        assert_eq!(Action::of_param(5.0), Action::Land);
        assert_eq!(Action::of_param(4.0), Action::Brake);
    }

    #[test]
    fn a_breach_is_answered_by_fence_action_on_the_ground_by_disarming_and_far_out_by_landing() {
        let j = |circle: f64| Judgement {
            circle: Some(circle),
            ..Judgement::default()
        };
        let with = |action: f64| Config {
            action: Action::of_param(action),
            ..cfg(CIRCLE)
        };
        assert_eq!(
            response(&with(1.0), CIRCLE, &j(0.1), false),
            Response::RtlOrLand
        );
        assert_eq!(response(&with(2.0), CIRCLE, &j(0.1), false), Response::Land);
        assert_eq!(
            response(&with(4.0), CIRCLE, &j(0.1), false),
            Response::Brake
        );
        assert_eq!(
            response(&with(0.0), CIRCLE, &j(0.1), true),
            Response::Nothing
        );
        assert_eq!(
            response(&with(1.0), CIRCLE, &j(0.1), true),
            Response::Disarm
        );
        assert_eq!(
            response(&with(1.0), CIRCLE, &j(100.5), false),
            Response::Land
        );
    }

    #[test]
    fn rtl_goes_to_the_nearest_rally_point_when_it_is_nearer_than_home() {
        let home = Vector3::new(0.0, 0.0, 0.0);
        let rally = [
            Vector3::new(100.0, 0.0, -5.0),
            Vector3::new(0.0, 300.0, 0.0),
        ];
        let here = Vector2::new(90.0, 10.0);
        assert_eq!(rtl_destination(here, home, &rally, true, 0.0), rally[0]);
        // Nearer home: home (RALLY_INCL_HOME 1); without home in the choice, the nearest point.
        let near_home = Vector2::new(20.0, 0.0);
        assert_eq!(rtl_destination(near_home, home, &rally, true, 0.0), home);
        assert_eq!(
            rtl_destination(near_home, home, &rally, false, 0.0),
            rally[0]
        );
        // Every point past RALLY_LIMIT_KM: home.
        let far = Vector2::new(0.0, 1000.0);
        assert_eq!(rtl_destination(far, home, &rally, false, 300.0), home);
        assert_eq!(rtl_destination(far, home, &[], true, 0.0), home);
    }
}
