//! The air around the vehicle and the hand that pushes it: steady wind, discrete gusts,
//! Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797 low-altitude model) and scheduled
//! disturbance forces and torques. All randomness comes from the plant's seed.

use nalgebra::Vector3;
use serde::Deserialize;

use crate::noise::Noise;

/// Turbulence severity (MIL-F-8785C wind speed at 20 ft: light 15 kt, moderate 30 kt, severe 45 kt).
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Turbulence {
    /// No turbulence.
    #[default]
    Off,
    /// W20 = 15 kt.
    Light,
    /// W20 = 30 kt.
    Moderate,
    /// W20 = 45 kt.
    Severe,
}

impl Turbulence {
    /// Wind speed at 20 ft that sets the intensities, m/s.
    fn w20(self) -> f64 {
        const KNOT: f64 = 0.514_444;
        match self {
            Turbulence::Off => 0.0,
            Turbulence::Light => 15.0 * KNOT,
            Turbulence::Moderate => 30.0 * KNOT,
            Turbulence::Severe => 45.0 * KNOT,
        }
    }
}

/// A discrete "1 − cosine" gust that rises and falls back over its duration.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gust {
    /// Start, s.
    pub at_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Peak speed added to the mean wind, m/s.
    pub amplitude: f64,
    /// Direction it blows from, degrees clockwise from north; default: the mean wind's.
    #[serde(default)]
    pub from_deg: Option<f64>,
}

/// Wind configuration.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    /// Mean wind speed, m/s.
    pub speed: f64,
    /// Direction the mean wind blows from, degrees clockwise from north (meteorological).
    pub from_deg: f64,
    /// Scheduled gusts.
    pub gusts: Vec<Gust>,
    /// Turbulence severity.
    pub turbulence: Turbulence,
}

/// Unit vector the wind blows toward, NED, for a meteorological "from" direction.
fn toward(from_deg: f64) -> Vector3<f64> {
    let a = from_deg.to_radians();
    Vector3::new(-a.cos(), -a.sin(), 0.0)
}

/// Dryden forming filters for the three turbulence components.
///
/// u (along the mean wind): `σ_u √(2T_u) / (1 + T_u s)`; v (across) and w (down):
/// `σ √T (1 + √3 T s) / (1 + T s)²`, with `T = L / V`. Both gains give output variance σ² for
/// unit-intensity white noise (the integrals are in the tests).
#[derive(Debug, Clone)]
struct Dryden {
    u: f64,
    /// (z, ż) of the second-order filters for v and w.
    v: [f64; 2],
    w: [f64; 2],
    /// Filter coefficients with the height and step they were computed for (exp, powf and
    /// sqrt are the costly part; the scales vary slowly with height).
    cached: Option<(f64, f64, Coefficients)>,
}

/// Discrete coefficients of the three forming filters for one height, airspeed and step.
#[derive(Debug, Clone, Copy)]
struct Coefficients {
    /// u: x ← a·x + gain·n (exact discretisation of the first-order filter).
    a: f64,
    u_gain: f64,
    v: SecondOrder,
    w: SecondOrder,
}

/// One Euler-Maruyama step of `σ√T (1 + √3 T s)/(1 + T s)²` (dt ≪ T, so first order is ample).
#[derive(Debug, Clone, Copy)]
struct SecondOrder {
    /// σ√T/√dt: unit white noise sampled at dt.
    white_gain: f64,
    two_t: f64,
    inv_t2: f64,
    sqrt3_t: f64,
}

impl SecondOrder {
    fn new(sigma: f64, t: f64, dt: f64) -> Self {
        SecondOrder {
            white_gain: sigma * t.sqrt() / dt.sqrt(),
            two_t: 2.0 * t,
            inv_t2: 1.0 / (t * t),
            sqrt3_t: 3f64.sqrt() * t,
        }
    }

    fn step(&self, x: &mut [f64; 2], dt: f64, n: f64) -> f64 {
        let z_ddot = (self.white_gain * n - x[0] - self.two_t * x[1]) * self.inv_t2;
        x[0] += dt * x[1];
        x[1] += dt * z_ddot;
        x[0] + self.sqrt3_t * x[1]
    }
}

impl Dryden {
    fn new() -> Self {
        Dryden {
            u: 0.0,
            v: [0.0; 2],
            w: [0.0; 2],
            cached: None,
        }
    }

