//! Re-calibration of free parameters against all measurements together, in coded units
//! (0 … 1 over each parameter's range). The objective is Σ z² with the residual noise
//! held fixed (given: a diagnosis holds that of the compared model; else that of the
//! starting point) and the same replicate seeds at every point (common random numbers),
//! so the differences between points are not swamped by seed noise, and the fitted misfit
//! never exceeds the starting one: the best point evaluated wins, whatever the search.
//!
//! The search is a [`Search`]: today [`Lm`], a coarse scan of the box (so a start far
//! from the optimum, or beside a local minimum, is not the end) followed by bounded
//! Levenberg–Marquardt with forward finite differences, until the misfit stops falling.
//! Anything that proposes coded points and reads back z can take its place.

use super::catalogue::Knob;
use super::compare::{self, Comparison, Noise, Simulated};
use super::Sim;
use crate::check::Spec;
use indexmap::IndexMap;
use serde::Serialize;

/// Finite-difference step, coded units.
pub const FD_STEP: f64 = 0.15;

/// An iteration that removes less than this much χ² ends the search.
pub const MIN_GAIN: f64 = 0.05;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Refit {
    pub free: Vec<String>,
    /// The comparison at the starting point (nothing fitted yet).
    pub start: Comparison,
    /// The comparison at the best point found, ν reduced by the fitted parameters.
    pub best: Comparison,
    pub iterations: usize,
    /// Parameter points simulated (each R runs per measured condition).
    pub evaluations: usize,
    /// Every point the search asked about: coded point and χ².
    #[serde(skip)]
    pub evaluated: Vec<(Vec<f64>, f64)>,
    /// Where the search found the measurements met (coded [min, max] per parameter), when
    /// it says.
    pub solution_ranges: Vec<Option<[f64; 2]>>,
    /// Simulations asked for: every measured condition's runs at each point, the
    /// replicate plan's at mean-of-replicates points.
    pub runs: usize,
    /// Whether the search settled the question, and how ([`Convergence`]).
    pub convergence: Convergence,
    /// The knob's fitted value (the last coded dimension), when the fit had one.
    pub knob: Option<f64>,
    /// Every single run the search made: coded point (this fit's dimensions) and each
    /// measurement's value in units of its σ; a later fit of the same model warm-starts
    /// from them ([`Warm`]).
    #[serde(skip)]
    pub singles: Vec<(Vec<f64>, Vec<f64>)>,
}

/// How a refit ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum Convergence {
    /// The calibrator verified a point: its replicate runs meet every measurement.
    Verified { runs: usize },
    /// Not verified, but decided: the final surrogates give no point of the box a real
    /// chance (pass probability below [`DECIDED_P`] at their best compromise, no part
    /// of the box in the solution set).
    Decided { runs: usize, probability: f64 },
    /// The budget (extensions included) ran out while the surrogates still expected a
    /// point to meet the measurements: the misfit found is an upper bound.
    Unconverged { runs: usize, probability: f64 },
    /// Stopped before a second extension: the surrogates predict at their best compromise a
    /// misfit more than [`OUTCLASSED_CHI2`] above the best candidate's (`beat`), so the
    /// effect cannot rank with it; its misfit is an upper bound (the final point is not
    /// simulated).
    Outclassed {
        runs: usize,
        predicted: f64,
        beat: f64,
    },
    /// A local search (scan + Levenberg–Marquardt) ended when an iteration stopped
    /// gaining, or there was nothing to fit.
    Local,
}

impl Convergence {
    /// The search settled the question (a local search is taken as settled).
    pub fn settled(&self) -> bool {
        !matches!(
            self,
            Convergence::Unconverged { .. } | Convergence::Outclassed { .. }
        )
    }
    pub fn sentence(&self) -> String {
        match self {
            Convergence::Verified { runs } => {
                format!("converged: a point met every measurement after {runs} runs")
            }
            Convergence::Decided { runs, probability } => format!(
                "decided after {runs} runs: the surrogates give no point a chance to meet the measurements (at most P = {probability:.2})"
            ),
            Convergence::Unconverged { runs, probability } => format!(
                "not converged: {runs} runs spent while the surrogates still gave a point P = {probability:.2} to meet the measurements; its misfit is an upper bound"
            ),
            Convergence::Outclassed { runs, predicted, beat } => format!(
                "stopped after {runs} runs: its surrogates predict χ² ≈ {predicted:.2} at their best compromise, more than {OUTCLASSED_CHI2:.2} above the best candidate's {beat:.2}, so it cannot rank with it; its misfit is an upper bound"
            ),
            Convergence::Local => "local search (ended when an iteration stopped gaining)".into(),
        }
    }
}

