//! The campaign's stages, one function each: what a stage reads from the stages before
//! it and what it hands on are the named structs of [`Carried`], never tuples.

use super::{
    adequacy, best_step, design_rows, fmt_num, named, surface_prior, verify_settings, ClimbStep,
    Ctx, SolutionOut, StageResult,
};
use crate::calibrate;
use crate::check::{ClimbMethod, GoalKind, Stage, SurfaceDesign};
use crate::doe::Range;
use crate::plan::{self, Objective, Point};
use crate::stats::{self, Fit, FitOptions, Model, Order};
use serde::Serialize;

/// A `calibrate` stage (and the chain's follow-up) stops, unverified, once no point of its
/// box has a 1-in-1000 chance to pass in two rounds in a row: an out-of-reach target
/// is said after a few rounds, not after the whole budget.
const GIVE_UP: f64 = 1e-3;

/// A stage of the campaign, by what it does: the stage names of the runs, the events and
/// the reports come from here (and the spec's recorded tables are keyed by them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StageKind {
    Screen,
    Climb,
    Surface,
    Optimise,
    Calibrate,
    /// The calibration that follows a failed verification of the classic chain.
    FollowUp,
    Verify,
}

impl StageKind {
    pub fn of(stage: &Stage) -> StageKind {
        match stage {
            Stage::Screen { .. } => StageKind::Screen,
            Stage::Climb { .. } => StageKind::Climb,
            Stage::Surface { .. } => StageKind::Surface,
            Stage::Optimise { .. } => StageKind::Optimise,
            Stage::Calibrate { .. } => StageKind::Calibrate,
            Stage::Verify { .. } => StageKind::Verify,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            StageKind::Screen => "screen",
            StageKind::Climb => "climb",
            StageKind::Surface => "surface",
            StageKind::Optimise => "optimise",
            StageKind::Calibrate => "calibrate",
            StageKind::FollowUp => "follow-up",
            StageKind::Verify => "verify",
        }
    }
}

/// What the screen hands on: the factors it found significant and its linear model
/// (coded intercept, one slope per free parameter) that the climb follows, and its runs
/// (coded over `factors`, one value per objective) for a calibration after it.
pub(super) struct Screened {
    pub significant: Vec<String>,
    pub intercept: f64,
    pub slopes: Vec<f64>,
    pub factors: Vec<String>,
    pub ranges: Vec<Range>,
    pub coded: Vec<Vec<f64>>,
    pub values: Vec<Vec<f64>>,
}

/// What the climb hands on: its factors, its path and the step closest to the goal
/// (0-based), around which the surface is centred.
pub(super) struct ClimbPath {
    pub factors: Vec<String>,
    pub points: Vec<Point>,
    pub best: usize,
}

/// What the surface stage hands the optimisation: factors, ranges, coded runs, and the
/// reduced fit of each objective.
pub(super) struct SurfaceFits {
    pub factors: Vec<String>,
    pub ranges: Vec<Range>,
    pub runs: Vec<Vec<f64>>,
    pub fits: Vec<Fit>,
}

/// The optimisation's best solution: natural factor values and predicted responses.
pub(super) struct Optimum {
    pub factors: Vec<String>,
    pub natural: Vec<f64>,
    pub predicted: Vec<f64>,
}

/// A calibration's result, for the verification after it.
pub(super) struct Calibrated {
    pub out: super::CalibrateOut,
    pub cal: calibrate::Calibration,
}

/// What the stages so far have handed on.
#[derive(Default)]
pub(super) struct Carried {
    pub screen: Option<Screened>,
    pub climb: Option<ClimbPath>,
    pub surface: Option<SurfaceFits>,
    pub optimum: Option<Optimum>,
    pub calibrated: Option<Calibrated>,
}

impl Carried {
    /// The screen's significant factors, or every free parameter without a screen (or
    /// when it found none).
    fn significant_or_free(&self, ctx: &Ctx) -> Vec<String> {
        self.screen
            .as_ref()
            .map(|s| s.significant.clone())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| plan::free_parameters(ctx.spec))
    }
}

