//! One axis of the modified PID of eq. (23), with Kestrel's options: a set-point weight on
//! P, a feed-forward term, and the classical PID (D on the error) kept for comparison.

use crate::design::AxisGains;

/// Which control law an axis runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    /// Eq. (23): `u = Kp e + Ki ∫e − Kd ẏ − Kd2 ÿ` (plus the options).
    Modified,
    /// Textbook PID, `u = Kp e + Ki ∫e + Kd ė`: no acceleration feedback, D on the error.
    Classical,
}

/// Tuning of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidConfig {
    /// Kp, Ki, Kd, Kd2.
    pub gains: AxisGains,
    /// Limit of the integrator's contribution (output units).
    pub imax: f64,
    /// Limit of the output (output units).
    pub out_max: f64,
    /// Set-point weight b on P: `Kp (b r − y)`; 1 is the paper's law.
    pub setpoint_weight: f64,
    /// Modified (eq. 23) or classical.
    pub law: Law,
    /// Reversal overdrive: the output may pass `out_max` on the side opposite the torque the
    /// actuator still holds by this share of that torque (0: a plain clip at `out_max`).
    pub overdrive: f64,
    /// Actuator lag the held torque is estimated with, s (eq. 21's τ_m for the attitude axes).
    pub lag: f64,
}

/// What the axis should follow this step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Setpoint {
    /// Error `r − y` (wrapped by the caller on yaw), rad or m.
    pub error: f64,
    /// Change of the set-point `r` since the previous step (wrapped on yaw).
    pub change: f64,
    /// Set-point rate ṙ (the feed-forward profile's; 0 for a plain set-point).
    pub rate: f64,
    /// Set-point acceleration r̈.
    pub accel: f64,
    /// Feed-forward command, output units.
    pub feed_forward: f64,
}

/// Measured derivatives of the controlled output.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measured {
    /// ẏ: body rate (or climb rate).
    pub rate: f64,
    /// ÿ: filtered angular (or vertical) acceleration.
    pub accel: f64,
}

/// Contributions of each term to the last output (output units), for tuning and telemetry.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PidTerms {
    /// Proportional term.
    pub p: f64,
    /// Integral term.
    pub i: f64,
    /// Rate term (`−Kd ẏ`, or `Kd ė` for the classical law).
    pub d: f64,
    /// Acceleration term `−Kd2 ÿ`.
    pub d2: f64,
    /// Feed-forward term.
    pub ff: f64,
    /// Output after the limit.
    pub output: f64,
    /// The error the terms were computed from.
    pub error: f64,
}

/// State of one axis.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pid {
    /// Integrator, already multiplied by Ki (so gain changes are bumpless).
    integral: f64,
    /// `(1 − b)·(r − r₀)`: what the set-point weight takes off the error in P.
    weighted_setpoint: f64,
    previous_error: Option<f64>,
    terms: PidTerms,
    /// Output the actuator holds by now: the limited output through a first-order `lag`.
    held: f64,
}

impl Pid {
    /// One control step of `dt` seconds. `hold_integrator` freezes the integrator (the mixer
    /// saturated on the previous step) so it does not wind up against a limit it cannot move.
    pub fn update(
        &mut self,
        cfg: &PidConfig,
        sp: &Setpoint,
        y: &Measured,
        dt: f64,
        hold_integrator: bool,
    ) -> f64 {
        let g = cfg.gains;
        // Kp (b r − y) = Kp (e − (1 − b) r); r counted from the last reset, wrap-safe on yaw.
        self.weighted_setpoint += (1.0 - cfg.setpoint_weight) * sp.change;
        let (p, d, d2) = match cfg.law {
            // eq. (23): D and D2 on the measured output, relative to the profile's derivatives.
            Law::Modified => (
                g.kp * (sp.error - self.weighted_setpoint),
                g.kd * (sp.rate - y.rate),
                g.kd2 * (sp.accel - y.accel),
            ),
            Law::Classical => {
                let de = self
                    .previous_error
                    .map_or(0.0, |prev| (sp.error - prev) / dt);
                (g.kp * sp.error, g.kd * de, 0.0)
            }
        };
        self.previous_error = Some(sp.error);
        let unclamped = p + self.integral + d + d2 + sp.feed_forward;
        // `out_max` bounds what the actuator holds. A plain clip also bounds how fast a held
        // output is reversed: through the lag the actuator then only heads for the opposite
        // limit, and on a slower or heavier plant than designed for, the saturated loop swings
        // wider each time (docs/autopilot-core.md, robustness). So on the side opposite the held
        // output the command may go further, by `overdrive` times what is held: the Kd2 term's
        // overdrive of the lag, kept where the clip took it away.
        let low = -cfg.out_max - cfg.overdrive * self.held.max(0.0);
        let high = cfg.out_max + cfg.overdrive * (-self.held).max(0.0);
        // Conditional integration: stop while the output is limited in the error's direction.
        let pushing_limit =
            (unclamped >= high || unclamped <= low) && unclamped.signum() == sp.error.signum();
        if !hold_integrator && !pushing_limit {
            self.integral = (self.integral + g.ki * sp.error * dt).clamp(-cfg.imax, cfg.imax);
        }
        let output = (p + self.integral + d + d2 + sp.feed_forward).clamp(low, high);
        if cfg.overdrive > 0.0 {
            // eq. (21) on the limited output, backward Euler (no exponential per step).
            let hold = output.clamp(-cfg.out_max, cfg.out_max);
            self.held += (hold - self.held) * (dt / (cfg.lag + dt));
        }
        self.terms = PidTerms {
            p,
            i: self.integral,
            d,
            d2,
            ff: sp.feed_forward,
            output,
            error: sp.error,
        };
        output
    }

