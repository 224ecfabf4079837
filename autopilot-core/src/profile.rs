//! Feed-forward: a near-time-optimal command profile on the lag + double-integrator model of
//! eq. (22) (docs/design.md §7).
//!
//! A set-point change of Δ is planned as the time-optimal rest-to-rest manoeuvre of the model
//! `τ̇ = (u − τ)/τ_m, I θ̈ = τ` with `|u| ≤ U`, where U is a bounded share of the hover authority
//! (the rest is left to feedback): bang-bang `+U, −U, +U` with three arc lengths solved by
//! Newton's method so the model ends exactly at rest on the new set-point. The profile gives
//! the controller a reference angle, rate and acceleration to follow and the command `u` that
//! produces them on the model as feed-forward. A set-point that moves again before a plan has
//! finished is re-planned from the model's state then (still bang-bang, see [`solve_from`]), so
//! the command never passes ±U however the targets come.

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
    propagate_decayed(s, u, h, (-h / m.tau).exp(), m)
}

/// [`propagate`] with the lag's decay over `h`, `exp(−h/τ_m)`, given: a plan's samples along
/// an arc are powers of one decay, and the exponential is most of a plan's cost.
fn propagate_decayed(s: ModelState, u: f64, h: f64, decay: f64, m: &AxisModel) -> ModelState {
    let (theta, rate, torque) = s;
    let c = torque - u;
    let t = m.tau;
    (
        theta + rate * h + (u * h * h / 2.0 + c * t * (h - t * (1.0 - decay))) / m.inertia,
        rate + (u * h + c * t * (1.0 - decay)) / m.inertia,
        u + c * decay,
    )
}

/// Points per arc at which a plan's path is sampled for its excursion.
const EXCURSION_POINTS: usize = 8;

/// The one planned manoeuvre: from `base` (angle) moving at `rate` with `torque` held, the
/// commands `+u, −u, +u` for `arcs` end exactly at rest on `goal`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plan {
    start: f64,
    base: f64,
    rate: f64,
    torque: f64,
    arcs: [f64; 3],
    duration: f64,
    u: f64,
    goal: f64,
    /// The model's inertia and lag the plan was made on (its path is sampled on them when
    /// [`Profile::excursion`] asks).
    inertia: f64,
    tau: f64,
    /// Model state (angle from `base`) at the end of the first and second arcs: sampling
    /// the plan then propagates one arc, not up to three.
    knots: [ModelState; 2],
    /// Model state (angle from `base`) at the end of the third arc: where the plan ends.
    end: ModelState,
}

impl Plan {
    fn rest(start: f64, angle: f64) -> Plan {
        Plan {
            start,
            base: angle,
            rate: 0.0,
            torque: 0.0,
            arcs: [0.0; 3],
            duration: 0.0,
            u: 0.0,
            goal: angle,
            inertia: 1.0,
            tau: 1.0,
            knots: [(0.0, 0.0, 0.0); 2],
            end: (0.0, 0.0, 0.0),
        }
    }

    /// A plan of `arcs` from `base` moving at `rate` with `torque`.
    #[allow(clippy::too_many_arguments)]
    fn new(
        start: f64,
        base: f64,
        rate: f64,
        torque: f64,
        arcs: [f64; 3],
        u: f64,
        goal: f64,
        m: &AxisModel,
    ) -> Plan {
        let mut plan = Plan {
            start,
            base,
            rate,
            torque,
            arcs,
            duration: arcs.iter().sum(),
            u,
            goal,
            inertia: m.inertia,
            tau: m.tau,
            knots: [(0.0, 0.0, 0.0); 2],
            end: (0.0, 0.0, 0.0),
        };
        let mut s = (0.0, rate, torque);
        for (k, arc) in arcs.iter().enumerate() {
            s = propagate(s, if k == 1 { -u } else { u }, *arc, m);
            if k < 2 {
                plan.knots[k] = s;
            }
        }
        plan.end = s;
        plan
    }

    /// Model state (angle from `base`) at the start of each arc.
    fn arc_starts(&self) -> [ModelState; 3] {
        [(0.0, self.rate, self.torque), self.knots[0], self.knots[1]]
    }

