//! `sitl bench`: how fast the plant and its link run on this machine.
//!
//! Figures, not assertions: the machines are shared and noisy, so nothing here is a test. The
//! plant figure is given against wall time and against this thread's CPU time; on a loaded
//! machine the second is the one that describes the code.

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use physics_link::{PACKET_LEN_32, ServoPacket, StateReply};
use serde::Serialize;

use crate::environment::{Gust, Turbulence, WindConfig};
use crate::serve::{Speed, serve};
use crate::{Airframe, InitialState, Plant, PlantOptions};

/// Frame rate of the benchmarks: the autopilot's 400 Hz loop.
pub const FRAME_RATE: u16 = 400;

/// The full plant: noisy sensors, 8 m/s wind with moderate turbulence and gusts, hovering.
pub fn full_plant() -> Plant {
    let airframe = Airframe::default_quad();
    let options = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -20.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        wind: WindConfig {
            speed: 8.0,
            from_deg: 270.0,
            gusts: vec![Gust {
                at_s: 1.0,
                duration_s: 2.0,
                amplitude: 4.0,
                from_deg: None,
            }],
            turbulence: Turbulence::Moderate,
        },
        ..PlantOptions::default()
    };
    Plant::new(&airframe, options, 1).expect("benchmark options are valid")
}

/// Plant speed figures.
#[derive(Debug, Clone, Serialize)]
pub struct PlantFigures {
    /// Simulated seconds run.
    pub simulated_s: f64,
    /// Wall seconds taken.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// CPU seconds this thread used.
    pub cpu_s: f64,
    /// Simulated seconds per CPU second of this thread.
    pub real_time_factor_cpu: f64,
    /// Physics sub-steps per simulated second.
    pub physics_rate_hz: f64,
    /// Wall time per physics sub-step (RK4 + everything per frame, amortised), ns.
    pub ns_per_physics_step: f64,
    /// Wall time per 400 Hz frame, µs.
    pub us_per_frame: f64,
}

/// Runs the full plant at hover for `seconds` of simulated time on this thread.
pub fn measure_plant(seconds: f64) -> PlantFigures {
    let mut plant = full_plant();
    let pwm = [plant.airframe().hover_pwm(); 4];
    let dt = 1.0 / f64::from(FRAME_RATE);
    let frames = (seconds * f64::from(FRAME_RATE)).round() as u64;
    let start = Instant::now();
    let cpu_start = thread_cpu_seconds();
    for _ in 0..frames {
        plant.step(&pwm, dt);
    }
    let cpu = thread_cpu_seconds() - cpu_start;
    let wall = start.elapsed().as_secs_f64();
    std::hint::black_box(plant.state());
    let rate = plant.options().physics_rate_hz;
    PlantFigures {
        simulated_s: seconds,
        wall_s: wall,
        real_time_factor: seconds / wall,
        cpu_s: cpu,
        real_time_factor_cpu: seconds / cpu,
        physics_rate_hz: rate,
        ns_per_physics_step: wall * 1e9 / (seconds * rate),
        us_per_frame: wall * 1e6 / frames as f64,
    }
}

/// CPU time used by the calling thread, s.
fn thread_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Closed-loop figures: plant and autopilot core in one process (the scenario runner).
#[derive(Debug, Clone, Serialize)]
pub struct ClosedLoopFigures {
    /// Simulated seconds run.
    pub simulated_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Simulated seconds per CPU second of this thread.
    pub real_time_factor_cpu: f64,
}

/// The closed-loop benchmark: hover in ALT_HOLD with noisy sensors, the estimator in the loop,
/// 8 m/s wind with moderate turbulence, 400 Hz control, 1.2 kHz physics; metrics and the
/// trajectory recorded as `sitl scenario` does.
pub fn closed_loop_scenario(seconds: f64) -> String {
    format!(
        "description = \"closed-loop benchmark\"\nseed = 1\nduration_s = {seconds}\nmode = \"alt_hold\"\n\
         [plant.initial]\nposition_ned = [0.0, 0.0, -10.0]\nmotors_at_hover = true\n\
         [plant.wind]\nspeed = 8.0\nfrom_deg = 270.0\nturbulence = \"moderate\"\n\
         [controller]\nattitude = \"estimator\"\n"
    )
}

/// Runs [`closed_loop_scenario`] once on this thread.
pub fn measure_closed_loop(seconds: f64) -> Result<ClosedLoopFigures, String> {
    let text = closed_loop_scenario(seconds);
    let scenario = crate::scenario::schema::Scenario::parse(std::path::Path::new("bench"), &text)
        .map_err(|e| e.to_string())?;
    let start = Instant::now();
    let cpu_start = thread_cpu_seconds();
    let outcome = crate::scenario::runner::run(&scenario, 1).map_err(|e| e.to_string())?;
    let cpu = thread_cpu_seconds() - cpu_start;
    let wall = start.elapsed().as_secs_f64();
    std::hint::black_box(outcome);
    Ok(ClosedLoopFigures {
        simulated_s: seconds,
        real_time_factor: seconds / wall,
        real_time_factor_cpu: seconds / cpu,
    })
}

