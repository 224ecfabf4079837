//! Each of ArduPilot's rotations maps the axes as ArduPilot's `Vector3::rotate` does.
//!
//! `ardupilot_rotate` below is a transcription of the swaps and negations of `rotate()` in
//! ArduPilot/ardupilot `libraries/AP_Math/vector3.cpp`, case by case, independent of the
//! Euler-angle construction `Rotation::matrix` uses: a wrong angle, order or sign in the table
//! shows up as a mismatch here.

use kestrel_linux_board::Rotation;

const H: f64 = std::f64::consts::FRAC_1_SQRT_2;

fn ardupilot_rotate(n: u8, v: [f64; 3]) -> [f64; 3] {
    let [mut x, mut y, mut z] = v;
    let mut tmp;
    // Shorthands for the steps ArduPilot chains.
    macro_rules! roll90 {
        () => {{
            tmp = z;
            z = y;
            y = -tmp;
        }};
    }
    macro_rules! roll270 {
        () => {{
            tmp = z;
            z = -y;
            y = tmp;
        }};
    }
    macro_rules! yaw45 {
        () => {{
            tmp = H * (x - y);
            y = H * (x + y);
            x = tmp;
        }};
    }
    macro_rules! yaw90 {
        () => {{
            tmp = x;
            x = -y;
            y = tmp;
        }};
    }
    macro_rules! yaw135 {
        () => {{
            tmp = -H * (x + y);
            y = H * (x - y);
            x = tmp;
        }};
    }
    macro_rules! pitch90 {
        () => {{
            tmp = z;
            z = -x;
            x = tmp;
        }};
    }
    macro_rules! pitch270 {
        () => {{
            tmp = z;
            z = x;
            x = -tmp;
        }};
    }
    macro_rules! pitch315 {
        () => {{
            tmp = H * (x - z);
            z = H * (x + z);
            x = tmp;
        }};
    }
    match n {
        0 => {}
        1 => yaw45!(),
        2 => yaw90!(),
        3 => yaw135!(),
        4 => {
            x = -x;
            y = -y;
        }
        5 => {
            tmp = H * (y - x);
            y = -H * (x + y);
            x = tmp;
        }
        6 => {
            tmp = x;
            x = y;
            y = -tmp;
        }
        7 => {
            tmp = H * (x + y);
            y = H * (y - x);
            x = tmp;
        }
        8 => {
            y = -y;
            z = -z;
        }
        9 => {
            tmp = H * (x + y);
            y = H * (x - y);
            x = tmp;
            z = -z;
        }
        10 | 27 => {
            tmp = x;
            x = y;
            y = tmp;
            z = -z;
        }
        11 => {
            tmp = H * (y - x);
            y = H * (y + x);
            x = tmp;
            z = -z;
        }
        12 => {
            x = -x;
            z = -z;
        }
        13 => {
            tmp = -H * (x + y);
            y = H * (y - x);
            x = tmp;
            z = -z;
        }
        14 | 26 => {
            tmp = x;
            x = -y;
            y = -tmp;
            z = -z;
        }
        15 => {
            tmp = H * (x - y);
            y = -H * (x + y);
            x = tmp;
            z = -z;
        }
        16 => roll90!(),
        17 => {
            roll90!();
            yaw45!();
        }
        18 => {
            roll90!();
            yaw90!();
        }
        19 => {
            roll90!();
            yaw135!();
        }
        20 => roll270!(),
        21 => {
            roll270!();
            yaw45!();
        }
        22 => {
            roll270!();
            yaw90!();
        }
        23 => {
            roll270!();
            yaw135!();
        }
        24 => pitch90!(),
        25 => pitch270!(),
        28 => {
            roll90!();
            pitch90!();
        }
        29 => {
            y = -y;
            z = -z;
            pitch90!();
        }
        30 => {
            roll270!();
            pitch90!();
        }
        31 => {
            roll90!();
            x = -x;
            z = -z;
        }
        32 => {
            roll270!();
            x = -x;
            z = -z;
        }
        33 => {
            roll90!();
            pitch270!();
        }
        34 => {
            y = -y;
            z = -z;
            pitch270!();
        }
        35 => {
            roll270!();
            pitch270!();
        }
        36 => {
            roll90!();
            x = -x;
            z = -z;
            yaw90!();
        }
        37 => {
            roll90!();
            tmp = x;
            x = y;
            y = -tmp;
        }
        38 => {
            let (tx, ty, tz) = (x, y, z);
            x = 0.143_038_972_312_237_47 * tx + 0.368_776_486_503_203_8 * ty
                - 0.918_446_381_343_087_1 * tz;
            y = -0.332_132_777_796_647_4 * tx
                - 0.856_289_421_466_418_8 * ty
                - 0.395_545_502_562_965_2 * tz;
            z = -0.932_323_801_215_512_2 * tx + 0.361_624_570_082_092_4 * ty;
        }
        39 => pitch315!(),
        40 => {
            roll90!();
            pitch315!();
        }
        41 => {
            let (s, c) = (0.121_869_343_405_147_48, 0.992_546_151_641_322);
            let (tx, tz) = (x, z);
            x = c * tx + s * tz;
            z = -s * tx + c * tz;
        }
        42 => {
            tmp = H * (y - z);
            z = H * (y + z);
            y = tmp;
        }
        43 => {
            tmp = H * (y + z);
            z = H * (z - y);
            y = tmp;
        }
        _ => panic!("no rotation {n}"),
    }
    [x, y, z]
}

