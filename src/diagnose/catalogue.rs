//! Candidate physical effects. Each knows whether a spec already has it, how to switch it
//! on in the typed spec (a new free parameter with a plausible range, or a fixed shape
//! change where the language has no parameter for it), the exact lines a user adds to the
//! spec, and the physics behind it. [`crate::diagnose::diagnose`] probes each applicable
//! candidate with simulations and ranks them by the misfit they remove.

use crate::check::{Contact, Interaction, Parameter, Rolling, Shape, Spec, Val};
use crate::span::Span;
use crate::units::Dim;
use serde::Serialize;

/// A candidate switched on in a copy of the spec.
#[derive(Clone, Debug)]
pub struct Applied {
    pub effect: &'static str,
    /// The new parameter's name, or a description of the fixed change ("aspect ratio 1.5").
    pub parameter: String,
    /// The new free parameter (its start value: the effect off, or the spec's old value).
    pub new_parameter: Option<(String, f64)>,
    /// A size the language cannot make a parameter of (an aspect ratio, a size spread):
    /// the probe fits it by building the spec at each value.
    pub knob: Option<Knob>,
    pub spec: Spec,
    /// The lines to add to the spec, or to put in place of the lines of the same item.
    pub spec_lines: Vec<String>,
    pub physics: &'static str,
    /// The effect acts more on small particles (for the reading of a size trend).
    pub size_dependent: bool,
}

/// The spec and its lines with a knob at a value.
pub type Build = fn(&Spec, f64) -> Result<(Spec, Vec<String>), String>;

/// A fitted size of an effect that is not a spec parameter: `build` makes the spec and
/// its lines at a value in `low ..= high` (in `unit`, as shown to people).
#[derive(Clone, Debug)]
pub struct Knob {
    pub name: &'static str,
    pub unit: &'static str,
    pub low: f64,
    pub high: f64,
    /// The value at which `build` gives the spec unchanged (the effect off), when the
    /// range holds one: a fit of the knob may then warm-start from the spec's runs.
    pub off: Option<f64>,
    pub build: Build,
}

/// A catalogue entry that does not apply to this spec, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Skipped {
    pub effect: &'static str,
    pub reason: String,
}

/// Materials of the particle types.
fn particle_materials(spec: &Spec) -> Vec<&str> {
    spec.particles
        .values()
        .map(|p| p.material.as_str())
        .collect()
}

fn particle_pair(spec: &Spec, i: &Interaction) -> bool {
    let m = particle_materials(spec);
    m.contains(&i.a.as_str()) && m.contains(&i.b.as_str())
}

fn wall_pair(spec: &Spec, i: &Interaction) -> bool {
    let m = particle_materials(spec);
    m.contains(&i.a.as_str()) != m.contains(&i.b.as_str())
}

/// An unused name starting from `base`.
fn fresh_name(spec: &Spec, base: &str) -> String {
    let taken = |n: &str| {
        spec.parameters.contains_key(n)
            || spec.materials.contains_key(n)
            || spec.particles.contains_key(n)
            || spec.tests.contains_key(n)
    };
    if !taken(base) {
        return base.to_string();
    }
    (2..)
        .map(|k| format!("{base}{k}"))
        .find(|n| !taken(n))
        .unwrap_or_default()
}

fn add_parameter(
    spec: &mut Spec,
    name: &str,
    label: &str,
    low: f64,
    high: f64,
    dim: Dim,
    unit: &str,
) {
    spec.parameters.insert(
        name.to_string(),
        Parameter {
            label: label.to_string(),
            low,
            high,
            dim,
            unit: unit.to_string(),
            fixed: None,
            used_by: Vec::new(),
            span: Span::default(),
        },
    );
}

/// `0.3`, `1e-5`: shortest round-trip text.
fn num(x: f64) -> String {
    format!("{x}")
}

fn val(v: &Val, scale: f64, unit: &str) -> String {
    match v {
        Val::Fixed(x) if unit.is_empty() => num(*x / scale),
        Val::Fixed(x) => format!("{} {unit}", num(*x / scale)),
        Val::Param(p) | Val::Condition(p) => p.clone(),
        Val::Expr(e) => e.text(),
    }
}

