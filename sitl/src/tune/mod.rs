//! `sitl tune` (paper §V): the modified PID's gains per axis by minimising the paper's cost
//! (eq. 24) on the in-process closed loop, under a robustness limit from the linearised loop.
//!
//! - [`cost`]: the evaluation run (a step and an external torque) and eq. (24) on it;
//! - [`margins`]: Ms, gain and phase margins and stability of the sampled linear loop;
//! - here: the search. Per axis the four gains `Kp, Ki, Kd, Kd2` are searched in log space
//!   relative to the start (so every gain keeps its sign and the simplex is scale-free) by
//!   argmin's Nelder-Mead, within an evaluation budget. The objective is eq. (24) plus a
//!   penalty `P (Ms − Ms_max)²` above the limit, and a large one for an unstable linear loop.
//!   The seed draws the initial simplex's edge lengths; nothing reads a clock.
//!
//! The command line around it is the binary's (`sitl tune`).

pub mod cost;
pub mod margins;

use std::cell::Cell;
use std::collections::BTreeMap;

use argmin::core::{
    CostFunction, Error, Executor, IterState, Problem, Solver, State, TerminationReason,
    TerminationStatus,
};
use argmin::solver::neldermead::NelderMead;
use autopilot_core::Params;
use autopilot_core::design::AxisGains;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::airframe::Airframe;
use crate::environment::WindConfig;
use crate::scenario::figures::{Axis, AxisMetric};
use crate::scenario::runner::{RunError, run_on};
use crate::scenario::schema::{Param, Scenario};
use crate::scenario::suite::parallel_map;
use crate::scenario::trajectory::Trajectory;
use margins::{LoopModel, Margins};

/// Penalty weight on the peak sensitivity above its limit.
const MS_PENALTY: f64 = 100.0;
/// Extra cost of gains whose linear loop is unstable.
const UNSTABLE: f64 = 1e4;
/// The default error weights R of eq. (24), roll, pitch, yaw (`docs/paper-tools.md`: with 1 the
/// energy term wins, above 30 yaw turns bang-bang).
pub const DEFAULT_R: [f64; 3] = [10.0, 10.0, 3.0];
/// The gains tuned per axis, by the suffix of their parameter name.
pub const GAINS: [&str; 4] = ["KP", "KI", "KD", "KD2"];

/// Why a tuning could not be done.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// A closed-loop run could not be set up (a refused parameter).
    #[error(transparent)]
    Run(#[from] RunError),
    /// The optimiser failed.
    #[error("the optimiser failed: {0}")]
    Optimiser(String),
}

/// What to tune and how.
#[derive(Debug, Clone)]
pub struct TuneOptions {
    /// The airframe flown (and linearised).
    pub airframe: Airframe,
    /// Autopilot parameters to start from (overrides of the defaults, in order), gains included.
    pub start: Vec<(String, f64)>,
    /// The axes to tune, in order.
    pub axes: Vec<Axis>,
    /// Error weight R of eq. (24) per axis (roll, pitch, yaw).
    pub r_weight: [f64; 3],
    /// Cost evaluations allowed per axis.
    pub max_evals: u64,
    /// Largest peak sensitivity Ms accepted.
    pub max_ms: f64,
    /// Seed of the initial simplex (and of the plant, though its sensors are ideal).
    pub seed: u64,
    /// The airframes and conditions the cost is taken over (empty: `airframe` alone, the
    /// nominal tuning); the objective is `statistic` of their costs.
    pub population: Vec<Member>,
    /// How the population's costs make one objective.
    pub statistic: Statistic,
}

/// One member of a tuning population: an airframe, a wind, parameter overrides (not gains:
/// the tuned gains are set after them) and the seed its evaluation runs fly with.
#[derive(Debug, Clone)]
pub struct Member {
    /// The plant's airframe.
    pub airframe: Airframe,
    /// The wind over the evaluation run.
    pub wind: WindConfig,
    /// Parameter overrides before the gains.
    pub params: Vec<(String, f64)>,
    /// The plant's seed (turbulence).
    pub seed: u64,
}

/// How the population's costs are made one number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Statistic {
    /// Their mean: the expectation of eq. (24) over the population.
    Mean,
    /// Their `q`-quantile (nearest rank), `q` in (0, 1]: the cost the worst `1 − q` exceed.
    Percentile(f64),
}

impl Statistic {
    /// The statistic of `costs` (non-empty).
    pub fn of(self, costs: &[f64]) -> f64 {
        match self {
            Statistic::Mean => costs.iter().sum::<f64>() / costs.len() as f64,
            Statistic::Percentile(q) => {
                let mut v = costs.to_vec();
                v.sort_by(f64::total_cmp);
                crate::sweep::summary::percentile(&v, q).unwrap_or(f64::NAN)
            }
        }
    }
}

