//! `sitl tune`: the shell around [`sitl::tune::tune`] — reads the start, shows progress,
//! prints before and after, writes the parameter file, the JSON and the plot.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use sitl::chart::{self, Panel, Series, Style};
use sitl::scenario::figures::Axis;
use sitl::tune::{self, AxisTuning, Snapshot, TuneOptions, Tuning};

use crate::{load_airframe, write};

/// `sitl tune` options.
#[derive(Args)]
#[command(
    after_help = "Method, outputs and figures: docs/paper-tools.md. Example:\n  \
    sitl tune --scale 0.3 --out tuned.param --json tune.json --plot tune.svg"
)]
pub struct TuneArgs {
    /// Airframe flown and linearised (default: the paper's quad).
    #[arg(long, value_name = "FILE")]
    airframe: Option<PathBuf>,
    /// Axes to tune, in order: any of roll, pitch, yaw, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "roll,pitch,yaw", value_parser = parse_axis)]
    axes: Vec<Axis>,
    /// Parameter file to start from (`NAME value` lines, as `autopilot --params` reads), or a
    /// flight's DataFlash `.bin` (its PARM records: the gains it flew with).
    #[arg(long, value_name = "FILE")]
    start: Option<PathBuf>,
    /// Start from every gain of the tuned axes times this factor (after --start).
    #[arg(long, value_name = "FACTOR")]
    scale: Option<f64>,
    /// Cost evaluations per axis.
    #[arg(long, default_value_t = 300)]
    max_evals: u64,
    /// Weight R of the squared step error in eq. (24): one value, or roll,pitch,yaw
    /// [default: 10,10,3].
    #[arg(long, value_delimiter = ',', value_name = "R")]
    r_weight: Vec<f64>,
    /// Largest peak sensitivity Ms of the linearised loop (the robustness limit).
    #[arg(long, default_value_t = 2.0)]
    max_ms: f64,
    /// Seed of the search (same seed, same gains).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Tune over this sweep's cases (airframes, winds, parameters, seeds) instead of the one
    /// nominal airframe: the search minimises the mean of eq. (24) over them (or --percentile),
    /// starting from the nominal tuning, and the report shows both gain sets on both.
    #[arg(long, value_name = "SPEC.toml")]
    sweep: Option<PathBuf>,
    /// With --sweep: minimise this percentile (0-100] of the cases' costs instead of the mean.
    #[arg(long, value_name = "P", requires = "sweep")]
    percentile: Option<f64>,
    /// Output: the parameter file (the start's parameters with the tuned gains).
    #[arg(long, value_name = "PARAMS")]
    out: Option<PathBuf>,
    /// Output: before and after, per axis, as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Output: SVG of the feedback-only 10° step before and after, per axis.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

fn parse_axis(s: &str) -> Result<Axis, String> {
    Axis::ALL
        .into_iter()
        .find(|a| a.name() == s)
        .ok_or_else(|| format!("`{s}` is not an axis: roll, pitch or yaw"))
}

fn figure(v: Option<f64>, scale: f64, unit: &str) -> String {
    v.map_or_else(|| "never".to_owned(), |v| format!("{:.3}{unit}", v * scale))
}

fn line(label: &str, s: &Snapshot) -> String {
    let m = &s.margins;
    let db = |v: Option<f64>| v.map_or_else(|| "inf".to_owned(), |v| format!("{v:.1}"));
    format!(
        "  {label:<6} cost {:.5}   Ms {:.2}  GM {} dB  PM {} deg{}   rise {}  overshoot {}  settling {}  steady {}",
        s.cost,
        m.peak_sensitivity,
        db(m.gain_margin_db),
        db(m.phase_margin_deg),
        if m.stable { "" } else { " (UNSTABLE)" },
        figure(s.step.rise_s, 1.0, " s"),
        figure(s.step.overshoot_pct, 1.0, " %"),
        figure(s.step.settling_s, 1.0, " s"),
        figure(s.step.steady_error_deg, 1.0, " deg"),
    )
}

fn gains(s: &Snapshot) -> String {
    let parts: Vec<String> = s.gains.iter().map(|(n, v)| format!("{n} {v:.5}")).collect();
    parts.join("  ")
}

fn print_axis(a: &AxisTuning) {
    println!("{} ({} evaluations)", a.axis.name(), a.evaluations);
    println!("{}", line("before", &a.before));
    println!("{}", line("after", &a.after));
    println!("  gains  {}", gains(&a.after));
}

/// The plot: per axis the 10° step's target, before and after.
fn panels(tuning: &Tuning) -> Vec<Panel> {
    tuning
        .axes
        .iter()
        .map(|a| {
            let i = sitl::tune::cost::index(a.axis);
            let trace = |label: &str, s: &Snapshot, target: bool| Series {
                label: label.to_owned(),
                points: s
                    .run
                    .samples
                    .iter()
                    .map(|p| {
                        (
                            p.t,
                            if target {
                                p.target_deg[i]
                            } else {
                                p.attitude_deg[i]
                            },
                        )
                    })
                    .collect(),
                style: Style::Line,
            };
            Panel {
                title: format!(
                    "{}: feedback-only 10° step, cost {:.4} → {:.4}",
                    a.axis.name(),
                    a.before.cost,
                    a.after.cost
                ),
                x_label: "time (s)".into(),
                y_label: format!("{} (deg)", a.axis.name()),
                series: vec![
                    trace("target", &a.before, true),
                    trace("before", &a.before, false),
                    trace("after (tuned)", &a.after, false),
                ],
            }
        })
        .collect()
}

/// A progress bar over `total` evaluations, and the callback `tune` tells.
fn progress(total: u64) -> (ProgressBar, impl Fn(Axis, u64, f64)) {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} evaluations {msg} [{elapsed}]")
            .expect("a valid progress template"),
    );
    let done = std::cell::Cell::new(0u64);
    let current = std::cell::Cell::new(None);
    let last = std::cell::Cell::new(0u64);
    let b = bar.clone();
    let tell = move |axis: Axis, n: u64, best: f64| {
        if current.get() != Some(axis) || n < last.get() {
            current.set(Some(axis));
            done.set(b.position());
        }
        last.set(n);
        b.set_position(done.get() + n);
        b.set_message(format!("{}: best {best:.5}", axis.name()));
    };
    (bar, tell)
}

