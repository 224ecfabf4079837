//! The plant: airframe + rigid body + motors + ground + environment + sensors + faults, stepped
//! one control frame at a time with explicit inputs. No sockets, no clocks, no threads.

use nalgebra::{UnitQuaternion, Vector3, Vector4};
use serde::Deserialize;

use crate::airframe::Airframe;
pub use crate::battery::BatteryState;
use crate::control::{Control, Hand, RcTx};
use crate::dynamics::{Inputs, Model, State, Step};
use crate::environment::{Disturbance, Wind, WindConfig, disturbance_at};
use crate::faults::{self, Fault, FaultError};
use crate::noise::Noise;
use crate::sensors::{GpsTruth, Home, SensorSample, Sensors, Truth};

/// Initial condition of a run.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialState {
    /// Position NED, m (z = 0 is the ground; airborne starts have z < 0).
    pub position_ned: [f64; 3],
    /// Velocity NED, m/s.
    pub velocity_ned: [f64; 3],
    /// Roll, pitch, yaw, degrees (an adverse start, Fig. 9).
    pub attitude_deg: [f64; 3],
    /// Body rates, deg/s.
    pub rates_dps: [f64; 3],
    /// Start with every rotor at hover speed (an airborne start) instead of stopped.
    pub motors_at_hover: bool,
}

/// How a run is set up. `Default` is a vehicle on the ground, level, motors stopped, noisy
/// sensors, calm air, physics at 1.2 kHz.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantOptions {
    /// Physics rate: each frame is split into `ceil(frame_dt × rate)` equal RK4 sub-steps, Hz.
    pub physics_rate_hz: f64,
    /// Mount the frame on the 3-DOF test bench (Fig. 5) instead of free flight.
    pub bench: bool,
    /// Flat ground at z = 0 (off: free space, for physics studies).
    pub ground: bool,
    /// Sensor noise, biases and bias walk (off: ideal sensors).
    pub sensor_noise: bool,
    /// Initial condition.
    pub initial: InitialState,
    /// Wind.
    pub wind: WindConfig,
    /// Scheduled disturbances.
    pub disturbances: Vec<Disturbance>,
    /// Scheduled faults.
    pub faults: Vec<Fault>,
    /// Where the NED origin (the ground at the start point) is on Earth: what the GPS reports
    /// positions about. Default: ArduPilot's SITL home, CMAC.
    pub home: Home,
}

impl Default for PlantOptions {
    fn default() -> Self {
        PlantOptions {
            physics_rate_hz: 1200.0,
            bench: false,
            ground: true,
            sensor_noise: true,
            initial: InitialState::default(),
            wind: WindConfig::default(),
            disturbances: Vec::new(),
            faults: Vec::new(),
            home: Home::default(),
        }
    }
}

/// Why options cannot be used with an airframe.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptionsError {
    /// A fault that cannot happen on this vehicle.
    #[error("fault {index}: {source}")]
    Fault {
        /// Position in the fault list.
        index: usize,
        /// What is wrong.
        source: FaultError,
    },
    /// Physics rate not positive.
    #[error("physics rate {0} Hz must be positive")]
    PhysicsRate(f64),
    /// Home not a place on Earth.
    #[error(
        "home {0:?} is not a place on Earth (latitude ±89°, longitude ±180°, altitude -500..9000 m)"
    )]
    Home(Home),
}

/// The simulated vehicle.
#[derive(Debug, Clone)]
pub struct Plant {
    airframe: Airframe,
    options: PlantOptions,
    seed: u64,
    model: Model,
    state: State,
    time_ns: u64,
    on_ground: bool,
    wind: Wind,
    wind_rng: Noise,
    sensors: Sensors,
    inputs: Inputs,
    /// The sub-step of the last frame (frames keep their length: its exponential is reused).
    step: Option<Step>,
    battery: BatteryState,
    /// Velocity change (NED, m/s) and rotation (body, rad) the ground imposed this frame by
    /// stopping and levelling the vehicle at touchdown, for the IMU to see.
    contact_dv: Vector3<f64>,
    contact_dtheta: Vector3<f64>,
    /// A hand holding the frame (the control port's `hand`), if one does.
    held: Option<Held>,
    /// What the simulated transmitter sends (the control port's `rc`).
    rc: RcTx,
    /// The transmitter was switched on (any `rc` command): until then the reply carries no
    /// `rc` key and the autopilot has no receiver, as a vehicle flown from a GCS alone.
    rc_on: bool,
}

