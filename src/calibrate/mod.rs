//! Sequential, noise-aware calibration to measured targets: the one calibrator of the
//! tool (the `calibrate` design stage, the classic chain's follow-up after a failed
//! verification, `calib compare --fit` and `calib diagnose`'s re-fits).
//!
//! The factors are coded to the box [−1, 1]^d. Each target (one response at one measured
//! condition) gets a Gaussian-process surrogate ([`gp`]) whose run-to-run noise is
//! estimated from the data, replicates included. After a seeded space-filling start (a
//! maximin Latin hypercube, one of its points run twice for a first pure-error
//! estimate), every round either
//! - **verifies**: when the surrogates give a point a probability ≥ `verify_probability`
//!   that `replicates` fresh runs there pass every target, those runs are made and tested
//!   ([`verify`]); a pass ends the search, a failure feeds its runs back and it goes on; or
//! - **searches**: a batch of `batch` points, each maximising the expected improvement of
//!   the misfit χ² = Σ ((f − y)/band)² over the best point so far, the batch made diverse
//!   by conditioning the surrogates on each chosen point's predicted value ("kriging
//!   believer").
//!
//! When the budget leaves room for one verification only, it is made at the most
//! promising point; a budget spent without a pass ends with the best point and the reason.
//! Pure: the simulations are behind [`Evaluator`]; no I/O, no threads, no clock: the same
//! data give the same proposals on any machine.

pub mod acquisition;
pub mod gp;
pub mod lbfgs;

use acquisition::View;
use gp::Gp;
use serde::Serialize;

/// One measured target: a response (at one test condition) and its measured value.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Target {
    pub label: String,
    /// The measured value (analysis units).
    pub value: f64,
    /// Standard uncertainty of the measured value (sd/√n; 0 when not given).
    pub u: f64,
}

/// What to calibrate: the factor names (coded box [−1, 1] each) and the targets.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub factors: Vec<String>,
    pub targets: Vec<Target>,
}

/// Why a point is run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Purpose {
    /// Given beforehand (an earlier stage's runs), not run by the calibrator.
    Prior,
    Initial,
    Search,
    Verify,
}

/// A point to run, coded.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Proposal {
    pub coded: Vec<f64>,
    pub purpose: Purpose,
}

/// Runs proposals: one simulated value per target for each (a single noisy run each,
/// independent seeds for repeated points). An error stops the calibration.
pub trait Evaluator {
    fn evaluate(&mut self, batch: &[Proposal]) -> Result<Vec<Vec<f64>>, String>;
}

