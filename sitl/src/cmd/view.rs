//! `sitl view FILE`: the 3-D view's page over a recorded run.

use std::path::PathBuf;

use anyhow::{Context, Result};
use sitl::Airframe;
use sitl::view::{self, Web};

/// `sitl view` arguments.
#[derive(clap::Args)]
pub struct ViewArgs {
    /// The run: a scenario CSV (`sitl scenario --csv`), a `.tlog` or an on-board `.bin` log.
    pub file: PathBuf,
    /// Where to serve the page: ADDR:PORT.
    #[arg(long, value_name = "ADDR:PORT", default_value = "127.0.0.1:8080")]
    pub web: Web,
    /// The airframe drawn (default: the paper's quad).
    #[arg(long, value_name = "FILE")]
    pub airframe: Option<PathBuf>,
    /// Also open the page in the desktop's browser.
    #[arg(long)]
    pub open: bool,
}

/// Reads the file (refusing it with its name and line when it is not a run) and serves it.
pub fn run(args: ViewArgs) -> Result<()> {
    let Some(addr) = args.web.addr(0) else {
        anyhow::bail!("`sitl view` serves a page: --web takes ADDR:PORT");
    };
    let replay = view::replay::read(&args.file)?;
    let airframe = match &args.airframe {
        Some(p) => Airframe::load(p)?,
        None => Airframe::default_quad(),
    };
    let title = args.file.display().to_string();
    let mut vehicle = view::state::vehicle_info(0, 0, &airframe);
    vehicle.plan = replay.plan;
    view::serve_replay(addr, &title, vehicle, &replay.frames, args.open)
        .with_context(|| format!("serving the 3-D view on {addr}"))
}