/// The frame in a hand: where it is held and how it turns.
#[derive(Debug, Clone, Copy)]
struct Held {
    position: Vector3<f64>,
    attitude: UnitQuaternion<f64>,
    /// Body rates, rad/s.
    spin: Vector3<f64>,
}

impl Plant {
    /// A plant at its initial condition; `seed` drives every random process.
    pub fn new(
        airframe: &Airframe,
        options: PlantOptions,
        seed: u64,
    ) -> Result<Self, OptionsError> {
        if options.physics_rate_hz.is_nan() || options.physics_rate_hz <= 0.0 {
            return Err(OptionsError::PhysicsRate(options.physics_rate_hz));
        }
        if !options.home.is_valid() {
            return Err(OptionsError::Home(options.home));
        }
        for (index, f) in options.faults.iter().enumerate() {
            f.validate(airframe.motors.len())
                .map_err(|source| OptionsError::Fault { index, source })?;
        }
        let model = Model::new(airframe, options.bench);
        let wind_rng = Noise::stream(seed, 5);
        let init = &options.initial;
        let [roll, pitch, yaw] = init.attitude_deg.map(f64::to_radians);
        let mut position = Vector3::from(init.position_ned);
        if options.bench {
            position.z = -airframe.bench.pivot_height;
        }
        let omega = if init.motors_at_hover {
            airframe.hover_omega()
        } else {
            0.0
        };
        let state = State {
            position,
            velocity: Vector3::from(init.velocity_ned),
            attitude: *UnitQuaternion::from_euler_angles(roll, pitch, yaw).quaternion(),
            rates: Vector3::from(init.rates_dps.map(f64::to_radians)),
            omega: Vector4::repeat(omega),
        };
        let mut plant = Plant {
            model,
            state,
            time_ns: 0,
            on_ground: false,
            wind: Wind::new(options.wind.clone()),
            wind_rng,
            sensors: Sensors::at(&airframe.sensors, options.sensor_noise, seed, &options.home),
            inputs: Inputs::default(),
            step: None,
            battery: BatteryState::full(&airframe.battery),
            contact_dv: Vector3::zeros(),
            contact_dtheta: Vector3::zeros(),
            held: None,
            rc: RcTx::default(),
            rc_on: false,
            airframe: airframe.clone(),
            options,
            seed,
        };
        plant.inputs.omega_cmd = Vector4::repeat(omega);
        plant.resolve_ground();
        plant.sample_sensors();
        Ok(plant)
    }

    /// Back to the initial condition with the same seed: the same run again. What the person
    /// at the vehicle does (the transmitter's sticks) carries over; a hand lets go.
    pub fn reset(&mut self) {
        let (rc, rc_on) = (self.rc, self.rc_on);
        *self = Plant::new(&self.airframe, self.options.clone(), self.seed)
            .expect("options were valid when the plant was built");
        self.rc = rc;
        self.rc_on = rc_on;
    }

    /// Applies one command of the control port (`crate::control`) and gives its answer: `ok`,
    /// or for [`Control::State`] the state as one JSON line. A hand takes the frame where it is
    /// (heading kept for a pose); released, the frame drops on its legs.
    pub fn control(&mut self, c: Control) -> String {
        match c {
            Control::Hold(hand) => {
                let now = self.state.unit_attitude();
                let (_, _, yaw) = now.euler_angles();
                let euler = |[r, p, y]: [f64; 3]| {
                    UnitQuaternion::from_euler_angles(
                        r.to_radians(),
                        p.to_radians(),
                        y.to_radians(),
                    )
                };
                let (attitude, spin) = match hand {
                    Hand::Pose(pose) => {
                        let (r, p) = pose.roll_pitch_deg();
                        (euler([r, p, yaw.to_degrees()]), Vector3::zeros())
                    }
                    Hand::Attitude(a) => (euler(a), Vector3::zeros()),
                    Hand::Spin(rates) => (now, Vector3::from(rates.map(f64::to_radians))),
                };
                let position = self.held.map_or(self.state.position, |h| h.position);
                self.held = Some(Held {
                    position,
                    attitude,
                    spin,
                });
                self.apply_hold(0.0);
                "ok".into()
            }
            Control::Release => {
                self.held = None;
                "ok".into()
            }
            Control::Rc(tx) => {
                self.rc = tx;
                self.rc_on = true;
                "ok".into()
            }
            Control::State => self.state_json(),
        }
    }

