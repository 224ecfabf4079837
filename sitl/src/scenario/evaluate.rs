//! From a recorded run to its figures: which windows the metrics are measured over.
//!
//! - A step figure is measured on the axis's first `step` target, from its time to the next
//!   event that could disturb it (another target of that axis, a disturbance or a fault) or the
//!   end of the run.
//! - A disturbance figure is measured from the first disturbance or fault to the next
//!   disturbance, fault or target event, or the end of the run; on every axis.
//! - `tilt.level_s` is measured from the start to the first scheduled event (or the end).
//! - Tracking, altitude, estimator, mixer and vehicle figures cover the whole run.

use super::announce::{Announcement, Kind};
use super::figures::{
    AltitudeMetric, Axis, AxisMetric, EstimatorMetric, Figures, Group, Leg, MixerMetric,
    PositionMetric, TiltMetric, VehicleMetric,
};
use super::metrics::{Step, Trace, enters_for_good, error_stats};
use super::schedule::{Channel, Schedule};
use super::trajectory::{Sample, Trajectory};

/// The band around level, in degrees, that `tilt.level_s` waits for.
pub const LEVEL_BAND_DEG: f64 = 2.0;

/// What the evaluation needs to know about the run besides its samples.
#[derive(Debug, Clone)]
pub struct RunInfo<'a> {
    /// The targets.
    pub schedule: &'a Schedule,
    /// Roll, pitch, yaw targets before any event, degrees.
    pub initial_target_deg: [f64; 3],
    /// Times of every disturbance and fault onset, s.
    pub upsets_s: Vec<f64>,
    /// The estimator's attitude is the one fed back.
    pub estimator_in_loop: bool,
    /// What the vehicle announced (the EKF failsafe, GPS glitches).
    pub announcements: &'a [Announcement],
    /// Length of a control frame, s.
    pub frame_s: f64,
    /// End of the run, s.
    pub duration_s: f64,
    /// Run time from which the estimator's errors are measured, s.
    pub estimator_from_s: f64,
    /// Run time from which the position figures are measured, s.
    pub position_from_s: f64,
    /// Times at which a `[[command]]` changed the mode (not the vehicle's own change), s.
    pub mode_commands_s: Vec<f64>,
    /// `[[command]]`s the vehicle refused.
    pub commands_refused: usize,
    /// The mission's waypoints, in order.
    pub waypoints: Vec<Waypoint>,
    /// WPNAV_SPEED (m/s), WPNAV_ACCEL (m/s²) and PSC_JERK_XY (m/s³): what a leg's time is
    /// predicted with.
    pub wp_limits: [f64; 3],
}

/// The time of a straight leg of `d` m flown from rest to rest at speed `v`, acceleration `a`
/// and jerk `j` (the jerk-limited trapezoid ArduCopter's S-curve flies when it stops at a
/// waypoint, as Kestrel's navigator does at every one): `d/v + v/a + a/j` when the cruise speed
/// is reached, else the accelerate-and-brake time `2·sqrt(d/a)`.
pub fn leg_time(d: f64, [v, a, j]: [f64; 3]) -> f64 {
    let ramp = v / a + a / j;
    if d >= v * ramp {
        d / v + ramp
    } else {
        2.0 * (d / a).sqrt()
    }
}

/// A mission waypoint in the plant's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// Its mission item (sequence number, home 0).
    pub item: u16,
    /// North and east of the plant's home, m.
    pub ne_m: [f64; 2],
    /// Acceptance radius, m.
    pub radius_m: f64,
}

/// Speed of the position target below which it counts as held still, m/s.
pub const HOLD_STILL_M_S: f64 = 0.05;

impl Axis {
    /// Every axis, in order.
    pub const ALL: [Axis; 3] = [Axis::Roll, Axis::Pitch, Axis::Yaw];

    /// The schedule channel commanding this axis.
    pub fn channel(self) -> Channel {
        match self {
            Axis::Roll => Channel::Roll,
            Axis::Pitch => Channel::Pitch,
            Axis::Yaw => Channel::Yaw,
        }
    }
}

