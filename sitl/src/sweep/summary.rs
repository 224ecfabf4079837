//! The summary of a sweep, computed from its case lines alone, sorted by case index: the same
//! lines give the same bytes whether they came from one run or from merged shards.
//!
//! It holds the pass rate overall and per bound, percentiles of every figure, the range of
//! every axis, and the worst cases with the command that reruns each alone.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::case::Line;
use super::spec::Value;

/// How many worst cases the summary lists.
pub const WORST: usize = 10;

/// Why case lines could not be read or merged.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// A file could not be read.
    #[error("{file}: {error}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A line is not a case line.
    #[error("{file}:{line}: not a sweep case line: {reason}")]
    Line {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The shards do not fit together: two sweeps, or a case twice with different results.
    #[error("{0}")]
    Mismatch(String),
}

/// One case line, parsed, with its text as written.
#[derive(Debug, Clone)]
pub struct Parsed {
    /// The line.
    pub line: Line,
    /// Its text, without the newline.
    pub text: String,
}

/// Parses one case line.
pub fn parse_line(text: String) -> Result<Parsed, serde_json::Error> {
    serde_json::from_str::<Line>(&text).map(|line| Parsed { line, text })
}

/// Parses every line of `text` (from `file`, for errors).
pub fn parse_lines(file: &Path, text: &str) -> Result<Vec<Parsed>, MergeError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            parse_line(l.to_owned()).map_err(|e| MergeError::Line {
                file: file.to_path_buf(),
                line: i + 1,
                reason: e.to_string(),
            })
        })
        .collect()
}

/// The `cases.jsonl` files named by `paths`: a folder stands for its `cases.jsonl`.
pub fn read_shards(paths: &[PathBuf]) -> Result<Vec<Parsed>, MergeError> {
    let mut all = Vec::new();
    for path in paths {
        let file = if path.is_dir() {
            path.join("cases.jsonl")
        } else {
            path.clone()
        };
        let text = std::fs::read_to_string(&file).map_err(|error| MergeError::Io {
            file: file.clone(),
            error,
        })?;
        all.extend(parse_lines(&file, &text)?);
    }
    merge(all)
}

/// The lines sorted by case, each case once; refused when they are of different sweeps or a
/// case comes twice with different text.
pub fn merge(mut lines: Vec<Parsed>) -> Result<Vec<Parsed>, MergeError> {
    lines.sort_by_key(|p| p.line.case);
    lines.dedup_by(|b, a| a.line.case == b.line.case && a.text == b.text);
    if let Some(w) = lines.windows(2).find(|w| w[0].line.case == w[1].line.case) {
        return Err(MergeError::Mismatch(format!(
            "case {} appears twice with different results: were the shards run from different \
             versions or specs?",
            w[0].line.case
        )));
    }
    if let (Some(first), Some(odd)) = (
        lines.first(),
        lines
            .iter()
            .find(|p| p.line.spec != lines[0].line.spec || p.line.of != lines[0].line.of),
    ) {
        return Err(MergeError::Mismatch(format!(
            "case {} is of sweep {} ({} cases), case {} of sweep {} ({} cases)",
            first.line.case,
            first.line.spec,
            first.line.of,
            odd.line.case,
            odd.line.spec,
            odd.line.of
        )));
    }
    Ok(lines)
}

/// The text of `cases.jsonl`: one line per case, in case order.
pub fn jsonl(lines: &[Parsed]) -> String {
    let mut out = String::new();
    for p in lines {
        out.push_str(&p.text);
        out.push('\n');
    }
    out
}

/// One bound's tally.
#[derive(Debug, Clone, Default, Serialize)]
struct BoundTally {
    metric: String,
    ok: u64,
    violated: u64,
    unreached: u64,
    not_measured: u64,
    /// Cases that could not be flown (they fail every bound).
    errors: u64,
    pass_rate: f64,
}