    /// The largest `|angle|` of the path sampled at the end of each of `EXCURSION_POINTS`
    /// pieces per arc, from `t` seconds after the start on (0 if none is left).
    ///
    /// Within an arc the torque is monotone, so the rate has at most one extremum and the
    /// angle at most two: eight pieces an arc put a sample within a few per cent of a peak.
    /// The pieces are equal, so their decays are powers of one: one exponential an arc.
    fn sampled_excursion(&self, t: f64) -> f64 {
        let m = AxisModel {
            inertia: self.inertia,
            tau: self.tau,
            u_max: 0.0,
        };
        let (mut e, mut t0) = (0.0f64, 0.0);
        for (k, (arc, s)) in self.arcs.iter().zip(self.arc_starts()).enumerate() {
            if t0 + arc >= t {
                let cmd = if k == 1 { -self.u } else { self.u };
                let piece = (-arc / (EXCURSION_POINTS as f64 * m.tau)).exp();
                let mut decay = 1.0;
                for j in 0..EXCURSION_POINTS {
                    let h = arc * (j + 1) as f64 / EXCURSION_POINTS as f64;
                    decay *= piece;
                    if t0 + h >= t {
                        let (a, _, _) = propagate_decayed(s, cmd, h, decay, &m);
                        e = e.max((self.base + a).abs());
                    }
                }
            }
            t0 += arc;
        }
        e
    }

    /// An upper bound on [`Plan::sampled_excursion`] without an exponential: over an arc of
    /// length `h` from angle θ at rate ω, with a torque between the arc's start and its command
    /// (it is monotone), the angle stays within `|θ| + |ω| h + max|τ| h²/(2I)`.
    fn excursion_bound(&self, t: f64) -> f64 {
        let (mut e, mut t0) = (0.0f64, 0.0);
        for (arc, (a, r, tq)) in self.arcs.iter().zip(self.arc_starts()) {
            if t0 + arc >= t {
                let torque = tq.abs().max(self.u.abs());
                let reach = r.abs() * arc + torque * arc * arc / (2.0 * self.inertia);
                e = e.max((self.base + a).abs() + reach);
            }
            t0 += arc;
        }
        // Rounding in the samples must not pass the bound.
        e * (1.0 + 1e-9) + 1e-12
    }

    /// Whether the plan ends at rest `d` from its start (the tolerances of [`solve_from`]'s
    /// check).
    fn lands(&self, d: f64, m: &AxisModel) -> bool {
        let scale = d.abs().max(1e-6);
        let (a, r, tq) = self.end;
        let t_scale = m.tau.max(self.duration);
        (a - d).abs() <= 1e-7 * scale
            && r.abs() * t_scale <= 1e-7 * scale
            && tq.abs() <= 1e-7 * self.u.abs()
    }

    /// Where a move made `t` seconds after this plan's start is looked for first: the sign of
    /// its first command and the arcs it has left then (see [`refine_from`]). None once
    /// finished.
    fn hint(&self, t: f64) -> Option<Hint> {
        if t >= self.duration || self.u == 0.0 {
            return None;
        }
        let t = t.max(0.0);
        let [a1, a2, a3] = self.arcs;
        let left = [
            (a1 - t).max(0.0),
            (a1 + a2 - t).max(0.0).min(a2),
            (self.duration - t).min(a3),
        ];
        Some(Hint {
            sign: self.u.signum(),
            left,
        })
    }

    /// The time-optimal move from `state` (angle, rate, torque) to rest on `goal`, `d` from the
    /// angle: from a moving state by [`solve_from`]; from rest (or, never seen, a state the
    /// solve found no root from) the rest-to-rest move from the angle.
    ///
    /// With a `hint` (the plan being replaced) the arcs are first refined from the old plan's
    /// by Halley's method ([`refine_from`]): a target moved a little, which the position loop
    /// does at every update, is then a few exponentials, not the bracketing solve's hundreds. The
    /// answer is the same (the time-optimal move is unique; a refined plan that does not land
    /// is dropped for the full solve).
    fn to(
        now: f64,
        state: ModelState,
        d: f64,
        goal: f64,
        m: &AxisModel,
        hint: Option<Hint>,
    ) -> Plan {
        let (base, rate, torque) = state;
        if rate != 0.0 || torque != 0.0 {
            // A step of 1e-3 τ_m leaves about 1e-9 τ_m after Halley's; where that is not yet
            // enough to land, iterate on to rounding.
            for tol in [1e-3, 1e-9] {
                let Some((arcs, u)) = hint.and_then(|h| refine_from(rate, torque, d, m, h, tol))
                else {
                    break;
                };
                let plan = Plan::new(now, base, rate, torque, arcs, u, goal, m);
                if plan.lands(d, m) {
                    return plan;
                }
            }
        }
        let solved = if rate != 0.0 || torque != 0.0 {
            solve_from(rate, torque, d, m)
        } else {
            None
        };
        match solved {
            Some((arcs, u)) => Plan::new(now, base, rate, torque, arcs, u, goal, m),
            None => {
                let arcs = if d == 0.0 {
                    [0.0; 3]
                } else {
                    solve_arcs(d.abs(), m)
                };
                Plan::new(now, base, 0.0, 0.0, arcs, m.u_max * d.signum(), goal, m)
            }
        }
    }