/// Below this pass probability at the surrogates' best compromise (and with no part of
/// the box in their solution set) an unverified calibration is decided: no point fits.
pub const DECIDED_P: f64 = 0.05;

/// Extensions of an unverified, undecided calibration ([`Calibrator`]), each of
/// 3 + 4p runs.
pub const EXTENSIONS: usize = 2;

/// What a refit starts from without simulating: the runs of the same model made by an
/// earlier fit (a candidate with its effect off *is* the re-calibrated model), mapped
/// into this fit's coded box.
#[derive(Clone, Debug, Default)]
pub struct Warm {
    /// Single runs: coded point and each measurement's value in units of its σ.
    pub runs: Vec<(Vec<f64>, Vec<f64>)>,
    /// The held replicate plan's means at the start point.
    pub start: Option<Vec<Simulated>>,
    /// Single runs of the start itself, replicate k = 0, 1, … (each measurement's value,
    /// SI), already made for the same model at the same point: the runs a cold start
    /// makes first are taken from them instead of being simulated again, when the start
    /// decodes exactly (bit for bit) to the point they were run at.
    pub start_runs: Vec<Vec<f64>>,
}

/// Where a refit may go beyond the spec's parameters, and what it starts from.
#[derive(Clone, Copy, Default)]
pub struct Extra<'a> {
    /// A shape or size knob fitted as one more coded dimension (the spec rebuilt at
    /// each value).
    pub knob: Option<&'a Knob>,
    pub warm: Option<&'a Warm>,
}

/// What a search sees: z (one per measurement) at a coded point (the mean of the held
/// replicate plan, common seeds), or single runs, through the store.
pub trait Objective {
    fn dims(&self) -> usize;
    fn z(&mut self, u: &[f64]) -> Result<Vec<f64>, String>;
    /// The targets in units of each residual's σ: measured value and its uncertainty.
    fn targets(&self) -> Vec<crate::calibrate::Target>;
    /// One run at each (coded point, replicate index): each measurement's value in units
    /// of its σ.
    fn single(&mut self, points: &[(Vec<f64>, usize)]) -> Result<Vec<Vec<f64>>, String>;
    /// A search that knows which region fits (coded [min, max] per parameter) says so.
    fn solution_ranges(&mut self, ranges: Vec<Option<[f64; 2]>>);
    /// Single runs of this model already made (coded point, values in σ units).
    fn prior(&self) -> Vec<(Vec<f64>, Vec<f64>)> {
        Vec::new()
    }
    /// The lowest χ² asked about so far.
    fn best(&self) -> f64 {
        f64::INFINITY
    }
    /// A search that knows whether it settled the question says so.
    fn converged(&mut self, _c: Convergence) {}
}

/// The calibrator of the tool ([`crate::calibrate`]): GP surrogates per measurement with
/// the run-to-run noise estimated, batches by expected improvement of the misfit, a
/// replicate verification built in; single runs with fresh seeds at repeated points.
///
/// It starts from the objective's prior runs when it has them (a warm start: the runs of
/// the same model made by an earlier fit), else from the start's replicate runs (store
/// hits). A calibration that ends unverified while its surrogates still give some point a
/// chance ([`DECIDED_P`]) is extended, up to [`EXTENSIONS`] times by 3 + 4p runs, with
/// every run so far as its prior: the budget follows what the data still leave open, not
/// the dimension alone. Its final point is then evaluated with the held replicate plan,
/// so its misfit is on the same yardstick as every other point's — unless the
/// calibration is decided and the surrogates predict there no better misfit than the
/// best already evaluated (the evidence is settled without those runs).
pub struct Calibrator {
    /// Runs (one per measured condition each) of the first calibration.
    pub budget: usize,
    pub batch: usize,
    pub seed: u64,
    /// Replicates of the start given as prior runs (without a warm start).
    pub prior_replicates: usize,
    /// Extensions allowed.
    pub extensions: usize,
    /// The χ² a candidate must beat (the best converged candidate's so far), when there
    /// is one: a calibration still unverified after its first extension whose surrogates
    /// predict, at their best compromise, a misfit more than [`OUTCLASSED_CHI2`] above it
    /// is not extended again, and its final point is not simulated
    /// ([`Convergence::Outclassed`]). (After the first stage alone it stopped
    /// jkr_cohesion in hidden_rolling at 21.24, where its full refit reaches 1.14.)
    pub beat: Option<f64>,
    /// Stop a stage early, unverified, once the surrogates give no point of the box a
    /// pass probability above this in [`crate::calibrate::GIVE_UP_ROUNDS`] rounds in a
    /// row ([`crate::calibrate::Options::give_up`]); `None`: spend each stage's budget.
    pub give_up: Option<f64>,
}