impl RunInfo<'_> {
    /// The first of `candidates` after `t`, or the end of the run.
    fn window_end(&self, t: f64, candidates: impl Iterator<Item = f64>) -> f64 {
        candidates
            .filter(|&c| c > t)
            .fold(self.duration_s, f64::min)
    }

    fn upsets_after(&self, t: f64) -> impl Iterator<Item = f64> + '_ {
        self.upsets_s.iter().copied().filter(move |&u| u > t)
    }

    fn targets_after(&self, t: f64) -> impl Iterator<Item = f64> + '_ {
        self.schedule
            .events()
            .iter()
            .map(|e| e.at_s)
            .filter(move |&e| e > t)
    }
}

/// The figures of `run`.
pub fn figures(run: &Trajectory, info: &RunInfo) -> Figures {
    let t = run.column(|s| s.t);
    let mut figures = Figures::default();
    for (i, axis) in Axis::ALL.into_iter().enumerate() {
        let target = run.column(|s| s.target_deg[i]);
        let response = run.column(|s| s.attitude_deg[i]);
        let trace = Trace {
            t: &t,
            target: &target,
            response: &response,
        };
        figures
            .axes
            .insert(axis, axis_figures(&trace, axis, i, info));
    }
    figures.tilt = tilt_figures(run, &t, info);
    let altitude = run.column(|s| s.altitude_m);
    let altitude_target = run.column(|s| s.altitude_target_m);
    let trace = Trace {
        t: &t,
        target: &altitude_target,
        response: &altitude,
    };
    figures.altitude = Group::from([
        (AltitudeMetric::MaxDeviationM, Some(trace.max_deviation())),
        (AltitudeMetric::RmsDeviationM, Some(trace.rms_error())),
    ]);
    figures.estimator = estimator_figures(run, info);
    figures.vehicle = vehicle_figures(run, info);
    (figures.position, figures.legs) = position_figures(run, info);
    let saturated_frames = run.samples.iter().filter(|s| s.saturated).count();
    figures.mixer = Group::from([(
        MixerMetric::SaturationS,
        Some(saturated_frames as f64 * info.frame_s),
    )]);
    figures
}

/// The navigation filter against the truth (the filter runs, and is measured, whether or not
/// the controller flies on it): its errors from `estimator_from_s` on, the attitude error of
/// the whole run beside them, the GPS counts over the whole run.
fn estimator_figures(run: &Trajectory, info: &RunInfo) -> Group<EstimatorMetric> {
    use EstimatorMetric as M;
    let mut group = Group::from([(M::FromS, Some(info.estimator_from_s))]);
    if let Some(e) = error_stats(run.column(|s| s.estimate_error_deg)) {
        group.extend([
            (M::AttitudeErrorRunRmsDeg, Some(e.rms)),
            (M::AttitudeErrorRunMaxDeg, Some(e.max)),
        ]);
    }
    let measured = |read: fn(&Sample) -> f64| -> Vec<f64> {
        let from = run.samples.iter().filter(|s| s.t >= info.estimator_from_s);
        from.map(read).collect()
    };
    let mut put = |errors: Vec<f64>, [rms, max, p95]: [EstimatorMetric; 3]| {
        if let Some(e) = error_stats(errors) {
            group.extend([(rms, Some(e.rms)), (max, Some(e.max)), (p95, Some(e.p95))]);
        }
    };
    put(
        measured(|s| s.estimate_error_deg),
        [
            M::AttitudeErrorRmsDeg,
            M::AttitudeErrorMaxDeg,
            M::AttitudeErrorP95Deg,
        ],
    );
    put(
        measured(|s| s.horizontal_error_m),
        [
            M::HorizontalErrorRmsM,
            M::HorizontalErrorMaxM,
            M::HorizontalErrorP95M,
        ],
    );
    put(
        measured(|s| s.vertical_error_m),
        [
            M::VerticalErrorRmsM,
            M::VerticalErrorMaxM,
            M::VerticalErrorP95M,
        ],
    );
    put(
        measured(|s| s.velocity_error_m_s),
        [
            M::VelocityErrorRmsMS,
            M::VelocityErrorMaxMS,
            M::VelocityErrorP95MS,
        ],
    );
    if run.samples.is_empty() {
        return group;
    }
    let frames = |f: fn(&Sample) -> bool| run.samples.iter().filter(|s| f(s)).count() as f64;
    group.extend([
        (
            M::HorizontalValidS,
            Some(frames(|s| s.horizontal_error_m.is_finite()) * info.frame_s),
        ),
        (
            M::GpsGlitchingS,
            Some(frames(|s| s.gps_glitching) * info.frame_s),
        ),
        (
            M::GpsRejected,
            run.samples.last().map(|s| s.gps_rejected as f64),
        ),
    ]);
    group
}