    /// Model state (absolute angle) and command `t` seconds after the start (the command is 0
    /// once finished).
    fn at(&self, t: f64, m: &AxisModel) -> (ModelState, f64) {
        if t >= self.duration {
            // Finished: exactly at rest on the goal (the solve's residual is below 1e-9).
            return ((self.goal, 0.0, 0.0), 0.0);
        }
        let starts = self.arc_starts();
        let mut left = t.max(0.0);
        for (k, arc) in self.arcs.iter().enumerate() {
            let u = if k == 1 { -self.u } else { self.u };
            if left < *arc {
                let (a, r, tq) = propagate(starts[k], u, left, m);
                return ((self.base + a, r, tq), u);
            }
            left -= arc;
        }
        ((self.goal, 0.0, 0.0), 0.0)
    }

    /// The command averaged over `[t, t + period]`: what a motor held for the period should
    /// get. A plan re-made every step (a ramp target) switches within the step, and sampling
    /// its command at the step would feed ±U forward where the model asks for about nothing.
    fn mean_command(&self, t: f64, period: f64) -> f64 {
        if t >= self.duration || period <= 0.0 {
            return 0.0;
        }
        let (from, to) = (t.max(0.0), t.max(0.0) + period);
        let mut arc_start = 0.0;
        let mut sum = 0.0;
        for (k, arc) in self.arcs.iter().enumerate() {
            let arc_end = arc_start + arc;
            let overlap = to.min(arc_end) - from.max(arc_start);
            if overlap > 0.0 {
                sum += if k == 1 { -self.u } else { self.u } * overlap;
            }
            arc_start = arc_end;
        }
        sum / period
    }
}

/// Where a re-plan's root is looked for first: the plan being replaced, its first command's
/// sign and the arcs it has left.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Hint {
    sign: f64,
    left: [f64; 3],
}

/// [`solve_from`]'s root found by Halley's method on its one unknown, the last arc, from the
/// arcs the `hint`'s plan has left: the arcs and the signed first command, or None if no start
/// converges to non-negative arcs (the caller then solves in full). The iteration stops at a
/// step under `tol` of τ_m; the caller checks the plan lands, and asks again with a smaller
/// `tol` if not.
///
/// A target moved a little moves the root a little, so the old plan's own branch and last arc
/// are tried first. Near where the first or the last arc runs out the sign flips instead (`[0,
/// t2, t3]` of `s` is `[t2, t3, 0]` of `−s`, `[t1, t2, 0]` of `s` is `[0, t1, t2]` of `−s`),
/// and near `t2 = t3` the branch: those starts follow. Any root found is the one `solve_from`
/// would find, the time-optimal move being unique.
fn refine_from(
    rate: f64,
    torque: f64,
    delta: f64,
    m: &AxisModel,
    hint: Hint,
    tol: f64,
) -> Option<([f64; 3], f64)> {
    let [l1, l2, l3] = hint.left;
    let side = |x: f64| if x >= 0.0 { 1.0 } else { -1.0 };
    let s = hint.sign;
    let starts = [
        (s, side(l2 - l3), l3),
        (-s, 1.0, 0.0),
        (-s, side(l1 - l2), l2),
        (s, -side(l2 - l3), l3),
    ];
    starts.into_iter().find_map(|(sign, branch, last)| {
        halley_from(rate, torque, delta, m, (sign, branch, last), tol)
    })
}

