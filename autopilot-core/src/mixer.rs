//! The inverse of the X mixer (eq. 14) with the saturation policy: roll and pitch first, then
//! yaw, then collective thrust.
//!
//! ```text
//!                 x (nose, forward)
//!                 ^
//!      ch3 (CW)   |    ch1 (CCW)          body frame FRD: x forward, y right, z down
//!          o      |      o                rotor i at r_i = (x_i, y_i, 0) = (l/√2)(±1, ±1, 0),
//!            \    |    /                  thrust T_i = kT Ω_i² along −z, drag reaction
//!              \  |  /                    s_i kQ Ω_i² about z (s_i = +1 for CCW seen from above)
//!   -----------  [+]  ------------> y (right)
//!              /     \
//!            /         \
//!          o             o
//!      ch2 (CCW)       ch4 (CW)
//! ```
//!
//! Servo channels follow ArduPilot's Quad-X order (docs/design.md §3): 1 front-right, 2 rear-left,
//! 3 front-left, 4 rear-right, 1 and 2 counter-clockwise. Each rotor's force about the centre is
//! `r_i × (0, 0, −T_i) = (−y_i T_i, x_i T_i, 0)`, so eq. (14) in FRD reads
//!
//! ```text
//! [ U1 ]   [   kT       kT       kT       kT    ] [ Ω1² ]
//! [ τx ] = [ −kT y1   −kT y2   −kT y3   −kT y4  ] [ Ω2² ]
//! [ τy ]   [  kT x1    kT x2    kT x3    kT x4  ] [ Ω3² ]
//! [ τz ]   [  s1 kQ    s2 kQ    s3 kQ    s4 kQ  ] [ Ω4² ]
//! ```
//!
//! The paper's own numbering (1 rear-right, 2 front-right, 3 front-left, 4 rear-left) is not
//! used anywhere in the core.

use nalgebra::{Matrix4, Vector3, Vector4};

/// Position signs (forward, right) and spin (+1 CCW seen from above) per servo channel.
const LAYOUT: [(f64, f64, f64); 4] = [
    (1.0, 1.0, 1.0),   // ch1 front-right, CCW
    (-1.0, -1.0, 1.0), // ch2 rear-left, CCW
    (1.0, -1.0, -1.0), // ch3 front-left, CW
    (-1.0, 1.0, -1.0), // ch4 rear-right, CW
];

/// Result of one mix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mix {
    /// Squared rotor speed per servo channel, (rad/s)².
    pub omega_sq: [f64; 4],
    /// Torque actually produced (after the policy cut it), N m, FRD.
    pub torque: Vector3<f64>,
    /// Collective thrust actually produced, N.
    pub thrust: f64,
    /// True when any demand had to be cut to fit the motors' range.
    pub saturated: bool,
}

/// Inverse mixer for the X quad: demands (U1, τ) to Ω² per motor within `[idle, max]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mixer {
    effectiveness: Matrix4<f64>,
    inverse: Matrix4<f64>,
    omega_sq_idle: f64,
    omega_sq_max: f64,
}

impl Mixer {
    /// Build from the rotor factors, the centre-to-motor distance and the Ω² range.
    pub fn new(kt: f64, kq: f64, arm: f64, omega_sq_idle: f64, omega_sq_max: f64) -> Mixer {
        // X frame: every rotor acts on roll and pitch through the arm's 45° projection.
        let lever = arm * std::f64::consts::FRAC_1_SQRT_2;
        let mut m = Matrix4::zeros();
        for (i, (fwd, right, spin)) in LAYOUT.iter().enumerate() {
            let (x, y) = (fwd * lever, right * lever);
            m[(0, i)] = kt;
            m[(1, i)] = -kt * y;
            m[(2, i)] = kt * x;
            m[(3, i)] = spin * kq;
        }
        // eq. (14) is invertible for any positive kT, kQ and arm.
        let inverse = m
            .try_inverse()
            .expect("X mixer is invertible for positive constants");
        Mixer {
            effectiveness: m,
            inverse,
            omega_sq_idle,
            omega_sq_max: omega_sq_max.max(omega_sq_idle),
        }
    }

    /// Forward eq. (14): (U1, τx, τy, τz) produced by the given Ω².
    pub fn forward(&self, omega_sq: &[f64; 4]) -> Vector4<f64> {
        self.effectiveness * Vector4::from_column_slice(omega_sq)
    }

