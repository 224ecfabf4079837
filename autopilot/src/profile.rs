//! Feed-forward: a near-time-optimal command profile on the lag + double-integrator model of
//! eq. (22) (airframe-notes §3).
//!
//! A set-point change of Δ is planned as the time-optimal rest-to-rest manoeuvre of the model
//! `τ̇ = (u − τ)/τ_m, I θ̈ = τ` with `|u| ≤ U`, where U is a bounded share of the hover authority
//! (the rest is left to feedback): bang-bang `+U, −U, +U` with three arc lengths solved by
//! Newton's method so the model ends exactly at rest on the new set-point. The profile gives
//! the controller a reference angle, rate and acceleration to follow and the command `u` that
//! produces them on the model as feed-forward. The model is linear, so a set-point that moves
//! again before a plan has finished just adds a new plan on top (superposition): no re-planning
//! from a moving state, and streamed targets work.

use crate::pid::Setpoint;

/// The axis model the plans are made for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisModel {
    /// Inertia (kg m²) or mass (kg).
    pub inertia: f64,
    /// Actuator time constant τ_m, s.
    pub tau: f64,
    /// Largest feed-forward command U (N m or N); 0 turns the feed-forward off.
    pub u_max: f64,
}

/// Model state: angle, rate and actuator output (torque).
type ModelState = (f64, f64, f64);

/// Propagate the model for `h` seconds under a constant command `u` (closed form).
fn propagate(s: ModelState, u: f64, h: f64, m: &AxisModel) -> ModelState {
    let (theta, rate, torque) = s;
    let decay = (-h / m.tau).exp();
    let c = torque - u;
    let t = m.tau;
    (
        theta + rate * h + (u * h * h / 2.0 + c * t * (h - t * (1.0 - decay))) / m.inertia,
        rate + (u * h + c * t * (1.0 - decay)) / m.inertia,
        u + c * decay,
    )
}

/// One planned rest-to-rest manoeuvre.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plan {
    start: f64,
    arcs: [f64; 3],
    u: f64,
    delta: f64,
}

impl Plan {
    fn duration(&self) -> f64 {
        self.arcs.iter().sum()
    }

    /// Model state and command `t` seconds after the start (the command is 0 once finished).
    fn at(&self, t: f64, m: &AxisModel) -> (ModelState, f64) {
        let mut s = (0.0, 0.0, 0.0);
        let mut left = t.max(0.0);
        for (k, arc) in self.arcs.iter().enumerate() {
            let u = if k == 1 { -self.u } else { self.u };
            if left < *arc {
                return (propagate(s, u, left, m), u);
            }
            s = propagate(s, u, *arc, m);
            left -= arc;
        }
        // Finished: exactly at rest on Δ (the solve's residual is below 1e-9 of Δ).
        ((self.delta, 0.0, 0.0), 0.0)
    }
}

/// Arc lengths of the time-optimal rest-to-rest move of `delta > 0` with `|u| ≤ u`.
///
/// Newton from the triple integrator's answer alone diverged (NaN arcs) on long moves of a
/// fast-lag axis (yaw: a half turn with τ 0.02-0.05 s): a NaN plan then ran as an instant jump
/// of the reference. So Newton is damped on the residual and started from the
/// triple integrator's answer and from the delayed double integrator's; the first start that
/// converges is taken.
fn solve_arcs(delta: f64, m: &AxisModel) -> [f64; 3] {
    // Triple integrator (jerk ±U/(I τ_m): arcs t0, 2 t0, t0) and the double integrator with the
    // lag as a delay (bang-bang of T each, a tail of about τ_m to stop the torque).
    let jerk = m.u_max / (m.inertia * m.tau);
    let t0 = (delta / (2.0 * jerk)).cbrt();
    let t = (delta * m.inertia / m.u_max).sqrt();
    let starts = [
        [t0, 2.0 * t0, t0],
        [t, t + m.tau, m.tau],
        [t + 0.5 * m.tau, t + m.tau, 0.5 * m.tau],
    ];
    let mut best: Option<([f64; 3], f64)> = None;
    for x0 in starts {
        let (x, r) = newton(delta, m, x0, t0.max(m.tau.min(t)));
        if r < 1e-9 {
            return x;
        }
        if best.is_none_or(|(_, b)| r < b) {
            best = Some((x, r));
        }
    }
    best.map_or([t0, 2.0 * t0, t0], |(x, _)| x)
}

