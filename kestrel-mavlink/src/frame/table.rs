//! What the dialect says about each message id: whether it is known (so its CRC can be
//! checked), its CRC_EXTRA, and where its target fields sit in the payload.

use std::sync::OnceLock;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;

const NO_FIELD: u8 = u8::MAX;
/// Ids at or above this are not in any dialect we ship; they are treated as unknown.
const TABLE_SIZE: usize = 1 << 16;

/// What the dialect says about one message id.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct MsgInfo {
    pub(crate) known: bool,
    pub(crate) crc_extra: u8,
    target_system: u8,
    target_component: u8,
}

const UNKNOWN: MsgInfo = MsgInfo {
    known: false,
    crc_extra: 0,
    target_system: NO_FIELD,
    target_component: NO_FIELD,
};

/// The CRC_EXTRA and target-field offsets of every message of the ardupilotmega dialect, in a
/// flat table: one load per frame on the hot path instead of the dialect's `match`.
pub struct MessageTable {
    info: Vec<MsgInfo>,
}

impl std::fmt::Debug for MessageTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let known = self.info.iter().filter(|i| i.known).count();
        write!(f, "MessageTable({known} known ids)")
    }
}

impl MessageTable {
    /// The table for the ardupilotmega dialect, built once per process.
    pub fn get() -> &'static MessageTable {
        static TABLE: OnceLock<MessageTable> = OnceLock::new();
        TABLE.get_or_init(MessageTable::build)
    }

    fn build() -> MessageTable {
        let mut info = vec![UNKNOWN; TABLE_SIZE];
        for (id, slot) in info.iter_mut().enumerate() {
            let id = id as u32;
            let crc_extra = MavMessage::extra_crc(id);
            // extra_crc is 0 for unknown ids, but 0 is also a legal extra CRC: ask the dialect.
            let Some(mut msg) = MavMessage::default_message_from_id(id) else {
                continue;
            };
            *slot = MsgInfo {
                known: true,
                crc_extra,
                target_system: field_offset(&mut msg, |m| m.target_system_id_mut()),
                target_component: field_offset(&mut msg, |m| m.target_component_id_mut()),
            };
        }
        MessageTable { info }
    }

    #[inline]
    pub(crate) fn lookup(&self, msgid: u32) -> MsgInfo {
        self.info.get(msgid as usize).copied().unwrap_or(UNKNOWN)
    }

    /// Whether the dialect knows this id (and so its CRC can be checked).
    pub fn is_known(&self, msgid: u32) -> bool {
        self.lookup(msgid).known
    }

    /// The CRC_EXTRA of a known id; 0 for an unknown one.
    pub fn crc_extra(&self, msgid: u32) -> u8 {
        self.lookup(msgid).crc_extra
    }

    /// Payload offsets of `(target_system, target_component)`; `None` where the message has
    /// no such field.
    #[inline]
    pub fn target_offsets(&self, msgid: u32) -> (Option<usize>, Option<usize>) {
        let info = self.lookup(msgid);
        let at = |ofs: u8| (ofs != NO_FIELD).then_some(ofs as usize);
        (at(info.target_system), at(info.target_component))
    }
}

/// Finds a target field's byte offset in the payload by serialising the message with two
/// different values in it: the one byte that changes is the field.
fn field_offset(msg: &mut MavMessage, field: impl Fn(&mut MavMessage) -> Option<&mut u8>) -> u8 {
    let mut a = [0u8; 255];
    let mut b = [0u8; 255];
    let Some(f) = field(msg) else {
        return NO_FIELD;
    };
    *f = 0xAA;
    msg.ser(mavlink::MavlinkVersion::V2, &mut a);
    if let Some(f) = field(msg) {
        *f = 0x55;
    }
    msg.ser(mavlink::MavlinkVersion::V2, &mut b);
    a.iter()
        .zip(&b)
        .position(|(x, y)| x != y)
        .map_or(NO_FIELD, |p| p as u8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::MessageData;
    use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, HEARTBEAT_DATA};

    #[test]
    fn the_table_agrees_with_the_dialect() {
        let t = MessageTable::get();
        assert!(t.is_known(HEARTBEAT_DATA::ID));
        assert!(!t.is_known(0x0F_1234));
        assert_eq!(t.crc_extra(HEARTBEAT_DATA::ID), HEARTBEAT_DATA::EXTRA_CRC);
        assert_eq!(
            t.crc_extra(COMMAND_LONG_DATA::ID),
            COMMAND_LONG_DATA::EXTRA_CRC
        );
        // COMMAND_LONG: seven floats and a u16 command before its two target bytes.
        assert_eq!(
            t.target_offsets(COMMAND_LONG_DATA::ID),
            (Some(30), Some(31))
        );
        assert_eq!(t.target_offsets(HEARTBEAT_DATA::ID), (None, None));
    }
}
