//! `sitl sweep`: a base scenario flown over a population of airframes, controller parameters,
//! winds, faults, start attitudes and seeds, in process on every core, sharded across machines
//! and merged bit for bit.
//!
//! The pieces, from the file to the reports:
//! - [`spec`]: the sweep file (`SPEC.toml`) and its checks;
//! - [`sample`]: the sample points (grid, Latin hypercube, random), each from its index alone;
//! - [`case`]: one case flown and judged, as one JSON line;
//! - [`shard`]: which slice of the cases a process runs (`--shard K/N`, batch systems'
//!   environment variables);
//! - [`summary`]: the summary JSON from the lines, and the merge of shards' lines;
//! - [`plots`]: the SVG plots from the lines;
//! - here: running a slice of cases on a pool of threads, and the JUnit report.
//!
//! The command line around it is the binary's (`sitl sweep`, `sitl sweep merge`).

pub mod case;
pub mod plots;
pub mod sample;
pub mod shard;
pub mod spec;
pub mod summary;

use std::ops::Range;

use crate::scenario::junit::{TestCase, TestOutcome, junit_cases};
use crate::scenario::suite::parallel_map;
use case::{Line, inputs, run_case};
use sample::Sampler;
use spec::{Spec, Value};
use summary::Parsed;

/// Flies `cases` of `spec` on up to `jobs` threads; `done` is told after each case. The lines
/// come back in case order; `spec_arg` is the sweep file as the command line gave it.
pub fn run(
    spec: &Spec,
    spec_arg: &str,
    cases: Range<u64>,
    jobs: usize,
    done: &(dyn Fn() + Sync),
) -> Vec<Parsed> {
    let sampler = Sampler::new(spec);
    let indices: Vec<u64> = cases.collect();
    parallel_map(&indices, jobs, |&case| {
        let text = run_case(spec, spec_arg, &inputs(spec, &sampler, case)).to_text();
        done();
        // The summary reads what the line says, as a merge of shards does.
        summary::parse_line(text).expect("a case line reads back")
    })
}

/// Case `case` of `spec` alone: its line, as the whole sweep writes it.
pub fn run_one(spec: &Spec, spec_arg: &str, case: u64) -> Result<Line, String> {
    if case >= spec.cases() {
        return Err(format!(
            "--case {case} is out of range: the sweep has cases 0 to {}",
            spec.cases().saturating_sub(1)
        ));
    }
    Ok(run_case(
        spec,
        spec_arg,
        &inputs(spec, &Sampler::new(spec), case),
    ))
}

/// The JUnit XML of the lines: one test case per case, its inputs as properties.
pub fn junit(lines: &[Parsed]) -> String {
    let suite = lines.first().map_or("sweep", |p| p.line.spec.as_str());
    let cases: Vec<TestCase> = lines
        .iter()
        .map(|p| {
            let l = &p.line;
            let mut properties: Vec<(String, String)> = vec![("seed".into(), l.seed.to_string())];
            properties.extend(l.inputs.iter().map(|(k, v)| {
                let v = match v {
                    Value::Number(x) => x.to_string(),
                    Value::Text(t) => t.clone(),
                };
                (k.clone(), v)
            }));
            properties.push(("rerun".into(), l.rerun()));
            let reason = summary::reason(l);
            let outcome = match (&l.error, l.passed) {
                (Some(e), _) => TestOutcome::Error(e.clone()),
                (None, true) => TestOutcome::Passed,
                (None, false) => TestOutcome::Failure {
                    message: reason.split("; ").next().unwrap_or_default().to_owned(),
                    body: reason.replace("; ", "\n"),
                },
            };
            TestCase {
                name: format!("case {} (seed {})", l.case, l.seed),
                file: l.spec.clone(),
                time_s: 0.0,
                properties,
                outcome,
            }
        })
        .collect();
    junit_cases(suite, &cases)
}

/// The plots of the lines, by file name: `pass-rate.svg`, `pass-map.svg` (two numeric axes or
/// more) and one per bounded figure.
pub fn plots(lines: &[Parsed]) -> Vec<(String, String)> {
    let lines: Vec<&Line> = lines.iter().map(|p| &p.line).collect();
    let Some(first) = lines.first() else {
        return Vec::new();
    };
    let name = &first.spec;
    let passed = lines.iter().filter(|l| l.passed).count();
    let title = format!("{name}: {passed} of {} cases passed", lines.len());
    let mut out = vec![(
        "pass-rate.svg".to_owned(),
        plots::pass_rate_svg(&title, &lines),
    )];
    if let Some(map) = plots::pass_map_svg(&title, &lines) {
        out.push(("pass-map.svg".to_owned(), map));
    }
    let mut bounded: Vec<&str> = Vec::new();
    for l in &lines {
        for (k, _) in &l.checks {
            if !bounded.contains(&k.as_str()) {
                bounded.push(k);
            }
        }
    }
    for key in bounded {
        out.push((
            format!("{}.svg", plots::file_name(key)),
            plots::metric_svg(&format!("{name}: {key}"), &lines, key),
        ));
    }
    out
}

/// The sweep's cases as a tuning population (`sitl tune --sweep`): each case's airframe, wind,
/// parameters and seed. Refused naming the axis when an axis varies what the tuning's
/// evaluation run does not have (it starts level, with no faults).
pub fn population(spec: &Spec) -> Result<Vec<crate::tune::Member>, String> {
    use spec::Knob;
    if let Some(a) = spec.axes.iter().find(|a| {
        matches!(
            a.knob,
            Knob::Initial(_) | Knob::FaultScale(_) | Knob::FaultAt(_)
        )
    }) {
        return Err(format!(
            "{}: axis `{}` does not apply to tuning: eq. (24)'s evaluation run starts level, \
             with no faults (the airframe, wind, params and seed axes do)",
            spec.file.display(),
            a.name
        ));
    }
    let sampler = Sampler::new(spec);
    Ok((0..spec.cases())
        .map(|case| {
            let inputs = inputs(spec, &sampler, case);
            let (scenario, airframe) = case::apply(spec, &inputs);
            crate::tune::Member {
                airframe,
                wind: scenario.plant.wind,
                params: scenario
                    .params
                    .iter()
                    .map(|p| (p.name.clone(), p.value))
                    .collect(),
                seed: inputs.seed,
            }
        })
        .collect())
}
