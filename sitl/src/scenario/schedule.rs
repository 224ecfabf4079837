//! The schedule of targets: steps, ramps and doublets per channel, evaluated at any time.

use serde::Deserialize;

/// What a target event commands. Units follow the channel: degrees for the attitude axes,
/// metres per second (up) for climb. (No altitude channel: the core holds the height it has
/// and takes climb rates, so a climb target is how a scenario moves it.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    /// Roll angle, degrees.
    Roll,
    /// Pitch angle, degrees.
    Pitch,
    /// Yaw (heading) angle, degrees.
    Yaw,
    /// Climb rate, metres per second up.
    Climb,
}

/// The shape of one target event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// The target jumps to `value` at the event time.
    Step {
        /// The new target.
        value: f64,
    },
    /// The target moves linearly from its current value to `value` over `duration_s`.
    Ramp {
        /// The target at the end of the ramp.
        value: f64,
        /// Length of the ramp, s.
        duration_s: f64,
    },
    /// The target goes `+amplitude` for `width_s`, then `−amplitude` for `width_s`, then back.
    Doublet {
        /// Offset from the current target, both ways.
        amplitude: f64,
        /// Length of each half, s.
        width_s: f64,
    },
}

/// One scheduled change of a target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// The channel it commands.
    pub channel: Channel,
    /// When it starts, s.
    pub at_s: f64,
    /// What it does.
    pub shape: Shape,
}

/// A `[[target]]` table as written; checked into a [`Target`] (with `try_from`) once its
/// span is known, so that a ramp without a duration is refused with the line of its table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTarget {
    kind: Kind,
    axis: Channel,
    at_s: f64,
    value: f64,
    duration_s: Option<f64>,
}

#[derive(Debug, Deserialize, Clone, Copy)]
#[serde(rename_all = "snake_case")]
enum Kind {
    Step,
    Ramp,
    Doublet,
}

impl TryFrom<RawTarget> for Target {
    type Error = String;

    fn try_from(raw: RawTarget) -> Result<Self, String> {
        if !(raw.at_s.is_finite() && raw.at_s >= 0.0) {
            return Err(format!("at_s must be a time ≥ 0, got {}", raw.at_s));
        }
        if !raw.value.is_finite() {
            return Err(format!("value must be finite, got {}", raw.value));
        }
        let duration = |kind: &str| match raw.duration_s {
            Some(d) if d.is_finite() && d > 0.0 => Ok(d),
            Some(d) => Err(format!("duration_s of a {kind} must be > 0, got {d}")),
            None => Err(format!("a {kind} needs duration_s")),
        };
        let shape = match raw.kind {
            Kind::Step if raw.duration_s.is_some() => {
                return Err("a step takes no duration_s".into());
            }
            Kind::Step => Shape::Step { value: raw.value },
            Kind::Ramp => Shape::Ramp {
                value: raw.value,
                duration_s: duration("ramp")?,
            },
            Kind::Doublet => Shape::Doublet {
                amplitude: raw.value,
                width_s: duration("doublet")?,
            },
        };
        Ok(Target {
            channel: raw.axis,
            at_s: raw.at_s,
            shape,
        })
    }
}

impl Target {
    /// The target of this event's channel at `t`, given the value `before` it started.
    fn value_at(&self, before: f64, t: f64) -> f64 {
        let s = t - self.at_s;
        match self.shape {
            Shape::Step { value } => value,
            Shape::Ramp { value, duration_s } => {
                before + (value - before) * (s / duration_s).clamp(0.0, 1.0)
            }
            Shape::Doublet { amplitude, width_s } => {
                if s < width_s {
                    before + amplitude
                } else if s < 2.0 * width_s {
                    before - amplitude
                } else {
                    before
                }
            }
        }
    }
}

/// All target events of a run, ordered by time (ties keep the file's order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Schedule {
    events: Vec<Target>,
}

impl Schedule {
    /// A schedule of `events`, in any order.
    pub fn new(mut events: Vec<Target>) -> Self {
        events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Schedule { events }
    }

    /// The events, ordered by time.
    pub fn events(&self) -> &[Target] {
        &self.events
    }

    /// The target of `channel` at `t`, starting from `initial` before any event.
    pub fn value(&self, channel: Channel, initial: f64, t: f64) -> f64 {
        self.events
            .iter()
            .filter(|e| e.channel == channel && e.at_s <= t)
            .fold(initial, |before, e| e.value_at(before, t))
    }

    /// The first step of `channel`: its time, the target just before it and after it.
    pub fn first_step(&self, channel: Channel, initial: f64) -> Option<(f64, f64, f64)> {
        let (i, at_s, value) = self
            .events
            .iter()
            .enumerate()
            .find_map(|(i, e)| match e.shape {
                Shape::Step { value } if e.channel == channel => Some((i, e.at_s, value)),
                _ => None,
            })?;
        let before = self.events[..i]
            .iter()
            .filter(|p| p.channel == channel)
            .fold(initial, |b, p| p.value_at(b, at_s));
        Some((at_s, before, value))
    }

    /// The earliest event of `channel` strictly after `t`.
    pub fn next_after(&self, channel: Channel, t: f64) -> Option<f64> {
        self.events
            .iter()
            .filter(|e| e.channel == channel && e.at_s > t)
            .map(|e| e.at_s)
            .next()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(channel: Channel, at_s: f64, shape: Shape) -> Target {
        Target {
            channel,
            at_s,
            shape,
        }
    }

    #[test]
    fn steps_ramps_and_doublets_compose_in_time_order() {
        let s = Schedule::new(vec![
            target(
                Channel::Roll,
                1.0,
                Shape::Ramp {
                    value: 0.0,
                    duration_s: 0.5,
                },
            ),
            target(Channel::Roll, 0.2, Shape::Step { value: 10.0 }),
            target(
                Channel::Pitch,
                0.0,
                Shape::Doublet {
                    amplitude: 5.0,
                    width_s: 0.1,
                },
            ),
        ]);
        assert_eq!(s.value(Channel::Roll, 0.0, 0.1), 0.0);
        assert_eq!(s.value(Channel::Roll, 0.0, 0.2), 10.0);
        assert_eq!(s.value(Channel::Roll, 0.0, 1.25), 5.0);
        assert_eq!(s.value(Channel::Roll, 0.0, 2.0), 0.0);
        assert_eq!(s.value(Channel::Pitch, 1.0, 0.05), 6.0);
        assert_eq!(s.value(Channel::Pitch, 1.0, 0.15), -4.0);
        assert_eq!(s.value(Channel::Pitch, 1.0, 0.25), 1.0);
        assert_eq!(s.value(Channel::Yaw, 7.0, 0.25), 7.0);
        assert_eq!(s.first_step(Channel::Roll, 0.0), Some((0.2, 0.0, 10.0)));
        assert_eq!(s.next_after(Channel::Roll, 0.2), Some(1.0));
        assert_eq!(s.first_step(Channel::Pitch, 0.0), None);
    }
}
