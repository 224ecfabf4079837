//! The sweep's SVG plots, from its case lines: each bounded figure against each numeric axis
//! (median, 95th percentile and worst per bin, on [`crate::chart`]), the pass rate against each
//! axis, and a pass-rate map over the first two numeric axes.

use std::fmt::Write as _;

use super::case::Line;
use super::spec::Value;
use crate::chart::{self, Panel, Series, Style, escape, tick_label, ticks};

/// An axis with more distinct values than this is cut into this many equal bins.
const BINS: usize = 12;

/// How an axis' values are grouped for plotting.
struct Binning {
    /// The bin centres (or the distinct values).
    centres: Vec<f64>,
    lo: f64,
    hi: f64,
    /// Distinct values: each its own bin.
    exact: bool,
}

impl Binning {
    fn of(values: &[f64]) -> Option<Binning> {
        let mut distinct = values.to_vec();
        distinct.sort_by(f64::total_cmp);
        distinct.dedup();
        let (&lo, &hi) = (distinct.first()?, distinct.last()?);
        if distinct.len() <= BINS {
            return Some(Binning {
                centres: distinct,
                lo,
                hi,
                exact: true,
            });
        }
        let w = (hi - lo) / BINS as f64;
        Some(Binning {
            centres: (0..BINS).map(|k| lo + (k as f64 + 0.5) * w).collect(),
            lo,
            hi,
            exact: false,
        })
    }

    fn bin(&self, x: f64) -> usize {
        if self.exact {
            self.centres.partition_point(|&c| c < x)
        } else {
            let k = ((x - self.lo) / (self.hi - self.lo) * BINS as f64) as usize;
            k.min(BINS - 1)
        }
    }
}

fn number(l: &Line, axis: &str) -> Option<f64> {
    l.inputs
        .iter()
        .find(|i| i.0 == axis)
        .and_then(|i| match i.1 {
            Value::Number(x) => Some(x),
            Value::Text(_) => None,
        })
}

fn metric(l: &Line, key: &str) -> Option<f64> {
    l.metrics.iter().find(|m| m.0 == key).and_then(|m| m.1)
}

/// The numeric axes of the lines, in axis order, with their binning.
fn numeric_axes(lines: &[&Line]) -> Vec<(String, Binning)> {
    let Some(first) = lines.first() else {
        return Vec::new();
    };
    first
        .inputs
        .iter()
        .filter_map(|(name, _)| {
            let values: Vec<f64> = lines.iter().filter_map(|l| number(l, name)).collect();
            Binning::of(&values).map(|b| (name.clone(), b))
        })
        .collect()
}

/// Per bin of `axis`, the values `value` gives the cases in it.
fn per_bin(
    lines: &[&Line],
    name: &str,
    b: &Binning,
    value: impl Fn(&Line) -> Option<f64>,
) -> Vec<Vec<f64>> {
    let mut bins = vec![Vec::new(); b.centres.len()];
    for l in lines {
        if let (Some(x), Some(v)) = (number(l, name), value(l)) {
            bins[b.bin(x)].push(v);
        }
    }
    bins
}

fn series(label: &str, b: &Binning, bins: &[Vec<f64>], pick: impl Fn(&[f64]) -> f64) -> Series {
    Series {
        label: label.to_owned(),
        points: b
            .centres
            .iter()
            .zip(bins)
            .filter(|(_, v)| !v.is_empty())
            .map(|(&x, v)| (x, pick(v)))
            .collect(),
        style: Style::Line,
    }
}

/// The `q` nearest-rank percentile of a bin (non-empty).
fn rank(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    super::summary::percentile(&s, q).unwrap_or(f64::NAN)
}

/// The plot of figure `key` against every numeric axis.
pub fn metric_svg(title: &str, lines: &[&Line], key: &str) -> String {
    let panels: Vec<Panel> = numeric_axes(lines)
        .iter()
        .map(|(name, b)| {
            let bins = per_bin(lines, name, b, |l| metric(l, key));
            Panel {
                title: format!("{key} against {name}"),
                x_label: name.clone(),
                y_label: key.to_owned(),
                series: vec![
                    series("median", b, &bins, |v| rank(v, 0.5)),
                    series("95th percentile", b, &bins, |v| rank(v, 0.95)),
                    series("worst (largest)", b, &bins, |v| rank(v, 1.0)),
                ],
            }
        })
        .collect();
    chart::svg(title, &panels)
}

/// The pass rate (%) against every numeric axis.
pub fn pass_rate_svg(title: &str, lines: &[&Line]) -> String {
    let panels: Vec<Panel> = numeric_axes(lines)
        .iter()
        .map(|(name, b)| {
            let bins = per_bin(lines, name, b, |l| Some(if l.passed { 100.0 } else { 0.0 }));
            Panel {
                title: format!("pass rate against {name}"),
                x_label: name.clone(),
                y_label: "cases passed (%)".into(),
                series: vec![series("pass rate", b, &bins, |v| {
                    v.iter().sum::<f64>() / v.len() as f64
                })],
            }
        })
        .collect();
    chart::svg(title, &panels)
}