/// The vehicle's mode and arming at the end, when it first changed mode on its own, when its
/// EKF failsafe triggered and how often it announced a GPS glitch.
fn vehicle_figures(run: &Trajectory, info: &RunInfo) -> Group<VehicleMetric> {
    let said = info.announcements;
    let (Some(_), Some(last)) = (run.samples.first(), run.samples.last()) else {
        return Group::new();
    };
    let mut group = Group::from([
        (VehicleMetric::ModeAtEnd, Some(f64::from(last.mode))),
        (
            VehicleMetric::ArmedAtEnd,
            Some(f64::from(u8::from(last.armed))),
        ),
    ]);
    let own_change = run
        .samples
        .windows(2)
        .find(|w| w[1].mode != w[0].mode && !info.mode_commands_s.contains(&w[1].t));
    if let Some(change) = own_change {
        group.insert(VehicleMetric::ModeChangeS, Some(change[1].t));
    }
    // Only a scenario with commands has any to refuse.
    if !info.mode_commands_s.is_empty() || info.commands_refused > 0 {
        group.insert(
            VehicleMetric::CommandsRefused,
            Some(info.commands_refused as f64),
        );
    }
    if let Some(a) = said.iter().find(|a| a.kind == Kind::EkfFailsafe) {
        group.insert(VehicleMetric::EkfFailsafeS, Some(a.t_s));
    }
    if let Some(a) = said.iter().find(|a| a.kind == Kind::FenceBreach) {
        group.insert(VehicleMetric::FenceBreachS, Some(a.t_s));
        let mut after = run.samples.iter().skip_while(|s| s.t < a.t_s);
        if let Some(first) = after.next()
            && let Some(acted) = after.find(|s| s.mode != first.mode)
        {
            group.insert(VehicleMetric::FenceActionDelayS, Some(acted.t - a.t_s));
        }
    }
    let glitches = said.iter().filter(|a| a.kind == Kind::GpsGlitch).count();
    group.insert(VehicleMetric::GpsGlitchAnnouncements, Some(glitches as f64));
    group
}

