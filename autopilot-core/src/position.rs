//! The horizontal position controller and the waypoint navigator, in ArduCopter's shape
//! (AC_PosControl, AC_WPNav, AC_Loiter): a kinematic target (position, velocity, acceleration
//! shaped to speed, acceleration and jerk limits) → position error → velocity target (sqrt
//! controller, `PSC_POSXY_P`) → velocity PID (`PSC_VELXY_P/I/D`, I limited to
//! `PSC_VELXY_IMAX`) → acceleration target → lean angles for the attitude controller. The
//! vertical axis is the altitude controller's (`altitude.rs`); nothing here flies it.
//!
//! Plain structs stepped with `dt` and the estimate: no clock. Frames: NED, metres, seconds;
//! horizontal vectors are (north, east).

use crate::filter::Derivative;
use nalgebra::Vector2;

/// Limits of a kinematic target: how fast it may move, speed up and change its acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest speed, m/s.
    pub speed: f64,
    /// Largest acceleration, m/s².
    pub accel: f64,
    /// Largest jerk, m/s³.
    pub jerk: f64,
}

/// Position controller tuning (the PSC_* parameters in SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionConfig {
    /// Position error → velocity, 1/s (PSC_POSXY_P).
    pub pos_p: f64,
    /// Velocity error → acceleration, 1/s (PSC_VELXY_P).
    pub vel_p: f64,
    /// Integral of the velocity error → acceleration, 1/s² (PSC_VELXY_I).
    pub vel_i: f64,
    /// Derivative of the velocity error → acceleration, dimensionless (PSC_VELXY_D).
    pub vel_d: f64,
    /// Largest integrator output, m/s² (PSC_VELXY_IMAX).
    pub vel_imax: f64,
    /// Largest lean, rad (ANGLE_MAX, and the hover-thrust headroom).
    pub lean_max: f64,
    /// Gravity, m/s².
    pub gravity: f64,
}

/// Cut-off of the velocity error's derivative, Hz (ArduCopter's PSC_VELXY_FLTD 5 Hz).
const VEL_D_HZ: f64 = 5.0;

/// The loop's period, s (100 Hz; the lean is held between updates). Every new lean target makes
/// the attitude loop re-plan its feed-forward profile. A re-plan is refined from the plan it
/// replaces (`profile.rs`), a few exponentials; at 100 Hz LOITER's closed loop costs about a
/// quarter more than ALT_HOLD's, at 400 Hz about half more (`sitl bench`, docs/PERFORMANCE.md).
/// The position loop's crossover (about 1 rad/s) does not notice a 10 ms hold, and no lean
/// change is held back (the 25 Hz of before needed a 0.3° dead band to bound the re-plans).
pub const UPDATE_PERIOD: f64 = 0.01;

/// Why a target was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TargetError {
    /// A coordinate or rate is NaN or infinite.
    #[error("target is not finite")]
    NotFinite,
}

/// ArduCopter's sqrt controller (AP_Math control.cpp): `p·error` near zero, and beyond the
/// point where that would ask more than `second_ord_lim` of the next derivative, the speed
/// from which a constant `second_ord_lim` stops exactly at zero. Never more than closes the
/// error in one `dt`.
pub fn sqrt_controller(error: f64, p: f64, second_ord_lim: f64, dt: f64) -> f64 {
    let out = if second_ord_lim <= 0.0 || !second_ord_lim.is_finite() {
        error * p
    } else if p <= 0.0 {
        error.signum() * (2.0 * second_ord_lim * error.abs()).sqrt()
    } else {
        let linear = second_ord_lim / (p * p);
        if error.abs() > linear {
            error.signum() * (2.0 * second_ord_lim * (error.abs() - 0.5 * linear)).sqrt()
        } else {
            error * p
        }
    };
    if dt > 0.0 {
        out.clamp(-error.abs() / dt, error.abs() / dt)
    } else {
        out
    }
}

