//! Several models on one I2C bus, found by address, as ArduPilot's SIM_I2C keeps its table.
//!
//! A chip attached behind another's auxiliary bus (the GY-86's HMC5883L behind the MPU6050)
//! answers only while that one's I2C bypass is on; until then its address is not acknowledged,
//! as on the real board. [`SharedBus`] hands the one bus to several drivers at once.

use std::any::Any;
use std::marker::PhantomData;
use std::sync::{Arc, Mutex, MutexGuard};

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, Operation};

use crate::hmc5883l::Hmc5883lModel;
use crate::mpu6050::Mpu6050Model;
use crate::ms5611::Ms5611Model;
use crate::{ADDRESS_NACK, BusDevice, PhysicalState};

struct Entry {
    device: Box<dyn BusDevice>,
    /// Index of the device whose bypass this one sits behind.
    behind: Option<usize>,
}

/// A typed handle to a device on a [`Bus`].
pub struct Slot<D> {
    index: usize,
    kind: PhantomData<fn() -> D>,
}

impl<D> Clone for Slot<D> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<D> Copy for Slot<D> {}

impl<D> core::fmt::Debug for Slot<D> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Slot({})", self.index)
    }
}

#[derive(Default)]
pub struct Bus {
    devices: Vec<Entry>,
}

/// The GY-86 breakout's chips on one bus.
#[derive(Debug, Clone, Copy)]
pub struct Gy86 {
    pub mpu6050: Slot<Mpu6050Model>,
    pub hmc5883l: Slot<Hmc5883lModel>,
    pub ms5611: Slot<Ms5611Model>,
}

impl Bus {
    pub fn new() -> Self {
        Bus::default()
    }

    /// Attach a device directly on the bus.
    ///
    /// # Panics
    /// If another device already answers at its address (a board wiring error, fixed in code).
    pub fn attach<D: BusDevice>(&mut self, device: D) -> Slot<D> {
        self.insert(Box::new(device), None)
    }

    /// Attach a device on `gate`'s auxiliary bus: it answers only while `gate`'s bypass is on.
    pub fn attach_behind<D: BusDevice, G>(&mut self, device: D, gate: Slot<G>) -> Slot<D> {
        self.insert(Box::new(device), Some(gate.index))
    }

    fn insert<D>(&mut self, device: Box<dyn BusDevice>, behind: Option<usize>) -> Slot<D> {
        let address = device.address();
        assert!(
            self.devices.iter().all(|e| e.device.address() != address),
            "two devices at I2C address 0x{address:02x}"
        );
        self.devices.push(Entry { device, behind });
        Slot {
            index: self.devices.len() - 1,
            kind: PhantomData,
        }
    }

    /// An MPU6050 at 0x68 with an HMC5883L behind its bypass, and an MS5611 at 0x77.
    pub fn gy86() -> (Bus, Gy86) {
        let mut bus = Bus::new();
        let mpu6050 = bus.attach(Mpu6050Model::new(0x68));
        let hmc5883l = bus.attach_behind(Hmc5883lModel::new(), mpu6050);
        let ms5611 = bus.attach(Ms5611Model::new(0x77));
        (
            bus,
            Gy86 {
                mpu6050,
                hmc5883l,
                ms5611,
            },
        )
    }

    pub fn device<D: BusDevice>(&self, slot: Slot<D>) -> &D {
        let any: &dyn Any = &*self.devices[slot.index].device;
        any.downcast_ref()
            .expect("a slot names the type it was attached as")
    }

    pub fn device_mut<D: BusDevice>(&mut self, slot: Slot<D>) -> &mut D {
        let any: &mut dyn Any = &mut *self.devices[slot.index].device;
        any.downcast_mut()
            .expect("a slot names the type it was attached as")
    }

    /// Bring every device to `state`'s time.
    pub fn advance(&mut self, state: &PhysicalState) {
        for e in &mut self.devices {
            e.device.advance(state);
        }
    }

    fn reachable(&self, index: usize) -> bool {
        match self.devices[index].behind {
            None => true,
            Some(gate) => self.devices[gate].device.bypass_enabled() && self.reachable(gate),
        }
    }

    /// Share the bus between drivers (each gets a clone).
    pub fn shared(self) -> SharedBus {
        SharedBus(Arc::new(Mutex::new(self)))
    }
}

impl core::fmt::Debug for Bus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let addresses: Vec<String> = self
            .devices
            .iter()
            .map(|e| format!("0x{:02x}", e.device.address()))
            .collect();
        f.debug_struct("Bus")
            .field("addresses", &addresses)
            .finish()
    }
}

impl ErrorType for Bus {
    type Error = ErrorKind;
}

impl I2c for Bus {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), Self::Error> {
        let index = (0..self.devices.len())
            .find(|&i| self.devices[i].device.address() == address && self.reachable(i))
            .ok_or(ADDRESS_NACK)?;
        self.devices[index].device.transfer(operations)
    }
}

/// One [`Bus`] behind a mutex, as one `/dev/i2c-N` is shared by every driver on it; a
/// transaction holds the lock throughout, as the kernel's adapter lock does.
#[derive(Clone, Debug)]
pub struct SharedBus(Arc<Mutex<Bus>>);

impl SharedBus {
    pub fn lock(&self) -> MutexGuard<'_, Bus> {
        // A panic in another holder leaves the registers as they were: keep using them.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn advance(&self, state: &PhysicalState) {
        self.lock().advance(state);
    }
}

impl ErrorType for SharedBus {
    type Error = ErrorKind;
}

impl I2c for SharedBus {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), Self::Error> {
        self.lock().transaction(address, operations)
    }
}
