//! ArduPilot's sensor rotations (`enum Rotation`, the values of `AHRS_ORIENTATION` and
//! `COMPASS_ORIENT`), as 3×3 matrices.
//!
//! The list and its numbers are ArduPilot's `libraries/AP_Math/rotations.h`
//! (ArduPilot/ardupilot); what each does to a vector is `Vector3::rotate` in
//! `libraries/AP_Math/vector3.cpp`: a rotation named ROLL_r_PITCH_p_YAW_y applies roll first,
//! then pitch, then yaw, `v' = Rz(y)·Ry(p)·Rx(r)·v`. ROLL_45 and ROLL_315 (42, 43) are in
//! ArduPilot's newer lists; the custom rotations (100..) have no fixed matrix and are refused.
//! The numbers are stored in parameters and sent as MAVLink's MAV_SENSOR_ORIENTATION, so they
//! never change.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// One of ArduPilot's fixed rotations. `matrix() · v` turns a vector in the sensor's axes into
/// the vehicle's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rotation(u8);

/// (number, name as in rotations.h without `ROTATION_`, roll°, pitch°, yaw°).
const TABLE: [(u8, &str, f64, f64, f64); 44] = [
    (0, "NONE", 0.0, 0.0, 0.0),
    (1, "YAW_45", 0.0, 0.0, 45.0),
    (2, "YAW_90", 0.0, 0.0, 90.0),
    (3, "YAW_135", 0.0, 0.0, 135.0),
    (4, "YAW_180", 0.0, 0.0, 180.0),
    (5, "YAW_225", 0.0, 0.0, 225.0),
    (6, "YAW_270", 0.0, 0.0, 270.0),
    (7, "YAW_315", 0.0, 0.0, 315.0),
    (8, "ROLL_180", 180.0, 0.0, 0.0),
    (9, "ROLL_180_YAW_45", 180.0, 0.0, 45.0),
    (10, "ROLL_180_YAW_90", 180.0, 0.0, 90.0),
    (11, "ROLL_180_YAW_135", 180.0, 0.0, 135.0),
    (12, "PITCH_180", 0.0, 180.0, 0.0),
    (13, "ROLL_180_YAW_225", 180.0, 0.0, 225.0),
    (14, "ROLL_180_YAW_270", 180.0, 0.0, 270.0),
    (15, "ROLL_180_YAW_315", 180.0, 0.0, 315.0),
    (16, "ROLL_90", 90.0, 0.0, 0.0),
    (17, "ROLL_90_YAW_45", 90.0, 0.0, 45.0),
    (18, "ROLL_90_YAW_90", 90.0, 0.0, 90.0),
    (19, "ROLL_90_YAW_135", 90.0, 0.0, 135.0),
    (20, "ROLL_270", 270.0, 0.0, 0.0),
    (21, "ROLL_270_YAW_45", 270.0, 0.0, 45.0),
    (22, "ROLL_270_YAW_90", 270.0, 0.0, 90.0),
    (23, "ROLL_270_YAW_135", 270.0, 0.0, 135.0),
    (24, "PITCH_90", 0.0, 90.0, 0.0),
    (25, "PITCH_270", 0.0, 270.0, 0.0),
    (26, "PITCH_180_YAW_90", 0.0, 180.0, 90.0),
    (27, "PITCH_180_YAW_270", 0.0, 180.0, 270.0),
    (28, "ROLL_90_PITCH_90", 90.0, 90.0, 0.0),
    (29, "ROLL_180_PITCH_90", 180.0, 90.0, 0.0),
    (30, "ROLL_270_PITCH_90", 270.0, 90.0, 0.0),
    (31, "ROLL_90_PITCH_180", 90.0, 180.0, 0.0),
    (32, "ROLL_270_PITCH_180", 270.0, 180.0, 0.0),
    (33, "ROLL_90_PITCH_270", 90.0, 270.0, 0.0),
    (34, "ROLL_180_PITCH_270", 180.0, 270.0, 0.0),
    (35, "ROLL_270_PITCH_270", 270.0, 270.0, 0.0),
    (36, "ROLL_90_PITCH_180_YAW_90", 90.0, 180.0, 90.0),
    (37, "ROLL_90_YAW_270", 90.0, 0.0, 270.0),
    // Named for its rounded angles; the matrix is ArduPilot's literal (below), which is
    // roll 90°, pitch 68.8°, yaw 293.3°.
    (38, "ROLL_90_PITCH_68_YAW_293", 90.0, 68.8, 293.3),
    (39, "PITCH_315", 0.0, 315.0, 0.0),
    (40, "ROLL_90_PITCH_315", 90.0, 315.0, 0.0),
    (41, "PITCH_7", 0.0, 7.0, 0.0),
    (42, "ROLL_45", 45.0, 0.0, 0.0),
    (43, "ROLL_315", 315.0, 0.0, 0.0),
];