/// Horizontal distance between two north/east points, m.
fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The truth against the held point, the landing point against home and its target, and the
/// mission's legs (see `docs/scenarios.md`, Position).
fn position_figures(run: &Trajectory, info: &RunInfo) -> (Group<PositionMetric>, Vec<Leg>) {
    use PositionMetric as M;
    let mut group = Group::from([(M::FromS, Some(info.position_from_s))]);
    let ne = |s: &Sample| [s.position_ned_m[0], s.position_ned_m[1]];
    let target = |s: &Sample| [s.position_target_m[0], s.position_target_m[1]];
    let finite = |p: [f64; 2]| p.iter().all(|v| v.is_finite());
    // Held: a target that stands still (moved under HOLD_STILL_M_S since the last frame).
    let held: Vec<f64> = run
        .samples
        .windows(2)
        .filter(|w| w[1].t >= info.position_from_s)
        .filter(|w| {
            let (a, b) = (target(&w[0]), target(&w[1]));
            finite(a) && finite(b) && distance(a, b) <= HOLD_STILL_M_S * info.frame_s
        })
        .map(|w| distance(ne(&w[1]), target(&w[1])))
        .collect();
    if let Some(e) = error_stats(held.iter().copied()) {
        group.extend([
            (M::HoldErrorRmsM, Some(e.rms)),
            (M::HoldErrorMaxM, Some(e.max)),
        ]);
    }
    group.insert(M::HoldS, Some(held.len() as f64 * info.frame_s));
    // The landing: the first disarm after being armed.
    let landed = run
        .samples
        .windows(2)
        .position(|w| w[0].armed && !w[1].armed && w[1].t >= info.position_from_s);
    if let Some(i) = landed {
        let at = &run.samples[i + 1];
        group.insert(M::LandedS, Some(at.t));
        group.insert(M::LandingFromHomeM, Some(distance(ne(at), [0.0, 0.0])));
        let aim = run.samples[..=i]
            .iter()
            .rev()
            .map(target)
            .find(|p| finite(*p));
        if let Some(aim) = aim {
            group.insert(M::LandingFromTargetM, Some(distance(ne(at), aim)));
        }
    }
    let legs = legs(run, info);
    if !info.waypoints.is_empty() {
        let n = info.waypoints.len();
        let reached = legs.iter().filter(|l| l.reached).count();
        group.extend([
            (M::Waypoints, Some(n as f64)),
            (M::WaypointsReached, Some(reached as f64)),
            (M::WaypointsMissed, Some((n - reached) as f64)),
        ]);
        // Every waypoint flown to; the cross-track error over all of their frames.
        if legs.len() == n {
            let worst = legs.iter().map(|l| l.closest_m).fold(0.0, f64::max);
            group.insert(M::ReachDistanceMaxM, Some(worst));
        } else {
            group.insert(M::ReachDistanceMaxM, None);
        }
        let xtrack: Vec<f64> = legs_xtrack(run, info, &legs);
        if let Some(e) = error_stats(xtrack) {
            group.extend([(M::XtrackRmsM, Some(e.rms)), (M::XtrackMaxM, Some(e.max))]);
        }
        let predicted: f64 = legs
            .iter()
            .map(|l| leg_time(l.length_m, info.wp_limits))
            .sum();
        let flown = (legs.len() == n && legs.iter().all(|l| l.time_s.is_some()))
            .then(|| legs.iter().filter_map(|l| l.time_s).sum::<f64>());
        group.insert(M::MissionS, flown);
        if legs.len() == n {
            group.insert(M::MissionPredictedS, Some(predicted));
            group.insert(M::MissionTimeRatio, flown.map(|f| f / predicted));
        }
    }
    (group, legs)
}

/// The frames AUTO flew toward each waypoint: its first and one-past-last sample index.
fn leg_windows(run: &Trajectory, info: &RunInfo) -> Vec<(Waypoint, usize, usize)> {
    let mut out = Vec::new();
    for wp in &info.waypoints {
        let Some(start) = run
            .samples
            .iter()
            .position(|s| s.mission_item == Some(wp.item))
        else {
            break;
        };
        let end = run.samples[start..]
            .iter()
            .position(|s| s.mission_item != Some(wp.item))
            .map_or(run.samples.len(), |n| start + n);
        out.push((*wp, start, end));
    }
    out
}

/// Distance of `p` from the line through `a` and `b` (from `a` if they coincide), m.
fn line_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = dx.hypot(dy);
    if len < 1e-9 {
        return distance(p, a);
    }
    ((p[1] - a[1]) * dx - (p[0] - a[0]) * dy).abs() / len
}

fn legs(run: &Trajectory, info: &RunInfo) -> Vec<Leg> {
    let ne = |s: &Sample| [s.position_ned_m[0], s.position_ned_m[1]];
    let mut previous: Option<[f64; 2]> = None;
    let mut out = Vec::new();
    for (wp, start, end) in leg_windows(run, info) {
        let frames = &run.samples[start..end];
        let from = previous.unwrap_or_else(|| ne(&frames[0]));
        let off: Vec<f64> = frames
            .iter()
            .map(|s| line_distance(ne(s), from, wp.ne_m))
            .collect();
        let e = error_stats(off.iter().copied());
        let closest = frames
            .iter()
            .map(|s| distance(ne(s), wp.ne_m))
            .fold(f64::INFINITY, f64::min);
        // Ended: AUTO went on to another item (or stopped flying) before the end of the run.
        let time_s = (end < run.samples.len()).then(|| run.samples[end].t - frames[0].t);
        out.push(Leg {
            item: wp.item,
            from_ne_m: from,
            to_ne_m: wp.ne_m,
            length_m: distance(from, wp.ne_m),
            time_s,
            xtrack_rms_m: e.map_or(0.0, |e| e.rms),
            xtrack_max_m: e.map_or(0.0, |e| e.max),
            closest_m: closest,
            radius_m: wp.radius_m,
            reached: closest <= wp.radius_m,
        });
        previous = Some(wp.ne_m);
    }
    out
}

