//! Flight modes (ArduCopter numbers, docs/design.md §5) and pilot input.

use thiserror::Error;

/// A flight mode; the discriminant is ArduCopter's custom mode number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Attitude from the sticks, direct throttle.
    Stabilize = 0,
    /// Attitude from the sticks, throttle commands climb rate around a held altitude.
    AltHold = 2,
    /// Flies the uploaded mission (`mission::auto::Auto` sets its targets); landed and armed it
    /// waits for MAV_CMD_MISSION_START or a raised throttle.
    Auto = 3,
    /// Follows attitude targets (SET_ATTITUDE_TARGET) or position / velocity targets
    /// (SET_POSITION_TARGET_*, DO_REPOSITION); with none, holds its position.
    Guided = 4,
    /// Holds position; the sticks ask for velocity (up to LOIT_SPEED), throttle for climb rate.
    Loiter = 5,
    /// Climbs to RTL_ALT, flies home at WPNAV_SPEED, lands there and disarms.
    Rtl = 6,
    /// Level, descend at LAND_SPEED, disarm on touchdown.
    Land = 9,
    /// Holds position; the sticks lean the vehicle directly (as STABILIZE), released it brakes
    /// and holds where it stopped.
    PosHold = 16,
    /// Stops as fast as it can and holds position, ignoring the sticks.
    Brake = 17,
    /// Follows attitude targets without a position estimate.
    GuidedNoGps = 20,
}

/// A mode number the core does not implement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error(
    "mode {0} is not supported (STABILIZE 0, ALT_HOLD 2, AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9, POSHOLD 16, BRAKE 17, GUIDED_NOGPS 20)"
)]
pub struct UnknownMode(pub u32);

impl TryFrom<u32> for Mode {
    type Error = UnknownMode;
    fn try_from(n: u32) -> Result<Mode, UnknownMode> {
        Ok(match n {
            0 => Mode::Stabilize,
            2 => Mode::AltHold,
            3 => Mode::Auto,
            4 => Mode::Guided,
            5 => Mode::Loiter,
            6 => Mode::Rtl,
            9 => Mode::Land,
            16 => Mode::PosHold,
            17 => Mode::Brake,
            20 => Mode::GuidedNoGps,
            _ => return Err(UnknownMode(n)),
        })
    }
}

impl Mode {
    /// ArduCopter's custom mode number.
    pub fn number(self) -> u32 {
        self as u32
    }

    /// ArduCopter's name for the mode.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Stabilize => "STABILIZE",
            Mode::AltHold => "ALT_HOLD",
            Mode::Auto => "AUTO",
            Mode::Guided => "GUIDED",
            Mode::Loiter => "LOITER",
            Mode::Rtl => "RTL",
            Mode::Land => "LAND",
            Mode::PosHold => "POSHOLD",
            Mode::Brake => "BRAKE",
            Mode::GuidedNoGps => "GUIDED_NOGPS",
        }
    }

    /// Modes that follow attitude targets.
    pub fn is_guided(self) -> bool {
        matches!(self, Mode::Guided | Mode::GuidedNoGps)
    }

    /// Modes that fly on a horizontal position (ArduCopter's `requires_GPS`): entering and
    /// arming in them need a healthy position estimate, and the EKF failsafe acts in them.
    pub fn needs_position(self) -> bool {
        matches!(
            self,
            Mode::Auto | Mode::Guided | Mode::Loiter | Mode::Rtl | Mode::PosHold | Mode::Brake
        )
    }

    /// Modes whose throttle stick is a climb rate (mid stick holds the height).
    pub fn throttle_is_climb_rate(self) -> bool {
        matches!(self, Mode::AltHold | Mode::Loiter | Mode::PosHold)
    }
}

/// Normalised pilot sticks (RC override or a joystick via the shell).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PilotInput {
    /// Roll stick, −1 (left) … 1 (right): ±ANGLE_MAX.
    pub roll: f64,
    /// Pitch stick, −1 (nose down) … 1 (nose up): ±ANGLE_MAX.
    pub pitch: f64,
    /// Yaw stick, −1 … 1: ±PILOT_Y_RATE.
    pub yaw_rate: f64,
    /// Throttle, 0 … 1 (STABILIZE: share of full thrust; ALT_HOLD: 0.5 holds altitude).
    pub throttle: f64,
}

impl Default for PilotInput {
    fn default() -> Self {
        PilotInput {
            roll: 0.0,
            pitch: 0.0,
            yaw_rate: 0.0,
            throttle: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip_and_unknown_ones_are_refused() {
        for m in [
            Mode::Stabilize,
            Mode::AltHold,
            Mode::Auto,
            Mode::Guided,
            Mode::Loiter,
            Mode::Rtl,
            Mode::Land,
            Mode::PosHold,
            Mode::Brake,
            Mode::GuidedNoGps,
        ] {
            assert_eq!(Mode::try_from(m.number()), Ok(m));
        }
        assert_eq!(Mode::try_from(1), Err(UnknownMode(1)));
        assert_eq!(Mode::GuidedNoGps.number(), 20);
        assert_eq!(Mode::Loiter.number(), 5);
        assert_eq!(Mode::Brake.number(), 17);
        assert_eq!(Mode::try_from(3), Ok(Mode::Auto));
        assert!(Mode::Auto.needs_position());
        assert_eq!(Mode::try_from(7), Err(UnknownMode(7)));
    }
}
