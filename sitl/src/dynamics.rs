//! Newton-Euler rigid body with rotors (eq. 7-11, 15) in NED/FRD, integrated by fixed-step RK4.
//!
//! The paper writes its equations with Z up; here the world frame is NED and the body frame FRD,
//! so gravity is `+g` along world z and thrust acts along body −z. The rotational equation is
//! the gyrostat form of eq. (7), (9) and (15):
//!
//! `I ω̇ = τ_rotors + τ_ext − ω × (I ω + h e_z) − ḣ e_z`, with `h = −J_TP Σ s_i Ω_i`
//!
//! where `s_i = +1` for a CCW rotor (its spin vector points up, −z). Expanded, the
//! `−ω × h e_z` term is eq. (11)'s `−J_TP q Ω / I_xx` and `+J_TP p Ω / I_yy` with Ω the signed
//! rotor-speed sum of eq. (12), and `−ḣ` is the reaction to spinning a rotor up. Disturbance
//! torques A_p, A_q, A_r (eq. 15) enter as `τ_ext`, each divided by its own axis' inertia (the
//! paper's `A_q / I_xx` is a typo, docs/design.md §8).
//!
//! The motor lag (eq. 21) is linear with its command held over a step, so the rotor speeds are
//! not integrated by RK4: each stage uses the exact `Ω(t) = Ω_cmd + (Ω0 − Ω_cmd) e^(−t/τ_m)`,
//! which is what RK4 of the full state tends to, at a fraction of the cost.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector4};

use crate::airframe::Airframe;
use crate::mixer;

/// Rigid-body and rotor state integrated by RK4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Position of the centre of gravity, NED, m.
    pub position: Vector3<f64>,
    /// Velocity, NED, m/s.
    pub velocity: Vector3<f64>,
    /// Attitude body→NED (kept unit by renormalising after each step).
    pub attitude: Quaternion<f64>,
    /// Body rates p, q, r, FRD, rad/s.
    pub rates: Vector3<f64>,
    /// Rotor speeds in channel order, rad/s.
    pub omega: Vector4<f64>,
}

/// Time derivative of the rigid-body part of [`State`] (the rotor speeds are solved exactly).
#[derive(Debug, Clone, Copy)]
struct Derivative {
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    attitude: Quaternion<f64>,
    rates: Vector3<f64>,
}

impl State {
    /// The RK4 stage state `h` after this one along `d`, with the rotors at `omega`.
    fn advanced(&self, d: &Derivative, h: f64, omega: Vector4<f64>) -> State {
        State {
            position: self.position + d.position * h,
            velocity: self.velocity + d.velocity * h,
            attitude: self.attitude + d.attitude * h,
            rates: self.rates + d.rates * h,
            omega,
        }
    }

    /// Attitude as a unit quaternion.
    pub fn unit_attitude(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::new_normalize(self.attitude)
    }
}

/// Inputs held constant over one physics sub-step (zero-order hold).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// Steady rotor speed each motor is heading for (from its PWM), rad/s.
    pub omega_cmd: Vector4<f64>,
    /// Per-motor effectiveness: 1 healthy, 0 failed (scales thrust and drag torque).
    pub motor_scale: Vector4<f64>,
    /// Wind at the vehicle, NED, m/s.
    pub wind: Vector3<f64>,
    /// External force, NED, N.
    pub force: Vector3<f64>,
    /// External torque about the centre of gravity, body FRD, N m (A_p, A_q, A_r).
    pub torque: Vector3<f64>,
}

impl Default for Inputs {
    fn default() -> Self {
        Inputs {
            omega_cmd: Vector4::zeros(),
            motor_scale: Vector4::repeat(1.0),
            wind: Vector3::zeros(),
            force: Vector3::zeros(),
            torque: Vector3::zeros(),
        }
    }
}

/// One integration step size and the motor-lag decay over it, computed once per frame (the
/// exponential is the costly part; every sub-step of a frame has the same size).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Step size, s.
    h: f64,
    /// `e^(−h/2τ_m)`: the share of a rotor's speed error left at the step's midpoint.
    decay_half: f64,
    /// `e^(−h/τ_m)`: the share left at its end.
    decay: f64,
}

impl Step {
    /// Step size, s.
    pub fn size(&self) -> f64 {
        self.h
    }
}

