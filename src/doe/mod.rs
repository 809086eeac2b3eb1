//! Experimental designs in coded units (−1 … +1) and their transforms.
//!
//! Every generator is a free function returning a [`Design`]: plain data, no
//! I/O. Runs are listed in standard (generated) order; [`randomize`] permutes
//! them reproducibly from a seed with the crate's own [`rng::SplitMix64`].
//!
//! | design | function |
//! |---|---|
//! | Plackett–Burman (N = 8 … 48) | [`plackett_burman`] |
//! | Box–Behnken (3–7 factors) | [`box_behnken`] |
//! | central composite | [`central_composite`] |
//! | 2^k and 2^(k−p) factorials | [`full_factorial`], [`fractional_factorial`] |
//! | maximin Latin hypercube | [`latin_hypercube`] |
//! | steepest ascent/descent paths | [`gradient_path`], [`equal_step_path`] |

mod bbd;
mod ccd;
mod factorial;
mod lhs;
mod path;
mod pb;
pub mod rng;

pub use bbd::box_behnken;
pub use ccd::{ccd_alpha, central_composite, CcdAlpha};
pub use factorial::{fractional_factorial, full_factorial, standard_generators};
pub use lhs::latin_hypercube;
pub use path::{equal_step_path, gradient_path, orient_toward, Direction, PathPoint};
pub use pb::{pb_generator, plackett_burman, PB_SIZES};

use serde::{Deserialize, Serialize};

/// Errors from design generation and coding.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DoeError {
    /// The request cannot be met (with the reason).
    #[error("{0}")]
    Invalid(String),
}

fn invalid<T>(msg: impl Into<String>) -> Result<T, DoeError> {
    Err(DoeError::Invalid(msg.into()))
}

/// The role of a run in its design.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointType {
    /// A two-level (±1) factorial or Plackett–Burman point.
    Factorial,
    /// An axial (star) point of a central composite design.
    Axial,
    /// A Box–Behnken edge midpoint.
    Edge,
    /// A centre point (all factors 0).
    Center,
    /// A space-filling point (Latin hypercube).
    Space,
}

/// A design in coded units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Design {
    /// Short name of the design family, e.g. `"plackett-burman"`.
    pub kind: String,
    /// Number of factors (columns of `runs`).
    pub factors: usize,
    /// Runs × factors, coded units.
    pub runs: Vec<Vec<f64>>,
    /// Role of each run.
    pub point_types: Vec<PointType>,
    /// For each run, its index in standard (generated) order.
    pub standard_order: Vec<usize>,
}

impl Design {
    pub(crate) fn new(
        kind: &str,
        factors: usize,
        runs: Vec<Vec<f64>>,
        types: Vec<PointType>,
    ) -> Self {
        let n = runs.len();
        Design {
            kind: kind.to_string(),
            factors,
            runs,
            point_types: types,
            standard_order: (0..n).collect(),
        }
    }

    /// Number of runs.
    pub fn len(&self) -> usize {
        self.runs.len()
    }

    /// True when the design has no runs.
    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }

    /// Runs of one point type followed by `centers` centre points.
    pub(crate) fn build(
        kind: &str,
        factors: usize,
        runs: Vec<Vec<f64>>,
        point: PointType,
        centers: usize,
    ) -> Self {
        let types = vec![point; runs.len()];
        let mut d = Design::new(kind, factors, runs, types);
        d.add_centers(centers);
        d
    }

    pub(crate) fn add_centers(&mut self, centers: usize) {
        for _ in 0..centers {
            self.standard_order.push(self.runs.len());
            self.runs.push(vec![0.0; self.factors]);
            self.point_types.push(PointType::Center);
        }
    }
}

/// Conventional factor letters: A, B, …, Z (skipping I, as Design-Expert does), then X27, X28, ….
pub fn factor_letter(i: usize) -> String {
    const LETTERS: &[u8] = b"ABCDEFGHJKLMNOPQRSTUVWXYZ";
    if i < LETTERS.len() {
        (LETTERS[i] as char).to_string()
    } else {
        format!("X{}", i + 1)
    }
}

/// The range of one factor in natural units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Range {
    /// Value at coded −1.
    pub low: f64,
    /// Value at coded +1.
    pub high: f64,
}

impl Range {
    /// The range [low, high].
    pub const fn new(low: f64, high: f64) -> Range {
        Range { low, high }
    }

    /// Centre of the range, (low + high) / 2.
    pub fn center(&self) -> f64 {
        0.5 * (self.low + self.high)
    }
    /// Half-range, (high − low) / 2.
    pub fn half(&self) -> f64 {
        0.5 * (self.high - self.low)
    }
    /// Coded → natural, centre + coded · half-range, with the ends exact: coded ±1 is
    /// `high` / `low` itself (the formula can land an ulp outside the range, which the
    /// range check of `calib sim --set` then refuses).
    pub fn natural(&self, coded: f64) -> f64 {
        if coded == -1.0 {
            self.low
        } else if coded == 1.0 {
            self.high
        } else {
            self.center() + coded * self.half()
        }
    }
    /// Natural → coded, (x − centre) / half-range, with the ends exact (`natural`'s
    /// inverse there).
    pub fn coded(&self, x: f64) -> f64 {
        if x == self.low {
            -1.0
        } else if x == self.high {
            1.0
        } else {
            (x - self.center()) / self.half()
        }
    }
}