    /// What the simulated transmitter sends now.
    pub fn rc(&self) -> RcTx {
        self.rc
    }

    /// Whether a hand holds the frame.
    pub fn held(&self) -> bool {
        self.held.is_some()
    }

    /// The state as the control port's `state` reports it: one JSON object.
    pub fn state_json(&self) -> String {
        let s = &self.state;
        let (roll, pitch, yaw) = s.unit_attitude().euler_angles();
        let rpm = 60.0 / (2.0 * std::f64::consts::PI);
        serde_json::json!({
            "time_s": self.time(),
            "position_ned_m": [s.position.x, s.position.y, s.position.z],
            "velocity_ned_mps": [s.velocity.x, s.velocity.y, s.velocity.z],
            "attitude_deg": [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()],
            "rates_dps": s.rates.iter().map(|r| r.to_degrees()).collect::<Vec<_>>(),
            "motor_rpm": s.omega.iter().map(|w| w * rpm).collect::<Vec<_>>(),
            "on_ground": self.on_ground,
            "held": self.held.is_some(),
        })
        .to_string()
    }

    /// The hand's hold after `h` seconds of its spin: the body where the hand has it, still or
    /// turning, whatever the rotors do.
    fn apply_hold(&mut self, h: f64) {
        let Some(held) = &mut self.held else { return };
        held.attitude *= UnitQuaternion::from_scaled_axis(held.spin * h);
        self.state.position = held.position;
        self.state.velocity = Vector3::zeros();
        self.state.attitude = *held.attitude.quaternion();
        self.state.rates = held.spin;
        self.on_ground = false;
    }

    /// Advances one control frame of `dt` seconds with the given PWM per servo channel (µs;
    /// channel 1 first), held for the whole frame. Channels beyond the motors are ignored.
    pub fn step(&mut self, pwm_us: &[f64], dt: f64) {
        let dt_ns = (dt * 1e9).round().max(1.0) as u64;
        let frame = dt_ns as f64 * 1e-9;
        // Integer sub-steps so the command changes on step boundaries (docs/design.md §9).
        let substeps = ((frame * self.options.physics_rate_hz) - 1e-9)
            .ceil()
            .max(1.0) as u32;
        let h = frame / f64::from(substeps);
        self.inputs.omega_cmd = Vector4::from_fn(|i, _| {
            self.airframe
                .omega_for_pwm(pwm_us.get(i).copied().unwrap_or(0.0))
        });
        let step = match self.step {
            Some(step) if step.size() == h => step,
            _ => *self.step.insert(self.model.step_of(h)),
        };
        let t0 = self.time();
        for k in 0..substeps {
            let t = t0 + f64::from(k) * h;
            let (force, torque) = disturbance_at(&self.options.disturbances, t);
            self.inputs.force = force;
            self.inputs.torque = torque;
            self.inputs.motor_scale = faults::motor_scale(&self.options.faults, t);
            self.inputs.wind = self.wind.at(t);
            let before = self.state.position;
            self.model.rk4(&mut self.state, &self.inputs, &step);
            if self.held.is_some() {
                self.apply_hold(h);
                continue;
            }
            self.resolve_ground();
            if self.on_ground {
                // Resting on the ground: static friction holds it where it stands.
                self.state.position.x = before.x;
                self.state.position.y = before.y;
            }
        }
        self.time_ns += dt_ns;
        let height = self.height_above_ground();
        self.wind.advance(&mut self.wind_rng, frame, height);
        self.update_battery(frame);
        self.sample_sensors();
    }

