//! Kestrel's autopilot core (in progress): parameters, gain design, motor line and mixer, the
//! modified PID of eq. (23) and the feed-forward profile.

pub mod design;
pub mod filter;
pub mod mixer;
pub mod motor;
pub mod params;
pub mod pid;
pub mod profile;