/// How far above the best candidate's χ² a candidate's predicted misfit must lie for its
/// refit to stop early: twice the Δχ² within which two refits count as equal
/// ([`crate::diagnose::SAME_CHI2`]).
pub const OUTCLASSED_CHI2: f64 = 2.0 * crate::diagnose::SAME_CHI2;

impl Calibrator {
    /// The first budget for p parameters: 6 + 5p runs of every measured condition, or
    /// 4 + 4p with a warm start (the prior runs already cover the other dimensions).
    pub fn for_parameters(p: usize, batch: usize, seed: u64, prior_replicates: usize) -> Self {
        Calibrator {
            budget: 6 + 5 * p,
            batch: batch.max(1),
            seed,
            prior_replicates,
            extensions: EXTENSIONS,
            beat: None,
            give_up: None,
        }
    }
}

/// Σ (surrogate mean − target)² in σ units: the misfit the surrogates predict.
fn predicted_chi2(
    cal: &crate::calibrate::Calibration,
    targets: &[crate::calibrate::Target],
) -> f64 {
    cal.predicted
        .iter()
        .zip(targets)
        .map(|(m, t)| (m - t.value).powi(2))
        .sum()
}

impl Search for Calibrator {
    fn minimise(&self, f: &mut dyn Objective, start: &[f64]) -> Result<usize, String> {
        let p = f.dims();
        f.z(start)?;
        if p == 0 {
            return Ok(0);
        }
        let problem = crate::calibrate::Problem {
            factors: (0..p).map(|j| format!("x{j}")).collect(),
            targets: f.targets(),
        };
        let to_box = |c: &[f64]| -> Vec<f64> { c.iter().map(|x| 0.5 * (x + 1.0)).collect() };
        let to_coded = |u: &[f64]| -> Vec<f64> { u.iter().map(|x| 2.0 * x - 1.0).collect() };
        let coded = to_coded(start);
        let key = |c: &[f64]| -> Vec<u64> { c.iter().map(|x| x.to_bits()).collect() };
        // the last replicate index used at each coded point
        let mut seen: Vec<(Vec<u64>, usize)> = Vec::new();
        let warm = f.prior();
        let warm_start = !warm.is_empty();
        let mut prior: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        if warm.is_empty() {
            let pts: Vec<(Vec<f64>, usize)> = (0..self.prior_replicates)
                .map(|k| (start.to_vec(), k))
                .collect();
            for v in f.single(&pts)? {
                prior.push((coded.clone(), v));
            }
            if self.prior_replicates > 0 {
                seen.push((key(&coded), self.prior_replicates - 1));
            }
        } else {
            for (u, v) in warm {
                let c = to_coded(&u);
                match seen.iter_mut().find(|s| s.0 == key(&c)) {
                    Some(s) => s.1 += 1,
                    None => seen.push((key(&c), 0)),
                }
                prior.push((c, v));
            }
        }
        let mut budget = if warm_start { 4 + 4 * p } else { self.budget };
        let mut initial = if warm_start { p + 1 } else { (p + 2).max(4) };
        let mut spent = 0;
        let mut stage = 0;
        loop {
            let opts = crate::calibrate::Options {
                budget,
                initial,
                batch: self.batch,
                replicates: 3,
                tolerance: None,
                seed: crate::rng::mix(self.seed, stage as u64),
                prior: prior.clone(),
                give_up: self.give_up,
                ..Default::default()
            };
            let mut ev = |batch: &[crate::calibrate::Proposal]| -> Result<Vec<Vec<f64>>, String> {
                let pts: Vec<(Vec<f64>, usize)> = batch
                    .iter()
                    .map(|pr| {
                        let k = match seen.iter_mut().find(|s| s.0 == key(&pr.coded)) {
                            Some(s) => {
                                s.1 += 1;
                                s.1
                            }
                            None => {
                                seen.push((key(&pr.coded), 0));
                                0
                            }
                        };
                        (to_box(&pr.coded), k)
                    })
                    .collect();
                f.single(&pts)
            };
            let cal = crate::calibrate::calibrate(&problem, &mut ev, &opts)?;
            spent += cal.runs_used;
            let hopeful = cal.solution_set.fraction > 0.0 || cal.probability >= DECIDED_P;
            // A point the calibrator verified (its three runs met every measurement
            // within the calibrator's tolerance) is scored on the diagnosis's yardstick
            // (the compared model's replicate plan and noise); when that still leaves a
            // significant misfit the search is extended like an open one, since the
            // verification was looser than the test the verdict applies.
            let yardstick_fails = cal.verified && stage < self.extensions && {
                let z = f.z(&to_box(&cal.point))?;
                let nu = z.len().saturating_sub(p).max(1);
                let chi2: f64 = z.iter().map(|v| v * v).sum();
                compare::chi2_upper_p(chi2, nu as f64) < crate::diagnose::MISFIT_P
            };
            let predicted = predicted_chi2(&cal, &problem.targets);
            // (a verified point that failed the yardstick is as open as an unverified one)
            let outclassed = (!cal.verified || yardstick_fails)
                && hopeful
                && stage >= 1
                && stage < self.extensions
                && self.beat.is_some_and(|b| predicted > b + OUTCLASSED_CHI2);
            if outclassed {
                f.solution_ranges(vec![None; p]);
                f.converged(Convergence::Outclassed {
                    runs: spent,
                    predicted,
                    beat: self.beat.unwrap_or(0.0),
                });
                return Ok(spent);
            }
            if (cal.verified && !yardstick_fails) || !hopeful || stage >= self.extensions {
                f.solution_ranges(
                    cal.solution_set
                        .ranges
                        .iter()
                        .map(|r| r.map(|[a, b]| [0.5 * (a + 1.0), 0.5 * (b + 1.0)]))
                        .collect(),
                );
                let c = if cal.verified {
                    Convergence::Verified { runs: spent }
                } else if hopeful {
                    Convergence::Unconverged {
                        runs: spent,
                        probability: cal.probability,
                    }
                } else {
                    Convergence::Decided {
                        runs: spent,
                        probability: cal.probability,
                    }
                };
                let settled = matches!(c, Convergence::Decided { .. }) && predicted >= f.best();
                f.converged(c);
                // (a verified point was scored above, unless this is the last stage)
                let scored = cal.verified && stage < self.extensions;
                if !settled && !scored {
                    f.z(&to_box(&cal.point))?;
                }
                return Ok(spent);
            }
            prior = cal
                .runs
                .iter()
                .map(|r| (r.coded.clone(), r.values.clone()))
                .collect();
            budget = 3 + 4 * p;
            initial = 0;
            stage += 1;
        }
    }
    fn global(&self) -> bool {
        true
    }
}