    /// Largest symmetric torque about `axis` (0 roll, 1 pitch, 2 yaw) available while holding
    /// `thrust`: the smaller per-motor margin to idle or to full speed limits it.
    pub fn authority(&self, axis: usize, thrust: f64) -> f64 {
        let per_motor = thrust / (4.0 * self.effectiveness[(0, 0)]);
        let margin = (self.omega_sq_max - per_motor)
            .min(per_motor - self.omega_sq_idle)
            .max(0.0);
        let column = self.inverse.column(axis + 1);
        margin / column.iter().map(|c| c.abs()).fold(0.0, f64::max)
    }

    /// Ω² per motor for the demanded collective thrust (N) and torque (N m, FRD).
    ///
    /// Policy: roll and pitch are scaled down together if even they alone do not fit between
    /// idle and full speed; then yaw is cut to what is left; then the collective is moved (up or
    /// down) as far as needed to keep every motor inside the range. So attitude authority is
    /// kept before thrust, and no motor goes below idle while armed.
    pub fn mix(&self, thrust: f64, torque: &Vector3<f64>) -> Mix {
        self.mix_within(thrust, torque, f64::INFINITY)
    }

    /// As [`Mixer::mix`], but the collective is raised for attitude authority to `ceiling` (N)
    /// at most (ArduCopter's throttle_avg_max): past it the low motors sit at idle and the
    /// torque is what is left, so a collective asked low stays low.
    pub fn mix_within(&self, thrust: f64, torque: &Vector3<f64>, ceiling: f64) -> Mix {
        let range = self.omega_sq_max - self.omega_sq_idle;
        let col = |k: usize| -> [f64; 4] {
            let c = self.inverse.column(k);
            [c[0], c[1], c[2], c[3]]
        };
        let (rc, pc, yc) = (col(1), col(2), col(3));
        let rp: [f64; 4] = std::array::from_fn(|i| rc[i] * torque.x + pc[i] * torque.y);
        let yaw: [f64; 4] = std::array::from_fn(|i| yc[i] * torque.z);
        let spread = |v: &[f64; 4]| {
            let (lo, hi) = v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                    (l.min(*x), h.max(*x))
                });
            hi - lo
        };
        let mut saturated = false;
        let rp_scale = if spread(&rp) > range {
            saturated = true;
            range / spread(&rp)
        } else {
            1.0
        };
        let rp: [f64; 4] = rp.map(|x| x * rp_scale);
        // The spread of rp + k·yaw is convex in k: bisect for the largest k in [0, 1] that fits.
        let with_yaw = |k: f64| -> [f64; 4] { std::array::from_fn(|i| rp[i] + k * yaw[i]) };
        let yaw_scale = if spread(&with_yaw(1.0)) > range {
            saturated = true;
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if spread(&with_yaw(mid)) > range {
                    hi = mid
                } else {
                    lo = mid
                }
            }
            lo
        } else {
            1.0
        };
        let mut diff = with_yaw(yaw_scale);
        let (mut lo, mut hi) = diff
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                (l.min(*x), h.max(*x))
            });
        let wanted = thrust / (4.0 * self.effectiveness[(0, 0)]);
        let cap = (ceiling / (4.0 * self.effectiveness[(0, 0)])).max(wanted);
        if self.omega_sq_idle - lo > cap {
            // Keeping the lowest motor at idle would lift the collective past the ceiling:
            // the torque is cut to what fits above idle under it instead.
            let k = ((cap - self.omega_sq_idle) / -lo).clamp(0.0, 1.0);
            saturated = true;
            diff = diff.map(|d| d * k);
            (lo, hi) = (lo * k, hi * k);
        }
        // max-then-min: the bounds may cross by an ulp when the spread uses the whole range.
        let collective = wanted
            .max(self.omega_sq_idle - lo)
            .min(self.omega_sq_max - hi);
        if collective != wanted {
            saturated = true;
        }
        let omega_sq: [f64; 4] = std::array::from_fn(|i| {
            (collective + diff[i]).clamp(self.omega_sq_idle, self.omega_sq_max)
        });
        let out = self.forward(&omega_sq);
        Mix {
            omega_sq,
            torque: Vector3::new(out[1], out[2], out[3]),
            thrust: out[0],
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn default_mixer() -> Mixer {
        let idle = 562.5 * 1071.0 - 562_500.0;
        Mixer::new(1.52e-5, 2.48e-7, 0.267, idle, 750.0 * 750.0)
    }
    const HOVER: f64 = 1.295 * 9.81;

    #[test]
    fn unsaturated_demands_round_trip_through_eq_14() {
        let m = default_mixer();
        let tau = Vector3::new(0.3, -0.2, 0.05);
        let mix = m.mix(HOVER, &tau);
        assert!(!mix.saturated);
        assert!((mix.thrust - HOVER).abs() < 1e-9);
        assert!((mix.torque - tau).norm() < 1e-12);
    }

    #[test]
    fn a_ceiling_keeps_a_low_collective_low_and_cuts_the_torque_instead() {
        let m = default_mixer();
        // A collective at the floor with a yaw demand the motors cannot give about it: unbound,
        // the mixer lifts the collective toward hover to keep the torque.
        let tau = Vector3::new(0.0, 0.0, 0.3);
        let free = m.mix(0.7, &tau);
        assert!(free.thrust > 0.5 * HOVER, "{}", free.thrust);
        // A ceiling between the idle floor (2.4 N) and hover holds it there.
        let ceiling = 4.0;
        assert!(m.mix(0.0, &Vector3::zeros()).thrust < ceiling);
        let capped = m.mix_within(0.7, &tau, ceiling);
        assert!(capped.saturated);
        assert!((capped.thrust - ceiling).abs() < 1e-6, "{}", capped.thrust);
        assert!(capped.torque.z > 0.0 && capped.torque.z < tau.z);
        // A ceiling below the ask never lowers it.
        let hover = m.mix_within(HOVER, &Vector3::zeros(), 0.0);
        assert!((hover.thrust - HOVER).abs() < 1e-9);
    }

    #[test]
    fn motor_signs_follow_the_picture() {
        let m = default_mixer();
        let base = m.mix(HOVER, &Vector3::zeros()).omega_sq;
        let roll_right = m.mix(HOVER, &Vector3::new(0.2, 0.0, 0.0)).omega_sq;
        // Rolling right (+x) speeds up the left motors ch2, ch3 and slows the right ones.
        assert!(roll_right[1] > base[1] && roll_right[2] > base[2]);
        assert!(roll_right[0] < base[0] && roll_right[3] < base[3]);
        let nose_up = m.mix(HOVER, &Vector3::new(0.0, 0.2, 0.0)).omega_sq;
        assert!(nose_up[0] > base[0] && nose_up[2] > base[2]);
        let yaw_right = m.mix(HOVER, &Vector3::new(0.0, 0.0, 0.05)).omega_sq;
        // Yawing right (+z) speeds up the counter-clockwise rotors ch1 and ch2.
        assert!(yaw_right[0] > base[0] && yaw_right[1] > base[1]);
    }

    #[test]
    fn hover_authority_matches_the_airframe_notes() {
        let m = default_mixer();
        // docs/design.md §7: roll/pitch ±1.94 N m, yaw ±0.167 N m at hover.
        assert!(
            (m.authority(0, HOVER) - 1.94).abs() < 0.02,
            "{}",
            m.authority(0, HOVER)
        );
        assert!(
            (m.authority(2, HOVER) - 0.167).abs() < 0.003,
            "{}",
            m.authority(2, HOVER)
        );
    }

    #[test]
    fn saturation_keeps_roll_and_pitch_first_then_yaw_then_thrust() {
        let m = default_mixer();
        // Roll beyond the hover margin: the collective gives way, roll is delivered whole.
        let mix = m.mix(HOVER, &Vector3::new(2.5, 0.0, 0.0));
        assert!(mix.saturated);
        assert!((mix.torque.x - 2.5).abs() < 1e-9, "roll {}", mix.torque.x);
        // Roll plus a large yaw: roll is kept, yaw is cut.
        let mix = m.mix(HOVER, &Vector3::new(2.5, 0.0, 0.3));
        assert!((mix.torque.x - 2.5).abs() < 1e-9 && mix.torque.z < 0.3 && mix.torque.z >= 0.0);
        // An impossible roll is scaled, with no yaw left, and the motors stay in range.
        let mix = m.mix(HOVER, &Vector3::new(10.0, 0.0, 0.1));
        assert!(mix.torque.x > 2.9 && mix.torque.x < 10.0 && mix.torque.z.abs() < 1e-9);
        let idle = 562.5 * 1071.0 - 562_500.0;
        for w in mix.omega_sq {
            assert!((idle - 1e-9..=562_500.0 + 1e-9).contains(&w));
        }
    }

    #[test]
    fn zero_thrust_never_goes_below_idle() {
        let m = default_mixer();
        let mix = m.mix(0.0, &Vector3::new(0.0, 0.1, 0.0));
        let idle = 562.5 * 1071.0 - 562_500.0;
        assert!(mix.omega_sq.iter().all(|w| *w >= idle - 1e-9));
        assert!(
            (mix.torque.y - 0.1).abs() < 1e-9,
            "pitch kept at zero throttle"
        );
        assert!(mix.saturated);
    }
}
