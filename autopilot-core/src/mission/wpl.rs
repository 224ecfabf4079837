//! The `QGC WPL 110` text format MAVProxy (`wp save`/`wp load`) and Mission Planner write:
//! a header line, then one item per line, tab (or space) separated: `SEQ CURRENT FRAME
//! COMMAND P1 P2 P3 P4 X Y Z AUTOCONTINUE`, X and Y in degrees in a global frame. Line 2 is
//! item 0, home. Written as MAVProxy writes it (`%.8f`, the altitude `%.6f`).

use super::{FormatError, Item, Location, MissionType, check_list, is_global};

/// The header of the version read and written.
pub const HEADER: &str = "QGC WPL 110";

/// The mission's items (item 0 home) from a file's text; `file` names it in errors.
pub fn read(file: &str, text: &str) -> Result<Vec<Item>, FormatError> {
    let err = |line: usize, reason: String| FormatError {
        file: file.to_owned(),
        at: Location::Line(line),
        reason,
    };
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim() == HEADER => {}
        Some((_, h)) => return Err(err(1, format!("expected {HEADER:?}, got {:?}", h.trim()))),
        None => return Err(err(1, "empty file".into())),
    }
    let mut items = Vec::new();
    let mut line_of = Vec::new();
    for (n, raw) in lines {
        let line = n + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = raw.split_whitespace().collect();
        if f.len() != 12 {
            return Err(err(line, format!("{} fields, expected 12", f.len())));
        }
        let int = |i: usize, max: u64| -> Result<u64, FormatError> {
            f[i].parse::<u64>()
                .ok()
                .filter(|v| *v <= max)
                .ok_or_else(|| {
                    err(
                        line,
                        format!("field {} {:?}: expected an integer 0..={max}", i + 1, f[i]),
                    )
                })
        };
        let num = |i: usize| -> Result<f64, FormatError> {
            f[i].parse::<f64>()
                .map_err(|_| err(line, format!("field {} {:?} is not a number", i + 1, f[i])))
        };
        let seq = int(0, u64::from(u16::MAX))?;
        if seq != items.len() as u64 {
            return Err(err(
                line,
                format!("item {seq} where item {} was expected", items.len()),
            ));
        }
        let frame = int(2, 255)? as u8;
        let command = int(3, u64::from(u16::MAX))? as u16;
        let (x, y) = (num(8)?, num(9)?);
        let scale = if is_global(frame) { 1e7 } else { 1.0 };
        let fixed = |v: f64, i: usize| -> Result<i32, FormatError> {
            let s = (v * scale).round();
            if s.is_finite() && s.abs() <= f64::from(i32::MAX) {
                Ok(s as i32)
            } else {
                Err(err(
                    line,
                    format!("field {} {:?} out of range", i + 1, f[i]),
                ))
            }
        };
        items.push(Item {
            command,
            frame,
            params: [
                num(4)? as f32,
                num(5)? as f32,
                num(6)? as f32,
                num(7)? as f32,
            ],
            x: fixed(x, 8)?,
            y: fixed(y, 9)?,
            z: num(10)? as f32,
            autocontinue: int(11, 1)? == 1,
        });
        line_of.push(line);
    }
    if items.is_empty() {
        return Err(err(
            1,
            "no items: item 0 (home) is expected on line 2".into(),
        ));
    }
    check_list(MissionType::Mission, &items).map_err(|r| {
        let seq = first_number_after_item(&r.why).unwrap_or(0);
        err(line_of.get(seq).copied().unwrap_or(1), r.why)
    })?;
    Ok(items)
}

/// The item index a refusal text names ("mission item 3 …").
pub(super) fn first_number_after_item(why: &str) -> Option<usize> {
    let rest = &why[why.find("item ")? + 5..];
    rest.split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}

fn num(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else {
        format!("{v:.8}")
    }
}

/// The file's text for a mission (item 0 home), as MAVProxy writes it.
pub fn write(items: &[Item]) -> String {
    let mut s = format!("{HEADER}\n");
    for (seq, it) in items.iter().enumerate() {
        let scale = if is_global(it.frame) { 1e-7 } else { 1.0 };
        s.push_str(&format!(
            "{seq}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{:.6}\t{}\n",
            u8::from(seq == 0),
            it.frame,
            it.command,
            num(f64::from(it.params[0])),
            num(f64::from(it.params[1])),
            num(f64::from(it.params[2])),
            num(f64::from(it.params[3])),
            num(f64::from(it.x) * scale),
            num(f64::from(it.y) * scale),
            it.z,
            u8::from(it.autocontinue)
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../../../examples/missions/square.waypoints");

    #[test]
    fn the_example_round_trips() {
        let items = read("square.waypoints", EXAMPLE).unwrap();
        assert_eq!(items.len(), 8);
        assert_eq!(items[1].command, super::super::cmd::NAV_TAKEOFF);
        assert_eq!(items[2].x, -353_632_610 + 4_500);
        let again = read("again", &write(&items)).unwrap();
        assert_eq!(again, items);
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let bad = EXAMPLE.replacen("\t22\t", "\t22\tx\t", 1);
        let e = read("m.waypoints", &bad).unwrap_err();
        assert_eq!(e.at, Location::Line(3));
        assert!(
            e.to_string().starts_with("m.waypoints: line 3: 13 fields"),
            "{e}"
        );
        let gap: String = EXAMPLE
            .lines()
            .enumerate()
            .filter(|(i, _)| *i != 3)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        assert_eq!(read("m", &gap).unwrap_err().at, Location::Line(4));
        // An item the vehicle refuses at upload is refused in the file, on its line.
        let servo = EXAMPLE.replacen("\t178\t", "\t183\t", 1);
        let e = read("m", &servo).unwrap_err();
        assert!(e.reason.contains("DO_SET_SERVO"), "{e}");
        assert_eq!(e.at, Location::Line(5));
        assert_eq!(
            read("m", "QGC WPL 100\n").unwrap_err().at,
            Location::Line(1)
        );
    }
}
