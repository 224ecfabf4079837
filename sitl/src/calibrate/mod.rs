//! `sitl calibrate` (paper §III): identify the rotor and motor constants from bench data.
//!
//! - Eq. (16) `Ω² = a_Ω·PWM − b_Ω` (Ω in rad/s, PWM in µs), eq. (17) `E = a_e·PWM − b_e`
//!   (thrust in kg) and eq. (19) `A = a_a·PWM − b_a` (the reaction torque read as kg on a
//!   balance at the arm l) by least squares over the running points of the static sweep;
//! - eq. (18) `b = a_e·g / a_Ω` (the thrust factor kT) and eq. (20) `d = a_a·g·l / a_Ω` (kQ);
//! - eq. (21) per duty-cycle range: a first-order fit to each PWM step of the step log; the
//!   reported `tau_m` is the one at the hover PWM (the operating point): the mean over the
//!   range holding it and its two neighbours.

pub mod fit;
pub mod table;

use std::path::Path;

use serde::Serialize;

use crate::airframe::Airframe;
use crate::chart::{Panel, Series, Style};
use fit::{FirstOrder, Line};
use table::{Table, TableError};

const RAD_S_PER_RPM: f64 = 2.0 * std::f64::consts::PI / 60.0;

/// Columns of the static sweep.
pub const STATIC_COLUMNS: [&str; 4] = ["pwm_us", "rpm", "thrust_g", "torque_nmm"];
/// Columns of the step log.
pub const STEP_COLUMNS: [&str; 3] = ["t_s", "pwm_us", "rpm"];

/// Fewest running points a line fit accepts.
const MIN_POINTS: usize = 3;

/// One duty-cycle range of the step log.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RangeTau {
    /// Lower PWM of the range, µs.
    pub pwm_from: f64,
    /// Upper PWM of the range, µs.
    pub pwm_to: f64,
    /// Fitted time constant, s (the mean over the steps across this range).
    pub tau_s: f64,
    /// Worst R² of those first-order fits.
    pub r2: f64,
    /// Steps across this range in the log (up and down).
    pub steps: usize,
}

/// Everything `calibrate` identified.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// Thrust factor kT of eq. (18), N s².
    pub b: f64,
    /// Drag factor kQ of eq. (20), N m s².
    pub d: f64,
    /// Eq. (16) slope, (rad/s)² per µs.
    pub a_omega: f64,
    /// Eq. (16) offset, (rad/s)².
    pub b_omega: f64,
    /// Eq. (17) slope, kg per µs.
    pub a_e: f64,
    /// Eq. (17) offset, kg.
    pub b_e: f64,
    /// Eq. (19) slope, kg per µs (torque read at the arm).
    pub a_a: f64,
    /// Eq. (19) offset, kg.
    pub b_a: f64,
    /// Motor time constant at the operating point (its range and the two beside it), s.
    pub tau_m: f64,
    /// Hover PWM from the thrust line and the airframe's weight, µs.
    pub operating_pwm_us: f64,
    /// Time constant per duty-cycle range.
    pub taus: Vec<RangeTau>,
    /// R² of eq. (16), (17), (19).
    pub r2_omega_sq: f64,
    /// R² of eq. (17).
    pub r2_thrust: f64,
    /// R² of eq. (19).
    pub r2_torque: f64,
    /// Rotor speed at the top of the PWM range from eq. (16), rad/s.
    pub omega_max: f64,
    #[serde(skip)]
    plots: PlotData,
}

/// Data kept for the residual plots.
#[derive(Debug, Clone, Default)]
struct PlotData {
    pwm: Vec<f64>,
    omega_sq: Vec<f64>,
    thrust_kg: Vec<f64>,
    torque_kg: Vec<f64>,
    lines: Option<[Line; 3]>,
}

/// Fits the static sweep and the step log against the airframe's weight, gravity and arm.
pub fn calibrate(
    static_path: &Path,
    step_path: &Path,
    airframe: &Airframe,
) -> Result<Calibration, TableError> {
    let sweep = Table::read(static_path, &STATIC_COLUMNS)?;
    let steps = Table::read(step_path, &STEP_COLUMNS)?;
    fit_tables(&sweep, &steps, airframe)
}

