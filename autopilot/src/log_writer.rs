//! The on-board log's writer (docs/logs.md): the control loop hands each step's records
//! ([`LogOutput`]) to a bounded queue and never waits; a thread of its own appends them to the
//! files of the [`LogDir`].
//!
//! - **The queue** holds at most [`QUEUE_BYTES`] of records. A step whose records do not fit
//!   is dropped whole (the file keeps only whole records) and counted; where the drops were,
//!   the writer puts a DSF record (Dp: records dropped in this file so far) and a MSG saying
//!   how many, so the gap shows in the log. A step that starts or stops a file is kept up to
//!   [`QUEUE_HARD_BYTES`]; past that its records are dropped too, but a stop still closes the
//!   file and the records of a lost start go nowhere (counted) until the next start.
//! - **Files**: a start removes the oldest logs while the free space is below the floor
//!   (LOG_FILE_MB_FREE), then opens the next number; if the floor cannot be met, or a write
//!   fails, logging stops until the next start and the vehicle is told ([`LogStopped`]), so a
//!   STATUSTEXT goes out. It keeps flying.
//! - **Crash safety**: bytes are only appended, whole records at a time (one `write_all` per
//!   pass), so a file cut anywhere reads up to its last whole record; nothing earlier is ever
//!   rewritten. After a failed write the cut-off tail is trimmed back to the last whole pass.
//! - **fsync**: none per write (as ArduPilot); `fdatasync` at most once per [`SYNC_EVERY`]
//!   while bytes come, and on close. A killed process loses nothing the kernel has; a power
//!   cut loses about the last second.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use autopilot_core::flight_log::{LogOutput, LogStart, formats};
use autopilot_core::flight_loop::LogStopped;
use kestrel_dataflash::{Field, Format, HEAD, write};

use crate::log_dir::LogDir;

/// Records the queue holds at most, bytes (about 10 s of a 400 Hz log at ~100 kB/s: a disk
/// stall that long drops nothing).
pub const QUEUE_BYTES: usize = 1 << 20;

/// A step that starts or stops a file is kept up to this many bytes held (the header of a
/// new file is never dropped for an ordinary backlog).
pub const QUEUE_HARD_BYTES: usize = 2 * QUEUE_BYTES;

/// Least time between two `fdatasync`s of the file being written.
pub const SYNC_EVERY: Duration = Duration::from_secs(1);

/// What was dropped in a row, where it was.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Gap {
    records: u64,
    bytes: u64,
    /// Vehicle time of the last step dropped, µs.
    last_us: u64,
}

impl Gap {
    fn add(&mut self, other: Gap) {
        self.records += other.records;
        self.bytes += other.bytes;
        self.last_us = self.last_us.max(other.last_us);
    }
}

/// One entry of the queue.
#[derive(Debug)]
enum Item {
    /// A step's output.
    Step(LogOutput),
    /// Steps dropped here.
    Gap(Gap),
}

/// Free queue space the control side saw, for DSF's FMn/FMx/FAv.
#[derive(Debug, Clone, Copy)]
struct FreeStats {
    min: usize,
    max: usize,
    sum: u64,
    n: u64,
}

impl Default for FreeStats {
    fn default() -> FreeStats {
        FreeStats {
            min: usize::MAX,
            max: 0,
            sum: 0,
            n: 0,
        }
    }
}

impl FreeStats {
    fn saw(&mut self, free: usize) {
        self.min = self.min.min(free);
        self.max = self.max.max(free);
        self.sum += free as u64;
        self.n += 1;
    }
}

#[derive(Debug, Default)]
struct State {
    items: VecDeque<Item>,
    /// Bytes of records in `items`.
    held: usize,
    /// The control side is gone: write what is queued and end.
    closed: bool,
    /// A start was dropped: its file's records go nowhere until the next start.
    lost_start: bool,
    free: FreeStats,
    /// What the writer has to tell the vehicle.
    notice: Option<LogStopped>,
}

