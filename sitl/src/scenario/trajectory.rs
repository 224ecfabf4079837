//! The recorded run: one sample per control frame, and its CSV form.

use std::fmt::Write as _;

/// The state of the run at one control frame, in user units (degrees, metres, µs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Simulation time, s.
    pub t: f64,
    /// Roll, pitch, yaw targets, degrees.
    pub target_deg: [f64; 3],
    /// True roll, pitch, yaw from the plant, degrees (yaw unwrapped to follow its target).
    pub attitude_deg: [f64; 3],
    /// The autopilot's estimated roll, pitch, yaw, degrees (yaw unwrapped likewise).
    pub estimate_deg: [f64; 3],
    /// Angle of the rotation from the true attitude to the estimate, degrees.
    pub estimate_error_deg: f64,
    /// True body rates p, q, r, degrees per second.
    pub rates_deg_s: [f64; 3],
    /// Motor commands, channels 1-4, µs.
    pub pwm_us: [f64; 4],
    /// True altitude above the start point's ground, m.
    pub altitude_m: f64,
    /// Altitude target, m.
    pub altitude_target_m: f64,
    /// The mixer clipped this frame's demand.
    pub saturated: bool,
    /// The controller's torque demands U2..U4 about body x, y, z, N m.
    pub torque_nm: [f64; 3],
    /// True position north, east, down from the plant's home, m.
    pub position_ned_m: [f64; 3],
    /// The filter's position in the same frame (its own frame mapped through its origin and
    /// height datum); north and east NaN in frames without a horizontal position.
    pub position_est_m: [f64; 3],
    /// The filter's altitude above the start point's ground, m (compare `altitude_m`).
    pub altitude_est_m: f64,
    /// True velocity NED, m/s.
    pub velocity_ned_m_s: [f64; 3],
    /// The filter's velocity NED, m/s; north and east NaN without horizontal velocity.
    pub velocity_est_m_s: [f64; 3],
    /// Horizontal distance from the true position to the estimate, m (NaN: no estimate).
    pub horizontal_error_m: f64,
    /// Estimated minus true height, m.
    pub vertical_error_m: f64,
    /// Length of the 3-D velocity error, m/s (NaN: no horizontal velocity estimate).
    pub velocity_error_m_s: f64,
    /// The filter flagged the GPS as glitching.
    pub gps_glitching: bool,
    /// GPS epochs refused by the filter's gates since the start of the run.
    pub gps_rejected: u64,
    /// The vehicle's mode, ArduCopter's number.
    pub mode: u32,
    /// The vehicle is armed.
    pub armed: bool,
    /// The position controller's target, NED from the plant's home (mapped from the filter's
    /// frame as the estimate is), m; NaN when the mode flies none.
    pub position_target_m: [f64; 3],
    /// The vehicle's horizontal distance to where its mode is going (NAV_CONTROLLER_OUTPUT's
    /// wp_dist, on its own estimate), m; NaN when none.
    pub wp_distance_m: f64,
    /// The vehicle's cross-track error on the leg it flies (xtrack_error, on its estimate,
    /// right of the track), m.
    pub xtrack_error_m: f64,
    /// AUTO's current mission item (its sequence number, home 0), if AUTO is flying one.
    pub mission_item: Option<u16>,
}

impl Default for Sample {
    /// All zeros, except that there is no horizontal position or velocity estimate to compare
    /// (NaN), as before the filter's first fix.
    fn default() -> Self {
        Sample {
            t: 0.0,
            target_deg: [0.0; 3],
            attitude_deg: [0.0; 3],
            estimate_deg: [0.0; 3],
            estimate_error_deg: 0.0,
            rates_deg_s: [0.0; 3],
            pwm_us: [0.0; 4],
            altitude_m: 0.0,
            altitude_target_m: 0.0,
            saturated: false,
            torque_nm: [0.0; 3],
            position_ned_m: [0.0; 3],
            position_est_m: [f64::NAN, f64::NAN, 0.0],
            altitude_est_m: 0.0,
            velocity_ned_m_s: [0.0; 3],
            velocity_est_m_s: [f64::NAN, f64::NAN, 0.0],
            horizontal_error_m: f64::NAN,
            vertical_error_m: 0.0,
            velocity_error_m_s: f64::NAN,
            gps_glitching: false,
            gps_rejected: 0,
            mode: 0,
            armed: false,
            position_target_m: [f64::NAN; 3],
            wp_distance_m: f64::NAN,
            xtrack_error_m: 0.0,
            mission_item: None,
        }
    }
}

