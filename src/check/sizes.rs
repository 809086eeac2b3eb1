//! Particle size distributions: `sphere(diameter discrete(...))`, `normal(...)`,
//! `lognormal(...)`, `rosin_rammler(...)` and `sieve("psd.csv")`, lowered to size classes
//! (a size relative to the smallest, a number fraction and a mass fraction each).

use super::{Bounds, Checker, SizeClass};
use crate::diagnostics::{Code, Diagnostic};
use crate::syntax::ast::{self, ValueKind};
use crate::units::{parse_unit, Dim};

/// Classes a continuous distribution is cut into by default.
const DEFAULT_CLASSES: u32 = 10;

impl Checker<'_> {
    /// The smallest size (in the measure of `key`: diameter or radius) and the classes.
    pub(crate) fn size_distribution(
        &mut self,
        d: &ast::Call,
        key: &str,
    ) -> Option<(f64, Vec<SizeClass>)> {
        let what = format!("{key} distribution `{}`", d.name.name);
        // (size, weight), and whether the weights are by mass.
        let (classes, by_mass): (Vec<(f64, f64)>, bool) = match d.name.name.as_str() {
            "discrete" => {
                self.args_only(d, &["sizes", "mass", "number"], &what);
                let sizes = self.arg(d, "sizes", &what, "[0.9 mm, 1 mm, 1.1 mm]")?;
                let sizes = self.length_list(&sizes.value, &format!("{what} size"))?;
                let (weights, by_mass) = match (d.named("mass"), d.named("number")) {
                    (Some(m), None) => (m, true),
                    (None, Some(n)) => (n, false),
                    _ => {
                        self.err(
                            Diagnostic::new(
                                Code::MissingProperty,
                                d.span,
                                format!("{what} needs the fractions by `mass` or by `number`, one of the two"),
                            )
                            .label("say how the fractions are counted")
                            .help("write e.g. `discrete(sizes [0.9 mm, 1 mm], mass [50 %, 50 %])`"),
                        );
                        return None;
                    }
                };
                let w = self.fraction_list(&weights.value, &format!("{what} fraction"))?;
                if w.len() != sizes.len() {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            weights.value.span,
                            format!(
                                "{what} lists {} sizes but {} fractions",
                                sizes.len(),
                                w.len()
                            ),
                        )
                        .label(format!("{} fractions", w.len()))
                        .help("give one fraction per size, in the same order"),
                    );
                    return None;
                }
                (sizes.into_iter().zip(w).collect(), by_mass)
            }
            "normal" | "lognormal" | "rosin_rammler" => {
                let (centre, spread, allowed): (&str, &str, &[&str]) = match d.name.name.as_str() {
                    "normal" => ("mean", "sd", &["mean", "sd", "min", "max", "by", "classes"]),
                    "lognormal" => (
                        "median",
                        "sigma",
                        &["median", "sigma", "min", "max", "by", "classes"],
                    ),
                    _ => (
                        "size",
                        "spread",
                        &["size", "spread", "min", "max", "classes"],
                    ),
                };
                self.args_only(d, allowed, &what);
                let length = |c: &mut Self, k: &str, ex: &str| {
                    c.arg(d, k, &what, ex).and_then(|a| {
                        c.bounded(
                            &a.value,
                            Dim::LENGTH,
                            Bounds::POSITIVE,
                            &format!("{what} {k}"),
                        )
                    })
                };
                let m = length(self, centre, "1 mm");
                let lo = length(self, "min", "0.8 mm");
                let hi = length(self, "max", "1.2 mm");
                let spread_dim = if d.name.name == "normal" {
                    Dim::LENGTH
                } else {
                    Dim::NONE
                };
                let s = self.arg(d, spread, &what, "0.1").and_then(|a| {
                    self.bounded(
                        &a.value,
                        spread_dim,
                        Bounds::POSITIVE,
                        &format!("{what} {spread}"),
                    )
                });
                let by_mass = match d.named("by") {
                    None => d.name.name == "rosin_rammler",
                    Some(a) => match a.value.as_ident().map(|i| i.name.as_str()) {
                        Some("mass") => true,
                        Some("number") => false,
                        _ => {
                            self.err(
                                Diagnostic::new(
                                    Code::WrongValue,
                                    a.value.span,
                                    format!("{what} counts `by mass` or `by number`"),
                                )
                                .label("not `mass` or `number`")
                                .help("write `by mass` or `by number` (the default)"),
                            );
                            return None;
                        }
                    },
                };
                let k = match d.named("classes") {
                    Some(a) => self.count(&a.value, 1, &format!("{what} classes"))?,
                    None => DEFAULT_CLASSES,
                };
                let (m, lo, hi, s) = (m?, lo?, hi?, s?);
                if lo >= hi {
                    let span = d.named("min").map_or(d.span, |a| {
                        a.span.join(d.named("max").map_or(a.span, |b| b.span))
                    });
                    self.err(
                        Diagnostic::new(Code::EmptyRange, span, format!("{what}: `min` must be below `max`"))
                            .label("empty truncation")
                            .help("truncate the distribution to `min` < `max`, e.g. `min 0.8 mm, max 1.2 mm`"),
                    );
                    return None;
                }
                let cdf = |x: f64| match d.name.name.as_str() {
                    "normal" => normal_cdf((x - m) / s),
                    "lognormal" => normal_cdf((x / m).ln() / s),
                    _ => 1.0 - (-(x / m).powf(s)).exp(),
                };
                let k = k.min(200);
                let width = (hi - lo) / f64::from(k);
                let classes: Vec<(f64, f64)> = (0..k)
                    .map(|i| {
                        let a = lo + width * f64::from(i);
                        let b = if i + 1 == k { hi } else { a + width };
                        (0.5 * (a + b), (cdf(b) - cdf(a)).max(0.0))
                    })
                    .collect();
                (classes, by_mass)
            }
            _ => {
                // sieve("psd.csv")
                let path = match d.args.as_slice() {
                    [a] if a.key.is_none() => match &a.value.kind {
                        ValueKind::Str(p) => Some((p.clone(), a.value.span)),
                        _ => None,
                    },
                    _ => None,
                };
                let Some((path, span)) = path else {
                    self.err(
                        Diagnostic::new(Code::WrongValue, d.span, "`sieve` takes the path of a CSV file")
                            .label("expected one string")
                            .help("write `sieve(\"psd.csv\")`: a header `size [mm], mass [%]` (or `number`), one row per class"),
                    );
                    return None;
                };
                let Some(text) = self.files.read(&path) else {
                    self.err(
                        Diagnostic::new(
                            Code::FileNotFound,
                            span,
                            format!("size table `{path}` not found"),
                        )
                        .label("no such file")
                        .help("the path is relative to the spec's folder"),
                    );
                    return None;
                };
                match parse_sieve(&text) {
                    Ok(t) => t,
                    Err(m) => {
                        self.err(
                            Diagnostic::new(Code::SizeTable, span, format!("size table `{path}`: {m}"))
                                .label("malformed size table")
                                .help("a header `size [mm], mass [%]` (or `number [%]`), then one row per class: its size and its share"),
                        );
                        return None;
                    }
                }
            }
        };
        self.lower_classes(classes, by_mass, d.span, &what)
    }

    /// Sizes and weights → classes relative to the smallest size that has a share.
    fn lower_classes(
        &mut self,
        classes: Vec<(f64, f64)>,
        by_mass: bool,
        span: crate::span::Span,
        what: &str,
    ) -> Option<(f64, Vec<SizeClass>)> {
        let classes: Vec<(f64, f64)> = classes.into_iter().filter(|(_, w)| *w > 0.0).collect();
        let total: f64 = classes.iter().map(|(_, w)| w).sum();
        if classes.is_empty() || !(total.is_finite() && total > 0.0) {
            self.err(
                Diagnostic::new(Code::OutOfBounds, span, format!("{what} gives no class a share"))
                    .label("every fraction is 0")
                    .help("give at least one size a positive fraction (the truncation may cut off the whole distribution)"),
            );
            return None;
        }
        let smallest = classes
            .iter()
            .map(|(x, _)| *x)
            .fold(f64::INFINITY, f64::min);
        // Number and mass fractions: mass ∝ number × size³.
        let (number, mass): (Vec<f64>, Vec<f64>) = if by_mass {
            let n: Vec<f64> = classes
                .iter()
                .map(|(x, w)| w / (x / smallest).powi(3))
                .collect();
            (n, classes.iter().map(|(_, w)| *w).collect())
        } else {
            let m: Vec<f64> = classes
                .iter()
                .map(|(x, w)| w * (x / smallest).powi(3))
                .collect();
            (classes.iter().map(|(_, w)| *w).collect(), m)
        };
        let (sn, sm): (f64, f64) = (number.iter().sum(), mass.iter().sum());
        let out = classes
            .iter()
            .zip(number.iter().zip(&mass))
            .map(|((x, _), (n, m))| SizeClass {
                scale: x / smallest,
                number: n / sn,
                mass: m / sm,
            })
            .collect();
        Some((smallest, out))
    }

    /// A list of lengths > 0, without repeats.
    fn length_list(&mut self, v: &ast::Value, what: &str) -> Option<Vec<f64>> {
        let ValueKind::List(items) = &v.kind else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    format!("{what}s are a list, found {}", v.describe()),
                )
                .label("expected `[...]`")
                .help("write e.g. `sizes [0.9 mm, 1 mm, 1.1 mm]`"),
            );
            return None;
        };
        let mut out: Vec<f64> = Vec::new();
        for x in items {
            let s = self.bounded(x, Dim::LENGTH, Bounds::POSITIVE, what)?;
            if out.contains(&s) {
                self.err(
                    Diagnostic::new(Code::Duplicate, x.span, format!("{what} listed twice"))
                        .label("repeated size")
                        .help("list each size once and add up its fractions"),
                );
                return None;
            }
            out.push(s);
        }
        if out.is_empty() {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    format!("{what}s: the list is empty"),
                )
                .label("no sizes")
                .help("write e.g. `sizes [0.9 mm, 1 mm, 1.1 mm]`"),
            );
            return None;
        }
        Some(out)
    }

    /// A list of dimensionless shares ≥ 0 (`50 %` or `0.5` or `1`; normalised later).
    fn fraction_list(&mut self, v: &ast::Value, what: &str) -> Option<Vec<f64>> {
        let ValueKind::List(items) = &v.kind else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    format!("{what}s are a list, found {}", v.describe()),
                )
                .label("expected `[...]`")
                .help("write e.g. `mass [30 %, 40 %, 30 %]`"),
            );
            return None;
        };
        let mut out = Vec::new();
        for x in items {
            out.push(self.bounded(x, Dim::NONE, Bounds::NON_NEGATIVE, what)?);
        }
        Some(out)
    }
}