/// [`calibrate`] on tables already read.
pub fn fit_tables(sweep: &Table, steps: &Table, af: &Airframe) -> Result<Calibration, TableError> {
    let g = af.gravity;
    // A stopped motor (rpm 0, below its start PWM) is off the line: leave those points out.
    let running: Vec<&Vec<f64>> = sweep
        .rows
        .iter()
        .map(|r| &r.1)
        .filter(|r| r[1] > 0.0)
        .collect();
    if running.len() < MIN_POINTS {
        return Err(sweep.error(
            sweep.last_line(),
            format!(
                "too few points: {} with the motor running, a line fit needs {MIN_POINTS}",
                running.len()
            ),
        ));
    }
    let pwm: Vec<f64> = running.iter().map(|r| r[0]).collect();
    let omega_sq: Vec<f64> = running
        .iter()
        .map(|r| (r[1] * RAD_S_PER_RPM).powi(2))
        .collect();
    let thrust_kg: Vec<f64> = running.iter().map(|r| r[2] / 1000.0).collect();
    // The paper reads the reaction torque as a force (kg) on a balance at the arm l.
    let torque_kg: Vec<f64> = running
        .iter()
        .map(|r| r[3] / 1000.0 / (g * af.arm_length))
        .collect();
    let fit_line = |y: &[f64], what: &str| {
        fit::line(&pwm, y).ok_or_else(|| {
            sweep.error(
                sweep.last_line(),
                format!("{what}: every point has the same PWM"),
            )
        })
    };
    let l_omega = fit_line(&omega_sq, "eq. (16)")?; // eq. (16)
    let l_thrust = fit_line(&thrust_kg, "eq. (17)")?; // eq. (17)
    let l_torque = fit_line(&torque_kg, "eq. (19)")?; // eq. (19)
    let a_omega = l_omega.slope;
    let b = l_thrust.slope * g / a_omega; // eq. (18)
    let d = l_torque.slope * g * af.arm_length / a_omega; // eq. (20)
    let per_motor_kg = af.mass / af.motors.len() as f64;
    let operating = (per_motor_kg - l_thrust.intercept) / l_thrust.slope;

    steps.require_increasing(0, "t_s")?;
    let taus = range_taus(steps)?;
    let tau_m = operating_tau(&taus, operating);
    Ok(Calibration {
        b,
        d,
        a_omega,
        b_omega: -l_omega.intercept,
        a_e: l_thrust.slope,
        b_e: -l_thrust.intercept,
        a_a: l_torque.slope,
        b_a: -l_torque.intercept,
        tau_m,
        operating_pwm_us: operating,
        taus,
        r2_omega_sq: l_omega.r2,
        r2_thrust: l_thrust.r2,
        r2_torque: l_torque.r2,
        omega_max: l_omega.at(af.motor.pwm_max).max(0.0).sqrt(),
        plots: PlotData {
            pwm,
            omega_sq,
            thrust_kg,
            torque_kg,
            lines: Some([l_omega, l_thrust, l_torque]),
        },
    })
}

