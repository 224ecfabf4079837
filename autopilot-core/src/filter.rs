//! Small discrete filters used by the loops.

use std::f64::consts::TAU;

/// Gain of a first-order low-pass with cut-off `hz` sampled every `dt` seconds.
fn low_pass_gain(hz: f64, dt: f64) -> f64 {
    let rc = 1.0 / (TAU * hz);
    dt / (rc + dt)
}

/// Filtered time derivative: a backward difference through a first-order low-pass. Used for
/// the angular acceleration ÿ of eq. (23) from gyro samples, and the vertical acceleration.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Derivative {
    previous: Option<f64>,
    value: f64,
}

impl Derivative {
    /// Feed a new sample taken `dt` seconds after the previous one; returns the filtered slope.
    pub fn update(&mut self, x: f64, dt: f64, cutoff_hz: f64) -> f64 {
        if let Some(prev) = self.previous
            && dt > 0.0
        {
            let raw = (x - prev) / dt;
            self.value += low_pass_gain(cutoff_hz, dt) * (raw - self.value);
        }
        self.previous = Some(x);
        self.value
    }

    /// Forget the history (the next sample starts from a zero slope).
    pub fn reset(&mut self) {
        *self = Derivative::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_a_ramp_and_rejects_a_step_glitch_partly() {
        let mut d = Derivative::default();
        let dt = 0.0025;
        let mut out = 0.0;
        for k in 0..400 {
            out = d.update(3.0 * k as f64 * dt, dt, 100.0);
        }
        assert!((out - 3.0).abs() < 1e-9, "ramp slope {out}");
        // One sample later a 0.01 jump: a raw difference would read +4 units; the filter less.
        let glitch = d.update(3.0 * 400.0 * dt + 0.01, dt, 100.0);
        assert!(glitch < 3.0 + 4.0 * 0.7 && glitch > 3.0);
    }
}