/// The plant hovering at 10 m in 8 m/s wind with moderate turbulence (noisy sensors, GPS on):
/// the flight of the estimator bounds and of the position controller's cost.
pub fn hover_in_wind(seed: u64) -> Result<Plant, String> {
    let options = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -10.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        wind: WindConfig {
            speed: 8.0,
            from_deg: 270.0,
            gusts: vec![],
            turbulence: Turbulence::Moderate,
        },
        ..PlantOptions::default()
    };
    Plant::new(&Airframe::default_quad(), options, seed).map_err(|e| e.to_string())
}

/// The position controller's cost: the closed loop on the vehicle's own sensors (GPS noise on)
/// in 8 m/s wind with moderate turbulence, 20 s in ALT_HOLD for the GPS's cold start, then
/// `seconds` in LOITER (`loiter`) or still in ALT_HOLD (the same flight without the position
/// controller, the baseline); the figures are of those `seconds` alone.
pub fn measure_position_hold(seconds: f64, loiter: bool) -> Result<ClosedLoopFigures, String> {
    use autopilot_core::{Micros, Mode, Params, PilotInput, Vehicle};
    const RATE_HZ: f64 = 400.0;
    let mut plant = hover_in_wind(5)?;
    let mut v = Vehicle::new(Params::default());
    v.set_mode(Mode::AltHold);
    let step = |v: &mut Vehicle, p: &mut Plant| {
        let now = Micros((p.time() * 1e6).round() as u64);
        let out = v.step(now, &crate::scenario::runner::sensor_inputs(p));
        p.step(&out.pwm_us, 1.0 / RATE_HZ);
    };
    step(&mut v, &mut plant);
    v.arm_airborne();
    v.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    while plant.time() < 20.0 {
        step(&mut v, &mut plant);
    }
    if loiter {
        v.try_set_mode(Mode::Loiter)
            .map_err(|e| format!("LOITER refused after 20 s: {e:?}"))?;
    }
    let start = Instant::now();
    let cpu_start = thread_cpu_seconds();
    for _ in 0..(seconds * RATE_HZ) as usize {
        step(&mut v, &mut plant);
    }
    let cpu = thread_cpu_seconds() - cpu_start;
    let wall = start.elapsed().as_secs_f64();
    Ok(ClosedLoopFigures {
        simulated_s: seconds,
        real_time_factor: seconds / wall,
        real_time_factor_cpu: seconds / cpu,
    })
}

/// Tuning figures: `sitl tune` from the poor start, every axis, default options.
#[derive(Debug, Clone, Serialize)]
pub struct TuneFigures {
    /// Cost evaluations of the search.
    pub evaluations: u64,
    /// Wall seconds of the whole tuning (search and before/after runs).
    pub wall_s: f64,
    /// CPU seconds this thread used.
    pub cpu_s: f64,
    /// Evaluations per wall second.
    pub evaluations_per_s: f64,
    /// Evaluations per CPU second of this thread.
    pub evaluations_per_cpu_s: f64,
}

/// Runs `sitl tune --scale 0.3` (roll, pitch, yaw; 300 evaluations per axis at most) on this
/// thread.
pub fn measure_tune() -> Result<TuneFigures, String> {
    use crate::scenario::figures::Axis;
    use crate::tune::{DEFAULT_R, TuneOptions, scaled_start, tune};
    let opts = TuneOptions {
        airframe: Airframe::default_quad(),
        start: scaled_start(&[], &Axis::ALL, 0.3).map_err(|e| e.to_string())?,
        axes: Axis::ALL.to_vec(),
        r_weight: DEFAULT_R,
        max_evals: 300,
        max_ms: 2.0,
        seed: 0,
        population: Vec::new(),
        statistic: crate::tune::Statistic::Mean,
    };
    let start = Instant::now();
    let cpu_start = thread_cpu_seconds();
    let tuning = tune(&opts, &|_, _, _| {}).map_err(|e| e.to_string())?;
    let cpu = thread_cpu_seconds() - cpu_start;
    let wall = start.elapsed().as_secs_f64();
    let evaluations = tuning.axes.iter().map(|a| a.evaluations).sum::<u64>();
    Ok(TuneFigures {
        evaluations,
        wall_s: wall,
        cpu_s: cpu,
        evaluations_per_s: evaluations as f64 / wall,
        evaluations_per_cpu_s: evaluations as f64 / cpu,
    })
}

