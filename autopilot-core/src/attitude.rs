//! The attitude controller: per axis a feed-forward profile and the modified PID of eq. (23),
//! giving the torque demands U2..U4 (N m, FRD) for the mixer.
//!
//! Angles are Euler roll, pitch, yaw (ZYX, body→NED) and the measured output's derivatives are
//! the body rates and their filtered derivative: the small-angle map of eq. (4), as in the paper.

use crate::estimator::wrap_pi;
use crate::filter::Derivative;
use crate::pid::{Measured, Pid, PidConfig, PidTerms};
use crate::profile::{AxisModel, Profile};
use nalgebra::{UnitQuaternion, Vector3};

/// Roll, pitch, yaw: the index used in every per-axis array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Roll (about body x).
    Roll = 0,
    /// Pitch (about body y).
    Pitch = 1,
    /// Yaw (about body z).
    Yaw = 2,
}

impl Axis {
    /// All three, in index order.
    pub const ALL: [Axis; 3] = [Axis::Roll, Axis::Pitch, Axis::Yaw];
}

/// Tuning of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisConfig {
    /// The PID.
    pub pid: PidConfig,
    /// Model and authority share used by the feed-forward profile (u_max 0: feedback only).
    pub model: AxisModel,
    /// Largest command a roll or pitch plan may take to turn before it would lead past
    /// `lean_max` (N m; see [`keep_inside`]).
    pub brake_max: f64,
}

/// Tuning of the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeConfig {
    /// Roll, pitch, yaw.
    pub axes: [AxisConfig; 3],
    /// Cut-off of the angular-acceleration estimate ÿ, Hz.
    pub accel_hz: f64,
    /// Largest lean the roll and pitch references may make together, rad (`ANGLE_MAX`; π: no
    /// bound). Targets are limited to it already; this keeps their references from passing a
    /// corner outside it on the way (see [`lean_room`]).
    pub lean_max: f64,
}

/// What the attitude loop follows this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeDemand {
    /// Target roll, pitch, yaw, rad.
    pub euler: [f64; 3],
    /// Extra body-rate reference (rad/s) from an attitude target, if any.
    pub body_rates: Option<Vector3<f64>>,
}

/// The least share of the roll/pitch feed-forward budget a move is planned with.
const MIN_SHARE: f64 = 0.15;

/// Tracking error (rad) past which a roll or pitch plan starts again from the vehicle's state
/// ([`Profile::rebase`]): far above what a flown step, wind or a pilot leaves (under 1°).
const REBASE_ERROR: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// How far past `lean_max` the guard lets the references lean together before it binds, rad: a
/// target at exactly `lean_max` must not trip it on rounding (it would re-plan every step).
const LEAN_SLACK: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// The largest roll (or pitch) the reference may aim for while the other axis's reference still
/// goes as far as `other` (rad), so that both at once lean at most `lean_max`: the tilt of Euler
/// roll φ and pitch θ is `acos(cos φ cos θ)`.
///
/// Why: each axis's plan is time-optimal through the 0.26 s motor lag, so once moving fast it
/// runs on well past a new, nearer goal before it turns (seen in the hostile-target fuzz: roll
/// heading for 28° re-targeted to 3° still reached 27.7°), while the other axis, free, went
/// straight to its own −29.9°: two targets each leaning 30° gave a 39° corner between them.
pub fn lean_room(other: f64, lean_max: f64) -> f64 {
    let c = lean_max.cos() / other.cos();
    if other.abs() >= lean_max || !c.is_finite() {
        0.0
    } else {
        c.min(1.0).acos()
    }
}

/// Re-plan a roll or pitch move with more of the authority, up to `ceiling`, while its path
/// would lead past `bound` (rad) further than the reference already is.
///
/// Why: a plan made from a moving state with a small share (a new target while the axis is
/// fast, or a share split with the other axis) brakes with that share and runs on past
/// `ANGLE_MAX` before it turns: in the hostile-target fuzz a roll reference moving at 2 rad/s
/// re-targeted to level ran to 34°. Braking harder for such a turn is within what the motors
/// have; the moves that start from rest keep their share.
fn keep_inside(profile: &mut Profile, now: f64, model: AxisModel, ceiling: f64, bound: f64) {
    let bound = bound.max(profile.reference().abs());
    if profile.excursion_bound(now) <= bound {
        return;
    }
    let mut m = model;
    while profile.excursion(now) > bound && m.u_max < ceiling {
        m.u_max = (2.0 * m.u_max).min(ceiling);
        profile.replan(now, &m);
    }
}

/// State of the three axes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AttitudeController {
    pids: [Pid; 3],
    profiles: Option<[Profile; 3]>,
    accel: [Derivative; 3],
    reference: [f64; 3],
}

/// Euler angles (roll, pitch, yaw) of an attitude.
pub fn euler(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let (r, p, y) = q.euler_angles();
    [r, p, y]
}