#[derive(Debug, Default)]
struct Shared {
    state: Mutex<State>,
    ready: Condvar,
    /// A notice waits (read without the lock, every time the loop looks for input).
    noticed: AtomicBool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Record lengths by type byte (0: not a type of this log).
#[derive(Debug, Clone)]
struct Lengths([u16; 256]);

impl Lengths {
    fn of(formats: &[Format]) -> Lengths {
        let mut len = [0u16; 256];
        for f in formats {
            len[f.id as usize] = f.record_len() as u16;
        }
        Lengths(len)
    }

    /// The whole records at the start of `bytes`.
    fn count(&self, bytes: &[u8]) -> u64 {
        let (mut pos, mut n) = (0, 0);
        while bytes.len() >= pos + 3 && bytes[pos..pos + 2] == HEAD {
            let len = self.0[bytes[pos + 2] as usize] as usize;
            if len == 0 || bytes.len() < pos + len {
                break;
            }
            pos += len;
            n += 1;
        }
        n
    }
}

/// The formats every log of the recorder declares (its header's four and its own).
fn log_formats() -> Vec<Format> {
    kestrel_dataflash::Writer::new(formats::all())
        .map(|w| w.formats().to_vec())
        .unwrap_or_default()
}

/// The control loop's end of the queue; dropping it lets the writer finish.
#[derive(Debug)]
pub struct LogTx {
    shared: Arc<Shared>,
    lengths: Lengths,
}

impl LogTx {
    /// Queues a step's output at vehicle time `now_us`; never waits (beyond the queue's lock,
    /// which the writer holds only to take everything at once).
    pub fn put(&self, now_us: u64, out: LogOutput) {
        if out.start.is_none() && out.bytes.is_empty() && !out.stop {
            return;
        }
        let len = out.bytes.len();
        let control = out.start.is_some() || out.stop;
        let mut g = self.shared.lock();
        if out.start.is_some() {
            g.lost_start = false;
        }
        let bound = if control {
            QUEUE_HARD_BYTES
        } else {
            QUEUE_BYTES
        };
        if g.lost_start || g.held + len > bound {
            self.drop_step(&mut g, now_us, out);
        } else {
            g.held += len;
            g.items.push_back(Item::Step(out));
        }
        let free = QUEUE_BYTES.saturating_sub(g.held);
        g.free.saw(free);
        drop(g);
        self.shared.ready.notify_one();
    }

    /// Counts a step that does not fit where it would have been; a stop still goes in, bare.
    fn drop_step(&self, g: &mut State, now_us: u64, out: LogOutput) {
        let gap = Gap {
            records: self.lengths.count(&out.bytes),
            bytes: out.bytes.len() as u64,
            last_us: now_us,
        };
        if out.start.is_some() {
            tracing::warn!("on-board log: the queue is full; a new log's start is lost");
            g.lost_start = true;
        }
        let n = g.items.len();
        // Gaps in a row are one; so is a gap, a bare stop and gaps after it (a flood of
        // starts and stops against a stalled disk must not grow the queue).
        let at = match g.items.back() {
            Some(Item::Gap(_)) => Some(n - 1),
            Some(Item::Step(o)) if is_bare_stop(o) && n >= 2 => Some(n - 2),
            _ => None,
        };
        match at.and_then(|i| g.items.get_mut(i)) {
            Some(Item::Gap(last)) => return last.add(gap),
            _ => g.items.push_back(Item::Gap(gap)),
        }
        if out.stop || out.start.is_some() {
            // Whatever file is open ends here: what follows is not its.
            let bare = LogOutput {
                start: None,
                bytes: Vec::new(),
                stop: true,
            };
            g.items.push_back(Item::Step(bare));
        }
    }

    /// What the writer has to tell the vehicle (logging stopped), once.
    pub fn take_notice(&self) -> Option<LogStopped> {
        // A load first: the loop asks many times a step, the writer rarely has anything.
        if !self.shared.noticed.load(Ordering::Relaxed)
            || !self.shared.noticed.swap(false, Ordering::Acquire)
        {
            return None;
        }
        self.shared.lock().notice.take()
    }
}

impl Drop for LogTx {
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.ready.notify_one();
    }
}