    /// The output the actuator holds by now (the limited output through `lag`).
    pub fn held(&self) -> f64 {
        self.held
    }

    /// Contributions of the last step.
    pub fn terms(&self) -> PidTerms {
        self.terms
    }

    /// Clear the integrator and history (on arming, mode changes that re-anchor the target).
    pub fn reset(&mut self) {
        *self = Pid::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(law: Law) -> PidConfig {
        PidConfig {
            gains: AxisGains {
                kp: 10.0,
                ki: 2.0,
                kd: 1.0,
                kd2: 0.5,
            },
            imax: 1.0,
            out_max: 5.0,
            setpoint_weight: 1.0,
            law,
            overdrive: 0.0,
            lag: 0.0,
        }
    }

    #[test]
    fn terms_follow_eq_23() {
        let mut pid = Pid::default();
        let sp = Setpoint {
            error: 0.1,
            change: 0.1,
            ..Default::default()
        };
        let y = Measured {
            rate: 0.2,
            accel: -0.4,
        };
        let u = pid.update(&cfg(Law::Modified), &sp, &y, 0.01, false);
        let t = pid.terms();
        assert!((t.p - 1.0).abs() < 1e-12);
        assert!((t.i - 2.0 * 0.1 * 0.01).abs() < 1e-12);
        assert!((t.d + 0.2).abs() < 1e-12, "D acts on the measured rate");
        assert!(
            (t.d2 - 0.2).abs() < 1e-12,
            "D2 acts on the measured acceleration"
        );
        assert!((u - (t.p + t.i + t.d + t.d2)).abs() < 1e-12);
    }

    #[test]
    fn set_point_weight_softens_the_kick_but_not_the_steady_state() {
        let mut pid = Pid::default();
        let c = PidConfig {
            setpoint_weight: 0.25,
            ..cfg(Law::Modified)
        };
        let first = Setpoint {
            error: 0.1,
            change: 0.1,
            ..Default::default()
        };
        pid.update(&c, &first, &Measured::default(), 0.01, false);
        assert!((pid.terms().p - 10.0 * (0.1 - 0.75 * 0.1)).abs() < 1e-12);
        // Once the output reaches the new set-point (error 0) P is Kp (b r - y) = -Kp (1-b) r:
        // the integrator has to carry it, exactly as with the textbook weighted form.
        let later = Setpoint {
            error: 0.0,
            change: 0.0,
            ..Default::default()
        };
        pid.update(&c, &later, &Measured::default(), 0.01, false);
        assert!((pid.terms().p + 10.0 * 0.75 * 0.1).abs() < 1e-12);
    }

    #[test]
    fn classical_law_differentiates_the_error_and_ignores_acceleration() {
        let mut pid = Pid::default();
        let c = cfg(Law::Classical);
        let y = Measured {
            rate: 5.0,
            accel: 50.0,
        };
        pid.update(
            &c,
            &Setpoint {
                error: 0.1,
                ..Default::default()
            },
            &y,
            0.01,
            false,
        );
        pid.update(
            &c,
            &Setpoint {
                error: 0.08,
                ..Default::default()
            },
            &y,
            0.01,
            false,
        );
        let t = pid.terms();
        assert!((t.d - 1.0 * (0.08 - 0.1) / 0.01).abs() < 1e-9);
        assert_eq!(t.d2, 0.0);
    }

    #[test]
    fn integrator_is_limited_and_does_not_wind_up_in_saturation() {
        let mut pid = Pid::default();
        let c = cfg(Law::Modified);
        // Large error: the output sits at its limit, the integrator must not grow.
        for _ in 0..1000 {
            pid.update(
                &c,
                &Setpoint {
                    error: 1.0,
                    ..Default::default()
                },
                &Measured::default(),
                0.01,
                false,
            );
        }
        assert_eq!(pid.terms().output, 5.0);
        assert_eq!(pid.terms().i, 0.0);
        // Small error: it integrates up to IMAX and stops there.
        for _ in 0..10_000 {
            pid.update(
                &c,
                &Setpoint {
                    error: 0.01,
                    ..Default::default()
                },
                &Measured::default(),
                0.01,
                false,
            );
        }
        assert_eq!(pid.terms().i, 1.0);
        // Held by the mixer: frozen.
        let before = pid.terms().i;
        pid.update(
            &c,
            &Setpoint {
                error: -0.01,
                ..Default::default()
            },
            &Measured::default(),
            0.01,
            true,
        );
        assert_eq!(pid.terms().i, before);
    }
}
