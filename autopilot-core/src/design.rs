//! Analytic gain design: pole placement on the lag + double-integrator plant of eq. (22).
//!
//! Per axis the plant from command `u` (N m, or N for the altitude loop) to angle `y` is
//! `y/u = 1 / (I s² (τ_m s + 1))` (eq. 22 with the arm folded into the torque). Closing the
//! modified PID of eq. (23), `u = Kp e + Ki ∫e − Kd ẏ − Kd2 ÿ`, gives the characteristic polynomial
//!
//! `I τ_m s⁴ + (I + Kd2) s³ + Kd s² + Kp s + Ki`,
//!
//! so angle, rate and acceleration feedback plus the integrator is full state feedback: the four
//! poles are placed at will (docs/design.md §6). The classical PID (D on the error, no Kd2) keeps
//! the s³ coefficient at `I`, so the poles' sum is pinned at `1/τ_m`: the best it can do is four
//! equal poles at `−1/(4 τ_m)`.
//!
//! Everything here is `const` so the parameter table's defaults are computed from the default
//! airframe and the chosen poles, not copied in by hand.

/// Gains of one axis of eq. (23).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisGains {
    /// Proportional gain on the error, N m/rad.
    pub kp: f64,
    /// Integral gain on the error, N m/(rad s).
    pub ki: f64,
    /// Derivative gain on the measured rate, N m s/rad.
    pub kd: f64,
    /// Gain on the measured (filtered) angular acceleration, N m s²/rad.
    pub kd2: f64,
}

/// Closed-loop poles (rad/s, as positive numbers: the poles are at `−p`) of the default roll and
/// pitch design. Two fast poles set the torque-disturbance rejection (0.1 N m peaks near 0.1°);
/// the slow pair carries the integrator, whose zero nearly cancels it for set-point steps.
pub const ROLL_PITCH_POLES: [f64; 4] = [4.0, 10.0, 50.0, 50.0];

/// Closed-loop poles (rad/s) of the default yaw design, placed on the yaw axis' effective lag
/// ([`yaw_lag`]); the fastest stands for the loop's own few-millisecond delays.
pub const YAW_POLES: [f64; 4] = [4.0, 8.0, 30.0, 100.0];

/// Floor of the yaw axis' effective lag, s: sample-and-hold plus the acceleration filter.
pub const MIN_LAG: f64 = 0.01;

/// Square root by Newton's method (`f64::sqrt` is not `const`).
const fn sqrt(x: f64) -> f64 {
    let mut r = if x > 1.0 { x } else { 1.0 };
    let mut k = 0;
    while k < 64 {
        r = 0.5 * (r + x / r);
        k += 1;
    }
    r
}

/// Effective actuator lag of the yaw axis, s. Spinning a rotor up pushes back on the body with
/// `J_r Ω̇` in the same sense as its rising drag torque, so about hover speed Ω0 the yaw torque is
/// `2 kQ Ω0 (1 + a s) δΩ` with `a = J_r / (2 kQ Ω0)`: a zero that (on the default airframe,
/// a = 0.265 s) all but cancels the motor pole at `1/τ_m`. What is left, `τ_m − a`, floored at
/// [`MIN_LAG`], is the lag yaw is designed and feed-forward-planned for.
pub const fn yaw_lag(tau_m: f64, j_rotor: f64, kq: f64, kt: f64, weight: f64) -> f64 {
    let omega_hover = sqrt(weight / (4.0 * kt));
    let lead = j_rotor / (2.0 * kq * omega_hover);
    if tau_m - lead > MIN_LAG {
        tau_m - lead
    } else {
        MIN_LAG
    }
}

/// Closed-loop poles (rad/s) of the default altitude loop (mass instead of inertia).
pub const ALTITUDE_POLES: [f64; 4] = [1.5, 3.0, 12.0, 15.0];

/// Coefficients `[a3, a2, a1, a0]` of `Π (s + p_i) = s⁴ + a3 s³ + a2 s² + a1 s + a0`.
const fn monic_coefficients(poles: [f64; 4]) -> [f64; 4] {
    // c[k] is the coefficient of s^(4-k); multiply in one (s + p) factor at a time.
    let mut c = [1.0, 0.0, 0.0, 0.0, 0.0];
    let mut n = 0;
    while n < 4 {
        let mut k = n + 1;
        while k >= 1 {
            c[k] += poles[n] * c[k - 1];
            k -= 1;
        }
        n += 1;
    }
    [c[1], c[2], c[3], c[4]]
}

/// Gains of the modified PID (eq. 23) that place the closed loop of eq. (22) at `poles`.
pub const fn modified_pid(inertia: f64, tau_m: f64, poles: [f64; 4]) -> AxisGains {
    let [a3, a2, a1, a0] = monic_coefficients(poles);
    let it = inertia * tau_m;
    AxisGains {
        kp: it * a1,
        ki: it * a0,
        kd: it * a2,
        kd2: it * a3 - inertia,
    }
}

/// Gains of the classical PID (D on the error, no Kd2) tuned by the same method: the s³
/// coefficient is fixed at `I`, so the four poles are put together at `−1/(4 τ_m)`.
pub const fn classical_pid(inertia: f64, tau_m: f64) -> AxisGains {
    let p = 1.0 / (4.0 * tau_m);
    let g = modified_pid(inertia, tau_m, [p, p, p, p]);
    AxisGains { kd2: 0.0, ..g }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Evaluate `I τ s⁴ + (I + Kd2) s³ + Kd s² + Kp s + Ki` at a real s.
    fn characteristic(i: f64, tau: f64, g: AxisGains, s: f64) -> f64 {
        i * tau * s.powi(4) + (i + g.kd2) * s.powi(3) + g.kd * s * s + g.kp * s + g.ki
    }

    #[test]
    fn placed_poles_are_roots_of_the_closed_loop() {
        let (i, tau) = (15.19e-3, 0.26);
        let g = modified_pid(i, tau, ROLL_PITCH_POLES);
        for p in ROLL_PITCH_POLES {
            let scale = i * tau * p.powi(4);
            assert!(
                characteristic(i, tau, g, -p).abs() < 1e-9 * scale,
                "pole {p}"
            );
        }
        assert!(g.kp > 0.0 && g.ki > 0.0 && g.kd > 0.0 && g.kd2 > 0.0);
    }

    #[test]
    fn rotor_inertia_all_but_cancels_the_yaw_lag_on_the_default_airframe() {
        let lead: f64 = 6e-5 / (2.0 * 2.48e-7 * (1.295f64 * 9.81 / (4.0 * 1.52e-5)).sqrt());
        assert!((lead - 0.265).abs() < 0.001, "{lead}");
        assert_eq!(yaw_lag(0.26, 6e-5, 2.48e-7, 1.52e-5, 1.295 * 9.81), MIN_LAG);
        let slow = yaw_lag(0.26, 1e-5, 2.48e-7, 1.52e-5, 1.295 * 9.81);
        assert!((slow - (0.26 - lead / 6.0)).abs() < 1e-9);
    }

    #[test]
    fn classical_pid_has_no_acceleration_feedback_and_slow_poles() {
        let (i, tau) = (15.19e-3, 0.26);
        let g = classical_pid(i, tau);
        assert_eq!(g.kd2, 0.0);
        let p = 1.0 / (4.0 * tau);
        assert!(characteristic(i, tau, g, -p).abs() < 1e-12);
    }
}
