//! `sitl`: Kestrel's airframe plant and the paper's tools.

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

mod cmd;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use sitl::faults::Fault;
use sitl::serve::{Speed, serve};
use sitl::{Airframe, PlantOptions, bench_data, calibrate, spec, throughput, up};

/// Kestrel's quadcopter plant: a 6-DOF airframe with motor lag, sensors, wind and faults.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Bring up plant and autopilot together: a simulated quad a ground station connects to.
    ///
    /// Per vehicle: the plant on UDP 9002+10N (in this process) and the autopilot binary on it,
    /// sending MAVLink to UDP 14550+10N (QGroundControl, MAVProxy) and 14540+N (pymavlink,
    /// MAVSDK), N from 0 to 9, and to every --link URL besides (--no-default-links: only those).
    /// The vehicle starts on the ground, disarmed. Ctrl-C or SIGTERM stops everything.
    Up(UpArgs),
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
    /// Fly scripted closed-loop scenarios (the plant and the autopilot core in one process, at
    /// full speed) and judge them by their metrics: a TOML file, or every `*.toml` in a folder.
    ///
    /// Writes the metrics JSON (--json), the trajectory CSV (--csv) and an SVG plot of target
    /// against response (--plot) for one file; a summary table and JUnit XML (--junit) for a
    /// folder. Fails when a scenario violates its `[expect]` bounds (docs/scenarios.md).
    Scenario(sitl::scenario::cli::ScenarioArgs),
    /// Write what a propeller bench would measure on an airframe (CSV), for `calibrate`.
    ///
    /// Static sweep `pwm_us,rpm,thrust_g,torque_nmm` and PWM-step log `t_s,pwm_us,rpm` (the
    /// four motors stepped through duty-cycle ranges on the plant's test bench).
    BenchData(BenchDataArgs),
    /// Identify rotor and motor constants from bench data (paper §III, eq. 16-21).
    ///
    /// Fits eq. (16), (17), (19) by least squares, computes b (18) and d (20), fits the motor
    /// time constant of eq. (21) per duty-cycle range, and writes an airframe for sitl and a
    /// parameter file for the autopilot.
    Calibrate(CalibrateArgs),
    /// Tune the modified PID's gains per axis by minimising the paper's cost (§V, eq. 24).
    ///
    /// Nelder-Mead (argmin) on the in-process closed loop (a 10° step and an external torque,
    /// feed-forward off), under a peak-sensitivity limit of the linearised loop. Prints step
    /// metrics and margins before and after; writes a parameter file, JSON and an SVG.
    Tune(cmd::tune::TuneArgs),
    /// Fly a scenario over a population of airframes, gains, winds, faults and seeds (grid or
    /// Monte-Carlo), on every core, sharded across machines (`--shard K/N`), merged bit for bit
    /// (`sitl sweep merge`): pass rates, percentiles, worst cases, JUnit and plots
    /// (docs/sweeps.md).
    Sweep(cmd::sweep::SweepArgs),
    /// Validate the model against a log (paper §VI, Table II): replay its motor PWM through the
    /// plant and report R² and RMSE per axis, with overlay plots (Fig. 6-8).
    Validate(cmd::validate::ValidateArgs),
    /// Mission files (`QGC WPL 110`, QGroundControl `.plan`): `check FILE` validates one as an
    /// upload would and prints its items (errors name the line or JSON path); `convert IN OUT`
    /// writes it in the other format.
    Mission(cmd::mission::MissionArgs),
    /// Act on a running plant through its control port (UDP 127.0.0.1:9003 + 10·N): hold the
    /// frame in an accelerometer-calibration position or turn it for the compass, work the
    /// transmitter, read the state.
    ///
    /// `hand level|left|right|nose-down|nose-up|back`, `hand attitude ROLL PITCH YAW` (deg),
    /// `hand spin P Q R` (deg/s, body), `hand off`; `rc US [US ...]` (channels 1-16, µs, 0 not
    /// sent), `rc failsafe`, `rc silent`, `rc default`; `state` (JSON). Prints the plant's
    /// answer; fails on `error: …`.
    Ctl(CtlArgs),
    /// The 3-D view over a recorded run: a scenario CSV (`sitl scenario --csv`), a `.tlog` or
    /// an on-board `.bin` log, served as a page with play/pause, speed and a time slider
    /// (docs/view.md).
    View(cmd::view::ViewArgs),
}

