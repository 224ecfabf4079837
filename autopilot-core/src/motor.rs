//! The motor line of eq. (16), `Ω² = a_Ω·PWM − b_Ω`, and its inverse.

/// Static PWM → Ω² map of one ESC and motor, with the PWM range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorLine {
    /// a_Ω, (rad/s)² per µs.
    pub slope: f64,
    /// b_Ω, (rad/s)².
    pub offset: f64,
    /// Bottom of the PWM range (disarmed output), µs.
    pub pwm_min: f64,
    /// Top of the PWM range, µs.
    pub pwm_max: f64,
}

impl MotorLine {
    /// Steady Ω² reached at `pwm` (eq. 16), never negative.
    pub fn omega_sq(&self, pwm: f64) -> f64 {
        // eq. (16)
        (self.slope * pwm - self.offset).max(0.0)
    }

    /// PWM that settles at `omega_sq` (the inverse of eq. 16), clamped to the PWM range.
    pub fn pwm(&self, omega_sq: f64) -> f64 {
        // eq. (16) solved for PWM
        ((omega_sq + self.offset) / self.slope).clamp(self.pwm_min, self.pwm_max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINE: MotorLine = MotorLine {
        slope: 562.5,
        offset: 562_500.0,
        pwm_min: 1000.0,
        pwm_max: 2000.0,
    };

    #[test]
    fn the_default_line_passes_through_its_two_anchor_points() {
        assert_eq!(LINE.omega_sq(1000.0), 0.0);
        assert!((LINE.omega_sq(2000.0).sqrt() - 750.0).abs() < 1e-9);
        // Hover for 1.295 kg on four rotors with kT = 1.52e-5.
        let hover = 1.295 * 9.81 / 4.0 / 1.52e-5;
        assert!(
            (LINE.pwm(hover) - 1371.5).abs() < 0.5,
            "{}",
            LINE.pwm(hover)
        );
    }

    #[test]
    fn inverse_round_trips_inside_the_range_and_clamps_outside() {
        for pwm in [1000.0, 1100.0, 1371.5, 1999.0] {
            assert!((LINE.pwm(LINE.omega_sq(pwm)) - pwm).abs() < 1e-9);
        }
        assert_eq!(LINE.pwm(1e9), 2000.0);
        assert_eq!(LINE.pwm(-1e6), 1000.0);
    }
}
