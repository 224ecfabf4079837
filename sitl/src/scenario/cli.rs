//! The `sitl scenario` command: the imperative shell around [`super::runner::run`] — reads
//! the files, writes the reports, prints the summary, says whether everything passed.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::junit::junit;
use super::plot::svg;
use super::runner::{RunError, run};
use super::schema::{Param, Scenario, ScenarioError};
use super::suite::{Case, parallel_map, scenario_files, summary};
use super::track::track_svg;

/// `sitl scenario`: run a scenario file, or every `*.toml` in a folder, and judge it.
#[derive(Debug, Clone, clap::Args)]
#[command(
    after_help = "Exit status: 0 when every scenario meets its [expect] bounds, non-zero \
    when one does not or cannot be read or run. The file format and the metrics are described \
    in docs/scenarios.md."
)]
pub struct ScenarioArgs {
    /// A scenario file (TOML), or a folder whose `*.toml` scenarios are all run.
    pub path: PathBuf,
    /// Write the metrics JSON here (one file only).
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Write the trajectory CSV here, one row per control frame (one file only).
    #[arg(long, value_name = "OUT.csv")]
    pub csv: Option<PathBuf>,
    /// Write an SVG plot of target against response per axis here (one file only).
    #[arg(long, value_name = "OUT.svg")]
    pub plot: Option<PathBuf>,
    /// Write an SVG of the north/east track here: truth, estimate, the position target and
    /// the mission's waypoints (one file only).
    #[arg(long, value_name = "OUT.svg")]
    pub track: Option<PathBuf>,
    /// Seed for every random draw, instead of the scenario's own `seed`.
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Write a JUnit XML report here (folder only).
    #[arg(long, value_name = "OUT.xml")]
    pub junit: Option<PathBuf>,
    /// Scenarios run at once (folder only); default: one per core.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Fly this airframe instead of each scenario's own.
    #[arg(long, value_name = "FILE")]
    pub airframe: Option<PathBuf>,
    /// Autopilot parameter file (`NAME value`) applied after each scenario's `[params]`.
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Then serve the run in the 3-D view (`sitl view`'s page) until Ctrl-C (one file only).
    #[arg(long)]
    pub view: bool,
    /// Where --view serves the page.
    #[arg(
        long,
        value_name = "ADDR:PORT",
        default_value = "127.0.0.1:8080",
        requires = "view"
    )]
    pub web: std::net::SocketAddr,
}