/// Red (0 %) to green (100 %).
fn colour(rate: f64) -> String {
    let r = (220.0 * (1.0 - rate)).round() as u8 + 30;
    let g = (180.0 * rate).round() as u8 + 40;
    format!("#{r:02x}{g:02x}50")
}

/// How much the pass rate changes from bin to bin of an axis (largest minus smallest).
fn pass_spread(lines: &[&Line], name: &str, b: &Binning) -> f64 {
    let bins = per_bin(lines, name, b, |l| Some(f64::from(u8::from(l.passed))));
    let rates = bins
        .iter()
        .filter(|v| !v.is_empty())
        .map(|v| v.iter().sum::<f64>() / v.len() as f64);
    let (lo, hi) = rates.fold((1.0f64, 0.0f64), |(lo, hi), r| (lo.min(r), hi.max(r)));
    (hi - lo).max(0.0)
}

/// The pass-rate map over the two numeric axes along which the pass rate changes most (each
/// cell: the share of its cases that passed); `None` with fewer than two numeric axes.
pub fn pass_map_svg(title: &str, lines: &[&Line]) -> Option<String> {
    let mut axes = numeric_axes(lines);
    // Stable: among equal spreads the axis order decides.
    axes.sort_by(|a, b| pass_spread(lines, &b.0, &b.1).total_cmp(&pass_spread(lines, &a.0, &a.1)));
    let [(xn, xb), (yn, yb), ..] = axes.as_slice() else {
        return None;
    };
    let (nx, ny) = (xb.centres.len(), yb.centres.len());
    let mut cells = vec![(0u64, 0u64); nx * ny];
    for l in lines {
        if let (Some(x), Some(y)) = (number(l, xn), number(l, yn)) {
            let c = &mut cells[yb.bin(y) * nx + xb.bin(x)];
            c.0 += 1;
            c.1 += u64::from(l.passed);
        }
    }
    let (left, top, w, h) = (90.0, 50.0, 640.0, 440.0);
    let (cw, ch) = (w / nx as f64, h / ny as f64);
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="800" height="560" viewBox="0 0 800 560" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(out, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        out,
        r#"<text x="400" y="24" font-size="16" text-anchor="middle">{}</text>"#,
        escape(title)
    );
    for j in 0..ny {
        for i in 0..nx {
            let (n, passed) = cells[j * nx + i];
            let x = left + i as f64 * cw;
            let y = top + h - (j + 1) as f64 * ch;
            if n == 0 {
                let _ = writeln!(
                    out,
                    r##"<rect x="{x:.1}" y="{y:.1}" width="{cw:.1}" height="{ch:.1}" fill="#eee" stroke="white"/>"##
                );
                continue;
            }
            let rate = passed as f64 / n as f64;
            let _ = writeln!(
                out,
                r#"<rect x="{x:.1}" y="{y:.1}" width="{cw:.1}" height="{ch:.1}" fill="{}" stroke="white"/><text x="{:.1}" y="{:.1}" text-anchor="middle" fill="white">{:.0}%</text>"#,
                colour(rate),
                x + cw / 2.0,
                y + ch / 2.0 + 4.0,
                100.0 * rate
            );
        }
    }
    // Tick labels at the cell centres (every other one when crowded).
    for (i, c) in xb.centres.iter().enumerate().step_by(nx.div_ceil(12)) {
        let (step, _) = ticks(xb.lo, xb.hi.max(xb.lo + 1e-9), 8.0);
        let _ = writeln!(
            out,
            r#"<text x="{:.1}" y="{}" text-anchor="middle">{}</text>"#,
            left + (i as f64 + 0.5) * cw,
            top + h + 16.0,
            tick_label(*c, step / 10.0)
        );
    }
    for (j, c) in yb.centres.iter().enumerate().step_by(ny.div_ceil(12)) {
        let (step, _) = ticks(yb.lo, yb.hi.max(yb.lo + 1e-9), 8.0);
        let _ = writeln!(
            out,
            r#"<text x="{}" y="{:.1}" text-anchor="end">{}</text>"#,
            left - 6.0,
            top + h - (j as f64 + 0.5) * ch + 4.0,
            tick_label(*c, step / 10.0)
        );
    }
    let _ = writeln!(
        out,
        r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        left + w / 2.0,
        top + h + 36.0,
        escape(xn)
    );
    let _ = writeln!(
        out,
        r#"<text x="18" y="{0}" text-anchor="middle" transform="rotate(-90 18 {0})">{1}</text>"#,
        top + h / 2.0,
        escape(yn)
    );
    let _ = writeln!(
        out,
        r#"<text x="{}" y="{}" text-anchor="middle">each cell: share of its cases that passed every bound (grey: no case)</text>"#,
        left + w / 2.0,
        top + h + 56.0
    );
    out.push_str("</svg>\n");
    Some(out)
}

/// A figure's path as a file name.
pub fn file_name(key: &str) -> String {
    key.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect()
}
