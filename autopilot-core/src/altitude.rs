//! Height estimate (baro + accelerometer) and the altitude / climb-rate loop that sets the
//! collective thrust U1.

use crate::filter::Derivative;
use crate::pid::{Measured, Pid, PidConfig, PidTerms, Setpoint};
use nalgebra::{UnitQuaternion, Vector3};

/// Height above the first baro sample from a second-order complementary filter: the
/// accelerometer (rotated to NED) integrated twice, pulled toward the baro height.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HeightEstimator {
    height: f64,
    climb: f64,
    reference_pa: Option<f64>,
    /// Last baro sample and its height: the baro holds each sample over several steps and
    /// the ISA conversion's `powf` is the estimator's costliest line.
    last_baro: Option<(f64, f64)>,
}

/// Barometric height of `pa` above `reference_pa` (ISA troposphere), m.
fn baro_height(pa: f64, reference_pa: f64) -> f64 {
    44_330.77 * (1.0 - (pa / reference_pa).powf(0.190_263))
}

impl HeightEstimator {
    /// Height (m, up) and climb rate (m/s, up).
    pub fn get(&self) -> (f64, f64) {
        (self.height, self.climb)
    }

    /// Advance `dt` seconds; `time_constant` (s) sets how fast the baro corrects.
    pub fn update(
        &mut self,
        attitude: &UnitQuaternion<f64>,
        accel: Option<Vector3<f64>>,
        baro_pa: Option<f64>,
        gravity: f64,
        time_constant: f64,
        dt: f64,
    ) {
        if let Some(f) = accel {
            let up_accel = -((attitude * f).z + gravity);
            self.height += self.climb * dt + 0.5 * up_accel * dt * dt;
            self.climb += up_accel * dt;
        }
        if let Some(pa) = baro_pa.filter(|p| p.is_finite() && *p > 0.0) {
            let reference = *self.reference_pa.get_or_insert(pa);
            let baro = match self.last_baro {
                Some((last, h)) if last == pa => h,
                _ => baro_height(pa, reference),
            };
            self.last_baro = Some((pa, baro));
            let err = baro - self.height;
            // Critically damped second-order correction with time constant `time_constant`.
            self.height += 2.0 / time_constant * err * dt;
            self.climb += err / (time_constant * time_constant) * dt;
        }
    }
}

/// What the collective should do this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ThrustDemand {
    /// Climb at this rate (m/s, up; 0 holds the altitude).
    ClimbRate(f64),
    /// Collective thrust, N, straight through.
    Collective(f64),
    /// Go to this height (m, up) and hold it: the height target runs there at no more than
    /// `up` (m/s) climbing or `down` descending, reaching that rate and stopping at the
    /// loop's `accel_max` (ArduCopter's position controller shapes its target the same way,
    /// so a take-off arrives at its height instead of chasing it).
    Height {
        /// Where to go, m, up.
        height: f64,
        /// Fastest climb, m/s.
        up: f64,
        /// Fastest descent, m/s (positive).
        down: f64,
    },
}

/// Altitude loop tuning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AltitudeConfig {
    /// The vertical modified PID (eq. 23 on height; output N).
    pub pid: PidConfig,
    /// Mass, kg.
    pub mass: f64,
    /// Gravity, m/s².
    pub gravity: f64,
    /// Cut-off of the vertical acceleration estimate, Hz.
    pub accel_hz: f64,
    /// Largest distance the height target may lead the height, m.
    pub leash: f64,
    /// Vertical acceleration used to reach a new climb rate, m/s².
    pub accel_max: f64,
}

/// Height target and its loop.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AltitudeController {
    target: Option<f64>,
    /// The target's rate this step (m/s, up).
    rate: f64,
    last_rate: f64,
    pid: Pid,
    accel: Derivative,
}

impl AltitudeController {
    /// Height target, if one is held.
    pub fn target(&self) -> Option<f64> {
        self.target
    }

    /// Terms of the last step.
    pub fn terms(&self) -> PidTerms {
        self.pid.terms()
    }

    /// Forget the target (the next climb-rate step re-anchors at the current height).
    pub fn reset(&mut self) {
        *self = AltitudeController::default();
    }