/// The `contact` line of a contact model.
pub fn contact_line(c: &Contact) -> String {
    let mut s = "contact hertz_mindlin".to_string();
    match c.rolling {
        Some(Rolling::ConstantTorque) => s.push_str(" + rolling(constant_torque)"),
        Some(Rolling::Epsd) => s.push_str(" + rolling(epsd)"),
        None => {}
    }
    if c.jkr {
        s.push_str(" + jkr");
    }
    s
}

/// The `interaction` line of a pair (surface energy in mJ/m², written only when set).
pub fn interaction_line(i: &Interaction, contact: &Contact) -> String {
    let mut s = format!(
        "interaction {} ~ {} {{ restitution {}  static_friction {}",
        i.a,
        i.b,
        val(&i.restitution, 1.0, ""),
        val(&i.static_friction, 1.0, "")
    );
    if contact.rolling.is_some() && i.rolling_friction != Val::Fixed(0.0) {
        s.push_str(&format!(
            "  rolling_friction {}",
            val(&i.rolling_friction, 1.0, "")
        ));
    }
    if contact.jkr && i.surface_energy != Val::Fixed(0.0) {
        s.push_str(&format!(
            "  surface_energy {}",
            val(&i.surface_energy, 1e-3, "mJ/m2")
        ));
    }
    s.push_str(" }");
    s
}

fn param_line(name: &str, label: &str, range: &str) -> String {
    format!("parameter {name} \"{label}\" in {range}")
}

/// The candidate with its new parameter's range halved towards its start value (the
/// effect off, or the spec's old value): a safer setting for a probe whose runs failed
/// somewhere in the full range (an unstable simulation at an extreme). `None` when it has
/// no new parameter or the range is already degenerate.
pub fn narrowed(a: &Applied) -> Option<Applied> {
    let (name, v) = a.new_parameter.as_ref()?;
    let p = a.spec.parameters.get(name)?;
    let (low, high) = (v - 0.5 * (v - p.low), v + 0.5 * (p.high - v));
    if high <= low || !low.is_finite() || !high.is_finite() {
        return None;
    }
    let mut b = a.clone();
    let label = {
        let q = b.spec.parameters.get_mut(name)?;
        q.low = low;
        q.high = high;
        q.label.clone()
    };
    let (unit, f) = crate::plan::parameter_unit(&b.spec, name);
    let show = |x: f64| format!("{}", (x / f * 1e6).round() / 1e6);
    let range = if unit.is_empty() {
        format!("{} .. {}", show(low), show(high))
    } else {
        format!("{} .. {} {unit}", show(low), show(high))
    };
    let head = format!("parameter {name} ");
    for l in &mut b.spec_lines {
        if l.starts_with(&head) {
            *l = param_line(name, &label, &range);
        }
    }
    Some(b)
}

fn absent(v: &Val) -> bool {
    *v == Val::Fixed(0.0)
}

fn jkr(spec: &Spec) -> Result<Applied, String> {
    let pairs: Vec<usize> = (0..spec.interactions.len())
        .filter(|&k| particle_pair(spec, &spec.interactions[k]))
        .collect();
    if spec.contact.jkr
        && pairs
            .iter()
            .any(|&k| !absent(&spec.interactions[k].surface_energy))
    {
        return Err("the model has JKR cohesion already".into());
    }
    if pairs.is_empty() {
        return Err("no particle–particle interaction".into());
    }
    let mut s = spec.clone();
    let name = fresh_name(spec, "gamma");
    let label = "particle-particle surface energy (JKR)";
    add_parameter(&mut s, &name, label, 0.0, 0.5, Dim::SURFACE_ENERGY, "mJ/m2");
    s.contact.jkr = true;
    for &k in &pairs {
        s.interactions[k].surface_energy = Val::Param(name.clone());
        s.interactions[k].from_default = false;
    }
    let mut lines = vec![
        contact_line(&s.contact),
        param_line(&name, label, "0 .. 500 mJ/m2"),
    ];
    lines.extend(
        pairs
            .iter()
            .map(|&k| interaction_line(&s.interactions[k], &s.contact)),
    );
    Ok(Applied {
        effect: "jkr_cohesion",
        parameter: name.clone(),
        new_parameter: Some((name, 0.0)),
        knob: None,
        spec: s,
        spec_lines: lines,
        physics: "JKR cohesion: an adhesive pull-off force 1.5 π γ R* per contact against a weight ∝ R³, so its relative effect grows as 1/d² (Bond number ∝ γ/(ρ g d²)): heaps stand higher and steeper, most for the smallest particles",
        size_dependent: true,
    })
}

