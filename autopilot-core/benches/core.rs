//! Cost of one control step of the core (estimator, loops, mixer) on synthetic hover samples.

use autopilot_core::{Micros, Mode, Params, SensorInputs, Vehicle};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use std::hint::black_box;

fn step(c: &mut Criterion) {
    let mut v = Vehicle::new(Params::default());
    v.set_mode(Mode::AltHold);
    let s = SensorInputs {
        gyro: Some(Vector3::new(0.001, -0.002, 0.0005)),
        accel: Some(Vector3::new(0.0, 0.0, -9.81)),
        mag: Some(Vector3::new(0.27, -0.01, 0.04)),
        baro_pressure_pa: Some(101_000.0),
        baro_delay_s: 0.0,
        gps: None,
        truth: None,
    };
    let mut t = 0u64;
    v.step(Micros(t), &s);
    v.arm(true).expect("forced arming never fails");
    c.bench_function("vehicle_step_alt_hold", |b| {
        b.iter(|| {
            t += 2500;
            black_box(v.step(Micros(t), black_box(&s)))
        })
    });
}

criterion_group!(benches, step);
criterion_main!(benches);