/// The bench constraint of Fig. 5 in the form the integrator needs.
#[derive(Debug, Clone, Copy)]
struct BenchModel {
    /// CoG relative to the pivot, body.
    cg: Vector3<f64>,
    inertia_inv: Matrix3<f64>,
    inertia: Matrix3<f64>,
    viscous: Vector3<f64>,
    coulomb: Vector3<f64>,
    smoothing: f64,
}

/// What the free-flight derivative and the accelerometer share, from [`Model::free_loads`].
struct FreeLoads {
    r: [[f64; 3]; 3],
    w: [f64; 4],
    h: f64,
    f: [f64; 3],
}

/// Constants of the equations of motion, precomputed from the airframe.
#[derive(Debug, Clone)]
pub struct Model {
    mass: f64,
    inv_mass: f64,
    gravity: f64,
    inertia: Vector3<f64>,
    inertia_inv: Vector3<f64>,
    /// ½ ρ Cd A per body axis.
    drag: Vector3<f64>,
    /// Eq. (14): [U1, τx, τy, τz] per unit Ω², column per motor (plain arrays: the hot loop).
    mixer: [[f64; 4]; 4],
    /// −s_i J_TP: rotor angular momentum along body z per rad/s.
    rotor_momentum: Vector4<f64>,
    tau_inv: f64,
    bench: Option<BenchModel>,
}

impl Model {
    /// Free flight (`bench = false`) or on the 3-DOF bench.
    pub fn new(airframe: &Airframe, bench: bool) -> Self {
        let inertia = airframe.inertia;
        let bench = bench.then(|| {
            let b = &airframe.bench;
            let c = b.cg_offset;
            // Parallel-axis theorem: inertia about the pivot.
            let ip = Matrix3::from_diagonal(&inertia)
                + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * airframe.mass;
            BenchModel {
                cg: c,
                inertia_inv: ip
                    .try_inverse()
                    .expect("pivot inertia is positive definite"),
                inertia: ip,
                viscous: b.viscous,
                coulomb: b.coulomb,
                smoothing: b.coulomb_smoothing,
            }
        });
        Model {
            mass: airframe.mass,
            inv_mass: 1.0 / airframe.mass,
            gravity: airframe.gravity,
            inertia,
            inertia_inv: inertia.map(|x| 1.0 / x),
            drag: airframe.drag_area * (0.5 * airframe.air_density),
            mixer: mixer::effectiveness(airframe).into(),
            rotor_momentum: Vector4::from_fn(|i, _| {
                -airframe.motors[i].spin.reaction_sign() * airframe.rotor.inertia
            }),
            tau_inv: 1.0 / airframe.motor.tau,
            bench,
        }
    }

    /// Whether the body is held by the bench.
    pub fn on_bench(&self) -> bool {
        self.bench.is_some()
    }

    /// The derivative on the bench (`Some`) or in free flight; inlined where `bench` is a
    /// constant, so each RK4 path is straight code.
    #[inline(always)]
    fn derivative(
        &self,
        bench: Option<&BenchModel>,
        s: &State,
        u: &Inputs,
        h_cmd: f64,
    ) -> Derivative {
        match bench {
            None => self.free_derivative(s, u, h_cmd),
            Some(b) => self.bench_derivative(b, s, u, h_cmd),
        }
    }

    fn bench_derivative(&self, b: &BenchModel, s: &State, u: &Inputs, h_cmd: f64) -> Derivative {
        let FreeLoads { r, w, h, f } = self.free_loads(s, u);
        let r = Matrix3::from_fn(|i, j| r[i][j]);
        let force = Vector3::from(f);
        let rotor_torque = Vector3::new(w[1], w[2], w[3] + (h - h_cmd) * self.tau_inv);
        Derivative {
            position: Vector3::zeros(),
            velocity: Vector3::zeros(),
            attitude: s.attitude * Quaternion::from_imag(s.rates) * 0.5,
            rates: self.bench_rates(b, s, u, &r, force, rotor_torque),
        }
    }

