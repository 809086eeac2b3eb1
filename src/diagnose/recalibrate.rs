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
}

/// What a search sees: z (one per measurement) at a coded point, through the store.
pub trait Objective {
    fn dims(&self) -> usize;
    fn z(&mut self, u: &[f64]) -> Result<Vec<f64>, String>;
}

/// A way to minimise Σ z² over the coded box [0, 1]^p from a start; returns the
/// iterations it made. The caller keeps the best point the objective was asked about.
pub trait Search {
    fn minimise(&self, f: &mut dyn Objective, start: &[f64]) -> Result<usize, String>;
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

/// The scan of a p-dimensional box: with p ≤ 2 a grid at 0.15, 0.5, 0.85 (3 or 9 points);
/// beyond that the centre and the 2p axial points at 0.15 and 0.85.
pub fn scan_points(p: usize) -> Vec<Vec<f64>> {
    const L: [f64; 3] = [0.15, 0.5, 0.85];
    match p {
        0 => Vec::new(),
        1 => L.iter().map(|&a| vec![a]).collect(),
        2 => L
            .iter()
            .flat_map(|&a| L.iter().map(move |&b| vec![a, b]))
            .collect(),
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
    base: IndexMap<String, f64>,
    noise: Vec<Noise>,
    plan: Vec<usize>,
    evaluations: usize,
    label: &'a str,
    best: Option<(f64, Vec<f64>, Vec<Simulated>)>,
    evaluated: Vec<(Vec<f64>, f64)>,
}

impl Fit<'_> {
    fn point(&self, u: &[f64]) -> IndexMap<String, f64> {
        coded_point(self.spec, &self.base, self.free, u)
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
        self.free.len()
    }
    fn z(&mut self, u: &[f64]) -> Result<Vec<f64>, String> {
        self.evaluations += 1;
        let sims =
            compare::simulate_plan(self.spec, &self.point(u), self.sim, self.label, &self.plan)?;
        let z: Vec<f64> = self
            .spec
            .measurements
            .iter()
            .zip(&sims)
            .zip(&self.noise)
            .map(|((m, s), n)| compare::normal_score((m.value - s.mean) / n.sigma, n.df))
            .collect();
        let chi2 = ss(&z);
        self.evaluated.push((u.to_vec(), chi2));
        if self.best.as_ref().is_none_or(|b| chi2 < b.0) {
            self.best = Some((chi2, u.to_vec(), sims));
        }
        Ok(z)
    }
}

fn ss(z: &[f64]) -> f64 {
    z.iter().map(|v| v * v).sum()
}

/// Fit `free` (parameters of `spec`, each with a range) starting from `start` with
/// `search`, the residual noise given or that of `start` (its replicate plan included).
/// With no free parameter it is the comparison at `start`.
pub fn refit(
    spec: &Spec,
    start: &IndexMap<String, f64>,
    free: &[String],
    sim: &Sim,
    search: &dyn Search,
    label: &str,
    noise: Option<&[Noise]>,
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
    let mut fit = Fit {
        spec,
        sim,
        free,
        base: start.clone(),
        plan,
        noise,
        evaluations: 0,
        label,
        best: None,
        evaluated: Vec::new(),
    };
    let u0: Vec<f64> = free
        .iter()
        .map(|f| {
            let p = &spec.parameters[f];
            ((start[f] - p.low) / (p.high - p.low)).clamp(0.0, 1.0)
        })
        .collect();
    let sims0 = compare::simulate_plan(spec, start, sim, label, &fit.plan)?;
    let first = compare::summarise_with(spec, start, &sims0, 0, Some(&fit.noise));
    let iterations = search.minimise(&mut fit, &u0)?;
    let (u, sims) = match fit.best.take() {
        Some((_, u, s)) => (u, s),
        None => (u0, sims0),
    };
    let best_point = fit.point(&u);
    let best = compare::summarise_with(spec, &best_point, &sims, free.len(), Some(&fit.noise));
    Ok(Refit {
        free: free.to_vec(),
        start: first,
        best,
        iterations,
        evaluations: fit.evaluations.max(1),
        evaluated: fit.evaluated,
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