/// A way to minimise Σ z² over the coded box [0, 1]^p from a start; returns the
/// iterations it made. The caller keeps the best point the objective was asked about.
pub trait Search {
    fn minimise(&self, f: &mut dyn Objective, start: &[f64]) -> Result<usize, String>;
    /// It explores the whole box itself (no scan of a new parameter needed first).
    fn global(&self) -> bool {
        false
    }
}

/// Which search the refits of a diagnosis (and `compare --fit`) use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum Method {
    /// The calibrator ([`Calibrator`]).
    #[default]
    Gp,
    /// Scan and Levenberg–Marquardt ([`Lm`]).
    Lm,
}

impl Method {
    /// The search for `p` free parameters; `iterations` bounds Levenberg–Marquardt.
    /// With the calibrator, `beat` is the χ² a candidate must beat ([`Calibrator::beat`]),
    /// and `give_up` stops a stage early once no point of the box has a pass probability
    /// above it ([`Calibrator::give_up`]; a candidate's refit uses [`DECIDED_P`], the same
    /// test that decides an effect at the end of a stage, applied as its runs come in, so
    /// a hopeless effect does not spend the rest of its budget confirming it).
    pub fn search(
        self,
        p: usize,
        iterations: usize,
        sim: &Sim,
        seed: u64,
        beat: Option<f64>,
        give_up: Option<f64>,
    ) -> Box<dyn Search> {
        match self {
            Method::Gp => Box::new(Calibrator {
                beat,
                give_up,
                ..Calibrator::for_parameters(p, sim.workers.max(2), seed, sim.replicates)
            }),
            Method::Lm => Box::new(Lm {
                iterations,
                scan: true,
            }),
        }
    }
}