/// One gain set judged on the nominal airframe and over the population, per axis.
#[derive(serde::Serialize)]
struct Judged {
    axis: Axis,
    nominal_cost: f64,
    population_mean: f64,
    population_p95: f64,
    objective: f64,
}

fn judge(
    opts: &TuneOptions,
    population: &[tune::Member],
    t: &Tuning,
    stat: tune::Statistic,
) -> Result<Vec<Judged>> {
    let jobs = std::thread::available_parallelism().map_or(1, usize::from);
    t.axes
        .iter()
        .map(|a| {
            let r = opts.r_weight[sitl::tune::cost::index(a.axis)];
            let costs = tune::population_costs(population, a.axis, r, &t.params, jobs)?;
            Ok(Judged {
                axis: a.axis,
                nominal_cost: a.after.cost,
                population_mean: tune::Statistic::Mean.of(&costs),
                population_p95: tune::Statistic::Percentile(0.95).of(&costs),
                objective: stat.of(&costs),
            })
        })
        .collect()
}

/// `sitl tune --sweep`: the nominal tuning, then the population's from it; both judged on both.
fn robust(args: &TuneArgs, mut opts: TuneOptions, spec_path: &std::path::Path) -> Result<()> {
    let spec = sitl::sweep::spec::Spec::load(spec_path)?;
    let population = sitl::sweep::population(&spec).map_err(anyhow::Error::msg)?;
    let statistic = match args.percentile {
        None => tune::Statistic::Mean,
        Some(p) if p > 0.0 && p <= 100.0 => tune::Statistic::Percentile(p / 100.0),
        Some(p) => bail!("--percentile must be in (0, 100], got {p}"),
    };
    let objective = match args.percentile {
        None => "mean".to_owned(),
        Some(p) => format!("{p}th percentile"),
    };
    opts.airframe = spec.airframe.clone();
    let (bar, tell) = progress(2 * args.max_evals * args.axes.len() as u64);
    let started = Instant::now();
    let nominal = tune::tune(&opts, &tell)?;
    let mut robust_opts = opts.clone();
    robust_opts.start = nominal.params.clone();
    robust_opts.population = population.clone();
    robust_opts.statistic = statistic;
    let robust = tune::tune(&robust_opts, &tell)?;
    bar.finish_and_clear();
    let before = judge(&opts, &population, &nominal, statistic)?;
    let after = judge(&opts, &population, &robust, statistic)?;
    println!(
        "population: {} cases of {}; objective: the {objective} of eq. (24) over them ({:.1} s)",
        population.len(),
        spec_path.display(),
        started.elapsed().as_secs_f64()
    );
    println!("axis   gains     nominal cost  population mean  population p95  objective");
    for (n, r) in before.iter().zip(&after) {
        for (label, j) in [("nominal", n), ("robust", r)] {
            println!(
                "{:<6} {label:<8}  {:>12.5}  {:>15.5}  {:>14.5}  {:>9.5}",
                j.axis.name(),
                j.nominal_cost,
                j.population_mean,
                j.population_p95,
                j.objective
            );
        }
    }
    for a in &robust.axes {
        println!("{} robust gains  {}", a.axis.name(), gains(&a.after));
    }
    if let Some(path) = &args.out {
        let header = format!(
            "Gains tuned by `sitl tune --sweep {}` (the {objective} of eq. 24 over {} cases, Ms <= {}, seed {})",
            spec_path.display(),
            population.len(),
            args.max_ms,
            args.seed
        );
        write(path, &tune::params_text(&robust, &header))?;
    }
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "sweep": spec_path.display().to_string(),
            "cases": population.len(),
            "objective": objective,
            "seed": args.seed,
            "nominal": { "axes": nominal.axes, "judged": before },
            "robust": { "axes": robust.axes, "judged": after },
        });
        write(path, &serde_json::to_string_pretty(&json)?)?;
    }
    Ok(())
}