fn rolling(spec: &Spec) -> Result<Applied, String> {
    let pairs: Vec<usize> = (0..spec.interactions.len())
        .filter(|&k| particle_pair(spec, &spec.interactions[k]))
        .collect();
    if spec.contact.rolling.is_some()
        && pairs
            .iter()
            .any(|&k| !absent(&spec.interactions[k].rolling_friction))
    {
        return Err("the model has rolling resistance already".into());
    }
    if pairs.is_empty() {
        return Err("no particle–particle interaction".into());
    }
    // Rolling resistance is the grains' (their shape, their roughness): it acts at their
    // contacts with walls too, where the spec has none there.
    let walls: Vec<usize> = (0..spec.interactions.len())
        .filter(|&k| {
            wall_pair(spec, &spec.interactions[k])
                && (spec.contact.rolling.is_none()
                    || absent(&spec.interactions[k].rolling_friction))
        })
        .collect();
    let pairs: Vec<usize> = pairs.into_iter().chain(walls).collect();
    let mut s = spec.clone();
    let name = fresh_name(spec, "mu_roll");
    let label = "rolling friction of the grains";
    add_parameter(&mut s, &name, label, 0.0, 0.3, Dim::NONE, "");
    s.contact.rolling.get_or_insert(Rolling::ConstantTorque);
    for &k in &pairs {
        s.interactions[k].rolling_friction = Val::Param(name.clone());
        s.interactions[k].from_default = false;
    }
    let mut lines = vec![
        contact_line(&s.contact),
        param_line(&name, label, "0 .. 0.3"),
    ];
    lines.extend(
        pairs
            .iter()
            .map(|&k| interaction_line(&s.interactions[k], &s.contact)),
    );
    Ok(Applied {
        effect: "rolling_resistance",
        parameter: name.clone(),
        new_parameter: Some((name, 0.0)),
        knob: None,
        spec: s,
        spec_lines: lines,
        physics: "rolling resistance: a torque against rolling (non-sphericity, surface roughness) that lets heaps of round grains stand steeper; the same for every particle size",
        size_dependent: false,
    })
}

fn wall_friction(spec: &Spec) -> Result<Applied, String> {
    let pairs: Vec<usize> = (0..spec.interactions.len())
        .filter(|&k| wall_pair(spec, &spec.interactions[k]))
        .collect();
    let fixed: Vec<usize> = pairs
        .iter()
        .copied()
        .filter(|&k| matches!(spec.interactions[k].static_friction, Val::Fixed(_)))
        .collect();
    if pairs.is_empty() {
        return Err("no particle–wall interaction".into());
    }
    if fixed.len() < pairs.len() {
        return Err("particle–wall friction is a parameter already".into());
    }
    let old = spec.interactions[fixed[0]]
        .static_friction
        .fixed()
        .unwrap_or(0.5);
    let mut s = spec.clone();
    let name = fresh_name(spec, "mu_wall");
    let label = "particle-wall static friction";
    add_parameter(&mut s, &name, label, 0.1, 0.9, Dim::NONE, "");
    for &k in &fixed {
        s.interactions[k].static_friction = Val::Param(name.clone());
        s.interactions[k].from_default = false;
    }
    let mut lines = vec![param_line(&name, label, "0.1 .. 0.9")];
    lines.extend(
        fixed
            .iter()
            .map(|&k| interaction_line(&s.interactions[k], &s.contact)),
    );
    Ok(Applied {
        effect: "wall_friction",
        parameter: name.clone(),
        new_parameter: Some((name, old.clamp(0.1, 0.9))),
        knob: None,
        spec: s,
        spec_lines: lines,
        physics: "particle–wall friction: how strongly the bodies (plate, container, funnel) hold the particles touching them; matters most where the walls are large against the bulk",
        size_dependent: false,
    })
}

