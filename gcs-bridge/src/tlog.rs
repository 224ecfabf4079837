//! Telemetry logs: every routed frame as a `.tlog` record (8-byte big-endian microseconds since
//! the Unix epoch, then the frame), the format pymavlink's `mavlogdump.py` reads.
//!
//! Files rotate by size, can be limited to the time a vehicle is armed (one file per flight),
//! and logging pauses while the disk is below a free-space floor.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavModeFlag, MavType};
use serde::Serialize;

use crate::framing::Frame;

/// How often the free-space floor is checked again while logging, in bytes written.
const SPACE_CHECK_BYTES: u64 = 1 << 20;
/// How long logging stays paused after the floor was hit before it looks again.
const SPACE_RETRY: Duration = Duration::from_secs(5);
/// MAV_TYPE_GCS: ground stations send heartbeats too, but never arm.
const MAV_TYPE_GCS: u8 = MavType::MAV_TYPE_GCS as u8;
/// MAV_MODE_FLAG_SAFETY_ARMED in HEARTBEAT.base_mode.
const ARMED_FLAG: u8 = MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED.bits();
// HEARTBEAT's layout: custom_mode u32, then type, autopilot, base_mode (byte offsets).
const HEARTBEAT_TYPE_AT: usize = 4;
const HEARTBEAT_BASE_MODE_AT: usize = 6;

/// Settings of the tlog writer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TlogConfig {
    /// Directory the files go to.
    pub dir: PathBuf,
    /// Start a new file once one has this many bytes.
    pub rotate_bytes: u64,
    /// Log only while a vehicle reports itself armed.
    pub while_armed: bool,
    /// Stop logging while the file system has less free space than this.
    pub min_free_bytes: u64,
}

/// What the writer has done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct TlogStats {
    /// Frames written.
    pub frames: u64,
    /// Bytes written, timestamps included.
    pub bytes: u64,
    /// Files opened.
    pub files: u64,
    /// Frames not written because the free-space floor was reached.
    pub skipped_low_space: u64,
    /// Write or open errors.
    pub errors: u64,
}

/// The tlog writer.
#[derive(Debug)]
pub struct Tlog {
    cfg: TlogConfig,
    file: Option<(BufWriter<File>, PathBuf)>,
    in_file: u64,
    since_space_check: u64,
    paused_until: Option<Instant>,
    armed: bool,
    /// Counters.
    pub stats: TlogStats,
}

impl Tlog {
    /// A writer; nothing is opened until the first frame to log.
    pub fn new(cfg: TlogConfig) -> Self {
        Tlog {
            cfg,
            file: None,
            in_file: 0,
            since_space_check: 0,
            paused_until: None,
            armed: false,
            stats: TlogStats::default(),
        }
    }

    /// The file being written, if any.
    pub fn current_file(&self) -> Option<&Path> {
        self.file.as_ref().map(|(_, p)| p.as_path())
    }

    /// Records one frame received at `unix_us`.
    #[inline(never)]
    pub fn record(&mut self, frame: &Frame<'_>, unix_us: u64, now: Instant) {
        if self.cfg.while_armed {
            self.track_armed(frame);
            if !self.armed {
                return;
            }
        }
        if let Some(until) = self.paused_until {
            if now < until {
                self.stats.skipped_low_space += 1;
                return;
            }
            self.paused_until = None;
        }
        if self.file.is_none() || self.in_file >= self.cfg.rotate_bytes {
            self.close();
            if !self.has_space(now) {
                self.stats.skipped_low_space += 1;
                return;
            }
            if let Err(e) = self.open(unix_us) {
                tracing::warn!(
                    "tlog: cannot open a file in {}: {e}",
                    self.cfg.dir.display()
                );
                self.stats.errors += 1;
                self.paused_until = Some(now + SPACE_RETRY);
                return;
            }
        } else if self.since_space_check >= SPACE_CHECK_BYTES {
            self.since_space_check = 0;
            if !self.has_space(now) {
                self.close();
                self.stats.skipped_low_space += 1;
                return;
            }
        }
        let Some((w, _)) = &mut self.file else {
            return;
        };
        let written = w
            .write_all(&unix_us.to_be_bytes())
            .and_then(|()| w.write_all(frame.bytes));
        match written {
            Ok(()) => {
                let n = 8 + frame.bytes.len() as u64;
                self.in_file += n;
                self.since_space_check += n;
                self.stats.frames += 1;
                self.stats.bytes += n;
            }
            Err(e) => {
                tracing::warn!("tlog: write failed: {e}");
                self.stats.errors += 1;
                self.close();
            }
        }
    }

    fn track_armed(&mut self, frame: &Frame<'_>) {
        let h = &frame.header;
        if h.msgid == HEARTBEAT_DATA::ID && frame.payload_byte(HEARTBEAT_TYPE_AT) != MAV_TYPE_GCS {
            let armed = frame.payload_byte(HEARTBEAT_BASE_MODE_AT) & ARMED_FLAG != 0;
            if self.armed && !armed {
                // One file per flight: the disarm closes it.
                self.close();
            }
            self.armed = armed;
        }
    }

