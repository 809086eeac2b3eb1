//! Pre-flight estimates: warnings, before any run, that a test as written will not give
//! what it measures. Each is an estimate from the spec's numbers (the poured mass, the
//! particle size and density, the geometry) and says them.

use super::spec::*;
use super::values::Env;
use super::Checker;
use crate::diagnostics::{Code, Diagnostic};
use crate::span::Span;
use crate::syntax::ast::{self, Item, TestItem};
use indexmap::IndexMap;
use std::f64::consts::PI;

/// A repose angle needs a pile this many mean grain diameters tall (the response's own
/// threshold, `dem::response::MIN_PILE_DIAMETERS`; `tests/check_preflight.rs` keeps the two
/// equal).
pub const MIN_PILE_DIAMETERS: f64 = 4.0;
/// A plausible low angle of repose for the estimate (dry glass beads, sand: 22–30°).
pub const PLAUSIBLE_ANGLE_DEG: f64 = 25.0;
/// Solid fraction of a poured heap (random loose packing of spheres: 0.55–0.60).
pub const HEAP_SOLID_FRACTION: f64 = 0.6;
/// An outlet narrower than this many grain diameters arches (Beverloo's empty annulus is
/// k = 1.5 d; stable arches form below about 5 d, Zuriguel et al. 2005).
pub const ARCHING_DIAMETERS: f64 = 5.0;
/// Beverloo's discharge law W = C ρ_b √g (D − k d)^{5/2} (Beverloo et al. 1961).
pub const BEVERLOO_C: f64 = 0.58;
pub const BEVERLOO_K: f64 = 1.5;
/// The largest safe time step as a fraction of the Rayleigh time step of the smallest
/// particle: above it the engine blames the time step when a run goes unstable (EDEM and
/// LIGGGHTS recommend 20 %; contacts last about 30 Rayleigh-fraction steps at 20 %).
pub const SAFE_RAYLEIGH_FRACTION: f64 = 0.3;
/// A container narrower than this many grain diameters packs measurably looser than the
/// bulk (the wall's loose layer; de Klerk 2003, packed-bed voidage at small column to
/// particle diameter ratios).
pub const BULK_WIDTH_DIAMETERS: f64 = 10.0;

/// What a feed pours, for the estimates: its solid volume (m³), its mass (kg) and its
/// particles' sphere diameters (m) with their number weights.
struct Pour {
    solid: f64,
    mass: f64,
    /// Σ count × mean sphere diameter, Σ count (for the number-mean diameter).
    d_sum: f64,
    count: f64,
    /// Whether every particle is a single sphere (Beverloo is for spheres).
    spheres_only: bool,
}

impl Pour {
    fn mean_d(&self) -> f64 {
        self.d_sum / self.count
    }
}

