//! The parameter protocol (docs/design.md §11) over the core's parameter table, the
//! parameter file's text form, and the queue that persists it. Every parameter goes out as
//! REAL32 with its table index; the count and order are the table's, so they are stable across
//! runs. Integer parameters ([`crate::params::ParamType`]) are checked on the way in: a
//! fraction is refused, from the file and from PARAM_SET alike.

use super::frame::Frame;
use super::signing::SigningKey;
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

/// A problem on one line of a parameter file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {reason}")]
pub struct FileError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub reason: String,
    /// The line was not applied (false: applied, with a warning, e.g. a duplicate name).
    pub skipped: bool,
}

/// At most this much of a bad line is quoted in its error (a file may hold anything).
const QUOTE_MAX: usize = 40;

fn quote(text: &str) -> String {
    if text.chars().count() <= QUOTE_MAX {
        format!("{text:?}")
    } else {
        let head: String = text.chars().take(QUOTE_MAX).collect();
        format!("{head:?}…")
    }
}

/// Apply a parameter file (`NAME value` or `NAME,value` lines, `#` comments, any line ending)
/// to `params`. Every problem is reported with its line and the rest of the file still read:
/// lines that are not UTF-8, that do not hold exactly a name and a number, or whose value is
/// refused (unknown name, not finite, out of range, a fraction for an integer) are skipped. A
/// name given twice takes the last value, like ArduPilot's loader, with a warning naming both
/// lines.
pub fn apply_file(params: &mut Params, text: impl AsRef<[u8]>) -> Vec<FileError> {
    let mut errors = Vec::new();
    let mut applied_at: Vec<Option<usize>> = vec![None; params.len()];
    for (n, raw) in text.as_ref().split(|&b| b == b'\n').enumerate() {
        let line = n + 1;
        let skip = |reason: String| FileError {
            line,
            reason,
            skipped: true,
        };
        let raw = match std::str::from_utf8(raw) {
            Ok(t) => t,
            Err(e) => {
                let at = e.valid_up_to();
                errors.push(skip(format!(
                    "byte 0x{:02x} at column {} is not UTF-8",
                    raw[at],
                    at + 1
                )));
                continue;
            }
        };
        let body = raw.split('#').next().unwrap_or("").trim();
        if body.is_empty() {
            continue;
        }
        let fields: Vec<&str> = body
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .take(3)
            .collect();
        let (name, value) = match fields[..] {
            [name, value] => (name, value),
            [_, _, _] => {
                errors.push(skip(format!(
                    "text after the value in {}: expected `NAME value`",
                    quote(body)
                )));
                continue;
            }
            _ => {
                errors.push(skip(format!("expected `NAME value`, got {}", quote(body))));
                continue;
            }
        };
        let Ok(v) = value.parse::<f64>() else {
            errors.push(skip(format!(
                "{}: {} is not a number",
                quote(name),
                quote(value)
            )));
            continue;
        };
        match params.set(name, v) {
            Ok(()) => {
                let index = Params::lookup(name).map_or(0, |(i, _)| i);
                if let Some(first) = applied_at[index].replace(line) {
                    errors.push(FileError {
                        line,
                        reason: format!(
                            "{name} also on line {first}; the last one ({v}) is used, as ArduPilot does"
                        ),
                        skipped: false,
                    });
                }
            }
            Err(e) => errors.push(skip(e.to_string())),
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

    /// PARAM_SET read from its raw payload: `param_type` is not read, so a type the dialect
    /// lacks (255 is seen) is answered like any other. ArduPilot does the same: the value is a
    /// float whatever the type, and the parameter's own type decides what it accepts.
    pub(super) fn param_set_frame(&mut self, link: usize, f: &Frame) {
        // Layout: param_value f32 0..4, target_system 4, target_component 5, param_id 6..22,
        // param_type 22.
        let p = f.payload_padded(PARAM_SET_DATA::ENCODED_LEN);
        let (target_system, target_component) = (p[4], p[5]);
        if !self.for_us(Some(target_system), Some(target_component)) {
            self.links[link].counters.not_for_us += 1;
            return;
        }
        let mut param_id = [0u8; 16];
        param_id.copy_from_slice(&p[6..22]);
        self.param_set(&PARAM_SET_DATA {
            param_value: f32::from_le_bytes([p[0], p[1], p[2], p[3]]),
            target_system,
            target_component,
            param_id: param_id.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        });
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
        let new = from_wire(m.param_value);
        match self.vehicle.params().by_index(index).map(|(_, v)| v) {
            // The same value again (a GCS retrying, or a flood): answered, nothing to rewrite.
            Some(v) if v == new => {}
            // Setup parameters the state of the vehicle refuses (`mav::setup`).
            _ if self.setup_param_refusal(&name, new).is_some() => {
                let why = self.setup_param_refusal(&name, new).unwrap_or_default();
                self.say(MavSeverity::MAV_SEVERITY_WARNING, &why)
            }
            _ => match self.vehicle.set_param(&name, new) {
                Ok(()) => self.events.push(Event::ParamsChanged),
                Err(e) => self.say(MavSeverity::MAV_SEVERITY_WARNING, &format!("Param {e}")),
            },
        }
        // New value on success, the old one echoed on refusal: either way every GCS sees the
        // value the vehicle holds.
        if let Some(msg) = value(self.vehicle.params(), index) {
            self.broadcast(&msg);
        }
    }
}

/// Flight-log bytes the persist queue holds at most while the disk is slow; frames beyond are
/// dropped and counted (the log is a record, not a control path).
pub const LOG_QUEUE_BYTES: usize = 1 << 20;

/// What the writer does next: at most one parameter file, one signing state, and the log
/// frames in order.
#[derive(Default)]
pub struct PersistBatch {
    /// The newest parameter file text.
    pub params: Option<String>,
    /// The newest signing state (None inside: signing switched off, the file emptied).
    pub signing: Option<Option<SigningKey>>,
    /// Flight-log frames with their Unix time in µs, oldest first.
    pub log: Vec<(u64, Vec<u8>)>,
    /// The newest mission store file text.
    pub mission: Option<String>,
}

/// What waits between the control loop and the writer thread, bounded whatever the rate of
/// changes: the latest parameter file text replaces any not yet written (a PARAM_SET flood
/// is one write at a time, the file at the final values right after the last), likewise the
/// signing state, and the flight log is capped at [`LOG_QUEUE_BYTES`]. Plain data: the shell
/// wraps it in a mutex and a condition variable.
#[derive(Default)]
pub struct PersistQueue {
    batch: PersistBatch,
    log_bytes: usize,
    /// Parameter texts replaced before they were written.
    pub params_coalesced: u64,
    /// Flight-log frames dropped because the queue was full.
    pub log_dropped: u64,
}

impl PersistQueue {
    /// A new parameter file text; replaces one not written yet.
    pub fn put_params(&mut self, text: String) {
        if self.batch.params.replace(text).is_some() {
            self.params_coalesced += 1;
        }
    }

    /// A new mission store file text; replaces one not written yet.
    pub fn put_mission(&mut self, text: String) {
        self.batch.mission = Some(text);
    }

    /// A new signing state; replaces one not written yet.
    pub fn put_signing(&mut self, state: Option<SigningKey>) {
        self.batch.signing = Some(state);
    }

    /// A flight-log frame; false (and counted) when the queue is full.
    pub fn put_log(&mut self, unix_us: u64, frame: Vec<u8>) -> bool {
        if self.log_bytes + frame.len() > LOG_QUEUE_BYTES {
            self.log_dropped += 1;
            return false;
        }
        self.log_bytes += frame.len();
        self.batch.log.push((unix_us, frame));
        true
    }

    /// Nothing waits.
    pub fn is_empty(&self) -> bool {
        self.batch.params.is_none()
            && self.batch.signing.is_none()
            && self.batch.mission.is_none()
            && self.batch.log.is_empty()
    }

    /// Everything waiting, for one pass of the writer.
    pub fn take(&mut self) -> PersistBatch {
        self.log_bytes = 0;
        std::mem::take(&mut self.batch)
    }

    /// Bytes held now (parameter text and log frames).
    pub fn held_bytes(&self) -> usize {
        self.batch.params.as_ref().map_or(0, String::len)
            + self.batch.mission.as_ref().map_or(0, String::len)
            + self.log_bytes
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