/// Runs `sitl tune`.
pub fn run(args: TuneArgs) -> Result<()> {
    let r = match args.r_weight.as_slice() {
        [] => tune::DEFAULT_R,
        [r] => [*r; 3],
        [a, b, c] => [*a, *b, *c],
        _ => bail!("--r-weight takes one value or three (roll,pitch,yaw)"),
    };
    if r.iter().any(|v| !v.is_finite() || *v <= 0.0) {
        bail!("--r-weight must be positive");
    }
    if args.max_evals < 5 {
        bail!("--max-evals must be at least 5 (the initial simplex)");
    }
    if args.max_ms.is_nan() || args.max_ms <= 1.0 {
        bail!("--max-ms must be above 1");
    }
    let (airframe, _) = load_airframe(args.airframe.as_ref())?;
    let mut start = match &args.start {
        Some(path) => sitl::files::read_params(path)?,
        None => Vec::new(),
    };
    if let Some(factor) = args.scale {
        if !factor.is_finite() || factor <= 0.0 {
            bail!("--scale must be a positive number");
        }
        start = tune::scaled_start(&start, &args.axes, factor)?;
    }
    let opts = TuneOptions {
        airframe,
        start,
        axes: args.axes.clone(),
        r_weight: r,
        max_evals: args.max_evals,
        max_ms: args.max_ms,
        seed: args.seed,
        population: Vec::new(),
        statistic: tune::Statistic::Mean,
    };
    if let Some(spec) = &args.sweep {
        return robust(&args, opts, spec);
    }
    let bar = ProgressBar::new(args.max_evals * args.axes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} evaluations {msg} [{elapsed}]")
            .expect("a valid progress template"),
    );
    let done = std::cell::Cell::new(0u64);
    let current = std::cell::Cell::new(None);
    let started = Instant::now();
    let tuning = tune::tune(&opts, &|axis, n, best| {
        if current.get() != Some(axis) {
            current.set(Some(axis));
            done.set(bar.position());
        }
        bar.set_position(done.get() + n);
        bar.set_message(format!("{}: best {best:.5}", axis.name()));
    })?;
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let evaluations: u64 = tuning.axes.iter().map(|a| a.evaluations).sum();
    // Each snapshot is two runs more; the figure is the search's own rate.
    let per_s = evaluations as f64 / wall_s;
    for a in &tuning.axes {
        print_axis(a);
    }
    println!(
        "{evaluations} cost evaluations in {wall_s:.2} s: {per_s:.0} evaluations/s (seed {})",
        args.seed
    );
    if let Some(path) = &args.out {
        let header = format!(
            "Gains tuned by `sitl tune` (eq. 24, Ms <= {}, seed {}) on {}",
            args.max_ms, args.seed, opts.airframe.name
        );
        write(path, &tune::params_text(&tuning, &header))?;
    }
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "airframe": opts.airframe.name,
            "seed": args.seed,
            "max_ms": args.max_ms,
            "r_weight": r,
            "axes": tuning.axes,
            "evaluations": evaluations,
            "benchmark": { "wall_s": wall_s, "evaluations_per_s": per_s },
        });
        write(path, &serde_json::to_string_pretty(&json)?)?;
    }
    if let Some(path) = &args.plot {
        write(
            path,
            &chart::svg("sitl tune: before and after", &panels(&tuning)),
        )?;
    }
    Ok(())
}
