//! Kestrel's shared MAVLink layer, used by the vehicle (`autopilot-core`) and by `gcs-bridge`.
//!
//! It holds what must mean the same on both sides of a link:
//!
//! - [`frame`]: the one frame scanner (v1, v2, signature trailers, CRC_EXTRA from the
//!   dialect, resync, counters, a per-caller policy for unknown ids) and the encoder of the
//!   frames the vehicle sends.
//! - [`signing`]: the MAVLink 2 signing policy — the key (never printed), signature
//!   verification over a frame's bytes, per-stream replay protection, the unsigned allow-list
//!   and the counters. A scanned frame hands it a [`signing::FrameView`]
//!   ([`frame::Frame::view`]).
//! - [`endpoint`]: the link URL grammar of both programs and the per-instance port formula;
//!   [`file`]: crash-safe atomic writes; [`key`]: hex signing keys and the signing file;
//!   `serial` (feature `serial`): the serial link with reopen.

pub mod endpoint;
pub mod file;
pub mod frame;
pub mod key;
#[cfg(feature = "serial")]
pub mod serial;
pub mod signing;