/// The file being written.
struct Open {
    number: u32,
    file: File,
    /// Bytes in it (all whole records).
    len: u64,
    /// Passes written, DSF's Blk.
    blocks: u64,
    /// Records dropped in it so far, DSF's Dp.
    dropped: u64,
    unsynced: bool,
    synced_at: Instant,
}

/// Free bytes where the logs are ([`LogDir::free_bytes`]; a test gives a small disk).
type FreeBytes = Box<dyn Fn(&LogDir) -> io::Result<u64> + Send>;

/// The writer thread's state.
struct FileWriter {
    dir: Arc<LogDir>,
    free_bytes: FreeBytes,
    shared: Arc<Shared>,
    open: Option<Open>,
    /// Bytes for the open file, written at the end of a pass.
    buf: Vec<u8>,
    /// Drops not yet reported (they happened while no file was open).
    pending: Option<Gap>,
}

/// Starts the writer thread over `dir`: the control loop's end of its queue, and the thread,
/// which returns once the [`LogTx`] is dropped and everything queued is written and closed.
pub fn start(dir: Arc<LogDir>) -> io::Result<(LogTx, std::thread::JoinHandle<()>)> {
    let (tx, mut w) = channel(dir, Box::new(LogDir::free_bytes));
    let thread = std::thread::Builder::new()
        .name("log-writer".into())
        .spawn(move || w.run())?;
    Ok((tx, thread))
}

/// The queue's two ends.
fn channel(dir: Arc<LogDir>, free_bytes: FreeBytes) -> (LogTx, FileWriter) {
    let shared = Arc::new(Shared::default());
    let w = FileWriter {
        dir,
        free_bytes,
        shared: shared.clone(),
        open: None,
        buf: Vec::new(),
        pending: None,
    };
    let tx = LogTx {
        shared,
        lengths: Lengths::of(&log_formats()),
    };
    (tx, w)
}

impl FileWriter {
    fn run(&mut self) {
        while self.pass() {}
        self.close();
    }

    /// Waits for steps, writes all that wait; false once the control side is gone and
    /// everything is written.
    fn pass(&mut self) -> bool {
        let (items, free, closed) = {
            let mut g = self.shared.lock();
            while g.items.is_empty() && !g.closed {
                g = self.shared.ready.wait(g).unwrap_or_else(|e| e.into_inner());
            }
            g.held = 0;
            let free = std::mem::take(&mut g.free);
            (std::mem::take(&mut g.items), free, g.closed)
        };
        for item in items {
            match item {
                Item::Step(out) => self.step(out),
                Item::Gap(gap) => self.gap(gap, free),
            }
        }
        self.write_buf();
        self.sync_if_due();
        !(closed && self.shared.lock().items.is_empty())
    }

    fn step(&mut self, out: LogOutput) {
        if let Some(start) = out.start {
            self.close();
            self.open(start);
            if let Some(gap) = self.pending.take() {
                // After the new file's header: the DSF and MSG need their FMTs first.
                self.buf.extend_from_slice(&out.bytes);
                self.gap(gap, FreeStats::default());
                return self.stop_if(out.stop);
            }
        }
        if self.open.is_some() {
            self.buf.extend_from_slice(&out.bytes);
        }
        self.stop_if(out.stop);
    }

    fn stop_if(&mut self, stop: bool) {
        if stop {
            self.close();
        }
    }

    /// Records a gap in the open file (DSF and MSG), or keeps it for the next one.
    fn gap(&mut self, gap: Gap, free: FreeStats) {
        let Some(open) = &mut self.open else {
            self.pending.get_or_insert_with(Gap::default).add(gap);
            return;
        };
        open.dropped += gap.records;
        tracing::warn!(
            "on-board log {}: {} records ({} bytes) dropped, the disk was too slow",
            open.number,
            gap.records,
            gap.bytes
        );
        let t = Field::U(gap.last_us);
        let avg = free.sum.checked_div(free.n).unwrap_or(0);
        let fields = [
            t,
            Field::U(open.dropped),
            Field::U(open.blocks),
            Field::U(open.len + self.buf.len() as u64),
            Field::U(if free.n > 0 { free.min as u64 } else { 0 }),
            Field::U(free.max as u64),
            Field::U(avg),
        ];
        let text = dropped_text(gap.records);
        let ok = write::record(&mut self.buf, &formats::DSF, &fields)
            .and_then(|()| write::record(&mut self.buf, &formats::MSG, &[t, Field::S(&text)]));
        if let Err(e) = ok {
            tracing::error!("on-board log: {e}");
        }
    }

