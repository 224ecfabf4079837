//! `sitl validate` (paper §VI): replay a log's recorded inputs through the model and say how
//! well the model's attitude matches the recorded one, per axis, as R² and RMSE (Table II).
//!
//! - Logs: a CSV with a header (`t_s`, the inputs, and the measured `roll_deg,pitch_deg,yaw_deg`;
//!   the inputs are the motor PWM `pwm1..pwm4` in µs, or the scenario CSV's `pwm1_us..pwm4_us`,
//!   or else the attitude targets `roll_target_deg,pitch_target_deg,yaw_target_deg`), or a
//!   Kestrel `.tlog`
//!   (8-byte big-endian µs stamp + one MAVLink frame per record) whose SERVO_OUTPUT_RAW gives
//!   the PWM and ATTITUDE the angles, each on the message's own clock (`time_usec`,
//!   `time_boot_ms`), not the stamps; or an ArduPilot DataFlash `.bin` (recognised by its
//!   first bytes, an FMT record) whose RCOU `C1..C4` give the PWM and ATT `Roll,Pitch,Yaw`
//!   the angles, each on its `TimeUS`. All three become one [`Log`]: one replay after reading.
//! - Replay of PWM: the plant starts at the log's first attitude, at rest, with the rotors at
//!   hover speed when the first PWM runs the motors (stopped otherwise), on the bench or
//!   airborne; the recorded PWM is held from each sample to the next (zero-order hold) and the
//!   model's attitude is read at every measured sample's time. Ideal sensors: the model is
//!   compared on its true attitude.
//! - Replay of targets: the closed loop of the scenario runner (plant + autopilot core, GUIDED_NOGPS,
//!   rotors at hover, the core on the true attitude, the given parameters) follows the recorded
//!   targets, each change a step; the model is the vehicle, and it is read at the measured
//!   samples' times (the last control frame at or before each).
//! - `R² = 1 − Σ(y − ŷ)² / Σ(y − ȳ)²` and `RMSE = √(mean (y − ŷ)²)`, degrees.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mavlink::dialects::ardupilotmega::MavMessage;
use serde::Serialize;

use crate::airframe::Airframe;
use crate::binlog::{self, BinError};
use crate::calibrate::table::{Table, TableError};
use crate::chart::{Panel, Series, Style};
use crate::plant::{InitialState, OptionsError, Plant, PlantOptions};
use crate::scenario::expect::Expect;
use crate::scenario::figures::Axis;
use crate::scenario::runner::{RunError, run_on};
use crate::scenario::schedule::{Channel, Schedule, Shape, Target};
use crate::scenario::schema::{AttitudeSource, Controller, FlightMode, Param, Scenario};
use crate::scenario::trajectory::unwrap_deg;