/// One first-order fit per PWM step of the log.
fn range_taus(steps: &Table) -> Result<Vec<RangeTau>, TableError> {
    let rows: Vec<(f64, f64, f64)> = steps
        .rows
        .iter()
        .map(|(_, r)| (r[0], r[1], r[2] * RAD_S_PER_RPM))
        .collect();
    // Indices where the PWM changes: each starts a segment that is a step response.
    let starts: Vec<usize> = (1..rows.len())
        .filter(|&i| rows[i].1 != rows[i - 1].1)
        .collect();
    let mut taus = Vec::new();
    // Speed at the coming step: the steady start of the log, then each fit's own prediction
    // for the end of its segment (a hold need not have settled completely).
    let first = starts.first().copied().unwrap_or(rows.len());
    let mut initial = rows[..first].iter().map(|r| r.2).sum::<f64>() / first.max(1) as f64;
    for (k, &start) in starts.iter().enumerate() {
        let end = starts.get(k + 1).copied().unwrap_or(rows.len());
        let seg = &rows[start..end];
        let t0 = seg[0].0;
        let t: Vec<f64> = seg.iter().map(|r| r.0 - t0).collect();
        let y: Vec<f64> = seg.iter().map(|r| r.2).collect();
        let f: FirstOrder = fit::first_order(&t, &y, initial).ok_or_else(|| {
            steps.error(
                steps.rows[start].0,
                format!(
                    "step to {} µs has too few samples for a first-order fit (5)",
                    seg[0].1
                ),
            )
        })?;
        let next_step = rows.get(end).map_or(t0, |r| r.0);
        initial = f.settled + (f.initial - f.settled) * (-(next_step - t0) / f.tau).exp();
        let (lo, hi) = (
            rows[start - 1].1.min(seg[0].1),
            rows[start - 1].1.max(seg[0].1),
        );
        match taus
            .iter_mut()
            .find(|r: &&mut RangeTau| r.pwm_from == lo && r.pwm_to == hi)
        {
            Some(r) => {
                r.tau_s = (r.tau_s * r.steps as f64 + f.tau) / (r.steps + 1) as f64;
                r.r2 = r.r2.min(f.r2);
                r.steps += 1;
            }
            None => taus.push(RangeTau {
                pwm_from: lo,
                pwm_to: hi,
                tau_s: f.tau,
                r2: f.r2,
                steps: 1,
            }),
        }
    }
    taus.sort_by(|a, b| a.pwm_from.total_cmp(&b.pwm_from));
    if taus.is_empty() {
        return Err(steps.error(
            steps.last_line(),
            "no PWM step in the log: the time constant needs at least one",
        ));
    }
    Ok(taus)
}

/// Tau at the operating point `pwm`: the step-weighted mean over the range holding it and its
/// neighbours (the transfer function "at the operating point" of §III-B, from the steps that
/// pass near it; one range alone is noisy). NaN without ranges.
fn operating_tau(taus: &[RangeTau], pwm: f64) -> f64 {
    let middle = |r: &RangeTau| 0.5 * (r.pwm_from + r.pwm_to);
    let Some(at) = taus
        .iter()
        .position(|r| (r.pwm_from..=r.pwm_to).contains(&pwm))
        .or_else(|| {
            (0..taus.len()).min_by(|&a, &b| {
                (middle(&taus[a]) - pwm)
                    .abs()
                    .total_cmp(&(middle(&taus[b]) - pwm).abs())
            })
        })
    else {
        return f64::NAN;
    };
    let near = &taus[at.saturating_sub(1)..(at + 2).min(taus.len())];
    let steps: usize = near.iter().map(|r| r.steps).sum();
    near.iter().map(|r| r.tau_s * r.steps as f64).sum::<f64>() / steps as f64
}

impl Calibration {
    /// Parameter file lines for the autopilot (`NAME VALUE`, MAVProxy's `param load` format).
    pub fn params_text(&self, source: &str) -> String {
        format!(
            "# Motor and mixer constants identified by `sitl calibrate` from {source}\n\
             MOT_KT {:e}\nMOT_KQ {:e}\nMOT_TAU {}\nMOT_OMSQ_SLOPE {}\nMOT_OMSQ_OFFSET {}\nMOT_OMEGA_MAX {}\n",
            self.b, self.d, self.tau_m, self.a_omega, self.b_omega, self.omega_max
        )
    }