#[test]
fn every_rotation_maps_the_axes_as_ardupilots_rotate() {
    let inputs = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.3, -1.7, 9.81],
    ];
    let mut n = 0;
    for r in Rotation::all() {
        for v in inputs {
            let ours = r.rotate(v);
            let theirs = ardupilot_rotate(r.number(), v);
            for i in 0..3 {
                assert!(
                    (ours[i] - theirs[i]).abs() < 1e-9,
                    "{r}: {v:?} → ours {ours:?}, ArduPilot {theirs:?}"
                );
            }
        }
        n += 1;
    }
    assert_eq!(n, 44, "ROTATION_NONE..ROTATION_ROLL_315");
}

#[test]
fn a_few_by_hand_from_the_ardupilot_source() {
    // ROTATION_YAW_90: tmp = x; x = -y; y = tmp.
    assert_eq!(Rotation::YAW_90.rotate([1.0, 2.0, 3.0]), [-2.0, 1.0, 3.0]);
    // ROTATION_ROLL_180: y = -y; z = -z. A chip lying top up (reads +g on Z) in FRD.
    assert_eq!(Rotation::ROLL_180.rotate([0.0, 0.0, 9.8]), [0.0, 0.0, -9.8]);
    // ROTATION_PITCH_90: tmp = z; z = -x; x = tmp.
    let p90 = Rotation::from_name("PITCH_90").unwrap();
    assert_eq!(p90.rotate([1.0, 2.0, 3.0]), [3.0, 2.0, -1.0]);
    // ROTATION_ROLL_180_YAW_90 and ROTATION_PITCH_180_YAW_270 are one case in rotate().
    let a = Rotation::from_number(10).unwrap().matrix();
    let b = Rotation::from_number(27).unwrap().matrix();
    assert_eq!(a, b);
}

#[test]
fn rotations_are_proper_and_the_inverse_undoes_them() {
    for r in Rotation::all() {
        let m = r.matrix();
        assert!((m.determinant() - 1.0).abs() < 1e-9, "{r}");
        assert!(
            (m * m.transpose() - nalgebra::Matrix3::identity()).norm() < 1e-9,
            "{r}"
        );
        let v = [0.2, -0.4, 0.9];
        let back = r.rotate_inverse(r.rotate(v));
        for i in 0..3 {
            assert!((back[i] - v[i]).abs() < 1e-12, "{r}");
        }
    }
}

#[test]
fn names_numbers_and_ardupilots_parameter_spelling_agree() {
    for r in Rotation::all() {
        assert_eq!(Rotation::from_name(r.name()), Some(r));
        assert_eq!(
            Rotation::from_name(&format!("ROTATION_{}", r.name())),
            Some(r)
        );
        assert_eq!(Rotation::from_number(i64::from(r.number())), Some(r));
    }
    // AHRS_ORIENTATION's @Values spelling.
    assert_eq!(
        Rotation::from_name("Roll180Yaw90"),
        Some(Rotation::ROLL_180_YAW_90)
    );
    assert_eq!(Rotation::from_number(44), None);
    assert_eq!(
        Rotation::from_number(100),
        None,
        "ROTATION_CUSTOM has no fixed matrix"
    );
    assert_eq!(Rotation::from_name("ROLL_181"), None);
}

#[test]
fn the_literal_rotation_38_is_roll_90_pitch_68_8_yaw_293_3() {
    // ArduPilot writes ROTATION_ROLL_90_PITCH_68_YAW_293 as a literal matrix; it is the
    // Euler turn its unrounded angles give.
    let m = Rotation::from_number(38).unwrap().matrix();
    let e = nalgebra::Rotation3::from_euler_angles(
        90f64.to_radians(),
        68.8f64.to_radians(),
        293.3f64.to_radians(),
    );
    assert!((m - e.into_inner()).abs().max() < 1e-4, "{m}");
}