/// The cross-track errors of every leg's frames, together.
fn legs_xtrack(run: &Trajectory, info: &RunInfo, legs: &[Leg]) -> Vec<f64> {
    let ne = |s: &Sample| [s.position_ned_m[0], s.position_ned_m[1]];
    leg_windows(run, info)
        .iter()
        .zip(legs)
        .flat_map(|((_, start, end), leg)| {
            run.samples[*start..*end]
                .iter()
                .map(move |s| line_distance(ne(s), leg.from_ne_m, leg.to_ne_m))
        })
        .collect()
}

fn axis_figures(trace: &Trace, axis: Axis, index: usize, info: &RunInfo) -> Group<AxisMetric> {
    let mut group = Group::from([
        (AxisMetric::RmsErrorDeg, Some(trace.rms_error())),
        (AxisMetric::MaxErrorDeg, Some(trace.max_deviation())),
    ]);
    let channel = axis.channel();
    let first_step = info
        .schedule
        .first_step(channel, info.initial_target_deg[index])
        .filter(|(_, from, to)| from != to);
    if let Some((t0, from, to)) = first_step {
        let next_target = info.schedule.next_after(channel, t0);
        let t_end = info.window_end(t0, next_target.into_iter().chain(info.upsets_after(t0)));
        let m = trace.step_metrics(&Step {
            t0,
            from,
            to,
            t_end,
        });
        group.insert(AxisMetric::RiseS, m.rise_s);
        group.insert(AxisMetric::OvershootPct, Some(m.overshoot_pct));
        group.insert(AxisMetric::SettlingS, m.settling_s);
        group.insert(AxisMetric::SteadyErrorDeg, Some(m.steady_error));
    }
    if let Some(td) = info.upsets_s.iter().copied().reduce(f64::min) {
        let t_end = info.window_end(td, info.upsets_after(td).chain(info.targets_after(td)));
        let m = trace.disturbance_metrics(td, t_end);
        group.insert(AxisMetric::PeakDeviationDeg, Some(m.peak_deviation));
        group.insert(AxisMetric::RecoveryS, m.recovery_s);
        group.insert(AxisMetric::ResidualDeg, Some(m.residual));
    }
    group
}

