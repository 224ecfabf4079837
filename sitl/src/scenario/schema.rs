//! The scenario file: what to fly, under what conditions, and what counts as good enough.
//!
//! The format is documented for users in `docs/scenarios.md`. Every table refuses keys it does
//! not know, and a bad file is refused naming the file, the line and the reason.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

use super::expect::Expect;
use super::schedule::{RawTarget, Schedule, Target};
use crate::plant::PlantOptions;

/// Why a scenario file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read scenario: {error}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The mission file the scenario names (its `mission` key, at `line`) cannot be read or
    /// is refused: the mission's own error names its file and line or JSON path.
    #[error("{file}:{line}: mission: {error}")]
    Mission {
        /// The scenario file.
        file: PathBuf,
        /// 1-based line of the `mission` key.
        line: usize,
        /// The mission file's error (its file, line or JSON path, and reason).
        error: autopilot_core::mission::FormatError,
    },
    /// The mission file the scenario names cannot be read.
    #[error("{file}:{line}: mission: {}: cannot read: {error}", mission.display())]
    MissionIo {
        /// The scenario file.
        file: PathBuf,
        /// 1-based line of the `mission` key.
        line: usize,
        /// The mission file.
        mission: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The file is not a valid scenario: bad TOML, an unknown key, a wrong value.
    #[error("{file}:{line}:{column}: {reason}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        reason: String,
    },
}

/// The flight mode the vehicle is put in, by ArduCopter's name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlightMode {
    /// ArduCopter 0: attitude from the pilot, direct throttle.
    Stabilize,
    /// ArduCopter 2: attitude targets with the altitude held.
    AltHold,
    /// ArduCopter 4: attitude targets, thrust as climb rate.
    Guided,
    /// ArduCopter 20: attitude targets without a position fix.
    #[default]
    GuidedNogps,
    /// ArduCopter 9: level, descend, disarm on touchdown.
    Land,
    /// ArduCopter 5: holds its position; roll and pitch targets are stick velocity requests.
    Loiter,
    /// ArduCopter 6: climbs to RTL_ALT, flies home, lands and disarms.
    Rtl,
    /// ArduCopter 16: holds its position; roll and pitch targets lean it as STABILIZE's sticks.
    #[serde(rename = "poshold")]
    PosHold,
    /// ArduCopter 17: stops and holds its position.
    Brake,
    /// ArduCopter 3: flies the scenario's `mission`.
    Auto,
}

impl FlightMode {
    /// The mode's name in a scenario file.
    pub fn name(self) -> &'static str {
        match self {
            FlightMode::Stabilize => "stabilize",
            FlightMode::AltHold => "alt_hold",
            FlightMode::Guided => "guided",
            FlightMode::GuidedNogps => "guided_nogps",
            FlightMode::Land => "land",
            FlightMode::Loiter => "loiter",
            FlightMode::Rtl => "rtl",
            FlightMode::PosHold => "poshold",
            FlightMode::Brake => "brake",
            FlightMode::Auto => "auto",
        }
    }
}

/// A point given by latitude, longitude and altitude above the plant's home (as
/// MAV_FRAME_GLOBAL_RELATIVE_ALT).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GlobalPoint {
    /// Degrees north.
    pub latitude_deg: f64,
    /// Degrees east.
    pub longitude_deg: f64,
    /// Metres above the plant's home.
    pub altitude_m: f64,
}

/// A `[[command]]` table as written: one thing sent to the vehicle at `at_s`, as a GCS would.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCommand {
    at_s: f64,
    mode: Option<FlightMode>,
    position_ned: Option<[f64; 3]>,
    position_global: Option<GlobalPoint>,
    yaw_deg: Option<f64>,
}

/// What a command does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Change mode as a pilot or GCS asks (refused, and announced, as the vehicle refuses it).
    Mode(FlightMode),
    /// A GUIDED position target: NED from the plant's home, m (`position_global` is turned
    /// into this when the run starts), and an optional heading, degrees.
    Goto(Goal),
}

/// Where a position target goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Goal {
    /// NED from the plant's home, m.
    Ned([f64; 3]),
    /// Latitude, longitude, altitude above home.
    Global(GlobalPoint),
}

/// One command of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// When it is sent, s.
    pub at_s: f64,
    /// What it does.
    pub action: Action,
    /// GUIDED targets: the heading to turn to, degrees.
    pub yaw_deg: Option<f64>,
}

