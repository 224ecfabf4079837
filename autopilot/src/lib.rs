//! Kestrel's autopilot core (in progress): parameters, gain design, motor line and mixer.

pub mod design;
pub mod mixer;
pub mod motor;
pub mod params;