/// Percentiles of one figure over the cases that reached it.
#[derive(Debug, Clone, Serialize)]
struct MetricStats {
    metric: String,
    /// Cases with a value.
    count: u64,
    /// Cases in which it applied but was never reached.
    unreached: u64,
    min: Option<f64>,
    p5: Option<f64>,
    p50: Option<f64>,
    p95: Option<f64>,
    max: Option<f64>,
    mean: Option<f64>,
}

/// The values one axis took.
#[derive(Debug, Clone, Serialize)]
struct AxisRange {
    name: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    max: Option<f64>,
    /// Distinct values taken.
    distinct: usize,
}

/// One of the worst cases.
#[derive(Debug, Clone, Serialize)]
struct Worst {
    case: u64,
    seed: u64,
    #[serde(serialize_with = "super::case::ordered::serialize")]
    inputs: Vec<(String, Value)>,
    passed: bool,
    excess: Option<f64>,
    reason: String,
    rerun: String,
}

#[derive(Debug, Clone, Serialize)]
struct Summary {
    spec: String,
    /// Cases in the whole sweep.
    cases: u64,
    /// Cases these lines hold (all of them unless a shard's or an incomplete merge).
    run: u64,
    complete: bool,
    passed: u64,
    failed: u64,
    /// Of the failed: cases that could not be flown (a panic, divergence, a refused value).
    errors: u64,
    pass_rate: f64,
    axes: Vec<AxisRange>,
    bounds: Vec<BoundTally>,
    metrics: Vec<MetricStats>,
    worst: Vec<Worst>,
}

/// The value at share `q` in (0, 1] of sorted `v` (nearest rank); `None` when `v` is empty.
pub fn percentile(v: &[f64], q: f64) -> Option<f64> {
    let n = v.len();
    (n > 0).then(|| v[((q * n as f64).ceil() as usize).clamp(1, n) - 1])
}

fn share(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        part as f64 / whole as f64
    }
}

/// Names in order of first appearance over the lines.
fn names<'a>(keys: impl Iterator<Item = &'a str>) -> Vec<String> {
    let mut seen = std::collections::HashSet::new();
    keys.filter(|k| seen.insert(*k))
        .map(str::to_owned)
        .collect()
}

fn bounds(lines: &[&Line]) -> Vec<BoundTally> {
    let keys = names(
        lines
            .iter()
            .flat_map(|l| l.checks.iter().map(|c| c.0.as_str())),
    );
    keys.into_iter()
        .map(|metric| {
            let mut t = BoundTally {
                metric,
                ..BoundTally::default()
            };
            for l in lines {
                match l
                    .checks
                    .iter()
                    .find(|c| c.0 == t.metric)
                    .map(|c| c.1.as_str())
                {
                    Some("ok") => t.ok += 1,
                    Some("violated") => t.violated += 1,
                    Some("unreached") => t.unreached += 1,
                    Some(_) => t.not_measured += 1,
                    None if l.error.is_some() => t.errors += 1,
                    None => t.not_measured += 1,
                }
            }
            t.pass_rate = share(t.ok, lines.len() as u64);
            t
        })
        .collect()
}