/// Coarse scan, then bounded Levenberg–Marquardt: at most `iterations` Jacobians (forward
/// finite differences of [`FD_STEP`], backward at the upper bound); a step is accepted
/// only when χ² falls; λ ×4 on a rejected step, ÷3 on an accepted one, three tries per
/// iteration; it stops when an iteration gains less than [`MIN_GAIN`].
pub struct Lm {
    pub iterations: usize,
    /// Scan the box before the local search ([`scan_points`]).
    pub scan: bool,
}

/// The scan of a p-dimensional box: for one parameter 0.15, 0.5 and 0.85; beyond that the
/// centre and the 2p axial points at 0.15 and 0.85 (for two, 5 points instead of the 3 × 3
/// grid it was: hidden_complete's re-calibration 672 → see docs/diagnose.md).
pub fn scan_points(p: usize) -> Vec<Vec<f64>> {
    const L: [f64; 3] = [0.15, 0.5, 0.85];
    match p {
        0 => Vec::new(),
        1 => L.iter().map(|&a| vec![a]).collect(),
        _ => {
            let mut out = vec![vec![0.5; p]];
            for j in 0..p {
                for a in [L[0], L[2]] {
                    let mut v = vec![0.5; p];
                    v[j] = a;
                    out.push(v);
                }
            }
            out
        }
    }
}

impl Search for Lm {
    fn minimise(&self, f: &mut dyn Objective, start: &[f64]) -> Result<usize, String> {
        let p = f.dims();
        let mut u = start.to_vec();
        let mut z = f.z(&u)?;
        if p == 0 {
            return Ok(0);
        }
        if self.scan {
            for v in scan_points(p) {
                let zv = f.z(&v)?;
                if ss(&zv) < ss(&z) {
                    u = v;
                    z = zv;
                }
            }
        }
        let mut lambda = 1e-2;
        let mut done = 0;
        while done < self.iterations {
            done += 1;
            let mut jac: Vec<Vec<f64>> = Vec::with_capacity(p);
            for j in 0..p {
                let h = if u[j] + FD_STEP <= 1.0 {
                    FD_STEP
                } else {
                    -FD_STEP
                };
                let mut v = u.clone();
                v[j] += h;
                let zj = f.z(&v)?;
                jac.push(zj.iter().zip(&z).map(|(a, b)| (a - b) / h).collect());
            }
            let before = ss(&z);
            let mut improved = false;
            for _ in 0..3 {
                let Some(delta) = lm_step(&jac, &z, lambda) else {
                    break;
                };
                let v: Vec<f64> = u
                    .iter()
                    .zip(&delta)
                    .map(|(a, d)| (a + d).clamp(0.0, 1.0))
                    .collect();
                if v.iter().zip(&u).all(|(a, b)| (a - b).abs() < 1e-4) {
                    break;
                }
                let zv = f.z(&v)?;
                if ss(&zv) < ss(&z) {
                    u = v;
                    z = zv;
                    lambda = (lambda / 3.0).max(1e-6);
                    improved = true;
                    break;
                }
                lambda *= 4.0;
            }
            if !improved || before - ss(&z) < MIN_GAIN {
                break;
            }
        }
        Ok(done)
    }
}

/// The objective of a refit: simulations through the store at the held noise, and the
/// best point asked about.
struct Fit<'a> {
    spec: &'a Spec,
    sim: &'a Sim<'a>,
    free: &'a [String],
    knob: Option<&'a Knob>,
    base: IndexMap<String, f64>,
    noise: Vec<Noise>,
    plan: Vec<usize>,
    evaluations: usize,
    label: &'a str,
    best: Option<(f64, Vec<f64>, Vec<Simulated>)>,
    evaluated: Vec<(Vec<f64>, f64)>,
    ranges: Vec<Option<[f64; 2]>>,
    single_runs: usize,
    /// Plan means known without simulating (the warm start's start point).
    known: Vec<(Vec<f64>, Vec<Simulated>)>,
    prior: Vec<(Vec<f64>, Vec<f64>)>,
    singles: Vec<(Vec<f64>, Vec<f64>)>,
    /// Single runs known without simulating: (coded point, replicate index, values in σ
    /// units), the warm start's runs of the start ([`Warm::start_runs`]).
    known_singles: Vec<(Vec<f64>, usize, Vec<f64>)>,
    convergence: Convergence,
}