impl TryFrom<RawCommand> for Command {
    type Error = String;

    fn try_from(raw: RawCommand) -> Result<Self, String> {
        if !(raw.at_s.is_finite() && raw.at_s >= 0.0) {
            return Err(format!("at_s must be a time ≥ 0, got {}", raw.at_s));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let action = match (raw.mode, raw.position_ned, raw.position_global) {
            (Some(m), None, None) => Action::Mode(m),
            (None, Some(p), None) if finite(&p) => Action::Goto(Goal::Ned(p)),
            (None, None, Some(g))
                if finite(&[g.latitude_deg, g.longitude_deg, g.altitude_m])
                    && g.latitude_deg.abs() <= 89.0
                    && g.longitude_deg.abs() <= 180.0 =>
            {
                Action::Goto(Goal::Global(g))
            }
            (None, Some(_), None) => return Err("position_ned must be finite".into()),
            (None, None, Some(_)) => {
                return Err("position_global is not a place on Earth".into());
            }
            _ => {
                return Err(
                    "a command needs exactly one of mode, position_ned, position_global".into(),
                );
            }
        };
        if matches!(action, Action::Mode(_)) && raw.yaw_deg.is_some() {
            return Err("yaw_deg goes with a position target, not a mode change".into());
        }
        if raw.yaw_deg.is_some_and(|y| !y.is_finite()) {
            return Err("yaw_deg must be finite".into());
        }
        Ok(Command {
            at_s: raw.at_s,
            action,
            yaw_deg: raw.yaw_deg,
        })
    }
}

/// Which control law runs the attitude loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Law {
    /// The paper's eq. (23): P and I on the error, D and D2 on the measured output.
    #[default]
    Modified,
    /// A classical PID with D on the error, kept for comparison.
    Classical,
}

/// What attitude the controller is fed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttitudeSource {
    /// The autopilot's own estimator, from the simulated IMU.
    #[default]
    Estimator,
    /// The plant's true attitude and rates (a controller-only study).
    Truth,
}

/// `[controller]`: how the autopilot is set up beyond its parameter defaults.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Controller {
    /// The attitude law.
    #[serde(default)]
    pub law: Law,
    /// Feed-forward of a near-time-optimal command profile on target steps.
    #[serde(default = "yes")]
    pub feed_forward: bool,
    /// The attitude fed back.
    #[serde(default)]
    pub attitude: AttitudeSource,
    /// Control (servo frame) rate, Hz: one plant step per frame.
    #[serde(default = "default_rate_hz")]
    pub rate_hz: Positive,
}

impl Default for Controller {
    fn default() -> Self {
        Controller {
            law: Law::default(),
            feed_forward: true,
            attitude: AttitudeSource::default(),
            rate_hz: default_rate_hz(),
        }
    }
}

/// A scenario file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    description: String,
    airframe: Option<PathBuf>,
    #[serde(default)]
    seed: u64,
    duration_s: Positive,
    estimator_from_s: Option<Spanned<f64>>,
    position_from_s: Option<Spanned<f64>>,
    #[serde(default)]
    mode: FlightMode,
    mission: Option<Spanned<PathBuf>>,
    #[serde(default)]
    plant: PlantOptions,
    #[serde(default)]
    controller: Controller,
    #[serde(default)]
    params: BTreeMap<Spanned<String>, f64>,
    #[serde(default)]
    target: Vec<Spanned<RawTarget>>,
    #[serde(default)]
    command: Vec<Spanned<RawCommand>>,
    #[serde(default)]
    expect: Expect,
}

