//! Hostile MAVLink input flown in process: the autopilot's `Services` (the real MAVLink path,
//! no sockets) on the real plant, stepped at 400 Hz on vehicle time, with datagrams fed in
//! between steps. No attitude target, pilot input or other frame may tilt the
//! vehicle past ANGLE_MAX + 5° or make its state NaN.
//!
//! Seeded and bounded; each test prints its seed (`KESTREL_FUZZ_SEED` overrides it).

use autopilot_core::mav::frame::{self, Payload, Sender};
use autopilot_core::mav::link::{Carrier, LinkConfig};
use autopilot_core::mav::{Config, Services};
use autopilot_core::{Micros, Params};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{Message, MessageData};
use nalgebra::UnitQuaternion;
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const RATE_HZ: f64 = 400.0;
const GCS: Sender = Sender {
    sysid: 255,
    compid: 190,
    seq: 0,
};
/// ANGLE_MAX's default, degrees.
const ANGLE_MAX_DEG: f64 = 30.0;

/// When the plant's GPS receiver first has a fix.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fix {
    /// After the airframe's cold start (3 s): the first seconds fly on the IMU alone.
    ColdStart,
    /// From the first step: a vehicle flying GUIDED has had its fix since before take-off.
    AtStart,
}

/// The vehicle's services and the plant, stepped together.
struct Rig {
    s: Services,
    plant: Plant,
    /// Largest tilt seen since the last `reset_max`, degrees.
    max_tilt_deg: f64,
    lowest_m: f64,
}

fn tilt_deg(q: &UnitQuaternion<f64>) -> f64 {
    let up = q * nalgebra::Vector3::z();
    up.z.clamp(-1.0, 1.0).acos().to_degrees()
}

impl Rig {
    /// Hovering at `height` m facing `yaw_deg`, armed, in `mode`, the GPS still in its cold start.
    fn hovering(height: f64, yaw_deg: f64, mode: u32, seed: u64) -> Rig {
        Rig::hovering_on(height, yaw_deg, mode, seed, Fix::ColdStart)
    }

    /// As [`Rig::hovering`], with the GPS receiver's fix as `fix` says.
    fn hovering_on(height: f64, yaw_deg: f64, mode: u32, seed: u64, fix: Fix) -> Rig {
        let options = PlantOptions {
            initial: InitialState {
                position_ned: [0.0, 0.0, -height],
                attitude_deg: [0.0, 0.0, yaw_deg],
                motors_at_hover: true,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut airframe = Airframe::default_quad();
        if fix == Fix::AtStart {
            airframe.sensors.gps.cold_start = 0.0;
        }
        let plant = Plant::new(&airframe, options, seed).expect("plant");
        // An airborne start has no GPS fix for the receiver's cold start, and in GUIDED the EKF
        // failsafe would land it: these tests are about attitude targets, so it is off.
        let mut params = Params::default();
        params.set("FS_EKF_THRESH", 0.0).expect("valid");
        let s = Services::new(
            params,
            Config {
                sysid: 1,
                links: vec![LinkConfig {
                    name: "fuzz".into(),
                    carrier: Carrier::Datagram,
                    trusted: false,
                }],
                signing: None,
                signing_epoch_base: 0,
                log_received: false,
            },
        );
        let mut rig = Rig {
            s,
            plant,
            max_tilt_deg: 0.0,
            lowest_m: height,
        };
        rig.step();
        rig.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, mode as f32, 0.0, 0.0]);
        assert_eq!(rig.s.vehicle().mode().number(), mode, "mode set");
        // Forced: an airborne start was armed long before.
        rig.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 21196.0, 0.0, 0.0],
        );
        assert!(rig.s.vehicle().is_armed(), "armed");
        rig
    }

    fn now(&self) -> Micros {
        Micros((self.plant.time() * 1e6).round() as u64)
    }

    fn send_payload(&mut self, p: &Payload) {
        let bytes = frame::encode(p, GCS, None);
        let now = self.now();
        self.s.handle(now, 0, &bytes);
    }

    fn send(&mut self, msg: &MavMessage) {
        self.send_payload(&msg.into());
    }

    fn command(&mut self, id: MavCmd, p: [f32; 4]) {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            command: id,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
    }

    fn target(&mut self, q: [f32; 4], type_mask: u8, thrust: f32) {
        self.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            q,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(type_mask),
            thrust,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
    }

    fn level_target(&mut self, yaw: f64) {
        self.lean_target(0.0, yaw);
    }

    fn lean_target(&mut self, roll: f64, yaw: f64) {
        let q = UnitQuaternion::from_euler_angles(roll, 0.0, yaw);
        let c = q.coords; // x, y, z, w
        self.target([c.w as f32, c.x as f32, c.y as f32, c.z as f32], 7, 0.5);
    }

    fn step(&mut self) {
        let now = self.now();
        let sensors = sitl::scenario::runner::sensor_inputs(&self.plant);
        let out = self.s.step(now, &sensors, None);
        let _ = self.s.poll(now);
        for pwm in out.pwm_us {
            assert!(pwm.is_finite(), "PWM NaN at {now:?}");
        }
        self.plant.step(&out.pwm_us, 1.0 / RATE_HZ);
        let st = self.plant.state();
        assert!(
            st.position.iter().all(|v| v.is_finite()),
            "plant state NaN at {now:?}"
        );
        self.max_tilt_deg = self.max_tilt_deg.max(tilt_deg(&st.unit_attitude()));
        self.lowest_m = self.lowest_m.min(-st.position.z);
    }

    fn run(&mut self, secs: f64) {
        for _ in 0..(secs * RATE_HZ).round() as usize {
            self.step();
        }
    }

    fn yaw(&self) -> f64 {
        self.plant.state().unit_attitude().euler_angles().2
    }
}