/// Damped Newton on the arc lengths from `x`: the arcs and the largest scaled residual.
fn newton(delta: f64, m: &AxisModel, mut x: [f64; 3], t_scale: f64) -> ([f64; 3], f64) {
    let scale = [delta, delta / t_scale, m.u_max];
    let residual = |x: [f64; 3]| -> [f64; 3] {
        let mut s = (0.0, 0.0, 0.0);
        for (k, arc) in x.iter().enumerate() {
            s = propagate(s, if k == 1 { -m.u_max } else { m.u_max }, *arc, m);
        }
        [(s.0 - delta) / scale[0], s.1 / scale[1], s.2 / scale[2]]
    };
    let norm = |f: [f64; 3]| f.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    let mut f = residual(x);
    for _ in 0..60 {
        if norm(f) < 1e-12 {
            break;
        }
        let mut jac = [[0.0; 3]; 3];
        for c in 0..3 {
            let mut xp = x;
            let h = 1e-7 * t_scale;
            xp[c] += h;
            let fp = residual(xp);
            for r in 0..3 {
                jac[r][c] = (fp[r] - f[r]) / h;
            }
        }
        let step = solve3(jac, f);
        if !step.iter().all(|v| v.is_finite()) {
            break;
        }
        // Damped: arcs stay positive and the residual falls.
        let mut k = 1.0;
        let mut next = None;
        while k > 1e-6 {
            let xn: [f64; 3] = std::array::from_fn(|i| x[i] - k * step[i]);
            if xn.iter().all(|v| *v > 0.0) {
                let fn_ = residual(xn);
                if norm(fn_) < norm(f) {
                    next = Some((xn, fn_));
                    break;
                }
            }
            k *= 0.5;
        }
        let Some((xn, fn_)) = next else { break };
        x = xn;
        f = fn_;
    }
    (x, norm(f))
}

/// Solve the 3×3 system `a·x = b` by Cramer's rule.
fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> [f64; 3] {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    std::array::from_fn(|c| {
        let mut m = a;
        for r in 0..3 {
            m[r][c] = b[r];
        }
        det(m) / d
    })
}

/// Up to this many overlapping plans; an older one is folded into the base when full.
const MAX_PLANS: usize = 8;

/// The feed-forward profile of one axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    base: f64,
    target: f64,
    plans: [Option<Plan>; MAX_PLANS],
    /// How many slots of `plans` hold a plan: a steady target skips the scan of empty slots.
    live: usize,
    last_angle: f64,
}

impl Profile {
    /// A profile resting at `angle`.
    pub fn at_rest(angle: f64) -> Profile {
        Profile {
            base: angle,
            target: angle,
            plans: [None; MAX_PLANS],
            live: 0,
            last_angle: angle,
        }
    }

    /// Set-point the profile is heading for.
    pub fn target(&self) -> f64 {
        self.target
    }

    /// Where the profile ends once every plan has run, unwrapped (rad or m).
    pub fn goal(&self) -> f64 {
        self.base + self.plans.iter().flatten().map(|p| p.delta).sum::<f64>()
    }

    /// The reference of the last [`Profile::sample`], unwrapped: where the vehicle is being
    /// led now.
    pub fn reference(&self) -> f64 {
        self.last_angle
    }

    /// Move the set-point to `target` at time `now` (s). `delta` is the change (wrapped on yaw
    /// by the caller). Without feed-forward authority the reference jumps.
    pub fn retarget(&mut self, now: f64, target: f64, delta: f64, m: &AxisModel) {
        self.target = target;
        if delta == 0.0 {
            return;
        }
        if m.u_max <= 0.0 {
            self.base += delta;
            return;
        }
        let arcs = solve_arcs(delta.abs(), m);
        let plan = Plan {
            start: now,
            arcs,
            u: m.u_max * delta.signum(),
            delta,
        };
        let slot = match self.plans.iter().position(Option::is_none) {
            Some(i) => {
                self.live += 1;
                i
            }
            None => {
                // Full: complete the oldest plan at once (its remaining move becomes a jump).
                let oldest = (0..MAX_PLANS)
                    .min_by(|a, b| self.plan_start(*a).total_cmp(&self.plan_start(*b)))
                    .unwrap_or(0);
                self.base += self.plans[oldest].map_or(0.0, |p| p.delta);
                oldest
            }
        };
        self.plans[slot] = Some(plan);
    }

    fn plan_start(&self, i: usize) -> f64 {
        self.plans[i].map_or(f64::INFINITY, |p| p.start)
    }