/// Eq. (24) of `axis` with parameters `overrides` on every member of `population`, in
/// member order (run on up to `jobs` threads).
pub fn population_costs(
    population: &[Member],
    axis: Axis,
    r: f64,
    overrides: &[(String, f64)],
    jobs: usize,
) -> Result<Vec<f64>, RunError> {
    let base = cost::evaluation(axis);
    parallel_map(population, jobs, |m| {
        let mut scenario = base.clone();
        scenario.plant.wind = m.wind.clone();
        let params = m.params.iter().chain(overrides);
        scenario.params = Param::list(params.map(|(n, v)| (n.as_str(), *v)));
        let out = run_on(&scenario, &m.airframe, m.seed)?;
        Ok(cost::cost(&out.trajectory, axis, r))
    })
    .into_iter()
    .collect()
}

/// Threads for a population's runs: one per core.
fn jobs() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

/// Step-response figures of the feedback-only 10° step (see `docs/scenarios.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepFigures {
    /// 10-90 % rise time, s.
    pub rise_s: Option<f64>,
    /// Overshoot, % of the step.
    pub overshoot_pct: Option<f64>,
    /// 2 % settling time, s.
    pub settling_s: Option<f64>,
    /// Steady error, degrees.
    pub steady_error_deg: Option<f64>,
}

/// One axis' gains and how they do.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// The gains by parameter name.
    pub gains: BTreeMap<String, f64>,
    /// Eq. (24) on the evaluation run.
    pub cost: f64,
    /// Robustness of the linearised loop.
    pub margins: Margins,
    /// The feedback-only 10° step.
    pub step: StepFigures,
    /// That step's run, for the plot.
    #[serde(skip)]
    pub run: Trajectory,
}

/// The tuning of one axis.
#[derive(Debug, Clone, Serialize)]
pub struct AxisTuning {
    /// The axis.
    pub axis: Axis,
    /// At the start.
    pub before: Snapshot,
    /// After the search.
    pub after: Snapshot,
    /// Cost evaluations spent.
    pub evaluations: u64,
}

/// The result of a tuning.
#[derive(Debug, Clone, Serialize)]
pub struct Tuning {
    /// Per tuned axis.
    pub axes: Vec<AxisTuning>,
    /// The parameters to fly with: the start's overrides with the tuned gains in.
    #[serde(skip)]
    pub params: Vec<(String, f64)>,
}

/// The parameter-name prefix of an axis' attitude gains.
pub fn prefix(axis: Axis) -> &'static str {
    match axis {
        Axis::Roll => "ATC_RLL",
        Axis::Pitch => "ATC_PIT",
        Axis::Yaw => "ATC_YAW",
    }
}

/// The gain parameter names of `axis`, in [`GAINS`] order.
pub fn gain_names(axis: Axis) -> [String; 4] {
    GAINS.map(|g| format!("{}_{g}", prefix(axis)))
}

/// `start` with every gain of `axes` multiplied by `factor` (`docs/paper-tools.md`'s poor start is 0.3).
pub fn scaled_start(
    start: &[(String, f64)],
    axes: &[Axis],
    factor: f64,
) -> Result<Vec<(String, f64)>, RunError> {
    let params = params_of(start)?;
    let mut out = start.to_vec();
    for &axis in axes {
        for name in gain_names(axis) {
            let v = params.get_by_name(&name).unwrap_or(0.0) * factor;
            with(&mut out, &name, v);
        }
    }
    Ok(out)
}

/// The parameters `overrides` give on top of the defaults.
fn params_of(overrides: &[(String, f64)]) -> Result<Params, RunError> {
    let mut p = Params::default();
    for (name, value) in overrides {
        p.set(name, *value).map_err(|error| RunError::Setup {
            file: "the start parameters (--start, --scale)".into(),
            reason: error.to_string(),
        })?;
    }
    Ok(p)
}

/// `overrides` with `name` set to `value` (replacing an earlier entry).
fn with(overrides: &mut Vec<(String, f64)>, name: &str, value: f64) {
    match overrides.iter_mut().find(|(n, _)| n == name) {
        Some(entry) => entry.1 = value,
        None => overrides.push((name.to_owned(), value)),
    }
}

