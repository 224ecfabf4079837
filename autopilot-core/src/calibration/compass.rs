//! Compass calibration as ArduPilot's CompassCalibrator does it, and the correction it finds.
//!
//! Samples of the raw field (mGauss, body FRD) are taken while the vehicle is turned; one closer
//! to a sample already taken than the circle-packing distance of ArduPilot's `accept_sample`
//! (at the current radius estimate) is refused, so only new orientations count. With
//! [`NUM_SAMPLES`] taken, a Levenberg-Marquardt sphere fit (radius and offsets, from the mean of
//! the samples) runs; the buffer is thinned of samples now too close at the fitted radius and
//! filled again; then the sphere fit again and a Levenberg-Marquardt ellipsoid fit (offsets,
//! diagonal, off-diagonal at the sphere's radius), one iteration per [`Calibrator::update`] as
//! ArduPilot's calibration thread runs them. The result is judged as ArduPilot's
//! `fit_acceptable`: radius 150-950 mGauss, every offset below COMPASS_OFFS_MAX, diagonals
//! 0.2-5, off-diagonals below 1 and the RMS residual (the fitness) within COMPASS_CAL_FIT. The
//! correction is ArduPilot's: field = M(dia, odi) · (raw + ofs).
//!
//! Not done (ArduPilot does them with more sensors than a calibration needs): the orientation
//! check against the attitude (COMPASS_AUTO_ROT), the scale to the World Magnetic Model's
//! field strength (fix_radius, COMPASS_SCALE).

use crate::params::{Id, Params};
use crate::sensors::Micros;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Samples a fit is run on (ArduPilot's COMPASS_CAL_NUM_SAMPLES).
pub const NUM_SAMPLES: usize = 300;
/// Radius range of an acceptable fit, mGauss (Earth's field is 250-850 mGauss).
pub const FIELD_RADIUS: (f64, f64) = (150.0, 950.0);
/// A running calibration with no sample for this long fails (the compass stopped).
pub const SAMPLE_TIMEOUT_S: f64 = 1.0;
/// A running calibration that takes no new sample for this long fails: the vehicle is not
/// being turned (ArduPilot waits for a cancel; a GCS that shows only a percentage never says
/// why it stopped moving).
pub const STALL_TIMEOUT_S: f64 = 30.0;
/// The raw field of a calibration in milligauss, as ArduPilot's parameters are.
pub const MGAUSS_PER_GAUSS: f64 = 1000.0;
/// Sphere-fit iterations of step one; sphere then ellipsoid iterations of step two.
const STEP_ONE_FITS: u32 = 10;
const STEP_TWO_SPHERE_FITS: u32 = 15;
const STEP_TWO_FITS: u32 = 35;
const LMA_DAMPING: f64 = 10.0;
/// Initial radius estimate, mGauss: small, so the first samples are not refused as too close.
const INITIAL_RADIUS: f64 = 200.0;
/// Sections of the completion mask: an icosahedron's 20 faces, each cut in four.
pub const SECTIONS: usize = 80;

/// ArduPilot's soft-iron matrix: diagonal, and off-diagonal xy, xz, yz (symmetric).
fn soft_iron(diag: &Vector3<f64>, offdiag: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(
        diag.x, offdiag.x, offdiag.y, //
        offdiag.x, diag.y, offdiag.z, //
        offdiag.y, offdiag.z, diag.z,
    )
}

/// The correction the vehicle applies to every raw magnetometer sample (COMPASS_OFS_*,
/// COMPASS_DIA_*, COMPASS_ODI_*).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correction {
    /// Hard-iron offsets added to the raw field, mGauss.
    pub offsets: Vector3<f64>,
    /// Soft-iron matrix diagonal.
    pub diagonals: Vector3<f64>,
    /// Soft-iron matrix off-diagonal xy, xz, yz.
    pub offdiagonals: Vector3<f64>,
}

impl Default for Correction {
    fn default() -> Self {
        Correction {
            offsets: Vector3::zeros(),
            diagonals: Vector3::repeat(1.0),
            offdiagonals: Vector3::zeros(),
        }
    }
}

impl Correction {
    /// The correction the parameters hold.
    pub fn from_params(p: &Params) -> Correction {
        let v = |x, y, z| Vector3::new(p.get(x), p.get(y), p.get(z));
        Correction {
            offsets: v(Id::CompassOfsX, Id::CompassOfsY, Id::CompassOfsZ),
            diagonals: v(Id::CompassDiaX, Id::CompassDiaY, Id::CompassDiaZ),
            offdiagonals: v(Id::CompassOdiX, Id::CompassOdiY, Id::CompassOdiZ),
        }
    }