impl<F: FnMut(&[Proposal]) -> Result<Vec<Vec<f64>>, String>> Evaluator for F {
    fn evaluate(&mut self, batch: &[Proposal]) -> Result<Vec<Vec<f64>>, String> {
        self(batch)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// Most runs the calibrator may make (prior runs not counted).
    pub budget: usize,
    /// Space-filling runs first (0: none when there are prior runs, else the default
    /// d + 2, at least 4).
    pub initial: usize,
    /// Search points per round (run in parallel).
    pub batch: usize,
    /// Replicate runs of a verification.
    pub replicates: usize,
    /// Relative tolerance of a verification (0.05 = 5 %); `None`: the measurement's
    /// uncertainty alone.
    pub tolerance: Option<f64>,
    /// Level of the verification's test against the measurement's uncertainty.
    pub alpha: f64,
    /// Verify a point once the surrogates give it at least this probability to pass.
    pub verify_probability: f64,
    pub seed: u64,
    /// Runs already made (an earlier stage): coded point and one value per target.
    pub prior: Vec<(Vec<f64>, Vec<f64>)>,
    /// Per prior run (empty: none), the variance of each value beyond the run-to-run
    /// noise, in the target's units squared: what the run's other settings add (a
    /// screen's run has the factors this calibration holds at mid-range set to their
    /// ends). The surrogates weigh such a run by 1/(σ²ₙ + extra), and it never counts as
    /// a replicate.
    pub prior_extra_var: Vec<Vec<f64>>,
    /// Stop early, unverified, once the best pass probability anywhere in the box stays
    /// below this in [`GIVE_UP_ROUNDS`] rounds in a row, after at least 2d + 4 runs: the
    /// targets are out of reach of these ranges, and the rest of the budget would not
    /// change that. `None`: spend the budget.
    pub give_up: Option<f64>,
}

/// Rounds in a row without a plausible point before [`Options::give_up`] stops.
pub const GIVE_UP_ROUNDS: usize = 2;

impl Default for Options {
    fn default() -> Self {
        Options {
            budget: 40,
            initial: 0,
            batch: 2,
            replicates: 3,
            tolerance: Some(0.05),
            alpha: 0.05,
            verify_probability: 0.5,
            seed: 1,
            prior: Vec::new(),
            prior_extra_var: Vec::new(),
            give_up: None,
        }
    }
}

/// One target of a verification.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TargetCheck {
    pub label: String,
    pub target: f64,
    pub runs: Vec<f64>,
    pub mean: f64,
    /// |mean − target| / |target|, percent.
    pub relative_error_percent: f64,
    /// Half-width the mean had to lie within: min(tolerance·|y|, t·√(u² + s²/R)).
    pub band: f64,
    /// The run-to-run sd used (the surrogate's noise estimate).
    pub noise_sd: f64,
    pub within_tolerance: bool,
    /// The mean is consistent with the measurement within its uncertainty (t-test).
    pub consistent: bool,
    pub passed: bool,
}

/// One verification: replicate runs at one point.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Verification {
    pub coded: Vec<f64>,
    /// The surrogates' probability that it would pass, before it was run.
    pub predicted_probability: f64,
    pub targets: Vec<TargetCheck>,
    pub passed: bool,
}

/// The solution set: where the surrogates say every target is met.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SolutionSet {
    /// Share of the box (uniform samples) with pass probability ≥ 0.5.
    pub fraction: f64,
    pub samples: usize,
    /// Coded [min, max] of each factor over those samples (`None` when there are none).
    pub ranges: Vec<Option<[f64; 2]>>,
    /// 2-D slices through the final point, for the most important pairs of factors.
    pub slices: Vec<Slice>,
}

/// Pass probability on a grid over two factors, the others at the final point.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Slice {
    pub factors: [usize; 2],
    /// Grid coordinates (coded), the same for both axes.
    pub grid: Vec<f64>,
    /// probability[i][j] at (grid[i] for factor 0, grid[j] for factor 1).
    pub probability: Vec<Vec<f64>>,
}

/// One run of the calibration, in order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Run {
    pub coded: Vec<f64>,
    pub purpose: Purpose,
    pub round: usize,
    pub values: Vec<f64>,
    /// Variance beyond the run-to-run noise per value (a prior run's; empty: none).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub extra_var: Vec<f64>,
}

impl Run {
    fn extra(&self, k: usize) -> f64 {
        self.extra_var.get(k).copied().unwrap_or(0.0)
    }
}

/// What a calibration found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Calibration {
    pub runs_used: usize,
    pub budget: usize,
    pub verified: bool,
    /// The verified point, else the most promising one (coded).
    pub point: Vec<f64>,
    /// Surrogate means at `point`, per target.
    pub predicted: Vec<f64>,
    /// Pass probability of `point` under the final surrogates.
    pub probability: f64,
    pub reason: String,
    /// It stopped before its budget because no point of the box was plausible
    /// ([`Options::give_up`]).
    pub gave_up: bool,
    pub verifications: Vec<Verification>,
    pub runs: Vec<Run>,
    /// Run-to-run sd per target, from the final surrogates.
    pub noise_sd: Vec<f64>,
    /// Pure-error sd per target from replicated points, with its degrees of freedom.
    pub pure_error: Vec<Option<(f64, usize)>>,
    /// Share of the variance of each target's surrogate mean over the box due to each
    /// factor alone (first-order, main effects), the largest over targets.
    pub importance: Vec<f64>,
    pub solution_set: SolutionSet,
}

