//! Robustness of one attitude axis from its linearised, sampled loop: peak sensitivity Ms,
//! gain and phase margins, and closed-loop stability.
//!
//! The plant of eq. (22) with the arm folded into the torque, plus the yaw axis' rotor
//! reaction lead (`autopilot_core::design::yaw_lag`): `y/u = (1 + a s) / (I s² (τ_m s + 1))`,
//! discretised exactly under the zero-order hold of one control period `T`. The controller is
//! the feedback part of eq. (23) as the core runs it each period: `Kp e + Ki Σ e T − Kd ẏ −
//! Kd2 ÿ`, with `ÿ` the backward difference of the rate through the first-order low-pass of
//! `ATC_ACC_FLT_HZ`. (The set-point weight and the feed-forward act outside the loop, so they
//! do not change it.) Six states: angle, rate, motor lag; integrator, previous rate, filter.
//!
//! The loop is broken at the torque command: `L(z) = −K (zI − A)⁻¹ B`, evaluated on the unit
//! circle `z = e^{jωT}` up to the Nyquist frequency; `S = 1 / (1 + L)`.

use autopilot_core::design::AxisGains;
use nalgebra::{Complex, Matrix4, Matrix6, RowVector6, Vector6};
use serde::Serialize;

/// The linearised loop of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopModel {
    /// Inertia about the axis, kg m².
    pub inertia: f64,
    /// Motor time constant of eq. (21), s.
    pub tau_m: f64,
    /// Lead of the rotor spin-up reaction (yaw only; 0 on roll and pitch), s.
    pub lead_s: f64,
    /// Control period, s.
    pub period_s: f64,
    /// Cut-off of the angular-acceleration filter, Hz.
    pub accel_filter_hz: f64,
}

/// Robustness figures of one loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Margins {
    /// The closed loop's poles are inside the unit circle.
    pub stable: bool,
    /// Peak sensitivity `max |S(e^{jωT})|`.
    pub peak_sensitivity: f64,
    /// Smallest change of the loop gain, up or down, that makes the loop unstable, dB
    /// (`None` if the phase never crosses −180°).
    pub gain_margin_db: Option<f64>,
    /// Smallest phase margin over the gain crossovers, degrees (`None` without a crossover).
    pub phase_margin_deg: Option<f64>,
    /// Lowest gain crossover frequency, rad/s.
    pub crossover_rad_s: Option<f64>,
}

/// Frequencies of the grid, log-spaced from [`LOWEST_RAD_S`] to just below Nyquist.
const GRID: usize = 600;
/// Lowest frequency of the grid, rad/s.
const LOWEST_RAD_S: f64 = 0.1;

/// The loop's matrices: `z' = A z + B u`, the controller's command `u = K z`.
struct Sampled {
    a: Matrix6<f64>,
    b: Vector6<f64>,
    k: RowVector6<f64>,
}

