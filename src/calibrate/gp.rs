//! A Gaussian-process surrogate of one noisy response over the coded factor box
//! [−1, 1]^d: Matérn-5/2 kernel with one length scale per factor (ARD), a constant mean
//! (the data's mean), a signal variance and a noise variance, all fitted by maximising the
//! log marginal likelihood plus weak log-normal priors (a MAP estimate: with a handful of
//! points in four dimensions the bare likelihood happily explains everything as noise or
//! nothing as noise). The noise is estimated, never assumed: replicated points inform it
//! through the likelihood, and [`pure_error`] reports the replicate-only estimate beside it.
//!
//! Rasmussen & Williams (2006), *Gaussian Processes for Machine Learning*, eqs. 2.25–2.26
//! (prediction), 5.8–5.9 (log marginal likelihood and its gradient), 4.17 (Matérn ν = 5/2).
//!
//! Everything is plain scalar f64 arithmetic in a fixed order (own Cholesky, no BLAS, no
//! fused multiply–add): the same data give the same surrogate bit for bit on any x86-64.

use super::lbfgs;

/// √5.
const SQRT5: f64 = 2.236_067_977_499_79;

/// Bounds of the log hyperparameters (standardised response, coded inputs).
const LOG_LS: (f64, f64) = (-3.0, 3.0); // length scale 0.05 … 20 coded units
const LOG_SF2: (f64, f64) = (-4.6, 4.6); // signal variance 0.01 … 100
const LOG_SN2: (f64, f64) = (-13.8, 0.7); // noise variance 1e-6 … 2
/// Priors (mean, sd) of the log hyperparameters.
const PRIOR_LS: (f64, f64) = (0.2, 1.0);
const PRIOR_SF2: (f64, f64) = (0.0, 1.5);
const PRIOR_SN2: (f64, f64) = (-3.0, 2.0);

/// Fitted hyperparameters, in the standardised response's units.
#[derive(Clone, Debug, PartialEq)]
pub struct Hyper {
    pub length: Vec<f64>,
    pub signal_var: f64,
    pub noise_var: f64,
}

/// A fitted process: the data, the hyperparameters and the factorisation.
#[derive(Clone, Debug)]
pub struct Gp {
    x: Vec<Vec<f64>>,
    /// The observations, original units.
    y: Vec<f64>,
    /// Variance of each observation beyond the run-to-run noise, standardised units (0
    /// for a run made as the others; an earlier stage's run with other factors set
    /// elsewhere carries what they add).
    extra: Vec<f64>,
    /// Standardisation of the response: y = mean + scale · ỹ.
    mean: f64,
    scale: f64,
    pub hyper: Hyper,
    /// Lower Cholesky factor of K + σ²ₙ I + diag(extra), row-major n × n.
    chol: Vec<f64>,
    /// (K + σ²ₙ I)⁻¹ ỹ.
    alpha: Vec<f64>,
    /// Log marginal likelihood at the fitted hyperparameters (standardised data).
    pub log_likelihood: f64,
}

/// A prediction of the latent (noise-free) response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    pub mean: f64,
    /// Standard deviation of the latent function (noise excluded).
    pub sd: f64,
}

fn matern(r: f64) -> f64 {
    (1.0 + SQRT5 * r + 5.0 / 3.0 * r * r) * (-SQRT5 * r).exp()
}

fn scaled_dist(a: &[f64], b: &[f64], length: &[f64]) -> f64 {
    let mut s = 0.0;
    for ((x, y), l) in a.iter().zip(b).zip(length) {
        let d = (x - y) / l;
        s += d * d;
    }
    s.sqrt()
}

/// In-place lower Cholesky factor of a symmetric positive-definite row-major n × n
/// matrix; `None` when it is not positive definite.
fn cholesky(a: &mut [f64], n: usize) -> Option<()> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return None;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
        for i in 0..j {
            a[i * n + j] = 0.0;
        }
    }
    Some(())
}

