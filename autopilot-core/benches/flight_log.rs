//! The on-board log's cost: a simulated minute of the services at 400 Hz (at rest, armed,
//! LOG_DISARMED 1) with the recorder at the default LOG_BITMASK, at ATTITUDE_FAST|PID|IMU_FAST,
//! and without it, in one run; prints the loop's cost per simulated second and the bytes per
//! minute. Run: `cargo bench -p autopilot-core --bench flight_log`.

use autopilot_core::Micros;
use autopilot_core::SensorInputs;
use autopilot_core::flight_log::FlightLog;
use autopilot_core::mav::{Config, Services};
use autopilot_core::params::Params;
use nalgebra::Vector3;
use std::time::Instant;

const STEP_US: u64 = 2_500;
const SECONDS: u64 = 60;

fn at_rest() -> SensorInputs {
    SensorInputs {
        gyro: Some(Vector3::zeros()),
        accel: Some(Vector3::new(0.0, 0.0, -9.81)),
        mag: Some(Vector3::new(0.2, 0.0, 0.4)),
        baro_pressure_pa: Some(101_325.0),
        ..SensorInputs::default()
    }
}

/// (wall seconds per simulated second, bytes logged per simulated minute)
fn run(bitmask: Option<u32>) -> (f64, usize) {
    let mut p = Params::default();
    p.set("LOG_DISARMED", 1.0).unwrap();
    if let Some(b) = bitmask {
        p.set("LOG_BITMASK", f64::from(b)).unwrap();
    }
    let mut log = FlightLog::new(&p);
    let config = Config {
        sysid: 1,
        links: Vec::new(),
        signing: None,
        signing_epoch_base: 0,
        log_received: false,
    };
    let mut s = Services::new(p, config);
    let sensors = at_rest();
    let (mut bytes, start) = (0, Instant::now());
    for k in 1..=SECONDS * 1_000_000 / STEP_US {
        let now = Micros(k * STEP_US);
        let out = s.step(now, &sensors, None);
        s.poll(now);
        if bitmask.is_some() {
            bytes += log.step(now, &mut s, &out, None).bytes.len();
        }
    }
    (start.elapsed().as_secs_f64() / SECONDS as f64, bytes)
}

fn main() {
    let off = run(None);
    let default = run(Some(176_126));
    let fast = run(Some(1 | (1 << 12) | (1 << 18)));
    let us = |c: (f64, usize)| c.0 * 1e6;
    println!("loop cost per simulated second (400 Hz, services + recorder):");
    println!("  logging off            {:9.0} us", us(off));
    println!(
        "  LOG_BITMASK 176126     {:9.0} us  (+{:.0} us, {:.0} KiB/min)",
        us(default),
        us(default) - us(off),
        default.1 as f64 / 1024.0
    );
    println!(
        "  ATTITUDE_FAST|PID|IMU_FAST {:5.0} us  (+{:.0} us, {:.0} KiB/min)",
        us(fast),
        us(fast) - us(off),
        fast.1 as f64 / 1024.0
    );
}
