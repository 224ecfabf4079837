//! `sitl scenario`: scripted closed-loop runs of the plant and the autopilot core in one
//! process, judged by control-quality metrics.
//!
//! The pieces, from the file to the report:
//! - [`schema`]: the scenario file (TOML) and its checks;
//! - [`schedule`]: the targets over time;
//! - [`trajectory`]: the recorded run and its CSV;
//! - [`metrics`]: step and disturbance figures from sampled signals;
//! - [`evaluate`]: which windows of a run the metrics are measured over;
//! - [`figures`]: the figures of one run by name (the metrics JSON);
//! - [`expect`]: the `[expect]` bounds and the verdict;
//! - [`report`]: one run's outcome, its metrics JSON and summary;
//! - [`plot`]: the SVG plot of target against response;
//! - [`track`]: the SVG of the north/east track, with the mission's waypoints;
//! - [`announce`]: the EKF failsafe and the GPS announcements, as the vehicle's services
//!   judge them;
//! - [`runner`]: the closed loop of the plant and the autopilot core, from a scenario to an
//!   outcome;
//! - [`suite`]: a folder of scenarios run in parallel, and its summary table;
//! - [`junit`]: the JUnit XML report of a folder of scenarios;
//! - [`cli`]: the `sitl scenario` command around all of it.

pub mod announce;
pub mod cli;
pub mod evaluate;
pub mod expect;
pub mod figures;
pub mod junit;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod runner;
pub mod schedule;
pub mod schema;
pub mod suite;
pub mod track;
pub mod trajectory;
