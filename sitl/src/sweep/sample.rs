//! The sample points of a sweep: grid, Latin hypercube or plain random, each point computed
//! from the spec and its index alone (never from which shard or thread asks), so a case is
//! the same wherever and whenever it is run.
//!
//! The random draws come from ChaCha8 seeded with the spec's `seed`, one stream per use: the
//! point's own draws on stream `point`, axis `k`'s Latin-hypercube permutation on stream
//! `u64::MAX - k`.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::spec::{Axis, Domain, Sampling, Spec, Value};

/// Computes sample points of one spec; the Latin hypercube's permutations are drawn once.
pub struct Sampler<'a> {
    spec: &'a Spec,
    /// Latin hypercube: per axis, the stratum of each point.
    strata: Vec<Vec<u64>>,
}

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl<'a> Sampler<'a> {
    /// The sampler of `spec`.
    pub fn new(spec: &'a Spec) -> Sampler<'a> {
        let strata = match spec.sampling {
            Sampling::LatinHypercube => (0..spec.axes.len() as u64)
                .map(|k| {
                    let mut order: Vec<u64> = (0..spec.points).collect();
                    order.shuffle(&mut rng(spec.seed, u64::MAX - k));
                    order
                })
                .collect(),
            Sampling::Grid | Sampling::Random => Vec::new(),
        };
        Sampler { spec, strata }
    }

    /// The value of every axis at sample point `point` (< `spec.points`), in axis order.
    pub fn point(&self, point: u64) -> Vec<Value> {
        let axes = &self.spec.axes;
        match self.spec.sampling {
            Sampling::Grid => {
                // Mixed radix, the last axis changing fastest.
                let mut rest = point;
                let mut out = vec![Value::Number(0.0); axes.len()];
                for (k, axis) in axes.iter().enumerate().rev() {
                    let n = axis.grid_len() as u64;
                    out[k] = grid_value(axis, (rest % n) as usize);
                    rest /= n;
                }
                out
            }
            Sampling::Random => {
                let mut r = rng(self.spec.seed, point);
                axes.iter().map(|a| at(a, r.random::<f64>())).collect()
            }
            Sampling::LatinHypercube => {
                let mut r = rng(self.spec.seed, point);
                let n = self.spec.points as f64;
                axes.iter()
                    .zip(&self.strata)
                    .map(|(a, strata)| {
                        let u = (strata[point as usize] as f64 + r.random::<f64>()) / n;
                        at(a, u)
                    })
                    .collect()
            }
        }
    }
}

/// Value `i` of an axis on a grid.
fn grid_value(axis: &Axis, i: usize) -> Value {
    match &axis.domain {
        Domain::Range { lo, hi, steps } => {
            let share = i as f64 / (*steps - 1) as f64;
            Value::Number(if i + 1 == *steps {
                *hi
            } else {
                lo + share * (hi - lo)
            })
        }
        Domain::List(values) => values[i].clone(),
    }
}

/// The axis' value at share `u` in [0, 1) of its domain: a list is cut into equal parts.
fn at(axis: &Axis, u: f64) -> Value {
    match &axis.domain {
        Domain::Range { lo, hi, .. } => Value::Number((lo + u * (hi - lo)).clamp(*lo, *hi)),
        Domain::List(values) => {
            let i = ((u * values.len() as f64) as usize).min(values.len() - 1);
            values[i].clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> Spec {
        // A folder per call: the tests run in parallel.
        static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("kestrel-sample-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("s.toml"), "duration_s = 1\n").unwrap();
        let spec = Spec::parse(
            &dir.join("sweep.toml"),
            &format!("scenario = \"s.toml\"\n{text}"),
        )
        .unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        spec
    }

    fn numbers(v: &[Value]) -> Vec<f64> {
        v.iter()
            .map(|v| match v {
                Value::Number(x) => *x,
                Value::Text(_) => f64::NAN,
            })
            .collect()
    }

    #[test]
    fn a_grid_has_every_combination_with_the_last_axis_fastest() {
        let s = spec(
            "[[axis]]\nname = \"airframe.tau_m\"\nrange = [0.1, 0.3]\nsteps = 3\n\
             [[axis]]\nname = \"wind.speed_m_s\"\nvalues = [0, 5]\n",
        );
        assert_eq!(s.points, 6);
        let sampler = Sampler::new(&s);
        let all: Vec<Vec<f64>> = (0..6).map(|p| numbers(&sampler.point(p))).collect();
        assert_eq!(all[0], [0.1, 0.0]);
        assert_eq!(all[1], [0.1, 5.0]);
        assert_eq!(all[5], [0.3, 5.0], "the range's end is exact");
    }

    #[test]
    fn a_latin_hypercube_hits_every_stratum_of_every_axis_once() {
        let s = spec(
            "sampling = \"latin_hypercube\"\npoints = 20\nseed = 4\n\
             [[axis]]\nname = \"wind.from_deg\"\nrange = [0.0, 1.0]\n\
             [[axis]]\nname = \"airframe.inertia_scale\"\nrange = [1.0, 2.0]\n",
        );
        let sampler = Sampler::new(&s);
        let points: Vec<Vec<f64>> = (0..20).map(|p| numbers(&sampler.point(p))).collect();
        for (k, lo) in [(0, 0.0), (1, 1.0)] {
            let mut strata: Vec<usize> = points
                .iter()
                .map(|p| ((p[k] - lo) * 20.0) as usize)
                .collect();
            strata.sort_unstable();
            assert_eq!(strata, (0..20).collect::<Vec<_>>(), "axis {k}");
        }
        // A point is a function of the spec and its index: a fresh sampler gives it again.
        assert_eq!(numbers(&Sampler::new(&s).point(13)), points[13]);
        let other = spec(
            "sampling = \"latin_hypercube\"\npoints = 20\nseed = 5\n\
             [[axis]]\nname = \"wind.from_deg\"\nrange = [0.0, 1.0]\n\
             [[axis]]\nname = \"airframe.inertia_scale\"\nrange = [1.0, 2.0]\n",
        );
        assert_ne!(
            numbers(&Sampler::new(&other).point(13)),
            points[13],
            "the seed matters"
        );
    }

    #[test]
    fn random_points_stay_in_their_ranges_and_lists() {
        let s = spec(
            "sampling = \"random\"\npoints = 50\n\
             [[axis]]\nname = \"wind.speed_m_s\"\nrange = [2.0, 3.0]\n\
             [[axis]]\nname = \"wind.turbulence\"\nvalues = [\"off\", \"light\"]\n",
        );
        let sampler = Sampler::new(&s);
        let mut seen = std::collections::BTreeSet::new();
        for p in 0..50 {
            let v = sampler.point(p);
            let Value::Number(w) = v[0] else { panic!() };
            assert!((2.0..=3.0).contains(&w));
            let Value::Text(t) = &v[1] else { panic!() };
            seen.insert(t.clone());
        }
        assert_eq!(seen.len(), 2, "both names drawn");
    }
}