/// Halley's method on [`solve_from`]'s end torque in the last arc `t3`, on one sign and
/// branch, from `t3 = last`: cubic convergence, so a target moved by a position-loop step
/// (the root moves by under a per cent of τ_m) takes one step and the check.
fn halley_from(
    rate: f64,
    torque: f64,
    delta: f64,
    m: &AxisModel,
    (sign, beta, last): (f64, f64, f64),
    tol: f64,
) -> Option<([f64; 3], f64)> {
    let (tm, inertia) = (m.tau, m.inertia);
    let su = sign * m.u_max;
    let k = -(inertia * rate + tm * torque) / su;
    let rho = torque / su;
    let e = inertia * delta / su + tm * k + tm * tm * rho + 0.5 * k * k;
    let negative = |x: [f64; 3]| x.iter().any(|a| a.is_nan() || *a < -1e-12 * tm);
    let mut b = last;
    for _ in 0..12 {
        let root = (b * b + e).sqrt();
        if root.is_nan() || root <= 0.0 {
            return None;
        }
        let (t1, t2, t3) = (k + beta * root, b + beta * root, b);
        // The end torque over s·U (as in `solve_from`), h = 1 − 2 e3 + 2 e23 − (1 − ρ) e123
        // with e_x = exp(−g_x/τ_m) of the arc sums g3 = t3, g23 = t2 + t3, g123 = t1 + t2 + t3,
        // and its first two derivatives in t3.
        let e3 = (-t3 / tm).exp();
        let e23 = (-(t2 + t3) / tm).exp();
        let e123 = (-(t1 + t2 + t3) / tm).exp();
        let h = 1.0 - 2.0 * e3 + 2.0 * e23 - (1.0 - rho) * e123;
        let slope = beta * b / root;
        let curve = beta * e / (root * root * root);
        let (g23, g123) = (2.0 + slope, 2.0 + 2.0 * slope);
        let (c23, c123) = (curve, 2.0 * curve);
        let dh = (2.0 * e3 - 2.0 * e23 * g23 + (1.0 - rho) * e123 * g123) / tm;
        let d2h = -2.0 * e3 / (tm * tm) + 2.0 * e23 * (g23 * g23 / (tm * tm) - c23 / tm)
            - (1.0 - rho) * e123 * (g123 * g123 / (tm * tm) - c123 / tm);
        let mut step = 2.0 * h * dh / (2.0 * dh * dh - h * d2h);
        if !step.is_finite() {
            // Where Halley's denominator vanishes, Newton's step.
            step = h / dh;
            if !step.is_finite() {
                return None;
            }
        }
        // Damped to stay where the arcs are real and the last one positive: a start near the
        // branch's end or a sign's edge overshoots there.
        let mut halvings = 0;
        while b - step < 0.0 || (b - step) * (b - step) + e < 0.0 {
            step *= 0.5;
            halvings += 1;
            if halvings > 8 {
                return None;
            }
        }
        b -= step;
        if step.abs() <= tol * tm && halvings == 0 {
            let root = (b * b + e).sqrt();
            let x = [k + beta * root, b + beta * root, b];
            // Rounding may leave an arc that should be 0 a hair below it.
            return (!negative(x)).then(|| (x.map(|a| a.max(0.0)), su));
        }
    }
    None
}