fn seed(default: u64) -> u64 {
    let s = std::env::var("KESTREL_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default);
    println!("seed {s} (KESTREL_FUZZ_SEED={s} to reproduce)");
    s
}

/// The sweep's seen input flown on the plant: level targets at 20 Hz with one half-turn target
/// (q = [0, 1, 0, 0], type_mask 7) among them, in both guided modes, facing several ways, at
/// 2.5 m. Before, every one of these rolled right over (tilt 177-180°) and hit the ground.
#[test]
fn a_half_turn_target_between_level_targets_does_not_flip_the_vehicle() {
    for mode in [4u32, 20] {
        for yaw_deg in [0.0, 100.0, 180.0, -90.0] {
            for frames in [1usize, 20] {
                let mut r = Rig::hovering(2.5, yaw_deg, mode, 1);
                let yaw = r.yaw();
                for _ in 0..20 {
                    r.level_target(yaw);
                    r.run(0.05);
                }
                r.max_tilt_deg = 0.0;
                r.target([0.0, 1.0, 0.0, 0.0], 7, 0.5);
                for _ in 0..frames {
                    r.step();
                }
                for _ in 0..60 {
                    r.level_target(yaw);
                    r.run(0.05);
                }
                assert!(
                    r.max_tilt_deg <= ANGLE_MAX_DEG + 5.0 && r.lowest_m > 1.5,
                    "mode {mode} facing {yaw_deg}° ({frames} steps): tilt {:.1}°, lowest {:.2} m",
                    r.max_tilt_deg,
                    r.lowest_m
                );
            }
        }
    }
}

/// The sweep's full-stick burst: at 2.5 m in STABILIZE and ALT_HOLD, MANUAL_CONTROL at 20 Hz
/// with roll and pitch thrown to random corners of the sticks (±1000 or 0 each) for 5 s, the
/// throttle at mid-stick; then the sticks centred for 3 s. The sweep saw this end on the ground
/// rocking ±80°: the lean stays inside ANGLE_MAX + 5° and the vehicle upright after.
#[test]
fn a_full_stick_burst_at_two_and_a_half_metres_leans_no_more_than_angle_max() {
    let seed = seed(7);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for mode in [0u32, 2] {
        let mut r = Rig::hovering(2.5, 0.0, mode, seed);
        let stick = |r: &mut Rig, x: i16, y: i16| {
            r.send(&MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x,
                y,
                z: 500,
                r: 0,
                target: 1,
                ..Default::default()
            }));
            r.run(0.05);
        };
        for _ in 0..100 {
            let x = *[-1000i16, 0, 1000].choose(&mut rng).expect("non-empty");
            let y = *[-1000i16, 0, 1000].choose(&mut rng).expect("non-empty");
            stick(&mut r, x, y);
        }
        let burst = r.max_tilt_deg;
        r.max_tilt_deg = 0.0;
        for _ in 0..60 {
            stick(&mut r, 0, 0);
        }
        let tilt_after = tilt_deg(&r.plant.state().unit_attitude());
        println!(
            "mode {mode}: burst tilt {burst:.1}°, after {:.1}° (now {tilt_after:.1}°), lowest {:.2} m",
            r.max_tilt_deg, r.lowest_m
        );
        assert!(
            burst <= ANGLE_MAX_DEG + 5.0,
            "mode {mode}: tilt {burst:.1}° in the burst"
        );
        assert!(
            tilt_after < 5.0,
            "mode {mode}: {tilt_after:.1}° after the sticks centred"
        );
    }
}