/// The linearised loop of `axis` on `airframe` with the core's rate and filter from `params`.
pub fn loop_model(airframe: &Airframe, params: &Params, axis: Axis) -> LoopModel {
    let i = cost::index(axis);
    let get = |n: &str| params.get_by_name(n).expect("a parameter of the table");
    // The rotor spin-up reaction's lead on yaw (autopilot_core::design::yaw_lag).
    let lead_s = if axis == Axis::Yaw {
        airframe.rotor.inertia / (2.0 * airframe.rotor.k_torque * airframe.hover_omega())
    } else {
        0.0
    };
    LoopModel {
        inertia: airframe.inertia[i],
        tau_m: airframe.motor.tau,
        lead_s,
        period_s: 1.0 / get("SCHED_LOOP_RATE"),
        accel_filter_hz: get("ATC_ACC_FLT_HZ"),
    }
}

/// One axis' search problem: eq. (24) on the closed loop, penalised by the robustness limit.
struct AxisProblem<'a> {
    opts: &'a TuneOptions,
    axis: Axis,
    base: Scenario,
    names: [String; 4],
    start: [f64; 4],
    model: LoopModel,
    evaluations: Cell<u64>,
    best: Cell<f64>,
    progress: &'a dyn Fn(Axis, u64, f64),
}

impl AxisProblem<'_> {
    /// The gains at log-offsets `x` from the start, clamped to the parameters' ranges.
    fn gains(&self, x: &[f64]) -> [f64; 4] {
        std::array::from_fn(|k| {
            let (_, def) = Params::lookup(&self.names[k]).expect("a gain parameter");
            (self.start[k] * x[k].exp()).clamp(def.min, def.max)
        })
    }

    /// Eq. (24) of the evaluation run with gains `g` (over the population, when there is one).
    fn run_cost(&self, g: &[f64; 4]) -> Result<f64, RunError> {
        let r = self.opts.r_weight[cost::index(self.axis)];
        if !self.opts.population.is_empty() {
            let mut overrides: Vec<(String, f64)> = self
                .base
                .params
                .iter()
                .map(|p| (p.name.clone(), p.value))
                .collect();
            overrides.extend(self.names.iter().cloned().zip(g.iter().copied()));
            let costs = population_costs(&self.opts.population, self.axis, r, &overrides, jobs())?;
            return Ok(self.opts.statistic.of(&costs));
        }
        let mut scenario = self.base.clone();
        scenario.params.extend(Param::list(
            self.names.iter().zip(g).map(|(n, &v)| (n.as_str(), v)),
        ));
        let out = run_on(&scenario, &self.opts.airframe, self.opts.seed)?;
        Ok(cost::cost(
            &out.trajectory,
            self.axis,
            self.opts.r_weight[cost::index(self.axis)],
        ))
    }

    fn objective(&self, g: &[f64; 4]) -> Result<f64, RunError> {
        let m = self.model.margins(&axis_gains(g));
        let mut j = self.run_cost(g)?;
        if !m.stable {
            j += UNSTABLE;
        } else if m.peak_sensitivity > self.opts.max_ms {
            j += MS_PENALTY * (m.peak_sensitivity - self.opts.max_ms).powi(2);
        }
        Ok(j)
    }
}

fn axis_gains(g: &[f64; 4]) -> AxisGains {
    AxisGains {
        kp: g[0],
        ki: g[1],
        kd: g[2],
        kd2: g[3],
    }
}

impl CostFunction for AxisProblem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, x: &Vec<f64>) -> Result<f64, Error> {
        let j = self.objective(&self.gains(x))?;
        let n = self.evaluations.get() + 1;
        self.evaluations.set(n);
        self.best.set(self.best.get().min(j));
        (self.progress)(self.axis, n, self.best.get());
        Ok(j)
    }
}

type NmState = IterState<Vec<f64>, (), (), (), (), f64>;

/// Nelder-Mead that stops when the evaluation budget is spent (argmin counts iterations).
struct Budgeted {
    inner: NelderMead<Vec<f64>, f64>,
    max_evals: u64,
}

impl<O: CostFunction<Param = Vec<f64>, Output = f64>> Solver<O, NmState> for Budgeted {
    fn name(&self) -> &str {
        "Nelder-Mead within an evaluation budget"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: NmState,
    ) -> Result<(NmState, Option<argmin::core::KV>), Error> {
        self.inner.init(problem, state)
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: NmState,
    ) -> Result<(NmState, Option<argmin::core::KV>), Error> {
        self.inner.next_iter(problem, state)
    }

    fn terminate(&mut self, state: &NmState) -> TerminationStatus {
        let spent = state.get_func_counts().get("cost_count").copied();
        if spent.unwrap_or(0) >= self.max_evals {
            return TerminationStatus::Terminated(TerminationReason::SolverExit(
                "evaluation budget spent".into(),
            ));
        }
        <NelderMead<Vec<f64>, f64> as Solver<O, NmState>>::terminate(&mut self.inner, state)
    }
}