/// Why the command did not succeed.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// The scenario file was refused.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The scenario could not be run.
    #[error(transparent)]
    Run(#[from] RunError),
    /// An output or the folder could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The --params file was refused.
    #[error(transparent)]
    Params(#[from] crate::files::ParamsFileError),
    /// Options that do not go together.
    #[error("{0}")]
    Usage(String),
    /// Scenarios ran but violated their `[expect]` bounds (the summary says which).
    #[error("{0}")]
    Failed(String),
}

fn write(path: &Path, text: &str) -> Result<(), CliError> {
    std::fs::write(path, text).map_err(|error| CliError::Io {
        path: path.to_path_buf(),
        error,
    })
}

/// Runs the command; `Err` when a scenario violated its bounds or could not be read or run,
/// or an output could not be written.
pub fn main(args: &ScenarioArgs) -> Result<(), CliError> {
    if args.path.is_dir() {
        folder(args)
    } else {
        file(args)
    }
}

/// The command line's `--airframe` and `--params`, read once and put into every scenario.
struct Overrides {
    airframe: Option<PathBuf>,
    params: Vec<(String, f64)>,
}

impl Overrides {
    fn read(args: &ScenarioArgs) -> Result<Overrides, CliError> {
        let params = match &args.params {
            Some(path) => crate::files::read_params(path)?,
            None => Vec::new(),
        };
        Ok(Overrides {
            airframe: args.airframe.clone(),
            params,
        })
    }

    fn apply(&self, mut scenario: Scenario) -> Scenario {
        if let Some(a) = &self.airframe {
            scenario.airframe = Some(a.clone());
        }
        scenario.params.extend(Param::list(
            self.params.iter().map(|(n, v)| (n.as_str(), *v)),
        ));
        scenario
    }
}

fn file(args: &ScenarioArgs) -> Result<(), CliError> {
    if args.junit.is_some() || args.jobs.is_some() {
        return Err(CliError::Usage(
            "--junit and --jobs are for a folder of scenarios".into(),
        ));
    }
    let scenario = Overrides::read(args)?.apply(Scenario::load(&args.path)?);
    let outcome = run(&scenario, args.seed.unwrap_or(scenario.seed))?;
    if let Some(path) = &args.json {
        write(path, &outcome.to_json())?;
    }
    if let Some(path) = &args.csv {
        write(path, &outcome.trajectory.to_csv())?;
    }
    if let Some(path) = &args.plot {
        write(path, &svg(&outcome.title(), &outcome.trajectory))?;
    }
    if let Some(path) = &args.track {
        write(
            path,
            &track_svg(&outcome.title(), &outcome.trajectory, &outcome.figures.legs),
        )?;
    }
    print!("{}", outcome.summary());
    if args.view {
        view(args, &scenario, &outcome)?;
    }
    match outcome.verdict.failure_reason() {
        None => Ok(()),
        Some(reason) => Err(CliError::Failed(format!(
            "{}: {reason}",
            scenario.file.display()
        ))),
    }
}

/// Serves the run just flown in the 3-D view, its mission's waypoints marked.
fn view(
    args: &ScenarioArgs,
    scenario: &Scenario,
    outcome: &super::report::Outcome,
) -> Result<(), CliError> {
    let airframe = match &scenario.airframe {
        Some(path) => crate::Airframe::load(path).map_err(super::runner::RunError::from)?,
        None => crate::Airframe::default_quad(),
    };
    let samples = &outcome.trajectory.samples;
    let mut vehicle = crate::view::state::vehicle_info(0, 0, &airframe);
    vehicle.plan.waypoints_ned_m = outcome
        .figures
        .legs
        .iter()
        .map(|leg| {
            // At the height the vehicle flew the leg at: the mission holds it, not the figures.
            let down = samples
                .iter()
                .rfind(|s| s.mission_item == Some(leg.item))
                .map_or(0.0, |s| -s.altitude_m);
            [leg.to_ne_m[0], leg.to_ne_m[1], down]
        })
        .collect();
    let frames = crate::view::replay::from_samples(samples);
    crate::view::serve_replay(args.web, &outcome.title(), vehicle, &frames, false).map_err(
        |error| CliError::Io {
            path: PathBuf::from(format!("3-D view on {}", args.web)),
            error,
        },
    )
}

/// Loads and runs one scenario of a folder; never fails: a bad file is a case in error.
fn case(path: &Path, seed: Option<u64>, overrides: &Overrides) -> Case {
    let started = Instant::now();
    let scenario = Scenario::load(path).map(|s| overrides.apply(s));
    let truth = scenario.as_ref().is_ok_and(Scenario::flies_on_truth);
    let result = scenario.map_err(|e| e.to_string()).and_then(|s| {
        run(&s, seed.unwrap_or(s.seed))
            .map(|o| o.verdict)
            .map_err(|e| e.to_string())
    });
    let case = Case {
        name: path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned()),
        file: path.to_path_buf(),
        wall_s: started.elapsed().as_secs_f64(),
        truth,
        result,
    };
    tracing::debug!(scenario = %case.name, passed = case.passed(), "scenario finished");
    case
}

fn folder(args: &ScenarioArgs) -> Result<(), CliError> {
    if args.json.is_some()
        || args.csv.is_some()
        || args.plot.is_some()
        || args.track.is_some()
        || args.view
    {
        return Err(CliError::Usage(
            "--json, --csv, --plot, --track and --view are for one scenario file".into(),
        ));
    }
    let files = scenario_files(&args.path).map_err(|error| CliError::Io {
        path: args.path.clone(),
        error,
    })?;
    if files.is_empty() {
        return Err(CliError::Usage(format!(
            "{}: no *.toml scenario in this folder",
            args.path.display()
        )));
    }
    let workers = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    tracing::info!(
        scenarios = files.len(),
        workers,
        "running {}",
        args.path.display()
    );
    let overrides = Overrides::read(args)?;
    let cases = parallel_map(&files, workers, |path| case(path, args.seed, &overrides));
    if let Some(path) = &args.junit {
        write(path, &junit(&args.path.display().to_string(), &cases))?;
    }
    print!("{}", summary(&cases));
    let failed: Vec<&str> = cases
        .iter()
        .filter(|c| !c.passed())
        .map(|c| c.name.as_str())
        .collect();
    if failed.is_empty() {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "{} of {} scenarios failed: {}",
            failed.len(),
            cases.len(),
            failed.join(", ")
        )))
    }
}