fn metrics(lines: &[&Line]) -> Vec<MetricStats> {
    let mut values: BTreeMap<&str, (Vec<f64>, u64)> = BTreeMap::new();
    for l in lines {
        for (k, v) in &l.metrics {
            let e = values.entry(k.as_str()).or_default();
            match v {
                Some(v) => e.0.push(*v),
                None => e.1 += 1,
            }
        }
    }
    let keys = names(
        lines
            .iter()
            .flat_map(|l| l.metrics.iter().map(|m| m.0.as_str())),
    );
    keys.into_iter()
        .map(|metric| {
            let (mut v, unreached) = values.remove(metric.as_str()).unwrap_or_default();
            // The mean is summed in case order, before sorting: the same lines, the same bits.
            let mean = (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
            v.sort_by(f64::total_cmp);
            MetricStats {
                metric,
                count: v.len() as u64,
                unreached,
                min: v.first().copied(),
                p5: percentile(&v, 0.05),
                p50: percentile(&v, 0.5),
                p95: percentile(&v, 0.95),
                max: v.last().copied(),
                mean,
            }
        })
        .collect()
}

fn axes(lines: &[&Line]) -> Vec<AxisRange> {
    let keys = names(
        lines
            .iter()
            .flat_map(|l| l.inputs.iter().map(|i| i.0.as_str())),
    );
    keys.into_iter()
        .map(|name| {
            let mut numbers = Vec::new();
            let mut distinct = std::collections::BTreeSet::new();
            for (_, v) in lines
                .iter()
                .flat_map(|l| l.inputs.iter().filter(|i| i.0 == name))
            {
                distinct.insert(serde_json::to_string(v).expect("a value serialises"));
                if let Value::Number(x) = v {
                    numbers.push(*x);
                }
            }
            AxisRange {
                name,
                min: numbers.iter().copied().reduce(f64::min),
                max: numbers.iter().copied().reduce(f64::max),
                distinct: distinct.len(),
            }
        })
        .collect()
}

/// Why a case failed, in one line: its error, or its violated bounds with their values.
pub fn reason(l: &Line) -> String {
    if let Some(e) = &l.error {
        return e.clone();
    }
    let parts: Vec<String> = l
        .checks
        .iter()
        .filter(|c| c.1 != "ok")
        .map(
            |(k, status)| match l.metrics.iter().find(|m| &m.0 == k).and_then(|m| m.1) {
                Some(v) => format!("{k} = {v} ({status})"),
                None => format!("{k} ({status})"),
            },
        )
        .collect();
    parts.join("; ")
}

/// Worst first: cases that could not be flown, then failed cases (a bound unreached before
/// one exceeded by more), then passed ones by their closest margin; ties by case index.
fn severity(l: &Line) -> (bool, bool, f64) {
    let excess = l.excess.unwrap_or(if l.passed {
        f64::NEG_INFINITY
    } else {
        f64::INFINITY
    });
    (l.error.is_some(), !l.passed, excess)
}

/// The lines worst first (see [`severity`]).
pub fn worst_first<'a>(lines: &[&'a Line]) -> Vec<&'a Line> {
    let mut order: Vec<&Line> = lines.to_vec();
    order.sort_by(|a, b| {
        let (sa, sb) = (severity(a), severity(b));
        (sb.0, sb.1)
            .cmp(&(sa.0, sa.1))
            .then(sb.2.total_cmp(&sa.2))
            .then(a.case.cmp(&b.case))
    });
    order
}

fn worst(lines: &[&Line]) -> Vec<Worst> {
    worst_first(lines)
        .into_iter()
        .take(WORST)
        .map(|l| Worst {
            case: l.case,
            seed: l.seed,
            inputs: l.inputs.clone(),
            passed: l.passed,
            excess: l.excess,
            reason: reason(l),
            rerun: l.rerun(),
        })
        .collect()
}

/// The summary JSON of `lines` (sorted by case, as [`merge`] leaves them).
pub fn summary(lines: &[Parsed]) -> String {
    let lines: Vec<&Line> = lines.iter().map(|p| &p.line).collect();
    let run = lines.len() as u64;
    let passed = lines.iter().filter(|l| l.passed).count() as u64;
    let cases = lines.first().map_or(0, |l| l.of);
    let s = Summary {
        spec: lines.first().map_or_else(String::new, |l| l.spec.clone()),
        cases,
        run,
        complete: run == cases,
        passed,
        failed: run - passed,
        errors: lines.iter().filter(|l| l.error.is_some()).count() as u64,
        pass_rate: share(passed, run),
        axes: axes(&lines),
        bounds: bounds(&lines),
        metrics: metrics(&lines),
        worst: worst(&lines),
    };
    let mut text = serde_json::to_string_pretty(&s).expect("the summary serialises");
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.05), Some(1.0));
        assert_eq!(percentile(&v, 0.5), Some(10.0));
        assert_eq!(percentile(&v, 0.95), Some(19.0));
        assert_eq!(percentile(&[], 0.5), None);
    }
}
