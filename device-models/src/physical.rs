//! What the chips sense: the physical state the plant hands the models each step.

/// One instant of the physical world at the board, in each chip's own axes (the board file's
/// orientation is the driver side's business, so a model mounted rotated is fed rotated
/// values by whoever builds this).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicalState {
    /// Simulated time, µs. The models keep no other clock.
    pub time_us: u64,
    /// Specific force, m/s² (what an accelerometer reads: +9.81 up at rest).
    pub specific_force_mps2: [f64; 3],
    /// Body angular rate, rad/s.
    pub body_rate_rads: [f64; 3],
    /// Magnetic field, gauss.
    pub magnetic_field_gauss: [f64; 3],
    /// Static pressure, Pa.
    pub static_pressure_pa: f64,
    /// Temperature of the board, °C.
    pub temperature_c: f64,
}

impl Default for PhysicalState {
    /// A chip lying flat, top up (its +Z points up, so it reads +1 g on Z), at rest at sea
    /// level (ISA), in a 0.49 G field pointing north and down (−Z).
    fn default() -> Self {
        PhysicalState {
            time_us: 0,
            specific_force_mps2: [0.0, 0.0, 9.80665],
            body_rate_rads: [0.0; 3],
            magnetic_field_gauss: [0.2, 0.0, -0.45],
            static_pressure_pa: 101_325.0,
            temperature_c: 15.0,
        }
    }
}