const EXTREME_F32: [f32; 14] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    std::f32::consts::FRAC_1_SQRT_2,
    -std::f32::consts::FRAC_1_SQRT_2,
    1e-30,
    1e30,
    -1e30,
    f32::MAX,
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
];

/// A random quaternion as a hostile GCS might send it: extreme components, half turns about
/// horizontal axes (the sweep's flip), or a random unit quaternion.
fn hostile_q(rng: &mut ChaCha8Rng) -> [f32; 4] {
    match rng.random_range(0..3) {
        0 => std::array::from_fn(|_| *EXTREME_F32.choose(rng).expect("non-empty")),
        1 => {
            let a: f32 = rng.random_range(-3.2..3.2);
            [0.0, a.cos(), a.sin(), 0.0]
        }
        _ => {
            let v: [f32; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let n = v.iter().map(|c| c * c).sum::<f32>().sqrt().max(1e-6);
            v.map(|c| c / n)
        }
    }
}

/// One seed's hostile flights: 24 runs, each hovering at 30 m facing a random way in one of the
/// guided modes, with hostile targets at random moments between level ones; the largest tilt
/// of each run, degrees, with its mode and heading.
fn hostile_flights(seed: u64, fix: Fix) -> Vec<(u64, u32, f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut flights = Vec::new();
    for run in 0..24 {
        let mode = if run % 2 == 0 { 4 } else { 20 };
        let yaw_deg = rng.random_range(-180.0..180.0);
        let mut r = Rig::hovering_on(30.0, yaw_deg, mode, seed + run, fix);
        let yaw = r.yaw();
        for _ in 0..100 {
            if rng.random_bool(0.3) {
                let q = hostile_q(&mut rng);
                let mask = *[0u8, 7, 128, 135, 64, 71, rng.random()]
                    .choose(&mut rng)
                    .expect("non-empty");
                r.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                    q,
                    body_roll_rate: *EXTREME_F32.choose(&mut rng).expect("non-empty"),
                    body_pitch_rate: *EXTREME_F32.choose(&mut rng).expect("non-empty"),
                    body_yaw_rate: *EXTREME_F32.choose(&mut rng).expect("non-empty"),
                    type_mask: AttitudeTargetTypemask::from_bits_truncate(mask),
                    thrust: 0.5,
                    target_system: 1,
                    target_component: 1,
                    ..Default::default()
                }));
            } else {
                r.level_target(yaw);
            }
            for _ in 0..rng.random_range(1..=40) {
                r.step();
            }
        }
        flights.push((run, mode, yaw_deg, r.max_tilt_deg));
    }
    flights
}

/// The largest tilt over `seeds` × 24 hostile runs with the GPS `fix`, each run held to
/// ANGLE_MAX + 5°.
fn assert_hostile_runs_stay_inside_angle_max(seeds: std::ops::Range<u64>, fix: Fix) {
    let mut worst = (0.0f64, String::new());
    for seed in seeds.clone() {
        for (run, mode, yaw_deg, tilt) in hostile_flights(seed, fix) {
            let at = format!("seed {seed} run {run} (mode {mode}, facing {yaw_deg:.0}°, {fix:?})");
            assert!(tilt <= ANGLE_MAX_DEG + 5.0, "{at}: tilt {tilt:.1}°");
            if tilt > worst.0 {
                worst = (tilt, at);
            }
        }
    }
    println!(
        "largest tilt over seeds {seeds:?} x 24 runs: {:.1}° at {} (ANGLE_MAX {ANGLE_MAX_DEG}°)",
        worst.0, worst.1
    );
}

/// Hostile attitude targets in GUIDED with the GPS fixed (as GUIDED flies): the tilt never
/// passes ANGLE_MAX + 5°. Before the roll and pitch plans came down to a quarter of the hover
/// authority (ATC_RLL_FF, ATC_PIT_FF 0.85 → 0.25) and braked harder when a turn would lead past
/// ANGLE_MAX (`attitude::keep_inside`), 105 of 3,840 such runs leaned past 35° and the worst
/// rolled to 138°. Measured over seeds 1-2000 (48,000 runs): worst 32.8°; shares of 0.34 and
/// 0.5 passed 35° (37.2°, 58.5°).
#[test]
fn hostile_attitude_targets_never_tilt_past_angle_max() {
    let first = seed(1);
    assert_hostile_runs_stay_inside_angle_max(first..first + 80, Fix::AtStart);
}