    /// The soft-iron matrix; all-zero diagonals are the identity, as ArduPilot reads a
    /// parameter file that never had them set.
    pub fn matrix(&self) -> Matrix3<f64> {
        let diag = if self.diagonals == Vector3::zeros() {
            Vector3::repeat(1.0)
        } else {
            self.diagonals
        };
        soft_iron(&diag, &self.offdiagonals)
    }

    /// The corrected field of a raw sample, both gauss: M · (raw + ofs).
    pub fn apply(&self, raw_gauss: Vector3<f64>) -> Vector3<f64> {
        self.matrix() * (raw_gauss + self.offsets / MGAUSS_PER_GAUSS)
    }
}

/// The parameters of a fit: the sphere's radius (mGauss) and the correction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// Radius of the corrected field, mGauss.
    pub radius: f64,
    /// Offsets, mGauss.
    pub offsets: Vector3<f64>,
    /// Soft-iron diagonal.
    pub diagonals: Vector3<f64>,
    /// Soft-iron off-diagonal xy, xz, yz.
    pub offdiagonals: Vector3<f64>,
}

impl Default for Fit {
    fn default() -> Self {
        Fit {
            radius: INITIAL_RADIUS,
            offsets: Vector3::zeros(),
            diagonals: Vector3::repeat(1.0),
            offdiagonals: Vector3::zeros(),
        }
    }
}

impl Fit {
    /// The correction this fit gives.
    pub fn correction(&self) -> Correction {
        Correction {
            offsets: self.offsets,
            diagonals: self.diagonals,
            offdiagonals: self.offdiagonals,
        }
    }

    fn matrix(&self) -> Matrix3<f64> {
        soft_iron(&self.diagonals, &self.offdiagonals)
    }

    fn residual(&self, s: &Vector3<f64>) -> f64 {
        self.radius - (self.matrix() * (s + self.offsets)).norm()
    }

    /// Mean squared residual over `samples`, mGauss² (1e30 for none, as ArduPilot).
    pub fn mean_squared(&self, samples: &[Vector3<f64>]) -> f64 {
        if samples.is_empty() {
            return 1e30;
        }
        samples
            .iter()
            .map(|s| self.residual(s).powi(2))
            .sum::<f64>()
            / samples.len() as f64
    }

    fn sphere_params(&self) -> SVector<f64, 4> {
        SVector::<f64, 4>::new(self.radius, self.offsets.x, self.offsets.y, self.offsets.z)
    }

    fn with_sphere(&self, p: SVector<f64, 4>) -> Fit {
        Fit {
            radius: p[0],
            offsets: Vector3::new(p[1], p[2], p[3]),
            ..*self
        }
    }

    fn ellipsoid_params(&self) -> SVector<f64, 9> {
        let (o, d, f) = (self.offsets, self.diagonals, self.offdiagonals);
        SVector::<f64, 9>::from_column_slice(&[o.x, o.y, o.z, d.x, d.y, d.z, f.x, f.y, f.z])
    }

    fn with_ellipsoid(&self, p: SVector<f64, 9>) -> Fit {
        Fit {
            offsets: Vector3::new(p[0], p[1], p[2]),
            diagonals: Vector3::new(p[3], p[4], p[5]),
            offdiagonals: Vector3::new(p[6], p[7], p[8]),
            ..*self
        }
    }

    /// The corrected sample, its length and the residual's gradient with respect to the
    /// offsets: −M·a/|a| with a = M·(s + ofs) (M is symmetric).
    fn offset_gradient(&self, s: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>, f64) {
        let m = self.matrix();
        let v = s + self.offsets;
        let a = m * v;
        let len = a.norm().max(1e-9);
        (v, a, len)
    }

    fn sphere_jacobian(&self, s: &Vector3<f64>) -> SVector<f64, 4> {
        let (_, a, len) = self.offset_gradient(s);
        let g = -(self.matrix() * a) / len;
        SVector::<f64, 4>::new(1.0, g.x, g.y, g.z)
    }

    fn ellipsoid_jacobian(&self, s: &Vector3<f64>) -> SVector<f64, 9> {
        let (v, a, len) = self.offset_gradient(s);
        let g = -(self.matrix() * a) / len;
        SVector::<f64, 9>::from_column_slice(&[
            g.x,
            g.y,
            g.z,
            -v.x * a.x / len,
            -v.y * a.y / len,
            -v.z * a.z / len,
            -(v.y * a.x + v.x * a.y) / len,
            -(v.z * a.x + v.x * a.z) / len,
            -(v.z * a.y + v.y * a.z) / len,
        ])
    }
}

