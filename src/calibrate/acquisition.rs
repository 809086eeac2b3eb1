//! What the surrogates say about a point: the probability that replicate runs there pass
//! verification, the expected misfit, the expected improvement of the misfit, and the
//! search for the best point in the coded box.

use super::gp::{Gp, Prediction};
use super::Target;
use crate::rng::SplitMix64;
use statrs::function::erf::erfc;

/// Standard normal upper tail Φc(x), and its logarithm without underflow.
fn log_upper_tail(x: f64) -> f64 {
    if x < 8.0 {
        (0.5 * erfc(x / std::f64::consts::SQRT_2)).ln()
    } else {
        // asymptotic series (Abramowitz & Stegun 26.2.12), relative error < 1e-6 at x ≥ 8
        let x2 = x * x;
        -0.5 * x2 - (x * (2.0 * std::f64::consts::PI).sqrt()).ln()
            + (1.0 - 1.0 / x2 + 3.0 / (x2 * x2)).ln()
    }
}

/// log P(|δ + √v Z| ≤ t) for Z standard normal (t ≥ 0, v > 0).
pub fn log_band_probability(delta: f64, v: f64, t: f64) -> f64 {
    let s = v.sqrt();
    let d = delta.abs();
    if s <= 0.0 || !s.is_finite() {
        return if d <= t { 0.0 } else { f64::NEG_INFINITY };
    }
    // P = Φc((d − t)/s) − Φc((d + t)/s)
    let a = log_upper_tail((d - t) / s);
    let b = log_upper_tail((d + t) / s);
    let r = (b - a).exp();
    if r >= 1.0 {
        f64::NEG_INFINITY
    } else {
        a + (-r).ln_1p()
    }
}

/// The view of all surrogates at one point.
pub struct View<'a> {
    pub gps: &'a [Gp],
    pub targets: &'a [Target],
    /// Verification half-band of each target (analysis units): a mean of the verifying
    /// runs passes when it lies within ± band of the target.
    pub bands: &'a [f64],
    /// Variance of the mean of the verifying runs, per target.
    pub mean_var: &'a [f64],
}

impl View<'_> {
    pub fn predict(&self, p: &[f64]) -> Vec<Prediction> {
        self.gps.iter().map(|g| g.predict(p)).collect()
    }

    /// log P(a verification at `p` passes every target), targets taken as independent.
    pub fn log_pass(&self, p: &[f64]) -> f64 {
        self.predict(p)
            .iter()
            .zip(self.targets)
            .zip(self.bands.iter().zip(self.mean_var))
            .map(|((pr, t), (b, mv))| {
                log_band_probability(pr.mean - t.value, pr.sd * pr.sd + mv, *b)
            })
            .sum()
    }

    /// The misfit at `p` if the surrogate means were the truth: Σ ((μ − y)/band)².
    pub fn misfit_of_mean(&self, p: &[f64]) -> f64 {
        self.predict(p)
            .iter()
            .zip(self.targets)
            .zip(self.bands)
            .map(|((pr, t), b)| ((pr.mean - t.value) / b).powi(2))
            .sum()
    }

    /// Expected improvement of the misfit below `best`, by a fixed set of standard normal
    /// draws per target (the same draws at every point, so the criterion is smooth in p).
    pub fn expected_improvement(&self, p: &[f64], best: f64, draws: &[Vec<f64>]) -> f64 {
        let pr = self.predict(p);
        let mut total = 0.0;
        for z in draws {
            let chi2: f64 = pr
                .iter()
                .zip(self.targets)
                .zip(self.bands)
                .zip(z)
                .map(|(((pr, t), b), z)| ((pr.mean + pr.sd * z - t.value) / b).powi(2))
                .sum();
            total += (best - chi2).max(0.0);
        }
        total / draws.len() as f64
    }
}