/// The same hostile targets flown in the GPS's cold start, on the IMU alone, where the filter's
/// tilt drifts with the unobserved horizontal motion (the controller holds its estimate inside
/// ANGLE_MAX; the truth leans a few degrees more): still inside ANGLE_MAX + 5°. Measured over
/// seeds 1-1000 (24,000 runs): worst 34.7°.
#[test]
fn hostile_attitude_targets_without_a_gps_fix_never_tilt_past_angle_max() {
    let first = seed(1);
    assert_hostile_runs_stay_inside_angle_max(first..first + 40, Fix::ColdStart);
}

/// A value no field holds by chance: float fields are set to it through serde (which cannot
/// carry NaN or infinities), then its bytes in the payload are replaced by extreme floats.
const SENTINEL: f32 = 1_234_567.0;

const EXTREME_INTS: [i128; 22] = [
    0,
    1,
    2,
    4,
    7,
    20,
    127,
    128,
    255,
    400,
    1500,
    2000,
    21196,
    32767,
    -1,
    -32768,
    65535,
    2_147_483_647,
    -2_147_483_648,
    4_294_967_295,
    i64::MIN as i128,
    u64::MAX as i128,
];

/// One message's fuzzable shape: its default as JSON, and per numeric leaf its path and, for
/// integer fields, the extreme values its type holds (None: a float field).
struct Shape {
    base: Value,
    leaves: Vec<(Vec<PathPart>, Option<Vec<Value>>)>,
}

#[derive(Clone)]
enum PathPart {
    Key(String),
    Index(usize),
}

fn at<'a>(v: &'a mut Value, path: &[PathPart]) -> &'a mut Value {
    path.iter().fold(v, |v, p| match p {
        PathPart::Key(k) => &mut v[k.as_str()],
        PathPart::Index(i) => &mut v[*i],
    })
}

fn numeric_leaves(v: &Value, path: Vec<PathPart>, out: &mut Vec<(Vec<PathPart>, bool)>) {
    match v {
        Value::Number(n) => out.push((path, n.is_f64())),
        Value::Object(m) => {
            for (k, v) in m {
                let mut p = path.clone();
                p.push(PathPart::Key(k.clone()));
                numeric_leaves(v, p, out);
            }
        }
        Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                let mut p = path.clone();
                p.push(PathPart::Index(i));
                numeric_leaves(v, p, out);
            }
        }
        _ => {}
    }
}

fn shape(id: u32) -> Option<Shape> {
    let base = serde_json::to_value(MavMessage::default_message_from_id(id)?).ok()?;
    let mut found = vec![];
    numeric_leaves(&base, vec![], &mut found);
    let leaves = found
        .into_iter()
        .map(|(path, float)| {
            if float {
                return (path, None);
            }
            let fits = EXTREME_INTS
                .iter()
                .filter_map(|&n| {
                    let value: Value = if n < 0 {
                        (n as i64).into()
                    } else {
                        (n as u64).into()
                    };
                    let mut v = base.clone();
                    *at(&mut v, &path) = value.clone();
                    serde_json::from_value::<MavMessage>(v).ok().map(|_| value)
                })
                .collect();
            (path, Some(fits))
        })
        .collect();
    Some(Shape { base, leaves })
}

/// MAV_CMD ids worth hitting often: the ones the vehicle acts on.
const HANDLED_COMMANDS: [u16; 8] = [400, 176, 511, 510, 512, 520, 22, 21];