/// Aspect ratios the elongation probe fits over.
pub const ASPECT: (f64, f64) = (1.2, 3.0);

/// Spheres of a cylinder clump of aspect ratio `a`: centres at most half a diameter
/// apart, so the surface has no deep waist: ⌈2a − 1⌉, at least 2.
pub fn spheres_for(a: f64) -> u32 {
    ((2.0 * a - 1.0 - 1e-9).ceil() as u32).max(2)
}

/// `x` in mm to six decimals.
fn mm(x: f64) -> String {
    num((x * 1e3 * 1e6).round() / 1e6)
}

/// Every sphere made a cylinder clump of aspect ratio `a` (the same diameter).
fn elongate(spec: &Spec, a: f64) -> Result<(Spec, Vec<String>), String> {
    let mut s = spec.clone();
    let mut lines = Vec::new();
    let k = spheres_for(a);
    for (name, p) in s.particles.iter_mut() {
        if let Shape::Sphere { radius } = p.shape {
            let d = 2.0 * radius;
            p.shape = Shape::Cylinder {
                length: a * d,
                diameter: d,
                spheres: k,
            };
            lines.push(format!(
                "particle {name} {{ material {}  shape cylinder(length {} mm, diameter {} mm, spheres {k}) }}",
                p.material,
                mm(a * d),
                mm(d)
            ));
        }
    }
    Ok((s, lines))
}

fn elongation(spec: &Spec) -> Result<Applied, String> {
    if spec
        .particles
        .values()
        .any(|p| !matches!(p.shape, Shape::Sphere { .. }))
    {
        return Err("the particles are not all spheres already".into());
    }
    let (s, lines) = elongate(spec, 1.5)?;
    Ok(Applied {
        effect: "elongation",
        parameter: "aspect ratio".into(),
        new_parameter: None,
        knob: Some(Knob {
            name: "aspect ratio",
            unit: "",
            low: ASPECT.0,
            high: ASPECT.1,
            off: None,
            build: elongate,
        }),
        spec: s,
        spec_lines: lines,
        physics: "particle elongation: interlocking multi-sphere particles resist rolling and pack looser; the same for every particle size",
        size_dependent: false,
    })
}

/// Relative size spreads the polydispersity probe fits over: w = 0 is the spec's one size.
pub const SPREAD: (f64, f64) = (0.0, 0.4);

/// Spreads below this are the one size (three classes would coincide).
const SPREAD_MIN: f64 = 1e-3;

/// Every sphere type given a size distribution of relative spread `w` about its
/// diameter d: three classes at (1 − w) d, d and (1 + w) d holding ¼, ½ and ¼ of the mass
/// (mass-weighted mean d, sd w·d/√2), written as a `discrete(...)` size distribution.
fn spread(spec: &Spec, w: f64) -> Result<(Spec, Vec<String>), String> {
    let mut s = spec.clone();
    let mut lines = Vec::new();
    for (name, p) in s.particles.iter_mut() {
        let Shape::Sphere { radius } = p.shape else {
            continue;
        };
        let d = 2.0 * radius;
        if w < SPREAD_MIN {
            lines.push(format!(
                "particle {name} {{ material {}  shape sphere(diameter {} mm) }}",
                p.material,
                mm(d)
            ));
            continue;
        }
        let sizes = [(1.0 - w) * d, d, (1.0 + w) * d];
        let mass = [0.25, 0.5, 0.25];
        // number ∝ mass / size³, relative to the smallest class (as the checker lowers it)
        let n: Vec<f64> = sizes
            .iter()
            .zip(mass)
            .map(|(x, m)| m / (x / sizes[0]).powi(3))
            .collect();
        let total: f64 = n.iter().sum();
        p.shape = Shape::Sphere {
            radius: sizes[0] / 2.0,
        };
        p.sizes = sizes
            .iter()
            .zip(mass.iter().zip(&n))
            .map(|(x, (m, k))| crate::check::SizeClass {
                scale: x / sizes[0],
                number: k / total,
                mass: *m,
            })
            .collect();
        lines.push(format!(
            "particle {name} {{ material {}  shape sphere(diameter discrete(sizes [{} mm, {} mm, {} mm], mass [1, 2, 1])) }}",
            p.material,
            mm(sizes[0]),
            mm(sizes[1]),
            mm(sizes[2])
        ));
    }
    if lines.is_empty() {
        return Err("no sphere particle".into());
    }
    Ok((s, lines))
}