impl Fit<'_> {
    fn point(&self, u: &[f64]) -> IndexMap<String, f64> {
        coded_point(self.spec, &self.base, self.free, u)
    }
    /// The knob's value at coded `u` (its last coordinate).
    fn knob_value(&self, u: &[f64]) -> Option<f64> {
        self.knob.map(|k| {
            let c = u
                .get(self.free.len())
                .copied()
                .unwrap_or(0.5)
                .clamp(0.0, 1.0);
            k.low + c * (k.high - k.low)
        })
    }
    /// The spec at coded `u`: rebuilt at the knob's value when the fit has one.
    fn spec_at(&self, u: &[f64]) -> Result<std::borrow::Cow<'_, Spec>, String> {
        match (self.knob, self.knob_value(u)) {
            (Some(k), Some(x)) => Ok(std::borrow::Cow::Owned((k.build)(self.spec, x)?.0)),
            _ => Ok(std::borrow::Cow::Borrowed(self.spec)),
        }
    }
    /// Each measurement's value in units of its σ.
    fn in_sigmas(&self, v: &[f64]) -> Vec<f64> {
        v.iter()
            .zip(&self.noise)
            .map(|(x, n)| x / n.sigma)
            .collect()
    }
    /// One run at each (coded point, replicate index), through the store: each
    /// measurement's value in units of its σ.
    fn run_singles(&self, points: &[(Vec<f64>, usize)]) -> Result<Vec<Vec<f64>>, String> {
        if points.is_empty() {
            return Ok(Vec::new());
        }
        let vals = if self.knob.is_none() {
            let pts: Vec<(IndexMap<String, f64>, usize)> =
                points.iter().map(|(u, k)| (self.point(u), *k)).collect();
            compare::run_points(self.spec, &pts, self.sim, self.label)?
        } else {
            // one spec per knob value
            let mut out = Vec::with_capacity(points.len());
            for (u, k) in points {
                let spec = self.spec_at(u)?;
                out.extend(compare::run_points(
                    &spec,
                    &[(self.point(u), *k)],
                    self.sim,
                    self.label,
                )?);
            }
            out
        };
        Ok(vals.iter().map(|v| self.in_sigmas(v)).collect())
    }
    fn z_of(&self, sims: &[Simulated]) -> Vec<f64> {
        self.spec
            .measurements
            .iter()
            .zip(sims)
            .zip(&self.noise)
            .map(|((m, s), n)| compare::normal_score((m.value - s.mean) / n.sigma, n.df))
            .collect()
    }
}

/// `base` with the `free` parameters at coded `u` (clamped to the box).
pub fn coded_point(
    spec: &Spec,
    base: &IndexMap<String, f64>,
    free: &[String],
    u: &[f64],
) -> IndexMap<String, f64> {
    let mut p = base.clone();
    for (name, c) in free.iter().zip(u) {
        let par = &spec.parameters[name];
        p.insert(
            name.clone(),
            par.low + c.clamp(0.0, 1.0) * (par.high - par.low),
        );
    }
    p
}