/// A standard normal draw (Box–Muller on two uniforms).
pub fn normal(rng: &mut crate::rng::SplitMix64) -> f64 {
    let u1 = 1.0 - rng.next_f64(); // (0, 1]
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

struct State<'a> {
    problem: &'a Problem,
    opts: &'a Options,
    runs: Vec<Run>,
    used: usize,
    round: usize,
}

impl State<'_> {
    fn run(
        &mut self,
        e: &mut dyn Evaluator,
        batch: Vec<Proposal>,
    ) -> Result<Vec<Vec<f64>>, String> {
        let ys = e.evaluate(&batch)?;
        if ys.len() != batch.len() || ys.iter().any(|r| r.len() != self.problem.targets.len()) {
            return Err("the simulations returned the wrong number of values".into());
        }
        if ys.iter().flatten().any(|v| !v.is_finite()) {
            return Err("a simulation returned a non-finite value".into());
        }
        self.round += 1;
        for (p, y) in batch.into_iter().zip(&ys) {
            self.used += usize::from(p.purpose != Purpose::Prior);
            self.runs.push(Run {
                coded: p.coded,
                purpose: p.purpose,
                round: self.round,
                values: y.clone(),
                extra_var: Vec::new(),
            });
        }
        Ok(ys)
    }

    fn surrogates(&self) -> Result<Vec<Gp>, String> {
        let x: Vec<Vec<f64>> = self.runs.iter().map(|r| r.coded.clone()).collect();
        (0..self.problem.targets.len())
            .map(|k| {
                let y: Vec<f64> = self.runs.iter().map(|r| r.values[k]).collect();
                let e: Vec<f64> = self.runs.iter().map(|r| r.extra(k)).collect();
                Gp::fit_with_extra(&x, &y, &e)
                    .map_err(|e| format!("{}: {e}", self.problem.targets[k].label))
            })
            .collect()
    }

    /// The pure-error estimate of target k over the runs that are true replicates
    /// (none with an extra variance: a screen's runs that share a point in these factors
    /// differ in others).
    fn pure_error(&self, k: usize) -> Option<(f64, usize)> {
        let (x, y): (Vec<Vec<f64>>, Vec<f64>) = self
            .runs
            .iter()
            .filter(|r| r.extra(k) == 0.0)
            .map(|r| (r.coded.clone(), r.values[k]))
            .unzip();
        gp::pure_error(&x, &y)
    }

    /// The run-to-run sd of each target: the surrogate's noise estimate, or the
    /// replicates' pooled (pure-error) sd when that is larger — a smooth surrogate can
    /// explain scatter as signal, replicates cannot.
    fn noise(&self, gps: &[Gp]) -> Vec<f64> {
        gps.iter()
            .enumerate()
            .map(|(k, g)| g.noise_sd().max(self.pure_error(k).map_or(0.0, |(s, _)| s)))
            .collect()
    }

    /// Verification half-bands and the variance of a verifying mean, per target.
    fn bands(&self, gps: &[Gp]) -> (Vec<f64>, Vec<f64>) {
        let r = self.opts.replicates.max(1) as f64;
        let t = self.t_quantile();
        let noise = self.noise(gps);
        self.problem
            .targets
            .iter()
            .zip(noise)
            .map(|(tg, s)| {
                let mv = s * s / r;
                let stat = t * (tg.u * tg.u + mv).sqrt();
                let band = match self.opts.tolerance {
                    Some(tol) => (tol * tg.value.abs()).min(stat),
                    None => stat,
                };
                (band.max(1e-12), mv)
            })
            .unzip()
    }

    fn t_quantile(&self) -> f64 {
        let df = self
            .runs
            .len()
            .saturating_sub(self.problem.factors.len() + 2)
            .max(1);
        crate::stats::dist::t_quantile_upper(self.opts.alpha / 2.0, df as f64).unwrap_or(1.96)
    }
}

