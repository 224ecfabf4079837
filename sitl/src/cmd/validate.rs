//! `sitl validate`: the shell around [`sitl::validate`] — reads the log and the airframe,
//! prints Table II, writes the JSON and the overlay plots.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use sitl::chart;
use sitl::validate;

use crate::{load_airframe, write};

/// `sitl validate` options.
#[derive(Args)]
#[command(after_help = "Log formats, method and figures: docs/paper-tools.md.")]
pub struct ValidateArgs {
    /// The log: a CSV (`t_s`; `pwm1..pwm4`, `pwm1_us..pwm4_us` or
    /// `roll_target_deg,pitch_target_deg,yaw_target_deg`; `roll_deg,pitch_deg,yaw_deg`) or a
    /// Kestrel `.tlog` (SERVO_OUTPUT_RAW and ATTITUDE) or an ArduPilot DataFlash `.bin` (RCOU
    /// C1..C4 and ATT Roll, Pitch, Yaw; recognised by its content).
    #[arg(value_name = "LOG")]
    log: PathBuf,
    /// Airframe of the model (default: the paper's quad).
    #[arg(long, value_name = "FILE")]
    airframe: Option<PathBuf>,
    /// The log was flown on the 3-DOF test bench (Fig. 5): replay the model on it too.
    #[arg(long)]
    bench: bool,
    /// Autopilot parameter file the flight was flown with, or its DataFlash `.bin` (PARM
    /// records); a log of targets is replayed through the autopilot core with them.
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// Output: R² and RMSE per axis as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Output: measured against model per axis (Fig. 6-8) as SVG.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

/// Runs `sitl validate`.
pub fn run(args: ValidateArgs) -> Result<()> {
    let (airframe, _) = load_airframe(args.airframe.as_ref())?;
    let log = validate::read(&args.log)?;
    for w in &log.warnings {
        tracing::warn!("{w}");
    }
    let params = match &args.params {
        Some(path) => sitl::files::read_params(path)?,
        None => Vec::new(),
    };
    let v = validate::replay(&log, &airframe, args.bench, &params)?;
    println!(
        "{} replayed on {}{}: {} samples over {:.2} s",
        args.log.display(),
        airframe.name,
        if args.bench { " (bench)" } else { "" },
        v.samples,
        v.duration_s
    );
    println!("axis     R²        RMSE (deg)");
    for (axis, f) in &v.axes {
        let r2 = f.r2.map_or_else(|| "n/a".to_owned(), |r| format!("{r:.4}"));
        println!("{:<8} {r2:<9} {:.3}", axis.name(), f.rmse_deg);
    }
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "log": args.log.display().to_string(),
            "airframe": airframe.name,
            "bench": args.bench,
            "validation": v,
        });
        write(path, &serde_json::to_string_pretty(&json)?)?;
    }
    if let Some(path) = &args.plot {
        let title = format!(
            "sitl validate: {} against {}",
            args.log.display(),
            airframe.name
        );
        write(path, &chart::svg(&title, &v.panels()))?;
    }
    Ok(())
}