impl Objective for Fit<'_> {
    fn dims(&self) -> usize {
        self.free.len() + usize::from(self.knob.is_some())
    }
    fn z(&mut self, u: &[f64]) -> Result<Vec<f64>, String> {
        let sims = match self.known.iter().find(|k| k.0 == u) {
            Some(k) => k.1.clone(),
            None => {
                self.evaluations += 1;
                let spec = self.spec_at(u)?;
                compare::simulate_plan(&spec, &self.point(u), self.sim, self.label, &self.plan)?
            }
        };
        let z = self.z_of(&sims);
        let chi2 = ss(&z);
        self.evaluated.push((u.to_vec(), chi2));
        if self.best.as_ref().is_none_or(|b| chi2 < b.0) {
            self.best = Some((chi2, u.to_vec(), sims));
        }
        Ok(z)
    }
    fn targets(&self) -> Vec<crate::calibrate::Target> {
        self.spec
            .measurements
            .iter()
            .zip(compare::measured_u(self.spec))
            .zip(&self.noise)
            .map(|((m, u), n)| crate::calibrate::Target {
                label: format!(
                    "{}.{} at {}",
                    m.test,
                    m.response,
                    compare::describe_at(&m.at)
                ),
                value: m.value / n.sigma,
                u: u.0 / n.sigma,
            })
            .collect()
    }
    fn single(&mut self, points: &[(Vec<f64>, usize)]) -> Result<Vec<Vec<f64>>, String> {
        self.single_runs += points.len();
        let known: Vec<Option<Vec<f64>>> = points
            .iter()
            .map(|(u, k)| {
                self.known_singles
                    .iter()
                    .find(|s| s.1 == *k && s.0 == *u)
                    .map(|s| s.2.clone())
            })
            .collect();
        let todo: Vec<(Vec<f64>, usize)> = points
            .iter()
            .zip(&known)
            .filter(|(_, v)| v.is_none())
            .map(|(p, _)| p.clone())
            .collect();
        let mut ran = self.run_singles(&todo)?.into_iter();
        let vals: Vec<Vec<f64>> = known
            .into_iter()
            .map(|v| v.or_else(|| ran.next()).unwrap_or_default())
            .collect();
        for ((u, _), v) in points.iter().zip(&vals) {
            self.singles.push((u.clone(), v.clone()));
        }
        Ok(vals)
    }
    fn solution_ranges(&mut self, ranges: Vec<Option<[f64; 2]>>) {
        self.ranges = ranges;
    }
    fn prior(&self) -> Vec<(Vec<f64>, Vec<f64>)> {
        self.prior.clone()
    }
    fn best(&self) -> f64 {
        self.best.as_ref().map_or(f64::INFINITY, |b| b.0)
    }
    fn converged(&mut self, c: Convergence) {
        self.convergence = c;
    }
}

fn ss(z: &[f64]) -> f64 {
    z.iter().map(|v| v * v).sum()
}

/// Fit `free` (parameters of `spec`, each with a range) starting from `start` with
/// `search`, the residual noise given or that of `start` (its replicate plan included),
/// and, through `extra`, a knob fitted as one more dimension (its start at the knob's
/// `off` value, else mid-range) and a warm start. With no free parameter it is the
/// comparison at `start`.
#[allow(clippy::too_many_arguments)]
pub fn refit(
    spec: &Spec,
    start: &IndexMap<String, f64>,
    free: &[String],
    sim: &Sim,
    search: &dyn Search,
    label: &str,
    noise: Option<&[Noise]>,
    extra: Extra,
) -> Result<Refit, String> {
    for f in free {
        let p = spec
            .parameters
            .get(f)
            .ok_or_else(|| format!("unknown parameter `{f}`"))?;
        if p.high <= p.low {
            return Err(format!("parameter `{f}` has an empty range"));
        }
    }
    let noise: Vec<Noise> = match noise {
        Some(s) if s.len() == spec.measurements.len() => s.to_vec(),
        Some(_) => return Err("one noise per measurement expected".into()),
        None => {
            let sims0 = compare::simulate(spec, start, sim, label)?;
            compare::sigmas(spec, &sims0)
        }
    };
    let plan: Vec<usize> = noise.iter().map(|n| n.replicates).collect();
    let mut u0: Vec<f64> = free
        .iter()
        .map(|f| {
            let p = &spec.parameters[f];
            let x = start.get(f).copied().unwrap_or(0.5 * (p.low + p.high));
            ((x - p.low) / (p.high - p.low)).clamp(0.0, 1.0)
        })
        .collect();
    if let Some(k) = extra.knob {
        u0.push(
            k.off
                .map_or(0.5, |x| ((x - k.low) / (k.high - k.low)).clamp(0.0, 1.0)),
        );
    }
    let mut fit = Fit {
        spec,
        sim,
        free,
        knob: extra.knob,
        base: start.clone(),
        plan,
        noise,
        evaluations: 0,
        label,
        best: None,
        evaluated: Vec::new(),
        ranges: Vec::new(),
        single_runs: 0,
        known: Vec::new(),
        prior: extra.warm.map_or_else(Vec::new, |w| w.runs.clone()),
        singles: Vec::new(),
        known_singles: Vec::new(),
        convergence: Convergence::Local,
    };
    if let Some(s) = extra.warm.and_then(|w| w.start.clone()) {
        fit.known.push((u0.clone(), s));
    }
    // The start's runs already made: used only when the coded start decodes to exactly
    // the point they were run at (every free parameter bit for bit, the knob at its off
    // value), so that a run taken from them is the run the search would have made.
    if let Some(w) = extra.warm.filter(|w| !w.start_runs.is_empty()) {
        let decoded = fit.point(&u0);
        let exact = free
            .iter()
            .all(|f| start.get(f).map(|x| x.to_bits()) == decoded.get(f).map(|x| x.to_bits()))
            && match (extra.knob, fit.knob_value(&u0)) {
                (Some(k), Some(x)) => k.off.map(f64::to_bits) == Some(x.to_bits()),
                _ => true,
            };
        if exact {
            for (k, v) in w.start_runs.iter().enumerate() {
                let v = fit.in_sigmas(v);
                fit.known_singles.push((u0.clone(), k, v));
            }
        }
    }
    let sims0 = match fit.known.first() {
        Some(k) => k.1.clone(),
        None => {
            let s0 = fit.spec_at(&u0)?;
            compare::simulate_plan(&s0, start, sim, label, &fit.plan)?
        }
    };
    let first = compare::summarise_with(spec, start, &sims0, 0, Some(&fit.noise));
    let iterations = search.minimise(&mut fit, &u0)?;
    let (u, sims) = match fit.best.take() {
        Some((_, u, s)) => (u, s),
        None => (u0, sims0),
    };
    let best_point = fit.point(&u);
    let dims = fit.dims();
    let best = compare::summarise_with(spec, &best_point, &sims, dims, Some(&fit.noise));
    Ok(Refit {
        free: free.to_vec(),
        start: first,
        best,
        iterations,
        runs: fit.single_runs * compare::plan_runs(spec, &vec![1; spec.measurements.len()])
            + fit.evaluations * compare::plan_runs(spec, &fit.plan),
        evaluations: fit.evaluations.max(1),
        knob: fit.knob_value(&u),
        evaluated: fit.evaluated,
        solution_ranges: fit.ranges,
        convergence: fit.convergence,
        singles: fit.singles,
    })
}

