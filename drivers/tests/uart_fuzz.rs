//! The three UART parsers (SBUS, CRSF, UBX) fuzzed: the models' streams round-trip, and
//! random and mutated streams never panic, keep the parser's buffer bounded and accept only
//! frames that are really in the input. Seeded: each run prints its seed and
//! `KESTREL_FUZZ_SEED` replays it.

use kestrel_device_models::crsf as crsf_model;
use kestrel_device_models::gnss::{GnssFix, GnssState};
use kestrel_device_models::sbus::SbusState;
use kestrel_device_models::ubx::UbxReceiver;
use kestrel_drivers::crsf::{CrsfFrame, CrsfParser, LinkStatistics};
use kestrel_drivers::sbus::{SBUS_FRAME_LEN, SbusFrame, SbusParser};
use kestrel_drivers::ubx::{BUFFER, UbxMessage, UbxParser};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

fn config() -> ProptestConfig {
    let seed = std::env::var("KESTREL_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5b05_c25f_0b10);
    println!("UART parser fuzz seed {seed} (KESTREL_FUZZ_SEED={seed} replays it)");
    ProptestConfig {
        cases: 384,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Applies `edits` (overwrite, insert, delete at a position) to `stream`.
fn mutate(stream: &mut Vec<u8>, edits: &[(usize, u8, u8)]) {
    for &(at, byte, kind) in edits {
        let at = at % (stream.len() + 1);
        match kind {
            0 if at < stream.len() => stream[at] = byte,
            1 => stream.insert(at, byte),
            _ if at < stream.len() => {
                stream.remove(at);
            }
            _ => {}
        }
    }
}

fn edits() -> impl Strategy<Value = Vec<(usize, u8, u8)>> {
    proptest::collection::vec((any::<usize>(), any::<u8>(), 0u8..3), 0..12)
}

fn noise() -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(any::<u8>(), 0..4096)
}

fn contains(haystack: &[u8], needle: &[u8]) -> bool {
    haystack.windows(needle.len()).any(|w| w == needle)
}

// SBUS.

fn sbus_state() -> impl Strategy<Value = SbusState> {
    (proptest::array::uniform16(0u16..2048), any::<[bool; 4]>()).prop_map(
        |(raw, [ch17, ch18, frame_lost, failsafe])| SbusState {
            raw,
            ch17,
            ch18,
            frame_lost,
            failsafe,
        },
    )
}

fn sbus_state_of(f: &SbusFrame) -> SbusState {
    SbusState {
        raw: f.raw,
        ch17: f.ch17,
        ch18: f.ch18,
        frame_lost: f.frame_lost,
        failsafe: f.failsafe,
    }
}

/// Every accepted SBUS frame re-encodes to 25 bytes that stand in the input.
fn sbus_check(input: &[u8]) -> Result<Vec<SbusState>, TestCaseError> {
    let mut p = SbusParser::new();
    let mut frames = Vec::new();
    for chunk in input.chunks(7) {
        p.feed(chunk, |f| frames.push(sbus_state_of(&f)));
        prop_assert!(p.buffered() <= SBUS_FRAME_LEN);
    }
    for f in &frames {
        prop_assert!(contains(input, &f.encode()), "{f:?} is not in the input");
    }
    prop_assert_eq!(p.counters().frames, frames.len() as u64);
    Ok(frames)
}

// CRSF.

fn link_state() -> impl Strategy<Value = crsf_model::LinkState> {
    (any::<[u8; 8]>(), any::<[i8; 2]>()).prop_map(|(b, s)| crsf_model::LinkState {
        rssi_ant1_dbm: -i16::from(b[0]),
        rssi_ant2_dbm: -i16::from(b[1]),
        link_quality: b[2],
        snr_db: s[0],
        active_antenna: b[3] % 2,
        rf_mode: b[4],
        tx_power: b[5],
        downlink_rssi_dbm: -i16::from(b[6]),
        downlink_link_quality: b[7],
        downlink_snr_db: s[1],
    })
}

#[derive(Clone, Debug)]
enum CrsfSent {
    Rc([u16; 16]),
    Link(crsf_model::LinkState),
}

fn crsf_sent() -> impl Strategy<Value = CrsfSent> {
    prop_oneof![
        proptest::array::uniform16(0u16..2048).prop_map(CrsfSent::Rc),
        link_state().prop_map(CrsfSent::Link),
    ]
}

fn crsf_bytes(s: &CrsfSent) -> Vec<u8> {
    match s {
        CrsfSent::Rc(raw) => crsf_model::rc_channels(raw),
        CrsfSent::Link(l) => crsf_model::link_statistics(l),
    }
}

fn crsf_encode(f: &CrsfFrame) -> Option<Vec<u8>> {
    match f {
        CrsfFrame::RcChannels(raw) => Some(crsf_model::rc_channels(raw)),
        CrsfFrame::LinkStatistics(l) => Some(crsf_model::link_statistics(&link_of(l))),
        CrsfFrame::Other { .. } => None,
    }
}

fn link_of(l: &LinkStatistics) -> crsf_model::LinkState {
    crsf_model::LinkState {
        rssi_ant1_dbm: l.uplink_rssi_ant1_dbm,
        rssi_ant2_dbm: l.uplink_rssi_ant2_dbm,
        link_quality: l.uplink_link_quality,
        snr_db: l.uplink_snr_db,
        active_antenna: l.active_antenna,
        rf_mode: l.rf_mode,
        tx_power: l.uplink_tx_power,
        downlink_rssi_dbm: l.downlink_rssi_dbm,
        downlink_link_quality: l.downlink_link_quality,
        downlink_snr_db: l.downlink_snr_db,
    }
}

/// Every accepted CRSF channel or statistics frame stands in the input, modulo its address
/// byte (the model always writes the flight controller's).
fn crsf_check(input: &[u8]) -> Result<Vec<CrsfFrame>, TestCaseError> {
    let mut p = CrsfParser::new();
    let mut frames = Vec::new();
    for chunk in input.chunks(7) {
        p.feed(chunk, |f| frames.push(f));
        prop_assert!(p.buffered() <= 64);
    }
    for f in &frames {
        if let Some(bytes) = crsf_encode(f) {
            let found = input
                .windows(bytes.len())
                .any(|w| w[1..] == bytes[1..] && [0xC8, 0xEA, 0xEC, 0xEE].contains(&w[0]));
            prop_assert!(found, "{f:?} is not in the input");
        }
    }
    prop_assert_eq!(p.counters().frames, frames.len() as u64);
    Ok(frames)
}

// UBX.

fn gnss_state() -> impl Strategy<Value = GnssState> {
    (
        0u64..1_000_000_000_000,
        -90.0f64..90.0,
        -180.0f64..180.0,
        -400.0f64..9000.0,
        proptest::array::uniform3(-50.0f64..50.0),
        0u8..4,
        0u8..40,
    )
        .prop_map(|(t, lat, lon, alt, vel, fix, sats)| GnssState {
            time_us: t,
            latitude_deg: lat,
            longitude_deg: lon,
            altitude_msl_m: alt,
            geoid_separation_m: 20.0,
            velocity_ned_mps: vel,
            fix: [
                GnssFix::NoFix,
                GnssFix::DeadReckoning,
                GnssFix::Fix2D,
                GnssFix::Fix3D,
            ][usize::from(fix)],
            satellites: sats,
            h_acc_m: 2.0,
            v_acc_m: 3.0,
            s_acc_mps: 0.5,
            pdop: 1.5,
        })
}

/// Every accepted NAV-PVT is in range; the parser holds at most one frame.
fn ubx_check(input: &[u8]) -> Result<Vec<UbxMessage>, TestCaseError> {
    let mut p = UbxParser::new();
    let mut messages = Vec::new();
    for chunk in input.chunks(7) {
        p.feed(chunk, |m| messages.push(m));
        prop_assert!(p.buffered() <= BUFFER);
    }
    for m in &messages {
        if let UbxMessage::NavPvt(pvt) = m {
            prop_assert!(pvt.latitude_deg.abs() <= 90.0 && pvt.longitude_deg.abs() <= 180.0);
            prop_assert!(pvt.h_acc_m >= 0.0 && pvt.v_acc_m >= 0.0 && pvt.s_acc_mps >= 0.0);
        }
    }
    Ok(messages)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn sbus_round_trips(states in proptest::collection::vec(sbus_state(), 1..8)) {
        let stream: Vec<u8> = states.iter().flat_map(|s| s.encode()).collect();
        prop_assert_eq!(sbus_check(&stream)?, states);
    }

    #[test]
    fn sbus_noise_and_mutations(noise in noise(), states in proptest::collection::vec(sbus_state(), 1..10), edits in edits()) {
        sbus_check(&noise)?;
        let mut stream: Vec<u8> = states.iter().flat_map(|s| s.encode()).collect();
        mutate(&mut stream, &edits);
        sbus_check(&stream)?;
    }

    #[test]
    fn crsf_round_trips(sent in proptest::collection::vec(crsf_sent(), 1..8)) {
        let stream: Vec<u8> = sent.iter().flat_map(crsf_bytes).collect();
        let frames = crsf_check(&stream)?;
        prop_assert_eq!(frames.len(), sent.len());
        for (f, s) in frames.iter().zip(&sent) {
            prop_assert_eq!(crsf_encode(f).unwrap(), crsf_bytes(s));
        }
    }

    #[test]
    fn crsf_noise_and_mutations(noise in noise(), sent in proptest::collection::vec(crsf_sent(), 1..10), edits in edits()) {
        crsf_check(&noise)?;
        let mut stream: Vec<u8> = sent.iter().flat_map(crsf_bytes).collect();
        mutate(&mut stream, &edits);
        crsf_check(&stream)?;
    }

    #[test]
    fn ubx_round_trips(states in proptest::collection::vec(gnss_state(), 1..6), tow in 0u64..604_800_000) {
        let rx = UbxReceiver { tow_at_boot_ms: tow };
        let stream: Vec<u8> = states.iter().flat_map(|s| rx.nav_pvt(s)).collect();
        let messages = ubx_check(&stream)?;
        prop_assert_eq!(messages.len(), states.len());
        for (m, s) in messages.iter().zip(&states) {
            let UbxMessage::NavPvt(p) = m else { return Err(TestCaseError::fail("not NAV-PVT")) };
            prop_assert!((p.latitude_deg - s.latitude_deg).abs() <= 0.6e-7);
            prop_assert!((p.longitude_deg - s.longitude_deg).abs() <= 0.6e-7);
            prop_assert!((p.height_msl_m - s.altitude_msl_m).abs() <= 0.6e-3);
            for (got, want) in p.velocity_ned_mps.iter().zip(s.velocity_ned_mps) {
                prop_assert!((got - want).abs() <= 0.6e-3);
            }
            prop_assert_eq!(p.num_sv, s.satellites);
            prop_assert_eq!(p.itow_ms as u64, (tow + s.time_us / 1000) % 604_800_000);
        }
    }

    #[test]
    fn ubx_noise_and_mutations(noise in noise(), states in proptest::collection::vec(gnss_state(), 1..6), edits in edits()) {
        ubx_check(&noise)?;
        let rx = UbxReceiver { tow_at_boot_ms: 0 };
        let mut stream: Vec<u8> = states.iter().flat_map(|s| rx.nav_pvt(s)).collect();
        let before = ubx_check(&stream)?;
        mutate(&mut stream, &edits);
        let after = ubx_check(&stream)?;
        // Nothing is made up: every solution accepted was sent (a damaged frame fails its
        // checksum), and a frame survives its neighbours' damage: each edit costs at most the
        // one frame it lands in (or two, at a boundary).
        for m in &after {
            prop_assert!(before.contains(m), "{m:?} was not sent");
        }
        prop_assert!(after.len() + 2 * edits.len() >= before.len(), "{} of {} after {} edits", after.len(), before.len(), edits.len());
    }
}
