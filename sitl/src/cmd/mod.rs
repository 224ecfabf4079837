//! The shells of the paper's tuning and validation commands (binary only): read the inputs,
//! show progress, print, write the outputs around the library's functional cores.

pub mod tune;
pub mod validate;