    /// A start: the floor kept by removing the oldest logs, then the next file.
    fn open(&mut self, start: LogStart) {
        match self.make_room(start.free_floor_bytes) {
            Ok(true) => {}
            Ok(false) => return self.stopped(LogStopped::OutOfSpace, "below LOG_FILE_MB_FREE"),
            Err(e) => return self.failed(&e),
        }
        match self.dir.create_next(start.max_files) {
            Ok((number, file)) => {
                tracing::info!("on-board log {}", self.dir.file_path(number).display());
                self.open = Some(Open {
                    number,
                    file,
                    len: 0,
                    blocks: 0,
                    dropped: 0,
                    unsynced: false,
                    synced_at: Instant::now(),
                });
            }
            Err(e) => self.failed(&e),
        }
    }

    /// Removes the oldest logs while less than `floor` bytes are free; false if that is not
    /// enough. A file system that cannot say is taken to have room (as ArduPilot does).
    fn make_room(&self, floor: u64) -> io::Result<bool> {
        loop {
            let free = match (self.free_bytes)(&self.dir) {
                Ok(f) => f,
                Err(e) => {
                    tracing::warn!("on-board log: free space unknown ({e}); logging anyway");
                    return Ok(true);
                }
            };
            if free >= floor {
                return Ok(true);
            }
            match self.dir.remove_oldest()? {
                Some(n) => tracing::info!("Removing log {n} for minimum-space requirements"),
                None => return Ok(false),
            }
        }
    }

    /// One `write_all` of the pass's bytes; a failure stops logging (the cut-off tail is
    /// trimmed back to the whole records before it).
    fn write_buf(&mut self) {
        let Some(open) = &mut self.open else {
            self.buf.clear();
            return;
        };
        if self.buf.is_empty() {
            return;
        }
        let r = open.file.write_all(&self.buf);
        let n = self.buf.len() as u64;
        self.buf.clear();
        match r {
            Ok(()) => {
                open.len += n;
                open.blocks += 1;
                open.unsynced = true;
            }
            Err(e) => {
                // Whole records only: the part of this pass that got in goes.
                let _ = open.file.set_len(open.len);
                tracing::error!("on-board log {}: {e}", open.number);
                self.failed(&e);
            }
        }
    }

    fn sync_if_due(&mut self) {
        if let Some(open) = &mut self.open
            && open.unsynced
            && open.synced_at.elapsed() >= SYNC_EVERY
        {
            if let Err(e) = open.file.sync_data() {
                tracing::warn!("on-board log: fdatasync: {e}");
            }
            open.unsynced = false;
            open.synced_at = Instant::now();
        }
    }

    /// Writes what is buffered and closes the open file.
    fn close(&mut self) {
        self.write_buf();
        if let Some(open) = self.open.take() {
            if let Err(e) = open.file.sync_all() {
                tracing::warn!("on-board log {}: fsync: {e}", open.number);
            }
            self.dir.finished();
            tracing::info!("on-board log {} closed, {} bytes", open.number, open.len);
        }
    }

    fn failed(&mut self, e: &io::Error) {
        let why = match e.raw_os_error() {
            Some(libc::ENOSPC | libc::EDQUOT | libc::EFBIG) => LogStopped::OutOfSpace,
            _ => LogStopped::Failed,
        };
        self.stopped(why, &e.to_string());
    }

    /// Logging stops until the next start; the vehicle is told.
    fn stopped(&mut self, why: LogStopped, detail: &str) {
        tracing::error!("on-board log stopped: {why:?} ({detail})");
        self.open = None;
        self.dir.finished();
        self.shared.lock().notice = Some(why);
        self.shared.noticed.store(true, Ordering::Release);
    }
}