/// Antithetic standard normal draws, `n` pairs of vectors of length `k`, from `seed`.
pub fn normal_draws(n: usize, k: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = SplitMix64::new(seed);
    let mut out = Vec::with_capacity(2 * n);
    for _ in 0..n {
        let z: Vec<f64> = (0..k).map(|_| super::normal(&mut rng)).collect();
        out.push(z.iter().map(|v| -v).collect());
        out.push(z);
    }
    out
}

/// The point of the coded box [−1, 1]^d that maximises `score`: the best of a seeded
/// uniform candidate set, the `anchors` (points already run) and small moves around the
/// best anchors, then refined by a bounded compass search from the three best.
pub fn maximise(
    score: &dyn Fn(&[f64]) -> f64,
    d: usize,
    anchors: &[Vec<f64>],
    seed: u64,
) -> (Vec<f64>, f64) {
    let mut rng = SplitMix64::new(seed);
    let mut cands: Vec<Vec<f64>> = (0..(256 * d).clamp(512, 4096))
        .map(|_| (0..d).map(|_| rng.range(-1.0, 1.0)).collect())
        .collect();
    let mut ranked: Vec<(f64, usize)> = anchors
        .iter()
        .enumerate()
        .map(|(i, a)| (score(a), i))
        .collect();
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    for (_, i) in ranked.iter().take(5) {
        for _ in 0..64 {
            cands.push(
                anchors[*i]
                    .iter()
                    .map(|v| (v + 0.15 * super::normal(&mut rng)).clamp(-1.0, 1.0))
                    .collect(),
            );
        }
    }
    cands.extend(anchors.iter().cloned());
    let mut scored: Vec<(f64, usize)> = cands
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let s = score(c);
            (if s.is_nan() { f64::NEG_INFINITY } else { s }, i)
        })
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut best = (cands[scored[0].1].clone(), scored[0].0);
    for (s0, i) in scored.iter().take(3) {
        let (p, s) = compass(score, cands[*i].clone(), *s0);
        if s > best.1 {
            best = (p, s);
        }
    }
    best
}

/// Bounded compass (coordinate pattern) search: steps of 0.1 halved to 1e-3.
fn compass(score: &dyn Fn(&[f64]) -> f64, mut p: Vec<f64>, mut s: f64) -> (Vec<f64>, f64) {
    let mut step = 0.1;
    let mut evals = 0;
    while step > 1e-3 && evals < 400 {
        let mut moved = false;
        for k in 0..p.len() {
            for dir in [1.0, -1.0] {
                let mut q = p.clone();
                q[k] = (q[k] + dir * step).clamp(-1.0, 1.0);
                if q[k] == p[k] {
                    continue;
                }
                evals += 1;
                let sq = score(&q);
                if sq > s {
                    p = q;
                    s = sq;
                    moved = true;
                    break;
                }
            }
        }
        if !moved {
            step *= 0.5;
        }
    }
    (p, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_probability_matches_the_normal_cdf() {
        // P(|Z| ≤ 1.959964) = 0.95 (normal table), to 1e-6
        assert!((log_band_probability(0.0, 1.0, 1.959_964).exp() - 0.95).abs() < 1e-6);
        // shifted: P(−1 ≤ 1 + Z ≤ 1) = Φ(0) − Φ(−2) = 0.5 − 0.022750 = 0.477250
        assert!((log_band_probability(1.0, 1.0, 1.0).exp() - 0.477_250).abs() < 1e-6);
        // far tail stays finite and ordered
        let a = log_band_probability(40.0, 1.0, 1.0);
        let b = log_band_probability(30.0, 1.0, 1.0);
        assert!(a.is_finite() && b.is_finite() && a < b, "{a} {b}");
    }

    #[test]
    fn maximise_finds_an_interior_peak() {
        let f = |p: &[f64]| -((p[0] - 0.3).powi(2) + (p[1] + 0.6).powi(2));
        let (p, _) = maximise(&f, 2, &[], 3);
        // tolerance: the compass search's final step, 1e-3
        assert!(
            (p[0] - 0.3).abs() < 2e-3 && (p[1] + 0.6).abs() < 2e-3,
            "{p:?}"
        );
    }
}