/// Why a log could not be validated.
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    /// A CSV log was refused (names the file and line).
    #[error(transparent)]
    Table(#[from] TableError),
    /// A file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A `.bin` is not a DataFlash log, or a record lacks a field (names file and offset).
    #[error(transparent)]
    Bin(#[from] BinError),
    /// A tlog record is not what the format says.
    #[error("{file}: record at byte {offset}: {reason}")]
    Tlog {
        /// The file.
        file: PathBuf,
        /// Byte offset of the record.
        offset: usize,
        /// What is wrong.
        reason: String,
    },
    /// The log lacks what a replay needs.
    #[error("{file}: {reason}")]
    Content {
        /// The file.
        file: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// The plant refused its options.
    #[error("the plant: {0}")]
    Plant(#[from] OptionsError),
    /// The closed loop for a log of targets could not be set up.
    #[error(transparent)]
    Run(Box<RunError>),
}

/// A recorded flight: what went into the vehicle and what attitude was measured.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Log {
    /// Motor PWM, channels 1-4 (µs), by time (s), increasing (empty for a log of targets).
    pub pwm: Vec<(f64, [f64; 4])>,
    /// Roll, pitch, yaw targets (degrees), by time (s), increasing (empty for a log of PWM).
    pub targets: Vec<(f64, [f64; 3])>,
    /// Measured roll, pitch, yaw (degrees, yaw unwrapped), by time (s), increasing.
    pub attitude: Vec<(f64, [f64; 3])>,
    /// What the reading lost without refusing the file (a `.bin` cut off mid-record).
    pub warnings: Vec<String>,
}

/// The columns of the PWM, either naming.
const PWM_NAMES: [[&str; 4]; 2] = [
    ["pwm1", "pwm2", "pwm3", "pwm4"],
    ["pwm1_us", "pwm2_us", "pwm3_us", "pwm4_us"],
];
const ANGLES: [&str; 3] = ["roll_deg", "pitch_deg", "yaw_deg"];
const TARGETS: [&str; 3] = ["roll_target_deg", "pitch_target_deg", "yaw_target_deg"];

/// Reads a log: a DataFlash log by its content (whatever its name; a `.bin` that is not one
/// is refused), a `.tlog` by its extension, a CSV otherwise.
pub fn read(path: &Path) -> Result<Log, ValidateError> {
    let io = |source| ValidateError::Io {
        file: path.to_owned(),
        source,
    };
    let bytes = std::fs::read(path).map_err(io)?;
    let ext = |e: &str| path.extension().is_some_and(|x| x.eq_ignore_ascii_case(e));
    if binlog::is_dataflash(&bytes) || ext("bin") {
        parse_bin(&bytes, path)
    } else if ext("tlog") {
        parse_tlog(&bytes, path)
    } else {
        let text = String::from_utf8(bytes)
            .map_err(|e| io(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))?;
        parse_csv(&text, path)
    }
}

/// The motors' PWM in RCOU: channels 1-4 are motors 1-4, as SERVO_OUTPUT_RAW's servo1..4
/// (the vehicle's telemetry sends `pwm_us[0..4]` there; ArduCopter's default
/// `SERVOn_FUNCTION` puts Motor1..4 on outputs 1-4). Channels beyond 4 are not motors here.
const RCOU_MOTORS: [&str; 4] = ["C1", "C2", "C3", "C4"];
/// The attitude in ATT, degrees (centidegrees in the file: its resolution).
const ATT_ANGLES: [&str; 3] = ["Roll", "Pitch", "Yaw"];

/// Parses an ArduPilot DataFlash log: RCOU `C1..C4` (µs) and ATT `Roll,Pitch,Yaw` (degrees),
/// each on its `TimeUS`; other records are skipped. `file` names it in errors; a file cut off
/// mid-record reads up to the cut and says so in [`Log::warnings`].
pub fn parse_bin(bytes: &[u8], file: &Path) -> Result<Log, ValidateError> {
    let mut log = Log::default();
    let mut yaw_prev = None;
    let fields = |r: &kestrel_dataflash::Record, labels: &[&str]| -> Result<Vec<f64>, String> {
        labels.iter().map(|l| binlog::field(r, l)).collect()
    };
    log.warnings = binlog::for_each(bytes, file, |r| {
        match r.name() {
            "ATT" => {
                let (t, a) = (binlog::time_s(r)?, fields(r, &ATT_ANGLES)?);
                let yaw = yaw_prev.map_or(a[2], |p| unwrap_deg(a[2], p));
                yaw_prev = Some(yaw);
                push_increasing(&mut log.attitude, t, [a[0], a[1], yaw]);
            }
            "RCOU" => {
                let (t, p) = (binlog::time_s(r)?, fields(r, &RCOU_MOTORS)?);
                push_increasing(&mut log.pwm, t, [p[0], p[1], p[2], p[3]]);
            }
            _ => {}
        }
        Ok(())
    })?;
    let missing = if log.pwm.is_empty() {
        Some("no RCOU records (the motors' PWM, C1..C4)")
    } else if log.attitude.is_empty() {
        Some("no ATT records (the attitude, Roll, Pitch, Yaw)")
    } else {
        None
    };
    if let Some(reason) = missing {
        return Err(ValidateError::Content {
            file: file.to_owned(),
            reason: reason.into(),
        });
    }
    check(log, file)
}

/// Parses a CSV log; `file` names it in errors.
pub fn parse_csv(text: &str, file: &Path) -> Result<Log, ValidateError> {
    // The header, to see which inputs the log holds.
    let header = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or("");
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let has = |set: &[&str]| set.iter().all(|c| names.contains(c));
    // The inputs: PWM by either naming, else the targets; PWM is asked for when neither.
    let inputs: &[&str] = match PWM_NAMES.iter().find(|set| has(&set[..])) {
        Some(set) => set,
        None if has(&TARGETS) => &TARGETS,
        None => &PWM_NAMES[0],
    };
    let mut columns = vec!["t_s"];
    columns.extend(inputs);
    columns.extend(ANGLES);
    let table = Table::parse(text, file, &columns)?;
    table.require_increasing(0, "t_s")?;
    let mut log = Log::default();
    let mut yaw_prev = None;
    for (_, r) in &table.rows {
        let (t, angles) = (r[0], &r[inputs.len() + 1..]);
        if inputs.len() == 4 {
            log.pwm.push((t, [r[1], r[2], r[3], r[4]]));
        } else {
            log.targets.push((t, [r[1], r[2], r[3]]));
        }
        let yaw = yaw_prev.map_or(angles[2], |p| unwrap_deg(angles[2], p));
        yaw_prev = Some(yaw);
        log.attitude.push((t, [angles[0], angles[1], yaw]));
    }
    check(log, file)
}

fn check(log: Log, file: &Path) -> Result<Log, ValidateError> {
    let missing = if log.pwm.len() < 2 && log.targets.len() < 2 {
        Some("fewer than two input samples (RCOU, SERVO_OUTPUT_RAW, pwm or target columns)")
    } else if log.attitude.len() < 2 {
        Some("fewer than two attitude samples (ATT, ATTITUDE or roll_deg, pitch_deg, yaw_deg)")
    } else {
        None
    };
    match missing {
        Some(reason) => Err(ValidateError::Content {
            file: file.to_owned(),
            reason: reason.into(),
        }),
        None => Ok(log),
    }
}

/// Parses a Kestrel `.tlog`; `file` names it in errors. Frames other than ATTITUDE and
/// SERVO_OUTPUT_RAW are skipped; a record that is not a good frame is refused.
pub fn parse_tlog(bytes: &[u8], file: &Path) -> Result<Log, ValidateError> {
    let mut log = Log::default();
    let mut yaw_prev = None;
    crate::tlog::for_each(bytes, |msg| match msg {
        MavMessage::ATTITUDE(a) => {
            let deg = [a.roll, a.pitch, a.yaw].map(|v| f64::from(v).to_degrees());
            let yaw = yaw_prev.map_or(deg[2], |p| unwrap_deg(deg[2], p));
            yaw_prev = Some(yaw);
            let t = f64::from(a.time_boot_ms) / 1e3;
            push_increasing(&mut log.attitude, t, [deg[0], deg[1], yaw]);
        }
        MavMessage::SERVO_OUTPUT_RAW(s) => {
            let pwm = [s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw];
            let t = f64::from(s.time_usec) / 1e6;
            push_increasing(&mut log.pwm, t, pwm.map(f64::from));
        }
        _ => {}
    })
    .map_err(|e| ValidateError::Tlog {
        file: file.to_owned(),
        offset: e.offset,
        reason: e.reason,
    })?;
    check(log, file)
}

/// Appends a sample unless its time does not advance (a frame logged twice, in and out).
fn push_increasing<T>(series: &mut Vec<(f64, T)>, t: f64, value: T) {
    if series.last().is_none_or(|(last, _)| t > *last) {
        series.push((t, value));
    }
}

/// One compared sample: time (s), the measured and the modelled angles (degrees).
pub type Compared = (f64, [f64; 3], [f64; 3]);

/// How well the model follows one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AxisFit {
    /// Coefficient of determination of the model against the measurement (`None` when the
    /// measurement does not move).
    pub r2: Option<f64>,
    /// Root-mean-square difference, degrees.
    pub rmse_deg: f64,
}

/// The replay and its figures.
#[derive(Debug, Clone, Serialize)]
pub struct Validation {
    /// Per axis.
    pub axes: BTreeMap<Axis, AxisFit>,
    /// Measured samples compared.
    pub samples: usize,
    /// Length of the replay, s.
    pub duration_s: f64,
    /// Sample times, s, and the measured and modelled angles (degrees), for the plots.
    #[serde(skip)]
    pub series: Vec<Compared>,
}

fn euler_deg(plant: &Plant) -> [f64; 3] {
    let (r, p, y) = plant.state().unit_attitude().euler_angles();
    [r, p, y].map(f64::to_degrees)
}

/// Replays `log` on `airframe` (on the test bench when `bench`) and compares the attitude;
/// a log of targets is flown by the autopilot core with the parameter overrides `params`.
pub fn replay(
    log: &Log,
    airframe: &Airframe,
    bench: bool,
    params: &[(String, f64)],
) -> Result<Validation, ValidateError> {
    let series = if log.pwm.is_empty() {
        replay_targets(log, airframe, bench, params)?
    } else {
        replay_pwm(log, airframe, bench)?
    };
    let axes = Axis::ALL
        .iter()
        .enumerate()
        .map(|(i, &axis)| (axis, fit(&series, i)))
        .collect();
    Ok(Validation {
        axes,
        samples: series.len(),
        duration_s: series.last().map_or(0.0, |s| s.0) - series.first().map_or(0.0, |s| s.0),
        series,
    })
}

/// The plant's options for a replay from `start` (degrees), rotors running or not.
fn replay_options(bench: bool, start: [f64; 3], running: bool) -> PlantOptions {
    PlantOptions {
        bench,
        sensor_noise: false,
        initial: InitialState {
            position_ned: if running && !bench {
                [0.0, 0.0, -10.0]
            } else {
                [0.0; 3]
            },
            attitude_deg: start,
            motors_at_hover: running,
            ..InitialState::default()
        },
        ..PlantOptions::default()
    }
}

fn replay_pwm(log: &Log, airframe: &Airframe, bench: bool) -> Result<Vec<Compared>, ValidateError> {
    let start = log.attitude[0].1;
    let (t0, first_pwm) = log.pwm[0];
    let running = first_pwm.iter().sum::<f64>() / 4.0 >= airframe.motor.pwm_start;
    let mut plant = Plant::new(airframe, replay_options(bench, start, running), 0)?;
    let mut now = t0;
    let mut pwm = first_pwm;
    let mut next_pwm = 1;
    let mut yaw_prev = start[2];
    let mut series = Vec::new();
    for &(t, measured) in log.attitude.iter().filter(|(t, _)| *t >= t0) {
        // Hold each PWM sample until the next, up to this measurement.
        while next_pwm < log.pwm.len() && log.pwm[next_pwm].0 <= t {
            let (tp, p) = log.pwm[next_pwm];
            if tp > now {
                plant.step(&pwm, tp - now);
                now = tp;
            }
            pwm = p;
            next_pwm += 1;
        }
        if t > now {
            plant.step(&pwm, t - now);
            now = t;
        }
        let mut model = euler_deg(&plant);
        model[2] = unwrap_deg(model[2], yaw_prev);
        yaw_prev = model[2];
        series.push((t, measured, model));
    }
    Ok(series)
}

fn replay_targets(
    log: &Log,
    airframe: &Airframe,
    bench: bool,
    params: &[(String, f64)],
) -> Result<Vec<Compared>, ValidateError> {
    let t0 = log.targets[0].0;
    let start = log.attitude[0].1;
    // Every change of a target is a step at its time; the first sample's targets at 0.
    let mut events = Vec::new();
    let mut previous = [0.0, 0.0, start[2]];
    for &(t, target) in &log.targets {
        for (k, channel) in [Channel::Roll, Channel::Pitch, Channel::Yaw]
            .into_iter()
            .enumerate()
        {
            if target[k] != previous[k] {
                events.push(Target {
                    channel,
                    at_s: t - t0,
                    shape: Shape::Step { value: target[k] },
                });
            }
        }
        previous = target;
    }
    let last = log.attitude.last().map_or(t0, |a| a.0);
    let scenario = Scenario {
        name: "validate".into(),
        file: "the log's targets".into(),
        description: String::new(),
        airframe: None,
        seed: 0,
        duration_s: (last - t0).max(0.0) + 0.01,
        estimator_from_s: 0.0,
        position_from_s: 0.0,
        mode: FlightMode::GuidedNogps,
        mission: None,
        commands: Vec::new(),
        plant: replay_options(bench, start, true),
        controller: Controller {
            attitude: AttitudeSource::Truth,
            ..Controller::default()
        },
        params: Param::list(params.iter().map(|(n, v)| (n.as_str(), *v))),
        schedule: Schedule::new(events),
        expect: Expect::default(),
    };
    let run = run_on(&scenario, airframe, 0).map_err(|e| ValidateError::Run(Box::new(e)))?;
    let samples = &run.trajectory.samples;
    Ok(log
        .attitude
        .iter()
        .filter(|(t, _)| *t >= t0)
        .filter_map(|&(t, measured)| {
            // The last control frame at or before the measurement.
            let k = samples.partition_point(|s| s.t <= t - t0 + 1e-9);
            let s = samples.get(k.checked_sub(1)?)?;
            Some((t, measured, s.attitude_deg))
        })
        .collect())
}

/// R² and RMSE of the model on axis `i`.
fn fit(series: &[Compared], i: usize) -> AxisFit {
    let n = series.len().max(1) as f64;
    let mean = series.iter().map(|s| s.1[i]).sum::<f64>() / n;
    let ss_res: f64 = series.iter().map(|s| (s.1[i] - s.2[i]).powi(2)).sum();
    let ss_tot: f64 = series.iter().map(|s| (s.1[i] - mean).powi(2)).sum();
    AxisFit {
        // A measurement that stays within ~1e-6° says nothing about the model's shape.
        r2: (ss_tot > 1e-12 * n).then(|| 1.0 - ss_res / ss_tot),
        rmse_deg: (ss_res / n).sqrt(),
    }
}

impl Validation {
    /// The overlay plots of Fig. 6-8: per axis measured against model.
    pub fn panels(&self) -> Vec<Panel> {
        Axis::ALL
            .iter()
            .enumerate()
            .map(|(i, axis)| {
                let f = self.axes[axis];
                let line = |label: &str, pick: fn(&Compared) -> [f64; 3]| Series {
                    label: label.to_owned(),
                    points: self.series.iter().map(|s| (s.0, pick(s)[i])).collect(),
                    style: Style::Line,
                };
                Panel {
                    title: format!(
                        "{}: R² {}, RMSE {:.3}°",
                        axis.name(),
                        f.r2.map_or_else(|| "n/a".to_owned(), |r| format!("{r:.4}")),
                        f.rmse_deg
                    ),
                    x_label: "time (s)".into(),
                    y_label: format!("{} (deg)", axis.name()),
                    series: vec![line("measured", |s| s.1), line("model", |s| s.2)],
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_csv_without_angles_names_the_missing_column() {
        let e = parse_csv("t_s,pwm1,pwm2,pwm3,pwm4\n0,1,1,1,1\n", Path::new("l.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("l.csv:1: missing column `roll_deg`"), "{e}");
    }

    #[test]
    fn r2_is_one_for_a_perfect_model_and_absent_for_a_flat_measurement() {
        let series: Vec<_> = (0..10)
            .map(|k| (k as f64, [k as f64, 1.0, 0.0], [k as f64, 1.5, 0.0]))
            .collect();
        assert_eq!(fit(&series, 0).r2, Some(1.0));
        assert_eq!(fit(&series, 1).r2, None);
        assert!((fit(&series, 1).rmse_deg - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_bin_is_read_by_label_whatever_the_fields_order() {
        use kestrel_dataflash::{Field, Format, Writer, write};
        let att = Format {
            id: 1,
            name: "ATT",
            types: "CccQ",
            labels: "Yaw,Pitch,Roll,TimeUS",
            units: "hdds",
            mults: "BBBF",
        };
        let rcou = Format {
            id: 2,
            name: "RCOU",
            types: "HQHHHH",
            labels: "C5,TimeUS,C4,C3,C2,C1",
            units: "YsYYYY",
            mults: "-F----",
        };
        let mut b = Vec::new();
        Writer::new(&[att, rcou]).unwrap().header(0, &mut b);
        for k in 0..2u64 {
            let (t, f) = (Field::U(k * 2500), Field::F);
            write::record(&mut b, &att, &[f(359.0), f(-2.5), f(1.25), t]).unwrap();
            let pwm = [f(900.0), t, f(1400.0), f(1300.0), f(1200.0), f(1100.0)];
            write::record(&mut b, &rcou, &pwm).unwrap();
        }
        let log = parse_bin(&b, Path::new("f.bin")).unwrap();
        assert_eq!(log.attitude[1], (0.0025, [1.25, -2.5, 359.0]));
        assert_eq!(log.pwm[1], (0.0025, [1100.0, 1200.0, 1300.0, 1400.0]));
        assert!(log.warnings.is_empty());
    }

    #[test]
    fn a_truncated_tlog_names_the_record() {
        let e = parse_tlog(&[0, 0, 0, 0, 0, 0, 0, 1, 0xFD, 9], Path::new("f.tlog"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.tlog: record at byte 0: truncated"), "{e}");
    }
}
