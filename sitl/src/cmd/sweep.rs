//! `sitl sweep`: the shell around [`sitl::sweep`] — reads the spec, picks the shard, runs the
//! cases on every core with a progress bar, writes the lines, the summary, the JUnit report and
//! the plots; `sitl sweep merge` writes the same from shards' lines.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use sitl::sweep::shard::Shard;
use sitl::sweep::spec::Spec;
use sitl::sweep::summary::{self, Parsed};

use crate::write;

/// `sitl sweep` options.
#[derive(Args)]
#[command(
    args_conflicts_with_subcommands = true,
    after_help = "The spec format, sharding and the reports: docs/sweeps.md. Examples:\n  \
    sitl sweep sweeps/quick.toml --out out/quick\n  \
    sitl sweep sweeps/robustness.toml --out out/shard3 --shard 3/8\n  \
    sitl sweep merge out/shard* --out out/all\n  \
    sitl sweep sweeps/robustness.toml --case 1234"
)]
pub struct SweepArgs {
    #[command(subcommand)]
    merge: Option<SweepCommand>,
    /// The sweep file (TOML).
    spec: Option<PathBuf>,
    /// Write cases.jsonl, summary.json, junit.xml and plots/*.svg in this folder.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Run shard K of N (K from 0): a contiguous slice of the cases, the same on any machine.
    /// Without it: SWEEP_SHARD=K/N, JOB_COMPLETION_INDEX with SWEEP_SHARDS (Kubernetes),
    /// SLURM_ARRAY_TASK_ID with SLURM_ARRAY_TASK_COUNT (Slurm), else the whole sweep.
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// Cases flown at once; default: one per core.
    #[arg(long, value_name = "J")]
    jobs: Option<usize>,
    /// Fly this one case alone and print its line (as in cases.jsonl) on stdout.
    #[arg(long, value_name = "N", conflicts_with_all = ["out", "shard"])]
    case: Option<u64>,
}

#[derive(Subcommand)]
enum SweepCommand {
    /// Merge shards: folders (their cases.jsonl) or .jsonl files into one cases.jsonl,
    /// summary.json, junit.xml and plots, the same bytes as one unsharded run.
    Merge(MergeArgs),
}

#[derive(Args)]
struct MergeArgs {
    /// Shard folders or their cases.jsonl files.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Where to write the merged reports.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Write the reports even when cases are missing (the summary says `complete: false`).
    #[arg(long)]
    partial: bool,
}

/// Runs `sitl sweep` or `sitl sweep merge`.
pub fn run(args: SweepArgs) -> Result<()> {
    if let Some(SweepCommand::Merge(m)) = args.merge {
        return merge(m);
    }
    let Some(path) = &args.spec else {
        bail!("sitl sweep needs a SPEC.toml (or `merge DIR... --out DIR`)");
    };
    let spec = Spec::load(path)?;
    let spec_arg = path.display().to_string();
    if let Some(case) = args.case {
        let line =
            quietly(|| sitl::sweep::run_one(&spec, &spec_arg, case)).map_err(anyhow::Error::msg)?;
        println!("{}", line.to_text());
        return Ok(());
    }
    let Some(out) = &args.out else {
        bail!("--out DIR is needed (or --case N to fly one case)");
    };
    let shard = Shard::select(args.shard.as_deref(), |name| std::env::var(name).ok())
        .map_err(anyhow::Error::msg)?;
    let jobs = match args.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, usize::from),
    };
    let cases = shard.cases(spec.cases());
    let count = cases.end - cases.start;
    let bar = ProgressBar::new(count);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} cases [{elapsed} < {eta}]")
            .expect("a valid progress template"),
    );
    let started = Instant::now();
    let lines = quietly(|| sitl::sweep::run(&spec, &spec_arg, cases.clone(), jobs, &|| bar.inc(1)));
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    write_reports(out, &lines)?;
    let passed = lines.iter().filter(|p| p.line.passed).count();
    println!(
        "{}: shard {}/{}: cases {}..{} of {}: {passed} passed, {} failed ({:.1} %)",
        spec_arg,
        shard.index,
        shard.count,
        cases.start,
        cases.end,
        spec.cases(),
        lines.len() - passed,
        100.0 * passed as f64 / lines.len().max(1) as f64
    );
    print_worst(&lines);
    println!(
        "{count} cases in {wall_s:.2} s on {jobs} thread(s): {:.1} cases/s; reports in {}",
        count as f64 / wall_s,
        out.display()
    );
    gate(&spec, &lines)
}

/// The spec's `min_pass_rate`, as the exit status.
fn gate(spec: &Spec, lines: &[Parsed]) -> Result<()> {
    let Some(min) = spec.min_pass_rate else {
        return Ok(());
    };
    let passed = lines.iter().filter(|p| p.line.passed).count();
    let rate = passed as f64 / lines.len().max(1) as f64;
    if rate < min {
        bail!(
            "pass rate {:.2} % is below the spec's min_pass_rate {:.2} %",
            100.0 * rate,
            100.0 * min
        );
    }
    Ok(())
}

/// `f` with panics kept out of the terminal: a case that panics is recorded in its line.
fn quietly<T>(f: impl FnOnce() -> T) -> T {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| tracing::debug!("a case panicked: {info}")));
    let out = f();
    std::panic::set_hook(previous);
    out
}

fn print_worst(lines: &[Parsed]) {
    let mut failed: Vec<&Parsed> = lines.iter().filter(|p| !p.line.passed).collect();
    failed.sort_by(|a, b| {
        let key = |p: &Parsed| {
            (
                p.line.error.is_some(),
                p.line.excess.unwrap_or(f64::INFINITY),
            )
        };
        let (ka, kb) = (key(a), key(b));
        kb.0.cmp(&ka.0)
            .then(kb.1.total_cmp(&ka.1))
            .then(a.line.case.cmp(&b.line.case))
    });
    for p in failed.iter().take(5) {
        println!("  FAILED {}: {}", p.line.rerun(), summary::reason(&p.line));
    }
}

fn write_reports(out: &Path, lines: &[Parsed]) -> Result<()> {
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots).with_context(|| format!("creating {}", plots.display()))?;
    write(&out.join("cases.jsonl"), &summary::jsonl(lines))?;
    write(&out.join("summary.json"), &summary::summary(lines))?;
    write(&out.join("junit.xml"), &sitl::sweep::junit(lines))?;
    for (name, svg) in sitl::sweep::plots(lines) {
        write(&plots.join(name), &svg)?;
    }
    Ok(())
}

fn merge(args: MergeArgs) -> Result<()> {
    let lines = summary::read_shards(&args.inputs)?;
    let Some(first) = lines.first() else {
        bail!("no case lines in {}", args.inputs.len());
    };
    let total = first.line.of;
    if lines.len() as u64 != total && !args.partial {
        let missing = (0..total)
            .zip(
                lines
                    .iter()
                    .map(|p| p.line.case)
                    .chain(std::iter::repeat(u64::MAX)),
            )
            .find(|(want, got)| want != got)
            .map_or(0, |(want, _)| want);
        bail!(
            "{} of {total} cases are missing (the first: case {missing}): is a shard missing? \
             (--partial writes the reports anyway)",
            total - lines.len() as u64
        );
    }
    write_reports(&args.out, &lines)?;
    let passed = lines.iter().filter(|p| p.line.passed).count();
    println!(
        "merged {} cases of {}: {passed} passed, {} failed; reports in {}",
        lines.len(),
        first.line.spec,
        lines.len() - passed,
        args.out.display()
    );
    Ok(())
}
