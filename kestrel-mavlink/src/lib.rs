//! Kestrel's shared MAVLink layer, used by the vehicle (`autopilot`) and by `gcs-bridge`.
//!
//! It is the seed of the one MAVLink layer the two programs are to share (one framer, one dialect
//! table). For now it holds what must mean the same on both sides of a link:
//!
//! - [`signing`]: the MAVLink 2 signing policy — the key (never printed), signature
//!   verification over a frame's bytes, per-stream replay protection, the unsigned allow-list
//!   and the counters. Each program keeps its own framer for now and hands the policy a
//!   [`signing::FrameView`].

pub mod endpoint;
pub mod file;
pub mod key;
#[cfg(feature = "serial")]
pub mod serial;
pub mod signing;