/// Calibrate `problem` by running `evaluator`'s simulations, within `opts.budget` runs.
pub fn calibrate(
    problem: &Problem,
    evaluator: &mut dyn Evaluator,
    opts: &Options,
) -> Result<Calibration, String> {
    let d = problem.factors.len();
    if d == 0 {
        return Err("there is no free factor to calibrate".into());
    }
    if problem.targets.is_empty() {
        return Err("there is no measured target to calibrate to".into());
    }
    if opts.replicates == 0 || opts.batch == 0 {
        return Err("a calibration needs at least one replicate and a batch of one".into());
    }
    let mut st = State {
        problem,
        opts,
        runs: Vec::new(),
        used: 0,
        round: 0,
    };
    if !opts.prior_extra_var.is_empty() && opts.prior_extra_var.len() != opts.prior.len() {
        return Err("the prior runs' extra variances do not match the prior runs".into());
    }
    for (i, (c, y)) in opts.prior.iter().enumerate() {
        let extra_var = opts.prior_extra_var.get(i).cloned().unwrap_or_default();
        if c.len() != d
            || y.len() != problem.targets.len()
            || !(extra_var.is_empty() || extra_var.len() == y.len())
        {
            return Err("a prior run has the wrong number of factors or values".into());
        }
        st.runs.push(Run {
            coded: c.clone(),
            purpose: Purpose::Prior,
            round: 0,
            values: y.clone(),
            extra_var,
        });
    }
    let initial = match (opts.initial, opts.prior.is_empty()) {
        (0, false) => 0,
        (0, true) => (d + 2).max(4),
        (m, _) => m,
    };
    let initial = initial.min(opts.budget.saturating_sub(opts.replicates));
    if st.runs.len() + initial < 2 {
        return Err(format!(
            "a budget of {} runs leaves no room for a start design and a verification of {} runs",
            opts.budget, opts.replicates
        ));
    }
    if initial > 0 {
        let lhs = if initial >= 2 {
            crate::doe::latin_hypercube(d, initial, opts.seed)
                .map_err(|e| e.to_string())?
                .runs
        } else {
            vec![vec![0.0; d]]
        };
        let mut batch: Vec<Proposal> = lhs
            .into_iter()
            .map(|coded| Proposal {
                coded,
                purpose: Purpose::Initial,
            })
            .collect();
        // One replicate of the most central start point: a pure-error estimate of the
        // scatter before the first verification is decided (a smooth surrogate of a few
        // points cannot tell scatter from signal, and would trust itself too much).
        if batch.len() >= 3 && opts.budget >= batch.len() + 1 + opts.replicates {
            let central = batch
                .iter()
                .enumerate()
                .min_by(|(i, a), (j, b)| {
                    let r = |p: &Proposal| p.coded.iter().map(|v| v * v).sum::<f64>();
                    r(a).total_cmp(&r(b)).then(i.cmp(j))
                })
                .map(|(_, p)| p.coded.clone());
            if let Some(coded) = central {
                batch.push(Proposal {
                    coded,
                    purpose: Purpose::Initial,
                });
            }
        }
        st.run(evaluator, batch)?;
    }
    let mut verifications: Vec<Verification> = Vec::new();
    let draws = acquisition::normal_draws(64, problem.targets.len(), opts.seed ^ 0xD1B5);
    let mut reason = String::new();
    let mut gave_up = false;
    let mut hopeless_rounds = 0;
    let mut last_lp = f64::NEG_INFINITY;
    loop {
        let gps = st.surrogates()?;
        let (bands, mean_var) = st.bands(&gps);
        let view = View {
            gps: &gps,
            targets: &problem.targets,
            bands: &bands,
            mean_var: &mean_var,
        };
        let anchors: Vec<Vec<f64>> = st.runs.iter().map(|r| r.coded.clone()).collect();
        let seed = crate::rng::mix(opts.seed, st.round as u64);
        let (mut xv, lp) = acquisition::maximise(&|p| view.log_pass(p), d, &anchors, seed);
        let left = opts.budget.saturating_sub(st.used);
        let must = left < opts.replicates + opts.batch.min(left);
        let hopeless = opts.give_up.is_some_and(|g| lp < g.ln()) && st.runs.len() >= 2 * d + 4;
        hopeless_rounds = if hopeless { hopeless_rounds + 1 } else { 0 };
        if hopeless_rounds >= GIVE_UP_ROUNDS {
            gave_up = true;
            last_lp = lp;
            break;
        }
        if left < opts.replicates {
            reason = format!(
                "the budget of {} runs is spent without a verified point ({} verification(s) failed)",
                opts.budget,
                verifications.len()
            );
            break;
        }
        if must && lp < 0.01f64.ln() {
            // a last verification where no point is likely to pass: at the best compromise
            xv = acquisition::maximise(&|p| -view.misfit_of_mean(p), d, &anchors, seed).0;
        }
        if lp.exp() >= opts.verify_probability || must {
            let batch: Vec<Proposal> = (0..opts.replicates)
                .map(|_| Proposal {
                    coded: xv.clone(),
                    purpose: Purpose::Verify,
                })
                .collect();
            let ys = st.run(evaluator, batch)?;
            // the test's run-to-run sd: from every run so far, these replicates included
            let noise = st.noise(&st.surrogates()?);
            let v = verify(problem, opts, &noise, &xv, lp.exp(), &ys, st.t_quantile());
            let passed = v.passed;
            verifications.push(v);
            if passed {
                reason = format!(
                    "verified after {} runs: the mean of {} runs meets every target",
                    st.used, opts.replicates
                );
                break;
            }
            continue;
        }
        // a search round
        let best = st
            .runs
            .iter()
            .map(|r| view.misfit_of_mean(&r.coded))
            .fold(f64::INFINITY, f64::min);
        let b = opts.batch.min(left - opts.replicates);
        let mut fantasy: Vec<Gp> = gps.clone();
        let mut batch = Vec::new();
        for j in 0..b {
            let fview = View {
                gps: &fantasy,
                targets: &problem.targets,
                bands: &bands,
                mean_var: &mean_var,
            };
            let s = crate::rng::mix(seed, 1 + j as u64);
            let (p, _) = acquisition::maximise(
                &|p| fview.expected_improvement(p, best, &draws),
                d,
                &anchors,
                s,
            );
            let means: Vec<f64> = fview.predict(&p).iter().map(|pr| pr.mean).collect();
            fantasy = fantasy
                .iter()
                .zip(&means)
                .map(|(g, m)| g.conditioned(std::slice::from_ref(&p), &[*m]))
                .collect::<Result<_, _>>()?;
            batch.push(Proposal {
                coded: p,
                purpose: Purpose::Search,
            });
        }
        st.run(evaluator, batch)?;
    }
    let gps = st.surrogates()?;
    let (bands, mean_var) = st.bands(&gps);
    let view = View {
        gps: &gps,
        targets: &problem.targets,
        bands: &bands,
        mean_var: &mean_var,
    };
    let verified = verifications.last().is_some_and(|v| v.passed);
    let point = match verifications.last() {
        Some(v) if v.passed => v.coded.clone(),
        _ => {
            // unverified: the best compromise of the final surrogates' means
            let anchors: Vec<Vec<f64>> = st.runs.iter().map(|r| r.coded.clone()).collect();
            acquisition::maximise(&|x| -view.misfit_of_mean(x), d, &anchors, opts.seed ^ 0xF1).0
        }
    };
    let pure_error = (0..problem.targets.len())
        .map(|k| st.pure_error(k))
        .collect();
    let importance = importance(&gps, d, opts.seed);
    let noise_sd = st.noise(&gps);
    let predicted: Vec<f64> = view.predict(&point).iter().map(|p| p.mean).collect();
    if gave_up {
        let g = opts.give_up.unwrap_or(0.0);
        reason = out_of_reach(problem, &point, &predicted, &bands, st.used, g, last_lp);
    }
    let solution_set = solution_set(&view, d, &point, &importance, opts.seed);
    Ok(Calibration {
        runs_used: st.used,
        budget: opts.budget,
        verified,
        predicted,
        probability: view.log_pass(&point).exp(),
        point,
        reason,
        gave_up,
        verifications,
        runs: st.runs,
        noise_sd,
        pure_error,
        importance,
        solution_set,
    })
}

