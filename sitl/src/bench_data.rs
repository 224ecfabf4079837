//! `sitl bench-data`: what a propeller bench would measure on an airframe, as CSV — for tests of
//! `sitl calibrate` and to show users the format.
//!
//! - Static sweep `pwm_us,rpm,thrust_g,torque_nmm`: steady rotor speed (eq. 16), thrust kT·Ω²
//!   in grams-force and reaction torque kQ·Ω² in N·mm, PWM from below the start threshold
//!   (the motor stopped) to the top of the range.
//! - Step log `t_s,pwm_us,rpm`: the four motors stepped together up through `ranges` duty-cycle
//!   ranges and back down on the plant's test bench, the rotor speed sampled as a tachometer
//!   would (each range is stepped once each way per cycle).
//!
//! Noise is multiplicative Gaussian (`noise` = 1σ relative), seeded.

use std::fmt::Write as _;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::{Airframe, Plant, PlantOptions};

const RPM_PER_RAD_S: f64 = 60.0 / (2.0 * std::f64::consts::PI);

/// How the bench measurements are taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchDataOptions {
    /// Relative measurement noise, 1σ (0.02 = 2 %).
    pub noise: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// PWM spacing of the static sweep, µs.
    pub sweep_step_us: f64,
    /// Number of duty-cycle ranges of the step log (the paper used ten).
    pub ranges: usize,
    /// Tachometer sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Up-and-down sweeps through the ranges (repeats average the noise out).
    pub cycles: usize,
}

impl Default for BenchDataOptions {
    fn default() -> Self {
        BenchDataOptions {
            noise: 0.0,
            seed: 0,
            sweep_step_us: 10.0,
            ranges: 10,
            sample_rate_hz: 1000.0,
            cycles: 3,
        }
    }
}

struct Noise {
    rng: ChaCha8Rng,
    sigma: f64,
}

impl Noise {
    fn apply(&mut self, value: f64) -> f64 {
        let n: f64 = self.rng.sample(StandardNormal);
        value * (1.0 + self.sigma * n)
    }
}

/// PWM levels bounding the step ranges: from 50 µs above the start threshold to the top.
pub fn step_levels(airframe: &Airframe, ranges: usize) -> Vec<f64> {
    let lo = airframe.motor.pwm_start + 50.0;
    let hi = airframe.motor.pwm_max;
    (0..=ranges)
        .map(|k| (lo + (hi - lo) * k as f64 / ranges as f64).round())
        .collect()
}

/// The static sweep CSV.
pub fn static_sweep(airframe: &Airframe, options: &BenchDataOptions) -> String {
    let mut noise = Noise {
        rng: ChaCha8Rng::seed_from_u64(options.seed),
        sigma: options.noise,
    };
    let mut out = String::from("pwm_us,rpm,thrust_g,torque_nmm\n");
    let mut pwm = airframe.motor.pwm_min;
    while pwm <= airframe.motor.pwm_max + 1e-9 {
        let omega = airframe.omega_for_pwm(pwm);
        let thrust_g = airframe.rotor.k_thrust * omega * omega / airframe.gravity * 1000.0;
        let torque_nmm = airframe.rotor.k_torque * omega * omega * 1000.0;
        let _ = writeln!(
            out,
            "{pwm},{:.2},{:.3},{:.4}",
            noise.apply(omega * RPM_PER_RAD_S),
            noise.apply(thrust_g),
            noise.apply(torque_nmm)
        );
        pwm += options.sweep_step_us;
    }
    out
}

/// The PWM-step log CSV, flown on the plant's test bench.
pub fn step_log(airframe: &Airframe, options: &BenchDataOptions) -> String {
    let mut noise = Noise {
        rng: ChaCha8Rng::seed_from_u64(options.seed ^ 0x5eed),
        sigma: options.noise,
    };
    let bench = PlantOptions {
        bench: true,
        sensor_noise: false,
        ..PlantOptions::default()
    };
    let mut plant = Plant::new(airframe, bench, options.seed).expect("bench options are valid");
    let dt = 1.0 / options.sample_rate_hz;
    // Six time constants settle a step to 0.25 %.
    let hold = (6.0 * airframe.motor.tau).max(1.0);
    let levels = step_levels(airframe, options.ranges);
    // Settle at the first level before the log starts.
    for _ in 0..(hold / dt).ceil() as usize {
        plant.step(&[levels[0]; 4], dt);
    }
    let mut out = String::from("t_s,pwm_us,rpm\n");
    let per_level = (hold / dt).round() as usize;
    let mut k = 0usize;
    let up_down: Vec<f64> = levels
        .iter()
        .chain(levels.iter().rev().skip(1))
        .copied()
        .collect();
    // The first level of a later cycle repeats the last one of the previous: skip it.
    let sequence = (0..options.cycles.max(1))
        .flat_map(|c| up_down.iter().skip(usize::from(c > 0)))
        .copied();
    for pwm in sequence {
        for _ in 0..per_level {
            let t = k as f64 * dt;
            let rpm = noise.apply(plant.state().omega[0] * RPM_PER_RAD_S);
            let _ = writeln!(out, "{t:.4},{pwm},{rpm:.2}");
            plant.step(&[pwm; 4], dt);
            k += 1;
        }
    }
    out
}
