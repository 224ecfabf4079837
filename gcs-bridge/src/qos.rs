//! The outgoing queue of a stream link (serial, TCP): whole frames only, priority classes, a byte
//! budget for telemetry radios, and a bound that sheds the lowest class first.
//!
//! mavlink-router drops frames on EAGAIN and cuts partial UART writes; here a frame is either
//! queued whole, sent whole, or dropped whole and counted.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;

use crate::framing::MAX_FRAME_LEN;
use crate::routing::Address;

/// Priority class of a message; lower sorts first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Class {
    /// HEARTBEAT and COMMAND_*: what keeps a link alive and a vehicle controllable.
    Control = 0,
    /// PARAM_*, MISSION_*, STATUSTEXT: request/response protocols a GCS retries slowly.
    Protocol = 1,
    /// Everything else: periodic streams, where a newer sample replaces a lost one.
    Stream = 2,
}

const CLASSES: usize = 3;
const BY_INDEX: [Class; CLASSES] = [Class::Control, Class::Protocol, Class::Stream];

impl Class {
    /// The class of a message id.
    // MISSION_ITEM and MISSION_REQUEST are deprecated for their _INT forms; GCSs still send
    // them.
    #[allow(deprecated)]
    pub fn of(msgid: u32) -> Class {
        match msgid {
            HEARTBEAT_DATA::ID
            | COMMAND_INT_DATA::ID
            | COMMAND_LONG_DATA::ID
            | COMMAND_ACK_DATA::ID
            | COMMAND_CANCEL_DATA::ID => Class::Control,
            PARAM_REQUEST_READ_DATA::ID
            | PARAM_REQUEST_LIST_DATA::ID
            | PARAM_VALUE_DATA::ID
            | PARAM_SET_DATA::ID
            | PARAM_MAP_RC_DATA::ID
            | PARAM_EXT_REQUEST_READ_DATA::ID
            | PARAM_EXT_REQUEST_LIST_DATA::ID
            | PARAM_EXT_VALUE_DATA::ID
            | PARAM_EXT_SET_DATA::ID
            | PARAM_EXT_ACK_DATA::ID => Class::Protocol,
            MISSION_REQUEST_PARTIAL_LIST_DATA::ID
            | MISSION_WRITE_PARTIAL_LIST_DATA::ID
            | MISSION_ITEM_DATA::ID
            | MISSION_REQUEST_DATA::ID
            | MISSION_SET_CURRENT_DATA::ID
            | MISSION_CURRENT_DATA::ID
            | MISSION_REQUEST_LIST_DATA::ID
            | MISSION_COUNT_DATA::ID
            | MISSION_CLEAR_ALL_DATA::ID
            | MISSION_ITEM_REACHED_DATA::ID
            | MISSION_ACK_DATA::ID
            | MISSION_REQUEST_INT_DATA::ID
            | MISSION_ITEM_INT_DATA::ID => Class::Protocol,
            STATUSTEXT_DATA::ID => Class::Protocol,
            _ => Class::Stream,
        }
    }
}

/// Frames dropped by a queue, per class, because it was full.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct QueueDrops {
    /// Control frames dropped.
    pub control: u64,
    /// Protocol frames dropped.
    pub protocol: u64,
    /// Stream frames dropped.
    pub stream: u64,
}

impl QueueDrops {
    /// Counts one dropped frame of `class`.
    pub fn count(&mut self, class: Class) {
        match class {
            Class::Control => self.control += 1,
            Class::Protocol => self.protocol += 1,
            Class::Stream => self.stream += 1,
        }
    }

    /// All drops.
    pub fn total(&self) -> u64 {
        self.control + self.protocol + self.stream
    }
}

/// What the writer should do next.
#[derive(Debug, PartialEq, Eq)]
pub enum Pop {
    /// Send this frame now.
    Frame(Box<[u8]>),
    /// The budget allows the next frame at this instant.
    WaitUntil(Instant),
    /// Nothing queued.
    Empty,
}

/// A token bucket in bytes per second.
#[derive(Debug)]
struct Budget {
    rate: f64,
    scale: f64,
    tokens: f64,
    burst: f64,
    last: Instant,
}

impl Budget {
    fn refill(&mut self, now: Instant) {
        let dt = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * self.rate * self.scale).min(self.burst);
    }
}