/// A stop with no records: what a dropped start or stop leaves in the queue.
fn is_bare_stop(o: &LogOutput) -> bool {
    o.start.is_none() && o.bytes.is_empty() && o.stop
}

/// The MSG that marks a gap.
fn dropped_text(records: u64) -> String {
    format!("Logging: {records} records dropped (write too slow)")
}

#[cfg(test)]
mod tests {
    use super::*;
    use kestrel_dataflash::{Reader, Record, Writer};

    fn dir() -> (tempfile::TempDir, Arc<LogDir>) {
        let t = tempfile::tempdir().unwrap();
        let d = Arc::new(LogDir::open(&t.path().join("logs")).unwrap());
        (t, d)
    }

    const START: LogStart = LogStart {
        max_files: 10,
        free_floor_bytes: 0,
    };

    /// A step of `n` MSG records "step K record I" at K ms.
    fn step(k: u64, n: usize) -> Vec<u8> {
        let mut out = Vec::new();
        for i in 0..n {
            let text = format!("step {k} record {i}");
            let fields = [Field::U(k * 1000), Field::S(&text)];
            write::record(&mut out, &formats::MSG, &fields).unwrap();
        }
        out
    }

    /// A new file's output: the header, then step 0's records.
    fn start_step(start: LogStart) -> LogOutput {
        let mut bytes = Vec::new();
        Writer::new(formats::all()).unwrap().header(0, &mut bytes);
        bytes.extend(step(0, 1));
        LogOutput {
            start: Some(start),
            bytes,
            stop: false,
        }
    }

    fn records(bytes: Vec<u8>) -> LogOutput {
        LogOutput {
            start: None,
            bytes,
            stop: false,
        }
    }

    fn stop() -> LogOutput {
        LogOutput {
            start: None,
            bytes: Vec::new(),
            stop: true,
        }
    }

    fn read(d: &LogDir, number: u32) -> (Vec<u8>, Vec<Record>) {
        let bytes = std::fs::read(d.file_path(number)).unwrap();
        let mut r = Reader::new(&bytes);
        let recs: Vec<Record> = r.by_ref().collect();
        assert_eq!((r.skipped(), r.cut_off()), (0, false), "a clean file");
        (bytes.clone(), recs)
    }

    fn texts(recs: &[Record]) -> Vec<String> {
        recs.iter()
            .filter(|r| r.name() == "MSG")
            .map(|r| r.get("Message").unwrap().as_str().unwrap().to_owned())
            .collect()
    }

    /// The messages of steps `ks`, 3 records each, as [`step`] writes them.
    fn expected(ks: impl Iterator<Item = u64>) -> Vec<String> {
        ks.flat_map(|k| (0..3).map(move |i| format!("step {k} record {i}")))
            .collect()
    }

    #[test]
    fn steps_are_written_in_order_and_the_file_closed_on_stop() {
        let (_t, d) = dir();
        let (tx, thread) = start(d.clone()).unwrap();
        tx.put(0, start_step(START));
        for k in 1..=200 {
            tx.put(k * 1000, records(step(k, 3)));
        }
        tx.put(201_000, stop());
        // After a stop nothing is written until the next start.
        tx.put(202_000, records(step(202, 3)));
        tx.put(203_000, start_step(START));
        tx.put(204_000, records(step(204, 3)));
        drop(tx);
        thread.join().unwrap();
        let (_, recs) = read(&d, 1);
        let mut want = vec!["step 0 record 0".to_owned()];
        want.extend(expected(1..=200));
        assert_eq!(texts(&recs), want);
        assert_eq!(recs[0].name(), "FMT");
        // The second file has its own header; shutdown closed it.
        let (_, recs) = read(&d, 2);
        assert_eq!(&texts(&recs)[1..], expected(204..=204));
        assert_eq!((d.last_number(), d.writing()), (2, None));
    }