/// [`sqrt_controller`] along a 2-D error's direction.
fn sqrt_controller_2d(error: Vector2<f64>, p: f64, lim: f64, dt: f64) -> Vector2<f64> {
    let n = error.norm();
    if n < 1e-12 {
        return Vector2::zeros();
    }
    error * (sqrt_controller(n, p, lim, dt) / n)
}

/// `v` cut to length `max`.
fn limit_length(v: Vector2<f64>, max: f64) -> Vector2<f64> {
    let n = v.norm();
    if n > max && n > 0.0 { v * (max / n) } else { v }
}

/// A kinematic target (ArduCopter's `shape_pos_vel_accel_xy` and `update_pos_vel_accel_xy`):
/// position, velocity and acceleration moved toward a goal position and/or a goal velocity
/// within [`Limits`], so what the controller tracks is always flyable.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Shaper {
    /// Target position, m (north, east).
    pub pos: Vector2<f64>,
    /// Target velocity, m/s.
    pub vel: Vector2<f64>,
    /// Target acceleration, m/s².
    pub accel: Vector2<f64>,
}

impl Shaper {
    /// A target at `pos` moving at `vel` (a mode's entry: from where the vehicle is).
    pub fn at(pos: Vector2<f64>, vel: Vector2<f64>) -> Shaper {
        Shaper {
            pos,
            vel,
            accel: Vector2::zeros(),
        }
    }

    /// Advance `dt`: toward `goal` (a position to stop at; None to only follow `goal_vel`)
    /// at `goal_vel` (fed forward; the velocity a position goal is approached with on top).
    pub fn step(
        &mut self,
        goal: Option<Vector2<f64>>,
        goal_vel: Vector2<f64>,
        lim: &Limits,
        dt: f64,
    ) {
        self.shape(goal, goal_vel, lim, 0.5, dt);
    }

    /// [`Shaper::step`] braking toward `goal` at `brake` × the acceleration limit.
    fn shape(
        &mut self,
        goal: Option<Vector2<f64>>,
        goal_vel: Vector2<f64>,
        lim: &Limits,
        brake: f64,
        dt: f64,
    ) {
        let accel = lim.accel.max(0.01);
        let jerk = lim.jerk.max(0.01);
        // The acceleration follows its target with time constant accel/jerk; the velocity
        // loop is kept four times slower than that and, in the plane, brakes at half of
        // `accel`, so the lag of the inner loop does not make the target overshoot a goal
        // approached at an angle (ArduCopter's CONTROL_TIME_CONSTANT_RATIO).
        let kpa = jerk / accel;
        let kpv = kpa / 4.0;
        let mut vel_want = goal_vel;
        if let Some(g) = goal {
            vel_want += sqrt_controller_2d(g - self.pos, kpv, brake * accel, dt);
        }
        let vel_want = limit_length(vel_want, lim.speed.max(0.0));
        let accel_want = limit_length(
            sqrt_controller_2d(vel_want - self.vel, kpa, jerk, dt),
            accel,
        );
        self.accel += limit_length(accel_want - self.accel, jerk * dt);
        self.pos += self.vel * dt + self.accel * (0.5 * dt * dt);
        self.vel += self.accel * dt;
    }

    /// Distance the target needs to stop from its velocity at `accel` (for a brake's point).
    pub fn stopping_distance(&self, accel: f64) -> f64 {
        let v = self.vel.norm();
        v * v / (2.0 * accel.max(0.01))
    }
}

/// What the controller asks of the attitude loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeanDemand {
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// The acceleration asked, m/s² NE (after the lean limit).
    pub accel: Vector2<f64>,
    /// The velocity target the position error gave, m/s NE.
    pub vel_target: Vector2<f64>,
}