impl Checker<'_> {
    /// The pre-flight warnings of every test (W0507-W0510): at the study's fidelity, and
    /// (W0510) what a coarse-grained fidelity would break that the study's does not.
    pub(super) fn preflight(
        &mut self,
        file: &ast::File,
        materials: &IndexMap<String, Material>,
        particles: &IndexMap<String, ParticleType>,
        (study_fidelity, fidelities): (&str, &IndexMap<String, Fidelity>),
        (parameters, interactions, contact): (
            &IndexMap<String, Parameter>,
            &[Interaction],
            Option<&Contact>,
        ),
        tests: &IndexMap<String, Test>,
    ) {
        let fidelity = fidelities.get(study_fidelity);
        let (saved_c, saved_z) = (
            std::mem::take(&mut self.conditions),
            std::mem::take(&mut self.zips),
        );
        for item in &file.items {
            let Item::Test(t) = item else { continue };
            let Some(test) = tests.get(&t.name.name) else {
                continue;
            };
            let spans: IndexMap<&str, Span> = t
                .items
                .iter()
                .filter_map(|it| match it {
                    TestItem::Body { name, .. } | TestItem::Response { name, .. } => {
                        Some((name.name.as_str(), name.span))
                    }
                    _ => None,
                })
                .collect();
            self.conditions = test.conditions.clone();
            self.zips = test.zip.clone();
            let envs = self.condition_envs(64);
            let ctx = Ctx {
                materials,
                particles,
                fidelity,
                test,
            };
            let mut found = Vec::new();
            self.pile_estimate(&ctx, &envs, &spans, &mut found);
            self.outlet_estimate(&ctx, &envs, &spans, &mut found);
            let shown: Vec<Span> = found.iter().map(Diagnostic::span).collect();
            for d in found {
                self.err(d);
            }
            let timestep = t.items.iter().find_map(|i| match i {
                TestItem::Run { block, .. } => block.get("timestep").map(|p| p.value.span),
                _ => None,
            });
            self.timestep_estimate(&ctx, &envs, parameters, timestep.unwrap_or(t.name.span));
            if contact.is_some_and(|c| c.jkr) && matches!(test.backend, Backend::Builtin) {
                let span = timestep.unwrap_or(t.name.span);
                self.jkr_estimate(&ctx, &envs, (parameters, interactions), span);
            }
            // Coarser fidelities: what their parcels break that the study's particles do not.
            for (fname, f) in fidelities {
                let largest = f
                    .coarse_grain_of
                    .values()
                    .fold(f.coarse_grain, |a, b| a.max(*b));
                if fname == study_fidelity || largest <= 1.0 {
                    continue;
                }
                let coarse = Ctx {
                    fidelity: Some(f),
                    ..ctx
                };
                let mut more = Vec::new();
                self.pile_estimate(&coarse, &envs, &spans, &mut more);
                self.outlet_estimate(&coarse, &envs, &spans, &mut more);
                self.bulk_estimate(&coarse, &envs, &spans, &mut more);
                for mut d in more {
                    if shown.contains(&d.span()) {
                        continue;
                    }
                    d.code = Code::CoarseGrainTooCoarse;
                    if !matches!(d.help.as_deref(), Some(h) if h.contains("coarse-grain")) {
                        d.help = d.help.map(|h| {
                            format!("{h}; or coarse-grain this particle less at `{fname}`")
                        });
                    }
                    d.message = format!(
                        "at fidelity `{fname}` (coarse_grain {}): {}",
                        super::trim_number(largest),
                        d.message
                    );
                    self.err(d);
                }
            }
        }
        self.conditions = saved_c;
        self.zips = saved_z;
    }

    fn pile_estimate(
        &mut self,
        ctx: &Ctx,
        envs: &[Env],
        spans: &IndexMap<&str, Span>,
        out: &mut Vec<Diagnostic>,
    ) {
        let tan = PLAUSIBLE_ANGLE_DEG.to_radians().tan();
        for (rname, r) in &ctx.test.responses {
            let Response::ReposeAngle { on } = r else {
                continue;
            };
            let (Some(body), Some(&rspan), Some(&bspan)) = (
                ctx.test.bodies.get(on),
                spans.get(rname.as_str()),
                spans.get(on.as_str()),
            ) else {
                continue;
            };
            for env in envs {
                let at = |v: &Val| v.eval(&|_| None, &|c| env.get(c).copied());
                let Some(radius) = plate_radius(body, &at) else {
                    break;
                };
                let Some(pour) = ctx.pour(ctx.test.factories.values(), &at) else {
                    break;
                };
                let d = pour.mean_d();
                let bulk = pour.solid / HEAP_SOLID_FRACTION;
                let full = PI * radius.powi(3) * tan / 3.0;
                let h = if bulk >= full {
                    radius * tan
                } else {
                    (3.0 * bulk * tan * tan / PI).cbrt()
                };
                if h >= MIN_PILE_DIAMETERS * d {
                    continue;
                }
                let help = if radius * tan < MIN_PILE_DIAMETERS * d {
                    format!(
                        "a plate of radius {:.1} mm holds a pile at most {:.1} mm tall at \
                         {PLAUSIBLE_ANGLE_DEG}°: make it at least {:.1} mm in radius",
                        radius * 1e3,
                        radius * tan * 1e3,
                        MIN_PILE_DIAMETERS * d / tan * 1e3
                    )
                } else {
                    // The bulk volume of a cone 4 d tall at the angle, as mass.
                    let hn = MIN_PILE_DIAMETERS * d;
                    let need = PI * hn.powi(3) / (3.0 * tan * tan) * HEAP_SOLID_FRACTION;
                    format!(
                        "pour at least {:.3} g (a cone {:.1} mm tall at {PLAUSIBLE_ANGLE_DEG}°)",
                        need * pour.mass / pour.solid * 1e3,
                        hn * 1e3
                    )
                };
                out.push(
                    Diagnostic::new(
                        Code::PileTooSmall,
                        rspan,
                        format!(
                            "the pile on `{on}` is predicted too small to measure: {:.1} mm, \
                             {:.1} mean grain diameters (a flank needs {MIN_PILE_DIAMETERS}){}",
                            h * 1e3,
                            h / d,
                            at_conditions(env)
                        ),
                    )
                    .label(format!(
                        "{:.3} g poured: {:.0} mm3 of heap at a solid fraction of \
                         {HEAP_SOLID_FRACTION}, grains {:.2} mm across",
                        pour.mass * 1e3,
                        bulk * 1e9,
                        d * 1e3
                    ))
                    .also(bspan, format!("a plate {:.1} mm in radius", radius * 1e3))
                    .help(help),
                );
                break;
            }
        }
    }

    fn outlet_estimate(
        &mut self,
        ctx: &Ctx,
        envs: &[Env],
        spans: &IndexMap<&str, Span>,
        out: &mut Vec<Diagnostic>,
    ) {
        for (bname, body) in &ctx.test.bodies {
            let BodyShape::Cone { bottom, .. } = &body.shape else {
                continue;
            };
            let Some(&bspan) = spans.get(bname.as_str()) else {
                continue;
            };
            // The feeds poured into this funnel's top.
            let feeds: Vec<&Factory> = ctx
                .test
                .factories
                .values()
                .filter(|f| matches!(&f.region, Region::TopOf { body } if body == bname))
                .collect();
            if feeds.is_empty() {
                continue;
            }
            for env in envs {
                let at = |v: &Val| v.eval(&|_| None, &|c| env.get(c).copied());
                let (Some(outlet), Some(pour), Some(t_max)) = (
                    at(bottom),
                    ctx.pour(feeds.iter().copied(), &at),
                    at(&ctx.test.run.max_time),
                ) else {
                    break;
                };
                if !pour.spheres_only {
                    break;
                }
                let d = pour.mean_d();
                let rho_b = HEAP_SOLID_FRACTION * pour.mass / pour.solid;
                let free = outlet - BEVERLOO_K * d;
                let w = BEVERLOO_C * rho_b * 9.81f64.sqrt() * free.max(0.0).powf(2.5);
                let (message, label) = if outlet < ARCHING_DIAMETERS * d {
                    (
                        format!(
                            "the outlet of `{bname}` is {:.1} grain diameters wide: arches are \
                             likely to block it{}",
                            outlet / d,
                            at_conditions(env)
                        ),
                        format!(
                            "outlet {:.2} mm, grains {:.2} mm; a steady flow needs about \
                             {ARCHING_DIAMETERS} diameters",
                            outlet * 1e3,
                            d * 1e3
                        ),
                    )
                } else if pour.mass / w > t_max {
                    (
                        format!(
                            "`{bname}` cannot empty before the run ends: {:.3} g at {:.2} g/s \
                             takes {:.2} s, the run stops at {:.2} s{}",
                            pour.mass * 1e3,
                            w * 1e3,
                            pour.mass / w,
                            t_max,
                            at_conditions(env)
                        ),
                        format!(
                            "Beverloo: {BEVERLOO_C} ρb √g (D − {BEVERLOO_K} d)^2.5 with D = \
                             {:.2} mm, d = {:.2} mm, ρb = {:.0} kg/m3",
                            outlet * 1e3,
                            d * 1e3,
                            rho_b
                        ),
                    )
                } else {
                    continue;
                };
                out.push(
                    Diagnostic::new(Code::OutletTooNarrow, bspan, message)
                        .label(label)
                        .help("widen the outlet (`bottom`), pour smaller grains, or give the run more time (`max`)"),
                );
                break;
            }
        }
    }
}

