//! `sitl mission`: mission files on the command line. `check` reads a `QGC WPL 110` or `.plan`
//! file as the vehicle would take it at upload (every list checked) and prints its items;
//! `convert` writes it in the other format. A refused file is named with its line or JSON path.

#![allow(deprecated)] // MAV_FRAME_*_INT: QGC and MAVProxy still write them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use autopilot_core::mission::{self, Item, MissionSet, MissionType, plan, wpl};
use autopilot_core::nav::GeoPoint;
use clap::{Args, Subcommand};

use crate::write;

/// `sitl mission` options.
#[derive(Args)]
#[command(after_help = "Formats and checks: docs/autopilot-core.md (Missions).")]
pub struct MissionArgs {
    #[command(subcommand)]
    action: Action,
}

#[derive(Subcommand)]
enum Action {
    /// Read a mission file (`QGC WPL 110` text or QGroundControl `.plan`), check every list as
    /// an upload would, and print its items; exits non-zero naming the line or JSON path of
    /// the first problem.
    Check {
        /// The mission file.
        #[arg(value_name = "FILE")]
        file: PathBuf,
    },
    /// Write a mission file in the other format: `.plan` for a `.waypoints` / `.txt` output,
    /// else `QGC WPL 110` (which holds the mission only: a fence or rally list is refused).
    Convert {
        /// The mission file to read.
        #[arg(value_name = "IN")]
        input: PathBuf,
        /// The file to write; its extension picks the format (`.plan`: QGroundControl).
        #[arg(value_name = "OUT")]
        output: PathBuf,
    },
}

/// Reads and checks `path`.
fn read(path: &Path) -> Result<MissionSet> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    Ok(mission::read_file(&path.display().to_string(), &text)?)
}

/// Runs `sitl mission`.
pub fn run(args: MissionArgs) -> Result<()> {
    match args.action {
        Action::Check { file } => {
            print!("{}", describe(&read(&file)?));
            Ok(())
        }
        Action::Convert { input, output } => {
            let set = read(&input)?;
            let plan = output.extension().is_some_and(|e| e == "plan");
            let text = if plan {
                plan::write(&set)
            } else {
                if !(set.fence.is_empty() && set.rally.is_empty()) {
                    bail!(
                        "{}: has {} fence and {} rally items, which QGC WPL 110 cannot hold: \
                         write a .plan",
                        input.display(),
                        set.fence.len(),
                        set.rally.len()
                    );
                }
                wpl::write(&set.mission)
            };
            write(&output, &text)?;
            println!("{} -> {}", input.display(), output.display());
            Ok(())
        }
    }
}

/// The item's point, if its frame is a global one with a point set (0, 0 is "here").
fn point(it: &Item) -> Option<GeoPoint> {
    (mission::is_global(it.frame) && (it.x != 0 || it.y != 0)).then(|| GeoPoint {
        latitude_deg: f64::from(it.x) * 1e-7,
        longitude_deg: f64::from(it.y) * 1e-7,
        altitude_m: f64::from(it.z),
    })
}

fn frame_name(frame: u8) -> String {
    mission::frame_enum(frame).map_or_else(
        || frame.to_string(),
        |f| format!("{f:?}").trim_start_matches("MAV_FRAME_").to_owned(),
    )
}

/// One table of a list: seq, command, frame, params, point, and for positional items the
/// horizontal distance from the previous point of the list.
fn table(out: &mut String, kind: MissionType, items: &[Item]) {
    let _ = writeln!(
        out,
        "{}: {} item{}",
        kind.name(),
        items.len(),
        if items.len() == 1 { "" } else { "s" }
    );
    if items.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "  {:>4}  {:<26} {:<20} {:>9} {:>9} {:>9} {:>9}  {:>13} {:>13} {:>9}  {:>8}",
        "seq", "command", "frame", "p1", "p2", "p3", "p4", "lat", "lon", "alt", "leg (m)"
    );
    let mut last: Option<GeoPoint> = None;
    let mut path = 0.0;
    for (seq, it) in items.iter().enumerate() {
        let here = point(it);
        let leg = match (here, last) {
            // Home's slot is where the mission starts, not a leg.
            (Some(p), Some(l)) if !(kind == MissionType::Mission && seq == 0) => {
                let d = p.ned_from(&l).xy().norm();
                path += d;
                format!("{d:8.1}")
            }
            _ => String::new(),
        };
        if here.is_some() {
            last = here;
        }
        let [p1, p2, p3, p4] = it.params;
        let (x, y) = if mission::is_global(it.frame) {
            (
                format!("{:13.7}", f64::from(it.x) * 1e-7),
                format!("{:13.7}", f64::from(it.y) * 1e-7),
            )
        } else {
            (format!("{:13}", it.x), format!("{:13}", it.y))
        };
        let _ = writeln!(
            out,
            "  {seq:>4}  {:<26} {:<20} {p1:>9.2} {p2:>9.2} {p3:>9.2} {p4:>9.2}  {x} {y} {:>9.2}  {leg}",
            mission::command_name(it.command),
            frame_name(it.frame),
            it.z
        );
    }
    if kind == MissionType::Mission {
        let _ = writeln!(out, "  path from home through every point: {path:.1} m");
    }
}

/// What `check` prints: each list that has items (MISSION always), then "ok".
pub fn describe(set: &MissionSet) -> String {
    let mut out = String::new();
    for kind in MissionType::ALL {
        let items = set.list(kind);
        if kind == MissionType::Mission || !items.is_empty() {
            table(&mut out, kind, items);
        }
    }
    out.push_str("ok: every list would be accepted at upload\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_square_is_described_with_its_legs() {
        let text = include_str!("../../../examples/missions/square.waypoints");
        let set = mission::read_file("square.waypoints", text).unwrap();
        let d = describe(&set);
        assert!(d.contains("mission: 8 items"), "{d}");
        assert!(
            d.contains("NAV_TAKEOFF") && d.contains("NAV_RETURN_TO_LAUNCH"),
            "{d}"
        );
        // Four 50 m sides.
        assert!(
            d.contains("path from home through every point: 200.2 m"),
            "{d}"
        );
        assert!(
            d.trim_end()
                .ends_with("ok: every list would be accepted at upload")
        );
    }
}
