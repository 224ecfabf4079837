//! The on-board log download, ArduPilot's log protocol (`AP_Logger::handle_log_message`):
//! LOG_REQUEST_LIST → LOG_ENTRYs, LOG_REQUEST_DATA → LOG_DATA chunks of 90 bytes,
//! LOG_REQUEST_END, LOG_ERASE. The files are the shell's, reached through a [`LogStore`];
//! without one the vehicle answers as one with no logs.
//!
//! One transfer at a time, served to the link that asked with what its byte budget leaves
//! after the replies, parameters and streams ([`Services::poll`]), so telemetry keeps its rates
//! while a log downloads; on an unlimited link at most [`SENDS_PER_POLL`] frames a poll.
//!
//! As ArduPilot: log ids are 1 ..= num_logs, oldest first (with the files numbered 1 ..= n
//! and none removed, the id is the file number); a request while armed is ignored and said
//! once ("Disarm for log download"), and a transfer in progress pauses while armed; a request
//! from another link while one is in progress is refused ("Log download in progress"); an
//! unknown id ends the transfer without an answer; an offset at or past the end (or a count
//! of 0) answers one LOG_DATA of count 0. Unlike ArduPilot, a new request from the link that
//! owns the transfer replaces it (ArduPilot drops it), so a GCS re-requesting a gap is
//! served at once.

use super::Services;
use mavlink::dialects::ardupilotmega::*;
use std::fmt;
use std::sync::Arc;

/// LOG_DATA's data field, bytes.
pub const CHUNK: usize = 90;
/// Log frames sent per poll at most: bounds the reads and the work of one control step.
/// At 400 Hz that is 1,600 LOG_DATA a second, 144 kB/s of log on an unlimited link (UDP).
pub const SENDS_PER_POLL: usize = 4;
/// LOG_REQUEST_LIST's `end` meaning the last log.
pub const LAST_LOG: u16 = 0xFFFF;
/// LOG_REQUEST_DATA's `count` meaning to the end of the log.
pub const TO_END: u32 = 0xFFFF_FFFF;
/// A full LOG_DATA frame: MAVLink 2 header and CRC (12), payload, signature (13). Checked
/// against the budget before the file is read, so no read is wasted on a full link.
const LOG_DATA_FRAME_MAX: usize = 12 + LOG_DATA_DATA::ENCODED_LEN + 13;

/// One log as the store lists it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogInfo {
    /// The store's number for it (what [`LogStore::read`] takes).
    pub number: u32,
    /// Bytes now (the file being written grows).
    pub size: u64,
    /// Last modified, seconds since 1970 UTC (0 if unknown).
    pub modified_utc: u32,
}

/// A failed store operation, in the store's words.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct LogStoreError(pub String);

/// The on-board logs, as the shell keeps them.
pub trait LogStore: Send + Sync + fmt::Debug {
    /// The logs, oldest first.
    fn list(&self) -> Vec<LogInfo>;
    /// Up to `buf.len()` bytes of log `number` from `offset`; 0 at or past its end.
    fn read(&self, number: u32, offset: u64, buf: &mut [u8]) -> Result<usize, LogStoreError>;
    /// Removes every log but the one being written; how many were removed.
    fn erase(&self) -> Result<usize, LogStoreError>;
}

/// What the log protocol is doing.
#[derive(Debug, Clone, Default)]
enum Activity {
    #[default]
    Idle,
    /// LOG_ENTRYs of ids `next ..= last` (0 ..= 0: the one all-zero entry of no logs) from
    /// the list as it was at the request.
    Listing {
        link: usize,
        logs: Vec<LogInfo>,
        next: u16,
        last: u16,
    },
    /// LOG_DATA of log `id` (store number `number`, `size` bytes when the transfer began)
    /// from `ofs`, `remaining` bytes more.
    Sending {
        link: usize,
        id: u16,
        number: u32,
        size: u64,
        ofs: u64,
        remaining: u64,
    },
}

