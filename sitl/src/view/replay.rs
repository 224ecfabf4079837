//! Recorded runs as frames for the page: a scenario CSV (`sitl scenario --csv`) or the
//! trajectory a scenario just flew. Frames are thinned to one per [`REPLAY_PERIOD_S`]; the
//! page plays them itself (play, pause, speed, seek).

use std::path::{Path, PathBuf};

use autopilot_core::Mode;

use super::schema::{Estimate, Frame, Truth};
use crate::calibrate::table::{Table, TableError};
use crate::scenario::trajectory::Sample;

/// Time between two replay frames, s (50 per second, the live rate).
pub const REPLAY_PERIOD_S: f64 = 0.02;

/// Why a file cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Unreadable.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not a format the view reads.
    #[error(
        "{file}: not a scenario CSV (a header starting `t_s,roll_target_deg,`, from `sitl scenario --csv`){}",
        .hint
    )]
    UnknownFormat {
        /// The file.
        file: PathBuf,
        /// What else it may be.
        hint: String,
    },
    /// A CSV line that is not what the header says (cut short, not numbers).
    #[error(transparent)]
    Csv(#[from] TableError),
    /// Nothing to show.
    #[error("{file}: no samples to replay")]
    Empty {
        /// The file.
        file: PathBuf,
    },
}

/// The scenario CSV's columns the replay reads, in this order.
const CSV_COLUMNS: [&str; 24] = [
    "t_s",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "roll_est_deg",
    "pitch_est_deg",
    "yaw_est_deg",
    "roll_target_deg",
    "pitch_target_deg",
    "yaw_target_deg",
    "pwm1_us",
    "pwm2_us",
    "pwm3_us",
    "pwm4_us",
    "north_m",
    "east_m",
    "altitude_m",
    "vn_m_s",
    "ve_m_s",
    "vd_m_s",
    "mode",
    "armed",
    "altitude_est_m",
    "altitude_target_m",
];

/// Reads a replay file by its content.
pub fn read(path: &Path) -> Result<Vec<Frame>, ReplayError> {
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
        file: path.to_owned(),
        source,
    })?;
    let unknown = |hint: &str| ReplayError::UnknownFormat {
        file: path.to_owned(),
        hint: hint.to_owned(),
    };
    let text = std::str::from_utf8(&bytes).map_err(|_| unknown(" (it is not text)"))?;
    if !text.trim_start().starts_with("t_s,") {
        return Err(unknown(""));
    }
    let frames = parse_csv(text, path)?;
    if frames.is_empty() {
        return Err(ReplayError::Empty {
            file: path.to_owned(),
        });
    }
    Ok(frames)
}

/// Parses a scenario CSV; `file` names it in errors (a cut-off line names its line).
pub fn parse_csv(text: &str, file: &Path) -> Result<Vec<Frame>, ReplayError> {
    let table = Table::parse(text, file, &CSV_COLUMNS)?;
    table.require_increasing(0, "t_s")?;
    let samples = table.rows.iter().map(|(_, r)| sample_of_row(r));
    Ok(thin(samples))
}

/// A trajectory sample from a row of [`CSV_COLUMNS`].
fn sample_of_row(r: &[f64]) -> Sample {
    Sample {
        t: r[0],
        attitude_deg: [r[1], r[2], r[3]],
        estimate_deg: [r[4], r[5], r[6]],
        target_deg: [r[7], r[8], r[9]],
        pwm_us: [r[10], r[11], r[12], r[13]],
        position_ned_m: [r[14], r[15], -r[16]],
        altitude_m: r[16],
        velocity_ned_m_s: [r[17], r[18], r[19]],
        mode: r[20] as u32,
        armed: r[21] != 0.0,
        altitude_est_m: r[22],
        altitude_target_m: r[23],
        ..Sample::default()
    }
}

/// The frames of a flown trajectory, one per [`REPLAY_PERIOD_S`].
pub fn from_samples(samples: &[Sample]) -> Vec<Frame> {
    thin(samples.iter().copied())
}

fn thin(samples: impl Iterator<Item = Sample>) -> Vec<Frame> {
    let mut frames: Vec<Frame> = Vec::new();
    for s in samples {
        if frames
            .last()
            .is_none_or(|f| s.t >= f.t_s + REPLAY_PERIOD_S - 1e-9)
        {
            frames.push(frame_of(&s));
        }
    }
    frames
}

/// The frame a sample shows (vehicle 0; the scenario records no rotor speeds, wind or
/// battery).
fn frame_of(s: &Sample) -> Frame {
    // The position's down from the true altitude, as the scenario records no down column.
    let position = [s.position_ned_m[0], s.position_ned_m[1], -s.altitude_m];
    let est_position = [s.position_est_m[0], s.position_est_m[1], -s.altitude_est_m];
    Frame {
        vehicle: 0,
        t_s: s.t,
        truth: Truth {
            position_ned_m: position,
            velocity_ned_m_s: s.velocity_ned_m_s,
            attitude_deg: s.attitude_deg,
        },
        estimate: Some(Estimate {
            attitude_deg: s.estimate_deg,
            position_ned_m: est_position
                .iter()
                .all(|v| v.is_finite())
                .then_some(est_position),
        }),
        target_attitude_deg: Some(s.target_deg),
        rotor_rad_s: None,
        pwm_us: s.pwm_us,
        mode: Mode::try_from(s.mode).ok().map(|m| m.name().to_owned()),
        armed: s.armed,
        wind_ned_m_s: None,
        battery_v: None,
        battery_pct: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::trajectory::Trajectory;

    fn csv(n: usize) -> String {
        let samples = (0..n)
            .map(|i| Sample {
                t: i as f64 * 0.0025,
                attitude_deg: [i as f64 * 0.01, 0.0, 0.0],
                mode: 0,
                armed: true,
                ..Sample::default()
            })
            .collect();
        Trajectory { samples }.to_csv()
    }

    #[test]
    fn a_scenario_csv_reads_back_thinned_to_fifty_frames_a_second() {
        let frames = parse_csv(&csv(4001), Path::new("run.csv")).unwrap();
        assert_eq!(frames.len(), 501, "10 s at 50 per second, both ends");
        assert_eq!(frames[1].t_s, 0.02);
        assert!((frames[1].truth.attitude_deg[0] - 0.08).abs() < 1e-12);
        assert_eq!(frames[0].mode.as_deref(), Some("STABILIZE"));
        assert!(frames[0].armed);
    }

    #[test]
    fn a_truncated_csv_names_its_last_line() {
        let text = csv(10);
        let cut = &text[..text.len() - 30];
        let e = parse_csv(cut, Path::new("run.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("run.csv:11: "), "{e}");
        assert!(e.contains("fields, the header has"), "{e}");
    }
}