/// The worst JKR pair found by [`Checker::jkr_estimate`]: the dashpot's fraction, the
/// largest safe share of the Rayleigh step, the materials and where (parameter values).
struct JkrWorst {
    x: f64,
    pct: f64,
    pair: (String, String),
    at: String,
}

impl Checker<'_> {
    /// W0511: a JKR pair of particle materials whose tangential dashpot, at rest, takes more
    /// than [`crate::dem::contact::JKR_SLIP_DAMPING_LIMIT`] of the sliding velocity a step
    /// (`contact::jkr_slip_damping`, the engine's own estimate: each material's smallest
    /// particle sphere and lightest particle), at the worst ends of the interaction's
    /// restitution and surface energy and of the other parameters.
    fn jkr_estimate(
        &mut self,
        ctx: &Ctx,
        envs: &[Env],
        (parameters, interactions): (&IndexMap<String, Parameter>, &[Interaction]),
        span: Span,
    ) {
        use crate::dem::contact::{jkr_slip_damping, PairLaw, JKR_SLIP_DAMPING_LIMIT};
        use crate::dem::scene as dem;
        let end = |v: &Val, high: bool| -> Option<f64> {
            let param = |n: &str| {
                parameters
                    .get(n)
                    .map(|p| p.fixed.unwrap_or(if high { p.high } else { p.low }))
            };
            v.eval(&param, &|_| None)
        };
        let mut worst: Option<JkrWorst> = None;
        for env in envs {
            for ends in 0..8u8 {
                let (e_high, g_high, rest_high) = (ends & 1 != 0, ends & 2 != 0, ends & 4 != 0);
                let at = |v: &Val| {
                    let param = |n: &str| {
                        parameters
                            .get(n)
                            .map(|p| p.fixed.unwrap_or(if rest_high { p.high } else { p.low }))
                    };
                    v.eval(&param, &|c| env.get(c).copied())
                };
                // Per material: (smallest sphere radius, lightest particle mass), and the
                // smallest Rayleigh step, over the feeds.
                let mut least: IndexMap<&str, (f64, f64)> = IndexMap::new();
                let mut tr_min = f64::INFINITY;
                for f in ctx.smallest_fed(&at) {
                    tr_min = tr_min.min(f.rayleigh);
                    let e = least.entry(f.material).or_insert((f.radius, f.mass));
                    *e = (e.0.min(f.radius), e.1.min(f.mass));
                }
                let dt = match ctx.test.run.timestep {
                    Timestep::Rayleigh(f) => f * tr_min,
                    Timestep::Absolute(dt) => dt,
                    // The engine lowers it where needed.
                    Timestep::Stable(_) => return,
                };
                if !(dt.is_finite() && dt > 0.0) {
                    continue;
                }
                for it in interactions {
                    let (Some(&(ra, ma)), Some(&(rb, mb))) =
                        (least.get(it.a.as_str()), least.get(it.b.as_str()))
                    else {
                        continue;
                    };
                    let dem_material = |name: &str| {
                        let m = ctx.materials.get(name)?;
                        Some(dem::Material {
                            name: name.to_string(),
                            density: at(&m.density)?,
                            poisson: at(&m.poisson)?,
                            shear_modulus: shear_modulus(m, &at)?,
                        })
                    };
                    // Coarse-graining keeps the cohesive stress: γ × k, as the lowering does.
                    let k = ctx.fidelity.map_or(1.0, |f| {
                        f.coarse_grain_of_material(ctx.particles, &it.a)
                            .max(f.coarse_grain_of_material(ctx.particles, &it.b))
                    });
                    let (Some(e), Some(gamma), Some(m1), Some(m2)) = (
                        end(&it.restitution, e_high),
                        end(&it.surface_energy, g_high),
                        dem_material(&it.a),
                        dem_material(&it.b),
                    ) else {
                        continue;
                    };
                    let law = PairLaw::cohesive(&m1, &m2, e, gamma * k);
                    let x = jkr_slip_damping(&law, (ra, ma), (rb, mb), dt);
                    if x > JKR_SLIP_DAMPING_LIMIT && worst.as_ref().is_none_or(|w| x > w.x) {
                        let named = |v: &Val, val: f64, unit: &str| match v {
                            Val::Param(p) => format!("{p} = {}{unit}", super::trim_number(val)),
                            _ => String::new(),
                        };
                        let at: Vec<String> = [
                            named(&it.restitution, e, ""),
                            named(&it.surface_energy, gamma, " J/m²"),
                        ]
                        .into_iter()
                        .filter(|s| !s.is_empty())
                        .collect();
                        worst = Some(JkrWorst {
                            x,
                            pct: (100.0 * dt / tr_min * JKR_SLIP_DAMPING_LIMIT / x).floor(),
                            pair: (it.a.clone(), it.b.clone()),
                            at: if at.is_empty() {
                                at_conditions(env)
                            } else {
                                format!(" at {}{}", at.join(", "), at_conditions(env))
                            },
                        });
                    }
                }
            }
        }
        let Some(w) = worst else { return };
        self.err(
            Diagnostic::new(
                Code::JkrDashpot,
                span,
                format!(
                    "the JKR contacts of {} ~ {} are stiff at rest and heavily damped{}: \
                     their tangential dashpot takes {:.2} of the sliding velocity a step, \
                     above the {JKR_SLIP_DAMPING_LIMIT} an explicit step keeps",
                    w.pair.0, w.pair.1, w.at, w.x
                ),
            )
            .label("resting grains chatter, gain energy, and runs there may go unstable")
            .help(format!(
                "use `timestep stable(max 20 %)` (each run's step lowered where its values \
                 need it, to {pct} % here), `timestep {pct} %` or less, or a higher \
                 restitution or a lower surface energy for this pair",
                pct = w.pct.max(1.0)
            )),
        );
    }

    /// W0509: an absolute time step above [`SAFE_RAYLEIGH_FRACTION`] of the Rayleigh time
    /// step of the smallest particle fed (the smallest class of a distribution, at the
    /// stiffest and lightest values of its material's parameters), or a Rayleigh fraction
    /// above it.
    fn timestep_estimate(
        &mut self,
        ctx: &Ctx,
        envs: &[Env],
        parameters: &IndexMap<String, Parameter>,
        span: Span,
    ) {
        let dt = match ctx.test.run.timestep {
            Timestep::Rayleigh(f) | Timestep::Stable(f) if f > SAFE_RAYLEIGH_FRACTION => {
                self.err(
                    Diagnostic::new(
                        Code::TimestepAboveRayleigh,
                        span,
                        format!(
                            "the time step is {:.0} % of the Rayleigh time step of the smallest \
                             particle, above the safe {:.0} %",
                            f * 100.0,
                            SAFE_RAYLEIGH_FRACTION * 100.0
                        ),
                    )
                    .label("contacts this short are not resolved: energy grows, runs blow up")
                    .help("write `timestep 20 %`"),
                );
                return;
            }
            Timestep::Rayleigh(_) | Timestep::Stable(_) => return,
            Timestep::Absolute(dt) => dt,
        };
        // The smallest Rayleigh step over the feeds, the conditions and both ends of every
        // parameter's range.
        let mut worst: Option<(f64, f64, &str)> = None;
        for env in envs {
            for end in [0, 1] {
                let param = |n: &str| {
                    parameters
                        .get(n)
                        .map(|p| p.fixed.unwrap_or(if end == 0 { p.low } else { p.high }))
                };
                let at = |v: &Val| v.eval(&param, &|c| env.get(c).copied());
                for f in ctx.smallest_fed(&at) {
                    if worst.is_none_or(|w| f.rayleigh < w.0) {
                        worst = Some((f.rayleigh, f.radius, f.particle));
                    }
                }
            }
        }
        let Some((tr, r, particle)) = worst else {
            return;
        };
        if dt <= SAFE_RAYLEIGH_FRACTION * tr {
            return;
        }
        self.err(
            Diagnostic::new(
                Code::TimestepAboveRayleigh,
                span,
                format!(
                    "the time step {dt:.3e} s is {:.0} % of the Rayleigh time step of the \
                     smallest particle, above the safe {:.0} %",
                    100.0 * dt / tr,
                    SAFE_RAYLEIGH_FRACTION * 100.0
                ),
            )
            .label(format!(
                "`{particle}` of radius {:.3} mm: Rayleigh time step {tr:.3e} s (stiffest, \
                 lightest values of its material)",
                r * 1e3
            ))
            .help(format!(
                "write `timestep 20 %` (the step then follows the smallest particle), or at \
                 most {:.3e} s",
                SAFE_RAYLEIGH_FRACTION * tr
            )),
        );
    }

    /// A bulk density measured in a container only a few parcels wide (W0510 at a
    /// coarse fidelity): the wall's loose layer then lowers what is measured.
    fn bulk_estimate(
        &mut self,
        ctx: &Ctx,
        envs: &[Env],
        spans: &IndexMap<&str, Span>,
        out: &mut Vec<Diagnostic>,
    ) {
        for (rname, r) in &ctx.test.responses {
            let Response::BulkDensity { body } = r else {
                continue;
            };
            let (Some(b), Some(&rspan)) = (ctx.test.bodies.get(body), spans.get(rname.as_str()))
            else {
                continue;
            };
            for env in envs {
                let at = |v: &Val| v.eval(&|_| None, &|c| env.get(c).copied());
                let (Some(radius), Some(pour)) = (
                    plate_radius(b, &at),
                    ctx.pour(ctx.test.factories.values(), &at),
                ) else {
                    break;
                };
                let d = pour.mean_d();
                if 2.0 * radius >= BULK_WIDTH_DIAMETERS * d {
                    continue;
                }
                out.push(
                    Diagnostic::new(
                        Code::CoarseGrainTooCoarse,
                        rspan,
                        format!(
                            "`{body}` is {:.1} grain diameters wide: its walls loosen the \
                             packing it measures{}",
                            2.0 * radius / d,
                            at_conditions(env)
                        ),
                    )
                    .label(format!(
                        "{:.1} mm across, grains {:.2} mm; the bulk needs about \
                         {BULK_WIDTH_DIAMETERS} diameters",
                        2.0 * radius * 1e3,
                        d * 1e3
                    ))
                    .help("coarse-grain less for this test (`coarse_grain (particle k)`)"),
                );
                break;
            }
        }
    }
}