fn polydispersity(spec: &Spec) -> Result<Applied, String> {
    if spec.particles.values().any(|p| !p.sizes.is_empty()) {
        return Err("the particles have a size distribution already".into());
    }
    if !spec
        .particles
        .values()
        .any(|p| matches!(p.shape, Shape::Sphere { .. }))
    {
        return Err("no particle is a sphere (a size distribution needs spheres)".into());
    }
    let (s, lines) = spread(spec, 0.2)?;
    Ok(Applied {
        effect: "polydispersity",
        parameter: "size spread".into(),
        new_parameter: None,
        knob: Some(Knob {
            name: "size spread",
            unit: "",
            low: SPREAD.0,
            high: SPREAD.1,
            off: Some(0.0),
            build: spread,
        }),
        spec: s,
        spec_lines: lines,
        physics: "size polydispersity: a spread of sizes about the nominal one (small grains fill the gaps between large ones, the packing is denser, the heap's slope and its grain count per mass change)",
        size_dependent: false,
    })
}

/// The restitution probe's lower end. Below 0.2 the runs of soft grains go unstable
/// (the suite's, shear modulus 0.5 MPa, time step 20 % of the Rayleigh time, friction 0.8:
/// 12 of 18 runs at 0.05, 4 of 18 at 0.1, none at 0.2 or above), and a probe whose run
/// fails is started again over a narrower range: its first attempt's runs are lost
/// (35–200 simulations in three of the suite's six cases with a model-form error, at
/// commit 568dd5a). Granular restitution coefficients below 0.2 are rare; a spec whose
/// own value is lower starts the range there.
pub const RESTITUTION_LOW: f64 = 0.2;

fn restitution(spec: &Spec) -> Result<Applied, String> {
    let pairs: Vec<usize> = (0..spec.interactions.len())
        .filter(|&k| particle_pair(spec, &spec.interactions[k]))
        .collect();
    if pairs.is_empty() {
        return Err("no particle–particle interaction".into());
    }
    let fixed: Vec<usize> = pairs
        .iter()
        .copied()
        .filter(|&k| matches!(spec.interactions[k].restitution, Val::Fixed(_)))
        .collect();
    if fixed.len() < pairs.len() {
        return Err("particle–particle restitution is a parameter already".into());
    }
    let old = spec.interactions[fixed[0]]
        .restitution
        .fixed()
        .unwrap_or(0.5);
    let mut s = spec.clone();
    let name = fresh_name(spec, "e_pp");
    let label = "particle-particle restitution";
    // from RESTITUTION_LOW (or the spec's own value when lower), so that the probe's
    // "off" value is the spec's
    let low = RESTITUTION_LOW.min(old);
    add_parameter(&mut s, &name, label, low, 0.95, Dim::NONE, "");
    for &k in &fixed {
        s.interactions[k].restitution = Val::Param(name.clone());
        s.interactions[k].from_default = false;
    }
    let mut lines = vec![param_line(&name, label, &format!("{low} .. 0.95"))];
    lines.extend(
        fixed
            .iter()
            .map(|&k| interaction_line(&s.interactions[k], &s.contact)),
    );
    Ok(Applied {
        effect: "restitution",
        parameter: name.clone(),
        new_parameter: Some((name, old.clamp(low, 0.95))),
        knob: None,
        spec: s,
        spec_lines: lines,
        physics: "particle–particle restitution (damping): how much energy a collision keeps; a livelier pour spreads the heap, a damped one builds it up",
        size_dependent: false,
    })
}

