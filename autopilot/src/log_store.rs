//! The core's [`LogStore`] over the shell's [`LogDir`]: the log download lists, reads and
//! erases the files the writer thread fills. A read is a `pread` of page-cached data, cheap
//! enough for the control loop's thread (90 bytes a call).

use std::sync::Arc;

use autopilot_core::mav::logs::{LogInfo, LogStore, LogStoreError};

use crate::log_dir::{LogDir, LogFile};

/// The log directory as the core sees it.
#[derive(Debug, Clone)]
pub struct DirStore(pub Arc<LogDir>);

/// `logs` (by number) oldest first: the numbers above the newest, `last`, were written in the
/// previous round of the numbering, so they come first.
fn oldest_first(mut logs: Vec<LogFile>, last: u32) -> Vec<LogFile> {
    logs.sort_by_key(|l| (l.number <= last, l.number));
    logs
}

impl LogStore for DirStore {
    fn list(&self) -> Vec<LogInfo> {
        oldest_first(self.0.list(), self.0.last_number())
            .into_iter()
            .map(|l| LogInfo {
                number: l.number,
                size: l.size,
                modified_utc: l.modified_utc,
            })
            .collect()
    }

    fn read(&self, number: u32, offset: u64, buf: &mut [u8]) -> Result<usize, LogStoreError> {
        self.0
            .read_at(number, offset, buf)
            .map_err(|e| LogStoreError(format!("log {number}: {e}")))
    }

    fn erase(&self) -> Result<usize, LogStoreError> {
        let removed = self
            .0
            .erase_all()
            .map_err(|e| LogStoreError(e.to_string()))?;
        tracing::info!(
            "log erase: {removed} logs removed from {}",
            self.0.path().display()
        );
        Ok(removed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logs_are_listed_oldest_first_across_the_numbering_round() {
        let t = tempfile::tempdir().unwrap();
        let dir = Arc::new(LogDir::open(t.path()).unwrap());
        for n in [1, 2, 3] {
            std::fs::write(dir.file_path(n), vec![n as u8; n as usize]).unwrap();
        }
        std::fs::write(t.path().join(crate::log_dir::LASTLOG), "1\r\n").unwrap();
        let store = DirStore(dir);
        let order: Vec<_> = store.list().iter().map(|l| (l.number, l.size)).collect();
        assert_eq!(order, [(2, 2), (3, 3), (1, 1)], "1 is the newest");
        let mut buf = [0u8; 4];
        assert_eq!(store.read(3, 1, &mut buf), Ok(2));
        assert!(store.read(9, 0, &mut buf).is_err());
        assert_eq!(store.erase(), Ok(3));
        assert!(store.list().is_empty());
    }
}