#[derive(Args)]
struct CtlArgs {
    /// Instance N of `sitl up` / `sitl serve`: port 9003 + 10·N.
    #[arg(long, default_value_t = 0)]
    instance: u16,
    /// The control port (default 9003 + 10·instance; `sitl serve --port P` listens on P + 1).
    #[arg(long)]
    port: Option<u16>,
    /// The command's words.
    #[arg(required = true, trailing_var_arg = true, allow_hyphen_values = true)]
    words: Vec<String>,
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
    /// Fault (repeatable): motorN=SCALE@T[+DUR], gyro|accel|imu|mag|baro|gps=stuck|silent@T[+DUR],
    /// gps=glitch:METRES@T[+DUR], gps=sats:N@T[+DUR], or (tests) truth=offset@T[+DUR].
    #[arg(long, value_name = "SPEC", value_parser = spec::parse_fault)]
    fault: Vec<Fault>,
    /// Where the plant's origin is: LAT,LON,ALT[,HDG] (degrees, degrees, m AMSL, heading
    /// degrees from north). Default ArduPilot's SITL home, CMAC (-35.363261,149.165230,584),
    /// facing north; HDG, when given, is the vehicle's initial heading.
    #[arg(long, value_name = "LAT,LON,ALT[,HDG]", value_parser = spec::parse_home, allow_hyphen_values = true)]
    home: Option<spec::HomeSpec>,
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
        self.plant_with_seed(self.seed)
    }

    fn plant_with_seed(&self, seed: u64) -> Result<sitl::Plant> {
        let airframe = self.airframe()?;
        let mut options = PlantOptions {
            physics_rate_hz: self.physics_rate,
            bench: self.bench,
            sensor_noise: !self.no_noise,
            wind: self.wind.clone().unwrap_or_default(),
            faults: self.fault.clone(),
            ..PlantOptions::default()
        };
        if let Some(h) = self.home {
            options.home = h.home;
            if let Some(heading) = h.heading_deg {
                options.initial.attitude_deg[2] = heading;
            }
        }
        Ok(sitl::Plant::new(&airframe, options, seed)?)
    }
}

#[derive(Args)]
struct UpArgs {
    #[command(flatten)]
    vehicle: VehicleArgs,
    /// First instance number N: sysid 1+N, ports +10·N.
    #[arg(long, default_value_t = 0)]
    instance: u16,
    /// Vehicles to bring up, instances N, N+1, … (each independent, seed + its index).
    #[arg(long, default_value_t = 1)]
    count: u16,
    /// Simulated seconds per wall second: 1 (real time, for a GCS), N, or max (free-run, CI).
    #[arg(long, default_value = "1")]
    speed: Speed,
    /// Extra MAVLink link for the autopilot(s), repeatable, after the two default ones (GCS
    /// udp 14550+10N, API udp 14540+N): udpin:, udpout:, tcpin:, tcpout:, serial:DEV:BAUD.
    /// Links are numbered in that order for the SRn_* stream-rate parameters.
    #[arg(long = "link", value_name = "URL")]
    links: Vec<String>,
    /// Leave out the two default links: only the --link ones.
    #[arg(long)]
    no_default_links: bool,
    /// Autopilot parameter file (one vehicle only: each autopilot owns its file).
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// Hardware-level SITL: each autopilot flies this board file's drivers over register
    /// models of its chips, fed by the plant (`autopilot --board BOARD --hw-sim`).
    #[arg(long, value_name = "BOARD", num_args = 0..=1,
          default_missing_value = "boards/gy86-pca9685.toml")]
    hw_sim: Option<PathBuf>,
    /// On-board log directory (DataFlash .bin files, docs/logs.md): instance 0 logs in DIR,
    /// instance N in DIR/N.
    #[arg(long, value_name = "DIR", default_value = "logs")]
    log_dir: PathBuf,
    /// The 3-D view's page, every vehicle in one scene: ADDR:PORT, or `off` (default
    /// 127.0.0.1:8080 + N of the first instance; a taken default port only warns).
    #[arg(
        long,
        value_name = "ADDR:PORT|off",
        default_value = "default",
        hide_default_value = true
    )]
    web: sitl::view::Web,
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
    /// Wall seconds of the two-process lockstep at --speed max (the `autopilot` binary next
    /// to this one flying a served plant); 0 skips it.
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    lockstep: f64,
    /// Wall seconds of the same at --speed 1, to see how closely it keeps the wall clock
    /// (60 for `docs/PERFORMANCE.md`'s figure); 0 skips it.
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    realtime: f64,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