    /// Ground contact after a sub-step: the vehicle cannot sink below z = 0; touching down it
    /// comes to rest level (its legs level it), keeping its heading. Lift-off needs no special
    /// case: thrust above weight carries the next sub-step above the ground.
    #[inline]
    fn resolve_ground(&mut self) {
        if !self.options.ground || self.model.on_bench() || self.state.position.z < 0.0 {
            self.on_ground = false;
            return;
        }
        self.touch_ground();
    }

    /// The rare part of [`Plant::resolve_ground`], out of the sub-step loop.
    ///
    /// The stop and the levelling are instantaneous in the state, but a real IMU feels them: at
    /// touchdown (not while resting, where the ground's support is already in
    /// [`Model::specific_force`]) the velocity removed and the rotation imposed are kept for the
    /// sensors, so integrating the IMU gives the plant's motion.
    #[cold]
    fn touch_ground(&mut self) {
        self.state.position.z = 0.0;
        if self.state.velocity.z >= 0.0 {
            let before = self.state.unit_attitude();
            let (_, _, yaw) = before.euler_angles();
            let level = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
            if !self.on_ground {
                // The stop of a touchdown, coming down from flight; a sub-step that falls back to
                // the ground while the motors spool up at lift-off is not one (its few mm/s as a
                // shock made the navigation filter's vertical channel diverge: a 3 m GUIDED
                // take-off on seed 2 ran to 5.8 m, then the estimate to −6 m).
                if self.state.velocity.z > TOUCHDOWN_MIN_SPEED {
                    self.contact_dv -= self.state.velocity;
                }
                // The levelling always: body frame, level = before ⊗ exp(δθ), as the gyro
                // integrates.
                self.contact_dtheta += (before.inverse() * level).scaled_axis();
            }
            self.state.velocity = Vector3::zeros();
            self.state.rates = Vector3::zeros();
            self.state.attitude = *level.quaternion();
            self.on_ground = true;
        }
    }

    fn height_above_ground(&self) -> f64 {
        -self.state.position.z
    }

    /// The pack over one frame at the rotors' speeds at its end (the motors' lag makes the
    /// power smooth over a frame; once per frame keeps the sub-step loop lean).
    fn update_battery(&mut self, dt: f64) {
        let kq = self.airframe.rotor.k_torque;
        let shaft_power: f64 = self.state.omega.iter().map(|w| kq * w.abs().powi(3)).sum();
        self.battery.step(&self.airframe.battery, shaft_power, dt);
    }

    fn sample_sensors(&mut self) {
        let truth = Truth {
            attitude: self.state.unit_attitude(),
            rates: self.state.rates,
            specific_force: self.specific_force(),
            altitude_amsl: self.airframe.sensors.home_altitude + self.height_above_ground(),
            gps: GpsTruth {
                position_ned: self.state.position,
                velocity_ned: self.state.velocity,
            },
        };
        let faults = faults::sensor_faults(&self.options.faults, self.time());
        if self.contact_dv != Vector3::zeros() || self.contact_dtheta != Vector3::zeros() {
            let dv_body = truth.attitude.inverse() * self.contact_dv;
            self.sensors.contact(dv_body, self.contact_dtheta);
            self.contact_dv = Vector3::zeros();
            self.contact_dtheta = Vector3::zeros();
        }
        self.sensors.update(self.time(), &truth, &faults);
    }

    /// True specific force at the IMU, body FRD, m/s².
    pub fn specific_force(&self) -> Vector3<f64> {
        // Held by a hand, the body feels what resting does: the support against gravity (a
        // hand's slow turn adds no more than a few mm/s²).
        let supported = self.on_ground || self.held.is_some();
        self.model
            .specific_force(&self.state, &self.inputs, supported)
    }

    /// Simulation time since start, s.
    pub fn time(&self) -> f64 {
        self.time_ns as f64 * 1e-9
    }

    /// True rigid-body and rotor state (attitude: `state().unit_attitude()`).
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Latest sensor readings (what the autopilot gets).
    pub fn sensors(&self) -> &SensorSample {
        self.sensors.sample()
    }