/// One Levenberg-Marquardt iteration as ArduPilot's run_sphere_fit / run_ellipsoid_fit: the
/// Gauss-Newton normal equations damped by λ and by λ/10; the better of the two is kept if it
/// lowers the mean squared residual, and λ follows. True when the fit improved.
fn lm_step<const N: usize>(
    samples: &[Vector3<f64>],
    fit: &mut Fit,
    fitness: &mut f64,
    lambda: &mut f64,
    jacobian: fn(&Fit, &Vector3<f64>) -> SVector<f64, N>,
    get: fn(&Fit) -> SVector<f64, N>,
    set: fn(&Fit, SVector<f64, N>) -> Fit,
) -> bool {
    let mut jtj = SMatrix::<f64, N, N>::zeros();
    let mut jtf = SVector::<f64, N>::zeros();
    for s in samples {
        let j = jacobian(fit, s);
        jtj += j * j.transpose();
        jtf += j * fit.residual(s);
    }
    let p = get(fit);
    let solve = |l: f64| -> Option<(Fit, f64)> {
        let inv = (jtj + SMatrix::<f64, N, N>::identity() * l).try_inverse()?;
        let candidate = set(fit, p - inv * jtf);
        Some((candidate, candidate.mean_squared(samples)))
    };
    let (Some((f1, fit1)), Some((f2, fit2))) = (solve(*lambda), solve(*lambda / LMA_DAMPING))
    else {
        return false;
    };
    let best = if fit1 > *fitness && fit2 > *fitness {
        *lambda *= LMA_DAMPING;
        None
    } else if fit2 < *fitness && fit2 < fit1 {
        *lambda /= LMA_DAMPING;
        Some((f2, fit2))
    } else if fit1 < *fitness {
        Some((f1, fit1))
    } else {
        None
    };
    match best {
        Some((f, value)) if value.is_finite() && value < *fitness => {
            *fit = f;
            *fitness = value;
            true
        }
        _ => false,
    }
}

/// Where a calibration is, with MAG_CAL_STATUS's numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Not started (or cancelled, or accepted).
    NotStarted = 0,
    /// Started, waiting for its delay.
    WaitingToStart = 1,
    /// Taking the first samples (sphere fit at the end).
    RunningStepOne = 2,
    /// Taking samples again after thinning (ellipsoid fit at the end).
    RunningStepTwo = 3,
    /// A fit was found.
    Success = 4,
    /// Failed: diverged, stalled, or the compass stopped.
    Failed = 5,
    /// Failed the orientation check (not built: never set).
    BadOrientation = 6,
    /// The fitted radius is outside [`FIELD_RADIUS`].
    BadRadius = 7,
    /// An offset reached COMPASS_OFFS_MAX.
    FailedOffsets = 8,
    /// A diagonal outside 0.2-5 or an off-diagonal beyond ±1.
    FailedDiagScaling = 9,
    /// The fitness (RMS residual) above COMPASS_CAL_FIT.
    ResidualsHigh = 10,
}

impl Status {
    /// Taking samples or fitting.
    pub fn is_running(self) -> bool {
        matches!(self, Status::RunningStepOne | Status::RunningStepTwo)
    }

    /// Started and not finished (ArduPilot's is_calibrating).
    pub fn is_calibrating(self) -> bool {
        self == Status::WaitingToStart || self.is_running()
    }

    /// Finished with a report (success or a failure).
    pub fn has_report(self) -> bool {
        self as u8 >= Status::Success as u8
    }
}

/// How a calibration was asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Start again after a failed fit (MAV_CMD_DO_START_MAG_CAL param2).
    pub retry: bool,
    /// Wait this long before sampling, s (param4).
    pub delay_s: f64,
    /// Largest offset accepted, mGauss (COMPASS_OFFS_MAX).
    pub offset_max: f64,
    /// Largest fitness accepted, mGauss (COMPASS_CAL_FIT).
    pub tolerance: f64,
}

impl Settings {
    /// The settings of a calibration started with `retry` and `delay_s`, limits from `p`.
    pub fn new(p: &Params, retry: bool, delay_s: f64) -> Settings {
        Settings {
            retry,
            delay_s,
            offset_max: p.get(Id::CompassOffsMax),
            tolerance: p.get(Id::CompassCalFit),
        }
    }
}

/// ArduPilot's sample spacing: for a polyhedron of [`NUM_SAMPLES`] vertices with triangular
/// faces, the angle between neighbours (the chord is 2·r·sin(θ/2) at radius r).
fn sample_angle() -> f64 {
    let faces = (2 * NUM_SAMPLES - 4) as f64;
    let a = 4.0 * std::f64::consts::PI / (3.0 * faces) + std::f64::consts::PI / 3.0;
    0.5 * (a.cos() / (1.0 - a.cos())).acos()
}

