//! Least-squares fits: straight lines (eq. 16, 17, 19) and first-order step responses (eq. 21).

use serde::Serialize;

/// `y = slope · x + intercept`, with its coefficient of determination.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Line {
    /// Slope.
    pub slope: f64,
    /// Intercept.
    pub intercept: f64,
    /// R² of the fit.
    pub r2: f64,
}

impl Line {
    /// Value of the line at `x`.
    pub fn at(&self, x: f64) -> f64 {
        self.slope * x + self.intercept
    }
}

/// R² = 1 − SS_res / SS_tot.
pub fn r_squared(y: &[f64], fitted: impl Iterator<Item = f64>) -> f64 {
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let ss_tot: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    let ss_res: f64 = y.iter().zip(fitted).map(|(v, f)| (v - f).powi(2)).sum();
    if ss_tot == 0.0 {
        return if ss_res == 0.0 { 1.0 } else { 0.0 };
    }
    1.0 - ss_res / ss_tot
}

/// Ordinary least squares of `y` on `x`; `None` with fewer than 2 points or constant `x`.
pub fn line(x: &[f64], y: &[f64]) -> Option<Line> {
    let n = x.len() as f64;
    if x.len() < 2 || x.len() != y.len() {
        return None;
    }
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    if sxx == 0.0 {
        return None;
    }
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let r2 = r_squared(y, x.iter().map(|v| slope * v + intercept));
    Some(Line {
        slope,
        intercept,
        r2,
    })
}

/// `y(t) = final + (initial − final) · exp(−(t − t0)/tau)`, the response of eq. (21) to a step
/// at `t0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FirstOrder {
    /// Time constant, s.
    pub tau: f64,
    /// Value at the step.
    pub initial: f64,
    /// Value it settles to.
    pub settled: f64,
    /// R² of the fit.
    pub r2: f64,
}

/// For a fixed tau the model is linear in the size of the step: solve that least squares and
/// return (settled value, residual sum of squares).
fn project(t: &[f64], y: &[f64], initial: f64, tau: f64) -> (f64, f64) {
    let (num, den) = t.iter().zip(y).fold((0.0, 0.0), |(n, d), (ti, yi)| {
        let rise = 1.0 - (-ti / tau).exp();
        (n + (yi - initial) * rise, d + rise * rise)
    });
    if den <= 0.0 {
        return (initial, f64::INFINITY);
    }
    let step = num / den;
    let rss = t
        .iter()
        .zip(y)
        .map(|(ti, yi)| (yi - initial - step * (1.0 - (-ti / tau).exp())).powi(2))
        .sum();
    (initial + step, rss)
}

/// Fits a first-order step response to samples `(t − t0, y)` that start from the steady value
/// `initial` (measured before the step, so it need not be guessed from the noisy first
/// samples). Variable projection: the step size in closed form, tau by a log-spaced scan then
/// golden-section refinement of the one-dimensional residual.
pub fn first_order(t: &[f64], y: &[f64], initial: f64) -> Option<FirstOrder> {
    if t.len() < 5 || t.len() != y.len() {
        return None;
    }
    let span = t.last()? - t.first()?;
    if span <= 0.0 {
        return None;
    }
    let rss = |log_tau: f64| project(t, y, initial, log_tau.exp()).1;
    // Time constants from a hundredth of the sample spacing to ten times the record.
    let (lo, hi) = ((span / t.len() as f64 / 100.0).ln(), (10.0 * span).ln());
    let scan = 80;
    let best = (0..=scan)
        .map(|k| lo + (hi - lo) * k as f64 / scan as f64)
        .min_by(|a, b| rss(*a).total_cmp(&rss(*b)))?;
    let step = (hi - lo) / scan as f64;
    let (mut a, mut b) = (best - step, best + step);
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..60 {
        let c = b - phi * (b - a);
        let d = a + phi * (b - a);
        if rss(c) < rss(d) {
            b = d;
        } else {
            a = c;
        }
    }
    let tau = (0.5 * (a + b)).exp();
    let (settled, _) = project(t, y, initial, tau);
    let r2 = r_squared(
        y,
        t.iter()
            .map(|ti| settled + (initial - settled) * (-ti / tau).exp()),
    );
    Some(FirstOrder {
        tau,
        initial,
        settled,
        r2,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_recovers_an_exact_line() {
        let x = [1.0, 2.0, 3.0, 4.0];
        let y: Vec<f64> = x.iter().map(|v| 3.0 * v - 2.0).collect();
        let l = line(&x, &y).unwrap();
        assert!((l.slope - 3.0).abs() < 1e-12 && (l.intercept + 2.0).abs() < 1e-12);
        assert!((l.r2 - 1.0).abs() < 1e-12);
        assert!(line(&[1.0, 1.0], &[2.0, 3.0]).is_none());
    }

    #[test]
    fn r_squared_of_a_poor_fit_is_low() {
        let y = [1.0, -1.0, 1.0, -1.0];
        assert!(r_squared(&y, [0.0; 4].into_iter()).abs() < 1e-12);
    }

    #[test]
    fn first_order_recovers_tau_and_levels() {
        let t: Vec<f64> = (0..600).map(|k| k as f64 * 0.005).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|ti| 400.0 - 150.0 * (-ti / 0.26).exp())
            .collect();
        let f = first_order(&t, &y, 250.0).unwrap();
        assert!((f.tau / 0.26 - 1.0).abs() < 1e-6, "tau {}", f.tau);
        assert!((f.initial - 250.0).abs() < 1e-4 && (f.settled - 400.0).abs() < 1e-4);
        assert!(f.r2 > 0.999_999);
    }
}
