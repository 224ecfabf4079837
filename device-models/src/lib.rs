//! Register-level models of the board's chips, as ArduPilot's SITL models its I2C devices:
//! registers computed from a simulated physical state, the real driver unchanged on top.
//!
//! Every model implements `embedded_hal::i2c::I2c` for its own address (any other address is
//! not acknowledged, as on a real bus) and [`BusDevice`], so [`bus::Bus`] can share several on
//! one bus. Models read no clock: each is advanced to a [`PhysicalState`]'s simulated time.

pub mod bus;
pub mod crsf;
pub mod gnss;
pub mod hmc5883l;
pub mod ina2xx;
pub mod mpu6050;
pub mod ms5611;
pub mod pca9685;
pub mod physical;
pub mod qmc5883l;
mod registers;
pub mod sbus;
pub mod ubx;

pub use bus::{Bus, SharedBus, Slot};
pub use physical::PhysicalState;

use core::any::Any;

use embedded_hal::i2c::{ErrorKind, NoAcknowledgeSource, Operation};

/// A chip on a bus, seen from the bus: its address, a transfer addressed to it, and time.
pub trait BusDevice: Any + Send {
    /// The 7-bit address the chip answers.
    fn address(&self) -> u8;
    /// One I2C transaction already addressed to this chip.
    fn transfer(&mut self, operations: &mut [Operation<'_>]) -> Result<(), ErrorKind>;
    /// Bring the chip to `state.time_us` (conversions finish, FIFOs fill) and let it sense
    /// `state` from now on.
    fn advance(&mut self, state: &PhysicalState);
    /// Whether the chip joins its auxiliary bus to the host bus (the MPU6050's I2C bypass).
    fn bypass_enabled(&self) -> bool {
        false
    }
}

/// What a chip last sensed, and the simulated time it has reached (never going back).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Sensed {
    pub state: PhysicalState,
    pub time_us: u64,
}

impl Sensed {
    pub fn update(&mut self, state: &PhysicalState) {
        self.state = *state;
        self.time_us = self.time_us.max(state.time_us);
    }
}

/// A chip's own measurement clock in simulated time.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Cadence {
    next_us: f64,
}

impl Cadence {
    /// Start over: the first measurement `first_us` after `now_us`.
    pub fn restart(&mut self, now_us: u64, first_us: f64) {
        self.next_us = now_us as f64 + first_us;
    }

    /// How many measurements fell due up to `now_us`; the clock moves past them.
    pub fn due(&mut self, now_us: u64, period_us: f64) -> u64 {
        let now = now_us as f64;
        if self.next_us > now {
            return 0;
        }
        let n = ((now - self.next_us) / period_us).floor() + 1.0;
        self.next_us += n * period_us;
        n as u64
    }
}

/// The bus error for an address nobody acknowledges.
pub const ADDRESS_NACK: ErrorKind = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address);

/// `embedded_hal::i2c::I2c` for a model at its own address.
macro_rules! i2c_model {
    ($model:ty) => {
        impl embedded_hal::i2c::ErrorType for $model {
            type Error = embedded_hal::i2c::ErrorKind;
        }

        impl embedded_hal::i2c::I2c for $model {
            fn transaction(
                &mut self,
                address: u8,
                operations: &mut [embedded_hal::i2c::Operation<'_>],
            ) -> Result<(), Self::Error> {
                if address != $crate::BusDevice::address(self) {
                    return Err($crate::ADDRESS_NACK);
                }
                $crate::BusDevice::transfer(self, operations)
            }
        }
    };
}
pub(crate) use i2c_model;
