//! MAVFTP without a file system (mavlink.io/en/services/ftp.html): every file operation gets a
//! NAK with FileNotFound, which makes QGC and MAVProxy fall back to the parameter protocol at
//! once instead of after a timeout.

use super::Services;
use mavlink::dialects::ardupilotmega::*;

const OP_TERMINATE_SESSION: u8 = MavFtpOpcode::MAV_FTP_OPCODE_TERMINATESESSION as u8;
const OP_RESET_SESSIONS: u8 = MavFtpOpcode::MAV_FTP_OPCODE_RESETSESSION as u8;
const OP_ACK: u8 = MavFtpOpcode::MAV_FTP_OPCODE_ACK as u8;
const OP_NAK: u8 = MavFtpOpcode::MAV_FTP_OPCODE_NAK as u8;
const ERR_FILE_NOT_FOUND: u8 = MavFtpErr::MAV_FTP_ERR_FILENOTFOUND as u8;

/// FILE_TRANSFER_PROTOCOL's `payload` field, bytes.
const PAYLOAD_LEN: usize = 251;
// The payload's layout (mavlink.io ftp.html#payload): byte offsets.
const SEQ: usize = 0; // u16
const SESSION: usize = 2;
const OPCODE: usize = 3;
const SIZE: usize = 4;
const REQ_OPCODE: usize = 5;
const DATA: usize = 12;

/// The reply payload to an FTP request payload: ACK for session housekeeping, NAK
/// FileNotFound for everything else. Layout: seq u16, session, opcode, size, req_opcode,
/// burst_complete, padding, offset u32, data.
pub fn reply(request: &[u8; PAYLOAD_LEN]) -> [u8; PAYLOAD_LEN] {
    let seq = u16::from_le_bytes([request[SEQ], request[SEQ + 1]]).wrapping_add(1);
    let op = request[OPCODE];
    let mut r = [0u8; PAYLOAD_LEN];
    r[SEQ..SEQ + 2].copy_from_slice(&seq.to_le_bytes());
    r[SESSION] = request[SESSION];
    r[REQ_OPCODE] = op;
    if matches!(op, OP_TERMINATE_SESSION | OP_RESET_SESSIONS) {
        r[OPCODE] = OP_ACK;
    } else {
        // One data byte: the error code.
        r[OPCODE] = OP_NAK;
        r[SIZE] = 1;
        r[DATA] = ERR_FILE_NOT_FOUND;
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
        let mut req = [0u8; PAYLOAD_LEN];
        req[0] = 41;
        let open = MavFtpOpcode::MAV_FTP_OPCODE_OPENFILERO as u8;
        req[OPCODE] = open;
        let r = reply(&req);
        assert_eq!(
            (r[SEQ], r[OPCODE], r[SIZE], r[REQ_OPCODE], r[DATA]),
            (42, 129, 1, open, 10),
            "NAK (129) FileNotFound (10), by the spec's numbers"
        );
        req[OPCODE] = OP_RESET_SESSIONS;
        assert_eq!(reply(&req)[OPCODE], OP_ACK);
    }
}