/// The time-optimal move from a moving state (`rate`, `torque`) to rest `delta` away, with
/// `|u| ≤ U`: the arcs and the signed command of the first arc, or None if no root was found.
///
/// Bang-bang with at most two switches (the model's poles are real), so `s·U, −s·U, s·U` with
/// arcs `t1, t2, t3 ≥ 0`, and for a linear system any such control that reaches the target is
/// the time-optimal one. The end conditions reduce to one unknown: the rate condition is linear
/// (`t1 − t2 + t3 = K`), the angle condition quadratic (`t2 (t2 − 2 t3) = E`), so given `t3`
/// (at most `τ_m ln 2` when `|τ| ≤ U`: the last arc only brings the torque to 0) both others
/// follow, and the torque condition is a root in `t3` found by bracketing and bisection.
fn solve_from(rate: f64, torque: f64, delta: f64, m: &AxisModel) -> Option<([f64; 3], f64)> {
    let (tm, inertia) = (m.tau, m.inertia);
    let scale = delta.abs().max(1e-6);
    let mut best: Option<([f64; 3], f64)> = None;
    for s in [1.0, -1.0] {
        let su = s * m.u_max;
        let k = -(inertia * rate + tm * torque) / su;
        let rho = torque / su;
        let e = inertia * delta / su + tm * k + tm * tm * rho + 0.5 * k * k;
        let b_max = tm * (1.0 + rho.abs().max(1.0)).ln() * (1.0 + 1e-9);
        for branch in [1.0, -1.0] {
            // Where t2 = b ± √(b² + E) and t1 = K ± √(b² + E) are real and non-negative.
            let (mut lo, mut hi) = (0.0f64, b_max);
            if e < 0.0 {
                lo = lo.max((-e).sqrt());
            } else if branch < 0.0 {
                continue; // t2 = b − √(b² + E) < 0
            }
            let edge = (k * k - e).max(0.0).sqrt();
            if branch > 0.0 {
                if k < 0.0 {
                    lo = lo.max(edge);
                }
            } else if k < 0.0 {
                continue;
            } else {
                hi = hi.min(edge);
            }
            // NaN (a non-finite state) counts as empty too.
            if lo > hi || lo.is_nan() || hi.is_nan() {
                continue;
            }
            let arcs = |b: f64| {
                let root = (b * b + e).max(0.0).sqrt();
                [
                    (k + branch * root).max(0.0),
                    (b + branch * root).max(0.0),
                    b,
                ]
            };
            // Torque at the end over s·U.
            let h = |b: f64| {
                let [e1, e2, e3] = arcs(b).map(|t| (-t / tm).exp());
                1.0 - 2.0 * e3 + 2.0 * e2 * e3 - (1.0 - rho) * e1 * e2 * e3
            };
            const GRID: usize = 24;
            let mut prev = (lo, h(lo));
            for i in 0..=GRID {
                let b = if i == 0 {
                    lo
                } else {
                    lo + (hi - lo) * i as f64 / GRID as f64
                };
                let hb = if i == 0 { prev.1 } else { h(b) };
                let root = if hb == 0.0 {
                    Some(b)
                } else if i > 0 && prev.1.signum() != hb.signum() {
                    let (mut a, mut c, ha) = (prev.0, b, prev.1);
                    for _ in 0..60 {
                        let mid = 0.5 * (a + c);
                        if h(mid).signum() == ha.signum() {
                            a = mid
                        } else {
                            c = mid
                        }
                    }
                    Some(0.5 * (a + c))
                } else {
                    None
                };
                prev = (b, hb);
                let Some(b) = root else { continue };
                let x = arcs(b);
                // The reduction is exact; check the end state on the model all the same.
                let mut st = (0.0, rate, torque);
                for (j, arc) in x.iter().enumerate() {
                    st = propagate(st, if j == 1 { -su } else { su }, *arc, m);
                }
                let t_scale = tm.max(x.iter().sum::<f64>());
                let ok = (st.0 - delta).abs() <= 1e-7 * scale
                    && st.1.abs() * t_scale <= 1e-7 * scale
                    && st.2.abs() <= 1e-7 * m.u_max;
                let total: f64 = x.iter().sum();
                if ok && best.is_none_or(|(b, _)| total < b.iter().sum::<f64>()) {
                    best = Some((x, su));
                }
            }
        }
    }
    best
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

/// The feed-forward profile of one axis: one plan, re-planned from where the model is when the
/// set-point moves.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    target: f64,
    plan: Plan,
    last_angle: f64,
}

impl Profile {
    /// A profile resting at `angle`.
    pub fn at_rest(angle: f64) -> Profile {
        Profile {
            target: angle,
            plan: Plan::rest(0.0, angle),
            last_angle: angle,
        }
    }

    /// Set-point the profile is heading for.
    pub fn target(&self) -> f64 {
        self.target
    }

    /// Where the profile ends once its plan has run, unwrapped (rad or m).
    pub fn goal(&self) -> f64 {
        self.plan.goal
    }

    /// The size of the command the plan gives at `now`: `U` of the plan while it runs, else 0.
    pub fn command_at(&self, now: f64) -> f64 {
        if now - self.plan.start < self.plan.duration {
            self.plan.u.abs()
        } else {
            0.0
        }
    }

    /// How far from zero the reference still goes (rad or m, ≥ 0): the largest magnitude on the
    /// rest of the plan from `now` (its path sampled at the ends of eight equal pieces an arc,
    /// so a peak may read a few per cent low), the last reference and the goal. A plan made
    /// from a fast moving state can run well past its goal before it turns back (the motor lag
    /// holds the torque on for a while).
    pub fn excursion(&self, now: f64) -> f64 {
        self.beyond(now, Plan::sampled_excursion)
    }

    /// An upper bound on [`Profile::excursion`] that costs a few multiplications (sampling the
    /// path costs 24 model steps): where the bound already says enough, the path need not be
    /// sampled, and the position loop makes a plan at every update.
    pub fn excursion_bound(&self, now: f64) -> f64 {
        self.beyond(now, Plan::excursion_bound)
    }