    fn coefficients(&mut self, dt: f64, v_air: f64, h: f64, w20: f64) -> Coefficients {
        // Refresh when the height moved by more than 10 cm or the step changed.
        if let Some((at, step, c)) = self.cached
            && (at - h).abs() < 0.1
            && step == dt
        {
            return c;
        }
        let (sigma_uv, sigma_w, l_uv, l_w) = low_altitude_scales(h, w20);
        let v_air = v_air.max(1.0); // frozen-field model: a hovering vehicle still sees the field pass
        let (t_u, t_w) = (l_uv / v_air, l_w / v_air);
        let a = (-dt / t_u).exp();
        let c = Coefficients {
            a,
            u_gain: sigma_uv * (1.0 - a * a).sqrt(),
            v: SecondOrder::new(sigma_uv, t_u, dt),
            w: SecondOrder::new(sigma_w, t_w, dt),
        };
        self.cached = Some((h, dt, c));
        c
    }

    /// Advances by `dt` at airspeed `v_air` and height `h` above ground; returns (u, v, w), m/s.
    fn step(&mut self, rng: &mut Noise, dt: f64, v_air: f64, h: f64, w20: f64) -> [f64; 3] {
        let c = self.coefficients(dt, v_air, h, w20);
        let n = [rng.gaussian(), rng.gaussian(), rng.gaussian()];
        self.u = c.a * self.u + c.u_gain * n[0];
        let v = c.v.step(&mut self.v, dt, n[1]);
        let w = c.w.step(&mut self.w, dt, n[2]);
        [self.u, v, w]
    }
}

/// MIL-HDBK-1797 low-altitude intensities and scale lengths, SI (the model is in feet).
/// Returns (σ_u = σ_v, σ_w, L_u = L_v, L_w) for the time constants above.
fn low_altitude_scales(h: f64, w20: f64) -> (f64, f64, f64, f64) {
    const FT: f64 = 0.3048;
    let h_ft = (h / FT).clamp(10.0, 1000.0);
    let k = 0.177 + 0.000_823 * h_ft;
    let sigma_w = 0.1 * w20;
    let sigma_uv = sigma_w / k.powf(0.4);
    let l_uv = h_ft / k.powf(1.2) * FT;
    (sigma_uv, sigma_w, l_uv, h_ft * FT)
}

/// The wind field seen by the vehicle.
#[derive(Debug, Clone)]
pub struct Wind {
    config: WindConfig,
    mean: Vector3<f64>,
    /// Turbulence axes: along the mean wind and across it (horizontal).
    along: Vector3<f64>,
    across: Vector3<f64>,
    /// Direction each gust blows toward (precomputed: `at` runs every physics step).
    gust_dirs: Vec<Vector3<f64>>,
    dryden: Dryden,
    turbulence: Vector3<f64>,
    /// Time not yet taken into the turbulence, s.
    pending: f64,
}

/// The turbulence is stepped (and held) every this much time. The forming filters' corners
/// `V/L` sit below 7 rad/s even at the model's 10 ft floor in a 20 m/s wind, so what a 100 Hz
/// update leaves out, the spectra's tails above 50 Hz (`3/(π T ω)` of the variance), is under
/// 2 % there and about 0.1 % at 20 m in 8 m/s; it costs a quarter of the draws of 400 Hz frames.
const TURBULENCE_STEP_S: f64 = 0.01;

impl Wind {
    /// A wind field from its configuration.
    pub fn new(config: WindConfig) -> Self {
        let along = if config.speed > 0.0 {
            toward(config.from_deg)
        } else {
            Vector3::x()
        };
        Wind {
            mean: toward(config.from_deg) * config.speed,
            along,
            across: Vector3::new(-along.y, along.x, 0.0),
            gust_dirs: config
                .gusts
                .iter()
                .map(|g| toward(g.from_deg.unwrap_or(config.from_deg)))
                .collect(),
            config,
            dryden: Dryden::new(),
            turbulence: Vector3::zeros(),
            pending: 0.0,
        }
    }

    /// Advances the turbulence by `dt` at height `h` above ground (m); it moves in steps of
    /// 10 ms (or `dt`, if longer).
    pub fn advance(&mut self, rng: &mut Noise, dt: f64, h: f64) {
        if self.config.turbulence == Turbulence::Off {
            return;
        }
        self.pending += dt;
        if self.pending < TURBULENCE_STEP_S - 1e-9 {
            return;
        }
        let w20 = self.config.turbulence.w20();
        let [u, v, w] = self
            .dryden
            .step(rng, self.pending, self.config.speed, h, w20);
        self.pending = 0.0;
        self.turbulence = self.along * u + self.across * v + Vector3::new(0.0, 0.0, w);
    }