/// A bounded, prioritised queue of whole frames, each with its source so that a frame shed
/// later is counted against the system that sent it.
#[derive(Debug)]
pub struct QosQueue {
    queues: [VecDeque<(Box<[u8]>, Address)>; CLASSES],
    bytes: usize,
    capacity: usize,
    budget: Option<Budget>,
}

impl QosQueue {
    /// A queue holding at most `capacity` bytes, sending at most `rate` bytes/s if given.
    pub fn new(capacity: usize, rate: Option<f64>, now: Instant) -> Self {
        let mut q = QosQueue {
            queues: Default::default(),
            bytes: 0,
            capacity: capacity.max(MAX_FRAME_LEN),
            budget: None,
        };
        q.set_rate(rate, now);
        q
    }

    /// Sets or lifts the byte budget (config reload); RADIO_STATUS back-off starts afresh.
    pub fn set_rate(&mut self, rate: Option<f64>, now: Instant) {
        self.budget = rate.map(|rate| Budget {
            rate,
            scale: 1.0,
            // A burst of one longest frame (or 20 ms of budget on fast links) keeps the radio's
            // own buffer short, so a command never waits behind much.
            burst: (rate * 0.02).max(MAX_FRAME_LEN as f64),
            tokens: MAX_FRAME_LEN as f64,
            last: now,
        });
    }

    /// Bytes waiting.
    pub fn queued_bytes(&self) -> usize {
        self.bytes
    }

    /// The current share of the configured rate (RADIO_STATUS lowers it), 1.0 without a budget.
    pub fn rate_scale(&self) -> f64 {
        self.budget.as_ref().map_or(1.0, |b| b.scale)
    }

    /// Queues a frame from `source`, making room by dropping the oldest frames of the lowest
    /// class no more important than it; each frame dropped (the new one included, when nothing
    /// can make room for it) goes to `dropped` with its source and class. Returns false if the
    /// frame itself was dropped.
    pub fn push(
        &mut self,
        frame: &[u8],
        class: Class,
        source: Address,
        mut dropped: impl FnMut(Address, Class),
    ) -> bool {
        let c = class as usize;
        while self.bytes + frame.len() > self.capacity {
            let Some(victim) = (c..CLASSES).rev().find(|&v| !self.queues[v].is_empty()) else {
                dropped(source, class);
                return false;
            };
            if let Some((old, from)) = self.queues[victim].pop_front() {
                self.bytes -= old.len();
                dropped(from, BY_INDEX[victim]);
            }
        }
        self.bytes += frame.len();
        self.queues[c].push_back((frame.into(), source));
        true
    }

    /// The next frame the budget allows at `now`, highest class first.
    pub fn pop(&mut self, now: Instant) -> Pop {
        let Some(class) = (0..CLASSES).find(|&c| !self.queues[c].is_empty()) else {
            return Pop::Empty;
        };
        let len = self.queues[class][0].0.len() as f64;
        if let Some(b) = &mut self.budget {
            b.refill(now);
            if b.tokens < len {
                let wait = (len - b.tokens) / (b.rate * b.scale);
                return Pop::WaitUntil(now + Duration::from_secs_f64(wait));
            }
            b.tokens -= len;
        }
        let (frame, _) = self.queues[class].pop_front().expect("class is not empty");
        self.bytes -= frame.len();
        Pop::Frame(frame)
    }

