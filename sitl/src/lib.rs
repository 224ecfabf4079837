//! Kestrel's airframe plant: a 6-DOF quadcopter with motor lag, sensors, wind and faults
//! (the paper's §II-III model), stepped with explicit time, plus the physics-link server.
//!
//! The core ([`Plant`]) is a plain struct: `Plant::step(pwm, dt)` advances one control frame
//! with RK4 sub-steps; nothing in it reads a clock or an unseeded RNG, so the same options and
//! seed give bit-identical runs.

pub mod airframe;
pub mod battery;
pub mod bench_data;
pub mod binlog;
pub mod calibrate;
pub mod chart;
pub mod control;
pub mod dynamics;
pub mod environment;
pub mod faults;
pub mod files;
pub mod mixer;
pub mod noise;
pub mod plant;
pub mod scenario;
pub mod sensors;
pub mod serve;
pub mod spec;
pub mod sweep;
pub mod throughput;
pub mod tlog;
pub mod tune;
pub mod up;
pub mod validate;
pub mod view;

pub use airframe::Airframe;
pub use plant::{InitialState, Plant, PlantOptions};
