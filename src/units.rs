//! Units at the language boundary: a unit text (`kg/m3`, `J/m2`, `rpm`) becomes a factor to
//! SI and a dimension. Angles carry their own dimension so that `41 deg` cannot be given
//! where a friction coefficient is expected; internally they are radians.

use std::fmt;

/// Exponents of mass, length, time and plane angle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Dim {
    pub mass: i8,
    pub length: i8,
    pub time: i8,
    pub angle: i8,
}

impl Dim {
    pub const NONE: Dim = Dim::new(0, 0, 0, 0);
    pub const LENGTH: Dim = Dim::new(0, 1, 0, 0);
    pub const MASS: Dim = Dim::new(1, 0, 0, 0);
    pub const TIME: Dim = Dim::new(0, 0, 1, 0);
    pub const ANGLE: Dim = Dim::new(0, 0, 0, 1);
    pub const DENSITY: Dim = Dim::new(1, -3, 0, 0);
    pub const PRESSURE: Dim = Dim::new(1, -1, -2, 0);
    pub const SURFACE_ENERGY: Dim = Dim::new(1, 0, -2, 0);
    pub const ENERGY: Dim = Dim::new(1, 2, -2, 0);
    pub const FORCE: Dim = Dim::new(1, 1, -2, 0);
    pub const MASS_RATE: Dim = Dim::new(1, 0, -1, 0);
    pub const VELOCITY: Dim = Dim::new(0, 1, -1, 0);
    pub const ACCELERATION: Dim = Dim::new(0, 1, -2, 0);
    pub const ANGULAR_VELOCITY: Dim = Dim::new(0, 0, -1, 1);

    pub const fn new(mass: i8, length: i8, time: i8, angle: i8) -> Dim {
        Dim {
            mass,
            length,
            time,
            angle,
        }
    }
    fn add(self, o: Dim, sign: i8) -> Dim {
        Dim::new(
            self.mass + sign * o.mass,
            self.length + sign * o.length,
            self.time + sign * o.time,
            self.angle + sign * o.angle,
        )
    }
    /// The dimension of a product (`None` when an exponent leaves ±100).
    pub fn times(self, o: Dim) -> Option<Dim> {
        self.combine(o, 1)
    }
    /// The dimension of a quotient (`None` when an exponent leaves ±100).
    pub fn over(self, o: Dim) -> Option<Dim> {
        self.combine(o, -1)
    }
    fn combine(self, o: Dim, sign: i8) -> Option<Dim> {
        let f = |a: i8, b: i8| {
            let x = i16::from(a) + i16::from(sign) * i16::from(b);
            (x.abs() <= 100).then_some(x as i8)
        };
        Some(Dim::new(
            f(self.mass, o.mass)?,
            f(self.length, o.length)?,
            f(self.time, o.time)?,
            f(self.angle, o.angle)?,
        ))
    }
    /// The dimension of a square root, when every exponent is even.
    pub fn sqrt(self) -> Option<Dim> {
        let e = [self.mass, self.length, self.time, self.angle];
        e.iter()
            .all(|x| x % 2 == 0)
            .then(|| Dim::new(e[0] / 2, e[1] / 2, e[2] / 2, e[3] / 2))
    }
    fn pow(self, n: i8) -> Dim {
        Dim::new(
            self.mass * n,
            self.length * n,
            self.time * n,
            self.angle * n,
        )
    }
    /// The name of a quantity of this dimension, for messages.
    pub fn name(self) -> String {
        let named = [
            (Dim::NONE, "a dimensionless number"),
            (Dim::LENGTH, "a length"),
            (Dim::MASS, "a mass"),
            (Dim::TIME, "a time"),
            (Dim::ANGLE, "an angle"),
            (Dim::DENSITY, "a density"),
            (Dim::PRESSURE, "a pressure or modulus"),
            (Dim::SURFACE_ENERGY, "a surface energy"),
            (Dim::ENERGY, "an energy"),
            (Dim::FORCE, "a force"),
            (Dim::MASS_RATE, "a mass flow rate"),
            (Dim::VELOCITY, "a velocity"),
            (Dim::ACCELERATION, "an acceleration"),
            (Dim::ANGULAR_VELOCITY, "an angular velocity"),
        ];
        match named.iter().find(|(d, _)| *d == self) {
            Some((_, n)) => n.to_string(),
            None => format!("a quantity of dimension {self}"),
        }
    }
    /// A unit to suggest for this dimension.
    pub fn example_unit(self) -> &'static str {
        match self {
            d if d == Dim::LENGTH => "mm",
            d if d == Dim::MASS => "g",
            d if d == Dim::TIME => "s",
            d if d == Dim::ANGLE => "deg",
            d if d == Dim::DENSITY => "kg/m3",
            d if d == Dim::PRESSURE => "MPa",
            d if d == Dim::SURFACE_ENERGY => "J/m2",
            d if d == Dim::ENERGY => "J",
            d if d == Dim::FORCE => "N",
            d if d == Dim::MASS_RATE => "g/s",
            d if d == Dim::VELOCITY => "m/s",
            d if d == Dim::ACCELERATION => "m/s2",
            d if d == Dim::ANGULAR_VELOCITY => "rpm",
            _ => "",
        }
    }
}