/// Solve (JᵀJ + λ diag(JᵀJ) + 1e-9 I) δ = −Jᵀz; `None` when singular.
fn lm_step(jac: &[Vec<f64>], z: &[f64], lambda: f64) -> Option<Vec<f64>> {
    let p = jac.len();
    let mut a = vec![vec![0.0; p + 1]; p];
    for i in 0..p {
        for j in 0..p {
            a[i][j] = jac[i].iter().zip(&jac[j]).map(|(x, y)| x * y).sum();
        }
        a[i][p] = -jac[i].iter().zip(z).map(|(x, y)| x * y).sum::<f64>();
    }
    for (i, row) in a.iter_mut().enumerate() {
        row[i] += lambda * row[i] + 1e-9;
    }
    solve(a)
}

/// Gaussian elimination with partial pivoting on an augmented p × (p + 1) matrix.
fn solve(mut a: Vec<Vec<f64>>) -> Option<Vec<f64>> {
    let p = a.len();
    for c in 0..p {
        let piv = (c..p).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, piv);
        let pivot = a[c].clone();
        for row in a.iter_mut().skip(c + 1) {
            let f = row[c] / pivot[c];
            for (x, y) in row.iter_mut().zip(&pivot).skip(c) {
                *x -= f * y;
            }
        }
    }
    let mut x = vec![0.0; p];
    for r in (0..p).rev() {
        let s: f64 = (r + 1..p).map(|k| a[r][k] * x[k]).sum();
        x[r] = (a[r][p] - s) / a[r][r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lm_step_is_the_gauss_newton_step_without_damping() {
        // z = z0 + J δ with J = [[1,0],[0,2],[1,1]] and z0 = (1, 2, 3): the least-squares δ
        // solves JᵀJ δ = −Jᵀz0 = −(4, 7): JᵀJ = [[2,1],[1,5]] → δ = (−13/9, −10/9)
        let jac = vec![vec![1.0, 0.0, 1.0], vec![0.0, 2.0, 1.0]];
        let d = lm_step(&jac, &[1.0, 2.0, 3.0], 0.0).unwrap();
        assert!(
            (d[0] + 13.0 / 9.0).abs() < 1e-6 && (d[1] + 10.0 / 9.0).abs() < 1e-6,
            "{d:?}"
        );
    }
}