    /// Wind velocity at time `t`, NED, m/s.
    pub fn at(&self, t: f64) -> Vector3<f64> {
        let mut wind = self.mean + self.turbulence;
        for (g, dir) in self.config.gusts.iter().zip(&self.gust_dirs) {
            let x = (t - g.at_s) / g.duration_s;
            if (0.0..=1.0).contains(&x) {
                wind += dir * (g.amplitude * 0.5 * (1.0 - (2.0 * std::f64::consts::PI * x).cos()));
            }
        }
        wind
    }
}

/// A scheduled push: a torque and/or force applied over an interval (the paper's push by hand,
/// Fig. 10, or a torque step when it never ends).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Start, s.
    pub at_s: f64,
    /// Duration, s; absent: until the end of the run.
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Torque about the centre of gravity, body FRD, N m (A_p, A_q, A_r of eq. 15).
    #[serde(default)]
    pub torque_nm: [f64; 3],
    /// Force, NED, N.
    #[serde(default)]
    pub force_n: [f64; 3],
}

impl Disturbance {
    /// Whether it acts at time `t`.
    pub fn active(&self, t: f64) -> bool {
        t >= self.at_s && self.duration_s.is_none_or(|d| t < self.at_s + d)
    }
}

/// Sum of the disturbances active at `t`: (force NED, torque body).
pub fn disturbance_at(list: &[Disturbance], t: f64) -> (Vector3<f64>, Vector3<f64>) {
    list.iter()
        .filter(|d| d.active(t))
        .fold((Vector3::zeros(), Vector3::zeros()), |(f, tq), d| {
            (
                f + Vector3::from(d.force_n),
                tq + Vector3::from(d.torque_nm),
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wind_from_the_west_blows_east() {
        let w = Wind::new(WindConfig {
            speed: 8.0,
            from_deg: 270.0,
            ..Default::default()
        });
        let v = w.at(0.0);
        assert!((v.y - 8.0).abs() < 1e-12 && v.x.abs() < 1e-12, "{v}");
    }

    #[test]
    fn gust_rises_to_its_amplitude_and_falls_back() {
        let w = Wind::new(WindConfig {
            speed: 0.0,
            from_deg: 0.0,
            gusts: vec![Gust {
                at_s: 1.0,
                duration_s: 2.0,
                amplitude: 5.0,
                from_deg: Some(0.0),
            }],
            turbulence: Turbulence::Off,
        });
        assert_eq!(w.at(0.5).norm(), 0.0);
        assert!(
            (w.at(2.0).x + 5.0).abs() < 1e-12,
            "peak mid-gust, blowing south"
        );
        assert!(w.at(3.0).norm() < 1e-12);
    }

    #[test]
    fn dryden_components_have_the_standard_intensity() {
        // Moderate turbulence at 10 m in an 8 m/s wind, many correlation times at 400 Hz.
        let (sigma_uv, sigma_w, _, _) = low_altitude_scales(10.0, Turbulence::Moderate.w20());
        let mut wind = Wind::new(WindConfig {
            speed: 8.0,
            from_deg: 0.0,
            gusts: vec![],
            turbulence: Turbulence::Moderate,
        });
        let mut rng = Noise::stream(7, 0);
        let n = 2_000_000;
        let mut sum_sq = Vector3::zeros();
        for _ in 0..n {
            wind.advance(&mut rng, 0.0025, 10.0);
            let t = wind.turbulence;
            sum_sq += t.component_mul(&t);
        }
        let rms = (sum_sq / n as f64).map(f64::sqrt);
        // u is along north here (wind from 0° blows south: along = −x).
        for (got, want) in [(rms.x, sigma_uv), (rms.y, sigma_uv), (rms.z, sigma_w)] {
            assert!((got / want - 1.0).abs() < 0.12, "rms {got} vs sigma {want}");
        }
    }

    #[test]
    fn disturbance_windows() {
        let d = [Disturbance {
            at_s: 1.0,
            duration_s: Some(0.1),
            torque_nm: [0.5, 0.0, 0.0],
            force_n: [0.0; 3],
        }];
        assert_eq!(disturbance_at(&d, 0.99).1.x, 0.0);
        assert_eq!(disturbance_at(&d, 1.05).1.x, 0.5);
        assert_eq!(disturbance_at(&d, 1.1).1.x, 0.0);
    }
}