/// The campaign's walk through the spec's stages.
pub(super) struct Walk<'a> {
    pub objectives: &'a [Objective],
    /// The design's `alpha` (its screen's), for the stages after it.
    pub alpha: Option<f64>,
    pub carried: Carried,
}

impl Walk<'_> {
    fn primary(&self) -> &Objective {
        &self.objectives[0]
    }

    /// Run one stage: its result, then any stage it handed over to (a failed
    /// verification's follow-up).
    pub fn stage(&mut self, ctx: &mut Ctx, stage: &Stage) -> Result<Vec<StageResult>, String> {
        match stage {
            Stage::Screen {
                runs,
                centers,
                alpha,
            } => self.screen(ctx, *runs, *centers, *alpha).map(|r| vec![r]),
            Stage::Climb {
                method,
                steps,
                factors,
            } => self.climb(ctx, *method, *steps, factors).map(|r| vec![r]),
            Stage::Surface {
                design,
                centers,
                factors,
            } => self
                .surface(ctx, *design, *centers, factors)
                .map(|r| vec![r]),
            Stage::Optimise { .. } => self.optimise(ctx).map(|r| vec![r]),
            Stage::Calibrate {
                budget,
                initial,
                batch,
                factors,
                ..
            } => self
                .calibrate(ctx, *budget, *initial, *batch, factors)
                .map(|r| vec![r]),
            Stage::Verify {
                replicates,
                tolerance,
                budget,
            } => self.verify(ctx, *replicates as usize, *tolerance, *budget),
        }
    }

    fn screen(
        &mut self,
        ctx: &mut Ctx,
        runs: u32,
        centers: u32,
        alpha: f64,
    ) -> Result<StageResult, String> {
        let spec = ctx.spec;
        let (factors, design) = plan::screen_design(spec, runs, centers)?;
        let ranges = plan::ranges(spec, &factors);
        let points = plan::points(&design, &factors, &ranges);
        let ys = ctx.evaluate(StageKind::Screen, &points, self.objectives)?;
        let y: Vec<f64> = ys.iter().map(|r| r[0]).collect();
        let model = Model::standard(Order::Linear, &factors);
        let fit = stats::fit(
            &design.runs,
            &y,
            &model,
            &FitOptions {
                ranges: Some(ranges.clone()),
                ..FitOptions::default()
            },
        )
        .map_err(|e| format!("screen: {e}"))?;
        let sig: Vec<String> = fit
            .coefficients
            .iter()
            .skip(1)
            .filter(|c| c.p.is_some_and(|p| p < alpha))
            .map(|c| c.term.clone())
            .collect();
        let slopes = factors
            .iter()
            .map(|f| {
                fit.coefficients
                    .iter()
                    .find(|c| &c.term == f)
                    .map_or(0.0, |c| c.coded)
            })
            .collect();
        self.carried.screen = Some(Screened {
            significant: sig.clone(),
            intercept: fit.coefficients[0].coded,
            slopes,
            factors: factors.clone(),
            ranges: ranges.clone(),
            coded: design.runs.clone(),
            values: ys.clone(),
        });
        let primary = self.primary();
        Ok(StageResult::Screen {
            response: primary.label(),
            unit: primary.unit.clone(),
            design: design_rows(&points, &y),
            factors,
            alpha,
            significant: sig,
            fit: Box::new(fit),
        })
    }

    fn climb(
        &mut self,
        ctx: &mut Ctx,
        method: ClimbMethod,
        steps: u32,
        factors: &[String],
    ) -> Result<StageResult, String> {
        let spec = ctx.spec;
        let screen = self.carried.screen.as_ref();
        let factors = if factors.is_empty() {
            screen.map(|s| s.significant.clone()).unwrap_or_default()
        } else {
            factors.to_vec()
        };
        if factors.is_empty() {
            return Err("the screen found no significant factor, so there is nothing to climb: widen the ranges, add runs, or raise alpha".to_string());
        }
        let (intercept, slopes) = screen.map_or((0.0, &[][..]), |s| (s.intercept, &s.slopes[..]));
        let free = plan::free_parameters(spec);
        let slopes: Vec<f64> = factors
            .iter()
            .map(|f| {
                free.iter()
                    .position(|g| g == f)
                    .and_then(|i| slopes.get(i))
                    .copied()
                    .unwrap_or(0.0)
            })
            .collect();
        let primary = self.primary().clone();
        let points = plan::climb_points(
            spec,
            &factors,
            method,
            steps,
            (intercept, &slopes),
            primary.target,
        )?;
        let ys = ctx.evaluate(StageKind::Climb, &points, self.objectives)?;
        let y: Vec<f64> = ys.iter().map(|r| r[0]).collect();
        let rel: Vec<Option<f64>> = y
            .iter()
            .map(|v| primary.target.map(|t| 100.0 * (v - t).abs() / t.abs()))
            .collect();
        let best = best_step(&y, &rel, primary.kind);
        let steps_out = points
            .iter()
            .zip(&y)
            .zip(&rel)
            .enumerate()
            .map(|(i, ((p, v), r))| ClimbStep {
                step: i + 1,
                factors: named(&factors, &p.natural),
                response: *v,
                relative_error_percent: *r,
            })
            .collect();
        self.carried.climb = Some(ClimbPath {
            factors: factors.clone(),
            points,
            best,
        });
        Ok(StageResult::Climb {
            response: primary.label(),
            unit: primary.unit.clone(),
            factors,
            steps: steps_out,
            best_step: best + 1,
            target: primary.target,
        })
    }

    fn surface(
        &mut self,
        ctx: &mut Ctx,
        design: SurfaceDesign,
        centers: u32,
        factors: &[String],
    ) -> Result<StageResult, String> {
        let spec = ctx.spec;
        let (factors, ranges) = match (&self.carried.climb, factors.is_empty()) {
            (_, false) => (factors.to_vec(), plan::ranges(spec, factors)),
            (Some(c), true) => (c.factors.clone(), plan::surface_ranges(&c.points, c.best)),
            (None, true) => {
                let f = self.carried.significant_or_free(ctx);
                let r = plan::ranges(spec, &f);
                (f, r)
            }
        };
        let d = plan::surface_design(design, factors.len(), centers)?;
        let points = plan::points(&d, &factors, &ranges);
        let ys = ctx.evaluate(StageKind::Surface, &points, self.objectives)?;
        let alpha = self.alpha.unwrap_or(0.05);
        let mut fits = Vec::new();
        let mut first = None;
        for (k, o) in self.objectives.iter().enumerate() {
            let y: Vec<f64> = ys.iter().map(|r| r[k]).collect();
            let model = Model::standard(Order::Quadratic, &factors);
            let opts = FitOptions {
                ranges: Some(ranges.clone()),
                ..FitOptions::default()
            };
            let full = stats::fit(&d.runs, &y, &model, &opts)
                .map_err(|e| format!("surface ({}): {e}", o.label()))?;
            let red = stats::backward(&d.runs, &y, &model, &opts, alpha)
                .map_err(|e| format!("surface reduction ({}): {e}", o.label()))?;
            if k == 0 {
                first = Some((y.clone(), full.clone(), red.clone()));
            }
            fits.push(red.fit);
        }
        let (y, full, red) = first.ok_or("no objective")?;
        self.carried.surface = Some(SurfaceFits {
            factors: factors.clone(),
            ranges: ranges.clone(),
            runs: d.runs.clone(),
            fits,
        });
        let primary = self.primary();
        Ok(StageResult::Surface {
            response: primary.label(),
            unit: primary.unit.clone(),
            design: design_rows(&points, &y),
            factors,
            ranges,
            fit: Box::new(full),
            warnings: adequacy(&red.fit, alpha),
            reduced: Box::new(red.fit),
            removed: red.removed.iter().map(|r| r.term.clone()).collect(),
            alpha,
        })
    }

    fn optimise(&mut self, ctx: &mut Ctx) -> Result<StageResult, String> {
        let Some(SurfaceFits {
            factors,
            ranges,
            runs,
            fits,
        }) = &self.carried.surface
        else {
            return Err("there is no response surface to optimise".to_string());
        };
        let objectives = self.objectives;
        let mut goals = Vec::new();
        for (o, f) in objectives.iter().zip(fits) {
            let fitted: Vec<f64> = f.runs.iter().map(|r| r.actual).collect();
            let (lo, hi) = fitted
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(*v), b.max(*v))
                });
            let goal = match (o.kind, o.target) {
                (GoalKind::Target, Some(t)) => stats::Goal::Target(t),
                (GoalKind::Maximise, _) => stats::Goal::Maximize,
                (GoalKind::Minimise, _) => stats::Goal::Minimize,
                (GoalKind::Target, None) => {
                    return Err(format!("{} has no measured target", o.label()))
                }
            };
            goals.push(stats::ResponseGoal::new(
                &o.label(),
                stats::Surface::of(f),
                goal,
                lo,
                hi,
            ));
        }
        let oo = stats::OptimizeOptions {
            starts: runs.clone(),
            seed: ctx.spec.study.seed,
            ranges: Some(ranges.clone()),
            ..stats::OptimizeOptions::default()
        };
        let mut opt =
            stats::optimize(&goals, factors.len(), &oo).map_err(|e| format!("optimise: {e}"))?;
        // Equally desirable solutions (a target met on a whole set of points) are ranked
        // by how well the primary surface predicts there: smallest x₀ᵀ(XᵀX)⁻¹x₀ first, the
        // point a verification is most likely to confirm, rather than wherever a start
        // landed.
        let lev = |c: &[f64]| stats::leverage(&fits[0], c).unwrap_or(f64::MAX);
        let tier = |d: f64| (d * 1e6).round() as i64;
        opt.solutions.sort_by(|a, b| {
            tier(b.desirability)
                .cmp(&tier(a.desirability))
                .then(lev(&a.coded).total_cmp(&lev(&b.coded)))
        });
        let solutions: Vec<SolutionOut> = opt
            .solutions
            .iter()
            .map(|s| SolutionOut {
                factors: named(
                    factors,
                    s.natural
                        .as_deref()
                        .unwrap_or(&crate::doe::to_natural(&s.coded, ranges)),
                ),
                coded: s.coded.clone(),
                predicted: objectives
                    .iter()
                    .zip(&s.predicted)
                    .map(|(o, v)| (o.label(), *v))
                    .collect(),
                desirability: s.desirability,
            })
            .collect();
        // A factor no reduced model keeps has no say in the optimum: hold it at the middle
        // of its range rather than wherever a start left it (often on a bound), and say so.
        let mut notes = opt.notes.clone();
        let dropped: Vec<usize> = (0..factors.len())
            .filter(|&i| {
                fits.iter()
                    .all(|f| f.model.terms.iter().all(|t| t.powers.get(i) == Some(&0)))
            })
            .collect();
        for s in opt.solutions.iter_mut() {
            for &i in &dropped {
                s.coded[i] = 0.0;
                s.natural = None;
            }
        }
        for &i in &dropped {
            let r = &ranges[i];
            notes.push(format!(
                "{} is in no term of the reduced model: held at the middle of its range, {}",
                factors[i],
                fmt_num(r.center())
            ));
        }
        let result = StageResult::Optimise {
            factors: factors.clone(),
            goals: objectives.iter().map(|o| o.label()).collect(),
            solutions,
            solution_set_dimension: opt.solution_set_dimension,
            notes,
        };
        if let Some(best) = opt.solutions.first() {
            self.carried.optimum = Some(Optimum {
                factors: factors.clone(),
                natural: crate::doe::to_natural(&best.coded, ranges),
                predicted: best.predicted.clone(),
            });
        }
        Ok(result)
    }

    fn calibrate(
        &mut self,
        ctx: &mut Ctx,
        budget: u32,
        initial: u32,
        batch: u32,
        factors: &[String],
    ) -> Result<StageResult, String> {
        let spec = ctx.spec;
        let c = &self.carried;
        let listed = !factors.is_empty();
        let (factors, ranges, prior) = match (&c.surface, &c.climb, !listed) {
            (_, _, false) => (factors.to_vec(), plan::ranges(spec, factors), Vec::new()),
            (Some(s), _, true) => (
                s.factors.clone(),
                s.ranges.clone(),
                surface_prior(&s.runs, &s.fits),
            ),
            (None, Some(p), true) => (
                p.factors.clone(),
                plan::surface_ranges(&p.points, p.best),
                Vec::new(),
            ),
            (None, None, true) => {
                let f = c.significant_or_free(ctx);
                let r = plan::ranges(spec, &f);
                (f, r, Vec::new())
            }
        };
        // After a screen (and nothing between), its runs start the calibration.
        let (prior, prior_extra_var) = match (&c.screen, &c.surface, &c.climb, listed) {
            (Some(s), None, None, false) if prior.is_empty() => {
                screen_prior(s, &factors, self.objectives.len())
            }
            _ => (prior, Vec::new()),
        };
        let (replicates, tolerance) = verify_settings(spec);
        let o = calibrate::Options {
            budget: budget as usize,
            initial: initial as usize,
            batch: batch as usize,
            replicates,
            tolerance: Some(tolerance),
            seed: spec.study.seed,
            prior,
            prior_extra_var,
            give_up: Some(GIVE_UP),
            ..calibrate::Options::default()
        };
        let (out, cal) = ctx.calibrate(
            StageKind::Calibrate,
            self.objectives,
            &factors,
            &ranges,
            &o,
            false,
        )?;
        let r = StageResult::Calibrate(Box::new(out.clone()));
        self.carried.calibrated = Some(Calibrated { out, cal });
        Ok(r)
    }

    fn verify(
        &mut self,
        ctx: &mut Ctx,
        replicates: usize,
        tolerance: f64,
        budget: u32,
    ) -> Result<Vec<StageResult>, String> {
        let objectives = self.objectives;
        if let Some(Calibrated { out, cal }) = &self.carried.calibrated {
            return ctx
                .verify_calibrated(out, cal, objectives, replicates, tolerance)
                .map(|r| vec![r]);
        }
        let Some(optimum) = &self.carried.optimum else {
            return Err("the optimisation found no solution to verify".to_string());
        };
        let surface = self.carried.surface.as_ref();
        let (result, runs) = ctx.verify_optimum(
            objectives,
            optimum,
            surface,
            replicates,
            tolerance,
            self.alpha.unwrap_or(0.05),
        )?;
        let mut out = vec![result];
        // A failed verification hands over to a calibration that starts from every run so
        // far, within its budget.
        if let (
            StageResult::Verify {
                passed: Some(false),
                ..
            },
            Some(s),
            true,
        ) = (&out[0], surface, budget > 0)
        {
            let mut prior = surface_prior(&s.runs, &s.fits);
            let coded = crate::doe::to_coded(&optimum.natural, &s.ranges);
            for row in &runs {
                prior.push((coded.clone(), row.clone()));
            }
            let o = calibrate::Options {
                budget: budget as usize,
                replicates,
                tolerance: Some(tolerance),
                seed: ctx.spec.study.seed,
                prior,
                give_up: Some(GIVE_UP),
                ..calibrate::Options::default()
            };
            let (follow, _) = ctx.calibrate(
                StageKind::FollowUp,
                objectives,
                &s.factors,
                &s.ranges,
                &o,
                true,
            )?;
            out.push(StageResult::Calibrate(Box::new(follow)));
        }
        Ok(out)
    }
}

