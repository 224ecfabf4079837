//! MAVFTP without a file system (mavlink.io/en/services/ftp.html): every file operation gets a
//! NAK with FileNotFound, which makes QGC and MAVProxy fall back to the parameter protocol at
//! once instead of after a timeout.

use super::Services;
use mavlink::dialects::ardupilotmega::*;

const OP_TERMINATE_SESSION: u8 = 1;
const OP_RESET_SESSIONS: u8 = 2;
const OP_ACK: u8 = 128;
const OP_NAK: u8 = 129;
const ERR_FILE_NOT_FOUND: u8 = 10;

/// The reply payload to an FTP request payload: ACK for session housekeeping, NAK
/// FileNotFound for everything else. Layout: seq u16, session, opcode, size, req_opcode,
/// burst_complete, padding, offset u32, data.
pub fn reply(request: &[u8; 251]) -> [u8; 251] {
    let seq = u16::from_le_bytes([request[0], request[1]]).wrapping_add(1);
    let op = request[3];
    let mut r = [0u8; 251];
    r[0..2].copy_from_slice(&seq.to_le_bytes());
    r[2] = request[2];
    r[5] = op;
    if matches!(op, OP_TERMINATE_SESSION | OP_RESET_SESSIONS) {
        r[3] = OP_ACK;
    } else {
        r[3] = OP_NAK;
        r[4] = 1;
        r[12] = ERR_FILE_NOT_FOUND;
    }
    r
}

impl Services {
    pub(super) fn ftp(&mut self, link: usize, to: (u8, u8), m: &FILE_TRANSFER_PROTOCOL_DATA) {
        self.reply(
            link,
            &MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system: to.0,
                target_component: to.1,
                payload: reply(&m.payload),
            }),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_gets_file_not_found_with_the_next_seq() {
        let mut req = [0u8; 251];
        req[0] = 41;
        req[3] = 4; // OpenFileRO
        let r = reply(&req);
        assert_eq!((r[0], r[3], r[4], r[5], r[12]), (42, OP_NAK, 1, 4, 10));
        req[3] = OP_RESET_SESSIONS;
        assert_eq!(reply(&req)[3], OP_ACK);
    }
}