/// The horizontal position → velocity → acceleration → lean loop (AC_PosControl's xy half).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PositionController {
    integrator: Vector2<f64>,
    d_north: Derivative,
    d_east: Derivative,
    /// The last step's acceleration reached the lean limit (the integrator then holds).
    limited: bool,
    /// Time since the last update, s, and what it gave (held until the next).
    pending: f64,
    last: Option<LeanDemand>,
}

impl PositionController {
    /// Forget the integrator and the derivative's history (a mode's entry).
    pub fn reset(&mut self) {
        *self = PositionController::default();
    }

    /// The integrator's acceleration, m/s² NE (what holds the vehicle against a steady wind).
    pub fn integrator(&self) -> Vector2<f64> {
        self.integrator
    }

    /// One step: track `target` from the estimate `(pos, vel)` (NE, m and m/s) at heading
    /// `yaw` (rad). Updated every [`UPDATE_PERIOD`] (and on the first step); held between.
    pub fn update(
        &mut self,
        cfg: &PositionConfig,
        target: &Shaper,
        (pos, vel): (Vector2<f64>, Vector2<f64>),
        yaw: f64,
        dt: f64,
    ) -> LeanDemand {
        self.pending += dt;
        if let Some(last) = self.last
            && self.pending < UPDATE_PERIOD - 1e-9
        {
            return last;
        }
        let dt = std::mem::take(&mut self.pending);
        let accel_max = cfg.gravity * cfg.lean_max.tan();
        // Position error to a velocity correction: braking at half the lean's acceleration
        // at most, so the loop never asks for a stop it cannot make.
        let vel_target =
            target.vel + sqrt_controller_2d(target.pos - pos, cfg.pos_p, 0.5 * accel_max, dt);
        let err = vel_target - vel;
        let d = Vector2::new(
            self.d_north.update(err.x, dt, VEL_D_HZ),
            self.d_east.update(err.y, dt, VEL_D_HZ),
        );
        // Anti-windup: the integrator grows only while the output is not at its limit, or
        // when the error would bring it back.
        let grow = err * (cfg.vel_i * dt);
        if !self.limited || grow.dot(&self.integrator) < 0.0 {
            self.integrator = limit_length(self.integrator + grow, cfg.vel_imax.max(0.0));
        }
        let want = target.accel + err * cfg.vel_p + self.integrator + d * cfg.vel_d;
        let accel = limit_length(want, accel_max);
        self.limited = want.norm() > accel_max;
        let (roll, pitch) = lean_for(accel, yaw, cfg.gravity);
        let demand = LeanDemand {
            roll,
            pitch,
            accel,
            vel_target,
        };
        self.last = Some(demand);
        demand
    }
}

/// Roll and pitch (rad) that give horizontal acceleration `accel` (NE, m/s²) at heading `yaw`
/// (ArduCopter's `accel_to_lean_angles`): the acceleration rotated into the heading's frame,
/// pitch forward for forward, roll right for right.
pub fn lean_for(accel: Vector2<f64>, yaw: f64, gravity: f64) -> (f64, f64) {
    let (s, c) = yaw.sin_cos();
    let forward = accel.x * c + accel.y * s;
    let right = -accel.x * s + accel.y * c;
    let pitch = (-forward / gravity).atan();
    let roll = (right * pitch.cos() / gravity).atan();
    (roll, pitch)
}

/// The lean (rad) the thrust can hold height at: `acos(hover / max thrust)`, capped by
/// `angle_max` (ArduCopter limits its lean to the thrust headroom the same way).
pub fn lean_limit(angle_max: f64, hover: f64, max_thrust: f64) -> f64 {
    let headroom = if max_thrust > hover && hover > 0.0 {
        (hover / max_thrust).acos()
    } else {
        0.0
    };
    angle_max.min(headroom)
}

