//! Re-calibration of free parameters against all measurements together: bounded
//! Levenberg–Marquardt on the standardised residuals, in coded units (0 … 1 over each
//! parameter's range). Sensitivities are forward finite differences (backward at the upper
//! bound) of simulations through the store, with the same replicate seeds at every point
//! (common random numbers), so the differences are not swamped by seed noise. The
//! residual σ are given (a diagnosis holds those of the compared model) or those of the
//! starting point, and held through the fit and in its final comparison: one fixed
//! objective, so the fitted misfit never exceeds the starting one.

use super::compare::{self, Comparison, Simulated};
use super::Sim;
use crate::check::Spec;
use indexmap::IndexMap;
use serde::Serialize;

/// Finite-difference step, coded units.
pub const FD_STEP: f64 = 0.15;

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
}

struct Objective<'a> {
    spec: &'a Spec,
    sim: &'a Sim<'a>,
    free: &'a [String],
    base: IndexMap<String, f64>,
    sigma: Vec<(f64, bool)>,
    evaluations: usize,
    label: &'a str,
}

impl Objective<'_> {
    fn point(&self, u: &[f64]) -> IndexMap<String, f64> {
        let mut p = self.base.clone();
        for (name, c) in self.free.iter().zip(u) {
            let par = &self.spec.parameters[name];
            p.insert(
                name.clone(),
                par.low + c.clamp(0.0, 1.0) * (par.high - par.low),
            );
        }
        p
    }
    fn eval(&mut self, u: &[f64]) -> Result<(Vec<f64>, Vec<Simulated>), String> {
        self.evaluations += 1;
        let sims = compare::simulate(self.spec, &self.point(u), self.sim, self.label)?;
        let z = self
            .spec
            .measurements
            .iter()
            .zip(&sims)
            .zip(&self.sigma)
            .map(|((m, s), sg)| (m.value - s.mean) / sg.0)
            .collect();
        Ok((z, sims))
    }
}

fn ss(z: &[f64]) -> f64 {
    z.iter().map(|v| v * v).sum()
}

/// Fit `free` (parameters of `spec`, each with a range) starting from `start`, at most
/// `iterations` Jacobian evaluations, with the residual σ given or those of `start`. With
/// no free parameter it is the comparison at `start`.
pub fn refit(
    spec: &Spec,
    start: &IndexMap<String, f64>,
    free: &[String],
    sim: &Sim,
    iterations: usize,
    label: &str,
    sigma: Option<&[(f64, bool)]>,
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
    let sims0 = compare::simulate(spec, start, sim, label)?;
    let sigma: Vec<(f64, bool)> = match sigma {
        Some(s) if s.len() == spec.measurements.len() => s.to_vec(),
        Some(_) => return Err("one σ per measurement expected".into()),
        None => compare::sigmas(spec, &sims0),
    };
    let first = compare::summarise_with(spec, start, &sims0, 0, Some(&sigma));
    let mut obj = Objective {
        spec,
        sim,
        free,
        base: start.clone(),
        sigma,
        evaluations: 1,
        label,
    };
    let mut u: Vec<f64> = free
        .iter()
        .map(|f| {
            let p = &spec.parameters[f];
            ((start[f] - p.low) / (p.high - p.low)).clamp(0.0, 1.0)
        })
        .collect();
    let mut z: Vec<f64> = spec
        .measurements
        .iter()
        .zip(&sims0)
        .zip(&obj.sigma)
        .map(|((m, s), sg)| (m.value - s.mean) / sg.0)
        .collect();
    let mut sims = sims0;
    let mut lambda = 1e-2;
    let mut done = 0;
    let p = free.len();
    while done < iterations && p > 0 {
        done += 1;
        // Jacobian columns dz/du_j
        let mut jac: Vec<Vec<f64>> = Vec::with_capacity(p);
        for j in 0..p {
            let h = if u[j] + FD_STEP <= 1.0 {
                FD_STEP
            } else {
                -FD_STEP
            };
            let mut v = u.clone();
            v[j] += h;
            let (zj, _) = obj.eval(&v)?;
            jac.push(zj.iter().zip(&z).map(|(a, b)| (a - b) / h).collect());
        }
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
            let (zv, sv) = obj.eval(&v)?;
            if ss(&zv) < ss(&z) {
                u = v;
                z = zv;
                sims = sv;
                lambda = (lambda / 3.0).max(1e-6);
                improved = true;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let best_point = obj.point(&u);
    let best = compare::summarise_with(spec, &best_point, &sims, p, Some(&obj.sigma));
    Ok(Refit {
        free: free.to_vec(),
        start: first,
        best,
        iterations: done,
        evaluations: obj.evaluations,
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
