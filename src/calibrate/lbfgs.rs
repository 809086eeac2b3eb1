//! Limited-memory BFGS (Nocedal & Wright 2006, algorithm 7.4, memory 8) with an Armijo
//! backtracking line search, on a box: each coordinate is mapped to the real line by
//! θ = lo + (hi − lo)·σ(z) (σ the logistic function), so the search is unconstrained and
//! every iterate lies inside the box. Used for the surrogate's hyperparameters; small
//! dimensions, smooth objectives.

/// An objective: value and gradient at a point, `None` where it cannot be evaluated.
pub type Objective<'a> = &'a dyn Fn(&[f64]) -> Option<(f64, Vec<f64>)>;

/// Minimise `f` (value and gradient, `None` where it cannot be evaluated) over the box
/// `bounds` from `start` (clamped inside it), at most `iterations` iterations. Returns the
/// best point and value, `None` when `f` fails at the start.
pub fn minimize(
    f: Objective,
    start: &[f64],
    bounds: &[(f64, f64)],
    iterations: usize,
) -> Option<(Vec<f64>, f64)> {
    let sig = |z: f64| 1.0 / (1.0 + (-z).exp());
    let theta = |z: &[f64]| -> Vec<f64> {
        z.iter()
            .zip(bounds)
            .map(|(z, (lo, hi))| lo + (hi - lo) * sig(*z))
            .collect()
    };
    let eval = |z: &[f64]| -> Option<(f64, Vec<f64>)> {
        let t = theta(z);
        let (v, g) = f(&t)?;
        if !v.is_finite() || g.iter().any(|g| !g.is_finite()) {
            return None;
        }
        let gz = z
            .iter()
            .zip(bounds)
            .zip(&g)
            .map(|((z, (lo, hi)), g)| {
                let s = sig(*z);
                g * (hi - lo) * s * (1.0 - s)
            })
            .collect();
        Some((v, gz))
    };
    let mut z: Vec<f64> = start
        .iter()
        .zip(bounds)
        .map(|(t, (lo, hi))| {
            let u = ((t - lo) / (hi - lo)).clamp(1e-6, 1.0 - 1e-6);
            (u / (1.0 - u)).ln()
        })
        .collect();
    let (mut fz, mut g) = eval(&z)?;
    let mut s_hist: Vec<Vec<f64>> = Vec::new();
    let mut y_hist: Vec<Vec<f64>> = Vec::new();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    for _ in 0..iterations {
        // two-loop recursion: d = −H g
        let mut q = g.clone();
        let m = s_hist.len();
        let mut a = vec![0.0; m];
        for i in (0..m).rev() {
            let rho = 1.0 / dot(&y_hist[i], &s_hist[i]);
            a[i] = rho * dot(&s_hist[i], &q);
            for (qk, yk) in q.iter_mut().zip(&y_hist[i]) {
                *qk -= a[i] * yk;
            }
        }
        if m > 0 {
            let gamma = dot(&s_hist[m - 1], &y_hist[m - 1]) / dot(&y_hist[m - 1], &y_hist[m - 1]);
            q.iter_mut().for_each(|v| *v *= gamma);
        }
        for i in 0..m {
            let rho = 1.0 / dot(&y_hist[i], &s_hist[i]);
            let b = rho * dot(&y_hist[i], &q);
            for (qk, sk) in q.iter_mut().zip(&s_hist[i]) {
                *qk += (a[i] - b) * sk;
            }
        }
        let mut d: Vec<f64> = q.iter().map(|v| -v).collect();
        let mut slope = dot(&d, &g);
        if slope >= 0.0 {
            // not a descent direction: restart from steepest descent
            d = g.iter().map(|v| -v).collect();
            slope = -dot(&g, &g);
            s_hist.clear();
            y_hist.clear();
        }
        if slope.abs() < 1e-12 {
            break;
        }
        // first step of a fresh search: at most one unit in z
        let mut step = if s_hist.is_empty() {
            (1.0 / dot(&d, &d).sqrt()).min(1.0)
        } else {
            1.0
        };
        let mut accepted = None;
        for _ in 0..30 {
            let zn: Vec<f64> = z.iter().zip(&d).map(|(a, b)| a + step * b).collect();
            if let Some((fnew, gnew)) = eval(&zn) {
                if fnew <= fz + 1e-4 * step * slope {
                    accepted = Some((zn, fnew, gnew));
                    break;
                }
            }
            step *= 0.5;
        }
        let Some((zn, fnew, gnew)) = accepted else {
            break;
        };
        let s: Vec<f64> = zn.iter().zip(&z).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gnew.iter().zip(&g).map(|(a, b)| a - b).collect();
        if dot(&s, &y) > 1e-12 {
            s_hist.push(s);
            y_hist.push(y);
            if s_hist.len() > 8 {
                s_hist.remove(0);
                y_hist.remove(0);
            }
        }
        let done = (fz - fnew).abs() <= 1e-10 * (1.0 + fz.abs());
        z = zn;
        fz = fnew;
        g = gnew;
        if done || g.iter().all(|v| v.abs() < 1e-8) {
            break;
        }
    }
    Some((theta(&z), fz))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_minimum_of_rosenbrock_inside_a_box() {
        let f = |x: &[f64]| {
            let (a, b) = (x[0], x[1]);
            let v = (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2);
            let g = vec![
                -2.0 * (1.0 - a) - 400.0 * a * (b - a * a),
                200.0 * (b - a * a),
            ];
            Some((v, g))
        };
        let (x, v) = minimize(&f, &[-1.2, 1.0], &[(-2.0, 2.0), (-2.0, 3.0)], 500).unwrap();
        // tolerance: the minimum (1, 1) to 1e-4
        assert!(
            (x[0] - 1.0).abs() < 1e-4 && (x[1] - 1.0).abs() < 1e-4,
            "{x:?} {v}"
        );
    }

    #[test]
    fn a_minimum_outside_the_box_ends_on_its_face() {
        let f = |x: &[f64]| Some(((x[0] - 5.0).powi(2), vec![2.0 * (x[0] - 5.0)]));
        let (x, _) = minimize(&f, &[0.0], &[(-1.0, 1.0)], 200).unwrap();
        assert!(x[0] > 0.99 && x[0] <= 1.0, "{x:?}");
    }
}