/// The 80 triangles of the completion mask, each (a, b, c) counter-clockwise seen from outside.
fn geodesic_grid() -> Vec<[Vector3<f64>; 3]> {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v = Vec::with_capacity(12);
    for (a, b) in [(1.0, phi), (-1.0, phi), (1.0, -phi), (-1.0, -phi)] {
        v.push(Vector3::new(0.0, a, b));
        v.push(Vector3::new(a, b, 0.0));
        v.push(Vector3::new(b, 0.0, a));
    }
    let edge = |p: &Vector3<f64>, q: &Vector3<f64>| ((p - q).norm() - 2.0).abs() < 1e-9;
    let mut grid = Vec::with_capacity(SECTIONS);
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            for k in j + 1..v.len() {
                if !(edge(&v[i], &v[j]) && edge(&v[j], &v[k]) && edge(&v[i], &v[k])) {
                    continue;
                }
                let (a, mut b, mut c) = (v[i].normalize(), v[j].normalize(), v[k].normalize());
                if a.cross(&b).dot(&c) < 0.0 {
                    std::mem::swap(&mut b, &mut c);
                }
                let (ab, bc, ca) = (
                    (a + b).normalize(),
                    (b + c).normalize(),
                    (c + a).normalize(),
                );
                grid.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            }
        }
    }
    grid
}

/// The section of the grid a direction points through.
fn section(grid: &[[Vector3<f64>; 3]], d: &Vector3<f64>) -> Option<usize> {
    grid.iter().position(|[a, b, c]| {
        a.cross(b).dot(d) >= 0.0 && b.cross(c).dot(d) >= 0.0 && c.cross(a).dot(d) >= 0.0
    })
}

/// A fit's verdict and, for a failure, ArduPilot's words.
fn judge(fit: &Fit, fitness: f64, s: &Settings) -> Result<(), (Status, String)> {
    let rms = fitness.sqrt();
    let (o, d, f) = (fit.offsets, fit.diagonals, fit.offdiagonals);
    if !rms.is_finite() {
        return Err((Status::ResidualsHigh, "Mag(0) bad fit: fitness nan".into()));
    }
    if !(fit.radius > FIELD_RADIUS.0 && fit.radius < FIELD_RADIUS.1) {
        let text = format!(
            "Mag(0) bad fit: radius {:.0} [{:.0},{:.0}]",
            fit.radius, FIELD_RADIUS.0, FIELD_RADIUS.1
        );
        return Err((Status::BadRadius, text));
    }
    if o.iter().any(|x| x.abs() >= s.offset_max) {
        let text = format!(
            "Mag(0) bad fit: ofs ({:.0},{:.0},{:.0})>={:.0}",
            o.x, o.y, o.z, s.offset_max
        );
        return Err((Status::FailedOffsets, text));
    }
    if d.iter().any(|x| !(*x > 0.2 && *x < 5.0)) || f.iter().any(|x| x.abs() >= 1.0) {
        let text = format!(
            "Mag(0) bad fit: diag ({:.2},{:.2},{:.2}) offdiag ({:.2},{:.2},{:.2})",
            d.x, d.y, d.z, f.x, f.y, f.z
        );
        return Err((Status::FailedDiagScaling, text));
    }
    if rms > s.tolerance {
        let text = format!(
            "Mag(0) bad fit: fitness {rms:.1} tolerance {:.0}",
            s.tolerance
        );
        return Err((Status::ResidualsHigh, text));
    }
    Ok(())
}

/// One compass's calibration: the sample buffer, the fit and the state machine.
#[derive(Debug, Clone)]
pub struct Calibrator {
    status: Status,
    settings: Settings,
    attempt: u8,
    started: Micros,
    /// When the last sample came (the start counts as one).
    last_sample: Micros,
    last_accepted: Micros,
    samples: Vec<Vector3<f64>>,
    thinned: usize,
    fit: Fit,
    /// Mean squared residual, mGauss² (the report's fitness is its root).
    fitness: f64,
    initial_fitness: f64,
    sphere_lambda: f64,
    ellipsoid_lambda: f64,
    fit_step: u32,
    mask: [u8; 10],
    /// The thinning shuffle's state (seeded: the core draws no unseeded number).
    rng: u64,
    grid: Vec<[Vector3<f64>; 3]>,
    min_angle: f64,
}