    /// The last reference's and the goal's magnitude, and `rest`'s of the plan while it runs.
    fn beyond(&self, now: f64, rest: fn(&Plan, f64) -> f64) -> f64 {
        let t = now - self.plan.start;
        let e = self.last_angle.abs().max(self.plan.goal.abs());
        if t < self.plan.duration {
            e.max(rest(&self.plan, t))
        } else {
            e
        }
    }

    /// The reference of the last [`Profile::sample`], unwrapped: where the vehicle is being
    /// led now.
    pub fn reference(&self) -> f64 {
        self.last_angle
    }

    /// Move the set-point to `target` at time `now` (s): the goal moves by `delta` (wrapped on
    /// yaw by the caller). Without feed-forward authority the reference jumps.
    ///
    /// The new plan starts from the model's state now (angle, rate, torque), not on top of the
    /// old one: superposed plans (this profile's earlier way) each ask for ±U, and a burst of
    /// targets a few steps apart summed them past the airframe's authority on roll and pitch at
    /// once, which saturated the motors and tumbled the vehicle (the hostile-target fuzz). One
    /// plan's command is ±U and its acceleration at most U/I.
    pub fn retarget(&mut self, now: f64, target: f64, delta: f64, m: &AxisModel) {
        self.target = target;
        if delta == 0.0 {
            return;
        }
        let t = now - self.plan.start;
        if m.u_max <= 0.0 {
            self.plan = Plan::rest(now, self.plan.goal + delta);
            return;
        }
        let ((base, rate, torque), _) = self.plan.at(t, m);
        let resting = t >= self.plan.duration;
        // At rest the goal is exactly `delta` from here; moving, from the old goal.
        let goal = if resting {
            base + delta
        } else {
            self.plan.goal + delta
        };
        let d = if resting { delta } else { goal - base };
        let hint = self.plan.hint(t);
        self.plan = Plan::to(now, (base, rate, torque), d, goal, m, hint);
    }

    /// Plan the move to the same goal again from the plan's own state at `now`, with `m`.
    pub fn replan(&mut self, now: f64, m: &AxisModel) {
        if m.u_max <= 0.0 {
            return;
        }
        let t = now - self.plan.start;
        let ((base, rate, torque), _) = self.plan.at(t, m);
        let goal = self.plan.goal;
        let hint = self.plan.hint(t);
        self.plan = Plan::to(now, (base, rate, torque), goal - base, goal, m, hint);
    }

    /// Start the move to the goal again from the vehicle's own state at `now`: its measured
    /// `angle` and `rate` and the `torque` its motors hold. For a reference the vehicle has
    /// fallen far behind: the plan then asks the feedback for torque the motors do not have
    /// (they saturated), and feedback alone on a large error through the motor lag overshoots
    /// (the hostile-target fuzz); planned from where the vehicle is, it brakes and turns within
    /// the feed-forward's share. Not for yaw, whose goal is unwrapped.
    pub fn rebase(&mut self, now: f64, angle: f64, rate: f64, torque: f64, m: &AxisModel) {
        let goal = self.plan.goal;
        self.plan = if m.u_max > 0.0 {
            Plan::to(now, (angle, rate, torque), goal - angle, goal, m, None)
        } else {
            Plan::rest(now, goal)
        };
        self.last_angle = angle;
    }

