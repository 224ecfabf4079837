//! The SVG plot of a run: target against response per axis, like the paper's Fig. 6-10, and
//! the estimator's errors against the truth.
//!
//! Hand-written SVG rather than a plotting crate: four panels of polylines, axes, ticks and a
//! legend need no font rasteriser or system library, and the text is left to the viewer.

use std::fmt::Write as _;

use super::trajectory::{Sample, Trajectory};
use crate::chart::{escape, tick_label, tick_step, ticks};

const WIDTH: f64 = 900.0;
const PANEL_HEIGHT: f64 = 190.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 20.0;
const TITLE_HEIGHT: f64 = 96.0;
const PANEL_GAP: f64 = 40.0;
const BOTTOM: f64 = 40.0;

/// One line in a panel.
struct Series {
    label: &'static str,
    colour: &'static str,
    dash: &'static str,
    read: fn(&Sample) -> f64,
}

/// One panel: a quantity over time.
struct Panel {
    title: &'static str,
    unit: &'static str,
    series: Vec<Series>,
}

/// A line's look: label, colour, dash pattern.
pub(super) type Style = (&'static str, &'static str, &'static str);

pub(super) const TARGET: Style = ("target", "#222222", "6 4");
pub(super) const TRUE: Style = ("true (plant)", "#1f5fbf", "");
pub(super) const ESTIMATE: Style = ("estimate", "#e07b00", "2 3");

fn series(style: (&'static str, &'static str, &'static str), read: fn(&Sample) -> f64) -> Series {
    let (label, colour, dash) = style;
    Series {
        label,
        colour,
        dash,
        read,
    }
}

const ATTITUDE_ERROR: (&str, &str, &str) = ("attitude (deg)", "#7a3fb0", "");
const HORIZONTAL_ERROR: (&str, &str, &str) = ("horizontal (m)", "#1f8f4f", "");
const VERTICAL_ERROR: (&str, &str, &str) = ("height (m)", "#c0392b", "4 2");
const VELOCITY_ERROR: (&str, &str, &str) = ("velocity (m/s)", "#555555", "1 2");

fn panels() -> Vec<Panel> {
    let attitude = |title, target: fn(&Sample) -> f64, truth: fn(&Sample) -> f64, est| Panel {
        title,
        unit: "deg",
        series: vec![
            series(TARGET, target),
            series(TRUE, truth),
            series(ESTIMATE, est),
        ],
    };
    vec![
        attitude(
            "Roll",
            |s| s.target_deg[0],
            |s| s.attitude_deg[0],
            |s| s.estimate_deg[0],
        ),
        attitude(
            "Pitch",
            |s| s.target_deg[1],
            |s| s.attitude_deg[1],
            |s| s.estimate_deg[1],
        ),
        attitude(
            "Yaw",
            |s| s.target_deg[2],
            |s| s.attitude_deg[2],
            |s| s.estimate_deg[2],
        ),
        Panel {
            title: "Altitude",
            unit: "m",
            series: vec![
                series(TARGET, |s| s.altitude_target_m),
                series(TRUE, |s| s.altitude_m),
                series(ESTIMATE, |s| s.altitude_est_m),
            ],
        },
        // The navigation filter against the truth; a line breaks where there was nothing to
        // compare (no horizontal estimate yet).
        Panel {
            title: "Estimator error",
            unit: "deg, m, m/s",
            series: vec![
                series(ATTITUDE_ERROR, |s| s.estimate_error_deg),
                series(HORIZONTAL_ERROR, |s| s.horizontal_error_m),
                series(VERTICAL_ERROR, |s| s.vertical_error_m),
                series(VELOCITY_ERROR, |s| s.velocity_error_m_s),
            ],
        },
    ]
}

/// The value range of a panel, padded so that lines do not touch the frame.
fn value_range(run: &Trajectory, panel: &Panel) -> (f64, f64) {
    let (lo, hi) = panel
        .series
        .iter()
        .flat_map(|s| run.samples.iter().map(s.read))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(0.5);
    (lo - pad, hi + pad)
}

/// The run as an SVG document: one panel per axis and one for altitude, target dashed,
/// true response solid and the estimate dotted, then the estimator's errors against the truth.
pub fn svg(title: &str, run: &Trajectory) -> String {
    let panels = panels();
    let height = TITLE_HEIGHT + panels.len() as f64 * (PANEL_HEIGHT + PANEL_GAP) + BOTTOM;
    // The time axis ends on a round tick at or after the last sample.
    let last = run.samples.last().map_or(1.0, |s| s.t).max(1e-3);
    let step = tick_step(last, 10.0);
    let t_end = (last / step).ceil() * step;
    let mut out = begin(WIDTH, height, title);
    let w = &mut out;
    legend(w, &panels[0], 46.0);
    legend(w, &panels[panels.len() - 1], 66.0);
    for (i, panel) in panels.iter().enumerate() {
        let top = TITLE_HEIGHT + i as f64 * (PANEL_HEIGHT + PANEL_GAP);
        draw_panel(w, run, panel, top, t_end);
    }
    let _ = writeln!(
        w,
        r#"<text x="{}" y="{}" text-anchor="middle">time (s)</text>"#,
        LEFT + (WIDTH - LEFT - RIGHT) / 2.0,
        height - 8.0
    );
    out.push_str("</svg>\n");
    out
}

/// An SVG document's start: its size, a white page and `title` centred at the top.
pub(super) fn begin(width: f64, height: f64, title: &str) -> String {
    let mut w = String::new();
    // Writing to a String cannot fail: the results are discarded on purpose.
    let _ = writeln!(
        w,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(w, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        w,
        r#"<text x="{}" y="24" text-anchor="middle" font-size="16" font-weight="bold">{}</text>"#,
        width / 2.0,
        escape(title)
    );
    w
}

/// One line through `points` (pixels), as one polyline per stretch of points that are there:
/// `None` (NaN in the data: nothing to plot in that frame) breaks the line.
pub(super) fn polylines(
    w: &mut String,
    points: impl Iterator<Item = Option<(f64, f64)>>,
    colour: &str,
    dash: &str,
) {
    let mut stretches: Vec<Vec<String>> = vec![Vec::new()];
    for p in points {
        match p {
            Some((x, y)) => stretches
                .last_mut()
                .expect("never empty")
                .push(format!("{x:.2},{y:.2}")),
            None if stretches.last().is_some_and(|p| !p.is_empty()) => stretches.push(Vec::new()),
            None => {}
        }
    }
    for points in stretches.iter().filter(|p| !p.is_empty()) {
        let _ = writeln!(
            w,
            r#"<polyline fill="none" stroke="{colour}" stroke-width="1.5" stroke-dasharray="{dash}" points="{}"/>"#,
            points.join(" ")
        );
    }
}

fn legend(w: &mut String, panel: &Panel, y: f64) {
    let mut x = LEFT;
    for s in &panel.series {
        let _ = writeln!(
            w,
            r#"<line x1="{x}" y1="{y}" x2="{}" y2="{y}" stroke="{}" stroke-width="2" stroke-dasharray="{}"/><text x="{}" y="{}">{}</text>"#,
            x + 30.0,
            s.colour,
            s.dash,
            x + 36.0,
            y + 4.0,
            escape(s.label)
        );
        x += 150.0;
    }
}

fn draw_panel(w: &mut String, run: &Trajectory, panel: &Panel, top: f64, t_end: f64) {
    let plot_w = WIDTH - LEFT - RIGHT;
    let (lo, hi) = value_range(run, panel);
    let x_of = |t: f64| LEFT + plot_w * t / t_end;
    let y_of = |v: f64| top + PANEL_HEIGHT * (hi - v) / (hi - lo);
    let bottom = top + PANEL_HEIGHT;
    let _ = writeln!(
        w,
        r#"<text x="{LEFT}" y="{}" font-weight="bold">{} ({})</text>"#,
        top - 6.0,
        panel.title,
        panel.unit
    );
    let (step, y_ticks) = ticks(lo, hi, 5.0);
    for v in y_ticks {
        let y = y_of(v);
        let _ = writeln!(
            w,
            r##"<line x1="{LEFT}" y1="{y:.2}" x2="{:.2}" y2="{y:.2}" stroke="#e4e4e4"/><text x="{}" y="{:.2}" text-anchor="end">{}</text>"##,
            LEFT + plot_w,
            LEFT - 6.0,
            y + 4.0,
            tick_label(v, step)
        );
    }
    let (step, t_ticks) = ticks(0.0, t_end, 10.0);
    for t in t_ticks {
        let x = x_of(t);
        let _ = writeln!(
            w,
            r##"<line x1="{x:.2}" y1="{bottom:.2}" x2="{x:.2}" y2="{:.2}" stroke="#444"/><text x="{x:.2}" y="{:.2}" text-anchor="middle">{}</text>"##,
            bottom + 5.0,
            bottom + 18.0,
            tick_label(t, step)
        );
    }
    let _ = writeln!(
        w,
        r##"<rect x="{LEFT}" y="{top:.2}" width="{plot_w}" height="{PANEL_HEIGHT}" fill="none" stroke="#444"/>"##
    );
    for s in &panel.series {
        let points = run.samples.iter().map(|sample| {
            let v = (s.read)(sample);
            v.is_finite().then(|| (x_of(sample.t), y_of(v)))
        });
        polylines(w, points, s.colour, s.dash);
    }
}
