//! The north/east track of a run as an SVG: where the vehicle went (truth), where it thought it
//! was (estimate), what its position controller flew to, and the mission's waypoints with
//! their acceptance radii. One scale on both axes, north up, so a square mission looks square.

use std::fmt::Write as _;

use super::figures::Leg;
use super::plot::{ESTIMATE, Style, TARGET, TRUE, begin, polylines};
use super::trajectory::{Sample, Trajectory};
use crate::chart::{tick_label, ticks};

const SIZE: f64 = 640.0;
const MARGIN: f64 = 60.0;
const TITLE: f64 = 70.0;

/// The track's lines: how each looks and its north and east, m.
type Line = (Style, fn(&Sample) -> [f64; 2]);

const LINES: [Line; 3] = [
    (TARGET, |s| [s.position_target_m[0], s.position_target_m[1]]),
    (TRUE, |s| [s.position_ned_m[0], s.position_ned_m[1]]),
    (ESTIMATE, |s| [s.position_est_m[0], s.position_est_m[1]]),
];

/// The square (north, east) span every line, the home and the waypoints fit in, padded:
/// `(north_min, east_min, side)`, m.
fn extent(run: &Trajectory, legs: &[Leg]) -> (f64, f64, f64) {
    let points = LINES
        .iter()
        .flat_map(|(_, read)| run.samples.iter().map(read))
        .chain(legs.iter().map(|l| l.to_ne_m))
        .chain(std::iter::once([0.0, 0.0]))
        .filter(|p| p.iter().all(|v| v.is_finite()));
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let side = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(2.0) * 1.1;
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    (centre[0] - side / 2.0, centre[1] - side / 2.0, side)
}

/// The track of `run` as an SVG document, with the mission's `legs` (their waypoints and
/// acceptance radii) and home (the plant's NED origin) marked.
pub fn track_svg(title: &str, run: &Trajectory, legs: &[Leg]) -> String {
    let (north0, east0, side) = extent(run, legs);
    let scale = SIZE / side;
    let x_of = |east: f64| MARGIN + (east - east0) * scale;
    let y_of = |north: f64| TITLE + SIZE - (north - north0) * scale;
    let width = SIZE + 2.0 * MARGIN;
    let height = SIZE + TITLE + MARGIN;
    let mut out = begin(width, height, &format!("{title} — track"));
    let w = &mut out;
    // Writing to a String cannot fail: the results are discarded on purpose.
    let mut x = MARGIN;
    for ((label, colour, dash), _) in &LINES {
        let _ = writeln!(
            w,
            r#"<line x1="{x}" y1="48" x2="{}" y2="48" stroke="{}" stroke-width="2" stroke-dasharray="{}"/><text x="{}" y="52">{}</text>"#,
            x + 30.0,
            colour,
            dash,
            x + 36.0,
            label
        );
        x += 140.0;
    }
    let _ = writeln!(
        w,
        r##"<circle cx="{}" cy="48" r="5" fill="none" stroke="#1f8f4f"/><text x="{}" y="52">waypoint (radius)</text>"##,
        x + 10.0,
        x + 20.0
    );
    // Grid: the same metre ticks on both axes.
    let (step, north_ticks) = ticks(north0, north0 + side, 8.0);
    for n in north_ticks {
        let y = y_of(n);
        let _ = writeln!(
            w,
            r##"<line x1="{MARGIN}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}" stroke="#e4e4e4"/><text x="{:.2}" y="{:.2}" text-anchor="end">{}</text>"##,
            MARGIN + SIZE,
            MARGIN - 6.0,
            y + 4.0,
            tick_label(n, step)
        );
    }
    let (step, east_ticks) = ticks(east0, east0 + side, 8.0);
    for e in east_ticks {
        let x = x_of(e);
        let _ = writeln!(
            w,
            r##"<line x1="{x:.2}" y1="{TITLE}" x2="{x:.2}" y2="{:.2}" stroke="#e4e4e4"/><text x="{x:.2}" y="{:.2}" text-anchor="middle">{}</text>"##,
            TITLE + SIZE,
            TITLE + SIZE + 16.0,
            tick_label(e, step)
        );
    }
    let _ = writeln!(
        w,
        r##"<rect x="{MARGIN}" y="{TITLE}" width="{SIZE}" height="{SIZE}" fill="none" stroke="#444"/><text x="{:.2}" y="{:.2}" text-anchor="middle">east (m)</text><text x="16" y="{:.2}" transform="rotate(-90 16 {:.2})" text-anchor="middle">north (m)</text>"##,
        MARGIN + SIZE / 2.0,
        height - 14.0,
        TITLE + SIZE / 2.0,
        TITLE + SIZE / 2.0
    );
    for leg in legs {
        let [n, e] = leg.to_ne_m;
        let _ = writeln!(
            w,
            r##"<circle cx="{:.2}" cy="{:.2}" r="{:.2}" fill="none" stroke="#1f8f4f"/><text x="{:.2}" y="{:.2}" fill="#1f8f4f">{}</text>"##,
            x_of(e),
            y_of(n),
            (leg.radius_m * scale).max(3.0),
            x_of(e) + 6.0,
            y_of(n) - 6.0,
            leg.item
        );
    }
    let _ = writeln!(
        w,
        r##"<path d="M {:.2} {:.2} l -6 10 h 12 z" fill="#c0392b"/><text x="{:.2}" y="{:.2}" fill="#c0392b">home</text>"##,
        x_of(0.0),
        y_of(0.0) - 5.0,
        x_of(0.0) + 8.0,
        y_of(0.0) + 14.0
    );
    for ((_, colour, dash), read) in &LINES {
        // No target, no estimate: a gap. Every tenth frame is plenty at 400 Hz.
        let points = run.samples.iter().step_by(10).map(|sample| {
            let [n, e] = read(sample);
            (n.is_finite() && e.is_finite()).then(|| (x_of(e), y_of(n)))
        });
        polylines(w, points, colour, dash);
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_track_is_drawn_on_one_scale_with_its_waypoints_and_gaps() {
        // A 20 m east leg flown without a target for the first half.
        let samples: Vec<Sample> = (0..200)
            .map(|i| Sample {
                t: f64::from(i) * 0.1,
                position_ned_m: [0.0, f64::from(i) * 0.1, -10.0],
                position_target_m: if i < 100 {
                    [f64::NAN; 3]
                } else {
                    [0.0, f64::from(i) * 0.1, -10.0]
                },
                ..Sample::default()
            })
            .collect();
        let leg = Leg {
            item: 2,
            from_ne_m: [0.0, 0.0],
            to_ne_m: [0.0, 20.0],
            length_m: 20.0,
            time_s: Some(20.0),
            xtrack_rms_m: 0.0,
            xtrack_max_m: 0.0,
            closest_m: 0.1,
            radius_m: 2.0,
            reached: true,
        };
        let svg = track_svg("t", &Trajectory { samples }, &[leg]);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
        // The truth is one line, the target starts halfway; no estimate at all.
        assert_eq!(svg.matches("<polyline").count(), 2, "{svg}");
        // The waypoint's 2 m radius at the scale of a ~22 m square: 640/22 px per metre.
        let scale = SIZE / (20.0 * 1.1);
        assert!(
            svg.contains(&format!("r=\"{:.2}\"", 2.0 * scale)),
            "radius drawn to scale"
        );
        assert!(svg.contains(">home<") && svg.contains(">2</text>"));
    }
}
