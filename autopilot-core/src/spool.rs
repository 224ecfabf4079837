//! The motor spool state machine, as ArduCopter's AP_Motors `output_logic`: disarmed the motors
//! are shut down; armed they first run at ground idle (MOT_PWM_IDLE, ArduCopter's
//! MOT_SPIN_ARM), and only when a pilot or a take-off asks for thrust do they spool up to
//! unlimited throttle over MOT_SPOOL_TIME; asked for nothing again they spool down to idle.

/// What the vehicle asks the motors for (ArduCopter's `DesiredSpoolState`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Desired {
    /// Disarmed: every motor at MOT_PWM_MIN.
    ShutDown,
    /// Armed, nothing asked: every motor at MOT_PWM_IDLE, no thrust or torque from the loops.
    GroundIdle,
    /// The loops fly the motors.
    ThrottleUnlimited,
}

/// Where the motors are (ArduCopter's `SpoolState`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpoolState {
    /// Stopped (disarmed).
    #[default]
    ShutDown,
    /// Spinning at idle; the loops give nothing.
    GroundIdle,
    /// The thrust ceiling rising from idle to full over MOT_SPOOL_TIME.
    SpoolingUp,
    /// The loops have the whole range.
    ThrottleUnlimited,
    /// The thrust ceiling falling back to idle over MOT_SPOOL_TIME.
    SpoolingDown,
}

/// The spool state and its thrust ceiling.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Spool {
    state: SpoolState,
    /// Share (0…1) of the full thrust the loops may use: 0 at idle, 1 unlimited.
    ceiling: f64,
}

impl Spool {
    /// The current state.
    pub fn state(&self) -> SpoolState {
        self.state
    }

    /// Share of the full thrust the loops may use now (0…1).
    pub fn ceiling(&self) -> f64 {
        self.ceiling
    }

    /// Advance `dt` s toward `desired`; `spool_time` (s, MOT_SPOOL_TIME) is the full ramp.
    pub fn update(&mut self, desired: Desired, dt: f64, spool_time: f64) -> SpoolState {
        let step = if spool_time > 0.0 {
            dt / spool_time
        } else {
            1.0
        };
        use SpoolState::*;
        self.state = match (self.state, desired) {
            (_, Desired::ShutDown) => {
                self.ceiling = 0.0;
                ShutDown
            }
            // Arming: the motors start at idle (ArduCopter ramps the idle itself too; the
            // plant's motor lag does that here).
            (ShutDown, _) => {
                self.ceiling = 0.0;
                GroundIdle
            }
            (GroundIdle | SpoolingDown, Desired::GroundIdle) => {
                self.ceiling = (self.ceiling - step).max(0.0);
                if self.ceiling <= 0.0 {
                    GroundIdle
                } else {
                    SpoolingDown
                }
            }
            (ThrottleUnlimited | SpoolingUp, Desired::GroundIdle) => {
                self.ceiling = (self.ceiling - step).max(0.0);
                if self.ceiling <= 0.0 {
                    GroundIdle
                } else {
                    SpoolingDown
                }
            }
            (_, Desired::ThrottleUnlimited) => {
                self.ceiling = (self.ceiling + step).min(1.0);
                if self.ceiling >= 1.0 {
                    ThrottleUnlimited
                } else {
                    SpoolingUp
                }
            }
        };
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arming_idles_thrust_spools_up_over_mot_spool_time_and_back_down() {
        let mut s = Spool::default();
        assert_eq!(
            s.update(Desired::GroundIdle, 0.01, 0.5),
            SpoolState::GroundIdle
        );
        assert_eq!(s.ceiling(), 0.0);
        let mut t: f64 = 0.0;
        while s.update(Desired::ThrottleUnlimited, 0.01, 0.5) != SpoolState::ThrottleUnlimited {
            assert_eq!(s.state(), SpoolState::SpoolingUp);
            t += 0.01;
        }
        assert!((t - 0.49).abs() < 0.015, "{t}");
        assert_eq!(
            s.update(Desired::GroundIdle, 0.01, 0.5),
            SpoolState::SpoolingDown
        );
        for _ in 0..60 {
            s.update(Desired::GroundIdle, 0.01, 0.5);
        }
        assert_eq!(s.state(), SpoolState::GroundIdle);
        assert_eq!(s.update(Desired::ShutDown, 0.01, 0.5), SpoolState::ShutDown);
    }
}