/// Why a calibration that gave up did: the targets its best compromise misses, and the
/// factors that compromise pushes against a bound of their range.
fn out_of_reach(
    problem: &Problem,
    point: &[f64],
    predicted: &[f64],
    bands: &[f64],
    runs: usize,
    give_up: f64,
    best_log_pass: f64,
) -> String {
    let missed: Vec<String> = problem
        .targets
        .iter()
        .zip(predicted.iter().zip(bands))
        .filter(|(t, (m, b))| (*m - t.value).abs() > **b)
        .map(|(t, (m, b))| {
            let n = |v: f64| crate::units::sig(v, 4);
            format!("{} {} against {} ± {}", t.label, n(*m), n(t.value), n(*b))
        })
        .collect();
    let edges: Vec<String> = problem
        .factors
        .iter()
        .zip(point)
        .filter(|(_, c)| c.abs() >= 0.95)
        .map(|(f, c)| {
            format!(
                "{f} at its {} bound",
                if *c > 0.0 { "upper" } else { "lower" }
            )
        })
        .collect();
    let mut s = format!(
        "stopped after {runs} runs: no point of the box is likely to meet every target (in {GIVE_UP_ROUNDS} rounds in a row the surrogates gave none a pass probability above {:.0e}, at most {:.1e}); the best compromise predicts {}",
        give_up,
        best_log_pass.exp(),
        if missed.is_empty() { "the targets only at the edge of their bands".to_string() } else { missed.join(", ") }
    );
    if edges.is_empty() {
        s.push_str(": the targets lie outside what the model reaches in these ranges (check the measurement, or the model misses an effect: calib diagnose)");
    } else {
        s.push_str(&format!(
            ", with {}: widen {} or check the measurement",
            edges.join(", "),
            if edges.len() == 1 {
                "that range"
            } else {
                "those ranges"
            }
        ));
    }
    s
}