    /// Reference at time `now` (s) against the measured angle `measured`: the error is
    /// computed with `wrap` (yaw) or plainly.
    pub fn sample(
        &mut self,
        now: f64,
        measured: f64,
        wrap: fn(f64) -> f64,
        m: &AxisModel,
    ) -> Setpoint {
        let (mut angle, mut rate, mut torque, mut u) = (self.base, 0.0, 0.0, 0.0);
        let slots = if self.live > 0 {
            &mut self.plans[..]
        } else {
            &mut []
        };
        for slot in slots {
            let Some(plan) = slot else { continue };
            let t = now - plan.start;
            if t >= plan.duration() {
                self.base += plan.delta;
                angle += plan.delta;
                *slot = None;
                self.live -= 1;
                continue;
            }
            let ((a, r, tq), cmd) = plan.at(t, m);
            angle += a;
            rate += r;
            torque += tq;
            u += cmd;
        }
        let change = wrap(angle - self.last_angle);
        self.last_angle = angle;
        Setpoint {
            error: wrap(angle - measured),
            change,
            rate,
            accel: torque / m.inertia,
            feed_forward: u,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROLL: AxisModel = AxisModel {
        inertia: 15.19e-3,
        tau: 0.26,
        u_max: 1.455,
    };

    fn plain(x: f64) -> f64 {
        x
    }

    #[test]
    fn plans_end_at_rest_on_the_target_for_small_and_large_moves() {
        for delta in [1e-4, 0.01, 0.1745, 1.0, 3.0] {
            let arcs = solve_arcs(delta, &ROLL);
            let plan = Plan {
                start: 0.0,
                arcs,
                u: ROLL.u_max,
                delta,
            };
            let mut s = (0.0, 0.0, 0.0);
            for (k, arc) in arcs.iter().enumerate() {
                s = propagate(
                    s,
                    if k == 1 { -ROLL.u_max } else { ROLL.u_max },
                    *arc,
                    &ROLL,
                );
            }
            assert!(
                (s.0 - delta).abs() < 1e-9 * delta.max(1e-3),
                "Δ {delta}: end {s:?}"
            );
            assert!(
                s.1.abs() < 1e-8 && s.2.abs() < 1e-8,
                "Δ {delta}: not at rest {s:?}"
            );
            assert!(plan.duration() > 0.0);
        }
    }

    #[test]
    fn ten_degree_roll_takes_about_the_time_optimal_duration() {
        // airframe-notes §3: 0.226 s at the full ±1.94 N m.
        let full = AxisModel {
            u_max: 1.94,
            ..ROLL
        };
        let d: f64 = solve_arcs(10f64.to_radians(), &full).iter().sum();
        assert!((d - 0.226).abs() < 0.005, "{d}");
    }

    #[test]
    fn the_reference_is_monotonic_and_the_command_bounded() {
        let mut p = Profile::at_rest(0.0);
        let target = 10f64.to_radians();
        p.retarget(0.0, target, target, &ROLL);
        let mut last = 0.0;
        for k in 0..200 {
            let sp = p.sample(k as f64 * 0.0025, 0.0, plain, &ROLL);
            let angle = sp.error;
            assert!(angle >= last - 1e-12 && angle <= target + 1e-12);
            assert!(sp.feed_forward.abs() <= ROLL.u_max + 1e-12);
            last = angle;
        }
        assert!((last - target).abs() < 1e-12);
    }

    #[test]
    fn overlapping_moves_superpose() {
        let mut p = Profile::at_rest(0.0);
        p.retarget(0.0, 0.1, 0.1, &ROLL);
        p.retarget(0.05, 0.05, -0.05, &ROLL);
        let end = p.sample(2.0, 0.0, plain, &ROLL);
        assert!((end.error - 0.05).abs() < 1e-12 && end.rate == 0.0 && end.feed_forward == 0.0);
    }

    #[test]
    fn long_moves_of_a_fast_lag_axis_are_planned_not_jumped() {
        // Yaw: short effective lag, little authority. Newton from the triple integrator alone
        // gave NaN arcs for e.g. 0.38 rad and half turns here, and a NaN plan is a jump.
        for (tau, u_max) in [(0.02, 0.1), (0.02, 0.2), (0.05, 0.1), (0.26, 1.455)] {
            let m = AxisModel {
                inertia: 0.028,
                tau,
                u_max,
            };
            for k in 1..=630 {
                let delta = k as f64 * 0.01;
                let arcs = solve_arcs(delta, &m);
                assert!(
                    arcs.iter().all(|a| a.is_finite() && *a > 0.0),
                    "τ {tau} Δ {delta}: {arcs:?}"
                );
                let mut s = (0.0, 0.0, 0.0);
                for (k, arc) in arcs.iter().enumerate() {
                    s = propagate(s, if k == 1 { -u_max } else { u_max }, *arc, &m);
                }
                assert!(
                    (s.0 - delta).abs() < 1e-6 * delta
                        && s.1.abs() < 1e-6
                        && s.2.abs() < 1e-6 * u_max,
                    "τ {tau} Δ {delta}: end {s:?}"
                );
            }
        }
    }
}