    /// Drops everything queued (the link went down); yields the source of each frame dropped.
    pub fn clear(&mut self) -> impl Iterator<Item = Address> + '_ {
        self.bytes = 0;
        self.queues
            .iter_mut()
            .flat_map(|q| q.drain(..).map(|(_, from)| from))
    }

    /// Applies a RADIO_STATUS `txbuf` (percent of the radio's buffer free), as ArduPilot does:
    /// back off hard when the radio is nearly full, gently when half full, recover when empty.
    pub fn on_radio_status(&mut self, txbuf: u8) {
        if let Some(b) = &mut self.budget {
            b.scale = match txbuf {
                0..20 => b.scale * 0.5,
                20..50 => b.scale * 0.9,
                50..=90 => b.scale,
                _ => b.scale * 1.05,
            }
            .clamp(0.1, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(len: usize, tag: u8) -> Vec<u8> {
        vec![tag; len]
    }

    /// Queues a frame from system `tag` where no drop is expected.
    fn push(q: &mut QosQueue, frame: &[u8], class: Class) {
        assert!(q.push(frame, class, (frame[0], 1), |s, c| panic!(
            "{s:?} {c:?} dropped"
        )));
    }

    fn pop_frame(q: &mut QosQueue, now: Instant) -> Vec<u8> {
        match q.pop(now) {
            Pop::Frame(f) => f.into_vec(),
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    #[test]
    fn classes_follow_the_message_families() {
        assert_eq!(Class::of(0), Class::Control);
        assert_eq!(Class::of(77), Class::Control);
        assert_eq!(Class::of(22), Class::Protocol);
        assert_eq!(Class::of(44), Class::Protocol);
        assert_eq!(Class::of(253), Class::Protocol);
        assert_eq!(Class::of(30), Class::Stream);
    }

    #[test]
    fn higher_classes_go_first() {
        let now = Instant::now();
        let mut q = QosQueue::new(10_000, None, now);
        push(&mut q, &frame(40, 1), Class::Stream);
        push(&mut q, &frame(20, 2), Class::Control);
        assert_eq!(pop_frame(&mut q, now)[0], 2);
        assert_eq!(pop_frame(&mut q, now)[0], 1);
        assert_eq!(q.pop(now), Pop::Empty);
    }

    #[test]
    fn full_queue_sheds_the_lowest_class_first_and_names_the_source() {
        let now = Instant::now();
        let mut q = QosQueue::new(300, None, now);
        let mut drops = Vec::new();
        let mut offer = |q: &mut QosQueue, tag: u8, class| {
            q.push(&frame(40, tag), class, (tag, 1), |s, c| drops.push((s, c)))
        };
        for i in 0..7 {
            assert!(offer(&mut q, i, Class::Stream));
        }
        assert!(offer(&mut q, 100, Class::Control));
        assert!(offer(&mut q, 101, Class::Control));
        assert!(q.queued_bytes() <= 300);
        // A stream frame cannot push out control frames; it displaces an older stream frame.
        assert!(offer(&mut q, 7, Class::Stream));
        // The oldest stream frames went, each counted against the system that sent it.
        let shed = [0, 1, 2].map(|i| ((i, 1), Class::Stream));
        assert_eq!(drops, shed);
        // Frames still queued when the link goes down name their sources too.
        let mut left: Vec<u8> = q.clear().map(|(s, _)| s).collect();
        left.sort_unstable();
        assert_eq!(left, vec![3, 4, 5, 6, 7, 100, 101]);
        assert_eq!(q.queued_bytes(), 0);
    }

    #[test]
    fn a_frame_nothing_can_make_room_for_is_dropped_itself() {
        let now = Instant::now();
        let mut q = QosQueue::new(MAX_FRAME_LEN, None, now);
        push(&mut q, &frame(MAX_FRAME_LEN, 9), Class::Control);
        let mut drops = Vec::new();
        assert!(!q.push(&frame(40, 3), Class::Stream, (3, 1), |s, c| {
            drops.push((s, c))
        }));
        assert_eq!(drops, vec![((3, 1), Class::Stream)]);
    }

    #[test]
    fn budget_spaces_frames_by_their_length() {
        let t0 = Instant::now();
        let mut q = QosQueue::new(10_000, Some(1000.0), t0);
        for _ in 0..3 {
            push(&mut q, &frame(MAX_FRAME_LEN, 0), Class::Stream);
        }
        pop_frame(&mut q, t0);
        let Pop::WaitUntil(at) = q.pop(t0) else {
            panic!("budget should hold the second frame")
        };
        let wait = at - t0;
        assert!(wait > Duration::from_millis(250) && wait < Duration::from_millis(300));
        pop_frame(&mut q, at);
    }

    #[test]
    fn radio_status_slows_and_recovers() {
        let now = Instant::now();
        let mut q = QosQueue::new(1000, Some(1000.0), now);
        q.on_radio_status(10);
        assert_eq!(q.rate_scale(), 0.5);
        q.on_radio_status(30);
        assert!((q.rate_scale() - 0.45).abs() < 1e-9);
        for _ in 0..100 {
            q.on_radio_status(100);
        }
        assert_eq!(q.rate_scale(), 1.0);
    }
}