/// Test replicate runs of one target: their mean within `tolerance` of the measured value
/// (when given) and consistent with it, |mean − y| ≤ t·√(u² + s²/R).
pub fn check(
    tg: &Target,
    runs: Vec<f64>,
    noise_sd: f64,
    tolerance: Option<f64>,
    t: f64,
) -> TargetCheck {
    let r = runs.len().max(1) as f64;
    let mean = runs.iter().sum::<f64>() / r;
    let stat = t * (tg.u * tg.u + noise_sd * noise_sd / r).sqrt();
    let err = (mean - tg.value).abs();
    let within_tolerance = tolerance.is_none_or(|tol| err <= tol * tg.value.abs());
    let consistent = err <= stat;
    let band = match tolerance {
        Some(tol) => (tol * tg.value.abs()).min(stat),
        None => stat,
    };
    TargetCheck {
        label: tg.label.clone(),
        target: tg.value,
        runs,
        mean,
        relative_error_percent: if tg.value != 0.0 {
            100.0 * err / tg.value.abs()
        } else {
            0.0
        },
        band,
        noise_sd,
        within_tolerance,
        consistent,
        passed: within_tolerance && consistent,
    }
}

/// Test the replicate runs `ys` at `p` against every target.
fn verify(
    problem: &Problem,
    opts: &Options,
    noise: &[f64],
    p: &[f64],
    predicted_probability: f64,
    ys: &[Vec<f64>],
    t: f64,
) -> Verification {
    let targets: Vec<TargetCheck> = problem
        .targets
        .iter()
        .enumerate()
        .map(|(k, tg)| {
            check(
                tg,
                ys.iter().map(|y| y[k]).collect(),
                noise[k],
                opts.tolerance,
                t,
            )
        })
        .collect();
    Verification {
        coded: p.to_vec(),
        predicted_probability,
        passed: targets.iter().all(|t| t.passed),
        targets,
    }
}