/// Solve L z = b (forward substitution).
fn forward(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// Solve Lᵀ z = b (back substitution).
fn backward(l: &[f64], n: usize, b: &mut [f64]) {
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// The factorised covariance of the data under `h` (each point's `extra` variance added
/// to the noise): (L, α, log-likelihood), with a growing jitter when the matrix is
/// numerically singular.
fn factor(
    x: &[Vec<f64>],
    y: &[f64],
    extra: &[f64],
    h: &Hyper,
) -> Option<(Vec<f64>, Vec<f64>, f64)> {
    let n = x.len();
    let mut jitter = 0.0;
    for _ in 0..6 {
        let mut k = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..=i {
                let v = h.signal_var * matern(scaled_dist(&x[i], &x[j], &h.length));
                k[i * n + j] = v;
                k[j * n + i] = v;
            }
            k[i * n + i] += h.noise_var + extra[i] + jitter;
        }
        if cholesky(&mut k, n).is_some() {
            let mut alpha = y.to_vec();
            forward(&k, n, &mut alpha);
            let quad: f64 = alpha.iter().map(|v| v * v).sum();
            backward(&k, n, &mut alpha);
            let logdet: f64 = (0..n).map(|i| k[i * n + i].ln()).sum();
            let ll = -0.5 * quad - logdet - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
            return Some((k, alpha, ll));
        }
        jitter = if jitter == 0.0 { 1e-10 } else { jitter * 100.0 };
    }
    None
}

/// Log posterior (marginal likelihood + priors) of the log hyperparameters θ =
/// (log ℓ₁ … log ℓ_d, log σ²_f, log σ²_n) and its gradient.
fn objective(x: &[Vec<f64>], y: &[f64], extra: &[f64], theta: &[f64]) -> Option<(f64, Vec<f64>)> {
    let n = x.len();
    let d = theta.len() - 2;
    let h = hyper_of(theta);
    let (l, alpha, ll) = factor(x, y, extra, &h)?;
    // W = ααᵀ − K⁻¹ (K⁻¹ from the factor, column by column)
    let mut kinv = vec![0.0; n * n];
    for c in 0..n {
        let mut e = vec![0.0; n];
        e[c] = 1.0;
        forward(&l, n, &mut e);
        backward(&l, n, &mut e);
        for r in 0..n {
            kinv[r * n + c] = e[r];
        }
    }
    let mut grad = vec![0.0; d + 2];
    for i in 0..n {
        for j in 0..n {
            let w = alpha[i] * alpha[j] - kinv[i * n + j];
            let r = scaled_dist(&x[i], &x[j], &h.length);
            let e = (-SQRT5 * r).exp();
            let kf = h.signal_var * (1.0 + SQRT5 * r + 5.0 / 3.0 * r * r) * e;
            grad[d] += 0.5 * w * kf;
            if i == j {
                grad[d + 1] += 0.5 * w * h.noise_var;
            }
            // ∂k/∂log ℓ_m = σ²_f (5/3)(1 + √5 r) e^{−√5 r} Δ_m²/ℓ_m²
            let common = h.signal_var * 5.0 / 3.0 * (1.0 + SQRT5 * r) * e;
            for m in 0..d {
                let dm = (x[i][m] - x[j][m]) / h.length[m];
                grad[m] += 0.5 * w * common * dm * dm;
            }
        }
    }
    let mut value = ll;
    let mut prior = |v: f64, (mu, sd): (f64, f64), g: &mut f64| {
        value -= 0.5 * ((v - mu) / sd).powi(2);
        *g -= (v - mu) / (sd * sd);
    };
    for m in 0..d {
        prior(theta[m], PRIOR_LS, &mut grad[m]);
    }
    prior(theta[d], PRIOR_SF2, &mut grad[d]);
    prior(theta[d + 1], PRIOR_SN2, &mut grad[d + 1]);
    Some((value, grad))
}

fn hyper_of(theta: &[f64]) -> Hyper {
    let d = theta.len() - 2;
    Hyper {
        length: theta[..d].iter().map(|v| v.exp()).collect(),
        signal_var: theta[d].exp(),
        noise_var: theta[d + 1].exp(),
    }
}

fn bounds(d: usize) -> Vec<(f64, f64)> {
    let mut b = vec![LOG_LS; d];
    b.push(LOG_SF2);
    b.push(LOG_SN2);
    b
}

/// Standardisation of the responses: (mean, scale), scale 1 for constant data.
fn standardise(y: &[f64]) -> (f64, f64) {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let var = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n.max(1.0);
    let scale = if var > 0.0 { var.sqrt() } else { 1.0 };
    (mean, scale)
}

impl Gp {
    /// Fit a process to responses `y` at coded points `x` (at least one point), the
    /// hyperparameters by MAP from several deterministic starts.
    pub fn fit(x: &[Vec<f64>], y: &[f64]) -> Result<Gp, String> {
        Gp::fit_with_extra(x, y, &vec![0.0; y.len()])
    }

    /// [`Gp::fit`] where observation i has a known variance `extra[i]` (original units²)
    /// beyond the run-to-run noise, which is fitted over all of them alike.
    pub fn fit_with_extra(x: &[Vec<f64>], y: &[f64], extra: &[f64]) -> Result<Gp, String> {
        if x.is_empty() || x.len() != y.len() || extra.len() != y.len() {
            return Err("a surrogate needs at least one point and one value per point".into());
        }
        if y.iter().chain(extra).any(|v| !v.is_finite()) || extra.iter().any(|v| *v < 0.0) {
            return Err("a surrogate cannot be fitted to a non-finite response".into());
        }
        let d = x[0].len();
        let (mean, scale) = standardise(y);
        let ys: Vec<f64> = y.iter().map(|v| (v - mean) / scale).collect();
        let es: Vec<f64> = extra.iter().map(|v| v / (scale * scale)).collect();
        let b = bounds(d);
        let mut starts: Vec<Vec<f64>> = Vec::new();
        for (ls, sn) in [(0.2, -3.0), (-0.7, -5.0), (1.0, -1.5), (0.2, -8.0)] {
            let mut t = vec![ls; d];
            t.push(0.0);
            t.push(sn);
            starts.push(t);
        }
        let mut best: Option<(f64, Vec<f64>)> = None;
        for s in starts {
            let f = |t: &[f64]| {
                objective(x, &ys, &es, t).map(|(v, g)| (-v, g.iter().map(|g| -g).collect()))
            };
            if let Some((t, v)) = lbfgs::minimize(&f, &s, &b, 200) {
                if best.as_ref().is_none_or(|(bv, _)| v < *bv) {
                    best = Some((v, t));
                }
            }
        }
        let (_, theta) = best.ok_or("the surrogate's likelihood could not be evaluated")?;
        Gp::with_scale(x, y, &es, hyper_of(&theta), mean, scale)
    }

    /// A process with given hyperparameters (standardised units) on data `x`, `y`.
    pub fn with(x: &[Vec<f64>], y: &[f64], hyper: Hyper) -> Result<Gp, String> {
        let (mean, scale) = standardise(y);
        Gp::with_scale(x, y, &vec![0.0; y.len()], hyper, mean, scale)
    }

    /// `extra`: standardised units.
    fn with_scale(
        x: &[Vec<f64>],
        y: &[f64],
        extra: &[f64],
        hyper: Hyper,
        mean: f64,
        scale: f64,
    ) -> Result<Gp, String> {
        let ys: Vec<f64> = y.iter().map(|v| (v - mean) / scale).collect();
        let (chol, alpha, ll) =
            factor(x, &ys, extra, &hyper).ok_or("the surrogate's covariance is singular")?;
        Ok(Gp {
            x: x.to_vec(),
            y: y.to_vec(),
            extra: extra.to_vec(),
            mean,
            scale,
            hyper,
            chol,
            alpha,
            log_likelihood: ll,
        })
    }

    /// The same process with extra observations, hyperparameters and standardisation
    /// kept (a "kriging believer" fantasy for batch proposals, or new data between refits).
    pub fn conditioned(&self, x: &[Vec<f64>], y: &[f64]) -> Result<Gp, String> {
        let mut xs = self.x.clone();
        xs.extend_from_slice(x);
        let mut ys = self.y.clone();
        ys.extend_from_slice(y);
        let mut es = self.extra.clone();
        es.resize(ys.len(), 0.0);
        Gp::with_scale(&xs, &ys, &es, self.hyper.clone(), self.mean, self.scale)
    }

    /// Posterior of the latent response at coded point `p`, original units.
    pub fn predict(&self, p: &[f64]) -> Prediction {
        let n = self.x.len();
        let h = &self.hyper;
        let mut k: Vec<f64> = self
            .x
            .iter()
            .map(|xi| h.signal_var * matern(scaled_dist(xi, p, &h.length)))
            .collect();
        let m: f64 = k.iter().zip(&self.alpha).map(|(a, b)| a * b).sum();
        forward(&self.chol, n, &mut k);
        let var = (h.signal_var - k.iter().map(|v| v * v).sum::<f64>()).max(0.0);
        Prediction {
            mean: self.mean + self.scale * m,
            sd: self.scale * var.sqrt(),
        }
    }

    /// Noise standard deviation of one run, original units.
    pub fn noise_sd(&self) -> f64 {
        self.scale * self.hyper.noise_var.sqrt()
    }

    /// Length scales in coded units (short = the response changes fast along it).
    pub fn length_scales(&self) -> &[f64] {
        &self.hyper.length
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// The replicate-only (pure-error) estimate of the run-to-run standard deviation:
/// pooled over points run more than once, with its degrees of freedom; `None` without
/// replicates.
pub fn pure_error(x: &[Vec<f64>], y: &[f64]) -> Option<(f64, usize)> {
    let mut groups: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
    for (p, v) in x.iter().zip(y) {
        match groups.iter_mut().find(|(q, _)| q == p) {
            Some((_, vs)) => vs.push(*v),
            None => groups.push((p.clone(), vec![*v])),
        }
    }
    let (mut ss, mut df) = (0.0, 0usize);
    for (_, vs) in &groups {
        if vs.len() > 1 {
            let m = vs.iter().sum::<f64>() / vs.len() as f64;
            ss += vs.iter().map(|v| (v - m).powi(2)).sum::<f64>();
            df += vs.len() - 1;
        }
    }
    (df > 0).then(|| ((ss / df as f64).sqrt(), df))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact posterior of a GP with known hyperparameters on two points, by hand:
    /// K = σ²_f [[1, k], [k, 1]] + σ²_n I with k = matern(|x₁ − x₂|/ℓ); at x* the mean is
    /// k*ᵀ K⁻¹ ỹ and the variance σ²_f − k*ᵀ K⁻¹ k* (R&W eqs. 2.25–2.26).
    #[test]
    fn posterior_matches_the_two_point_closed_form() {
        let x = vec![vec![-0.5], vec![0.5]];
        let y = vec![1.0, 3.0]; // standardised: mean 2, scale 1 → ỹ = (−1, 1)
        let h = Hyper {
            length: vec![0.8],
            signal_var: 1.5,
            noise_var: 0.1,
        };
        let gp = Gp::with(&x, &y, h.clone()).unwrap();
        let p = [0.2];
        let k12 = h.signal_var * matern(1.0 / 0.8);
        let (a, b, c) = (h.signal_var + h.noise_var, k12, h.signal_var + h.noise_var);
        let det = a * c - b * b;
        let inv = [[c / det, -b / det], [-b / det, a / det]];
        let ks = [
            h.signal_var * matern(0.7 / 0.8),
            h.signal_var * matern(0.3 / 0.8),
        ];
        let yt = [-1.0, 1.0];
        let w = [
            inv[0][0] * ks[0] + inv[0][1] * ks[1],
            inv[1][0] * ks[0] + inv[1][1] * ks[1],
        ];
        let mean = 2.0 + (w[0] * yt[0] + w[1] * yt[1]);
        let var = h.signal_var - (w[0] * ks[0] + w[1] * ks[1]);
        let got = gp.predict(&p);
        // tolerance: rounding of a 2 × 2 solve, 1e-12
        assert!((got.mean - mean).abs() < 1e-12, "{} vs {mean}", got.mean);
        assert!(
            (got.sd - var.sqrt()).abs() < 1e-12,
            "{} vs {}",
            got.sd,
            var.sqrt()
        );
    }

    #[test]
    fn likelihood_gradient_matches_finite_differences() {
        let x: Vec<Vec<f64>> = (0..7)
            .map(|i| vec![-1.0 + i as f64 / 3.0, ((i * 5) % 7) as f64 / 3.5 - 1.0])
            .collect();
        let y: Vec<f64> = x.iter().map(|p| (2.0 * p[0]).sin() + 0.3 * p[1]).collect();
        let theta = vec![-0.3, 0.4, 0.2, -2.0];
        // with and without extra variances on some points (they enter K, not θ)
        for extra in [vec![0.0; 7], vec![0.0, 0.3, 0.0, 0.05, 0.0, 0.0, 1.2]] {
            let (_, g) = objective(&x, &y, &extra, &theta).unwrap();
            for k in 0..theta.len() {
                let h = 1e-6;
                let mut a = theta.clone();
                a[k] += h;
                let mut b = theta.clone();
                b[k] -= h;
                let fd = (objective(&x, &y, &extra, &a).unwrap().0
                    - objective(&x, &y, &extra, &b).unwrap().0)
                    / (2.0 * h);
                // central differences: error O(h²) plus rounding ~1e-9 relative
                assert!(
                    (fd - g[k]).abs() < 1e-5 * (1.0 + fd.abs()),
                    "{k}: {fd} vs {}",
                    g[k]
                );
            }
        }
    }

    /// A point with a large known extra variance hardly pulls the mean: with three
    /// points on a line and the middle one offset, the prediction there follows the
    /// offset when it is an ordinary run, and the outer two when its extra variance is
    /// 100× the signal's (the weight of an observation is 1/(σ²ₙ + extra), R&W eq. 2.20).
    #[test]
    fn extra_variance_down_weights_a_point() {
        let x = vec![vec![-1.0], vec![0.0], vec![1.0]];
        let y = vec![-1.0, 2.0, 1.0];
        let h = Hyper {
            length: vec![2.0],
            signal_var: 1.0,
            noise_var: 0.01,
        };
        let (mean, scale) = standardise(&y);
        let plain = Gp::with_scale(&x, &y, &[0.0; 3], h.clone(), mean, scale).unwrap();
        let light = Gp::with_scale(&x, &y, &[0.0, 100.0, 0.0], h, mean, scale).unwrap();
        let (p, l) = (plain.predict(&[0.0]).mean, light.predict(&[0.0]).mean);
        assert!(p > 1.5, "{p}");
        assert!(l.abs() < 0.6, "{l}");
        // and it stays a valid process: conditioning keeps the extra of the old points
        let c = light.conditioned(&[vec![0.5]], &[0.5]).unwrap();
        assert_eq!(c.extra, vec![0.0, 100.0, 0.0, 0.0]);
    }

    #[test]
    fn noise_is_estimated_from_replicated_data() {
        // y = x² + noise of sd 0.1 at 6 points, each run 4 times (deterministic noise)
        let mut rng = crate::rng::SplitMix64::new(7);
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..6 {
            let p = -1.0 + 0.4 * i as f64;
            for _ in 0..4 {
                x.push(vec![p]);
                y.push(p * p + 0.1 * crate::calibrate::normal(&mut rng));
            }
        }
        let gp = Gp::fit(&x, &y).unwrap();
        let (pe, df) = pure_error(&x, &y).unwrap();
        assert_eq!(df, 18);
        // the likelihood's estimate within a factor 1.6 of the true 0.1 (18 df: the
        // pure-error estimate alone has a relative sd of about 17 %)
        assert!(
            (0.1 / 1.6..0.16).contains(&gp.noise_sd()),
            "{}",
            gp.noise_sd()
        );
        assert!((0.1 / 1.6..0.16).contains(&pe), "{pe}");
        // and the mean is close to the truth between the points
        assert!((gp.predict(&[0.1]).mean - 0.01).abs() < 0.1);
    }

    #[test]
    fn conditioning_on_a_fantasy_shrinks_the_variance_there() {
        let x = vec![vec![-1.0], vec![1.0]];
        let y = vec![0.0, 1.0];
        let gp = Gp::with(
            &x,
            &y,
            Hyper {
                length: vec![1.0],
                signal_var: 1.0,
                noise_var: 1e-4,
            },
        )
        .unwrap();
        let before = gp.predict(&[0.0]);
        let after = gp.conditioned(&[vec![0.0]], &[before.mean]).unwrap();
        let p = after.predict(&[0.0]);
        assert!(p.sd < 0.1 * before.sd, "{} vs {}", p.sd, before.sd);
        // believing the mean leaves the mean where it was (to rounding)
        assert!((p.mean - before.mean).abs() < 1e-6);
    }
}