    /// Reference at time `now` (s) against the measured angle `measured`: the error is
    /// computed with `wrap` (yaw) or plainly. The feed-forward of a re-planned move is its
    /// command averaged over the coming control `period` (s).
    pub fn sample(
        &mut self,
        now: f64,
        measured: f64,
        wrap: fn(f64) -> f64,
        m: &AxisModel,
        period: f64,
    ) -> Setpoint {
        let t = now - self.plan.start;
        let ((angle, rate, torque), at_t) = self.plan.at(t, m);
        // A move from rest keeps its command at the step (its figures were tuned so); a
        // re-plan from a moving state, which a ramp makes every step, its mean.
        let u = if self.plan.rate == 0.0 && self.plan.torque == 0.0 {
            at_t
        } else {
            self.plan.mean_command(t, period)
        };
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
            assert!(arcs.iter().sum::<f64>() > 0.0);
        }
    }

    #[test]
    fn ten_degree_roll_takes_about_the_time_optimal_duration() {
        // docs/design.md §7: 0.226 s at the full ±1.94 N m.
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
            let sp = p.sample(k as f64 * 0.0025, 0.0, plain, &ROLL, 0.0025);
            let angle = sp.error;
            assert!(angle >= last - 1e-12 && angle <= target + 1e-12);
            assert!(sp.feed_forward.abs() <= ROLL.u_max + 1e-12);
            last = angle;
        }
        assert!((last - target).abs() < 1e-12);
    }

    #[test]
    fn a_move_replanned_midway_ends_on_the_last_goal() {
        let mut p = Profile::at_rest(0.0);
        p.retarget(0.0, 0.1, 0.1, &ROLL);
        p.retarget(0.05, 0.05, -0.05, &ROLL);
        let end = p.sample(2.0, 0.0, plain, &ROLL, 0.0025);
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

    /// A tiny deterministic generator (the core draws no unseeded random numbers; tests
    /// neither).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn a_move_from_any_moving_state_ends_at_rest_on_the_goal() {
        // The re-plan's solve must find the time-optimal arcs from every state a plan passes
        // through (|τ| ≤ U) and any goal, on roll and on the fast-lag yaw.
        let yaw = AxisModel {
            inertia: 0.028,
            tau: 0.02,
            u_max: 0.12,
        };
        let mut seed = 7;
        for m in [ROLL, yaw] {
            for _ in 0..20_000 {
                let rate = (lcg(&mut seed) - 0.5) * 8.0;
                let torque = (lcg(&mut seed) * 2.0 - 1.0) * m.u_max;
                let delta = (lcg(&mut seed) - 0.5) * 4.0;
                let (arcs, u) = solve_from(rate, torque, delta, &m)
                    .unwrap_or_else(|| panic!("{m:?}: no plan from ω {rate} τ {torque} Δ {delta}"));
                assert!(arcs.iter().all(|a| *a >= 0.0 && a.is_finite()), "{arcs:?}");
                assert_eq!(u.abs(), m.u_max);
                let mut s = (0.0, rate, torque);
                for (k, arc) in arcs.iter().enumerate() {
                    s = propagate(s, if k == 1 { -u } else { u }, *arc, &m);
                }
                assert!(
                    (s.0 - delta).abs() < 1e-6 * delta.abs().max(1e-3)
                        && s.1.abs() < 1e-6
                        && s.2.abs() < 1e-6 * m.u_max,
                    "ω {rate} τ {torque} Δ {delta}: end {s:?}"
                );
            }
        }
    }

    #[test]
    fn a_target_nudged_every_step_is_replanned_by_refinement_to_the_full_solve() {
        // The position loop moves the lean target a little at every update: each re-plan is
        // refined from the plan it replaces, and must be the plan the full solve makes (the
        // time-optimal move is unique), found without it most of the time (here 91 %, the
        // noise being large for 10 ms; in LOITER's flight 99.7 %).
        let mut seed = 3;
        let mut p = Profile::at_rest(0.0);
        let mut goal = 0.0;
        let (mut refined, mut moving) = (0, 0);
        for k in 0..4000 {
            let now = k as f64 * 0.01;
            // A slow wander with noise on it, as a lean in gusty wind.
            let target = 0.1 * (0.3 * now).sin() + 0.004 * (lcg(&mut seed) - 0.5);
            let t = now - p.plan.start;
            let ((_, rate, torque), _) = p.plan.at(t, &ROLL);
            let hint = p.plan.hint(t);
            p.retarget(now, target, target - goal, &ROLL);
            goal = target;
            if rate == 0.0 && torque == 0.0 {
                continue;
            }
            moving += 1;
            let d = p.plan.goal - p.plan.base;
            let (full, u) = solve_from(rate, torque, d, &ROLL).expect("a full solve");
            assert_eq!(p.plan.u, u, "step {k}: the command's sign");
            for (a, b) in p.plan.arcs.iter().zip(full) {
                assert!(
                    (a - b).abs() < 1e-6 * ROLL.tau,
                    "step {k}: {:?} vs {full:?}",
                    p.plan.arcs
                );
            }
            if hint
                .and_then(|h| refine_from(rate, torque, d, &ROLL, h, 1e-9))
                .is_some()
            {
                refined += 1;
            }
            p.sample(now, 0.0, plain, &ROLL, 0.0025);
        }
        assert!(moving > 3000, "{moving} re-plans from a moving state");
        assert!(
            refined as f64 > 0.85 * moving as f64,
            "{refined} of {moving} refined"
        );
    }

    #[test]
    fn the_excursion_bound_is_never_below_the_excursion() {
        let mut seed = 5;
        for _ in 0..2000 {
            let mut p = Profile::at_rest((lcg(&mut seed) - 0.5) * 0.5);
            let mut now = 0.0;
            for _ in 0..5 {
                let target = (lcg(&mut seed) - 0.5) * 1.0;
                p.retarget(now, target, target - p.goal(), &ROLL);
                now += lcg(&mut seed) * 0.2;
                p.sample(now, 0.0, plain, &ROLL, 0.0025);
                assert!(p.excursion_bound(now) >= p.excursion(now));
            }
        }
    }

    #[test]
    fn a_burst_of_targets_never_asks_for_more_than_the_authority() {
        // The hostile-target tumble: targets a few steps apart, each a new plan. Superposed,
        // their ±U summed to several times the authority. Whatever the burst, the
        // feed-forward stays within ±U, the reference acceleration within U/I, and the
        // reference rate within a full-range rest-to-rest move's peak.
        let span = 30f64.to_radians();
        let mut peak_rate = 0.0f64;
        let mut p = Profile::at_rest(-span);
        p.retarget(0.0, span, 2.0 * span, &ROLL);
        for k in 0..400 {
            peak_rate = peak_rate.max(
                p.sample(k as f64 * 0.0025, 0.0, plain, &ROLL, 0.0025)
                    .rate
                    .abs(),
            );
        }
        let mut seed = 11;
        for burst in 0..200 {
            let mut p = Profile::at_rest(0.0);
            let mut now = 0.0;
            let mut goal = 0.0;
            for _ in 0..(2 + burst % 30) {
                let target = (lcg(&mut seed) * 2.0 - 1.0) * span;
                p.retarget(now, target, target - goal, &ROLL);
                goal = target;
                for _ in 0..1 + (lcg(&mut seed) * 12.0) as usize {
                    let sp = p.sample(now, 0.0, plain, &ROLL, 0.0025);
                    assert!(
                        sp.feed_forward.abs() <= ROLL.u_max * (1.0 + 1e-12),
                        "burst {burst}: feed-forward {} past U {}",
                        sp.feed_forward,
                        ROLL.u_max
                    );
                    assert!(
                        sp.accel.abs() <= ROLL.u_max / ROLL.inertia * (1.0 + 1e-9),
                        "burst {burst}: acceleration {}",
                        sp.accel
                    );
                    assert!(
                        sp.rate.abs() <= peak_rate * (1.0 + 1e-9),
                        "burst {burst}: rate {} past {peak_rate}",
                        sp.rate
                    );
                    now += 0.0025;
                }
            }
            // And it still ends at rest on the last target.
            let end = p.sample(now + 2.0, 0.0, plain, &ROLL, 0.0025);
            assert!((end.error - goal).abs() < 1e-6 && end.rate == 0.0 && end.feed_forward == 0.0);
        }
    }

    #[test]
    fn a_target_moving_every_step_is_followed_without_chattering() {
        // A ramp (a yaw stick: the target moves every step) re-plans every step from a moving
        // state. The reference must keep the target's rate a steady stopping distance behind
        // it, and the feed-forward must be the small steady command the model needs, not the
        // ±U each fresh plan starts with.
        let rate = 45f64.to_radians();
        let mut p = Profile::at_rest(0.0);
        let mut goal = 0.0;
        let mut lag = (f64::INFINITY, 0.0f64);
        for k in 0..800 {
            let now = k as f64 * 0.0025;
            let target = rate * now;
            p.retarget(now, target, target - goal, &ROLL);
            goal = target;
            let sp = p.sample(now, 0.0, plain, &ROLL, 0.0025);
            assert!(sp.feed_forward.abs() <= ROLL.u_max * (1.0 + 1e-12));
            if now > 1.0 {
                lag = (lag.0.min(target - sp.error), lag.1.max(target - sp.error));
                assert!(
                    (sp.rate - rate).abs() < 1e-3 * rate,
                    "rate {} at {now}",
                    sp.rate
                );
                assert!(
                    sp.feed_forward.abs() < 0.05 * ROLL.u_max,
                    "feed-forward {} at {now}",
                    sp.feed_forward
                );
            }
        }
        assert!(
            lag.1 < 3f64.to_radians() && lag.1 - lag.0 < 0.01f64.to_radians(),
            "lag {:?}°",
            (lag.0.to_degrees(), lag.1.to_degrees())
        );
    }
}
