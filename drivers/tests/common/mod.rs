//! What the driver tests share: a delay that does not wait (the models keep simulated time,
//! not wall time), a bus with one model on it, and the state of a board at rest.

#![allow(dead_code)]

use embedded_hal::delay::DelayNs;
use kestrel_device_models::{Bus, BusDevice, PhysicalState, SharedBus, Slot};

pub struct NoDelay;

impl DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}

/// A state at time `t_us`, otherwise the default (flat, at rest, sea level).
pub fn at(t_us: u64) -> PhysicalState {
    PhysicalState {
        time_us: t_us,
        ..PhysicalState::default()
    }
}

/// One model on a shared bus: the driver gets a clone, the test keeps one to move time on
/// and to reach into the model.
pub fn one<D: BusDevice>(device: D) -> (SharedBus, Slot<D>) {
    let mut bus = Bus::new();
    let slot = bus.attach(device);
    (bus.shared(), slot)
}
