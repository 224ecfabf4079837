//! Device drivers for a Linux flight board, generic over the embedded-hal 1.0 traits.
//!
//! Each driver turns a chip's registers or byte stream into values with units (rad/s, m/s²,
//! Pa, gauss, µs, channels) and checks what the device says at the edge: an identity register
//! that does not match, a PROM whose CRC fails, a frame whose checksum or length is wrong is an
//! error or a counted, skipped frame, never a value. The same drivers run on the register-level
//! models of `kestrel-device-models` in tests and in hardware-level SITL.

pub mod crsf;
pub mod error;
pub mod hmc5883l;
pub mod ina2xx;
pub mod mpu6050;
pub mod ms5611;
pub mod pca9685;
pub mod qmc5883l;
pub mod sbus;
pub mod sysfs_pwm;
pub mod uart;
pub mod ubx;

pub use error::{Chip, Error};
