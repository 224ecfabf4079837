//! What a vehicle's hardware is, to the flight loop ([`crate::flight_loop::FlightLoop`]): where
//! its samples come from, where its motor outputs go, and how its motors are switched off. The
//! physics link to `sitl serve` is one board (in the `autopilot` binary); a Linux board with
//! its I2C, PWM and UART drivers is another. Nothing here does I/O: a board is the caller's.

use crate::mav::telemetry::Power;
use crate::{Micros, MotorOutputs, SensorInputs};

pub use crate::mav::pilot::RcInput;

/// One sample: what arrived from the hardware for one loop period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The hardware's time of the sample, µs (the plant's timestamp; on a board its monotonic
    /// clock since the process started, at the IMU's data-ready). The loop makes vehicle time
    /// of it: monotonic, one period on if it does not advance (a plant restarted at 0).
    pub time: Micros,
    /// The IMU and whichever of barometer, magnetometer and GPS arrived (`None`: no new
    /// sample; the GPS's last epoch is held, as [`SensorInputs::gps`] says).
    pub sensors: SensorInputs,
    /// The battery monitor's reading, if one arrived.
    pub power: Option<Power>,
    /// The RC receiver's frame (or its loss), if one arrived.
    pub pilot: Option<RcInput>,
}

/// What one wait on the hardware gave.
#[derive(Debug, Clone, Copy, PartialEq)]
// One at a time, moved straight out: boxing the sample would only add an allocation per step.
#[allow(clippy::large_enum_variant)]
pub enum Reading {
    /// A sample.
    Sample(Sample),
    /// The hardware answered for this period but nothing in it is usable (a plant reply whose
    /// time or attitude is bad): the core steps with no sensor data, vehicle time moves one
    /// period, the outputs are written.
    Lost,
    /// Nothing within the board's timeout: vehicle time runs on [`Board::monotonic`], the
    /// links are served, no step is taken and no output written (the board holds or resends
    /// the last one).
    Silent,
}

/// A vehicle's hardware.
pub trait Board {
    /// A failure the board cannot recover from: the loop switches the motors off and ends with
    /// it.
    type Error: std::error::Error + Send + Sync + 'static;

    /// The board's monotonic wall clock, µs from any origin; never goes back. Read only to run
    /// vehicle time on while the board is silent and to pace "waiting" notices.
    fn monotonic(&mut self) -> Micros;

    /// Waits for the next sample, at most the board's timeout.
    fn read(&mut self) -> Result<Reading, Self::Error>;

    /// Writes one step's motor commands (servo order, µs, already within
    /// `MOT_PWM_MIN`..=`MOT_PWM_MAX` and at `MOT_PWM_MIN` while disarmed). A lockstep board may
    /// send them with its next [`Board::read`].
    fn write_motors(&mut self, out: &MotorOutputs) -> Result<(), Self::Error>;

    /// Every output off, at once: called when the loop stops, before it returns an error and
    /// while a panic unwinds through it. Called after an error too, so it must not assume the
    /// hardware is healthy; calling it twice is harmless.
    fn motors_off(&mut self) -> Result<(), Self::Error>;

    /// What the samples come from, for the GCS while none has arrived ("Waiting for the plant
    /// on {source}").
    fn source(&self) -> String;

    /// A complaint about the hardware's data since the last call, for the GCS ("Bad plant data:
    /// gyro, field dropped"); the loop says it as a WARNING at most every
    /// [`crate::flight_loop::COMPLAIN_EVERY_US`] of vehicle time.
    fn take_complaint(&mut self) -> Option<String> {
        None
    }
}