/// The waypoint navigator (AC_WPNav): flies a straight leg from `origin` to `destination`
/// (NE, m), the target moving along it shaped to WPNAV_SPEED / WPNAV_ACCEL and the jerk
/// limit, and stopping at the end. RTL and AUTO fly their legs with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaypointNav {
    origin: Vector2<f64>,
    destination: Vector2<f64>,
    /// The target's distance along the leg and its rate (1-D shaper on x).
    along: Shaper,
}

impl WaypointNav {
    /// A leg from `origin` to `destination`; None if either is not finite.
    pub fn new(origin: Vector2<f64>, destination: Vector2<f64>) -> Option<WaypointNav> {
        let finite = origin
            .iter()
            .chain(destination.iter())
            .all(|v| v.is_finite());
        finite.then_some(WaypointNav {
            origin,
            destination,
            along: Shaper::default(),
        })
    }

    /// The leg's destination.
    pub fn destination(&self) -> Vector2<f64> {
        self.destination
    }

    fn direction(&self) -> (Vector2<f64>, f64) {
        let leg = self.destination - self.origin;
        let len = leg.norm();
        if len < 1e-9 {
            (Vector2::zeros(), 0.0)
        } else {
            (leg / len, len)
        }
    }

    /// Advance the target along the leg by `dt` within `lim` (speed WPNAV_SPEED); the target
    /// to track, as a [`Shaper`] (position, velocity and acceleration in NE).
    pub fn step(&mut self, lim: &Limits, dt: f64) -> Shaper {
        let (_, len) = self.direction();
        // Along a straight leg the target brakes at the whole of WPNAV_ACCEL, as AC_WPNav's
        // S-curve does: in one dimension it cannot overshoot (tested), and braking at half
        // made a 50 m leg at 10 m/s take 20 % longer than the jerk-limited trapezoid.
        self.along
            .shape(Some(Vector2::new(len, 0.0)), Vector2::zeros(), lim, 1.0, dt);
        self.target()
    }

    /// The target now, without moving it.
    pub fn target(&self) -> Shaper {
        let (dir, _) = self.direction();
        Shaper {
            pos: self.origin + dir * self.along.pos.x,
            vel: dir * self.along.vel.x,
            accel: dir * self.along.accel.x,
        }
    }

    /// The target has reached the destination and stopped.
    pub fn target_arrived(&self) -> bool {
        let (_, len) = self.direction();
        (len - self.along.pos.x).abs() < 0.01 && self.along.vel.x.abs() < 0.05
    }

    /// Horizontal distance from `pos` to the destination, m (NAV_CONTROLLER_OUTPUT.wp_dist).
    pub fn distance_to_destination(&self, pos: Vector2<f64>) -> f64 {
        (self.destination - pos).norm()
    }

    /// Distance of `pos` from the leg's line, m, positive right of the track
    /// (NAV_CONTROLLER_OUTPUT.xtrack_error).
    pub fn cross_track_error(&self, pos: Vector2<f64>) -> f64 {
        let (dir, len) = self.direction();
        if len < 1e-9 {
            return 0.0;
        }
        let rel = pos - self.origin;
        dir.x * rel.y - dir.y * rel.x
    }

    /// Whether `pos` is within `radius` (WPNAV_RADIUS) of the destination with the target there.
    pub fn reached(&self, pos: Vector2<f64>, radius: f64) -> bool {
        self.target_arrived() && self.distance_to_destination(pos) <= radius
    }
}

