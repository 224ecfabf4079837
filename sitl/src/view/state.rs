//! The latest state of each vehicle: one slot per vehicle that the plant thread and the
//! telemetry reader overwrite and every viewer reads. A slow viewer only ever sees the latest
//! value, never a queue; writing never waits for a viewer.

use std::sync::Arc;

use tokio::sync::watch;

use super::schema::{Estimate, Frame, Plan, RotorInfo, SCENE_SPACING_M, Truth, VehicleInfo};
use crate::airframe::Spin;
use crate::{Airframe, Plant};

/// Plant time between two published snapshots, s: 50 per simulated second, more than the
/// WebSocket sends per wall second at `--speed 1`.
pub const PUBLISH_PERIOD_S: f64 = 0.02;

/// What the plant knows at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantSnapshot {
    /// Simulated time, s.
    pub t_s: f64,
    /// Position NED, m.
    pub position_ned_m: [f64; 3],
    /// Velocity NED, m/s.
    pub velocity_ned_m_s: [f64; 3],
    /// Roll, pitch, yaw, degrees.
    pub attitude_deg: [f64; 3],
    /// Rotor speeds, rad/s.
    pub rotor_rad_s: [f64; 4],
    /// Motor PWM of the frame, µs.
    pub pwm_us: [f64; 4],
    /// Wind, NED, m/s.
    pub wind_ned_m_s: [f64; 3],
    /// Pack voltage, V.
    pub battery_v: f64,
    /// Charge left, %.
    pub battery_pct: f64,
}

impl PlantSnapshot {
    /// The plant now, with the PWM it was stepped with.
    pub fn of(plant: &Plant, pwm_us: &[f64]) -> Self {
        let s = plant.state();
        let (roll, pitch, yaw) = s.unit_attitude().euler_angles();
        let wind = plant.wind();
        PlantSnapshot {
            t_s: plant.time(),
            position_ned_m: s.position.into(),
            velocity_ned_m_s: s.velocity.into(),
            attitude_deg: [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()],
            rotor_rad_s: s.omega.into(),
            pwm_us: std::array::from_fn(|i| pwm_us.get(i).copied().unwrap_or(0.0)),
            wind_ned_m_s: wind.into(),
            battery_v: plant.battery().voltage,
            battery_pct: 100.0 * plant.battery().charge,
        }
    }
}

/// What the vehicle's own telemetry said last.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Telemetry {
    /// ATTITUDE, degrees.
    pub attitude_deg: Option<[f64; 3]>,
    /// LOCAL_POSITION_NED, m.
    pub position_ned_m: Option<[f64; 3]>,
    /// ATTITUDE_TARGET, degrees.
    pub target_attitude_deg: Option<[f64; 3]>,
    /// HEARTBEAT's mode name.
    pub mode: Option<String>,
    /// HEARTBEAT's armed flag.
    pub armed: bool,
}

/// One vehicle's slots.
#[derive(Debug)]
pub struct VehicleFeed {
    /// Its fixed description.
    pub info: VehicleInfo,
    plant: watch::Sender<Option<PlantSnapshot>>,
    telemetry: watch::Sender<Telemetry>,
    plan: watch::Sender<Plan>,
}

impl VehicleFeed {
    /// Empty slots for the vehicle `info` describes.
    pub fn new(info: VehicleInfo) -> Arc<Self> {
        Arc::new(VehicleFeed {
            plan: watch::Sender::new(info.plan.clone()),
            info,
            plant: watch::Sender::new(None),
            telemetry: watch::Sender::new(Telemetry::default()),
        })
    }

    /// Overwrites the plan (the telemetry reader, after a download or a parameter changed).
    pub fn publish_plan(&self, plan: Plan) {
        self.plan.send_if_modified(|p| {
            let changed = *p != plan;
            *p = plan;
            changed
        });
    }

    /// The description with the plan as it is now.
    pub fn info_now(&self) -> VehicleInfo {
        VehicleInfo {
            plan: self.plan.borrow().clone(),
            ..self.info.clone()
        }
    }

    /// Overwrites the plant slot (never waits for a reader).
    pub fn publish_plant(&self, snapshot: PlantSnapshot) {
        self.plant.send_replace(Some(snapshot));
    }

    /// Changes the telemetry slot in place.
    pub fn update_telemetry(&self, change: impl FnOnce(&mut Telemetry)) {
        self.telemetry.send_modify(change);
    }

    /// The latest frame, once the plant has published one.
    pub fn frame(&self) -> Option<Frame> {
        let plant = (*self.plant.borrow())?;
        let telemetry = self.telemetry.borrow().clone();
        let mut frame = compose(self.info.vehicle, &plant, &telemetry);
        frame.plan_revision = self.plan.borrow().revision;
        Some(frame)
    }
}

/// The frame a viewer sees from both sources (its `plan_revision` 0).
pub fn compose(vehicle: u16, p: &PlantSnapshot, t: &Telemetry) -> Frame {
    Frame {
        vehicle,
        t_s: p.t_s,
        truth: Truth {
            position_ned_m: p.position_ned_m,
            velocity_ned_m_s: p.velocity_ned_m_s,
            attitude_deg: p.attitude_deg,
        },
        estimate: t.attitude_deg.map(|a| Estimate {
            attitude_deg: a,
            position_ned_m: t.position_ned_m,
        }),
        target_attitude_deg: t.target_attitude_deg,
        rotor_rad_s: Some(p.rotor_rad_s),
        pwm_us: p.pwm_us,
        mode: t.mode.clone(),
        armed: t.armed,
        wind_ned_m_s: Some(p.wind_ned_m_s),
        battery_v: Some(p.battery_v),
        battery_pct: Some(p.battery_pct),
        plan_revision: 0,
    }
}

/// The plant thread's side: publishes a snapshot every [`PUBLISH_PERIOD_S`] of plant time.
#[derive(Debug)]
pub struct PlantPublisher {
    feed: Arc<VehicleFeed>,
    next_t_s: f64,
}

impl PlantPublisher {
    /// A publisher into `feed`.
    pub fn new(feed: Arc<VehicleFeed>) -> Self {
        PlantPublisher {
            feed,
            next_t_s: 0.0,
        }
    }

    /// Called after each plant step: publishes when the period has passed (or the plant was
    /// reset and its clock went back).
    pub fn offer(&mut self, plant: &Plant, pwm_us: &[f64]) {
        let t = plant.time();
        if t >= self.next_t_s || t + PUBLISH_PERIOD_S < self.next_t_s - PUBLISH_PERIOD_S {
            self.feed.publish_plant(PlantSnapshot::of(plant, pwm_us));
            self.next_t_s = t + PUBLISH_PERIOD_S;
        }
    }
}

/// The description of vehicle `vehicle`, the `slot`-th of the scene, an `airframe`.
pub fn vehicle_info(vehicle: u16, slot: usize, airframe: &Airframe) -> VehicleInfo {
    VehicleInfo {
        vehicle,
        airframe: airframe.name.clone(),
        rotors: airframe
            .motors
            .iter()
            .map(|m| RotorInfo {
                position_frd_m: m.position.into(),
                spin: match m.spin {
                    Spin::Cw => "cw",
                    Spin::Ccw => "ccw",
                }
                .into(),
            })
            .collect(),
        plan: Plan::default(),
        scene_offset_ned_m: [0.0, SCENE_SPACING_M * slot as f64, 0.0],
    }
}