fn tilt_figures(run: &Trajectory, t: &[f64], info: &RunInfo) -> Group<TiltMetric> {
    let tilt_error = |s: &Sample| {
        let roll = (s.attitude_deg[0] - s.target_deg[0]).abs();
        let pitch = (s.attitude_deg[1] - s.target_deg[1]).abs();
        roll.max(pitch)
    };
    let end = info.window_end(0.0, info.targets_after(0.0).chain(info.upsets_after(0.0)));
    // At `end` itself the next target already applies: the window stops short of it.
    let n = t.partition_point(|&ti| ti < end);
    let error: Vec<f64> = run.samples[..n].iter().map(tilt_error).collect();
    let level_s = enters_for_good(&t[..n], &error, LEVEL_BAND_DEG);
    Group::from([(TiltMetric::LevelS, level_s)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::figures::{Key, Lookup};
    use crate::scenario::schedule::{Shape, Target};

    const FRAME: f64 = 0.0025;

    /// A run's facts with nothing scheduled, no upsets and no mission, the estimator in the
    /// loop: each test changes what it needs.
    fn info<'a>(schedule: &'a Schedule, frame_s: f64, duration_s: f64) -> RunInfo<'a> {
        RunInfo {
            schedule,
            initial_target_deg: [0.0; 3],
            upsets_s: vec![],
            estimator_in_loop: true,
            announcements: &[],
            frame_s,
            duration_s,
            estimator_from_s: 0.0,
            position_from_s: 0.0,
            mode_commands_s: vec![],
            commands_refused: 0,
            waypoints: vec![],
            wp_limits: [10.0, 2.5, 5.0],
        }
    }

    /// A run whose roll follows a first-order lag (τ = 40 ms) to a 10° step at 0.5 s, with an
    /// adverse 20° start on pitch that decays with the same lag, and a saturated mixer for the
    /// first 40 frames.
    fn synthetic() -> Trajectory {
        let tau = 0.04;
        let samples = (0..=800)
            .map(|i| {
                let t = i as f64 * FRAME;
                let roll_target = if t >= 0.5 { 10.0 } else { 0.0 };
                let roll = if t >= 0.5 {
                    10.0 * (1.0 - (-(t - 0.5) / tau).exp())
                } else {
                    0.0
                };
                Sample {
                    t,
                    target_deg: [roll_target, 0.0, 0.0],
                    attitude_deg: [roll, 20.0 * (-t / tau).exp(), 0.0],
                    altitude_m: 10.0 + 0.01 * (t * 3.0).sin(),
                    altitude_target_m: 10.0,
                    saturated: i < 40,
                    ..Sample::default()
                }
            })
            .collect();
        Trajectory { samples }
    }

    #[test]
    fn figures_of_a_synthetic_run_are_the_known_ones() {
        let schedule = Schedule::new(vec![Target {
            channel: Channel::Roll,
            at_s: 0.5,
            shape: Shape::Step { value: 10.0 },
        }]);
        let info = RunInfo {
            estimator_in_loop: false,
            ..info(&schedule, FRAME, 2.0)
        };
        let f = figures(&synthetic(), &info);
        let value = |key| match f.get(key) {
            Lookup::Value(v) => v,
            other => panic!("{key}: {other:?}"),
        };
        let rise = value(Key::Axis(Axis::Roll, AxisMetric::RiseS));
        assert!((rise - 0.04 * 9f64.ln()).abs() < 1e-4, "rise {rise}");
        // Pitch starts 20° off and comes within 2° at τ·ln 10, before the step at 0.5 s.
        let level = value(Key::Tilt(TiltMetric::LevelS));
        assert!((level - 0.04 * 10f64.ln()).abs() < 1e-3, "level {level}");
        assert!((value(Key::Mixer(MixerMetric::SaturationS)) - 0.1).abs() < 1e-12);
        assert!((value(Key::Altitude(AltitudeMetric::MaxDeviationM)) - 0.01).abs() < 1e-4);
        assert_eq!(
            f.get(Key::Axis(Axis::Pitch, AxisMetric::RiseS)),
            Lookup::Absent
        );
        assert_eq!(
            f.get(Key::Axis(Axis::Roll, AxisMetric::RecoveryS)),
            Lookup::Absent
        );
        // No horizontal estimate in any frame: its figures do not apply.
        assert_eq!(
            f.get(Key::Estimator(EstimatorMetric::HorizontalErrorP95M)),
            Lookup::Absent
        );
        assert_eq!(
            f.get(Key::Estimator(EstimatorMetric::HorizontalValidS)),
            Lookup::Value(0.0)
        );
    }

    #[test]
    fn estimator_figures_of_a_run_with_known_offsets() {
        // 1000 frames: the attitude estimate 0.3° off throughout; the height 0.2 m high in the
        // first half and 0.4 m low in the second; a horizontal estimate only from frame 200,
        // 1.5 m off, except 10 frames 20 m off (a glitch); the velocity 0.1 m/s off from
        // frame 200; the GPS flagged as glitching for those 10 frames and 3 epochs refused;
        // the mode changes from GUIDED (4) to LAND (9) at frame 800 and the vehicle disarms.
        let samples: Vec<Sample> = (0..1000)
            .map(|i| Sample {
                t: i as f64 * FRAME,
                estimate_error_deg: 0.3,
                vertical_error_m: if i < 500 { 0.2 } else { -0.4 },
                horizontal_error_m: match i {
                    0..200 => f64::NAN,
                    500..510 => 20.0,
                    _ => 1.5,
                },
                velocity_error_m_s: if i < 200 { f64::NAN } else { 0.1 },
                gps_glitching: (500..510).contains(&i),
                gps_rejected: if i >= 505 { 3 } else { 0 },
                mode: if i < 800 { 4 } else { 9 },
                armed: i < 990,
                ..Sample::default()
            })
            .collect();
        let said = [
            Announcement {
                t_s: 500.0 * FRAME,
                text: "GPS Glitch".into(),
                kind: Kind::GpsGlitch,
            },
            Announcement {
                t_s: 800.0 * FRAME,
                text: "EKF Failsafe: changed to LAND mode".into(),
                kind: Kind::EkfFailsafe,
            },
        ];
        let schedule = Schedule::new(vec![]);
        let info = RunInfo {
            announcements: &said,
            ..info(&schedule, FRAME, 1000.0 * FRAME)
        };
        let run = Trajectory { samples };
        let f = figures(&run, &info);
        let value = |m| match f.get(Key::Estimator(m)) {
            Lookup::Value(v) => v,
            other => panic!("{m:?}: {other:?}"),
        };
        use EstimatorMetric as M;
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(close(value(M::AttitudeErrorRmsDeg), 0.3));
        assert!(close(value(M::AttitudeErrorMaxDeg), 0.3));
        assert!(close(value(M::AttitudeErrorP95Deg), 0.3));
        // Height: RMS √((0.2² + 0.4²)/2), max 0.4, and p95 within the 0.4 half.
        assert!(close(value(M::VerticalErrorRmsM), 0.1f64.sqrt()));
        assert!(close(value(M::VerticalErrorMaxM), 0.4));
        assert!(close(value(M::VerticalErrorP95M), 0.4));
        // Horizontal: 800 frames, 10 at 20 m: RMS √((790·1.5² + 10·20²)/800), max 20, p95
        // 1.5 (the glitch is 1.25 % of the frames).
        let rms = ((790.0 * 2.25 + 10.0 * 400.0) / 800.0_f64).sqrt();
        assert!(close(value(M::HorizontalErrorRmsM), rms));
        assert!(close(value(M::HorizontalErrorMaxM), 20.0));
        assert!(close(value(M::HorizontalErrorP95M), 1.5));
        assert!(close(value(M::HorizontalValidS), 800.0 * FRAME));
        assert!(close(value(M::VelocityErrorRmsMS), 0.1));
        assert!(close(value(M::GpsGlitchingS), 10.0 * FRAME));
        assert!(close(value(M::GpsRejected), 3.0));
        let vehicle = |m| f.get(Key::Vehicle(m));
        assert_eq!(vehicle(VehicleMetric::ModeAtEnd), Lookup::Value(9.0));
        assert_eq!(vehicle(VehicleMetric::ArmedAtEnd), Lookup::Value(0.0));
        assert_eq!(
            vehicle(VehicleMetric::ModeChangeS),
            Lookup::Value(800.0 * FRAME)
        );
        assert_eq!(
            vehicle(VehicleMetric::EkfFailsafeS),
            Lookup::Value(800.0 * FRAME)
        );
        assert_eq!(
            vehicle(VehicleMetric::GpsGlitchAnnouncements),
            Lookup::Value(1.0)
        );

        // Measured from frame 500 on (an airborne start aligning in flight): the height's
        // 0.2 m half is left out of its figures, the whole run's attitude stays beside them
        // and the GPS counts still cover the run.
        let from = RunInfo {
            estimator_from_s: 500.0 * FRAME,
            ..info
        };
        let late = figures(&run, &from);
        let value = |m| match late.get(Key::Estimator(m)) {
            Lookup::Value(v) => v,
            other => panic!("{m:?}: {other:?}"),
        };
        assert!(close(value(M::FromS), 500.0 * FRAME));
        assert!(close(value(M::VerticalErrorRmsM), 0.4));
        assert!(close(value(M::AttitudeErrorRunRmsDeg), 0.3));
        assert!(close(value(M::AttitudeErrorRunMaxDeg), 0.3));
        assert!(close(value(M::HorizontalErrorMaxM), 20.0));
        assert!(close(value(M::HorizontalValidS), 800.0 * FRAME));
        assert!(close(value(M::GpsRejected), 3.0));
    }

    #[test]
    fn a_leg_from_rest_to_rest_takes_its_cruise_and_its_ramps() {
        // 50 m at 5 m/s, 2.5 m/s², 5 m/s³: 10 s of distance, 2 s to reach speed, 0.5 s of jerk.
        assert!((leg_time(50.0, [5.0, 2.5, 5.0]) - 12.5).abs() < 1e-12);
        // 4 m: never at 5 m/s; accelerate 2 m and brake 2 m at 2.5 m/s².
        assert!((leg_time(4.0, [5.0, 2.5, 5.0]) - 2.0 * 1.6f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn position_figures_of_a_synthetic_mission() {
        // Frame 0.1 s. Leg to item 2 (10 m north): frames 0-99, the truth 0.5 m east of the
        // line from 0 to 9.9 m north (on it at frame 0). Leg to item 3 (10 m north, 10 m
        // east): frames 100-149, 0.3 m north of the line, to 5 m east only (never reached).
        // Disarmed from frame 150 (at 10.3, 5, 0.3 m from the last target at 10, 5); the
        // target is NaN once disarmed, so the held point is frames 121-149 (the target parked
        // at (10, 5)).
        let sample = |i: usize| {
            let t = i as f64 * 0.1;
            let (item, ne, target) = match i {
                0..100 => {
                    let east = if i == 0 { 0.0 } else { 0.5 };
                    (Some(2), [i as f64 * 0.1, east], [i as f64 * 0.1, 0.0])
                }
                100..120 => {
                    let east = (i - 100) as f64 * 0.25;
                    (Some(3), [10.3, east], [10.0, east])
                }
                120..150 => (Some(3), [10.3, 5.0], [10.0, 5.0]),
                _ => (None, [10.3, 5.0], [f64::NAN, f64::NAN]),
            };
            Sample {
                t,
                position_ned_m: [ne[0], ne[1], -10.0],
                position_target_m: [target[0], target[1], -10.0],
                mission_item: item,
                armed: i < 150,
                ..Sample::default()
            }
        };
        let run = Trajectory {
            samples: (0..160).map(sample).collect(),
        };
        let schedule = Schedule::new(vec![]);
        let info = RunInfo {
            waypoints: vec![
                Waypoint {
                    item: 2,
                    ne_m: [10.0, 0.0],
                    radius_m: 2.0,
                },
                Waypoint {
                    item: 3,
                    ne_m: [10.0, 10.0],
                    radius_m: 2.0,
                },
            ],
            wp_limits: [5.0, 2.5, 5.0],
            ..info(&schedule, 0.1, 16.0)
        };
        let f = figures(&run, &info);
        let value = |m| match f.get(Key::Position(m)) {
            Lookup::Value(v) => v,
            other => panic!("{m:?}: {other:?}"),
        };
        use PositionMetric as M;
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        // Held: frames 121-149 (the target still since the frame before), 0.3 m off.
        assert!(close(value(M::HoldErrorRmsM), 0.3));
        assert!(close(value(M::HoldErrorMaxM), 0.3));
        assert!(close(value(M::HoldS), 2.9));
        assert!(close(value(M::LandedS), 15.0));
        assert!(close(value(M::LandingFromHomeM), 10.3f64.hypot(5.0)));
        assert!(close(value(M::LandingFromTargetM), 0.3));
        assert!(close(value(M::Waypoints), 2.0));
        assert!(close(value(M::WaypointsReached), 1.0));
        assert!(close(value(M::WaypointsMissed), 1.0));
        // The second waypoint's closest approach: 5 m short, 0.3 m north of it.
        assert!(close(value(M::ReachDistanceMaxM), 0.3f64.hypot(5.0)));
        // Cross-track: 99 frames at 0.5 m, one on the line, 50 at 0.3 m.
        let rms = ((99.0 * 0.25 + 50.0 * 0.09) / 150.0_f64).sqrt();
        assert!(close(value(M::XtrackRmsM), rms), "{}", value(M::XtrackRmsM));
        assert!(close(value(M::XtrackMaxM), 0.5));
        // AUTO flew the second leg until the disarm. The prediction: two 10 m legs, too short
        // to reach 5 m/s at 2.5 m/s² and 5 m/s³ (that takes 5·(2 + 0.5) = 12.5 m), so each is
        // 2·sqrt(10/2.5) = 4 s.
        let predicted = 8.0;
        assert!(close(value(M::MissionS), 15.0));
        assert!(close(value(M::MissionPredictedS), predicted));
        assert!(close(value(M::MissionTimeRatio), 15.0 / predicted));
        assert_eq!(f.legs.len(), 2);
        assert_eq!(f.legs[0].time_s, Some(10.0));
        assert!(f.legs[0].reached && !f.legs[1].reached);
        assert_eq!(f.legs[1].from_ne_m, [10.0, 0.0]);
    }
}
