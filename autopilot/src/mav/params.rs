//! The parameter protocol (mavlink-notes §2.4) over the core's parameter table, and the
//! parameter file's text form. Every parameter goes out as REAL32 with its table index; the
//! count and order are the table's, so they are stable across runs.

use super::{Event, Services};
use crate::Params;
use mavlink::dialects::ardupilotmega::*;

/// PARAM_VALUE for the parameter at `index`.
pub fn value(params: &Params, index: usize) -> Option<MavMessage> {
    let (def, v) = params.by_index(index)?;
    Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: v as f32,
        param_count: params.len() as u16,
        param_index: index as u16,
        param_id: def.name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }))
}

/// A wire value as the number its sender meant: the shortest decimal that gives this f32, so
/// 0.1 stays 0.1 and a range check at 0.1 does not refuse it.
pub fn from_wire(v: f32) -> f64 {
    v.to_string().parse().unwrap_or(f64::from(v))
}

/// A parameter name from its NUL-padded 16-byte field.
fn name_of(id: &[u8]) -> String {
    let end = id.iter().position(|&b| b == 0).unwrap_or(id.len());
    String::from_utf8_lossy(&id[..end]).into_owned()
}

/// The parameter file: one `NAME value` line per parameter, in table order.
pub fn file_text(params: &Params) -> String {
    (0..params.len())
        .filter_map(|i| params.by_index(i))
        .map(|(d, v)| format!("{} {}\n", d.name, v))
        .collect()
}

/// A line of a parameter file that could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {reason}")]
pub struct FileError {
    /// 1-based line number.
    pub line: usize,
    /// Why it was skipped.
    pub reason: String,
}

/// Apply a parameter file (`NAME value` or `NAME,value` lines, `#` comments) to `params`;
/// lines that do not parse or are refused are skipped and reported.
pub fn apply_file(params: &mut Params, text: &str) -> Vec<FileError> {
    let mut errors = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let mut parts = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty());
        let result = match (parts.next(), parts.next().map(str::parse::<f64>)) {
            (Some(name), Some(Ok(v))) => params.set(name, v).map_err(|e| e.to_string()),
            _ => Err(format!("expected `NAME value`, got {raw:?}")),
        };
        if let Err(reason) = result {
            errors.push(FileError {
                line: n + 1,
                reason,
            });
        }
    }
    errors
}

impl Services {
    /// The parameter file's text for the current values.
    pub fn params_file(&self) -> String {
        file_text(self.vehicle.params())
    }

    pub(super) fn param_read(&mut self, link: usize, m: &PARAM_REQUEST_READ_DATA) {
        let params = self.vehicle.params();
        let index = if m.param_index >= 0 {
            Some(m.param_index as usize)
        } else {
            Params::lookup(&name_of(&m.param_id[..])).map(|(i, _)| i)
        };
        // An unknown name or index gets no answer (the protocol has no error reply).
        if let Some(msg) = index.and_then(|i| value(params, i)) {
            self.reply(link, &msg);
        }
    }

    pub(super) fn param_set(&mut self, m: &PARAM_SET_DATA) {
        let name = name_of(&m.param_id[..]);
        let Some((index, _)) = Params::lookup(&name) else {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Param {name}: no such parameter"),
            );
            return;
        };
        match self.vehicle.set_param(&name, from_wire(m.param_value)) {
            Ok(()) => self.events.push(Event::ParamsChanged),
            Err(e) => self.say(MavSeverity::MAV_SEVERITY_WARNING, &format!("Param {e}")),
        }
        // New value on success, the old one echoed on refusal: either way every GCS sees the
        // value the vehicle holds.
        if let Some(msg) = value(self.vehicle.params(), index) {
            self.broadcast(&msg);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_values_keep_their_decimal_meaning() {
        assert_eq!(from_wire(0.1), 0.1);
        assert_eq!(from_wire(400.0), 400.0);
    }

    #[test]
    fn the_file_round_trips_and_bad_lines_are_reported() {
        let mut p = Params::default();
        p.set("LAND_SPEED", 80.0).unwrap();
        let text = file_text(&p);
        let mut q = Params::default();
        assert!(apply_file(&mut q, &text).is_empty());
        assert_eq!(q, p);
        let errors = apply_file(
            &mut q,
            "# c\nLAND_SPEED,90\nNOPE 1\nLAND_SPEED 1e9\ngarbage\n",
        );
        assert_eq!(q.get_by_name("LAND_SPEED"), Some(90.0));
        assert_eq!(
            errors.iter().map(|e| e.line).collect::<Vec<_>>(),
            vec![3, 4, 5]
        );
    }
}