impl LoopModel {
    fn sampled(&self, g: &AxisGains) -> Sampled {
        let (i, tau, lead, t) = (self.inertia, self.tau_m, self.lead_s, self.period_s);
        // Continuous plant, states [y, ẏ, w] (w the lagged torque), with the lead on w.
        let mut m = Matrix4::zeros();
        m[(0, 1)] = 1.0;
        m[(1, 2)] = (1.0 - lead / tau) / i;
        m[(1, 3)] = lead / (tau * i);
        m[(2, 2)] = -1.0 / tau;
        m[(2, 3)] = 1.0 / tau;
        // Zero-order hold: exp of the augmented matrix gives Ad and Bd at once.
        let e = (m * t).exp();
        // The filter of `autopilot_core::filter::Derivative`: gain dt / (RC + dt).
        let rc = 1.0 / (std::f64::consts::TAU * self.accel_filter_hz);
        let f = t / (rc + t);
        let mut a = Matrix6::zeros();
        a.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&e.fixed_view::<3, 3>(0, 0));
        a[(3, 0)] = -g.ki * t; // integrator: I_k = I_(k−1) + Ki (0 − y_k) T
        a[(3, 3)] = 1.0;
        a[(4, 1)] = 1.0; // the rate remembered for the next difference
        a[(5, 1)] = f / t; // filter: v_k = (1 − f) v_(k−1) + f (ẏ_k − ẏ_(k−1)) / T
        a[(5, 4)] = -f / t;
        a[(5, 5)] = 1.0 - f;
        let mut b = Vector6::zeros();
        b.fixed_rows_mut::<3>(0)
            .copy_from(&e.fixed_view::<3, 1>(0, 3));
        // u_k = Kp e + I_k − Kd ẏ − Kd2 v_k, written on the states before this period's update.
        let k = RowVector6::new(
            -(g.kp + g.ki * t),
            -(g.kd + g.kd2 * f / t),
            0.0,
            1.0,
            g.kd2 * f / t,
            -g.kd2 * (1.0 - f),
        );
        Sampled { a, b, k }
    }

    /// The loop transfer `L(e^{jωT})` at the frequencies `w` (rad/s).
    pub fn loop_response(&self, g: &AxisGains, w: &[f64]) -> Vec<Complex<f64>> {
        let s = self.sampled(g);
        let a = s.a.map(|v| Complex::new(v, 0.0));
        let b = s.b.map(|v| Complex::new(v, 0.0));
        let k = s.k.map(|v| Complex::new(v, 0.0));
        w.iter()
            .map(|&wi| {
                let z = Complex::from_polar(1.0, wi * self.period_s);
                let m = Matrix6::from_diagonal_element(z) - a;
                let x = m.lu().solve(&b).unwrap_or_else(Vector6::zeros);
                -(k * x)[0]
            })
            .collect()
    }

    /// Stability, Ms and the margins of the loop with gains `g`.
    pub fn margins(&self, g: &AxisGains) -> Margins {
        let s = self.sampled(g);
        let closed = s.a + s.b * s.k;
        let stable = closed
            .complex_eigenvalues()
            .iter()
            .all(|p| p.norm() < 1.0 - 1e-9);
        let nyquist = std::f64::consts::PI / self.period_s;
        let ratio = (0.999 * nyquist / LOWEST_RAD_S).powf(1.0 / (GRID - 1) as f64);
        let w: Vec<f64> = (0..GRID)
            .map(|k| LOWEST_RAD_S * ratio.powi(k as i32))
            .collect();
        let l = self.loop_response(g, &w);
        let peak_sensitivity = l
            .iter()
            .map(|v| 1.0 / (Complex::new(1.0, 0.0) + v).norm())
            .fold(0.0, f64::max);
        let phase = unwrapped_phase_deg(&l);
        let gain: Vec<f64> = l.iter().map(|v| v.norm()).collect();
        let mut gain_margin_db: Option<f64> = None;
        let mut phase_margin_deg: Option<f64> = None;
        let mut crossover_rad_s: Option<f64> = None;
        for k in 1..w.len() {
            // Phase crossing of −180° (mod 360°): how far the gain is from 1 there.
            let (p0, p1) = (phase[k - 1] + 180.0, phase[k] + 180.0);
            if (p0 / 360.0).floor() != (p1 / 360.0).floor() {
                let db = (20.0 * gain[k].log10()).abs();
                gain_margin_db = Some(gain_margin_db.map_or(db, |m| m.min(db)));
            }
            // Gain crossover: the phase's distance from −180° there.
            if (gain[k - 1] - 1.0).signum() != (gain[k] - 1.0).signum() {
                let pm = (phase[k] + 180.0).rem_euclid(360.0);
                let pm = if pm > 180.0 { pm - 360.0 } else { pm };
                phase_margin_deg = Some(phase_margin_deg.map_or(pm, |m| m.min(pm)));
                crossover_rad_s.get_or_insert(w[k]);
            }
        }
        Margins {
            stable,
            peak_sensitivity,
            gain_margin_db,
            phase_margin_deg,
            crossover_rad_s,
        }
    }
}

/// The phase of `l` in degrees, continuous along the grid (no jumps of 360°).
fn unwrapped_phase_deg(l: &[Complex<f64>]) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(l.len());
    for v in l {
        let raw = v.arg().to_degrees();
        let p = match out.last() {
            Some(&prev) => raw + 360.0 * ((prev - raw) / 360.0).round(),
            None => raw,
        };
        out.push(p);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use autopilot_core::design;

    fn roll() -> LoopModel {
        LoopModel {
            inertia: 15.19e-3,
            tau_m: 0.26,
            lead_s: 0.0,
            period_s: 1.0 / 400.0,
            accel_filter_hz: 100.0,
        }
    }

    #[test]
    fn the_default_design_is_stable_with_sensible_margins() {
        let g = design::modified_pid(15.19e-3, 0.26, design::ROLL_PITCH_POLES);
        let m = roll().margins(&g);
        assert!(m.stable, "{m:?}");
        assert!(
            m.peak_sensitivity > 1.0 && m.peak_sensitivity < 3.0,
            "{m:?}"
        );
        assert!(m.phase_margin_deg.unwrap() > 20.0, "{m:?}");
        assert!(m.gain_margin_db.unwrap() > 3.0, "{m:?}");
    }

    #[test]
    fn too_much_gain_is_unstable() {
        let g = design::modified_pid(15.19e-3, 0.26, design::ROLL_PITCH_POLES);
        let hot = AxisGains {
            kp: 30.0 * g.kp,
            ki: 30.0 * g.ki,
            kd: 30.0 * g.kd,
            kd2: 30.0 * g.kd2,
        };
        assert!(!roll().margins(&hot).stable);
    }

    #[test]
    fn low_frequency_loop_gain_follows_the_triple_integrator() {
        // Far below every corner, L ≈ Ki / (I s³): the gain falls 60 dB per decade.
        let g = design::modified_pid(15.19e-3, 0.26, design::ROLL_PITCH_POLES);
        let l = roll().loop_response(&g, &[0.01, 0.1]);
        let ratio = l[0].norm() / l[1].norm();
        assert!((ratio / 1000.0 - 1.0).abs() < 0.05, "{ratio}");
        let expect = g.ki / (15.19e-3 * 0.01f64.powi(3));
        assert!((l[0].norm() / expect - 1.0).abs() < 0.05);
    }
}
