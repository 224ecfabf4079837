//! The paper's cost (eq. 24) of one axis, measured on an in-process closed-loop run.
//!
//! The run: hover with ideal sensors and the true attitude, feed-forward off (the feedback
//! loop is what is tuned), a 10° step of the axis at [`STEP_AT_S`] and an external torque step
//! on that axis at [`DISTURBANCE_AT_S`] that stays to the end (the paper's "external
//! disturbance": the integrator has to take it). The cost over the samples from the step on,
//! with `e` the error as a share of the step, `U` the axis' torque demand (N m), `t` the time
//! since the step and `dt` the control period:
//!
//! `J = Σ (R e² + t U²) dt`
//!
//! eq. (24) in the time-discrete form (the `dt` makes it independent of the control rate).
//! The paper weights the yaw cost's control term by R_ψ instead; that is the same minimiser as
//! weighting the error by 1/R_ψ, so here R always weights the error.

use std::path::Path;

use crate::scenario::figures::Axis;
use crate::scenario::schema::Scenario;
use crate::scenario::trajectory::Trajectory;

/// When the evaluation run steps the axis, s.
pub const STEP_AT_S: f64 = 0.1;
/// When the disturbance torque comes on, s.
pub const DISTURBANCE_AT_S: f64 = 0.8;
/// The step, degrees.
pub const STEP_DEG: f64 = 10.0;
/// An error beyond this many steps means the vehicle was lost: the run costs [`LOST`] more.
const LOST_AT: f64 = 9.0;
/// The extra cost of a lost vehicle.
const LOST: f64 = 1e3;

/// The axis' index in the per-axis arrays of a sample.
pub fn index(axis: Axis) -> usize {
    match axis {
        Axis::Roll => 0,
        Axis::Pitch => 1,
        Axis::Yaw => 2,
    }
}

/// Length of the evaluation run of `axis`, s: the yaw axis is slower (bounds 0.7 s against
/// 1.7 s of settling), so it gets more time.
pub fn horizon_s(axis: Axis) -> f64 {
    match axis {
        Axis::Roll | Axis::Pitch => 1.2,
        Axis::Yaw => 2.0,
    }
}

/// The disturbance torque of `axis`, N m: 0.1 N m on roll and pitch (docs/design.md §7), 0.02
/// on yaw (an eighth of its hover authority, as 0.1 is of roll's).
fn disturbance_nm(axis: Axis) -> f64 {
    match axis {
        Axis::Roll | Axis::Pitch => 0.1,
        Axis::Yaw => 0.02,
    }
}

/// The scenario text shared by the evaluation and the report runs.
fn hover_text(description: &str, duration_s: f64) -> String {
    format!(
        "description = \"{description}, on truth because eq. (24) tunes the controller alone\"\nduration_s = {duration_s}\nmode = \"guided_nogps\"\n\
         [plant]\nsensor_noise = false\n[plant.initial]\nposition_ned = [0.0, 0.0, -10.0]\n\
         motors_at_hover = true\n"
    )
}

fn step_text(axis: Axis, at_s: f64) -> String {
    format!(
        "[[target]]\nkind = \"step\"\naxis = \"{}\"\nat_s = {at_s}\nvalue = {STEP_DEG}\n",
        axis.name()
    )
}

const FEEDBACK_ONLY: &str = "[controller]\nfeed_forward = false\nattitude = \"truth\"\n";

fn parse(name: &str, text: &str) -> Scenario {
    Scenario::parse(Path::new(name), text)
        .unwrap_or_else(|e| panic!("the built-in {name} scenario is valid: {e}"))
}

/// The evaluation run of `axis` (without the gains: the caller adds them as overrides).
pub fn evaluation(axis: Axis) -> Scenario {
    let mut torque = [0.0; 3];
    torque[index(axis)] = disturbance_nm(axis);
    let text = format!(
        "{}[[plant.disturbances]]\nat_s = {DISTURBANCE_AT_S}\ntorque_nm = {torque:?}\n{FEEDBACK_ONLY}{}",
        hover_text("sitl tune: step and disturbance", horizon_s(axis)),
        step_text(axis, STEP_AT_S)
    );
    parse(&format!("tune-{}", axis.name()), &text)
}

/// The report run of `axis`: the feedback-only 10° step of the shipped
/// `{roll,pitch,yaw}-step-feedback` scenarios (step at 0.5 s; 2 s, yaw 3 s).
pub fn report(axis: Axis) -> Scenario {
    let duration = if axis == Axis::Yaw { 3.0 } else { 2.0 };
    let text = format!(
        "{}{FEEDBACK_ONLY}{}",
        hover_text("sitl tune: feedback-only step", duration),
        step_text(axis, 0.5)
    );
    parse(&format!("{}-step-feedback", axis.name()), &text)
}

/// Eq. (24) of `axis` on a run of [`evaluation`] with error weight `r`.
pub fn cost(run: &Trajectory, axis: Axis, r: f64) -> f64 {
    let i = index(axis);
    let dt = match run.samples.as_slice() {
        [a, b, ..] => b.t - a.t,
        _ => return f64::INFINITY,
    };
    let mut j = 0.0;
    let mut lost = false;
    for s in run.samples.iter().filter(|s| s.t >= STEP_AT_S) {
        let e = (s.target_deg[i] - s.attitude_deg[i]) / STEP_DEG;
        let u = s.torque_nm[i];
        lost |= e.abs() > LOST_AT;
        j += (r * e * e + (s.t - STEP_AT_S) * u * u) * dt; // eq. (24)
    }
    if lost { j + LOST } else { j }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::trajectory::Sample;

    #[test]
    fn the_built_in_scenarios_parse() {
        for axis in Axis::ALL {
            let e = evaluation(axis);
            assert_eq!(e.plant.disturbances.len(), 1);
            assert!(!e.controller.feed_forward);
            assert_eq!(report(axis).schedule.events().len(), 1);
        }
    }

    #[test]
    fn cost_adds_weighted_error_and_time_weighted_energy() {
        // Error of a whole step (e = 1) and 1 N m throughout, for 1.1 s at 100 Hz.
        let samples = (0..=110)
            .map(|k| Sample {
                t: k as f64 * 0.01,
                target_deg: [STEP_DEG, 0.0, 0.0],
                torque_nm: [1.0, 0.0, 0.0],
                ..Sample::default()
            })
            .collect();
        let run = Trajectory { samples };
        let j = cost(&run, Axis::Roll, 2.0);
        // Σ (R e² + (t − t_step) U²) dt over the samples from the step on.
        let expect: f64 = run
            .samples
            .iter()
            .filter(|s| s.t >= STEP_AT_S)
            .map(|s| (2.0 + (s.t - STEP_AT_S)) * 0.01)
            .sum();
        assert!((j - expect).abs() < 1e-9, "{j} vs {expect}");
        assert!(j > 2.5 && j < 2.55, "about R · 1 s + ½ (1 s)² · 1 N² m²");
        assert_eq!(cost(&run, Axis::Pitch, 2.0), 0.0);
    }
}