/// A run handed to a calibration: its coded point and one value per objective.
type PriorRun = (Vec<f64>, Vec<f64>);

/// A screen's runs as the prior runs of a calibration over `factors` (a subset of the
/// screen's): each run's point in those factors and its values. The factors the
/// calibration holds at mid-range were at their ends in the screen; their effects on
/// objective k, from a main-effect fit of its screen values, enter as a known extra
/// variance, Σⱼ (β̂ₖⱼ xᵢⱼ)², so that the surrogates weigh the run accordingly (centre runs
/// have none). Nothing when a fit is impossible (a saturated design).
fn screen_prior(
    s: &Screened,
    factors: &[String],
    objectives: usize,
) -> (Vec<PriorRun>, Vec<Vec<f64>>) {
    let none = (Vec::new(), Vec::new());
    let Some(keep) = factors
        .iter()
        .map(|f| s.factors.iter().position(|g| g == f))
        .collect::<Option<Vec<usize>>>()
    else {
        return none;
    };
    let model = Model::standard(Order::Linear, &s.factors);
    let opts = FitOptions {
        ranges: Some(s.ranges.clone()),
        ..FitOptions::default()
    };
    let mut slopes: Vec<Vec<f64>> = Vec::new();
    for k in 0..objectives {
        let y: Vec<f64> = s.values.iter().map(|r| r[k]).collect();
        let Ok(fit) = stats::fit(&s.coded, &y, &model, &opts) else {
            return none;
        };
        let b: Vec<f64> = s
            .factors
            .iter()
            .map(|f| {
                let c = fit.coefficients.iter().find(|c| &c.term == f);
                c.map_or(0.0, |c| c.coded)
            })
            .collect();
        if b.iter().any(|v| !v.is_finite()) {
            return none;
        }
        slopes.push(b);
    }
    let prior = s
        .coded
        .iter()
        .zip(&s.values)
        .map(|(x, y)| (keep.iter().map(|&j| x[j]).collect(), y.clone()))
        .collect();
    let extra = s
        .coded
        .iter()
        .map(|x| {
            slopes
                .iter()
                .map(|b| {
                    (0..x.len())
                        .filter(|j| !keep.contains(j))
                        .map(|j| (b[j] * x[j]).powi(2))
                        .sum()
                })
                .collect()
        })
        .collect();
    (prior, extra)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2² factorial plus a centre run, y = 10 + 2 a + 0.5 b exactly: calibrating over
    /// `a` alone, each run keeps its a and its value, and carries b's fitted effect,
    /// (0.5 · ±1)² = 0.25, as extra variance (the centre run none).
    #[test]
    fn a_screens_runs_start_a_calibration_over_its_significant_factors() {
        let coded = vec![
            vec![-1.0, -1.0],
            vec![1.0, -1.0],
            vec![-1.0, 1.0],
            vec![1.0, 1.0],
            vec![0.0, 0.0],
        ];
        let values: Vec<Vec<f64>> = coded
            .iter()
            .map(|x| vec![10.0 + 2.0 * x[0] + 0.5 * x[1]])
            .collect();
        let s = Screened {
            significant: vec!["a".into()],
            intercept: 10.0,
            slopes: vec![2.0, 0.5],
            factors: vec!["a".into(), "b".into()],
            ranges: vec![Range::new(0.0, 1.0), Range::new(0.0, 1.0)],
            coded,
            values: values.clone(),
        };
        let (prior, extra) = screen_prior(&s, &["a".to_string()], 1);
        assert_eq!(prior.len(), 5);
        for (i, (x, y)) in prior.iter().enumerate() {
            assert_eq!(x, &vec![s.coded[i][0]]);
            assert_eq!(y, &values[i]);
        }
        for (i, e) in extra.iter().enumerate() {
            let want = if i == 4 { 0.0 } else { 0.25 };
            assert!((e[0] - want).abs() < 1e-12, "run {i}: {}", e[0]);
        }
        // a factor the screen did not have: no prior
        assert!(screen_prior(&s, &["c".to_string()], 1).0.is_empty());
    }
}