/// Checks that `ranges` has one finite, non-degenerate range per factor.
pub fn check_ranges(ranges: &[Range], factors: usize) -> Result<(), DoeError> {
    if ranges.len() != factors {
        return invalid(format!(
            "{} ranges given for {} factors",
            ranges.len(),
            factors
        ));
    }
    for (i, r) in ranges.iter().enumerate() {
        if !r.low.is_finite() || !r.high.is_finite() || r.low == r.high {
            return invalid(format!(
                "factor {} has an empty or non-finite range [{}, {}]",
                i + 1,
                r.low,
                r.high
            ));
        }
    }
    Ok(())
}

/// Coded → natural: x = centre + coded · half-range, per factor.
pub fn to_natural(coded: &[f64], ranges: &[Range]) -> Vec<f64> {
    coded
        .iter()
        .zip(ranges)
        .map(|(c, r)| r.natural(*c))
        .collect()
}

/// Natural → coded: coded = (x − centre) / half-range, per factor.
pub fn to_coded(natural: &[f64], ranges: &[Range]) -> Vec<f64> {
    natural
        .iter()
        .zip(ranges)
        .map(|(x, r)| r.coded(*x))
        .collect()
}

/// All runs of `design` in natural units.
pub fn design_to_natural(design: &Design, ranges: &[Range]) -> Result<Vec<Vec<f64>>, DoeError> {
    check_ranges(ranges, design.factors)?;
    Ok(design.runs.iter().map(|r| to_natural(r, ranges)).collect())
}

/// The design with its runs in a random order drawn from `seed`
/// (Fisher–Yates with [`rng::SplitMix64`]); `standard_order` records where each
/// run came from, so the same seed always gives the same order.
pub fn randomize(design: &Design, seed: u64) -> Design {
    let mut order: Vec<usize> = (0..design.len()).collect();
    rng::SplitMix64::new(seed).shuffle(&mut order);
    Design {
        kind: design.kind.clone(),
        factors: design.factors,
        runs: order.iter().map(|&i| design.runs[i].clone()).collect(),
        point_types: order.iter().map(|&i| design.point_types[i]).collect(),
        standard_order: order.iter().map(|&i| design.standard_order[i]).collect(),
    }
}

/// Σ x_i = 0 for every factor and Σ x_i x_j = 0 for every pair (test helper).
#[cfg(test)]
pub(crate) fn main_effects_orthogonal(d: &Design) -> bool {
    let k = d.factors;
    (0..k).all(|i| {
        d.runs.iter().map(|r| r[i]).sum::<f64>() == 0.0
            && (i + 1..k).all(|j| d.runs.iter().map(|r| r[i] * r[j]).sum::<f64>() == 0.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coding_round_trip() {
        // Reference: definition x = c + h·coded; exact up to rounding (1e-12).
        let r = [Range::new(0.3, 0.7), Range::new(0.1, 0.6)];
        let nat = to_natural(&[-1.0, 0.5], &r);
        assert!((nat[0] - 0.3).abs() < 1e-12 && (nat[1] - 0.475).abs() < 1e-12);
        let back = to_coded(&nat, &r);
        assert!((back[0] + 1.0).abs() < 1e-12 && (back[1] - 0.5).abs() < 1e-12);
    }

    /// The sugarcane spec's ranges: the formula puts coded −1 of [0.1, 0.5] at
    /// 0.09999999999999998, below the range; the ends are exact (bit for bit).
    #[test]
    fn coded_ends_are_the_range_ends() {
        let r = Range::new(0.1, 0.5);
        assert!(
            r.center() - r.half() < 0.1,
            "the formula's value is below the range"
        );
        for (lo, hi) in [
            (0.1, 0.5),
            (0.05, 0.15),
            (0.2, 0.4),
            (0.3, 0.7),
            (1e-3, 0.8),
        ] {
            let r = [Range::new(lo, hi)];
            assert_eq!(to_natural(&[-1.0], &r)[0], lo);
            assert_eq!(to_natural(&[1.0], &r)[0], hi);
            assert_eq!(to_coded(&[lo], &r)[0], -1.0);
            assert_eq!(to_coded(&[hi], &r)[0], 1.0);
        }
    }

    #[test]
    fn randomize_is_a_seeded_permutation() {
        let d = box_behnken(4, 5).unwrap();
        let a = randomize(&d, 7);
        let b = randomize(&d, 7);
        let c = randomize(&d, 8);
        assert_eq!(a, b);
        assert_ne!(a.standard_order, c.standard_order);
        let mut s = a.standard_order.clone();
        s.sort_unstable();
        assert_eq!(s, (0..d.len()).collect::<Vec<_>>());
        for (row, &i) in a.runs.iter().zip(&a.standard_order) {
            assert_eq!(row, &d.runs[i]);
        }
    }
}
