//! Telemetry logs (`.tlog`, as MAVProxy and `autopilot --tlog` write them): records of an
//! 8-byte big-endian µs stamp and one MAVLink frame, read whole frame by frame.

use autopilot_core::mav::frame::Framer;
use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;

/// A record that is not what the format says: its byte offset and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadRecord {
    /// Byte offset of the record's stamp.
    pub offset: usize,
    /// What is wrong.
    pub reason: String,
}

/// Calls `each` with every message of the dialect in `bytes`, in order (frames of ids the
/// dialect lacks are skipped); the first record that is not a good frame refuses the log.
pub fn for_each(bytes: &[u8], mut each: impl FnMut(MavMessage)) -> Result<(), BadRecord> {
    for_each_from(bytes, |_, msg| each(msg))
}

/// [`for_each`] with each message's sender, (system id, component id): a log holds what every
/// peer of the link sent (MAVProxy also records what its own clients send the vehicle).
pub fn for_each_from(
    bytes: &[u8],
    mut each: impl FnMut((u8, u8), MavMessage),
) -> Result<(), BadRecord> {
    let err = |offset: usize, reason: &str| BadRecord {
        offset,
        reason: reason.to_owned(),
    };
    let mut framer = Framer::default();
    let mut offset = 0;
    while offset < bytes.len() {
        let frame_at = offset + 8;
        // MAVLink 2: 10-byte header, payload, CRC, 13-byte signature when flagged; v1: 6 + 2.
        let len = match bytes.get(frame_at..frame_at + 3) {
            Some(&[0xFD, n, flags, ..]) => 12 + n as usize + if flags & 1 == 1 { 13 } else { 0 },
            Some(&[0xFE, n, ..]) => 8 + n as usize,
            Some(_) => return Err(err(offset, "no MAVLink start marker after the stamp")),
            None => return Err(err(offset, "truncated record")),
        };
        let record = bytes
            .get(frame_at..frame_at + len)
            .ok_or_else(|| err(offset, "truncated frame"))?;
        framer.push(record);
        let frame = framer
            .next_frame()
            .ok_or_else(|| err(offset, "not a valid MAVLink frame (bad CRC?)"))?;
        framer.end_datagram();
        if let Ok(msg) = MavMessage::parse(frame.version, frame.msgid, &frame.payload) {
            each((frame.sysid, frame.compid), msg);
        }
        offset = frame_at + len;
    }
    Ok(())
}
