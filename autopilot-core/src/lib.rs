//! Kestrel's autopilot core: the paper's attitude controller as a deterministic sans-I/O state
//! machine (docs/design.md §1, §6).
//!
//! [`Vehicle::step`] takes the time since boot and this step's sensor samples and returns motor
//! PWM; nothing here reads a clock, touches a socket or a file, spawns a thread or draws a random
//! number, so the same inputs give bit-identical outputs. Frames and units (docs/design.md §3): SI,
//! radians, attitude body→NED as a unit quaternion, body axes FRD, world NED.
//!
//! The pipeline per step: [`estimator`] (or the simulator's truth with `EST_TRUTH`) →
//! [`attitude`] (feed-forward [`profile`] + modified PID of eq. (23), [`pid`]) and [`altitude`]
//! (U1) → inverse mixer (eq. 14, [`mixer`]) → inverse motor line (eq. 16, [`motor`]) → PWM.
//! Every constant is a parameter ([`params`]); default gains come from [`design`].
//! See `docs/autopilot-core.md` for the control law, the gain design and the saturation policy.

pub mod altitude;
pub mod attitude;
pub mod board;
pub mod calibration;
pub mod design;
pub mod estimator;
pub mod fence;
pub mod filter;
pub mod flight_log;
pub mod flight_loop;
pub mod loop_stats;
pub mod mav;
pub mod mission;
pub mod mixer;
pub mod modes;
pub mod motor;
pub mod nav;
pub mod params;
pub mod pid;
pub mod plant_inputs;
pub mod position;
pub mod profile;
pub mod sensors;
pub mod spool;
pub mod vehicle;

pub use attitude::Axis;
pub use modes::{Mode, PilotInput};
pub use params::{ParamError, Params};
pub use pid::PidTerms;
pub use sensors::{GpsFixType, GpsSample, Micros, MotorOutputs, SensorInputs, Truth};
pub use vehicle::{ArmError, AttitudeTarget, Status, Vehicle};
