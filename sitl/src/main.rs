//! `sitl`: Kestrel's airframe plant and the paper's tools.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use sitl::faults::Fault;
use sitl::serve::{Speed, serve};
use sitl::{Airframe, PlantOptions, spec, throughput};

/// Kestrel's quadcopter plant: a 6-DOF airframe with motor lag, sensors, wind and faults.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the plant to an autopilot over ArduPilot's JSON SITL link (UDP 9002 + 10·instance).
    ///
    /// The autopilot sends binary servo packets (magic 18458, frame rate, frame count, 16 PWM);
    /// each new frame count steps the plant 1/frame_rate s and is answered with a JSON state
    /// (timestamp, imu.gyro, imu.accel_body, position, velocity, quaternion, and extras). A
    /// repeated frame count is answered without stepping; a count that goes back resets the
    /// vehicle. ArduPilot's own SITL can fly on it: `sim_vehicle.py -v ArduCopter --model JSON`.
    Serve(ServeArgs),
    /// Print how fast the full plant and its UDP link run on this machine.
    Bench(BenchArgs),
}

/// What vehicle to simulate and in what conditions.
#[derive(Args)]
struct VehicleArgs {
    /// Airframe TOML file (default: the paper's quad, airframes/paper-quad.toml).
    #[arg(long, value_name = "FILE")]
    airframe: Option<PathBuf>,
    /// Seed for every random process (sensor noise, turbulence): same seed, same run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Mount the frame on the 3-DOF test bench (paper Fig. 5): position fixed, rotation free.
    #[arg(long)]
    bench: bool,
    /// Wind: SPEED[@FROM_DEG][,turb=off|light|moderate|severe][,gust=AMP@T[+DUR]]...
    /// e.g. `8@270,turb=moderate,gust=4@10+2`.
    #[arg(long, value_name = "SPEC", value_parser = spec::parse_wind)]
    wind: Option<sitl::environment::WindConfig>,
    /// Fault (repeatable): motorN=SCALE@T[+DUR] or gyro|accel|imu|mag|baro=stuck|silent@T[+DUR].
    #[arg(long, value_name = "SPEC", value_parser = spec::parse_fault)]
    fault: Vec<Fault>,
    /// Ideal sensors: no noise, bias or bias walk.
    #[arg(long)]
    no_noise: bool,
    /// Physics rate; each frame runs an integer number of RK4 sub-steps at or above it, Hz.
    #[arg(long, default_value_t = 1200.0, value_name = "HZ")]
    physics_rate: f64,
}

impl VehicleArgs {
    fn airframe(&self) -> Result<Airframe> {
        Ok(match &self.airframe {
            Some(path) => Airframe::load(path)?,
            None => Airframe::default_quad(),
        })
    }

    fn plant(&self) -> Result<sitl::Plant> {
        let airframe = self.airframe()?;
        let options = PlantOptions {
            physics_rate_hz: self.physics_rate,
            bench: self.bench,
            sensor_noise: !self.no_noise,
            wind: self.wind.clone().unwrap_or_default(),
            faults: self.fault.clone(),
            ..PlantOptions::default()
        };
        Ok(sitl::Plant::new(&airframe, options, self.seed)?)
    }
}

#[derive(Args)]
struct ServeArgs {
    #[command(flatten)]
    vehicle: VehicleArgs,
    /// Address to listen on (0.0.0.0 to accept autopilots from other machines).
    #[arg(long, default_value = "127.0.0.1")]
    bind: std::net::IpAddr,
    /// UDP port (default 9002 + 10·instance).
    #[arg(long)]
    port: Option<u16>,
    /// Instance number N of a multi-vehicle setup: port 9002 + 10·N.
    #[arg(long, default_value_t = 0)]
    instance: u16,
    /// Simulated seconds per wall second: 1 (real time, for a GCS), N, or max (free-run, CI).
    #[arg(long, default_value = "1")]
    speed: Speed,
}

#[derive(Args)]
struct BenchArgs {
    /// Simulated seconds of the plant benchmark.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Lockstep frames exchanged over loopback UDP.
    #[arg(long, default_value_t = 20_000)]
    frames: u64,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    if let Err(e) = run(Cli::parse()) {
        eprintln!("sitl: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Serve(args) => run_serve(args),
        Command::Bench(args) => run_bench(args),
    }
}

fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())
            .context("installing the signal handler")?;
    }
    Ok(stop)
}

fn run_serve(args: ServeArgs) -> Result<()> {
    let mut plant = args.vehicle.plant()?;
    let port = match args.port {
        Some(p) => p,
        None => 9002u16
            .checked_add(10 * args.instance)
            .context("instance too large for a UDP port")?,
    };
    let addr = SocketAddr::new(args.bind, port);
    let socket = match UdpSocket::bind(addr) {
        Ok(s) => s,
        Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => bail!(
            "UDP port {port} is in use (another sitl?): pick another with --instance N or --port"
        ),
        Err(e) => return Err(e).with_context(|| format!("binding UDP {addr}")),
    };
    let stop = stop_flag()?;
    tracing::info!(
        "serving `{}` on udp {addr} (JSON SITL physics link), speed {}, seed {}{}",
        plant.airframe().name,
        args.speed,
        args.vehicle.seed,
        if args.vehicle.bench {
            ", on the test bench"
        } else {
            ""
        }
    );
    let stats = serve(&mut plant, &socket, args.speed, &stop)?;
    tracing::info!("stopped at t = {:.3} s simulated: {stats}", plant.time());
    Ok(())
}

fn run_bench(args: BenchArgs) -> Result<()> {
    if args.seconds.is_nan() || args.seconds <= 0.0 || args.frames == 0 {
        bail!("--seconds and --frames must be positive");
    }
    eprintln!(
        "plant: {} s simulated, full plant (noise, 8 m/s wind, moderate turbulence, gust), 400 Hz frames",
        args.seconds
    );
    let plant = throughput::measure_plant(args.seconds);
    println!(
        "plant   {:>10.0}x real time   {:>7.1} ns per physics step ({} Hz)   {:>6.2} us per frame",
        plant.real_time_factor,
        plant.ns_per_physics_step,
        plant.physics_rate_hz,
        plant.us_per_frame
    );
    eprintln!("link: {} lockstep frames over loopback UDP", args.frames);
    let link = throughput::measure_link(args.frames, plant.us_per_frame)?;
    println!(
        "link    rtt p50 {:>6.1} us   p99 {:>6.1} us   mean {:>6.1} us   adds {:>6.1} us per frame",
        link.rtt_p50_us, link.rtt_p99_us, link.rtt_mean_us, link.link_overhead_us
    );
    if let Some(path) = args.json {
        let json = serde_json::json!({ "plant": plant, "link": link });
        std::fs::write(&path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