impl fmt::Display for Dim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let parts = [
            ("kg", self.mass),
            ("m", self.length),
            ("s", self.time),
            ("rad", self.angle),
        ];
        let s: Vec<String> = parts
            .iter()
            .filter(|(_, e)| *e != 0)
            .map(|(u, e)| {
                if *e == 1 {
                    u.to_string()
                } else {
                    format!("{u}^{e}")
                }
            })
            .collect();
        if s.is_empty() {
            f.write_str("1")
        } else {
            f.write_str(&s.join("·"))
        }
    }
}

/// One unit atom: its SI factor and dimension.
fn atom(name: &str) -> Option<(f64, Dim)> {
    use std::f64::consts::PI;
    Some(match name {
        "kg" => (1.0, Dim::MASS),
        "g" => (1e-3, Dim::MASS),
        "mg" => (1e-6, Dim::MASS),
        "m" => (1.0, Dim::LENGTH),
        "cm" => (1e-2, Dim::LENGTH),
        "mm" => (1e-3, Dim::LENGTH),
        "um" => (1e-6, Dim::LENGTH),
        "s" => (1.0, Dim::TIME),
        "ms" => (1e-3, Dim::TIME),
        "us" => (1e-6, Dim::TIME),
        "min" => (60.0, Dim::TIME),
        "Pa" => (1.0, Dim::PRESSURE),
        "kPa" => (1e3, Dim::PRESSURE),
        "MPa" => (1e6, Dim::PRESSURE),
        "GPa" => (1e9, Dim::PRESSURE),
        "N" => (1.0, Dim::FORCE),
        "mN" => (1e-3, Dim::FORCE),
        "J" => (1.0, Dim::ENERGY),
        "mJ" => (1e-3, Dim::ENERGY),
        "deg" => (PI / 180.0, Dim::ANGLE),
        "rad" => (1.0, Dim::ANGLE),
        "rpm" => (2.0 * PI / 60.0, Dim::ANGULAR_VELOCITY),
        "%" => (0.01, Dim::NONE),
        _ => return None,
    })
}

/// Parse a unit text such as `kg/m3`, `J/m2`, `m/s2`, `g/s`: atoms with an optional
/// exponent digit, joined by `/` (everything after the first `/` is in the denominator).
pub fn parse_unit(text: &str) -> Option<(f64, Dim)> {
    let mut factor = 1.0;
    let mut dim = Dim::NONE;
    for (i, part) in text.split('/').enumerate() {
        let (name, exp) = match part.char_indices().last() {
            Some((j, c)) if c.is_ascii_digit() && j > 0 => (&part[..j], c.to_digit(10)? as i8),
            _ => (part, 1),
        };
        let (f, d) = atom(name)?;
        let sign = if i == 0 { 1 } else { -1 };
        factor *= f.powi(i32::from(sign * exp));
        dim = dim.add(d.pow(exp), sign);
    }
    Some((factor, dim))
}

/// `v` with `digits` significant digits, trailing zeros dropped (`0` as "0", a
/// non-finite value as Rust prints it).
pub fn sig(v: f64, digits: i32) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let e = v.abs().log10().floor() as i32;
    let d = (digits - 1 - e).max(0) as usize;
    let s = format!("{v:.d$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1.0)
    }

    #[test]
    fn compound_units_convert_to_si() {
        let (f, d) = parse_unit("kg/m3").unwrap();
        assert!(close(f, 1.0) && d == Dim::DENSITY);
        let (f, d) = parse_unit("g/cm3").unwrap();
        assert!(close(f, 1000.0) && d == Dim::DENSITY);
        let (f, d) = parse_unit("mJ/m2").unwrap();
        assert!(close(f, 1e-3) && d == Dim::SURFACE_ENERGY);
        let (f, d) = parse_unit("g/s").unwrap();
        assert!(close(f, 1e-3) && d == Dim::MASS_RATE);
        let (f, d) = parse_unit("m/s2").unwrap();
        assert!(close(f, 1.0) && d == Dim::ACCELERATION);
        let (f, d) = parse_unit("rpm").unwrap();
        assert!(close(f, std::f64::consts::PI / 30.0) && d == Dim::ANGULAR_VELOCITY);
        let (f, d) = parse_unit("%").unwrap();
        assert!(close(f, 0.01) && d == Dim::NONE);
        assert!(parse_unit("furlong").is_none());
        assert_eq!(Dim::SURFACE_ENERGY.name(), "a surface energy");
    }
}