/// ROTATION_ROLL_90_PITCH_68_YAW_293 as `Vector3::rotate` writes it out (rows).
const ROLL_90_PITCH_68_YAW_293: [[f64; 3]; 3] = [
    [
        0.143_038_972_312_237_47,
        0.368_776_486_503_203_8,
        -0.918_446_381_343_087_1,
    ],
    [
        -0.332_132_777_796_647_4,
        -0.856_289_421_466_418_8,
        -0.395_545_502_562_965_2,
    ],
    [-0.932_323_801_215_512_2, 0.361_624_570_082_092_4, 0.0],
];

impl Rotation {
    pub const NONE: Rotation = Rotation(0);
    pub const YAW_90: Rotation = Rotation(2);
    pub const YAW_180: Rotation = Rotation(4);
    pub const YAW_270: Rotation = Rotation(6);
    pub const ROLL_180: Rotation = Rotation(8);
    pub const ROLL_180_YAW_90: Rotation = Rotation(10);
    pub const PITCH_180: Rotation = Rotation(12);

    /// Every rotation, in ArduPilot's order.
    pub fn all() -> impl Iterator<Item = Rotation> {
        TABLE.iter().map(|e| Rotation(e.0))
    }

    /// The rotation with ArduPilot's number (`AHRS_ORIENTATION` value).
    pub fn from_number(n: i64) -> Option<Rotation> {
        TABLE
            .iter()
            .find(|e| i64::from(e.0) == n)
            .map(|e| Rotation(e.0))
    }

    /// The rotation by name: `ROTATION_ROLL_180`, `ROLL_180` or ArduPilot's parameter-doc
    /// spelling `Roll180`, any case.
    pub fn from_name(name: &str) -> Option<Rotation> {
        let key = |s: &str| -> String {
            let s = s.to_ascii_uppercase();
            let s = s.strip_prefix("ROTATION_").unwrap_or(&s).to_string();
            s.replace('_', "")
        };
        let wanted = key(name);
        TABLE
            .iter()
            .find(|e| key(e.1) == wanted)
            .map(|e| Rotation(e.0))
    }

    /// ArduPilot's number.
    pub fn number(self) -> u8 {
        self.0
    }

    /// The name in rotations.h without the `ROTATION_` prefix.
    pub fn name(self) -> &'static str {
        TABLE[usize::from(self.0)].1
    }

    /// Sensor axes → vehicle axes.
    pub fn matrix(self) -> Matrix3<f64> {
        let (n, _, roll, pitch, yaw) = TABLE[usize::from(self.0)];
        if n == 38 {
            let m = ROLL_90_PITCH_68_YAW_293;
            return Matrix3::from_fn(|r, c| m[r][c]);
        }
        let m =
            Rotation3::from_euler_angles(roll.to_radians(), pitch.to_radians(), yaw.to_radians())
                .into_inner();
        // The right-angle entries are exactly 0 and ±1 in ArduPilot's swaps and negations:
        // round away the 1e-16 that cos(90°) leaves, so a reading maps bit for bit.
        m.map(|x| {
            let r = x.round();
            if (x - r).abs() < 1e-12 { r } else { x }
        })
    }

    /// `matrix() · v`.
    pub fn rotate(self, v: [f64; 3]) -> [f64; 3] {
        let r = self.matrix() * Vector3::from(v);
        [r.x, r.y, r.z]
    }

    /// Vehicle axes → sensor axes (what a simulator feeds a rotated chip).
    pub fn rotate_inverse(self, v: [f64; 3]) -> [f64; 3] {
        let r = self.matrix().transpose() * Vector3::from(v);
        [r.x, r.y, r.z]
    }
}

impl std::fmt::Display for Rotation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.name(), self.0)
    }
}