impl Default for Calibrator {
    fn default() -> Self {
        Calibrator {
            status: Status::NotStarted,
            settings: Settings {
                retry: false,
                delay_s: 0.0,
                offset_max: 1800.0,
                tolerance: 16.0,
            },
            attempt: 0,
            started: Micros(0),
            last_sample: Micros(0),
            last_accepted: Micros(0),
            samples: Vec::new(),
            thinned: 0,
            fit: Fit::default(),
            fitness: 1e30,
            initial_fitness: 1e30,
            sphere_lambda: 1.0,
            ellipsoid_lambda: 1.0,
            fit_step: 0,
            mask: [0; 10],
            rng: 0x9E37_79B9_7F4A_7C15,
            grid: geodesic_grid(),
            min_angle: sample_angle(),
        }
    }
}

impl Calibrator {
    /// Where it is.
    pub fn status(&self) -> Status {
        self.status
    }

    /// Attempt number (retries count up from 1).
    pub fn attempt(&self) -> u8 {
        self.attempt
    }

    /// The fit so far (the result once [`Status::Success`]).
    pub fn fit(&self) -> &Fit {
        &self.fit
    }

    /// Fitness: the RMS residual of the fit, mGauss.
    pub fn fitness(&self) -> f64 {
        self.fitness.sqrt()
    }

    /// Samples held.
    pub fn samples(&self) -> usize {
        self.samples.len()
    }

    /// Sections of the sphere the samples cover (MAG_CAL_PROGRESS.completion_mask).
    pub fn completion_mask(&self) -> [u8; 10] {
        self.mask
    }

    /// Completion as ArduPilot shows it, %: step one a third, never 100 before success.
    pub fn completion_pct(&self) -> f64 {
        let n = self.samples.len() as f64;
        match self.status {
            Status::RunningStepOne => 33.3 * n / NUM_SAMPLES as f64,
            Status::RunningStepTwo => {
                // The refill of what thinning dropped is the other two thirds (ArduPilot's
                // formula goes negative when thinning drops more than half).
                let t = self.thinned.max(1) as f64;
                let refilled = n - (NUM_SAMPLES - self.thinned) as f64;
                33.3 + 65.7 * (refilled / t).clamp(0.0, 1.0)
            }
            Status::Success => 100.0,
            _ => 0.0,
        }
    }

    /// Start (again) at `now`; a calibration already running goes on as it is.
    pub fn start(&mut self, now: Micros, settings: Settings) {
        if self.status.is_running() {
            return;
        }
        self.settings = settings;
        self.attempt = 1;
        self.started = now;
        self.last_sample = now;
        self.reset();
        self.status = Status::WaitingToStart;
        self.begin(now);
    }

    /// Stop: back to [`Status::NotStarted`], the samples and fit dropped.
    pub fn stop(&mut self) {
        self.reset();
        self.status = Status::NotStarted;
    }

    fn reset(&mut self) {
        self.samples.clear();
        self.thinned = 0;
        self.fit = Fit::default();
        self.mask = [0; 10];
        self.initialize_fit();
    }

    fn initialize_fit(&mut self) {
        self.fitness = self.fit.mean_squared(&self.samples);
        self.initial_fitness = self.fitness;
        self.sphere_lambda = 1.0;
        self.ellipsoid_lambda = 1.0;
        self.fit_step = 0;
    }

    /// Waiting to start: running once the delay (first attempt only) is over.
    fn begin(&mut self, now: Micros) {
        if self.status != Status::WaitingToStart {
            return;
        }
        if self.attempt == 1 && now.secs_since(self.started) < self.settings.delay_s {
            return;
        }
        self.initialize_fit();
        self.last_accepted = now;
        self.status = Status::RunningStepOne;
    }

    /// A raw field sample (body FRD, mGauss) at `now`: kept if it is far enough from every
    /// sample held.
    pub fn sample(&mut self, now: Micros, field: Vector3<f64>) {
        if !self.status.is_calibrating() || !field.iter().all(|x| x.is_finite()) {
            return;
        }
        self.last_sample = now;
        self.begin(now);
        if self.status.is_running()
            && self.samples.len() < NUM_SAMPLES
            && self.accepts(&field, None)
        {
            self.mark(&field);
            self.samples.push(field);
            self.last_accepted = now;
        }
    }

    fn accepts(&self, s: &Vector3<f64>, skip: Option<usize>) -> bool {
        let min_distance = self.fit.radius * 2.0 * (self.min_angle / 2.0).sin();
        self.samples
            .iter()
            .enumerate()
            .all(|(i, o)| Some(i) == skip || (s - o).norm() >= min_distance)
    }

    fn mark(&mut self, s: &Vector3<f64>) {
        let corrected = self.fit.matrix() * (s + self.fit.offsets);
        if let Some(k) = section(&self.grid, &corrected) {
            self.mask[k / 8] |= 1 << (k % 8);
        }
    }

    fn remark(&mut self) {
        self.mask = [0; 10];
        for i in 0..self.samples.len() {
            let s = self.samples[i];
            self.mark(&s);
        }
    }