#[derive(Args)]
struct BenchDataArgs {
    /// Airframe the bench measures (default: the paper's quad).
    #[arg(long, value_name = "FILE")]
    airframe: Option<PathBuf>,
    /// Relative measurement noise, 1σ (0.02 = 2 %).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Duty-cycle ranges of the step log.
    #[arg(long, default_value_t = 10)]
    ranges: usize,
    /// Output: the static sweep CSV.
    #[arg(long = "static", value_name = "FILE")]
    static_out: PathBuf,
    /// Output: the PWM-step log CSV.
    #[arg(long = "step", value_name = "FILE")]
    step_out: PathBuf,
}

#[derive(Args)]
struct CalibrateArgs {
    /// Static sweep CSV with the header `pwm_us,rpm,thrust_g,torque_nmm`.
    #[arg(value_name = "STATIC.csv")]
    static_csv: PathBuf,
    /// PWM-step log CSV with the header `t_s,pwm_us,rpm`.
    #[arg(long, value_name = "STEP.csv")]
    step: PathBuf,
    /// Output: the identified airframe TOML.
    #[arg(long, value_name = "AIRFRAME.toml")]
    out: PathBuf,
    /// Airframe supplying what a bench does not measure (mass, inertia, arm, sensors…).
    #[arg(long, value_name = "FILE")]
    base: Option<PathBuf>,
    /// Output: a parameter file for the autopilot (MOT_* constants).
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// Output: the fitted constants as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Output: fits, residuals and tau per range as SVG.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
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
        Command::Up(args) => run_up(args),
        Command::Serve(args) => run_serve(args),
        Command::Bench(args) => run_bench(args),
        Command::Scenario(args) => Ok(sitl::scenario::cli::main(&args)?),
        Command::BenchData(args) => run_bench_data(args),
        Command::Calibrate(args) => run_calibrate(args),
        Command::Tune(args) => cmd::tune::run(args),
        Command::Sweep(args) => cmd::sweep::run(args),
        Command::Validate(args) => cmd::validate::run(args),
        Command::Mission(args) => cmd::mission::run(args),
        Command::Ctl(args) => run_ctl(args),
        Command::View(args) => cmd::view::run(args),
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

fn run_up(args: UpArgs) -> Result<()> {
    if args.count == 0 {
        bail!("--count must be at least 1");
    }
    if args.count > 1 && args.params.is_some() {
        bail!(
            "--params names one vehicle's file: with --count > 1 run one `sitl up --instance N --params FILE` per vehicle"
        );
    }
    let mut vehicles = Vec::new();
    for k in 0..args.count {
        let instance = args
            .instance
            .checked_add(k)
            .context("instance number too large")?;
        vehicles.push(up::VehicleSpec {
            instance,
            plant: args
                .vehicle
                .plant_with_seed(args.vehicle.seed.wrapping_add(u64::from(k)))?,
            links: args.links.clone(),
            default_links: !args.no_default_links,
            params: args.params.clone(),
            hw_sim: args.hw_sim.clone(),
            log_dir: up::log_dir_of(&args.log_dir, instance),
        });
    }
    up::run(vehicles, args.speed, args.web, stop_flag()?)?;
    Ok(())
}

fn run_serve(args: ServeArgs) -> Result<()> {
    let mut plant = args.vehicle.plant()?;
    let port = match args.port {
        Some(p) => p,
        None => {
            kestrel_mavlink::endpoint::InstancePorts::of(args.instance)
                .context("instance too large for a UDP port")?
                .physics
        }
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
    let control_port = match args.port {
        Some(p) => p
            .checked_add(1)
            .context("--port 65535 leaves no control port")?,
        None => {
            kestrel_mavlink::endpoint::InstancePorts::of(args.instance)
                .context("instance too large for a UDP port")?
                .plant_control
        }
    };
    // The control port is for this machine's users only; a plant without one still flies.
    let control = match UdpSocket::bind(SocketAddr::from(([127, 0, 0, 1], control_port))) {
        Ok(s) => Some(sitl::control::ControlPort::spawn(s, stop.clone())?),
        Err(e) => {
            tracing::warn!(
                "no control port (udp 127.0.0.1:{control_port}: {e}): `sitl ctl` will not reach this plant"
            );
            None
        }
    };
    tracing::info!(
        "serving `{}` on udp {addr} (JSON SITL physics link), speed {}, seed {}, home {},{},{}{}",
        plant.airframe().name,
        args.speed,
        args.vehicle.seed,
        plant.options().home.latitude_deg,
        plant.options().home.longitude_deg,
        plant.options().home.altitude_m,
        if args.vehicle.bench {
            ", on the test bench"
        } else {
            ""
        }
    );
    let stats = serve(
        &mut plant,
        &socket,
        args.speed,
        &stop,
        control.as_ref().map(|c| &c.requests),
    )?;
    if let Some(c) = control {
        c.join();
    }
    tracing::info!("stopped at t = {:.3} s simulated: {stats}", plant.time());
    Ok(())
}

fn run_ctl(args: CtlArgs) -> Result<()> {
    let port = match args.port {
        Some(p) => p,
        None => {
            kestrel_mavlink::endpoint::InstancePorts::of(args.instance)
                .context("instance too large for a UDP port")?
                .plant_control
        }
    };
    let line = args.words.join(" ");
    sitl::control::parse(&line).map_err(|e| anyhow::anyhow!("{e}"))?;
    let socket = UdpSocket::bind(SocketAddr::from(([127, 0, 0, 1], 0)))?;
    socket.set_read_timeout(Some(std::time::Duration::from_secs(3)))?;
    socket.connect(SocketAddr::from(([127, 0, 0, 1], port)))?;
    socket.send(line.as_bytes())?;
    let mut buf = [0u8; 4096];
    let n = socket
        .recv(&mut buf)
        .with_context(|| format!("no answer from the plant's control port udp 127.0.0.1:{port} (is `sitl up` / `sitl serve` running?)"))?;
    let answer = String::from_utf8_lossy(&buf[..n]);
    println!("{answer}");
    if answer.starts_with("error") {
        std::process::exit(1);
    }
    Ok(())
}

fn run_bench(args: BenchArgs) -> Result<()> {
    if args.seconds.is_nan() || args.seconds <= 0.0 || args.frames == 0 {
        bail!("--seconds and --frames must be positive");
    }
    if [args.lockstep, args.realtime]
        .iter()
        .any(|s| !s.is_finite() || *s < 0.0)
    {
        bail!("--lockstep and --realtime are seconds, ≥ 0 (0 skips)");
    }
    eprintln!(
        "plant: {} s simulated, full plant (noise, 8 m/s wind, moderate turbulence, gust), 400 Hz frames",
        args.seconds
    );
    let plant = throughput::measure_plant(args.seconds);
    println!(
        "plant   {:>7.0}x real time (wall)   {:>7.0}x per CPU second   {:>6.1} ns per physics step ({} Hz)   {:>5.2} us per frame",
        plant.real_time_factor,
        plant.real_time_factor_cpu,
        plant.ns_per_physics_step,
        plant.physics_rate_hz,
        plant.us_per_frame
    );
    eprintln!(
        "closed loop: {} s hover in ALT_HOLD, noisy IMU and estimator, 8 m/s wind, moderate turbulence",
        args.seconds
    );
    let closed = throughput::measure_closed_loop(args.seconds).map_err(anyhow::Error::msg)?;
    println!(
        "closed  {:>7.0}x real time (wall)   {:>7.0}x per CPU second   (plant + autopilot core + metrics, in process)",
        closed.real_time_factor, closed.real_time_factor_cpu
    );
    eprintln!(
        "position: {} s of LOITER on sensors (GPS noise on), 8 m/s wind, moderate turbulence, against the same flight in ALT_HOLD",
        args.seconds
    );
    let loiter =
        throughput::measure_position_hold(args.seconds, true).map_err(anyhow::Error::msg)?;
    let alt_hold =
        throughput::measure_position_hold(args.seconds, false).map_err(anyhow::Error::msg)?;
    println!(
        "loiter  {:>7.0}x real time (wall)   {:>7.0}x per CPU second   (ALT_HOLD, same flight: {:.0}x per CPU second)",
        loiter.real_time_factor, loiter.real_time_factor_cpu, alt_hold.real_time_factor_cpu
    );
    eprintln!("tune: sitl tune --scale 0.3, roll, pitch, yaw, default options");
    let tune = throughput::measure_tune().map_err(anyhow::Error::msg)?;
    println!(
        "tune    {:>7.0} evaluations/s (wall)   {:>7.0} per CPU second   {} evaluations, {:.2} s wall, {:.2} s CPU",
        tune.evaluations_per_s,
        tune.evaluations_per_cpu_s,
        tune.evaluations,
        tune.wall_s,
        tune.cpu_s
    );
    eprintln!("link: {} lockstep frames over loopback UDP", args.frames);
    let link = throughput::measure_link(args.frames, plant.us_per_frame)?;
    println!(
        "link    rtt p50 {:>6.1} us   p99 {:>6.1} us   mean {:>6.1} us   adds {:>6.1} us per frame",
        link.rtt_p50_us, link.rtt_p99_us, link.rtt_mean_us, link.link_overhead_us
    );
    let mut lockstep = Vec::new();
    for (seconds, speed) in [
        (args.lockstep, Speed::Max),
        (args.realtime, Speed::Factor(1.0)),
    ] {
        if seconds == 0.0 {
            continue;
        }
        eprintln!(
            "two processes: autopilot binary on a served plant, --speed {speed}, {seconds} s"
        );
        let f = throughput::measure_lockstep(
            &up::autopilot_binary(),
            speed,
            std::time::Duration::from_secs_f64(seconds),
        )?;
        println!(
            "lockstep at {:<4} {:>7.1}x real time   {:>7.0} frames/s   {:.2} s simulated in {:.2} s wall{}",
            f.speed,
            f.real_time_factor,
            f.frames_per_s,
            f.simulated_s,
            f.wall_s,
            f.clock_error_pct.map_or(String::new(), |e| format!(
                "   off the wall clock by {e:+.3} %"
            ))
        );
        lockstep.push(f);
    }
    if let Some(path) = args.json {
        let json = serde_json::json!({
            "plant": plant, "closed_loop": closed, "loiter": loiter, "loiter_alt_hold": alt_hold, "tune": tune, "link": link, "lockstep": lockstep,
        });
        std::fs::write(&path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn load_airframe(path: Option<&PathBuf>) -> Result<(Airframe, String)> {
    Ok(match path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            (Airframe::parse(&text, p)?, text)
        }
        None => (
            Airframe::default_quad(),
            sitl::airframe::DEFAULT_AIRFRAME_TOML.to_owned(),
        ),
    })
}

fn write(path: &std::path::Path, text: &str) -> Result<()> {
    kestrel_mavlink::file::write_atomic(path, text.as_bytes(), None)
        .with_context(|| format!("writing {}", path.display()))
}

fn run_bench_data(args: BenchDataArgs) -> Result<()> {
    if args.noise.is_nan() || args.noise < 0.0 || args.ranges == 0 {
        bail!("--noise must be ≥ 0 and --ranges ≥ 1");
    }
    let (airframe, _) = load_airframe(args.airframe.as_ref())?;
    let options = bench_data::BenchDataOptions {
        noise: args.noise,
        seed: args.seed,
        ranges: args.ranges,
        ..Default::default()
    };
    write(
        &args.static_out,
        &bench_data::static_sweep(&airframe, &options),
    )?;
    write(&args.step_out, &bench_data::step_log(&airframe, &options))?;
    eprintln!(
        "wrote {} and {} ({} airframe, {:.1} % noise)",
        args.static_out.display(),
        args.step_out.display(),
        airframe.name,
        100.0 * args.noise
    );
    Ok(())
}

fn run_calibrate(args: CalibrateArgs) -> Result<()> {
    let (base, base_text) = load_airframe(args.base.as_ref())?;
    let cal = calibrate::calibrate(&args.static_csv, &args.step, &base)?;
    let source = format!("{} and {}", args.static_csv.display(), args.step.display());
    println!(
        "eq. (16)  a_Ω = {:.4} (rad/s)²/µs   b_Ω = {:.1} (rad/s)²   R² {:.5}",
        cal.a_omega, cal.b_omega, cal.r2_omega_sq
    );
    println!(
        "eq. (17)  a_e = {:.4e} kg/µs   b_e = {:.4} kg   R² {:.5}",
        cal.a_e, cal.b_e, cal.r2_thrust
    );
    println!(
        "eq. (19)  a_a = {:.4e} kg/µs   b_a = {:.4} kg   R² {:.5}",
        cal.a_a, cal.b_a, cal.r2_torque
    );
    println!(
        "eq. (18)  b = {:.4e} N s²      eq. (20)  d = {:.4e} N m s²",
        cal.b, cal.d
    );
    for r in &cal.taus {
        println!(
            "eq. (21)  {:>6.0} - {:>6.0} µs   tau {:.4} s   ({} steps, worst R² {:.4})",
            r.pwm_from, r.pwm_to, r.tau_s, r.steps, r.r2
        );
    }
    println!(
        "tau_m = {:.4} s at the operating point {:.0} µs (hover)",
        cal.tau_m, cal.operating_pwm_us
    );
    let airframe = cal
        .airframe_toml(&base_text, &source)
        .map_err(|e| anyhow::anyhow!("the identified airframe is not valid: {e}"))?;
    write(&args.out, &airframe)?;
    if let Some(path) = &args.params {
        write(path, &cal.params_text(&source))?;
    }
    if let Some(path) = &args.json {
        write(path, &serde_json::to_string_pretty(&cal)?)?;
    }
    if let Some(path) = &args.plot {
        write(
            path,
            &sitl::chart::svg("sitl calibrate: bench identification", &cal.plot_panels()),
        )?;
    }
    Ok(())
}