/// A catalogue entry: the effect switched on in a copy of the spec, or why it does not apply.
type Probe = fn(&Spec) -> Result<Applied, String>;

/// Every catalogue effect, applied to `spec` where it applies.
pub fn candidates(spec: &Spec) -> (Vec<Applied>, Vec<Skipped>) {
    let all: [(&'static str, Probe); 6] = [
        ("rolling_resistance", rolling),
        ("jkr_cohesion", jkr),
        ("elongation", elongation),
        ("polydispersity", polydispersity),
        ("wall_friction", wall_friction),
        ("restitution", restitution),
    ];
    let mut applied = Vec::new();
    let mut skipped = Vec::new();
    for (effect, f) in all {
        match f(spec) {
            Ok(a) => applied.push(a),
            Err(reason) => skipped.push(Skipped { effect, reason }),
        }
    }
    (applied, skipped)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::check::{check, NoFiles};

    const SPEC: &str = "study \"s\" { seed 1 }
material sand  { density 2650 kg/m3  poisson 0.25  shear_modulus 0.5 MPa }
particle grain { material sand  shape sphere(diameter 3 mm) }
contact hertz_mindlin
interaction sand ~ sand { restitution 0.3  static_friction 0.5 }
test heap {
  body table plane() { material sand }
  factory pour {
    region cylinder(at (0, 0, 20 mm), diameter 8 mm, height 8 mm)
    feed grain(mass 2.5 g, rate 12.5 g/s)
  }
  run { end 0.1 s }
  response height = pile_height(on table)
}
";

    /// The polydispersity probe's spec at a spread equals what the checker makes of the
    /// lines it prints (the same classes to 1e-12), and a spread of 0 is the spec itself.
    #[test]
    fn the_size_spread_is_the_checked_distribution_of_its_lines() {
        let (spec, d) = check(SPEC, &NoFiles);
        let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
        let (built, lines) = spread(&spec, 0.25).unwrap();
        assert_eq!(lines.len(), 1);
        let text = SPEC.replace(
            "particle grain { material sand  shape sphere(diameter 3 mm) }",
            &lines[0],
        );
        let (checked, d) = check(&text, &NoFiles);
        let checked = checked.unwrap_or_else(|| panic!("{}: {d:?}", lines[0]));
        let (a, b) = (&built.particles["grain"], &checked.particles["grain"]);
        match (&a.shape, &b.shape) {
            (Shape::Sphere { radius: r }, Shape::Sphere { radius: q }) => {
                assert!((r - q).abs() < 1e-15, "{r} vs {q}")
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(a.sizes.len(), 3);
        for (x, y) in a.sizes.iter().zip(&b.sizes) {
            for (u, v) in [(x.scale, y.scale), (x.number, y.number), (x.mass, y.mass)] {
                assert!((u - v).abs() < 1e-12, "{x:?} vs {y:?}");
            }
        }
        let (off, _) = spread(&spec, 0.0).unwrap();
        assert_eq!(off.particles, spec.particles);
    }

    /// A retried probe's range is halved towards its start, in the spec and in its
    /// parameter line: restitution 0.2 … 0.95 from 0.3 becomes 0.25 … 0.625 (exact
    /// to 1e-12), and the lines check.
    #[test]
    fn a_narrowed_probe_halves_its_range_towards_the_start() {
        let (spec, d) = check(SPEC, &NoFiles);
        let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
        let a = restitution(&spec).unwrap();
        let b = narrowed(&a).unwrap();
        let p = &b.spec.parameters["e_pp"];
        assert!(
            (p.low - 0.25).abs() < 1e-12 && (p.high - 0.625).abs() < 1e-12,
            "{p:?}"
        );
        assert_eq!(
            b.spec_lines[0],
            "parameter e_pp \"particle-particle restitution\" in 0.25 .. 0.625"
        );
        let c = narrowed(&b).unwrap();
        let q = &c.spec.parameters["e_pp"];
        assert!(
            (q.low - 0.275).abs() < 1e-12 && (q.high - 0.4625).abs() < 1e-12,
            "{q:?}"
        );
    }
}