    fn next_random(&mut self) -> u64 {
        // xorshift64*
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Drop the samples that are too close at the fitted radius (shuffled first, so
    /// neighbours are not dropped in a run).
    fn thin(&mut self) {
        for i in (1..self.samples.len()).rev() {
            let j = (self.next_random() % (i as u64 + 1)) as usize;
            self.samples.swap(i, j);
        }
        self.thinned = 0;
        let mut i = 0;
        while i < self.samples.len() {
            if self.accepts(&self.samples[i].clone(), Some(i)) {
                i += 1;
            } else {
                self.samples.swap_remove(i);
                self.thinned += 1;
            }
        }
        self.remark();
    }

    fn fail(&mut self, now: Micros, status: Status, retry: bool) {
        if retry && self.settings.retry {
            self.attempt = self.attempt.saturating_add(1);
            self.reset();
            self.status = Status::WaitingToStart;
            self.begin(now);
        } else {
            self.samples.clear();
            self.status = status;
        }
    }

    /// Judge timeouts and run one fit iteration once the buffer is full. Returns a text to
    /// announce when the calibration failed (a retry may have started it again).
    pub fn update(&mut self, now: Micros) -> Option<String> {
        self.begin(now);
        if !self.status.is_running() {
            return None;
        }
        if now.secs_since(self.last_sample) > SAMPLE_TIMEOUT_S {
            self.fail(now, Status::Failed, false);
            return Some("Mag(0) cal failed: no compass samples".into());
        }
        if self.samples.len() < NUM_SAMPLES {
            if now.secs_since(self.last_accepted) > STALL_TIMEOUT_S {
                let text = format!(
                    "Mag(0) bad fit: {}/{} samples, vehicle not turned for {:.0} s",
                    self.samples.len(),
                    NUM_SAMPLES,
                    STALL_TIMEOUT_S
                );
                self.fail(now, Status::Failed, false);
                return Some(text);
            }
            return None;
        }
        if self.fit_step == 0 && self.status == Status::RunningStepTwo {
            // The buffer filled again: judge the fit on every sample it now holds.
            self.fitness = self.fit.mean_squared(&self.samples);
            self.initial_fitness = self.fitness;
        }
        match self.status {
            Status::RunningStepOne if self.fit_step >= STEP_ONE_FITS => {
                if self.fitness == self.initial_fitness || !self.fitness.is_finite() {
                    self.fail(now, Status::Failed, true);
                    return Some("Mag(0) bad fit: sphere fit diverged".into());
                }
                self.thin();
                self.initialize_fit();
                self.status = Status::RunningStepTwo;
                // Refilling starts now: the stall clock too.
                self.last_accepted = now;
            }
            Status::RunningStepOne => {
                if self.fit_step == 0 {
                    let n = self.samples.len() as f64;
                    self.fit.offsets = -self.samples.iter().sum::<Vector3<f64>>() / n;
                }
                self.sphere_fit();
                self.fit_step += 1;
            }
            Status::RunningStepTwo if self.fit_step >= STEP_TWO_FITS => {
                match judge(&self.fit, self.fitness, &self.settings) {
                    Ok(()) => {
                        self.samples.clear();
                        self.status = Status::Success;
                    }
                    Err((status, text)) => {
                        self.fail(now, status, true);
                        return Some(text);
                    }
                }
            }
            Status::RunningStepTwo if self.fit_step < STEP_TWO_SPHERE_FITS => {
                self.sphere_fit();
                self.fit_step += 1;
            }
            Status::RunningStepTwo => {
                self.ellipsoid_fit();
                self.fit_step += 1;
            }
            _ => {}
        }
        None
    }

    fn sphere_fit(&mut self) {
        if lm_step(
            &self.samples,
            &mut self.fit,
            &mut self.fitness,
            &mut self.sphere_lambda,
            Fit::sphere_jacobian,
            Fit::sphere_params,
            Fit::with_sphere,
        ) {
            self.remark();
        }
    }

    fn ellipsoid_fit(&mut self) {
        if lm_step(
            &self.samples,
            &mut self.fit,
            &mut self.fitness,
            &mut self.ellipsoid_lambda,
            Fit::ellipsoid_jacobian,
            Fit::ellipsoid_params,
            Fit::with_ellipsoid,
        ) {
            self.remark();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    /// The plant's model (ArduPilot SITL's): raw = M⁻¹ · field_body − ofs, plus noise.
    struct Sensor {
        field_ned: Vector3<f64>,
        ofs: Vector3<f64>,
        m_inv: Matrix3<f64>,
        noise: f64,
        rng: u64,
    }

    impl Sensor {
        fn new(ofs: Vector3<f64>, diag: Vector3<f64>, offdiag: Vector3<f64>, noise: f64) -> Self {
            Sensor {
                field_ned: Vector3::new(270.0, -10.0, 40.0),
                ofs,
                m_inv: soft_iron(&diag, &offdiag).try_inverse().unwrap(),
                noise,
                rng: 12345,
            }
        }

        fn uniform(&mut self) -> f64 {
            self.rng = self
                .rng
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (self.rng >> 11) as f64 / (1u64 << 53) as f64
        }

        fn read(&mut self, q: &UnitQuaternion<f64>) -> Vector3<f64> {
            let n = Vector3::new(self.uniform(), self.uniform(), self.uniform())
                .map(|u| (u - 0.5) * 2.0 * 3f64.sqrt() * self.noise);
            self.m_inv * (q.inverse() * self.field_ned) - self.ofs + n
        }
    }

    /// Tumbles the sensor (rates changing every 2 s about varying axes) at 100 Hz, stepping
    /// the calibrator each sample, until it finishes or `seconds` pass.
    fn tumble(cal: &mut Calibrator, sensor: &mut Sensor, seconds: f64) -> Micros {
        let mut q = UnitQuaternion::identity();
        let mut t = 0u64;
        let mut rate = Vector3::new(1.0, 0.3, 0.0);
        while (t as f64) * 1e-6 < seconds {
            if t.is_multiple_of(2_000_000) {
                let k = (t / 2_000_000) as f64;
                rate = Vector3::new((k * 1.7).sin(), (k * 2.3).cos(), (k * 0.9).sin()) * 1.5;
            }
            q *= UnitQuaternion::from_scaled_axis(rate * 0.01);
            let raw = sensor.read(&q);
            cal.sample(Micros(t), raw);
            cal.update(Micros(t));
            if cal.status().has_report() {
                break;
            }
            t += 10_000;
        }
        Micros(t)
    }

    fn started() -> Calibrator {
        let mut cal = Calibrator::default();
        cal.start(Micros(0), Settings::new(&Params::default(), false, 0.0));
        cal
    }

    #[test]
    fn the_fit_recovers_hard_and_soft_iron_from_rotated_noisy_samples() {
        let ofs = Vector3::new(180.0, -240.0, 120.0);
        let diag = Vector3::new(1.05, 0.95, 1.02);
        let offdiag = Vector3::new(0.03, -0.02, 0.04);
        let mut sensor = Sensor::new(ofs, diag, offdiag, 2.0);
        let mut cal = started();
        let end = tumble(&mut cal, &mut sensor, 600.0);
        assert_eq!(cal.status(), Status::Success, "after {end:?}");
        let fit = cal.fit();
        println!(
            "fit after {:.1} s: {fit:?}, fitness {:.2}",
            end.as_secs_f64(),
            cal.fitness()
        );
        for k in 0..3 {
            assert!(
                (fit.offsets[k] - ofs[k]).abs() < 0.02 * ofs[k].abs(),
                "offset {k}: {} vs {}",
                fit.offsets[k],
                ofs[k]
            );
        }
        // The matrix is found up to the scale of the radius: M_fit ∝ M.
        let scale = fit.diagonals.x / diag.x;
        for k in 0..3 {
            assert!(
                (fit.diagonals[k] / diag[k] / scale - 1.0).abs() < 0.02,
                "{fit:?}"
            );
            assert!(
                (fit.offdiagonals[k] / scale - offdiag[k]).abs() < 0.01,
                "{fit:?}"
            );
        }
        assert!(cal.fitness() < 4.0, "fitness {}", cal.fitness());
        assert!((cal.completion_pct() - 100.0).abs() < 1e-9);
        assert!(
            cal.completion_mask()
                .iter()
                .map(|b| b.count_ones())
                .sum::<u32>()
                > 60
        );
        // The correction brings every orientation's field back onto one sphere.
        let c = fit.correction();
        let mut lengths = Vec::new();
        for k in 0..50 {
            let q = UnitQuaternion::from_euler_angles(k as f64 * 0.7, k as f64 * 0.3, k as f64);
            lengths.push((c.apply(sensor.read(&q) / MGAUSS_PER_GAUSS) * 1000.0).norm());
        }
        let mean = lengths.iter().sum::<f64>() / 50.0;
        assert!(
            lengths.iter().all(|l| (l - mean).abs() < 10.0),
            "{lengths:?}"
        );
    }

    #[test]
    fn a_vehicle_not_turned_never_fits_and_fails_after_the_stall_time() {
        let mut sensor = Sensor::new(
            Vector3::new(100.0, 0.0, 0.0),
            Vector3::repeat(1.0),
            Vector3::zeros(),
            2.0,
        );
        let mut cal = started();
        let q = UnitQuaternion::identity();
        let mut t = 0;
        let mut text = None;
        while text.is_none() && t < 60_000_000 {
            let raw = sensor.read(&q);
            cal.sample(Micros(t), raw);
            text = cal.update(Micros(t));
            t += 10_000;
        }
        assert_eq!(cal.status(), Status::Failed);
        let text = text.unwrap();
        assert!(text.starts_with("Mag(0) bad fit: 1/300 samples"), "{text}");
        assert!((t as f64 * 1e-6 - STALL_TIMEOUT_S).abs() < 0.1, "{t}");
    }

    #[test]
    fn turning_about_one_axis_only_is_too_few_orientations() {
        // A circle of directions holds about 2π/θ ≈ 57 samples: never the 300 a fit needs.
        let mut sensor = Sensor::new(
            Vector3::new(100.0, 50.0, 0.0),
            Vector3::repeat(1.0),
            Vector3::zeros(),
            2.0,
        );
        let mut cal = started();
        let mut t = 0u64;
        let mut q = UnitQuaternion::identity();
        let mut text = None;
        while text.is_none() && t < 120_000_000 {
            q *= UnitQuaternion::from_scaled_axis(Vector3::z() * 0.01);
            cal.sample(Micros(t), sensor.read(&q));
            text = cal.update(Micros(t));
            t += 10_000;
        }
        assert_eq!(cal.status(), Status::Failed, "{text:?}");
        assert!(
            cal.samples() == 0
                && (40..100).any(|n| text.as_deref().unwrap().contains(&format!(" {n}/300"))),
            "{text:?}"
        );
    }

    #[test]
    fn a_fit_outside_the_limits_is_refused_with_its_reason() {
        let s = Settings::new(&Params::default(), false, 0.0);
        let good = Fit {
            radius: 270.0,
            ..Fit::default()
        };
        assert!(judge(&good, 4.0, &s).is_ok());
        let far = Fit {
            offsets: Vector3::new(1900.0, 0.0, 0.0),
            ..good
        };
        assert_eq!(judge(&far, 4.0, &s).unwrap_err().0, Status::FailedOffsets);
        let weak = Fit {
            radius: 100.0,
            ..good
        };
        let (status, text) = judge(&weak, 4.0, &s).unwrap_err();
        assert_eq!(
            (status, text.as_str()),
            (Status::BadRadius, "Mag(0) bad fit: radius 100 [150,950]")
        );
        let (status, text) = judge(&good, 20.0f64.powi(2), &s).unwrap_err();
        assert_eq!(status, Status::ResidualsHigh);
        assert_eq!(text, "Mag(0) bad fit: fitness 20.0 tolerance 16");
        let squashed = Fit {
            diagonals: Vector3::new(0.1, 1.0, 1.0),
            ..good
        };
        assert_eq!(
            judge(&squashed, 4.0, &s).unwrap_err().0,
            Status::FailedDiagScaling
        );
    }

    #[test]
    fn the_correction_is_ardupilots_and_zero_diagonals_are_the_identity() {
        let mut p = Params::default();
        assert_eq!(Correction::from_params(&p), Correction::default());
        let raw = Vector3::new(0.1, 0.2, -0.3);
        assert_eq!(Correction::default().apply(raw), raw);
        p.set("COMPASS_OFS_X", 100.0).unwrap();
        p.set("COMPASS_DIA_Y", 2.0).unwrap();
        p.set("COMPASS_ODI_X", 0.5).unwrap();
        let c = Correction::from_params(&p);
        let got = c.apply(raw);
        // M = [[1, .5, 0], [.5, 2, 0], [0, 0, 1]], raw + ofs = (0.2, 0.2, -0.3).
        assert!((got - Vector3::new(0.3, 0.5, -0.3)).norm() < 1e-12, "{got}");
        let zero = Correction {
            diagonals: Vector3::zeros(),
            ..Correction::default()
        };
        assert_eq!(zero.apply(raw), raw);
    }

    #[test]
    fn the_grid_has_eighty_sections_covering_the_sphere() {
        let grid = geodesic_grid();
        assert_eq!(grid.len(), SECTIONS);
        let mut seen = [false; SECTIONS];
        for i in 0..2000 {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 2000.0;
            let a = i as f64 * 2.399_963;
            let r = (1.0 - z * z).sqrt();
            let d = Vector3::new(r * a.cos(), r * a.sin(), z);
            seen[section(&grid, &d).expect("every direction has a section")] = true;
        }
        assert!(seen.iter().all(|&s| s));
    }
}
