//! Register-level models of the board's chips, as ArduPilot's SITL models its I2C devices:
//! registers computed from a simulated physical state, the real driver unchanged on top.

pub mod crsf;
pub mod gnss;
pub mod ina2xx;
pub mod sbus;
pub mod ubx;