#[derive(Clone, Copy)]
struct Ctx<'a> {
    materials: &'a IndexMap<String, Material>,
    particles: &'a IndexMap<String, ParticleType>,
    fidelity: Option<&'a Fidelity>,
    test: &'a Test,
}

/// A feed's smallest particle at some parameter and condition values (`Ctx::smallest_fed`).
struct Fed<'a> {
    particle: &'a str,
    material: &'a str,
    /// Its smallest sphere's radius and its mass (the smallest size class, scaled and
    /// coarse-grained; a cylinder's or clump's spheres counted whole), m and kg.
    radius: f64,
    mass: f64,
    /// The Rayleigh time step of that sphere, s.
    rayleigh: f64,
}

/// A material's shear modulus, from Young's modulus where the spec gives that.
fn shear_modulus(m: &Material, at: &dyn Fn(&Val) -> Option<f64>) -> Option<f64> {
    match &m.youngs_modulus {
        Some(e) => Some(at(e)? / (2.0 * (1.0 + at(&m.poisson)?))),
        None => at(&m.shear_modulus),
    }
}

impl Ctx<'_> {
    /// Every feed's smallest particle at these values (feeds whose values are unknown are
    /// left out).
    fn smallest_fed(&self, at: &dyn Fn(&Val) -> Option<f64>) -> Vec<Fed<'_>> {
        let mut out = Vec::new();
        for f in self.test.factories.values() {
            for feed in &f.feeds {
                let Some((ty, m)) = self
                    .particles
                    .get_key_value(&feed.particle)
                    .and_then(|(n, ty)| Some(((n, ty), self.materials.get(&ty.material)?)))
                else {
                    continue;
                };
                let (Some(scale), Some(rho), Some(nu), Some(g)) = (
                    at(&feed.scale),
                    at(&m.density),
                    at(&m.poisson),
                    shear_modulus(m, at),
                ) else {
                    continue;
                };
                let smallest = ty.1.sizes.iter().map(|c| c.scale).fold(1.0, f64::min);
                let k = self
                    .fidelity
                    .map_or(1.0, |f| f.coarse_grain_for(&feed.particle));
                let s = smallest * scale * k;
                let (r, cubes) = match &ty.1.shape {
                    Shape::Sphere { radius } => (*radius, radius.powi(3)),
                    Shape::Cylinder {
                        diameter, spheres, ..
                    } => (
                        diameter / 2.0,
                        f64::from(*spheres) * (diameter / 2.0).powi(3),
                    ),
                    Shape::Clump { spheres } => (
                        spheres.iter().map(|c| c.1).fold(f64::INFINITY, f64::min),
                        spheres.iter().map(|c| c.1.powi(3)).sum(),
                    ),
                };
                let r = r * s;
                let rayleigh = PI * r * (rho / g).sqrt() / (0.1631 * nu + 0.8766);
                if rayleigh.is_finite() {
                    out.push(Fed {
                        particle: ty.0,
                        material: &ty.1.material,
                        radius: r,
                        mass: rho * 4.0 / 3.0 * PI * cubes * s.powi(3),
                        rayleigh,
                    });
                }
            }
        }
        out
    }

    /// What `factories` pour at these condition values (`None`: a value is a parameter or
    /// unknown, or nothing is poured).
    fn pour<'f>(
        &self,
        factories: impl Iterator<Item = &'f Factory>,
        at: &dyn Fn(&Val) -> Option<f64>,
    ) -> Option<Pour> {
        let mass_scale = self.fidelity.map_or(1.0, |f| f.mass_scale);
        let mut p = Pour {
            solid: 0.0,
            mass: 0.0,
            d_sum: 0.0,
            count: 0.0,
            spheres_only: true,
        };
        for f in factories {
            for feed in &f.feeds {
                let ty = self.particles.get(&feed.particle)?;
                let rho = self.materials.get(&ty.material)?.density.fixed()?;
                let k = at(&feed.scale)?
                    * self
                        .fidelity
                        .map_or(1.0, |f| f.coarse_grain_for(&feed.particle));
                let mass = at(&feed.mass)? * mass_scale;
                // Number-mean sphere diameter and mean particle volume of the type.
                let (d1, v1, spheres) = match &ty.shape {
                    Shape::Sphere { radius } => {
                        (2.0 * radius, 4.0 / 3.0 * PI * radius.powi(3), 1.0)
                    }
                    Shape::Cylinder {
                        length,
                        diameter,
                        spheres,
                    } => (
                        *diameter,
                        PI * diameter * diameter / 4.0 * length,
                        f64::from(*spheres),
                    ),
                    Shape::Clump { spheres } => {
                        let n = spheres.len().max(1) as f64;
                        (
                            2.0 * spheres.iter().map(|s| s.1).sum::<f64>() / n,
                            spheres
                                .iter()
                                .map(|s| 4.0 / 3.0 * PI * s.1.powi(3))
                                .fold(0.0, f64::max),
                            n,
                        )
                    }
                };
                p.spheres_only &= matches!(ty.shape, Shape::Sphere { .. });
                let (dm, vm) = if ty.sizes.is_empty() {
                    (d1, v1)
                } else {
                    (
                        d1 * ty.sizes.iter().map(|c| c.number * c.scale).sum::<f64>(),
                        v1 * ty
                            .sizes
                            .iter()
                            .map(|c| c.number * c.scale.powi(3))
                            .sum::<f64>(),
                    )
                };
                let (dm, vm) = (dm * k, vm * k.powi(3));
                let count = mass / (rho * vm) * spheres;
                p.solid += mass / rho;
                p.mass += mass;
                p.d_sum += count * dm;
                p.count += count;
            }
        }
        (p.count > 0.0 && p.solid > 0.0).then_some(p)
    }
}

/// The radius of the flat floor a pile forms on: a cylinder's, or half a box's narrower
/// side (`None` for other bodies).
fn plate_radius(b: &Body, at: &dyn Fn(&Val) -> Option<f64>) -> Option<f64> {
    match &b.shape {
        BodyShape::Cylinder { diameter, .. } => Some(at(diameter)? / 2.0),
        BodyShape::Box { size, .. } => Some(at(&size[0])?.min(at(&size[1])?) / 2.0),
        _ => None,
    }
}

fn at_conditions(env: &Env) -> String {
    if env.is_empty() {
        return String::new();
    }
    format!(
        " (at {}, SI)",
        env.iter()
            .map(|(n, v)| format!("{n} = {}", super::trim_number(*v)))
            .collect::<Vec<_>>()
            .join(", ")
    )
}