impl AttitudeController {
    /// Terms of the last step per axis.
    pub fn terms(&self, axis: Axis) -> PidTerms {
        self.pids[axis as usize].terms()
    }

    /// The reference angles (profile output) of the last step, rad.
    pub fn reference(&self) -> [f64; 3] {
        self.reference
    }

    /// Forget all state: the next step starts its profiles from the measured attitude.
    pub fn reset(&mut self) {
        *self = AttitudeController::default();
    }

    /// Torque demand (N m, FRD) for one step at time `now` (s), given the measured Euler
    /// angles ([`euler`] of the attitude) and body rates.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        cfg: &AttitudeConfig,
        now: f64,
        demand: &AttitudeDemand,
        measured: [f64; 3],
        rates: &Vector3<f64>,
        dt: f64,
        hold_integrator: bool,
    ) -> Vector3<f64> {
        let profiles = self
            .profiles
            .get_or_insert_with(|| measured.map(Profile::at_rest));
        // Roll and pitch share the four motors: what one axis may ask is what the other leaves
        // (`|τx|/Ax + |τy|/Ay ≤ 1` on the X frame). Planned each with the whole share, a roll
        // and a pitch move at once asked for 1.7 times the authority, the mixer cut both and
        // the saturated loop diverged (the hostile-target fuzz). So the budget is split: two
        // axes moved in one step get shares in proportion to their moves (they arrive
        // together); one moved while the other runs gets what that one leaves, at least
        // `MIN_SHARE` so no move is planned to take forever.
        // Roll and pitch aim no further than the other axis's committed path leaves room for.
        // The room from the excursion's cheap bound is less than or equal to the room from
        // the excursion itself, so a target within it needs no more (the bound's room is then
        // not the room, but clamping to either leaves the target as it is).
        let room = if cfg.lean_max < std::f64::consts::PI {
            let lean = cfg.lean_max + LEAN_SLACK;
            std::array::from_fn::<f64, 2, _>(|i| {
                let other = &profiles[1 - i];
                let quick = lean_room(other.excursion_bound(now), lean);
                if demand.euler[i].abs() <= quick {
                    quick
                } else {
                    lean_room(other.excursion(now), lean)
                }
            })
        } else {
            [f64::INFINITY; 2]
        };
        let targets: [f64; 3] = std::array::from_fn(|i| match i {
            0 | 1 => demand.euler[i].clamp(-room[i], room[i]),
            _ => demand.euler[i],
        });
        let changed: [Option<f64>; 3] = std::array::from_fn(|i| {
            let profile = &profiles[i];
            let target = targets[i];
            (target != profile.target()).then(|| {
                // The new goal is the one nearest where the reference is now, not nearest the
                // old goal: measured from the old goal, a target half a turn away and then
                // back (roll π then 0, wrap_pi(−π) = +π) would add a second half turn in the
                // same direction, and the reference would lead the vehicle round a full turn.
                let here = profile.reference();
                here + wrap_pi(target - here) - profile.goal()
            })
        });
        let used = |i: usize| {
            let u = cfg.axes[i].model.u_max;
            if u > 0.0 {
                (profiles[i].command_at(now) / u).min(1.0)
            } else {
                0.0
            }
        };
        // A moving axis keeps at least the share it moves with: given less, its reference can
        // no longer stop where it planned (seen: a roll moving at 6 rad/s re-planned with the
        // least share ran 70° past its target).
        let moving = [used(0), used(1)];
        let share: [f64; 2] = match (changed[0], changed[1]) {
            (Some(r), Some(p)) if r.abs() + p.abs() > 0.0 => {
                let f = r.abs() / (r.abs() + p.abs());
                let s = if moving[0] > f {
                    [moving[0], 1.0 - moving[0]]
                } else if moving[1] > 1.0 - f {
                    [1.0 - moving[1], moving[1]]
                } else {
                    [f, 1.0 - f]
                };
                s.map(|x| x.max(MIN_SHARE))
            }
            _ => [
                (1.0 - moving[1]).max(moving[0]).max(MIN_SHARE),
                (1.0 - moving[0]).max(moving[1]).max(MIN_SHARE),
            ],
        };
        let mut torque = Vector3::zeros();
        for axis in Axis::ALL {
            let i = axis as usize;
            let c = &cfg.axes[i];
            let profile = &mut profiles[i];
            if let Some(delta) = changed[i] {
                let model = match i {
                    0 | 1 => AxisModel {
                        u_max: c.model.u_max * share[i],
                        ..c.model
                    },
                    _ => c.model,
                };
                profile.retarget(now, targets[i], delta, &model);
                if i < 2 {
                    keep_inside(profile, now, model, c.brake_max, cfg.lean_max + LEAN_SLACK);
                }
            }
            let mut sp = profile.sample(now, measured[i], wrap_pi, &c.model, dt);
            if i < 2 && sp.error.abs() > REBASE_ERROR && c.model.u_max > 0.0 {
                let model = AxisModel {
                    u_max: c.model.u_max * share[i],
                    ..c.model
                };
                let held = self.pids[i].held();
                profile.rebase(now, measured[i], rates[i], held, &model);
                keep_inside(profile, now, model, c.brake_max, cfg.lean_max + LEAN_SLACK);
                sp = profile.sample(now, measured[i], wrap_pi, &c.model, dt);
            }
            self.reference[i] = wrap_pi(measured[i] + sp.error);
            if let Some(w) = demand.body_rates {
                sp.rate += w[i];
            }
            let y = Measured {
                rate: rates[i],
                accel: self.accel[i].update(rates[i], dt, cfg.accel_hz),
            };
            torque[i] = self.pids[i].update(&c.pid, &sp, &y, dt, hold_integrator);
        }
        torque
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design;
    use crate::pid::Law;

    /// A roll moving fast across, turned back to level with a small share: planned with that
    /// share it runs on past ANGLE_MAX; `keep_inside` brakes it harder and it turns inside.
    #[test]
    fn a_fast_roll_turned_back_with_a_small_share_turns_inside_angle_max() {
        let share = AxisModel {
            inertia: 0.015,
            tau: 0.26,
            u_max: 0.4,
        };
        let lean = 30f64.to_radians();
        let bound = lean + LEAN_SLACK;
        let mut p = Profile::at_rest(-lean);
        p.retarget(0.0, lean, 2.0 * lean, &share);
        let mut now = 0.0;
        while p.reference() < 10f64.to_radians() {
            now += 0.0025;
            p.sample(now, p.reference(), |x| x, &share, 0.0025);
        }
        let small = AxisModel {
            u_max: share.u_max / 4.0,
            ..share
        };
        let mut unguarded = p.clone();
        unguarded.retarget(now, 0.0, -lean, &small);
        assert!(
            unguarded.excursion(now) > bound + 5f64.to_radians(),
            "the case: {:.1}°",
            unguarded.excursion(now).to_degrees()
        );
        p.retarget(now, 0.0, -lean, &small);
        keep_inside(&mut p, now, small, 4.0 * share.u_max, bound);
        assert!(
            p.excursion(now) <= bound,
            "{:.1}°",
            p.excursion(now).to_degrees()
        );
    }

    fn config() -> AttitudeConfig {
        let axis = |inertia: f64| AxisConfig {
            pid: PidConfig {
                gains: design::modified_pid(inertia, 0.26, design::ROLL_PITCH_POLES),
                imax: 0.5,
                out_max: 2.2,
                setpoint_weight: 1.0,
                law: Law::Modified,
                overdrive: 0.0,
                lag: 0.0,
            },
            model: AxisModel {
                inertia,
                tau: 0.26,
                u_max: 1.6,
            },
            brake_max: 1.6,
        };
        AttitudeConfig {
            axes: [axis(0.015), axis(0.015), axis(0.028)],
            accel_hz: 100.0,
            lean_max: 30f64.to_radians(),
        }
    }

    #[test]
    fn yaw_across_plus_minus_pi_takes_the_short_way() {
        let mut c = AttitudeController::default();
        let heading = 179f64.to_radians();
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, heading);
        let demand = AttitudeDemand {
            euler: [0.0, 0.0, -179f64.to_radians()],
            body_rates: None,
        };
        let torque = c.update(
            &config(),
            0.0,
            &demand,
            euler(&q),
            &Vector3::zeros(),
            0.0025,
            false,
        );
        // 2° to the right (positive yaw), not 358° to the left.
        assert!(torque.z > 0.0, "{torque:?}");
        for k in 1..40 {
            c.update(
                &config(),
                k as f64 * 0.0025,
                &demand,
                euler(&q),
                &Vector3::zeros(),
                0.0025,
                false,
            );
        }
        let moved = wrap_pi(c.reference()[2] - heading);
        assert!(
            moved > 0.0 && moved <= 2f64.to_radians() + 1e-9,
            "{}",
            moved.to_degrees()
        );
        assert!(c.terms(Axis::Yaw).error > 0.0);
    }

    #[test]
    fn a_roll_target_commands_roll_torque_only() {
        let mut c = AttitudeController::default();
        let demand = AttitudeDemand {
            euler: [0.1, 0.0, 0.0],
            body_rates: None,
        };
        let q = UnitQuaternion::identity();
        let torque = c.update(
            &config(),
            0.0,
            &demand,
            euler(&q),
            &Vector3::zeros(),
            0.0025,
            false,
        );
        assert!(
            torque.x > 0.0 && torque.y == 0.0 && torque.z == 0.0,
            "{torque:?}"
        );
        // With the feed-forward the first command is the profile's +U plus feedback on a
        // reference that has not moved yet.
        assert!((c.terms(Axis::Roll).ff - 1.6).abs() < 1e-12);
    }
}
