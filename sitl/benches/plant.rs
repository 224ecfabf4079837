//! Plant speed: one 400 Hz frame (3 RK4 sub-steps at 1.2 kHz) of the full plant (noise, wind,
//! turbulence) and of a lean one (ideal sensors, calm air). `cargo bench -p sitl --bench plant`.

use criterion::{Criterion, criterion_group, criterion_main};
use sitl::throughput::{FRAME_RATE, full_plant};
use sitl::{Airframe, InitialState, Plant, PlantOptions};

fn frames(c: &mut Criterion) {
    let dt = 1.0 / f64::from(FRAME_RATE);
    let mut full = full_plant();
    let pwm = [full.airframe().hover_pwm(); 4];
    c.bench_function("full plant, one 400 Hz frame", |b| {
        b.iter(|| full.step(std::hint::black_box(&pwm), dt))
    });
    let lean_options = PlantOptions {
        sensor_noise: false,
        initial: InitialState {
            position_ned: [0.0, 0.0, -20.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        ..PlantOptions::default()
    };
    let mut lean = Plant::new(&Airframe::default_quad(), lean_options, 1).unwrap();
    c.bench_function("lean plant, one 400 Hz frame", |b| {
        b.iter(|| lean.step(std::hint::black_box(&pwm), dt))
    });
}

criterion_group!(benches, frames);
criterion_main!(benches);