    #[test]
    fn a_full_queue_drops_whole_steps_and_the_log_marks_the_gap() {
        let (_t, d) = dir();
        let (tx, mut w) = channel(d.clone(), Box::new(LogDir::free_bytes));
        tx.put(0, start_step(START));
        // 100 records a step (7.5 kB): the queue takes about 140 steps while the disk stalls.
        let per = step(0, 100).len();
        let fit = (QUEUE_BYTES - start_step(START).bytes.len()) / per;
        for k in 1..=200 {
            tx.put(k * 1000, records(step(k, 100)));
        }
        w.pass();
        // Writing resumed: the next steps go in after the gap's DSF and MSG.
        for k in 201..=203 {
            tx.put(k * 1000, records(step(k, 100)));
        }
        tx.put(204_000, stop());
        drop(tx);
        w.run();
        let (_, recs) = read(&d, 1);
        let steps: Vec<u64> = recs
            .iter()
            .filter(|r| r.name() == "MSG")
            .map(|r| r.f64("TimeUS").unwrap() as u64 / 1000)
            .collect();
        let dropped = 200 - fit as u64;
        let gap_at = steps.iter().position(|k| *k == 200).expect("the gap's MSG");
        assert!(steps[..gap_at].iter().all(|k| *k <= fit as u64));
        assert_eq!(steps[..gap_at].len(), 1 + fit * 100, "whole steps kept");
        assert_eq!(steps[gap_at + 1], 201, "{:?}", &steps[gap_at..gap_at + 2]);
        let said = &texts(&recs)[gap_at];
        assert_eq!(*said, dropped_text(dropped * 100));
        let dsf: Vec<&Record> = recs.iter().filter(|r| r.name() == "DSF").collect();
        assert_eq!(dsf.len(), 1);
        assert_eq!(dsf[0].f64("Dp"), Some((dropped * 100) as f64));
        assert_eq!(
            dsf[0].f64("TimeUS"),
            Some(200_000.0),
            "at the last step dropped"
        );
        assert!(
            dsf[0].f64("FMn").unwrap() < per as f64,
            "the queue was full"
        );
        assert_eq!(d.writing(), None);
    }

    #[test]
    fn a_start_or_stop_is_kept_past_the_bound_and_a_lost_start_drops_its_file() {
        let (_t, d) = dir();
        let (tx, mut w) = channel(d.clone(), Box::new(LogDir::free_bytes));
        let start = || {
            start_step(LogStart {
                max_files: 500,
                free_floor_bytes: 0,
            })
        };
        tx.put(0, start());
        for k in 1..=200 {
            tx.put(k * 1000, records(step(k, 100)));
        }
        // The queue is full: a stop and a new file's start still get in, not a plain step.
        tx.put(
            201_000,
            LogOutput {
                stop: true,
                ..records(step(201, 3))
            },
        );
        tx.put(202_000, start());
        tx.put(203_000, records(step(203, 3)));
        // Past the hard bound a start is lost: its records go nowhere, not into file 2.
        let len = start().bytes.len();
        while tx.shared.lock().held + 2 * len <= QUEUE_HARD_BYTES {
            tx.put(204_000, start());
        }
        let mut big = start();
        big.bytes.extend(step(205, 2000));
        let lost = tx.lengths.count(&big.bytes) + 3;
        tx.put(205_000, big);
        tx.put(206_000, records(step(206, 3)));
        tx.put(207_000, start());
        w.pass();
        tx.put(208_000, records(step(208, 3)));
        drop(tx);
        w.run();
        let (_, one) = read(&d, 1);
        assert_eq!(texts(&one).last().unwrap(), "step 201 record 2");
        let (_, two) = read(&d, 2);
        // Step 203 did not fit: the gap is marked in the file it was dropped from.
        assert_eq!(texts(&two)[1], dropped_text(3));
        // The lost start's records and those after it: counted in the file open then (the
        // last 204), written nowhere; the next start (207) logs again.
        let last = d.last_number();
        let before = texts(&read(&d, last - 1).1);
        assert_eq!(before.last().unwrap(), &dropped_text(lost));
        let t = texts(&read(&d, last).1);
        assert_eq!(&t[1..], expected(208..=208));
        let all: Vec<String> = (1..=last).flat_map(|n| texts(&read(&d, n).1)).collect();
        assert!(
            !all.iter()
                .any(|s| s.starts_with("step 205") || s.starts_with("step 206"))
        );
    }