    /// Rotation body→NED of the (unit) attitude, the rotors' eq. (14) loads `[U1, τx, τy, τz]`,
    /// their momentum `h` along body z, and the body force without gravity (drag − U1 e_z), FRD,
    /// N: what the derivative and the accelerometer share, in scalars (the hot path).
    #[inline(always)]
    fn free_loads(&self, s: &State, u: &Inputs) -> FreeLoads {
        let q = &s.attitude;
        let (qw, qx, qy, qz) = (q.w, q.i, q.j, q.k);
        let (xx, yy, zz) = (qx * qx, qy * qy, qz * qz);
        let (xy, xz, yz) = (qx * qy, qx * qz, qy * qz);
        let (wx, wy, wz) = (qw * qx, qw * qy, qw * qz);
        let r = [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
        ];
        let mut w = [0.0f64; 4];
        let mut h = 0.0;
        for (i, column) in self.mixer.iter().enumerate() {
            let o = s.omega[i];
            let sq = o * o * u.motor_scale[i];
            for (acc, m) in w.iter_mut().zip(column) {
                *acc += m * sq; // eq. (14)
            }
            h += self.rotor_momentum[i] * o;
        }
        // Drag on the airspeed, body axes.
        let a = s.velocity - u.wind;
        let air = [
            r[0][0] * a.x + r[1][0] * a.y + r[2][0] * a.z,
            r[0][1] * a.x + r[1][1] * a.y + r[2][1] * a.z,
            r[0][2] * a.x + r[1][2] * a.y + r[2][2] * a.z,
        ];
        let f = [
            -self.drag.x * air[0].abs() * air[0],
            -self.drag.y * air[1].abs() * air[1],
            -self.drag.z * air[2].abs() * air[2] - w[0],
        ];
        FreeLoads { r, w, h, f }
    }

    /// Free flight, written out in scalars: the plant's hot path (four calls per RK4 step).
    /// `h_cmd`: the rotor momentum at the commanded speeds, so that the spin-up reaction is
    /// `−ḣ = (h − h_cmd)/τ_m` (eq. 21) without a per-rotor derivative.
    #[inline(always)]
    fn free_derivative(&self, s: &State, u: &Inputs, h_cmd: f64) -> Derivative {
        let FreeLoads { r, w, h, f } = self.free_loads(s, u);
        let spin_up = (h - h_cmd) * self.tau_inv;
        let (qw, qx, qy, qz) = (s.attitude.w, s.attitude.i, s.attitude.j, s.attitude.k);
        let inv_m = self.inv_mass;
        // eq. (8), (11): gravity plus the body force turned into NED, plus external force.
        let velocity = Vector3::new(
            (r[0][0] * f[0] + r[0][1] * f[1] + r[0][2] * f[2] + u.force.x) * inv_m,
            (r[1][0] * f[0] + r[1][1] * f[1] + r[1][2] * f[2] + u.force.y) * inv_m,
            (r[2][0] * f[0] + r[2][1] * f[1] + r[2][2] * f[2] + u.force.z) * inv_m + self.gravity,
        );
        // eq. (15): I ω̇ = τ − ω × (I ω + h e_z).
        let (p, qq, rr) = (s.rates.x, s.rates.y, s.rates.z);
        let (lx, ly, lz) = (
            self.inertia.x * p,
            self.inertia.y * qq,
            self.inertia.z * rr + h,
        );
        let rates = Vector3::new(
            (w[1] + u.torque.x - (qq * lz - rr * ly)) * self.inertia_inv.x,
            (w[2] + u.torque.y - (rr * lx - p * lz)) * self.inertia_inv.y,
            (w[3] + spin_up + u.torque.z - (p * ly - qq * lx)) * self.inertia_inv.z,
        );
        // q̇ = ½ q ⊗ (0, ω)
        let attitude = Quaternion::new(
            -0.5 * (qx * p + qy * qq + qz * rr),
            0.5 * (qw * p + qy * rr - qz * qq),
            0.5 * (qw * qq + qz * p - qx * rr),
            0.5 * (qw * rr + qx * qq - qy * p),
        );
        Derivative {
            position: s.velocity,
            velocity,
            attitude,
            rates,
        }
    }

    fn bench_rates(
        &self,
        b: &BenchModel,
        s: &State,
        u: &Inputs,
        r: &Matrix3<f64>,
        force: Vector3<f64>,
        rotor_torque: Vector3<f64>,
    ) -> Vector3<f64> {
        let w = s.rates;
        let gravity_body = r.transpose() * Vector3::new(0.0, 0.0, self.mass * self.gravity);
        let friction = -b.viscous.component_mul(&w)
            - b.coulomb
                .component_mul(&w.map(|x| (x / b.smoothing).tanh()));
        // Loads act at the CoG, offset from the pivot: add their moment about the pivot.
        let torque = rotor_torque
            + u.torque
            + b.cg
                .cross(&(force + gravity_body + r.transpose() * u.force))
            + friction;
        let h = Vector3::new(0.0, 0.0, self.rotor_momentum.dot(&s.omega));
        let momentum = b.inertia * w + h;
        b.inertia_inv * (torque - w.cross(&momentum))
    }

