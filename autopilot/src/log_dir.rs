//! The on-board log directory, as ArduPilot's AP_Logger_File keeps it: files `00000001.BIN`,
//! `00000002.BIN`, … numbered 1 ..= `max_files` and then from 1 again (a new log replaces the
//! oldest number), `LASTLOG.TXT` holding the number of the newest. The writer thread creates
//! and fills the files; the MAVLink log download lists, reads and erases them. Both hold one
//! `LogDir` (shared): it knows which file is being written, so an erase keeps that one.

use std::fs::{self, File, OpenOptions};
use std::io;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::UNIX_EPOCH;

use kestrel_mavlink::file::write_atomic;

/// The file holding the newest log's number.
pub const LASTLOG: &str = "LASTLOG.TXT";

/// One log file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogFile {
    /// Its number (the MAVLink log id).
    pub number: u32,
    /// Bytes.
    pub size: u64,
    /// Last modified, seconds since 1970 UTC (0 if unknown).
    pub modified_utc: u32,
}

/// A log directory.
#[derive(Debug)]
pub struct LogDir {
    path: PathBuf,
    /// The number of the file being written, if one is.
    writing: Mutex<Option<u32>>,
}

/// A file name's number: exactly eight digits then `.BIN`.
fn number_of(name: &str) -> Option<u32> {
    let digits = name.strip_suffix(".BIN")?;
    (digits.len() == 8 && digits.bytes().all(|b| b.is_ascii_digit()))
        .then(|| digits.parse().ok())
        .flatten()
}

impl LogDir {
    /// The directory at `path`, created if it is not there.
    pub fn open(path: &Path) -> io::Result<LogDir> {
        fs::create_dir_all(path)?;
        Ok(LogDir {
            path: path.to_path_buf(),
            writing: Mutex::new(None),
        })
    }

    /// Where it is.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The path of log `number`.
    pub fn file_path(&self, number: u32) -> PathBuf {
        self.path.join(format!("{number:08}.BIN"))
    }

    /// The logs there, by number. Names that are not `NNNNNNNN.BIN` are not logs.
    pub fn list(&self) -> Vec<LogFile> {
        let Ok(entries) = fs::read_dir(&self.path) else {
            return Vec::new();
        };
        let mut logs: Vec<LogFile> = entries
            .filter_map(Result::ok)
            .filter_map(|e| {
                let number = number_of(e.file_name().to_str()?)?;
                let meta = e.metadata().ok().filter(|m| m.is_file())?;
                let modified_utc = meta
                    .modified()
                    .ok()
                    .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                    .map_or(0, |d| d.as_secs().min(u32::MAX as u64) as u32);
                Some(LogFile {
                    number,
                    size: meta.len(),
                    modified_utc,
                })
            })
            .collect();
        logs.sort_by_key(|l| l.number);
        logs
    }

    /// The newest log's number: LASTLOG.TXT's if it holds one, else the highest there
    /// (0: none yet).
    pub fn last_number(&self) -> u32 {
        fs::read_to_string(self.path.join(LASTLOG))
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or_else(|| self.list().last().map_or(0, |l| l.number))
    }

    /// Starts the next log: number last + 1, or 1 past `max_files`; a file of that number is
    /// replaced. LASTLOG.TXT is written (crash-safe) before the file is created, so a cut-off
    /// start never reuses a number. The new file becomes the one being written.
    pub fn create_next(&self, max_files: u32) -> io::Result<(u32, File)> {
        let last = self.last_number();
        let number = if last >= max_files.max(1) {
            1
        } else {
            last + 1
        };
        write_atomic(
            &self.path.join(LASTLOG),
            format!("{number}\r\n").as_bytes(),
            None,
        )?;
        let file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(true)
            .open(self.file_path(number))?;
        *self.writing.lock().unwrap_or_else(|e| e.into_inner()) = Some(number);
        Ok((number, file))
    }

    /// The file being written is closed.
    pub fn finished(&self) {
        *self.writing.lock().unwrap_or_else(|e| e.into_inner()) = None;
    }

