//! The shells of the paper's tuning and validation commands and of `sitl mission` (binary
//! only): read the inputs, show progress, print, write the outputs around the library's
//! functional cores.

pub mod mission;
pub mod sweep;
pub mod tune;
pub mod validate;
pub mod view;
