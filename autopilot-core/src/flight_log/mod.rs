//! The on-board flight log's content: a sans-I/O recorder that, every step, turns what the
//! vehicle did into whole ArduPilot DataFlash records ([`kestrel_dataflash`]). The shell
//! (`autopilot/`) writes them to files; this module decides what goes in and when a file
//! starts and stops.

pub mod formats;

/// What one step hands the on-board log writer (the shell).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LogOutput {
    /// Open a new log file before writing `bytes` (`bytes` then begins with the file's header:
    /// FMT/UNIT/MULT/FMTU, then PARM of every parameter, then the records).
    pub start: Option<LogStart>,
    /// Whole DataFlash records, in order.
    pub bytes: Vec<u8>,
    /// Close the file after writing `bytes` (disarmed with LOG_FILE_DSRMROT, logging turned off).
    pub stop: bool,
}

/// How the new file is to be kept (from the parameters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogStart {
    /// LOG_MAX_FILES: file numbers run 1..=max_files, then from 1 again.
    pub max_files: u32,
    /// LOG_FILE_MB_FREE in bytes: old logs are removed to keep this much free; if even then
    /// it is not, logging stops (with a STATUSTEXT).
    pub free_floor_bytes: u64,
}