    /// Whether the vehicle rests on the ground.
    pub fn on_ground(&self) -> bool {
        self.on_ground
    }

    /// Wind at the vehicle now, NED, m/s.
    pub fn wind(&self) -> Vector3<f64> {
        self.wind.at(self.time())
    }

    /// Battery state.
    pub fn battery(&self) -> &BatteryState {
        &self.battery
    }

    /// The airframe flown.
    pub fn airframe(&self) -> &Airframe {
        &self.airframe
    }

    /// The options the plant was built with.
    pub fn options(&self) -> &PlantOptions {
        &self.options
    }

    /// Total angular momentum of body and rotors, world frame, kg m²/s (free flight).
    pub fn angular_momentum(&self) -> Vector3<f64> {
        self.model.angular_momentum_world(&self.state)
    }

    /// The true state as the plant reports it to the autopilot (the JSON reply's truth keys):
    /// position NED, velocity NED, attitude. The true state, unless a test-only
    /// [`Fault::TruthOffset`] makes it wrong.
    pub fn reported_truth(&self) -> (Vector3<f64>, Vector3<f64>, UnitQuaternion<f64>) {
        let s = &self.state;
        let (p, v, q) = (s.position, s.velocity, s.unit_attitude());
        if !faults::truth_offset(&self.options.faults, self.time()) {
            return (p, v, q);
        }
        let o = faults::TRUTH_OFFSET;
        let yaw = UnitQuaternion::from_euler_angles(0.0, 0.0, o.yaw_deg.to_radians());
        (
            p + Vector3::from(o.position_ned),
            v + Vector3::from(o.velocity_ned),
            yaw * q,
        )
    }

    /// The JSON SITL reply for the current state (docs/design.md §4), with Kestrel's extra keys.
    pub fn reply(&self) -> physics_link::StateReply {
        let s = &self.state;
        let (position, velocity, q) = self.reported_truth();
        let sample = self.sensors();
        let wind = self.wind();
        let rpm = 60.0 / (2.0 * std::f64::consts::PI);
        physics_link::StateReply {
            timestamp: self.time(),
            imu: physics_link::Imu {
                gyro: sample.gyro.map(Into::into),
                accel_body: sample.accel.map(Into::into),
            },
            position: position.into(),
            velocity: velocity.into(),
            quaternion: [q.w, q.i, q.j, q.k],
            velocity_wind: Some(wind.into()),
            airspeed: Some((s.velocity - wind).norm()),
            battery: Some(physics_link::Battery {
                voltage: self.battery.voltage,
                current: self.battery.current,
            }),
            motor: Some(physics_link::Motors {
                rpm: s.omega.iter().map(|w| w * rpm).collect(),
            }),
            mag: sample.mag.map(Into::into),
            baro: sample.baro.map(|b| physics_link::Baro {
                pressure: b.pressure,
                temperature: b.temperature,
            }),
            gps: sample.gps.map(|g| physics_link::Gps {
                fix_type: g.fix as u8,
                lat: g.latitude_deg,
                lon: g.longitude_deg,
                alt: g.altitude_msl_m,
                vel_ned: g.velocity_ned.into(),
                sats: g.satellites,
                hdop: g.hdop,
                vdop: g.vdop,
                h_acc: g.horizontal_accuracy_m,
                v_acc: g.vertical_accuracy_m,
                s_acc: g.speed_accuracy_mps,
                week: g.week,
                tow_ms: g.time_of_week_ms,
                delay: g.delay_s,
            }),
            rc: self.rc_on.then(|| match self.rc {
                RcTx::Channels(ch) => physics_link::Rc {
                    link: physics_link::RcLink::Up,
                    channels: ch.to_vec(),
                },
                RcTx::Failsafe => physics_link::Rc {
                    link: physics_link::RcLink::Failsafe,
                    channels: Vec::new(),
                },
                RcTx::Silent => physics_link::Rc {
                    link: physics_link::RcLink::Silent,
                    channels: Vec::new(),
                },
            }),
        }
    }
}

/// The least descent speed (m/s) that counts as a touchdown for the IMU's contact impulse.
const TOUCHDOWN_MIN_SPEED: f64 = 0.1;
