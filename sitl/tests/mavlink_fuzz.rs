//! Hostile MAVLink input flown in process: the autopilot's `Services` (the real MAVLink path,
//! no sockets) on the real plant, stepped at 400 Hz on vehicle time, with datagrams fed in
//! between steps. Issue 11 item 4: no attitude target, pilot input or other frame may tilt the
//! vehicle past ANGLE_MAX + 5° or make its state NaN.
//!
//! Seeded and bounded; each test prints its seed (`KESTREL_FUZZ_SEED` overrides it).

use autopilot::mav::frame::{self, Payload, Sender};
use autopilot::mav::link::{Carrier, LinkConfig};
use autopilot::mav::{Config, Services};
use autopilot::{Micros, Params};
use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;
use nalgebra::UnitQuaternion;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const RATE_HZ: f64 = 400.0;
const GCS: Sender = Sender {
    sysid: 255,
    compid: 190,
    seq: 0,
};
/// ANGLE_MAX's default, degrees.
const ANGLE_MAX_DEG: f64 = 30.0;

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
    /// Hovering at `height` m facing `yaw_deg`, armed, in `mode`.
    fn hovering(height: f64, yaw_deg: f64, mode: u32, seed: u64) -> Rig {
        let options = PlantOptions {
            initial: InitialState {
                position_ned: [0.0, 0.0, -height],
                attitude_deg: [0.0, 0.0, yaw_deg],
                motors_at_hover: true,
                ..Default::default()
            },
            ..Default::default()
        };
        let plant = Plant::new(&Airframe::default_quad(), options, seed).expect("plant");
        let s = Services::new(
            Params::default(),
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
        rig.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 21196.0, 0.0, 0.0]);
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

#[test]
fn probe_eps() {
    for eps in [0.0, 1e-4, -1e-4] {
        let mut r = Rig::hovering(20.0, 0.0, 20, 1);
        for _ in 0..40 {
            r.lean_target(eps, 0.0);
            r.run(0.05);
        }
        r.max_tilt_deg = 0.0;
        r.target([0.0, 1.0, 0.0, 0.0], 7, 0.5);
        r.run(0.05);
        for _ in 0..60 {
            r.lean_target(eps, 0.0);
            r.run(0.05);
        }
        println!("eps {eps}: tilt {:.1}", r.max_tilt_deg);
    }
}

#[test]
fn probe_flip() {
    for mode in [4u32, 20] {
        for yaw_deg in [0.0, 45.0, 100.0, 179.0, -179.0, -90.0] {
            for height in [1.0, 2.5, 20.0] {
                for gap in [1usize, 2, 8, 20] {
                    let mut r = Rig::hovering(height, yaw_deg, mode, 1);
                    let yaw = r.yaw();
                    for _ in 0..40 {
                        r.level_target(yaw);
                        r.run(0.05);
                    }
                    r.max_tilt_deg = 0.0;
                    r.target([0.0, 1.0, 0.0, 0.0], 7, 0.5);
                    for _ in 0..gap {
                        r.step();
                    }
                    for _ in 0..60 {
                        r.level_target(yaw);
                        r.run(0.05);
                    }
                    println!(
                        "mode {mode} yaw {yaw_deg} h {height} gap {gap}: tilt {:.1} lowest {:.2}",
                        r.max_tilt_deg, r.lowest_m
                    );
                }
            }
        }
    }
}