/// The snapshot of `axis` with parameters `overrides`.
fn snapshot(
    opts: &TuneOptions,
    axis: Axis,
    overrides: &[(String, f64)],
) -> Result<Snapshot, TuneError> {
    let params = params_of(overrides)?;
    let names = gain_names(axis);
    let g: [f64; 4] = std::array::from_fn(|k| params.get_by_name(&names[k]).unwrap_or(0.0));
    let scenario_with = |mut s: Scenario| {
        s.params = Param::list(overrides.iter().map(|(n, v)| (n.as_str(), *v)));
        s
    };
    let evaluation = run_on(
        &scenario_with(cost::evaluation(axis)),
        &opts.airframe,
        opts.seed,
    )?;
    let report = run_on(
        &scenario_with(cost::report(axis)),
        &opts.airframe,
        opts.seed,
    )?;
    let figure = |m: AxisMetric| {
        report
            .figures
            .axes
            .get(&axis)
            .and_then(|group| group.get(&m).copied().flatten())
    };
    Ok(Snapshot {
        gains: names.iter().cloned().zip(g).collect(),
        cost: cost::cost(
            &evaluation.trajectory,
            axis,
            opts.r_weight[cost::index(axis)],
        ),
        margins: loop_model(&opts.airframe, &params, axis).margins(&axis_gains(&g)),
        step: StepFigures {
            rise_s: figure(AxisMetric::RiseS),
            overshoot_pct: figure(AxisMetric::OvershootPct),
            settling_s: figure(AxisMetric::SettlingS),
            steady_error_deg: figure(AxisMetric::SteadyErrorDeg),
        },
        run: report.trajectory,
    })
}

/// Tunes every axis of `opts` in turn; `progress(axis, evaluations, best objective)` is told
/// after each cost evaluation.
pub fn tune(opts: &TuneOptions, progress: &dyn Fn(Axis, u64, f64)) -> Result<Tuning, TuneError> {
    let mut overrides = opts.start.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut axes = Vec::new();
    for &axis in &opts.axes {
        let before = snapshot(opts, axis, &overrides)?;
        let params = params_of(&overrides)?;
        let names = gain_names(axis);
        let start: [f64; 4] = std::array::from_fn(|k| {
            let (_, def) = Params::lookup(&names[k]).expect("a gain parameter");
            // A zero start gain has no scale: begin at a ten-thousandth of its range.
            let v = params.get_by_name(&names[k]).unwrap_or(0.0);
            if v > 0.0 { v } else { 1e-4 * def.max }
        });
        let mut base = cost::evaluation(axis);
        base.params = Param::list(overrides.iter().map(|(n, v)| (n.as_str(), *v)));
        let problem = AxisProblem {
            opts,
            axis,
            base,
            model: loop_model(&opts.airframe, &params, axis),
            names: names.clone(),
            start,
            evaluations: Cell::new(0),
            best: Cell::new(f64::INFINITY),
            progress,
        };
        // The initial simplex: the start and one vertex per gain, each moved by a factor
        // e^0.4 … e^0.8 drawn from the seed.
        let mut simplex = vec![vec![0.0; 4]];
        for k in 0..4 {
            let mut v = vec![0.0; 4];
            v[k] = rng.random_range(0.4..0.8);
            simplex.push(v);
        }
        let solver = Budgeted {
            inner: NelderMead::new(simplex)
                .with_sd_tolerance(1e-6)
                .map_err(|e| TuneError::Optimiser(e.to_string()))?,
            max_evals: opts.max_evals,
        };
        let result = Executor::new(problem, solver)
            .configure(|s| s.max_iters(opts.max_evals).counting(true))
            .timer(false)
            .run()
            .map_err(|e| match e.downcast::<RunError>() {
                Ok(run) => TuneError::Run(run),
                Err(e) => TuneError::Optimiser(e.to_string()),
            })?;
        let best = result
            .state()
            .get_best_param()
            .cloned()
            .unwrap_or_else(|| vec![0.0; 4]);
        let problem = result.problem.problem.as_ref();
        let evaluations = problem.map_or(0, |p| p.evaluations.get());
        let tuned = problem.map_or(start, |p| p.gains(&best));
        for (name, value) in names.iter().zip(tuned) {
            with(&mut overrides, name, value);
        }
        let after = snapshot(opts, axis, &overrides)?;
        axes.push(AxisTuning {
            axis,
            before,
            after,
            evaluations,
        });
    }
    Ok(Tuning {
        axes,
        params: overrides,
    })
}

/// The parameter file of a tuning (`NAME value` lines, as `autopilot --params` reads).
pub fn params_text(tuning: &Tuning, header: &str) -> String {
    let mut out = format!("# {header}\n");
    for (name, value) in &tuning.params {
        out.push_str(&format!("{name} {value}\n"));
    }
    out
}