    /// The base airframe's TOML with the identified constants put in, each citing its source;
    /// comments and every other line stay as they were. The base must write each value on one
    /// line (`key = { value = …, unit = …, source = … }`), as the shipped airframes do. The
    /// result is checked by loading it before it is returned.
    pub fn airframe_toml(&self, base_toml: &str, source: &str) -> Result<String, String> {
        let entries = [
            (
                "rotor",
                "k_thrust",
                self.b,
                "N s^2/rad^2",
                format!("eq. (18) from {source}, R² {:.4}", self.r2_thrust),
            ),
            (
                "rotor",
                "k_torque",
                self.d,
                "N m s^2/rad^2",
                format!("eq. (20) from {source}, R² {:.4}", self.r2_torque),
            ),
            (
                "motor",
                "tau",
                self.tau_m,
                "s",
                format!(
                    "eq. (21) at the operating point {:.0} us (hover), from {source}",
                    self.operating_pwm_us
                ),
            ),
            (
                "motor",
                "omega_sq_slope",
                self.a_omega,
                "(rad/s)^2/us",
                format!("eq. (16) from {source}, R² {:.4}", self.r2_omega_sq),
            ),
            (
                "motor",
                "omega_sq_offset",
                self.b_omega,
                "(rad/s)^2",
                format!("eq. (16) from {source}"),
            ),
            (
                "motor",
                "omega_max",
                self.omega_max,
                "rad/s",
                "eq. (16) at the top of the PWM range".to_owned(),
            ),
        ];
        let mut lines: Vec<String> = base_toml.lines().map(str::to_owned).collect();
        let mut section = String::new();
        let mut replaced = 0;
        for line in lines.iter_mut() {
            let trimmed = line.trim();
            if let Some(name) = trimmed.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
                section = name.trim().to_owned();
                continue;
            }
            let key = trimmed.split('=').next().unwrap_or_default().trim();
            if section.is_empty() && key == "name" {
                let base = trimmed.split('"').nth(1).unwrap_or("airframe");
                *line = format!("name = \"{base}-calibrated\"");
                continue;
            }
            if let Some((_, k, value, unit, how)) =
                entries.iter().find(|e| e.0 == section && e.1 == key)
            {
                let how = format!("identified by sitl calibrate: {how}").replace('"', "'");
                *line =
                    format!("{k} = {{ value = {value:e}, unit = \"{unit}\", source = \"{how}\" }}");
                replaced += 1;
            }
        }
        if replaced != entries.len() {
            return Err(format!(
                "the base airframe must write each of rotor.k_thrust, rotor.k_torque, motor.tau, \
                 motor.omega_sq_slope, motor.omega_sq_offset, motor.omega_max on one line \
                 (found {replaced} of {})",
                entries.len()
            ));
        }
        let text = format!(
            "# Identified by `sitl calibrate` from {source}; what a bench does not measure comes\n\
             # from the base airframe.\n{}\n",
            lines.join("\n")
        );
        Airframe::parse(&text, Path::new("calibrated airframe")).map_err(|e| e.to_string())?;
        Ok(text)
    }

    /// Figures: each line fit over its data with the residuals, and tau per range.
    pub fn plot_panels(&self) -> Vec<Panel> {
        let p = &self.plots;
        let Some(lines) = p.lines else {
            return Vec::new();
        };
        let names = [
            (
                "eq. (16): rotor speed squared",
                "Ω² ((rad/s)²)",
                &p.omega_sq,
            ),
            ("eq. (17): thrust", "E (kg)", &p.thrust_kg),
            (
                "eq. (19): reaction torque at the arm",
                "A (kg)",
                &p.torque_kg,
            ),
        ];
        let mut panels = Vec::new();
        for ((title, unit, y), l) in names.iter().zip(lines) {
            let measured: Vec<(f64, f64)> = p.pwm.iter().copied().zip(y.iter().copied()).collect();
            let fitted = vec![
                (p.pwm[0], l.at(p.pwm[0])),
                (*p.pwm.last().unwrap(), l.at(*p.pwm.last().unwrap())),
            ];
            panels.push(Panel {
                title: format!("{title}: R² {:.5}", l.r2),
                x_label: "PWM (µs)".into(),
                y_label: unit.to_string(),
                series: vec![
                    Series {
                        label: "measured".into(),
                        points: measured.clone(),
                        style: Style::Points,
                    },
                    Series {
                        label: "least-squares line".into(),
                        points: fitted,
                        style: Style::Line,
                    },
                ],
            });
            panels.push(Panel {
                title: format!("{title}: residuals"),
                x_label: "PWM (µs)".into(),
                y_label: unit.to_string(),
                series: vec![Series {
                    label: "measured − fit".into(),
                    points: measured.iter().map(|&(x, v)| (x, v - l.at(x))).collect(),
                    style: Style::Points,
                }],
            });
        }
        panels.push(Panel {
            title: format!(
                "eq. (21): motor time constant per range (operating point {:.0} µs)",
                self.operating_pwm_us
            ),
            x_label: "PWM at the middle of the range (µs)".into(),
            y_label: "tau (s)".into(),
            series: vec![Series {
                label: "first-order fit".into(),
                points: self
                    .taus
                    .iter()
                    .map(|r| (0.5 * (r.pwm_from + r.pwm_to), r.tau_s))
                    .collect(),
                style: Style::Line,
            }],
        });
        panels
    }
}
