//! The Linux board backend's hardware side: which devices a flight board has (the board file,
//! `boards/NAME.toml`), how each sensor is mounted (ArduPilot's rotations), and the board
//! itself: every device opened and checked through `kestrel-drivers`, read as one body-frame
//! sample per loop, motor outputs written through the channel map.
//!
//! Generic over `embedded_hal::i2c::I2c` and a byte source for the UARTs, so the same code
//! runs on `/dev/i2c-1` (feature `linux`) and on `kestrel-device-models`' `SharedBus`.

pub mod board;
pub mod board_file;
pub mod core_board;
pub mod pacer;
pub mod rotation;

pub use board::{Board, BoardError, BoardSample};
pub use board_file::{BoardConfig, BoardFileError};
pub use core_board::Paced;
pub use rotation::Rotation;
