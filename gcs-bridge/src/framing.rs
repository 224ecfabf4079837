//! The bridge's framing: the shared scanner ([`kestrel_mavlink::frame`]) under the router's
//! policy for ids the dialect lacks, which is to forward them unchanged and unchecked (their
//! CRC cannot be checked; mavlink-router does the same). The names are the ones the hub and
//! the endpoints have always used.

use std::ops::{Deref, DerefMut};

use kestrel_mavlink::frame::{self, UnknownIds};
pub use kestrel_mavlink::frame::{
    Counters as FramingStats, Frame, Header, IFLAG_SIGNED, MAX_FRAME_LEN, MessageTable,
    SIGNATURE_LEN, STX_V1, STX_V2, Scanned, Version,
};

/// What the bridge does with a frame of an id the dialect lacks.
pub const UNKNOWN_IDS: UnknownIds = UnknownIds::Forward;

/// Scans `buf` for frames and hands each to `on_frame`. With `eof`, a frame cut off at the end
/// is garbage (a datagram); without it, the scan stops there and the returned offset says where
/// the unconsumed tail begins (a stream).
#[inline]
pub fn scan(
    buf: &[u8],
    eof: bool,
    table: &MessageTable,
    stats: &mut FramingStats,
    on_frame: impl FnMut(Frame<'_>),
) -> usize {
    frame::scan(buf, eof, table, UNKNOWN_IDS, stats, on_frame)
}

/// [`scan`], reporting CRC errors (with their claimed source) as well as frames.
#[inline]
pub fn scan_events(
    buf: &[u8],
    eof: bool,
    table: &MessageTable,
    stats: &mut FramingStats,
    on_event: impl FnMut(Scanned<'_>),
) -> usize {
    frame::scan_events(buf, eof, table, UNKNOWN_IDS, stats, on_event)
}

/// Whether a datagram holds at least one frame the bridge would route.
pub fn holds_frame(datagram: &[u8], table: &MessageTable) -> bool {
    frame::holds_frame(datagram, table, UNKNOWN_IDS)
}

/// Frames a byte stream (serial, TCP): the shared stream framer under the bridge's policy.
#[derive(Debug)]
pub struct StreamFramer(frame::StreamFramer);

impl Default for StreamFramer {
    fn default() -> Self {
        StreamFramer(frame::StreamFramer::new(UNKNOWN_IDS))
    }
}

impl Deref for StreamFramer {
    type Target = frame::StreamFramer;
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl DerefMut for StreamFramer {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.0
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavMessage, MavModeFlag,
    };
    use mavlink::{MavHeader, MavlinkVersion};

    /// Serialises a message as one frame.
    pub fn frame_of(version: MavlinkVersion, sysid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: sysid.into(),
            component_id: 1,
            sequence: seq,
        };
        let mut out = Vec::new();
        mavlink::write_versioned_msg(&mut out, version, header, msg).unwrap();
        out
    }

    /// A HEARTBEAT frame from `sysid`.
    pub fn heartbeat(sysid: u8, seq: u8) -> Vec<u8> {
        frame_of(
            MavlinkVersion::V2,
            sysid,
            seq,
            // The dialect's default base_mode is SAFETY_ARMED; a test vehicle starts disarmed.
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                base_mode: MavModeFlag::empty(),
                ..Default::default()
            }),
        )
    }

    /// A COMMAND_LONG from `sysid` to `(target_system, target_component)`.
    pub fn command(sysid: u8, target: (u8, u8)) -> Vec<u8> {
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: target.0,
            target_component: target.1,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            ..Default::default()
        });
        frame_of(MavlinkVersion::V2, sysid, 0, &msg)
    }

    #[test]
    fn the_bridge_forwards_unknown_ids_unchanged_on_datagrams_and_streams() {
        let unknown = kestrel_mavlink::frame::encode(
            &kestrel_mavlink::frame::Payload {
                msgid: 0x0F_1234,
                bytes: vec![1, 2, 3],
            },
            kestrel_mavlink::frame::Sender {
                sysid: 9,
                compid: 1,
                seq: 0,
            },
            None,
        );
        let input = [unknown.clone(), heartbeat(1, 0)].concat();
        let mut got = Vec::new();
        let mut stats = FramingStats::default();
        scan(&input, true, MessageTable::get(), &mut stats, |f| {
            got.push(f.bytes.to_vec())
        });
        assert_eq!(got[0], unknown);
        assert_eq!((stats.frames, stats.unknown_ids), (2, 1));
        assert!(holds_frame(&unknown, MessageTable::get()));
        let mut framer = StreamFramer::default();
        let mut streamed = Vec::new();
        framer.feed(&input, MessageTable::get(), |f| {
            streamed.push(f.bytes.to_vec())
        });
        assert_eq!(streamed, got);
    }
}
