//! The flight pack: Li-Po cells in series, open-circuit voltage against state of charge, per-cell
//! sag under load (ohmic I·R plus one RC polarisation branch) and charge by coulomb counting.
//! Deterministic and cheap: stepped once per control frame, never per physics sub-step.

use crate::airframe::BatteryPack;

/// Open-circuit voltage of one Li-Po cell at rest, V, at state of charge 0 %, 5 %, … 100 % (the
/// resting-voltage table hobby chargers and pack makers quote: 4.20 V full, a long plateau
/// near 3.8 V, steep below 10 %).
pub const LIPO_OCV: [f64; 21] = [
    3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84, 3.85, 3.87, 3.91, 3.95, 3.98,
    4.02, 4.08, 4.11, 4.15, 4.20,
];

/// Resting voltage of one cell at state of charge `soc` (0..1, clamped), V: linear between the
/// points of [`LIPO_OCV`].
pub fn cell_ocv(soc: f64) -> f64 {
    let n = (LIPO_OCV.len() - 1) as f64;
    let x = soc.clamp(0.0, 1.0) * n;
    let i = (x as usize).min(LIPO_OCV.len() - 2);
    let f = x - i as f64;
    LIPO_OCV[i] + (LIPO_OCV[i + 1] - LIPO_OCV[i]) * f
}

/// Battery state of charge, terminal voltage and current.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryState {
    /// Remaining charge, 0..1.
    pub charge: f64,
    /// Terminal voltage of the pack, V.
    pub voltage: f64,
    /// Current drawn, A.
    pub current: f64,
    /// Voltage across one cell's polarisation branch, V (relaxes after the load goes).
    pub polarisation: f64,
    /// The branch's decay over the last frame length: (dt, exp(−dt/τ)); frames keep their
    /// length, so the exponential is computed once.
    decay: (f64, f64),
}

impl BatteryState {
    /// A full pack at rest.
    pub fn full(pack: &BatteryPack) -> Self {
        BatteryState {
            charge: 1.0,
            voltage: pack.cells * cell_ocv(1.0),
            current: 0.0,
            polarisation: 0.0,
            decay: (0.0, 1.0),
        }
    }

    /// Advances `dt` seconds with the motors drawing `shaft_power` (W, mechanical) held.
    ///
    /// The motors are a constant-power load through the ESC efficiency and the avionics a
    /// constant current, so the current is solved with the sag: with E the pack's open-circuit
    /// voltage less the polarisation, R the pack resistance and I_a the avionics current,
    /// V = E − (I_m + I_a)·R and I_m·V = P, a quadratic in I_m. Past the pack's maximum power
    /// (E²/4R) the current stops at the peak-power point.
    pub fn step(&mut self, pack: &BatteryPack, shaft_power: f64, dt: f64) {
        let n = pack.cells;
        let emf = n * (cell_ocv(self.charge) - self.polarisation);
        let r = n * pack.cell_resistance;
        let p = shaft_power.max(0.0) / pack.efficiency;
        let e = emf - pack.avionics_current * r;
        let motor = if r > 0.0 {
            let disc = e * e - 4.0 * r * p;
            (e - disc.max(0.0).sqrt()) / (2.0 * r)
        } else if e > 0.0 {
            p / e
        } else {
            0.0
        };
        let current = motor + pack.avionics_current;
        // One RC branch per cell, exact for a current held over the frame.
        if pack.polarisation_time > 0.0 {
            let target = current * pack.polarisation_resistance;
            if self.decay.0 != dt {
                self.decay = (dt, (-dt / pack.polarisation_time).exp());
            }
            let a = self.decay.1;
            self.polarisation = target + (self.polarisation - target) * a;
        }
        self.charge = (self.charge - current * dt / (pack.capacity_ah * 3600.0)).clamp(0.0, 1.0);
        self.current = current;
        self.voltage = (emf - current * r).max(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pack() -> BatteryPack {
        BatteryPack {
            cells: 3.0,
            capacity_ah: 3.3,
            cell_resistance: 0.01,
            polarisation_resistance: 0.004,
            polarisation_time: 15.0,
            efficiency: 0.7,
            avionics_current: 0.5,
        }
    }

    #[test]
    fn open_circuit_curve_is_the_lipo_table() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(cell_ocv(1.0), 4.20), "{}", cell_ocv(1.0));
        assert!(close(cell_ocv(0.5), 3.84));
        assert!(close(cell_ocv(0.0), 3.27));
        // Between points: 52.5 % is half-way from 3.84 to 3.85.
        assert!((cell_ocv(0.525) - 3.845).abs() < 1e-12);
        // Out of range clamps, never extrapolates.
        assert!(close(cell_ocv(1.5), 4.20));
        assert!(close(cell_ocv(-0.1), 3.27));
        // Steep below 10 %: volts per unit of charge there are over 5 × the plateau's (30-60 %).
        let steep = (cell_ocv(0.10) - cell_ocv(0.0)) / 0.10;
        let plateau = (cell_ocv(0.60) - cell_ocv(0.30)) / 0.30;
        assert!(steep > 5.0 * plateau, "{steep} vs {plateau}");
        // Monotonic.
        for i in 0..200 {
            let (a, b) = (f64::from(i) / 200.0, f64::from(i + 1) / 200.0);
            assert!(cell_ocv(b) >= cell_ocv(a));
        }
        let full = BatteryState::full(&pack());
        assert!((full.voltage - 12.6).abs() < 1e-12);
    }