/// A frame of `shape` with extreme values in every numeric field, or None when the frame is
/// one documented to end a hover on purpose (see the test).
fn hostile_frame(id: u32, shape: &Shape, rng: &mut ChaCha8Rng) -> Option<Payload> {
    let mut v = shape.base.clone();
    for (path, fits) in &shape.leaves {
        *at(&mut v, path) = match fits {
            None => SENTINEL.into(),
            Some(values) if values.is_empty() => continue,
            Some(values) => values.choose(rng).expect("non-empty").clone(),
        };
    }
    let msg: MavMessage = serde_json::from_value(v).ok()?;
    let mut p: Payload = (&msg).into();
    let is_command = id == COMMAND_LONG_DATA::ID || id == COMMAND_INT_DATA::ID;
    if is_command {
        p.bytes.resize(p.bytes.len().max(35), 0);
        let cmd = if rng.random_bool(0.5) {
            *HANDLED_COMMANDS.choose(rng).expect("non-empty")
        } else {
            rng.random()
        };
        p.bytes[28..30].copy_from_slice(&cmd.to_le_bytes());
        if rng.random_bool(0.7) {
            p.bytes[30] = 1;
            p.bytes[31] = 1;
        }
    }
    // Every float field: an extreme value (NaN, infinities, 1e30, ...).
    let pattern = SENTINEL.to_le_bytes();
    let mut k = 0;
    while k + 4 <= p.bytes.len() {
        if p.bytes[k..k + 4] == pattern {
            let x = *EXTREME_F32.choose(rng).expect("non-empty");
            p.bytes[k..k + 4].copy_from_slice(&x.to_le_bytes());
            k += 4;
        } else {
            k += 1;
        }
    }
    let pattern = f64::from(SENTINEL).to_le_bytes();
    for k in 0..p.bytes.len().saturating_sub(7) {
        if p.bytes[k..k + 8] == pattern {
            let x = f64::from(*EXTREME_F32.choose(rng).expect("non-empty"));
            p.bytes[k..k + 8].copy_from_slice(&x.to_le_bytes());
        }
    }
    if is_command {
        let f = |at: usize| f32::from_le_bytes(p.bytes[at..at + 4].try_into().expect("4"));
        let cmd = u16::from_le_bytes([p.bytes[28], p.bytes[29]]);
        // Excluded: a forced disarm, LAND, and mode changes away from the guided modes.
        let forced_disarm = cmd == 400 && f(0) == 0.0 && f(4) == 21196.0;
        let leaves_guided = cmd == 176 && [0.0, 2.0, 9.0].contains(&f(4));
        if forced_disarm || cmd == 21 || leaves_guided {
            return None;
        }
    }
    #[allow(deprecated)]
    if let MavMessage::SET_MODE(m) = &msg
        && [0, 2, 9].contains(&m.custom_mode)
    {
        return None;
    }
    // Parameters change the vehicle itself (gains, ANGLE_MAX, the mass it models): a tuning
    // of its own, not input it must ride out; PARAM_SET's own checks are in tests elsewhere.
    if matches!(msg, MavMessage::PARAM_SET(_)) {
        return None;
    }
    Some(p)
}

/// In process: every message of the ardupilotmega dialect with extreme
/// values in every field, at 800 frames/s of vehicle time, for 60 s while hovering in GUIDED
/// with signing off (the GCS's level target at 20 Hz meanwhile): the tilt never passes
/// ANGLE_MAX + 5° and nothing goes NaN.
///
/// Left out, as they end a hover on purpose: a disarm with the force code, NAV_LAND, DO_SET_MODE
/// and SET_MODE to STABILIZE, ALT_HOLD or LAND, and PARAM_SET (see `hostile_frame`).
#[test]
fn structured_fuzz_of_every_message_while_hovering_keeps_the_tilt_within_angle_max() {
    let seed = seed(800);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let shapes: Vec<(u32, Shape)> = MavMessage::all_ids()
        .iter()
        .filter_map(|&id| shape(id).map(|s| (id, s)))
        .collect();
    assert!(shapes.len() > 200, "{} message shapes", shapes.len());
    let mut r = Rig::hovering(20.0, 0.0, 4, seed);
    let yaw = r.yaw();
    let (mut sent, mut left_out) = (0usize, 0usize);
    // 800 frames/s at 400 Hz: two a step; every message id in turn, then at random.
    for step in 0..(60.0 * RATE_HZ) as usize {
        if step % 20 == 0 {
            r.level_target(yaw);
        }
        for k in 0..2 {
            let n = 2 * step + k;
            let (id, shape) = if n < shapes.len() {
                &shapes[n]
            } else {
                shapes.choose(&mut rng).expect("non-empty")
            };
            match hostile_frame(*id, shape, &mut rng) {
                Some(p) => {
                    r.send_payload(&p);
                    sent += 1;
                }
                None => left_out += 1,
            }
        }
        r.step();
        assert!(
            r.max_tilt_deg <= ANGLE_MAX_DEG + 5.0,
            "seed {seed}: tilt {:.1}° at {:.2} s",
            r.max_tilt_deg,
            r.plant.time()
        );
    }
    println!(
        "{sent} frames of {} messages sent, {left_out} left out; max tilt {:.1}°, armed {}",
        shapes.len(),
        r.max_tilt_deg,
        r.s.vehicle().is_armed()
    );
    assert!(r.s.vehicle().is_armed(), "still flying");
}