impl Activity {
    fn link(&self) -> Option<usize> {
        match self {
            Activity::Idle => None,
            Activity::Listing { link, .. } | Activity::Sending { link, .. } => Some(*link),
        }
    }
}

/// The log protocol's state, held by [`Services`].
#[derive(Debug, Clone, Default)]
pub(super) struct State {
    store: Option<Arc<dyn LogStore>>,
    activity: Activity,
    /// "Disarm for log download" was said since the last request while disarmed.
    warned_armed: bool,
    counters: LogCounters,
}

/// Counters of the log download.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogCounters {
    /// LOG_DATA sent.
    pub chunks: u64,
    /// Reads the store failed (the transfer ended there).
    pub read_errors: u64,
}

impl Services {
    /// The on-board logs the log protocol lists, reads and erases.
    pub fn set_log_store(&mut self, store: Arc<dyn LogStore>) {
        self.logs.store = Some(store);
        self.logs.activity = Activity::Idle;
    }

    /// A transfer (a listing or a download) is in progress.
    pub fn log_transfer_active(&self) -> bool {
        !matches!(self.logs.activity, Activity::Idle)
    }

    /// Counters of the log download since boot.
    pub fn log_counters(&self) -> LogCounters {
        self.logs.counters
    }

    fn log_list(&self) -> Vec<LogInfo> {
        let mut logs = self.logs.store.as_ref().map_or_else(Vec::new, |s| s.list());
        // Ids are u16 and 0xFFFF means "the last": no more than that many are listed.
        logs.truncate(usize::from(LAST_LOG - 1));
        logs
    }

    /// A log request from `link`: ignored while armed (said once), refused while another
    /// link's transfer is in progress.
    pub(super) fn log_message(&mut self, link: usize, msg: &MavMessage) {
        if self.vehicle.is_armed() {
            if !self.logs.warned_armed {
                self.logs.warned_armed = true;
                self.tell(
                    link,
                    MavSeverity::MAV_SEVERITY_ERROR,
                    "Disarm for log download",
                );
            }
            return;
        }
        self.logs.warned_armed = false;
        let busy = self.logs.activity.link().is_some_and(|l| l != link);
        match msg {
            MavMessage::LOG_REQUEST_LIST(_) | MavMessage::LOG_REQUEST_DATA(_) if busy => {
                self.tell(
                    link,
                    MavSeverity::MAV_SEVERITY_INFO,
                    "Log download in progress",
                );
            }
            MavMessage::LOG_REQUEST_LIST(m) => self.log_request_list(link, m.start, m.end),
            MavMessage::LOG_REQUEST_DATA(m) => self.log_request_data(link, m),
            MavMessage::LOG_REQUEST_END(_) => self.logs.activity = Activity::Idle,
            MavMessage::LOG_ERASE(_) => self.log_erase(link),
            _ => {}
        }
    }

    fn log_request_list(&mut self, link: usize, start: u16, end: u16) {
        let logs = self.log_list();
        let num = logs.len() as u16;
        let (next, last) = if num == 0 {
            (0, 0)
        } else {
            (start.max(1), end.min(num))
        };
        // A range past the last log lists nothing (ArduPilot would count on past it).
        self.logs.activity = if next <= last {
            Activity::Listing {
                link,
                logs,
                next,
                last,
            }
        } else {
            Activity::Idle
        };
    }

    fn log_request_data(&mut self, link: usize, m: &LOG_REQUEST_DATA_DATA) {
        let size_now = match &self.logs.activity {
            // The log being sent keeps the size it had when its transfer began.
            Activity::Sending {
                id, number, size, ..
            } if *id == m.id => Some((*number, *size)),
            _ => None,
        };
        let found = size_now.or_else(|| {
            let logs = self.log_list();
            let i = usize::from(m.id).checked_sub(1)?;
            // LOG_DATA's offset is u32: nothing past 4 GiB is reachable.
            logs.get(i)
                .map(|l| (l.number, l.size.min(u64::from(u32::MAX))))
        });
        let Some((number, size)) = found else {
            // An unknown id: ArduPilot ends any transfer and answers nothing.
            self.logs.activity = Activity::Idle;
            return;
        };
        let ofs = u64::from(m.ofs);
        self.logs.activity = Activity::Sending {
            link,
            id: m.id,
            number,
            size,
            ofs,
            remaining: size.saturating_sub(ofs).min(u64::from(m.count)),
        };
    }