/// A scenario, loaded and checked.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file's stem: the scenario's name in reports.
    pub name: String,
    /// The file it came from.
    pub file: PathBuf,
    /// Free text for reports.
    pub description: String,
    /// The airframe file (resolved against the scenario's folder); `None` for the default.
    pub airframe: Option<PathBuf>,
    /// The seed of every random draw (sensor noise, turbulence).
    pub seed: u64,
    /// Length of the run, s.
    pub duration_s: f64,
    /// Run time from which the estimator's error figures are measured, s (0: the whole run):
    /// a vehicle that starts airborne aligns its filter in flight, which a real one does on
    /// the ground before it takes off.
    pub estimator_from_s: f64,
    /// Run time from which the position figures are measured, s (0: the whole run): a
    /// position mode entered while drifting first brakes.
    pub position_from_s: f64,
    /// The flight mode at the start.
    pub mode: FlightMode,
    /// The mission file (resolved against the scenario's folder) and what it holds.
    pub mission: Option<Mission>,
    /// Mode changes and position targets, in time order.
    pub commands: Vec<Command>,
    /// The plant's set-up (`[plant]`: the plant's own options, with the initial state, wind,
    /// disturbances and faults).
    pub plant: PlantOptions,
    /// Controller set-up.
    pub controller: Controller,
    /// Autopilot parameters overridden by name, with the line each was written on.
    pub params: Vec<Param>,
    /// The targets.
    pub schedule: Schedule,
    /// The bounds the run is judged by.
    pub expect: Expect,
}

/// The scenario's mission file, read.
#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    /// The file (resolved against the scenario's folder).
    pub file: PathBuf,
    /// Its lists (MISSION's item 0 is home).
    pub set: autopilot_core::mission::MissionSet,
}

/// One parameter override.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// The parameter's name.
    pub name: String,
    /// The value to set.
    pub value: f64,
    /// 1-based line of the key in the file, for error messages.
    pub line: usize,
}

impl Param {
    /// Overrides given by name outside a scenario file (a tool, the command line): line 0.
    pub fn list<'a>(overrides: impl IntoIterator<Item = (&'a str, f64)>) -> Vec<Param> {
        overrides
            .into_iter()
            .map(|(name, value)| Param {
                name: name.to_owned(),
                value,
                line: 0,
            })
            .collect()
    }
}

fn yes() -> bool {
    true
}

fn default_rate_hz() -> Positive {
    Positive(400.0)
}

/// A finite number above zero (a duration, a rate); refused where written otherwise.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Deserialize)]
#[serde(try_from = "f64")]
pub struct Positive(f64);

impl Positive {
    /// The number.
    pub fn get(self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for Positive {
    type Error = String;

    fn try_from(v: f64) -> Result<Self, String> {
        if v.is_finite() && v > 0.0 {
            Ok(Positive(v))
        } else {
            Err(format!("must be a number above 0, got {v}"))
        }
    }
}

/// 1-based line and column of byte `offset` in `text`.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.chars().rev().take_while(|&c| c != '\n').count() + 1;
    (line, column)
}

/// Whether a truth scenario's description says that it flies on truth and why: it names
/// "truth" and gives a reason after a "because" (a rule a reader can follow and a loader can
/// check: every such scenario must explain itself, `docs/scenarios.md`).
pub fn says_why_truth(description: &str) -> bool {
    let d = description.to_lowercase();
    match (d.find("truth"), d.find("because")) {
        (Some(_), Some(at)) => d[at + "because".len()..].trim().len() >= 8,
        _ => false,
    }
}

/// The line of `[controller] attitude`, read leniently (every other key ignored).
#[derive(Deserialize)]
struct AttitudeAt {
    controller: Option<ControllerAttitudeAt>,
}

#[derive(Deserialize)]
struct ControllerAttitudeAt {
    attitude: Option<Spanned<AttitudeSource>>,
}

impl Scenario {
    /// Whether the controller flies on the plant's truth (`EST_TRUTH = 1`) rather than on the
    /// vehicle's own sensors.
    pub fn flies_on_truth(&self) -> bool {
        self.controller.attitude == AttitudeSource::Truth
    }

    /// Reads and checks the scenario in `file`.
    pub fn load(file: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(file).map_err(|error| ScenarioError::Io {
            file: file.to_path_buf(),
            error,
        })?;
        Scenario::parse(file, &text)
    }