    fn has_space(&mut self, now: Instant) -> bool {
        match free_bytes(&self.cfg.dir) {
            Some(free) if free < self.cfg.min_free_bytes => {
                tracing::warn!(
                    "tlog: {} has {free} bytes free, below the floor of {}: logging paused",
                    self.cfg.dir.display(),
                    self.cfg.min_free_bytes
                );
                self.paused_until = Some(now + SPACE_RETRY);
                false
            }
            _ => true,
        }
    }

    fn open(&mut self, unix_us: u64) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.cfg.dir)?;
        let stem = format!("gcs-bridge-{}", unix_us / 1_000_000);
        let mut n = 0;
        let (file, path) = loop {
            let path = self.cfg.dir.join(format!("{stem}-{n}.tlog"));
            // create_new: never append to or clobber an older log.
            match File::options().write(true).create_new(true).open(&path) {
                Ok(f) => break (f, path),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => n += 1,
                Err(e) => return Err(e),
            }
        };
        tracing::info!("tlog: writing {}", path.display());
        self.file = Some((BufWriter::with_capacity(64 * 1024, file), path));
        self.in_file = 0;
        self.since_space_check = 0;
        self.stats.files += 1;
        Ok(())
    }

    /// Pushes buffered records to the file and to the disk.
    pub fn flush(&mut self) {
        if let Some((w, _)) = &mut self.file
            && let Err(e) = w.flush().and_then(|()| w.get_ref().sync_data())
        {
            tracing::warn!("tlog: flush failed: {e}");
            self.stats.errors += 1;
        }
    }

    /// Flushes and closes the current file.
    pub fn close(&mut self) {
        self.flush();
        self.file = None;
    }
}

impl Drop for Tlog {
    fn drop(&mut self) {
        self.close();
    }
}

/// Free bytes for unprivileged users on the file system holding `dir` (or its nearest parent).
fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let existing = dir.ancestors().find(|p| p.exists())?;
    let path = std::ffi::CString::new(existing.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `path` is NUL-terminated and `st` is a valid out-parameter.
    if unsafe { libc::statvfs(path.as_ptr(), &mut st) } != 0 {
        return None;
    }
    Some(st.f_bavail as u64 * st.f_frsize as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::framing::{MessageTable, scan, tests::heartbeat};

    fn with_frame(bytes: &[u8], f: impl FnOnce(&Frame<'_>)) {
        let mut f = Some(f);
        scan(
            bytes,
            true,
            MessageTable::get(),
            &mut Default::default(),
            |fr| {
                if let Some(f) = f.take() {
                    f(&fr)
                }
            },
        );
    }

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gcs-bridge-tlog-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn files(dir: &Path) -> Vec<PathBuf> {
        let mut v: Vec<_> = std::fs::read_dir(dir)
            .map(|r| r.map(|e| e.unwrap().path()).collect())
            .unwrap_or_default();
        v.sort();
        v
    }

    fn config(dir: &Path) -> TlogConfig {
        TlogConfig {
            dir: dir.to_path_buf(),
            rotate_bytes: 1 << 30,
            while_armed: false,
            min_free_bytes: 0,
        }
    }

    #[test]
    fn records_are_big_endian_timestamp_then_frame_and_rotate_by_size() {
        let dir = temp_dir("rotate");
        let hb = heartbeat(1, 0);
        let mut log = Tlog::new(TlogConfig {
            rotate_bytes: 2 * (8 + hb.len() as u64),
            ..config(&dir)
        });
        let now = Instant::now();
        for i in 0..5u64 {
            with_frame(&hb, |f| log.record(f, 1_700_000_000_000_000 + i, now));
        }
        log.close();
        let fs = files(&dir);
        assert_eq!(fs.len(), 3);
        let first = std::fs::read(&fs[0]).unwrap();
        assert_eq!(first.len(), 2 * (8 + hb.len()));
        assert_eq!(&first[..8], &1_700_000_000_000_000u64.to_be_bytes());
        assert_eq!(&first[8..8 + hb.len()], &hb[..]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn while_armed_logs_only_between_arm_and_disarm() {
        let dir = temp_dir("armed");
        let mut log = Tlog::new(TlogConfig {
            while_armed: true,
            ..config(&dir)
        });
        let now = Instant::now();
        use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage, MavModeFlag};
        let armed = crate::framing::tests::frame_of(
            mavlink::MavlinkVersion::V2,
            1,
            0,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
                ..Default::default()
            }),
        );
        let disarmed = heartbeat(1, 1);
        for f in [&disarmed, &armed, &armed, &disarmed, &disarmed] {
            with_frame(f, |fr| log.record(fr, 1, now));
        }
        assert_eq!(log.stats.frames, 2);
        assert!(
            log.current_file().is_none(),
            "disarm closes the flight's file"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn free_space_floor_pauses_logging() {
        let dir = temp_dir("space");
        let mut log = Tlog::new(TlogConfig {
            min_free_bytes: u64::MAX,
            ..config(&dir)
        });
        with_frame(&heartbeat(1, 0), |f| log.record(f, 1, Instant::now()));
        assert_eq!(log.stats.frames, 0);
        assert_eq!(log.stats.skipped_low_space, 1);
        assert!(files(&dir).is_empty());
    }
}