    /// Re-anchor the target at `height`, moving at `climb` (m/s, up): where a lift-off hands
    /// the climb to the loop (ArduCopter's `init_z_controller`), so the target does not
    /// start from rest behind a vehicle already climbing.
    pub fn anchor(&mut self, height: f64, climb: f64) {
        *self = AltitudeController {
            target: Some(height),
            rate: climb,
            last_rate: climb,
            ..AltitudeController::default()
        };
    }

    /// Collective thrust (N) for `demand` given `(height, climb)` (m, m/s, up) and the tilt.
    pub fn update(
        &mut self,
        cfg: &AltitudeConfig,
        demand: ThrustDemand,
        (height, climb): (f64, f64),
        attitude: &UnitQuaternion<f64>,
        dt: f64,
        hold_integrator: bool,
    ) -> f64 {
        let accel = self.accel.update(climb, dt, cfg.accel_hz);
        let rate = match demand {
            ThrustDemand::Collective(thrust) => {
                self.target = None;
                self.pid.reset();
                return thrust;
            }
            ThrustDemand::ClimbRate(rate) => {
                self.rate = rate;
                rate
            }
            ThrustDemand::Height {
                height: goal,
                up,
                down,
            } => {
                let target = *self.target.get_or_insert(height);
                let to_go = goal - target;
                let a = cfg.accel_max.max(0.1);
                // The fastest rate that still stops at the goal at half of `a` (the loop lags
                // the target: braking gently leaves it the margin not to overshoot), capped at
                // up/down.
                let stop = (a * to_go.abs()).sqrt();
                let want = if to_go >= 0.0 {
                    stop.min(up.max(0.0))
                } else {
                    -stop.min(down.max(0.0))
                };
                // Speeding up at `a`; slowing down as the stopping law says (it slows at `a`).
                let faster = want.abs() > self.rate.abs() && want * self.rate >= 0.0;
                self.rate = if faster {
                    // At ¾ of `a`: the loop follows a gentler start without overshooting the
                    // climb rate.
                    self.rate + (want - self.rate).clamp(-0.75 * a * dt, 0.75 * a * dt)
                } else {
                    want
                };
                if to_go.abs() <= (self.rate * dt).abs() {
                    // Arrived: the target is the goal from here.
                    self.rate = to_go / dt;
                }
                self.rate
            }
        };
        let target = self.target.get_or_insert(height);
        let before = *target;
        *target = (*target + rate * dt).clamp(height - cfg.leash, height + cfg.leash);
        let target_accel = match demand {
            ThrustDemand::Height { .. } => {
                let a = 2.0 * cfg.accel_max.max(0.1);
                ((rate - self.last_rate) / dt).clamp(-a, a)
            }
            _ => 0.0,
        };
        self.last_rate = rate;
        let sp = Setpoint {
            error: *target - height,
            change: *target - before,
            rate,
            accel: target_accel,
            // The target's acceleration needs its force.
            feed_forward: cfg.mass * target_accel,
        };
        let correction = self.pid.update(
            &cfg.pid,
            &sp,
            &Measured { rate: climb, accel },
            dt,
            hold_integrator,
        );
        // U1 along body −z: divide by the tilt so the vertical component is what was asked.
        let tilt = (attitude * Vector3::z()).z.max(0.5);
        (cfg.mass * cfg.gravity + correction) / tilt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baro_height_is_about_8_m_per_hpa_near_sea_level() {
        let h = baro_height(101_325.0 - 100.0, 101_325.0);
        assert!((h - 8.4).abs() < 0.2, "{h}");
    }

    #[test]
    fn height_filter_follows_a_climb_seen_by_both_sensors() {
        let mut e = HeightEstimator::default();
        let q = UnitQuaternion::identity();
        let dt = 0.0025;
        // Climb at 1 m/s: accel reads 1 g (no acceleration), pressure falls.
        let p0 = 101_325.0;
        for k in 0..=4000 {
            let h: f64 = 1.0 * k as f64 * dt;
            let pa = p0 * (1.0 - h / 44_330.77).powf(1.0 / 0.190_263);
            e.update(
                &q,
                Some(Vector3::new(0.0, 0.0, -9.81)),
                Some(pa),
                9.81,
                1.0,
                dt,
            );
        }
        let (h, v) = e.get();
        assert!((h - 10.0).abs() < 0.05 && (v - 1.0).abs() < 0.02, "{h} {v}");
    }
}