/// One CSV column: its header and how to read it off a sample.
type Column = (&'static str, fn(&Sample) -> f64);

/// The CSV columns, in order.
const COLUMNS: &[Column] = &[
    ("t_s", |s| s.t),
    ("roll_target_deg", |s| s.target_deg[0]),
    ("pitch_target_deg", |s| s.target_deg[1]),
    ("yaw_target_deg", |s| s.target_deg[2]),
    ("roll_deg", |s| s.attitude_deg[0]),
    ("pitch_deg", |s| s.attitude_deg[1]),
    ("yaw_deg", |s| s.attitude_deg[2]),
    ("roll_est_deg", |s| s.estimate_deg[0]),
    ("pitch_est_deg", |s| s.estimate_deg[1]),
    ("yaw_est_deg", |s| s.estimate_deg[2]),
    ("estimate_error_deg", |s| s.estimate_error_deg),
    ("p_deg_s", |s| s.rates_deg_s[0]),
    ("q_deg_s", |s| s.rates_deg_s[1]),
    ("r_deg_s", |s| s.rates_deg_s[2]),
    ("pwm1_us", |s| s.pwm_us[0]),
    ("pwm2_us", |s| s.pwm_us[1]),
    ("pwm3_us", |s| s.pwm_us[2]),
    ("pwm4_us", |s| s.pwm_us[3]),
    ("altitude_m", |s| s.altitude_m),
    ("altitude_target_m", |s| s.altitude_target_m),
    ("saturated", |s| f64::from(u8::from(s.saturated))),
    ("roll_torque_nm", |s| s.torque_nm[0]),
    ("pitch_torque_nm", |s| s.torque_nm[1]),
    ("yaw_torque_nm", |s| s.torque_nm[2]),
    ("north_m", |s| s.position_ned_m[0]),
    ("north_est_m", |s| s.position_est_m[0]),
    ("east_m", |s| s.position_ned_m[1]),
    ("east_est_m", |s| s.position_est_m[1]),
    ("altitude_est_m", |s| s.altitude_est_m),
    ("vn_m_s", |s| s.velocity_ned_m_s[0]),
    ("vn_est_m_s", |s| s.velocity_est_m_s[0]),
    ("ve_m_s", |s| s.velocity_ned_m_s[1]),
    ("ve_est_m_s", |s| s.velocity_est_m_s[1]),
    ("vd_m_s", |s| s.velocity_ned_m_s[2]),
    ("vd_est_m_s", |s| s.velocity_est_m_s[2]),
    ("horizontal_error_m", |s| s.horizontal_error_m),
    ("vertical_error_m", |s| s.vertical_error_m),
    ("velocity_error_m_s", |s| s.velocity_error_m_s),
    ("gps_glitching", |s| f64::from(u8::from(s.gps_glitching))),
    ("gps_rejected", |s| s.gps_rejected as f64),
    ("mode", |s| f64::from(s.mode)),
    ("armed", |s| f64::from(u8::from(s.armed))),
    ("target_north_m", |s| s.position_target_m[0]),
    ("target_east_m", |s| s.position_target_m[1]),
    ("target_down_m", |s| s.position_target_m[2]),
    ("wp_distance_m", |s| s.wp_distance_m),
    ("xtrack_error_m", |s| s.xtrack_error_m),
    ("mission_item", |s| {
        s.mission_item.map_or(f64::NAN, f64::from)
    }),
];

/// The samples of a run, one per control frame, in time order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// The samples.
    pub samples: Vec<Sample>,
}

impl Trajectory {
    /// One column of the run as a vector.
    pub fn column(&self, read: impl Fn(&Sample) -> f64) -> Vec<f64> {
        self.samples.iter().map(read).collect()
    }

    /// The run as CSV: a header line, then one line per sample. Numbers are written in the
    /// shortest form that reads back to the same `f64`, so equal runs give equal bytes.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        let headers: Vec<&str> = COLUMNS.iter().map(|(h, _)| *h).collect();
        out.push_str(&headers.join(","));
        out.push('\n');
        for sample in &self.samples {
            for (i, (_, read)) in COLUMNS.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write!(out, "{}", read(sample)).expect("writing to a String cannot fail");
            }
            out.push('\n');
        }
        out
    }
}

/// `angle` (degrees) plus the whole turn that brings it nearest to `reference`: keeps a yaw
/// trace continuous across ±180° so that metrics and plots see the motion, not the wrap.
pub fn unwrap_deg(angle: f64, reference: f64) -> f64 {
    angle + 360.0 * ((reference - angle) / 360.0).round()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_has_a_header_and_one_line_per_sample_that_reads_back() {
        let sample = Sample {
            t: 0.0025,
            target_deg: [10.0, 0.0, -0.1],
            pwm_us: [1370.5, 1370.0, 1371.0, 1369.0],
            saturated: true,
            ..Sample::default()
        };
        let csv = Trajectory {
            samples: vec![sample, sample],
        }
        .to_csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].starts_with("t_s,roll_target_deg,"));
        let fields: Vec<f64> = lines[1].split(',').map(|f| f.parse().unwrap()).collect();
        assert_eq!(fields.len(), lines[0].split(',').count());
        assert_eq!(fields[0], 0.0025);
        assert_eq!(fields[14], 1370.5);
        assert_eq!(fields[20], 1.0);
    }

    #[test]
    fn unwrap_keeps_yaw_continuous_across_the_wrap() {
        assert_eq!(unwrap_deg(-179.0, 179.0), 181.0);
        assert_eq!(unwrap_deg(179.0, -179.0), -181.0);
        assert_eq!(unwrap_deg(10.0, 0.0), 10.0);
    }
}