    /// A step of `h` seconds for [`Model::rk4`].
    pub fn step_of(&self, h: f64) -> Step {
        let decay_half = (-0.5 * h * self.tau_inv).exp();
        Step {
            h,
            decay_half,
            decay: decay_half * decay_half,
        }
    }

    /// One RK4 step of `s` in place, the rotor speeds solved exactly (eq. 21); the attitude is
    /// renormalised afterwards.
    pub fn rk4(&self, s: &mut State, u: &Inputs, step: &Step) {
        // One branch per step, not per stage.
        match &self.bench {
            None => self.rk4_with(None, s, u, step),
            Some(b) => self.rk4_with(Some(b), s, u, step),
        }
    }

    /// Classical RK4 on the rigid body, the rotors on their exact lag curve from `s.omega`
    /// toward the command.
    #[inline(always)]
    fn rk4_with(&self, bench: Option<&BenchModel>, s: &mut State, u: &Inputs, step: &Step) {
        let h = step.h;
        let h_cmd = self.rotor_momentum.dot(&u.omega_cmd);
        let error = s.omega - u.omega_cmd;
        let omega_mid = u.omega_cmd + error * step.decay_half;
        let omega_end = u.omega_cmd + error * step.decay;
        let k1 = self.derivative(bench, s, u, h_cmd);
        let k2 = self.derivative(bench, &s.advanced(&k1, h / 2.0, omega_mid), u, h_cmd);
        let k3 = self.derivative(bench, &s.advanced(&k2, h / 2.0, omega_mid), u, h_cmd);
        let k4 = self.derivative(bench, &s.advanced(&k3, h, omega_end), u, h_cmd);
        let sixth = h * (1.0 / 6.0);
        s.position += (k1.position + 2.0 * (k2.position + k3.position) + k4.position) * sixth;
        s.velocity += (k1.velocity + 2.0 * (k2.velocity + k3.velocity) + k4.velocity) * sixth;
        s.attitude += (k1.attitude + (k2.attitude + k3.attitude) * 2.0 + k4.attitude) * sixth;
        s.rates += (k1.rates + 2.0 * (k2.rates + k3.rates) + k4.rates) * sixth;
        s.omega = omega_end;
        s.attitude = s.attitude.normalize();
    }

    /// What an accelerometer at the CoG feels, body FRD, m/s²: all non-gravitational force per
    /// unit mass. `on_ground`: the ground carries whatever the rotors do not.
    pub fn specific_force(&self, s: &State, u: &Inputs, on_ground: bool) -> Vector3<f64> {
        let gravity_body = || {
            let r = UnitQuaternion::new_unchecked(s.attitude).to_rotation_matrix();
            r.transpose() * Vector3::new(0.0, 0.0, self.gravity)
        };
        match &self.bench {
            None if on_ground => -gravity_body(),
            None => {
                let FreeLoads { r, f, .. } = self.free_loads(s, u);
                let e = u.force;
                Vector3::new(
                    f[0] + r[0][0] * e.x + r[1][0] * e.y + r[2][0] * e.z,
                    f[1] + r[0][1] * e.x + r[1][1] * e.y + r[2][1] * e.z,
                    f[2] + r[0][2] * e.x + r[1][2] * e.y + r[2][2] * e.z,
                ) * self.inv_mass
            }
            Some(b) => {
                let w = s.rates;
                let h_cmd = self.rotor_momentum.dot(&u.omega_cmd);
                let w_dot = self.bench_derivative(b, s, u, h_cmd).rates;
                // A point fixed in the body at c from a fixed pivot: a = ω̇ × c + ω × (ω × c).
                let accel = w_dot.cross(&b.cg) + w.cross(&w.cross(&b.cg));
                accel - gravity_body()
            }
        }
    }

    /// Total angular momentum of body and rotors in the world frame, about the CoG (free
    /// flight), kg m²/s. Conserved when no external torque acts.
    pub fn angular_momentum_world(&self, s: &State) -> Vector3<f64> {
        let h = Vector3::new(0.0, 0.0, self.rotor_momentum.dot(&s.omega));
        s.unit_attitude() * (self.inertia.component_mul(&s.rates) + h)
    }
}