/// Link round-trip figures.
#[derive(Debug, Clone, Serialize)]
pub struct LinkFigures {
    /// Frames exchanged.
    pub frames: u64,
    /// Median round trip (servo packet out → state reply in), µs.
    pub rtt_p50_us: f64,
    /// 99th percentile round trip, µs.
    pub rtt_p99_us: f64,
    /// Mean round trip, µs.
    pub rtt_mean_us: f64,
    /// Mean round trip minus the in-process cost of the same frame: what the link adds, µs.
    pub link_overhead_us: f64,
}

/// Flies `frames` lockstep frames against `sitl serve` on loopback, in a thread of this process.
pub fn measure_link(frames: u64, in_process_us_per_frame: f64) -> std::io::Result<LinkFigures> {
    let server = UdpSocket::bind("127.0.0.1:0")?;
    let addr = server.local_addr()?;
    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = stop.clone();
    let handle = std::thread::spawn(move || {
        let mut plant = full_plant();
        serve(&mut plant, &server, Speed::Max, &stop_server, None)
    });
    let client = UdpSocket::bind("127.0.0.1:0")?;
    client.connect(addr)?;
    client.set_read_timeout(Some(std::time::Duration::from_secs(2)))?;
    let hover = Airframe::default_quad().hover_pwm().round() as u16;
    let mut buf = [0u8; PACKET_LEN_32];
    let mut reply = [0u8; 2048];
    let mut rtts = Vec::with_capacity(frames as usize);
    for count in 1..=frames {
        let n = ServoPacket::new(FRAME_RATE, count as u32, &[hover; 4]).encode(&mut buf);
        let t0 = Instant::now();
        client.send(&buf[..n])?;
        let got = client.recv(&mut reply)?;
        rtts.push(t0.elapsed().as_secs_f64() * 1e6);
        if count == 1 {
            StateReply::decode(&reply[..got]).map_err(std::io::Error::other)?;
        }
    }
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("server thread")?;
    rtts.sort_by(f64::total_cmp);
    let pct = |p: f64| rtts[((rtts.len() - 1) as f64 * p).round() as usize];
    let mean = rtts.iter().sum::<f64>() / rtts.len() as f64;
    Ok(LinkFigures {
        frames,
        rtt_p50_us: pct(0.5),
        rtt_p99_us: pct(0.99),
        rtt_mean_us: mean,
        link_overhead_us: mean - in_process_us_per_frame,
    })
}

/// Two-process lockstep figures: the real `autopilot` binary flying a plant served from this
/// process, as `sitl up` runs them.
#[derive(Debug, Clone, Serialize)]
pub struct LockstepFigures {
    /// The plant's pacing.
    pub speed: String,
    /// Simulated seconds flown.
    pub simulated_s: f64,
    /// Wall seconds from serving the plant to stopping it.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Lockstep frames per wall second.
    pub frames_per_s: f64,
    /// (simulated − wall) / wall, %, when paced to the wall clock.
    pub clock_error_pct: Option<f64>,
}

/// Serves the full plant at `speed` to the `autopilot` binary for `wall` seconds. The
/// autopilot sends its default telemetry to a socket nobody reads (encoded and sent, as for a
/// GCS, without a GCS's CPU on this machine).
pub fn measure_lockstep(
    autopilot: &std::path::Path,
    speed: Speed,
    wall: std::time::Duration,
) -> std::io::Result<LockstepFigures> {
    let server = UdpSocket::bind("127.0.0.1:0")?;
    let addr = server.local_addr()?;
    let sink = UdpSocket::bind("127.0.0.1:0")?;
    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = stop.clone();
    let t0 = Instant::now();
    let handle = std::thread::spawn(move || {
        let mut plant = full_plant();
        serve(&mut plant, &server, speed, &stop_server, None).map(|_| plant)
    });
    let mut child = std::process::Command::new(autopilot)
        .args(["--sim", &addr.to_string()])
        .arg("--link")
        .arg(format!("udpout:{}", sink.local_addr()?))
        .stderr(std::process::Stdio::null())
        .spawn()?;
    std::thread::sleep(wall);
    stop.store(true, Ordering::Relaxed);
    let plant = handle.join().expect("plant thread")?;
    let wall_s = t0.elapsed().as_secs_f64();
    child.kill()?;
    child.wait()?;
    let simulated_s = plant.time();
    Ok(LockstepFigures {
        speed: speed.to_string(),
        simulated_s,
        wall_s,
        real_time_factor: simulated_s / wall_s,
        frames_per_s: simulated_s * f64::from(FRAME_RATE) / wall_s,
        clock_error_pct: match speed {
            Speed::Max => None,
            Speed::Factor(f) => Some(100.0 * (simulated_s - f * wall_s) / (f * wall_s)),
        },
    })
}