    /// Checks the scenario text `text`, read from `file` (used to name it and to resolve
    /// the airframe path).
    pub fn parse(file: &Path, text: &str) -> Result<Scenario, ScenarioError> {
        let invalid = |offset: usize, reason: String| {
            let (line, column) = line_column(text, offset);
            ScenarioError::Invalid {
                file: file.to_path_buf(),
                line,
                column,
                reason,
            }
        };
        let raw: File = toml::from_str(text).map_err(|e| {
            let offset = e.span().map_or(0, |s| s.start);
            invalid(offset, e.message().trim().to_string())
        })?;
        let targets = raw
            .target
            .into_iter()
            .map(|t| {
                let start = t.span().start;
                Target::try_from(t.into_inner()).map_err(|reason| invalid(start, reason))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut commands = raw
            .command
            .into_iter()
            .map(|c| {
                let start = c.span().start;
                Command::try_from(c.into_inner()).map_err(|reason| invalid(start, reason))
            })
            .collect::<Result<Vec<_>, _>>()?;
        commands.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let params = raw
            .params
            .iter()
            .map(|(name, value)| Param {
                name: name.get_ref().clone(),
                value: *value,
                line: line_column(text, name.span().start).0,
            })
            .collect();
        if raw.controller.attitude == AttitudeSource::Truth && !says_why_truth(&raw.description) {
            // Only a truth scenario pays for this second, lenient read: it finds the line.
            let offset = toml::from_str::<AttitudeAt>(text)
                .ok()
                .and_then(|a| a.controller)
                .and_then(|c| c.attitude)
                .map_or(0, |a| a.span().start);
            return Err(invalid(
                offset,
                "attitude = \"truth\" flies on the plant's true state (EST_TRUTH = 1), which no \
                 real vehicle has: the description must say so and why, as in \"... on truth \
                 because <reason>\""
                    .into(),
            ));
        }
        let duration_s = raw.duration_s.get();
        // A measurement window's start: at least 0 and before the end of the run.
        let window_start = |from: &Option<Spanned<f64>>, key: &str| match from {
            None => Ok(0.0),
            Some(from) => {
                let v = *from.get_ref();
                if v.is_finite() && (0.0..duration_s).contains(&v) {
                    Ok(v)
                } else {
                    Err(invalid(
                        from.span().start,
                        format!(
                            "{key} must be at least 0 and before the end of the run \
                             ({duration_s} s), got {v}"
                        ),
                    ))
                }
            }
        };
        let estimator_from_s = window_start(&raw.estimator_from_s, "estimator_from_s")?;
        let position_from_s = window_start(&raw.position_from_s, "position_from_s")?;
        let folder = file.parent().unwrap_or(Path::new(""));
        let mission = match &raw.mission {
            None => None,
            Some(m) => {
                let line = line_column(text, m.span().start).0;
                let path = folder.join(m.get_ref());
                let name = path.display().to_string();
                let text =
                    std::fs::read_to_string(&path).map_err(|error| ScenarioError::MissionIo {
                        file: file.to_path_buf(),
                        line,
                        mission: path.clone(),
                        error,
                    })?;
                let set = autopilot_core::mission::read_file(&name, &text).map_err(|error| {
                    ScenarioError::Mission {
                        file: file.to_path_buf(),
                        line,
                        error,
                    }
                })?;
                Some(Mission { file: path, set })
            }
        };
        let uses_auto = raw.mode == FlightMode::Auto
            || commands
                .iter()
                .any(|c| c.action == Action::Mode(FlightMode::Auto));
        if uses_auto && mission.is_none() {
            return Err(invalid(
                0,
                "mode auto flies the scenario's mission: name one with mission = \"FILE\"".into(),
            ));
        }
        Ok(Scenario {
            name: file
                .file_stem()
                .map_or_else(|| "scenario".into(), |s| s.to_string_lossy().into_owned()),
            file: file.to_path_buf(),
            description: raw.description,
            airframe: raw.airframe.map(|a| folder.join(a)),
            seed: raw.seed,
            duration_s,
            estimator_from_s,
            position_from_s,
            mode: raw.mode,
            mission,
            commands,
            plant: raw.plant,
            controller: raw.controller,
            params,
            schedule: Schedule::new(targets),
            expect: raw.expect,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(Path::new("dir/test.toml"), text)
    }

    #[test]
    fn the_estimator_window_starts_inside_the_run() {
        assert_eq!(parse("duration_s = 2\n").unwrap().estimator_from_s, 0.0);
        let s = parse("duration_s = 20\nestimator_from_s = 10.0\n").unwrap();
        assert_eq!(s.estimator_from_s, 10.0);
        for bad in ["-1.0", "20.0", "nan"] {
            let (line, reason) = line_of(&format!("duration_s = 20\n\nestimator_from_s = {bad}\n"));
            assert_eq!(line, 3, "{bad}: {reason}");
            assert!(reason.contains("estimator_from_s"), "{bad}: {reason}");
        }
    }

    fn line_of(text: &str) -> (usize, String) {
        match parse(text).unwrap_err() {
            ScenarioError::Invalid { line, reason, .. } => (line, reason),
            other => panic!("unexpected {other}"),
        }
    }

    #[test]
    fn a_minimal_file_takes_the_defaults() {
        let s = parse("duration_s = 2.0\n").unwrap();
        assert_eq!(s.name, "test");
        assert_eq!(s.mode, FlightMode::GuidedNogps);
        assert_eq!(s.controller, Controller::default());
        assert_eq!(s.plant, PlantOptions::default());
        assert!(s.schedule.events().is_empty());
    }

    #[test]
    fn the_airframe_is_found_beside_the_scenario() {
        let s = parse("duration_s = 1\nairframe = \"../airframes/x.toml\"\n").unwrap();
        assert_eq!(s.airframe, Some(PathBuf::from("dir/../airframes/x.toml")));
    }

    #[test]
    fn an_unknown_key_is_refused_with_its_line() {
        let (line, reason) = line_of("duration_s = 1\n\n[controller]\nfeedforward = true\n");
        assert_eq!(line, 4);
        assert!(reason.contains("feedforward"), "{reason}");
        let (line, reason) = line_of("duration_s = 1\n[plant.initial]\nattitude = [30, 0, 0]\n");
        assert_eq!(line, 3);
        assert!(reason.contains("attitude"), "{reason}");
    }

    #[test]
    fn the_plant_table_is_the_plants_own_options() {
        let text = "duration_s = 1\n[plant]\nsensor_noise = false\n[plant.initial]\n\
                    position_ned = [0, 0, -10]\nattitude_deg = [30, 20, 0]\nmotors_at_hover = true\n\
                    [[plant.disturbances]]\nat_s = 1.0\ntorque_nm = [0.1, 0, 0]\n";
        let s = parse(text).unwrap();
        assert!(!s.plant.sensor_noise);
        assert_eq!(s.plant.initial.attitude_deg, [30.0, 20.0, 0.0]);
        assert_eq!(s.plant.disturbances.len(), 1);
    }

    #[test]
    fn a_ramp_without_duration_is_refused_with_its_line() {
        let text = "duration_s = 1\n[[target]]\nkind = \"step\"\naxis = \"roll\"\nat_s = 0.1\nvalue = 10\n\
                    [[target]]\nkind = \"ramp\"\naxis = \"pitch\"\nat_s = 0.1\nvalue = 10\n";
        let (line, reason) = line_of(text);
        // The second `[[target]]` header.
        assert_eq!(line, 7);
        assert!(reason.contains("a ramp needs duration_s"), "{reason}");
    }

    #[test]
    fn a_bad_duration_names_its_line() {
        let (line, reason) = line_of("seed = 3\nduration_s = -1\n");
        assert_eq!(line, 2);
        assert!(
            reason.contains("must be a number above 0, got -1"),
            "{reason}"
        );
    }

    #[test]
    fn parameter_overrides_keep_their_lines() {
        let s =
            parse("duration_s = 1\n[params]\nATC_RAT_RLL_P = 0.2\nATC_RAT_PIT_P = 0.3\n").unwrap();
        let lines: Vec<(&str, usize)> =
            s.params.iter().map(|p| (p.name.as_str(), p.line)).collect();
        assert_eq!(lines, [("ATC_RAT_PIT_P", 4), ("ATC_RAT_RLL_P", 3)]);
    }

    #[test]
    fn a_truth_scenario_must_say_why_naming_the_line() {
        let text =
            "description = \"roll step\"\nduration_s = 1\n[controller]\nattitude = \"truth\"\n";
        let (line, reason) = line_of(text);
        assert_eq!(line, 4);
        assert!(reason.contains("must say so and why"), "{reason}");
        // Saying "truth" without a reason is not enough, nor is no description at all.
        let (line, _) = line_of(
            "description = \"on truth\"\nduration_s = 1\n\n[controller]\nattitude = \"truth\"\n",
        );
        assert_eq!(line, 5);
        let (line, _) = line_of("duration_s = 1\n[controller]\nattitude = \"truth\"\n");
        assert_eq!(line, 3);
        let ok = "description = \"Flies on truth because the bound is the controller's alone.\"\n\
                  duration_s = 1\n[controller]\nattitude = \"truth\"\n";
        assert!(parse(ok).unwrap().flies_on_truth());
        // A scenario on sensors needs no reason.
        assert!(!parse("duration_s = 1\n").unwrap().flies_on_truth());
    }

    #[test]
    fn commands_are_checked_and_kept_in_time_order() {
        let s = parse(
            "duration_s = 30\nmode = \"guided\"\n[[command]]\nat_s = 20\nmode = \"rtl\"\n\
             [[command]]\nat_s = 12\nposition_ned = [10, 20, -10]\nyaw_deg = 90\n\
             [[command]]\nat_s = 15\nposition_global = { latitude_deg = -35.36, longitude_deg = 149.16, altitude_m = 12 }\n",
        )
        .unwrap();
        let at: Vec<f64> = s.commands.iter().map(|c| c.at_s).collect();
        assert_eq!(at, [12.0, 15.0, 20.0]);
        assert_eq!(
            s.commands[0].action,
            Action::Goto(Goal::Ned([10.0, 20.0, -10.0]))
        );
        assert_eq!(s.commands[0].yaw_deg, Some(90.0));
        assert_eq!(s.commands[2].action, Action::Mode(FlightMode::Rtl));
        // Two actions in one command, none, a heading on a mode change, an unknown mode: refused
        // at the command's line.
        for (bad, why) in [
            (
                "mode = \"loiter\"\nposition_ned = [0, 0, -5]",
                "exactly one",
            ),
            ("yaw_deg = 10", "exactly one"),
            (
                "mode = \"loiter\"\nyaw_deg = 10",
                "goes with a position target",
            ),
            ("mode = \"circle\"", "circle"),
            ("position_ned = [0, nan, -5]", "finite"),
        ] {
            let (line, reason) = line_of(&format!(
                "duration_s = 30\n\n[[command]]\nat_s = 1\n{bad}\n"
            ));
            assert!((3..=5).contains(&line), "{bad}: line {line}");
            assert!(reason.contains(why), "{bad}: {reason}");
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("kestrel-schema-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_mission_file_is_read_beside_the_scenario_and_its_errors_name_both_files() {
        let dir = scratch("mission");
        let wpl = "QGC WPL 110\n\
                   0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584\t1\n\
                   1\t0\t3\t16\t0\t0\t0\t0\t-35.362811\t149.165230\t10\t1\n";
        std::fs::write(dir.join("ok.waypoints"), wpl).unwrap();
        std::fs::write(
            dir.join("bad.waypoints"),
            format!("{wpl}2\t0\t3\t16\t0\t0\t0\n"),
        )
        .unwrap();
        std::fs::write(dir.join("bad.plan"), r#"{"fileType": "Plan", "mission": {"plannedHomePosition": [-35.363261, 149.16523, 584], "items": [{"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, 0, "x", 149.1, 10], "autoContinue": true}]}}"#).unwrap();
        let at = |mission: &str| {
            Scenario::parse(
                &dir.join("s.toml"),
                &format!("duration_s = 10\nmode = \"auto\"\n\nmission = \"{mission}\"\n"),
            )
        };
        let s = at("ok.waypoints").unwrap();
        let m = s.mission.unwrap();
        assert_eq!(m.set.mission.len(), 2, "home and one waypoint");
        assert_eq!(m.file, dir.join("ok.waypoints"));
        // The WPL's line and the .plan's JSON path come through, after the scenario's line.
        let e = at("bad.waypoints").unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:4: mission: ", dir.join("s.toml").display())),
            "{e}"
        );
        assert!(
            e.contains("bad.waypoints: line 4: 7 fields, expected 12"),
            "{e}"
        );
        let e = at("bad.plan").unwrap_err().to_string();
        assert!(e.contains("bad.plan: mission.items[0].params[4]"), "{e}");
        let e = at("missing.plan").unwrap_err().to_string();
        assert!(
            e.contains(":4: mission: ") && e.contains("missing.plan: cannot read"),
            "{e}"
        );
        // AUTO without a mission is refused.
        let e = parse("duration_s = 10\nmode = \"auto\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("mode auto flies the scenario's mission"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn line_column_counts_from_one() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
    }
}