    fn log_erase(&mut self, link: usize) {
        self.logs.activity = Activity::Idle;
        let Some(store) = self.logs.store.clone() else {
            return;
        };
        if let Err(e) = store.erase() {
            self.tell(
                link,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Log erase failed: {e}"),
            );
        }
    }

    /// The next LOG_ENTRYs or LOG_DATAs of the transfer on link `i`, within its budget and
    /// [`SENDS_PER_POLL`]. Paused while armed, as ArduPilot's.
    pub(super) fn send_logs(&mut self, i: usize, out: &mut Vec<super::Outgoing>) {
        if self.logs.activity.link() != Some(i) || self.vehicle.is_armed() {
            return;
        }
        for _ in 0..SENDS_PER_POLL {
            if !self.links[i].fits(LOG_DATA_FRAME_MAX) {
                return;
            }
            let Some(msg) = self.next_log_message() else {
                return;
            };
            self.send(i, &(&msg).into(), out);
        }
    }

    /// The transfer's next message, its state advanced past it; None when idle.
    fn next_log_message(&mut self) -> Option<MavMessage> {
        match &mut self.logs.activity {
            Activity::Idle => None,
            Activity::Listing {
                logs, next, last, ..
            } => {
                let entry = log_entry(logs, *next, *last);
                if *next >= *last {
                    self.logs.activity = Activity::Idle;
                } else {
                    *next += 1;
                }
                Some(entry)
            }
            Activity::Sending { .. } => Some(self.next_log_data()),
        }
    }

    /// The next chunk of the log being sent. A short read (the file shrank or went) or an
    /// error is sent as what was read and ends the transfer.
    fn next_log_data(&mut self) -> MavMessage {
        let Activity::Sending {
            id,
            number,
            ofs,
            remaining,
            ..
        } = self.logs.activity
        else {
            unreachable!("called while sending");
        };
        let want = remaining.min(CHUNK as u64) as usize;
        let mut data = [0u8; CHUNK];
        let read = match &self.logs.store {
            Some(s) if want > 0 => s.read(number, ofs, &mut data[..want]),
            _ => Ok(0),
        };
        let n = read.unwrap_or_else(|_| {
            self.logs.counters.read_errors += 1;
            0
        });
        let n = n.min(want);
        data[n..].fill(0);
        self.logs.counters.chunks += 1;
        if n < CHUNK || remaining == n as u64 {
            self.logs.activity = Activity::Idle;
        } else if let Activity::Sending { ofs, remaining, .. } = &mut self.logs.activity {
            *ofs += n as u64;
            *remaining -= n as u64;
        }
        MavMessage::LOG_DATA(LOG_DATA_DATA {
            ofs: ofs as u32,
            id,
            count: n as u8,
            data,
        })
    }
}

/// LOG_ENTRY of id `id` (1-based in `logs`; 0: the all-zero entry of no logs).
fn log_entry(logs: &[LogInfo], id: u16, last: u16) -> MavMessage {
    let info = usize::from(id)
        .checked_sub(1)
        .and_then(|i| logs.get(i))
        .copied();
    MavMessage::LOG_ENTRY(LOG_ENTRY_DATA {
        time_utc: info.map_or(0, |l| l.modified_utc),
        size: info.map_or(0, |l| l.size.min(u64::from(u32::MAX)) as u32),
        id,
        num_logs: logs.len() as u16,
        last_log_num: last,
    })
}