/// Check a 2-D vector is finite.
pub fn finite2(v: Vector2<f64>) -> Result<Vector2<f64>, TargetError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        Err(TargetError::NotFinite)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.0025;
    const G: f64 = 9.81;

    fn cfg() -> PositionConfig {
        PositionConfig {
            pos_p: 1.0,
            vel_p: 2.0,
            vel_i: 1.0,
            vel_d: 0.5,
            vel_imax: 10.0,
            lean_max: 30f64.to_radians(),
            gravity: G,
        }
    }

    const LIM: Limits = Limits {
        speed: 10.0,
        accel: 2.5,
        jerk: 5.0,
    };

    /// A point mass whose lean follows the demand with a 0.15 s lag (the attitude loop),
    /// pushed by `wind_accel`; returns (positions over time, largest lean, largest speed).
    fn fly(
        goal: Vector2<f64>,
        wind_accel: Vector2<f64>,
        seconds: f64,
    ) -> (Vec<Vector2<f64>>, f64, f64) {
        let c = cfg();
        let mut shaper = Shaper::default();
        let mut pc = PositionController::default();
        let (mut pos, mut vel) = (Vector2::zeros(), Vector2::zeros());
        let (mut roll, mut pitch) = (0.0f64, 0.0f64);
        let (mut lean_max, mut speed_max) = (0.0f64, 0.0f64);
        let mut track = Vec::new();
        for _ in 0..(seconds / DT) as usize {
            shaper.step(Some(goal), Vector2::zeros(), &LIM, DT);
            let d = pc.update(&c, &shaper, (pos, vel), 0.0, DT);
            lean_max = lean_max.max(d.roll.abs()).max(d.pitch.abs());
            roll += (d.roll - roll) * DT / 0.15;
            pitch += (d.pitch - pitch) * DT / 0.15;
            // Yaw 0: forward is north.
            let a = Vector2::new(-G * pitch.tan(), G * roll.tan() / pitch.cos()) + wind_accel;
            vel += a * DT;
            pos += vel * DT;
            speed_max = speed_max.max(shaper.vel.norm());
            track.push(pos);
        }
        (track, lean_max, speed_max)
    }

    #[test]
    fn a_20_m_step_arrives_without_overshooting_and_within_the_limits() {
        let goal = Vector2::new(20.0, 0.0);
        let (track, lean, speed) = fly(goal, Vector2::zeros(), 30.0);
        let overshoot = track.iter().map(|p| p.x - goal.x).fold(0.0f64, f64::max);
        let end = (track.last().unwrap() - goal).norm();
        assert!(overshoot < 0.2, "overshoot {overshoot} m");
        assert!(end < 0.05, "ended {end} m from the goal");
        assert!(lean <= 30f64.to_radians() + 1e-9, "lean {lean}");
        assert!(speed <= LIM.speed + 1e-9);
    }

    #[test]
    fn the_shaped_target_keeps_its_speed_accel_and_jerk_limits() {
        let lim = Limits {
            speed: 5.0,
            accel: 2.0,
            jerk: 4.0,
        };
        let mut s = Shaper::default();
        let (mut last_a, mut worst_jerk, mut worst_a, mut worst_v) =
            (Vector2::zeros(), 0.0f64, 0.0f64, 0.0f64);
        for _ in 0..(40.0 / DT) as usize {
            s.step(Some(Vector2::new(60.0, -30.0)), Vector2::zeros(), &lim, DT);
            worst_jerk = worst_jerk.max((s.accel - last_a).norm() / DT);
            worst_a = worst_a.max(s.accel.norm());
            worst_v = worst_v.max(s.vel.norm());
            last_a = s.accel;
        }
        assert!(worst_v <= 5.0 + 1e-9, "{worst_v}");
        assert!(worst_a <= 2.0 + 1e-9, "{worst_a}");
        assert!(worst_jerk <= 4.0 + 1e-6, "{worst_jerk}");
        assert!(
            (s.pos - Vector2::new(60.0, -30.0)).norm() < 0.01,
            "{:?}",
            s.pos
        );
    }

    #[test]
    fn a_steady_push_is_held_by_the_integrator() {
        // 1 m/s² of drag (an 8 m/s wind's, about): the integrator takes it up.
        let (track, _, _) = fly(Vector2::zeros(), Vector2::new(0.0, 1.0), 30.0);
        let end = track.last().unwrap().norm();
        assert!(end < 0.05, "pushed {end} m off");
        let worst = track.iter().map(|p| p.norm()).fold(0.0, f64::max);
        assert!(worst < 1.0, "worst {worst} m");
    }

    #[test]
    fn lean_follows_heading() {
        // North acceleration at yaw 90° (facing east) is a roll to the left.
        let (roll, pitch) = lean_for(Vector2::new(1.0, 0.0), std::f64::consts::FRAC_PI_2, G);
        assert!(roll < -0.09 && pitch.abs() < 1e-9, "{roll} {pitch}");
        assert!(lean_limit(0.5, 12.7, 34.2) == 0.5);
        assert!((lean_limit(1.5, 12.7, 34.2) - (12.7f64 / 34.2).acos()).abs() < 1e-12);
    }

    #[test]
    fn the_waypoint_navigator_flies_the_leg_and_reports_distance_and_cross_track() {
        // 200 m: long enough to cruise at WPNAV_SPEED between speeding up and braking.
        let mut wp = WaypointNav::new(Vector2::new(0.0, 0.0), Vector2::new(120.0, 160.0)).unwrap();
        let mut speed: f64 = 0.0;
        for _ in 0..(60.0 / DT) as usize {
            let t = wp.step(&LIM, DT);
            speed = speed.max(t.vel.norm());
            assert!(wp.cross_track_error(t.pos).abs() < 1e-9);
        }
        assert!(wp.target_arrived());
        assert!((speed - 10.0).abs() < 1e-6, "cruise {speed}");
        assert!((wp.distance_to_destination(Vector2::new(120.0, 150.0)) - 10.0).abs() < 1e-9);
        // 1 m east of a north-east leg's line: right of track.
        let wp = WaypointNav::new(Vector2::zeros(), Vector2::new(10.0, 0.0)).unwrap();
        assert!((wp.cross_track_error(Vector2::new(5.0, 1.0)) - 1.0).abs() < 1e-12);
        assert!(
            !wp.reached(Vector2::new(9.0, 0.0), 2.0),
            "target not there yet"
        );
        assert!(WaypointNav::new(Vector2::new(f64::NAN, 0.0), Vector2::zeros()).is_none());
    }

    #[test]
    fn a_50_m_leg_brakes_at_wpnav_accel_without_passing_its_end() {
        // A square mission's leg: it takes what a jerk-limited trapezoid from rest to rest at
        // 10 m/s, 2.5 m/s² and 5 m/s³ takes (d/v + v/a + a/j = 9.5 s) to within 0.5 m of its end
        // (AUTO's reached: a quarter of WPNAV_RADIUS) within 10 %, and the
        // target never passes the waypoint (a target that braked later than it can would).
        let mut wp = WaypointNav::new(Vector2::zeros(), Vector2::new(50.0, 0.0)).unwrap();
        let mut beyond: f64 = 0.0;
        let mut t = 0.0;
        let mut near = None;
        while t < 30.0 {
            let x = wp.step(&LIM, DT).pos.x;
            beyond = beyond.max(x - 50.0);
            t += DT;
            if near.is_none() && x > 49.5 {
                near = Some(t);
            }
        }
        let t = near.unwrap_or(t);
        let ideal = 50.0 / 10.0 + 10.0 / 2.5 + 2.5 / 5.0;
        eprintln!("50 m leg: {t:.2} s (ideal {ideal:.2} s), {beyond:.3} m past the end");
        assert!(t < ideal * 1.1, "{t} s");
        assert!(beyond < 0.05, "{beyond} m past the end");
    }

    #[test]
    fn non_finite_targets_are_refused() {
        assert_eq!(
            finite2(Vector2::new(f64::NAN, 1.0)),
            Err(TargetError::NotFinite)
        );
        assert_eq!(
            finite2(Vector2::new(1.0, f64::INFINITY)),
            Err(TargetError::NotFinite)
        );
        assert!(finite2(Vector2::new(1.0, 2.0)).is_ok());
    }
}
