//! A log written by `Writer` reads back field for field, and reads up to its last whole
//! record however it is cut or soiled.

use kestrel_dataflash::write::record;
use kestrel_dataflash::{Field, Format, Reader, Value, Writer};
use proptest::prelude::*;

const ATT: Format = Format {
    id: 10,
    name: "ATT",
    types: "QccCcc",
    labels: "TimeUS,DesRoll,Roll,DesYaw,Yaw,ErrRP",
    units: "sddhdd",
    mults: "F00000",
};

const MSG: Format = Format {
    id: 11,
    name: "MSG",
    types: "QZ",
    labels: "TimeUS,Message",
    units: "s-",
    mults: "F-",
};

const POS: Format = Format {
    id: 12,
    name: "POS",
    types: "QLLfbBhHiIqdn",
    labels: "TimeUS,Lat,Lng,Alt,B8,U8,H16,U16,I32,U32,Q64,D,Nm",
    units: "sDUm---------",
    mults: "FGG----------",
};

fn log(n: usize) -> Vec<u8> {
    let w = Writer::new(&[ATT, MSG, POS]).unwrap();
    let mut out = Vec::new();
    w.header(0, &mut out);
    for i in 0..n {
        let t = 1000 * i as u64;
        record(
            &mut out,
            &ATT,
            &[
                Field::U(t),
                Field::F(1.5),
                Field::F(-12.34),
                Field::F(359.99),
                Field::F(i as f64),
                Field::F(0.25),
            ],
        )
        .unwrap();
        record(&mut out, &MSG, &[Field::U(t), Field::S("Kestrel")]).unwrap();
    }
    out
}

#[test]
fn fields_read_back_as_written_and_scaled_as_pymavlink_gives_them() {
    let bytes = log(3);
    let atts: Vec<_> = Reader::new(&bytes).filter(|r| r.name() == "ATT").collect();
    assert_eq!(atts.len(), 3);
    assert_eq!(atts[2].f64("TimeUS"), Some(2000.0));
    assert_eq!(atts[1].f64("Roll"), Some(-12.34));
    assert_eq!(atts[1].f64("DesYaw"), Some(359.99));
    let msg = Reader::new(&bytes).find(|r| r.name() == "MSG").unwrap();
    assert_eq!(msg.get("Message"), Some(&Value::Str("Kestrel".into())));

    let mut out = bytes.clone();
    record(
        &mut out,
        &POS,
        &[
            Field::U(7),
            Field::F(-35.3632621),
            Field::F(149.1652374),
            Field::F(584.25),
            Field::I(-300),
            Field::I(-1),
            Field::I(-2),
            Field::U(65535),
            Field::I(i32::MIN as i64),
            Field::U(u64::MAX),
            Field::I(-5),
            Field::F(0.1),
            Field::S("toolongname"),
        ],
    )
    .unwrap();
    let pos = Reader::new(&out).find(|r| r.name() == "POS").unwrap();
    assert!((pos.f64("Lat").unwrap() + 35.3632621).abs() < 1e-7);
    assert!((pos.f64("Lng").unwrap() - 149.1652374).abs() < 1e-7);
    assert_eq!(pos.f64("Alt"), Some(584.25));
    // Saturated, not wrapped.
    assert_eq!(pos.get("B8"), Some(&Value::Int(-128)));
    assert_eq!(pos.get("U8"), Some(&Value::UInt(0)));
    assert_eq!(pos.get("U32"), Some(&Value::UInt(u32::MAX as u64)));
    assert_eq!(pos.get("D"), Some(&Value::Float(0.1)));
    assert_eq!(pos.get("Nm"), Some(&Value::Str("tool".into())));
}

#[test]
fn the_header_declares_every_type_with_its_units() {
    let bytes = log(0);
    let names: Vec<String> = Reader::new(&bytes)
        .filter(|r| r.name() == "FMT")
        .map(|r| r.get("Name").and_then(Value::as_str).unwrap().to_string())
        .collect();
    assert_eq!(names, ["FMT", "UNIT", "MULT", "FMTU", "ATT", "MSG", "POS"]);
    let fmtu: Vec<_> = Reader::new(&bytes).filter(|r| r.name() == "FMTU").collect();
    assert_eq!(fmtu.len(), 7);
    let att = fmtu
        .iter()
        .find(|r| r.f64("FmtType") == Some(10.0))
        .unwrap();
    assert_eq!(att.get("UnitIds"), Some(&Value::Str("sddhdd".into())));
    assert!(Reader::new(&bytes).filter(|r| r.name() == "UNIT").count() > 30);
}

#[test]
fn a_record_that_does_not_fit_its_format_is_refused_and_nothing_written() {
    let mut out = Vec::new();
    assert!(record(&mut out, &MSG, &[Field::U(1)]).is_err());
    assert!(record(&mut out, &MSG, &[Field::U(1), Field::F(2.0)]).is_err());
    assert!(out.is_empty());
    let dup = Format { name: "XXX", ..ATT };
    assert!(Writer::new(&[ATT, dup]).is_err());
}

#[test]
fn a_log_cut_at_every_byte_reads_up_to_its_last_whole_record() {
    let bytes = log(20);
    let whole: Vec<_> = Reader::new(&bytes).collect();
    let ends: Vec<usize> = whole.iter().map(|r| r.offset + r.format.len).collect();
    for cut in 0..=bytes.len() {
        let mut r = Reader::new(&bytes[..cut]);
        let got: Vec<_> = r.by_ref().collect();
        let expect = ends.iter().filter(|&&e| e <= cut).count();
        assert_eq!(got.len(), expect, "cut at {cut}");
        assert_eq!(got[..], whole[..expect], "cut at {cut}");
        assert_eq!(r.skipped(), 0);
        assert_eq!(
            r.cut_off(),
            cut != ends.get(expect.wrapping_sub(1)).copied().unwrap_or(0)
        );
    }
}

#[test]
fn garbage_between_records_is_skipped_and_counted() {
    let bytes = log(2);
    let whole = Reader::new(&bytes).count();
    let mut soiled = bytes[..89].to_vec();
    soiled.extend_from_slice(&[0xA3, 0x95, 0xEE, 1, 2, 3, 0xA3]);
    soiled.extend_from_slice(&bytes[89..]);
    let mut r = Reader::new(&soiled);
    assert_eq!(r.by_ref().count(), whole);
    assert_eq!(r.skipped(), 7);
}

proptest! {
    #[test]
    fn any_bytes_read_without_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2000), prefix in 0usize..400) {
        let mut b = log(1)[..prefix.min(log(1).len())].to_vec();
        b.extend(bytes);
        let mut r = Reader::new(&b);
        let n = r.by_ref().count();
        prop_assert!(r.position() <= b.len());
        prop_assert!(n <= b.len() / 3 + 1);
    }
}
