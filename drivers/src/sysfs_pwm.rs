//! ESC outputs on Linux sysfs PWM (`/sys/class/pwm/pwmchipN/`), as ArduPilot's
//! `RCOutput_Sysfs` and PX4's `linux_pwm_out` sysfs backend drive them.
//!
//! Per channel: write `N` to `pwmchipN/export` (skipped when `pwmN/` already exists: the kernel
//! answers EBUSY to a second export), then in `pwmN/` write `duty_cycle` 0, `period` and
//! `enable` 1; times are nanoseconds. The root is the caller's (`/sys/class/pwm` on a board), so
//! tests lay out a temporary directory like sysfs. Attributes are opened for writing with
//! truncate (as `echo >` does; sysfs ignores it) but never created, so a missing attribute is an
//! error in a test directory as on a board, and every value written at open is read back: what the kernel refused or rounded is an error naming the
//! path. A channel that does not appear after export is refused with its path.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// The usual root of the PWM class on Linux.
pub const SYSFS_PWM_ROOT: &str = "/sys/class/pwm";

/// A sysfs PWM error, naming the path.
#[derive(Debug, Error)]
pub enum SysfsPwmError {
    /// A file or directory could not be read or written.
    #[error("sysfs PWM {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The chip is not there.
    #[error("sysfs PWM {path}: no such PWM chip")]
    NoChip {
        /// The chip's directory.
        path: PathBuf,
    },
    /// The chip has fewer channels than asked for.
    #[error("sysfs PWM {path}: channel {channel} asked for, the chip has {npwm}")]
    NoSuchChannel {
        /// The chip's directory.
        path: PathBuf,
        /// The channel.
        channel: u32,
        /// Channels the chip reports.
        npwm: u32,
    },
    /// The channel's directory did not appear after export.
    #[error("sysfs PWM {path}: channel did not appear after export")]
    NotExported {
        /// The channel directory expected.
        path: PathBuf,
    },
    /// A value read back differs from what was written.
    #[error("sysfs PWM {path}: wrote {wrote}, reads {read}")]
    ReadBack {
        /// The attribute.
        path: PathBuf,
        /// What was written.
        wrote: String,
        /// What it reads.
        read: String,
    },
    /// A frequency or pulse the driver refuses before writing.
    #[error("sysfs PWM {path}: {what}")]
    Value {
        /// The chip or attribute.
        path: PathBuf,
        /// Why.
        what: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SysfsPwmError + '_ {
    move |source| SysfsPwmError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn read_trimmed(path: &Path) -> Result<String, SysfsPwmError> {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_owned())
        .map_err(io_err(path))
}

fn write_attr(path: &Path, value: &str) -> Result<(), SysfsPwmError> {
    // One write(2) of the whole value: sysfs parses each write on its own.
    let mut f = OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(path)
        .map_err(io_err(path))?;
    f.write_all(value.as_bytes()).map_err(io_err(path))
}

/// Writes `value` and reads it back.
fn write_checked(path: &Path, value: u64) -> Result<(), SysfsPwmError> {
    let wrote = value.to_string();
    write_attr(path, &wrote)?;
    let read = read_trimmed(path)?;
    if read != wrote {
        return Err(SysfsPwmError::ReadBack {
            path: path.to_path_buf(),
            wrote,
            read,
        });
    }
    Ok(())
}

#[derive(Debug)]
struct Channel {
    duty_cycle: PathBuf,
    enable: PathBuf,
}

/// Some channels of one sysfs PWM chip at one frequency.
#[derive(Debug)]
pub struct SysfsPwm {
    chip_dir: PathBuf,
    period_ns: u64,
    channels: Vec<Channel>,
}

impl SysfsPwm {
    /// Exports and enables `channels` of `root/pwmchip{chip}` at `frequency_hz`, each at a 0
    /// pulse (no pulse: an ESC stays disarmed) until [`SysfsPwm::set_pulse_us`].
    pub fn open(
        root: &Path,
        chip: u32,
        channels: &[u32],
        frequency_hz: u32,
    ) -> Result<SysfsPwm, SysfsPwmError> {
        let chip_dir = root.join(format!("pwmchip{chip}"));
        if !chip_dir.is_dir() {
            return Err(SysfsPwmError::NoChip { path: chip_dir });
        }
        if !(1..=50_000).contains(&frequency_hz) {
            return Err(SysfsPwmError::Value {
                path: chip_dir,
                what: format!("frequency {frequency_hz} Hz is outside 1..=50000 Hz"),
            });
        }
        let period_ns = 1_000_000_000 / u64::from(frequency_hz);
        let npwm_path = chip_dir.join("npwm");
        let npwm_text = read_trimmed(&npwm_path)?;
        let npwm: u32 = npwm_text.parse().map_err(|_| SysfsPwmError::Value {
            path: npwm_path.clone(),
            what: format!("npwm reads {npwm_text:?}, not a count"),
        })?;
        let mut opened = Vec::with_capacity(channels.len());
        for &channel in channels {
            if channel >= npwm {
                return Err(SysfsPwmError::NoSuchChannel {
                    path: chip_dir,
                    channel,
                    npwm,
                });
            }
            let dir = chip_dir.join(format!("pwm{channel}"));
            if !dir.is_dir() {
                write_attr(&chip_dir.join("export"), &channel.to_string())?;
                if !dir.is_dir() {
                    return Err(SysfsPwmError::NotExported { path: dir });
                }
            }
            // duty_cycle first: the kernel refuses a period shorter than the duty cycle.
            let duty_cycle = dir.join("duty_cycle");
            write_checked(&duty_cycle, 0)?;
            write_checked(&dir.join("period"), period_ns)?;
            let enable = dir.join("enable");
            write_checked(&enable, 1)?;
            opened.push(Channel { duty_cycle, enable });
        }
        Ok(SysfsPwm {
            chip_dir,
            period_ns,
            channels: opened,
        })
    }

    /// The period every channel runs at, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// How many channels were opened.
    pub fn len(&self) -> usize {
        self.channels.len()
    }

    /// Whether no channel was opened.
    pub fn is_empty(&self) -> bool {
        self.channels.is_empty()
    }

    /// Sets the pulse of output `index` (the position in the `channels` given to
    /// [`SysfsPwm::open`]) to `pulse_us` µs; a pulse longer than the period is refused.
    pub fn set_pulse_us(&mut self, index: usize, pulse_us: u32) -> Result<(), SysfsPwmError> {
        let Some(channel) = self.channels.get(index) else {
            return Err(SysfsPwmError::Value {
                path: self.chip_dir.clone(),
                what: format!("output {index} of {}", self.channels.len()),
            });
        };
        let duty_ns = u64::from(pulse_us) * 1000;
        if duty_ns > self.period_ns {
            return Err(SysfsPwmError::Value {
                path: channel.duty_cycle.clone(),
                what: format!(
                    "pulse {pulse_us} µs is longer than the {} µs period",
                    self.period_ns / 1000
                ),
            });
        }
        // No read-back here: this runs every loop, and the value was checked at open.
        write_attr(&channel.duty_cycle, &duty_ns.to_string())
    }

    /// Stops every output (duty 0, disabled): what the shell calls on exit and on a panic.
    /// Tries every channel and reports the first failure.
    pub fn all_off(&mut self) -> Result<(), SysfsPwmError> {
        let mut first = Ok(());
        for channel in &self.channels {
            let r = write_attr(&channel.duty_cycle, "0").and(write_attr(&channel.enable, "0"));
            if first.is_ok() {
                first = r;
            }
        }
        first
    }
}
