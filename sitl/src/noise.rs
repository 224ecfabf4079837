//! The plant's random numbers: one seeded Gaussian stream per random process.
//!
//! ChaCha8 (one of its 2^64 streams per process) feeding Marsaglia and Tsang's 256-layer
//! Ziggurat: deterministic for a seed on every platform. rand_distr's out-of-line sampler cost
//! ≈ 70 instructions a draw, ten draws a frame; this one inlines the common case (one u64 from
//! ChaCha's buffered block, a table look-up and a compare).

use std::sync::LazyLock;

use nalgebra::Vector3;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Start of the tail, x_1 of the 256-layer normal Ziggurat (Marsaglia & Tsang 2000).
const ZIG_R: f64 = 3.654_152_885_361_009;
/// Area of every layer (and of the base strip with its tail) under `exp(−x²/2)`.
const ZIG_V: f64 = 0.004_928_673_233_99;

/// Layer edges `x` (`x[0] = V/f(R)`, `x[1] = R`, …, `x[256] = 0`) and `f = exp(−x²/2)` there.
struct Ziggurat {
    x: [f64; 257],
    f: [f64; 257],
}

fn unnormalised_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp()
}

impl Ziggurat {
    fn new() -> Self {
        let mut x = [0.0; 257];
        x[0] = ZIG_V / unnormalised_pdf(ZIG_R);
        x[1] = ZIG_R;
        for i in 1..255 {
            // Equal areas: x_{i+1} (f(x_{i+1}) − f(x_i)) = V.
            x[i + 1] = (-2.0 * (ZIG_V / x[i] + unnormalised_pdf(x[i])).ln()).sqrt();
        }
        Ziggurat {
            x,
            f: x.map(unnormalised_pdf),
        }
    }
}

static TABLES: LazyLock<Ziggurat> = LazyLock::new(Ziggurat::new);

/// A stream of independent standard normal draws.
#[derive(Clone)]
pub struct Noise {
    rng: ChaCha8Rng,
    zig: &'static Ziggurat,
}

impl std::fmt::Debug for Noise {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Noise").field("rng", &self.rng).finish()
    }
}

impl Noise {
    /// Stream number `stream` of the run's `seed`: streams of one seed never overlap, so turning
    /// one process off does not shift another's sequence.
    pub fn stream(seed: u64, stream: u32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(u64::from(stream));
        Noise { rng, zig: &TABLES }
    }

    /// One draw of N(0, 1).
    #[inline]
    pub fn gaussian(&mut self) -> f64 {
        let bits = self.rng.next_u64();
        let (i, x) = self.layer_point(bits);
        // Inside the rectangle under the next layer: 98.8 % of draws end here.
        if x.abs() < self.zig.x[i + 1] {
            return x;
        }
        self.gaussian_edge(i, x)
    }

    /// Layer `i` from the low 8 bits and a point `u·x_i`, u uniform in [−1, 1), from the top 52.
    #[inline(always)]
    fn layer_point(&self, bits: u64) -> (usize, f64) {
        let i = (bits & 0xff) as usize;
        let u = f64::from_bits(0x4000_0000_0000_0000 | (bits >> 12)) - 3.0;
        (i, u * self.zig.x[i])
    }

    /// The rare cases: the base strip's tail (Marsaglia's method) or a layer's wedge, then, on
    /// rejection, fresh draws.
    #[cold]
    fn gaussian_edge(&mut self, mut i: usize, mut x: f64) -> f64 {
        loop {
            if i == 0 {
                loop {
                    let a = -self.open01().ln() / ZIG_R;
                    let b = -self.open01().ln();
                    if 2.0 * b >= a * a {
                        return (ZIG_R + a).copysign(x);
                    }
                }
            }
            let (f0, f1) = (self.zig.f[i], self.zig.f[i + 1]);
            if f1 + (f0 - f1) * self.open01() < unnormalised_pdf(x) {
                return x;
            }
            let bits = self.rng.next_u64();
            (i, x) = self.layer_point(bits);
            if x.abs() < self.zig.x[i + 1] {
                return x;
            }
        }
    }

    /// Uniform in (0, 1).
    fn open01(&mut self) -> f64 {
        ((self.rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// Three draws of N(0, 1) by rand_distr's sampler: the sensors' turn-on biases, drawn first
    /// from their stream as the plant always drew them, so a seed keeps the vehicle it had.
    pub fn reference_gaussian3(&mut self) -> Vector3<f64> {
        Vector3::from_fn(|_, _| self.rng.sample(StandardNormal))
    }

    /// Three independent draws of N(0, 1).
    #[inline]
    pub fn gaussian3(&mut self) -> Vector3<f64> {
        Vector3::new(self.gaussian(), self.gaussian(), self.gaussian())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let draw = |seed, stream| {
            let mut n = Noise::stream(seed, stream);
            [n.gaussian(), n.gaussian()]
        };
        assert_eq!(draw(1, 2), draw(1, 2));
        assert_ne!(draw(1, 2), draw(1, 3));
        assert_ne!(draw(1, 2), draw(2, 2));
    }

    #[test]
    fn draws_have_unit_variance() {
        let mut n = Noise::stream(9, 1);
        let count = 200_000;
        let (mut sum, mut sum_sq) = (0.0, 0.0);
        for _ in 0..count {
            let x = n.gaussian();
            sum += x;
            sum_sq += x * x;
        }
        let mean = sum / f64::from(count);
        let var = sum_sq / f64::from(count) - mean * mean;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.02,
            "{mean} {var}"
        );
    }

    #[test]
    fn ziggurat_layers_close_at_zero_and_tails_are_normal() {
        let z = Ziggurat::new();
        // The recurrence must land on the peak: the top layer spans x[255] ≈ 0.2152 (the value in
        // Marsaglia and Tsang's table, and rand_distr's) with area V.
        assert!(
            (z.x[255] - 0.215_241_895_913_273_8).abs() < 1e-12,
            "{}",
            z.x[255]
        );
        assert!((z.x[255] * (1.0 - z.f[255]) - ZIG_V).abs() < 1e-9);
        // P(|x| > 2) = 4.550 %, P(|x| > 3.654) = 2.58e-4 (the tail path), fourth moment 3.
        let mut n = Noise::stream(3, 4);
        let count = 2_000_000;
        let (mut over2, mut over_r, mut m4) = (0u32, 0u32, 0.0);
        for _ in 0..count {
            let x = n.gaussian();
            over2 += u32::from(x.abs() > 2.0);
            over_r += u32::from(x.abs() > ZIG_R);
            m4 += x.powi(4);
        }
        let p2 = f64::from(over2) / f64::from(count);
        let pr = f64::from(over_r) / f64::from(count);
        assert!((p2 / 0.045_500 - 1.0).abs() < 0.02, "{p2}");
        assert!((pr / 2.58e-4 - 1.0).abs() < 0.1, "{pr}");
        assert!(
            (m4 / f64::from(count) - 3.0).abs() < 0.03,
            "{}",
            m4 / f64::from(count)
        );
    }
}