    #[test]
    fn sag_is_current_times_the_cell_resistances() {
        let p = BatteryPack {
            polarisation_time: 0.0,
            ..pack()
        };
        let mut b = BatteryState::full(&p);
        // 84 W at the shaft through 0.7: 120 W electrical. Hand figure: E = 12.6 − 0.5·0.03 =
        // 12.585 V; I_m = (12.585 − √(12.585² − 4·0.03·120))/0.06 = 9.7623 A; total 10.2623 A;
        // V = 12.6 − 10.2623·0.03 = 12.2921 V.
        b.step(&p, 84.0, 0.0025);
        assert!((b.current - 10.2623).abs() < 1e-3, "{}", b.current);
        assert!((b.voltage - 12.2921).abs() < 1e-3, "{}", b.voltage);
        // Electrical power balance: the motors get what the shaft asks for.
        let motor_w = (b.current - p.avionics_current) * b.voltage;
        assert!((motor_w - 120.0).abs() < 1e-6, "{motor_w}");
        // No load: only the avionics draw, 0.5 A · 0.03 Ω = 15 mV of sag.
        b.step(&p, 0.0, 0.0025);
        assert!((b.voltage - (12.6 - 0.015)).abs() < 1e-4, "{}", b.voltage);
    }

    #[test]
    fn polarisation_sags_further_under_a_held_load_and_recovers_at_rest() {
        let p = pack();
        let mut b = BatteryState::full(&p);
        b.step(&p, 84.0, 0.0025);
        let first = b.voltage;
        for _ in 0..(60.0 / 0.0025) as usize {
            b.step(&p, 84.0, 0.0025);
        }
        // After four time constants the branch holds ≈ I·R1 = 10.3 A · 4 mΩ ≈ 41 mV per cell
        // (less the charge spent: 60 s at ~10 A is 5 % of the pack).
        assert!(
            b.polarisation > 0.038 && b.polarisation < 0.042,
            "{}",
            b.polarisation
        );
        assert!(b.voltage < first - 3.0 * 0.038, "{} vs {first}", b.voltage);
        let loaded = b.voltage;
        for _ in 0..(60.0 / 0.0025) as usize {
            b.step(&p, 0.0, 0.0025);
        }
        assert!(b.polarisation < 0.004, "{}", b.polarisation);
        assert!(b.voltage > loaded + 0.3, "{} vs {loaded}", b.voltage);
    }

    #[test]
    fn charge_is_counted_in_coulombs() {
        let p = BatteryPack {
            avionics_current: 3.3,
            ..pack()
        };
        let mut b = BatteryState::full(&p);
        // 3.3 A for 30 min from 3.3 A h: half the pack.
        for _ in 0..(1800.0 / 0.0025) as usize {
            b.step(&p, 0.0, 0.0025);
        }
        assert!((b.charge - 0.5).abs() < 1e-6, "{}", b.charge);
        // …and the voltage follows the curve: 3 × 3.84 V less the sag.
        let expect = 3.0 * (3.84 - b.polarisation) - 3.3 * 0.03;
        assert!(
            (b.voltage - expect).abs() < 1e-3,
            "{} vs {expect}",
            b.voltage
        );
        // Emptied, it stops at zero.
        for _ in 0..(3600.0 / 0.0025) as usize {
            b.step(&p, 0.0, 0.0025);
        }
        assert_eq!(b.charge, 0.0);
    }

    #[test]
    fn the_plant_draws_a_hovers_current_from_its_pack() {
        use crate::{Airframe, InitialState, Plant, PlantOptions};
        let airframe = Airframe::default_quad();
        let options = PlantOptions {
            ground: false,
            sensor_noise: false,
            initial: InitialState {
                motors_at_hover: true,
                ..InitialState::default()
            },
            ..PlantOptions::default()
        };
        let mut plant = Plant::new(&airframe, options, 1).unwrap();
        let pwm = [airframe.hover_pwm(); 4];
        let mut amp_seconds = 0.0;
        for _ in 0..(10.0 / 0.0025) as usize {
            plant.step(&pwm, 0.0025);
            amp_seconds += plant.battery().current * 0.0025;
        }
        let b = *plant.battery();
        // Hover: 4 · KQ · Ω³ ≈ 95 W at the shafts, ≈ 135 W from the pack through 0.7: ≈ 11 A.
        assert!((10.0..12.5).contains(&b.current), "{}", b.current);
        // Sagged by ≈ 11 A · 30 mΩ plus the polarisation, from 12.6 V less 10 s of charge.
        assert!(b.voltage > 11.9 && b.voltage < 12.3, "{}", b.voltage);
        let used = 1.0 - b.charge;
        assert!((used - amp_seconds / (3.3 * 3600.0)).abs() < 1e-9, "{used}");
        // The reply carries it.
        let r = plant.reply().battery.unwrap();
        assert_eq!((r.voltage, r.current), (b.voltage, b.current));
    }

    #[test]
    fn same_inputs_same_outputs() {
        let p = pack();
        let (mut a, mut b) = (BatteryState::full(&p), BatteryState::full(&p));
        for k in 0..1000 {
            let w = f64::from(k % 37) * 3.0;
            a.step(&p, w, 0.0025);
            b.step(&p, w, 0.0025);
        }
        assert_eq!(a, b);
    }
}
