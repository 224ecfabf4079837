//! A u-blox receiver's UBX output: NAV-PVT frames from a [`GnssState`], and the ACK-ACK /
//! ACK-NAK it answers configuration with.
//!
//! Written from the UBX protocol description (NAV-PVT: 92 bytes, little-endian; the 8-bit
//! Fletcher checksum over class, id, length and payload), independently of the driver.

use crate::gnss::GnssState;

const MS_PER_WEEK: u64 = 7 * 24 * 3600 * 1000;

/// A UBX frame around `payload`.
pub fn ubx_frame(class: u8, id: u8, payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0xB5, 0x62, class, id];
    out.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    out.extend_from_slice(payload);
    let mut ck_a: u8 = 0;
    let mut ck_b: u8 = 0;
    for &x in &out[2..] {
        ck_a = ck_a.wrapping_add(x);
        ck_b = ck_b.wrapping_add(ck_a);
    }
    out.push(ck_a);
    out.push(ck_b);
    out
}

/// A UBX receiver model: turns states into NAV-PVT frames.
#[derive(Clone, Copy, Debug)]
pub struct UbxReceiver {
    /// GPS time of week at boot, ms.
    pub tow_at_boot_ms: u64,
}

fn scaled(x: f64, scale: f64) -> i32 {
    (x * scale)
        .round()
        .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

fn scaled_u(x: f64, scale: f64) -> u32 {
    (x * scale).round().clamp(0.0, f64::from(u32::MAX)) as u32
}

impl UbxReceiver {
    /// The NAV-PVT payload (92 bytes) for `s`.
    pub fn nav_pvt_payload(&self, s: &GnssState) -> [u8; 92] {
        let mut p = [0u8; 92];
        let mut put = |at: usize, bytes: &[u8]| p[at..at + bytes.len()].copy_from_slice(bytes);
        let itow = ((self.tow_at_boot_ms + s.time_us / 1000) % MS_PER_WEEK) as u32;
        put(0, &itow.to_le_bytes());
        let fix_ok = s.fix.wire() >= 2;
        put(20, &[s.fix.wire(), u8::from(fix_ok), 0, s.satellites]);
        put(24, &scaled(s.longitude_deg, 1e7).to_le_bytes());
        put(28, &scaled(s.latitude_deg, 1e7).to_le_bytes());
        let ellipsoid = s.altitude_msl_m + s.geoid_separation_m;
        put(32, &scaled(ellipsoid, 1e3).to_le_bytes());
        put(36, &scaled(s.altitude_msl_m, 1e3).to_le_bytes());
        put(40, &scaled_u(s.h_acc_m, 1e3).to_le_bytes());
        put(44, &scaled_u(s.v_acc_m, 1e3).to_le_bytes());
        for (i, v) in s.velocity_ned_mps.iter().enumerate() {
            put(48 + 4 * i, &scaled(*v, 1e3).to_le_bytes());
        }
        let [n, e, _] = s.velocity_ned_mps;
        put(60, &scaled(n.hypot(e), 1e3).to_le_bytes());
        put(68, &scaled_u(s.s_acc_mps, 1e3).to_le_bytes());
        let pdop = (s.pdop * 100.0).round().clamp(0.0, 65535.0) as u16;
        put(76, &pdop.to_le_bytes());
        p
    }

    /// The whole NAV-PVT frame (class 0x01, id 0x07) for `s`.
    pub fn nav_pvt(&self, s: &GnssState) -> Vec<u8> {
        ubx_frame(0x01, 0x07, &self.nav_pvt_payload(s))
    }

    /// The receiver's answer to a configuration message `class`, `id`: ACK-ACK when
    /// `accepted`, ACK-NAK otherwise.
    pub fn ack(&self, class: u8, id: u8, accepted: bool) -> Vec<u8> {
        ubx_frame(0x05, u8::from(accepted), &[class, id])
    }
}