/// First-order (main-effect) variance shares of each factor in each surrogate's mean
/// over the box, the largest over the surrogates: for factor i, the variance over 9
/// levels of x_i of the mean over 64 shared samples of the other factors, divided by the
/// variance over all samples.
fn importance(gps: &[Gp], d: usize, seed: u64) -> Vec<f64> {
    let mut rng = crate::rng::SplitMix64::new(seed ^ 0x1A2B);
    let base: Vec<Vec<f64>> = (0..64)
        .map(|_| (0..d).map(|_| rng.range(-1.0, 1.0)).collect())
        .collect();
    let levels: Vec<f64> = (0..9).map(|i| -1.0 + 0.25 * i as f64).collect();
    let mut out = vec![0.0f64; d];
    for g in gps {
        let all: Vec<f64> = base.iter().map(|p| g.predict(p).mean).collect();
        let total = variance(&all);
        if total <= 0.0 {
            continue;
        }
        for (i, o) in out.iter_mut().enumerate() {
            let means: Vec<f64> = levels
                .iter()
                .map(|l| {
                    base.iter()
                        .map(|p| {
                            let mut q = p.clone();
                            q[i] = *l;
                            g.predict(&q).mean
                        })
                        .sum::<f64>()
                        / base.len() as f64
                })
                .collect();
            *o = o.max((variance(&means) / total).min(1.0));
        }
    }
    out
}

fn variance(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
}

/// Where the final surrogates say every target is met (pass probability ≥ 0.5).
fn solution_set(
    view: &View,
    d: usize,
    point: &[f64],
    importance: &[f64],
    seed: u64,
) -> SolutionSet {
    let mut rng = crate::rng::SplitMix64::new(seed ^ 0x5EED);
    let samples = 4096;
    let mut ranges: Vec<Option<[f64; 2]>> = vec![None; d];
    let mut hits = 0usize;
    for _ in 0..samples {
        let p: Vec<f64> = (0..d).map(|_| rng.range(-1.0, 1.0)).collect();
        if view.log_pass(&p) >= 0.5f64.ln() {
            hits += 1;
            for (r, v) in ranges.iter_mut().zip(&p) {
                *r = Some(match r {
                    None => [*v, *v],
                    Some([lo, hi]) => [lo.min(*v), hi.max(*v)],
                });
            }
        }
    }
    // slices over the pairs of the three most important factors
    let mut order: Vec<usize> = (0..d).collect();
    order.sort_by(|a, b| importance[*b].total_cmp(&importance[*a]).then(a.cmp(b)));
    let top: Vec<usize> = order.into_iter().take(3).collect();
    let grid: Vec<f64> = (0..21).map(|i| -1.0 + 0.1 * i as f64).collect();
    let mut slices = Vec::new();
    for a in 0..top.len() {
        for b in a + 1..top.len() {
            let (i, j) = (top[a].min(top[b]), top[a].max(top[b]));
            let probability = grid
                .iter()
                .map(|gi| {
                    grid.iter()
                        .map(|gj| {
                            let mut q = point.to_vec();
                            q[i] = *gi;
                            q[j] = *gj;
                            view.log_pass(&q).exp()
                        })
                        .collect()
                })
                .collect();
            slices.push(Slice {
                factors: [i, j],
                grid: grid.clone(),
                probability,
            });
        }
    }
    SolutionSet {
        fraction: hits as f64 / samples as f64,
        samples,
        ranges,
        slices,
    }
}

#[cfg(test)]
mod tests;