    /// The number of the file being written.
    pub fn writing(&self) -> Option<u32> {
        *self.writing.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Up to `buf.len()` bytes of log `number` from `offset` (0 at or past its end).
    pub fn read_at(&self, number: u32, offset: u64, buf: &mut [u8]) -> io::Result<usize> {
        let file = File::open(self.file_path(number))?;
        let mut n = 0;
        while n < buf.len() {
            match file.read_at(&mut buf[n..], offset + n as u64) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(n)
    }

    /// Removes every log but the one being written; LASTLOG.TXT too when none is. Returns
    /// how many were removed.
    pub fn erase_all(&self) -> io::Result<usize> {
        let writing = self.writing();
        let mut removed = 0;
        for log in self.list() {
            if Some(log.number) != writing {
                fs::remove_file(self.file_path(log.number))?;
                removed += 1;
            }
        }
        if writing.is_none() {
            match fs::remove_file(self.path.join(LASTLOG)) {
                Err(e) if e.kind() != io::ErrorKind::NotFound => return Err(e),
                _ => {}
            }
        }
        Ok(removed)
    }

    /// Removes the oldest log (the one after the newest in the numbering's cycle), never the
    /// one being written; its number, or None when there is no other.
    pub fn remove_oldest(&self) -> io::Result<Option<u32>> {
        let last = self.last_number();
        let writing = self.writing();
        let logs: Vec<u32> = self
            .list()
            .into_iter()
            .map(|l| l.number)
            .filter(|n| Some(*n) != writing)
            .collect();
        // Numbers above the newest are older than those at or below it.
        let oldest = logs
            .iter()
            .copied()
            .find(|n| *n > last)
            .or_else(|| logs.first().copied());
        if let Some(n) = oldest {
            fs::remove_file(self.file_path(n))?;
        }
        Ok(oldest)
    }

    /// Bytes free to an unprivileged writer on the directory's file system.
    pub fn free_bytes(&self) -> io::Result<u64> {
        let c = std::ffi::CString::new(self.path.as_os_str().as_encoded_bytes())
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "NUL in the log path"))?;
        // SAFETY: a valid C string and a zeroed statvfs for the call to fill.
        let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
        if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(s.f_bavail as u64 * s.f_frsize as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn dir() -> (tempfile::TempDir, LogDir) {
        let t = tempfile::tempdir().unwrap();
        let d = LogDir::open(&t.path().join("logs")).unwrap();
        (t, d)
    }

    #[test]
    fn logs_are_numbered_from_one_with_lastlog_and_cycle_past_max_files() {
        let (_t, d) = dir();
        for expect in [1, 2, 3] {
            let (n, mut f) = d.create_next(3).unwrap();
            assert_eq!(n, expect);
            f.write_all(&vec![0; n as usize * 10]).unwrap();
            d.finished();
        }
        assert_eq!(
            fs::read_to_string(d.path().join(LASTLOG)).unwrap().trim(),
            "3"
        );
        let sizes: Vec<_> = d.list().iter().map(|l| (l.number, l.size)).collect();
        assert_eq!(sizes, [(1, 10), (2, 20), (3, 30)]);
        // Past the cap: number 1 again, replacing the oldest.
        let (n, _f) = d.create_next(3).unwrap();
        assert_eq!((n, d.list()[0].size), (1, 0));
        assert_eq!(d.writing(), Some(1));
        // The oldest now is 2 (after the newest, 1, in the cycle).
        assert_eq!(d.remove_oldest().unwrap(), Some(2));
    }

    #[test]
    fn other_names_are_not_logs_and_erase_keeps_the_file_being_written() {
        let (_t, d) = dir();
        for name in ["notes.txt", "1.BIN", "0000000A.BIN", "00000007.bin"] {
            fs::write(d.path().join(name), b"x").unwrap();
        }
        fs::write(d.file_path(7), b"seven").unwrap();
        assert_eq!(d.last_number(), 7);
        let (n, _f) = d.create_next(500).unwrap();
        assert_eq!(n, 8);
        assert_eq!(d.list().len(), 2);
        assert_eq!(d.erase_all().unwrap(), 1);
        assert_eq!(d.list().iter().map(|l| l.number).collect::<Vec<_>>(), [8]);
        d.finished();
        assert_eq!(d.erase_all().unwrap(), 1);
        assert!(d.list().is_empty() && !d.path().join(LASTLOG).exists());
        assert!(d.path().join("notes.txt").exists());
    }

    #[test]
    fn read_at_gives_the_bytes_from_any_offset() {
        let (_t, d) = dir();
        let bytes: Vec<u8> = (0..=255).collect();
        fs::write(d.file_path(1), &bytes).unwrap();
        let mut buf = [0u8; 90];
        assert_eq!(d.read_at(1, 200, &mut buf).unwrap(), 56);
        assert_eq!(&buf[..56], &bytes[200..]);
        assert_eq!(d.read_at(1, 300, &mut buf).unwrap(), 0);
        assert!(d.read_at(2, 0, &mut buf).is_err());
        assert!(d.free_bytes().unwrap() > 0);
    }
}
