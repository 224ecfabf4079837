//! The messages the page receives (docs/view.md lists them with their units).
//!
//! Two kinds: a [`Session`] (what is shown: live or a replay, and each vehicle's airframe) on
//! `GET /session.json`, and a [`Frame`] per vehicle per tick, over the WebSocket `/ws` (live)
//! or as the array `GET /replay.json` (a replay). Units are in the field names; frames are NED
//! about the plant's home.

use serde::{Deserialize, Serialize};

/// The schema version, bumped when a field changes meaning.
pub const SCHEMA_VERSION: u32 = 2;

/// What the page shows.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Session {
    /// [`SCHEMA_VERSION`].
    pub schema: u32,
    /// `live` (the WebSocket streams frames) or `replay` (`/replay.json` holds them).
    pub source: Source,
    /// What is shown: the banner's words, or the replayed file's name.
    pub title: String,
    /// Every vehicle in the scene.
    pub vehicles: Vec<VehicleInfo>,
}

/// Where the frames come from.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// A running simulator.
    Live,
    /// A recorded run.
    Replay,
}

/// One vehicle's fixed description.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct VehicleInfo {
    /// Instance number N (sysid 1 + N).
    pub vehicle: u16,
    /// Airframe name.
    pub airframe: String,
    /// Rotors in servo-channel order.
    pub rotors: Vec<RotorInfo>,
    /// Its mission and fence (live: as last downloaded from the vehicle; a frame's
    /// `plan_revision` says when to fetch the session again).
    pub plan: Plan,
    /// Where the page draws this vehicle's home, NED from the scene's origin, m: the vehicles
    /// of one `sitl up` share a home, so the k-th is drawn [`SCENE_SPACING_M`]·k east of it
    /// rather than inside the first.
    pub scene_offset_ned_m: [f64; 3],
}

/// A vehicle's mission and fence.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Plan {
    /// Bumped on every change of what follows (0: none known yet).
    pub revision: u32,
    /// The mission's places in flying order, NED from home, m (empty: no mission).
    pub waypoints_ned_m: Vec<[f64; 3]>,
    /// The geofence.
    pub fence: FenceShape,
}

/// The geofence as the vehicle has it: its uploaded zones and its parameters' fences.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct FenceShape {
    /// FENCE_ENABLE: the fences are enforced (the zones are drawn either way).
    pub enabled: bool,
    /// Uploaded polygons.
    pub polygons: Vec<FencePolygon>,
    /// Uploaded circles.
    pub circles: Vec<FenceCircle>,
    /// FENCE_RADIUS, m, when enabled with FENCE_TYPE's circle bit: a circle about home.
    pub home_radius_m: Option<f64>,
    /// FENCE_ALT_MAX, m above home, when enabled with FENCE_TYPE's altitude bit.
    pub alt_max_m: Option<f64>,
}

/// An uploaded fence polygon.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FencePolygon {
    /// Inclusion (stay inside) or exclusion (stay out).
    pub inclusion: bool,
    /// Vertices in order, north and east from home, m.
    pub vertices_ne_m: Vec<[f64; 2]>,
}

/// An uploaded fence circle.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FenceCircle {
    /// Inclusion (stay inside) or exclusion (stay out).
    pub inclusion: bool,
    /// Centre, north and east from home, m.
    pub centre_ne_m: [f64; 2],
    /// Radius, m.
    pub radius_m: f64,
}

/// East spacing of vehicles that share a home in the scene, m.
pub const SCENE_SPACING_M: f64 = 3.0;

/// One rotor's place and sense.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RotorInfo {
    /// Hub position, body FRD (forward, right, down), m.
    pub position_frd_m: [f64; 3],
    /// `cw` or `ccw`, seen from above.
    pub spin: String,
}

/// One vehicle's state at one instant.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Frame {
    /// Instance number N.
    pub vehicle: u16,
    /// Simulated time, s.
    pub t_s: f64,
    /// The plant's true state.
    pub truth: Truth,
    /// The autopilot's estimate (its telemetry), when heard.
    pub estimate: Option<Estimate>,
    /// The attitude target, degrees (ATTITUDE_TARGET, or a scenario's target), when known.
    pub target_attitude_deg: Option<[f64; 3]>,
    /// Rotor speeds in channel order, rad/s (null in replays that did not record them).
    pub rotor_rad_s: Option<[f64; 4]>,
    /// Motor commands, channels 1-4, µs.
    pub pwm_us: [f64; 4],
    /// ArduCopter's mode name (STABILIZE, ALT_HOLD, …), when heard.
    pub mode: Option<String>,
    /// Armed, as the vehicle last said.
    pub armed: bool,
    /// Wind at the vehicle, NED, m/s (null when not recorded).
    pub wind_ned_m_s: Option<[f64; 3]>,
    /// Battery voltage, V (null when unknown).
    pub battery_v: Option<f64>,
    /// Battery remaining, % (null when unknown).
    pub battery_pct: Option<f64>,
    /// The vehicle's [`Plan::revision`] now: when it differs from the session's, the page
    /// fetches `/session.json` again.
    pub plan_revision: u32,
}

/// The true state.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Truth {
    /// Position NED from home, m.
    pub position_ned_m: [f64; 3],
    /// Velocity NED, m/s.
    pub velocity_ned_m_s: [f64; 3],
    /// Roll, pitch, yaw, degrees.
    pub attitude_deg: [f64; 3],
}

/// The vehicle's own estimate.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Estimate {
    /// Roll, pitch, yaw, degrees.
    pub attitude_deg: [f64; 3],
    /// Position NED from home, m (null before the filter has one).
    pub position_ned_m: Option<[f64; 3]>,
}

/// What a page may send: anything else (or anything larger than [`MAX_INBOUND_BYTES`]) closes
/// its connection.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Inbound {
    /// A keep-alive; answered with nothing.
    Ping,
}

/// The largest message a page may send, bytes.
pub const MAX_INBOUND_BYTES: usize = 1024;