/// `size [UNIT], mass [%]` (or `number`) rows → (size in m, share) and whether by mass.
fn parse_sieve(text: &str) -> Result<(Vec<(f64, f64)>, bool), String> {
    let (header, rows) = crate::csv::numeric(text)?;
    let col = |want: &str| {
        header
            .iter()
            .position(|h| h.split('[').next().is_some_and(|n| n.trim() == want))
    };
    let unit_of = |i: usize| {
        let h = &header[i];
        h.find('[')
            .map(|k| h[k + 1..].trim_end_matches(']').trim().to_string())
    };
    let size = col("size").ok_or("the header has no `size [mm]` column")?;
    let (share, by_mass) = match (col("mass"), col("number")) {
        (Some(m), None) => (m, true),
        (None, Some(n)) => (n, false),
        _ => return Err("the header needs one of `mass` or `number`".into()),
    };
    if header.len() != 2 {
        return Err("the table has two columns: `size [mm]` and `mass` (or `number`)".into());
    }
    let factor = |i: usize, want: Dim| -> Result<f64, String> {
        match unit_of(i) {
            None if want == Dim::NONE => Ok(1.0),
            None => Err(format!(
                "column `{}` needs a unit, e.g. `size [mm]`",
                header[i]
            )),
            Some(u) => match parse_unit(&u) {
                Some((f, d)) if d == want => Ok(f),
                _ => Err(format!(
                    "column `{}`: `{u}` is not {}",
                    header[i],
                    want.name()
                )),
            },
        }
    };
    let (fs, fw) = (factor(size, Dim::LENGTH)?, factor(share, Dim::NONE)?);
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (line, cells) in rows {
        let (x, w) = (cells[size] * fs, cells[share] * fw);
        if x <= 0.0 {
            return Err(format!("line {line}: a size must be > 0"));
        }
        if w < 0.0 {
            return Err(format!("line {line}: a share cannot be negative"));
        }
        if out.iter().any(|(y, _)| *y == x) {
            return Err(format!("line {line}: size listed twice"));
        }
        out.push((x, w));
    }
    if out.is_empty() {
        return Err("the table has no rows".into());
    }
    Ok((out, by_mass))
}

/// The standard normal CDF, Φ(x) = ½ erfc(−x/√2).
fn normal_cdf(x: f64) -> f64 {
    let z = -x / std::f64::consts::SQRT_2;
    0.5 * erfc(z)
}

/// erfc(z), fractional error < 1.2e-7 (Numerical Recipes 2nd ed. §6.2, `erfcc`).
fn erfc(z: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.5 * z.abs());
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if z >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Φ at known points (tables: Φ(1) = 0.841344746, Φ(-2) = 0.022750132), within the
    /// approximation's 1.2e-7 relative error.
    #[test]
    fn normal_cdf_matches_tables() {
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_cdf(1.0) - 0.841_344_746).abs() < 1.2e-7);
        assert!((normal_cdf(-2.0) - 0.022_750_132).abs() < 1.2e-7 * 0.0228 + 1e-9);
    }
}