    /// A disk of `capacity` bytes holding only the logs.
    fn small_disk(capacity: u64) -> FreeBytes {
        Box::new(move |d: &LogDir| {
            let used: u64 = d.list().iter().map(|l| l.size).sum();
            Ok(capacity.saturating_sub(used))
        })
    }

    #[test]
    fn the_floor_removes_the_oldest_logs_first_then_refuses_and_says_so() {
        let (_t, d) = dir();
        for n in 1..=4 {
            let (_, mut f) = d.create_next(4).unwrap();
            f.write_all(&vec![0; 3000]).unwrap();
            d.finished();
            assert_eq!(d.last_number(), n);
        }
        // Log 4 is the newest: the cycle's next (1) replaces the oldest, as ArduPilot does.
        let (tx, mut w) = channel(d.clone(), small_disk(14_000));
        let floor = |b| LogStart {
            max_files: 4,
            free_floor_bytes: b,
        };
        // 2000 free; 7000 wanted: logs 1 and 2 go (8000 free), 3 and 4 stay.
        tx.put(0, start_step(floor(7000)));
        tx.put(1000, stop());
        w.pass();
        let numbers: Vec<u32> = d.list().iter().map(|l| l.number).collect();
        assert_eq!(numbers, [1, 3, 4]);
        assert!(d.list()[0].size > 0, "log 1 is the new one");
        assert_eq!(tx.take_notice(), None);
        // More than the whole disk: every other log goes, then logging is refused.
        tx.put(2000, start_step(floor(20_000)));
        tx.put(3000, records(step(3, 3)));
        w.pass();
        assert_eq!(tx.take_notice(), Some(LogStopped::OutOfSpace));
        assert_eq!(tx.take_notice(), None, "told once");
        assert!(d.list().is_empty(), "{:?}", d.list());
        assert_eq!(d.writing(), None);
    }

    /// A small deterministic generator (xorshift64*) for the cut offsets.
    fn offsets(seed: u64, n: usize, below: usize) -> Vec<usize> {
        let mut x = seed;
        (0..n)
            .map(|_| {
                x ^= x >> 12;
                x ^= x << 25;
                x ^= x >> 27;
                (x.wrapping_mul(0x2545_f491_4f6c_dd1d) % below as u64) as usize
            })
            .collect()
    }

    #[test]
    fn a_log_cut_anywhere_reads_up_to_its_last_whole_record() {
        let (_t, d) = dir();
        let (tx, mut w) = channel(d.clone(), Box::new(LogDir::free_bytes));
        tx.put(0, start_step(START));
        for k in 1..=300 {
            tx.put(k * 1000, records(step(k, 1 + (k % 7) as usize)));
            if k % 50 == 0 {
                // A full queue now and then: DSF and MSG records among the rest.
                for j in 0..20 {
                    tx.put(k * 1000 + j, records(step(k, 2000)));
                }
                w.pass();
            }
        }
        drop(tx);
        w.run();
        let (bytes, all) = read(&d, 1);
        assert!(all.iter().any(|r| r.name() == "DSF"));
        let end = |r: &Record| r.offset + r.format.len;
        for cut in offsets(0x5eed_1234, 400, bytes.len() + 1) {
            let mut r = Reader::new(&bytes[..cut]);
            let got: Vec<Record> = r.by_ref().collect();
            let whole: Vec<&Record> = all.iter().filter(|x| end(x) <= cut).collect();
            assert_eq!(got.len(), whole.len(), "cut at {cut}");
            assert!(got.iter().zip(&whole).all(|(a, b)| a == *b), "cut at {cut}");
            assert_eq!(
                r.position(),
                whole.last().map_or(0, |x| end(x)),
                "cut at {cut}"
            );
            assert_eq!(r.skipped(), 0, "cut at {cut}");
        }
    }
}
