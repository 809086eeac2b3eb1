//! Top-level items: study, fidelity, material, particle, contact, interaction, parameter.

use super::spec::*;
use super::{Bounds, Checker, Refs};
use crate::diagnostics::{Code, Diagnostic};
use crate::span::Span;
use crate::syntax::ast::{self, Item, ValueKind};
use crate::syntax::vocabulary::{words, Place};
use crate::units::{parse_unit, Dim};
use indexmap::IndexMap;

impl Checker<'_> {
    pub(super) fn study(&mut self, file: &ast::File) -> Study {
        let mut study = Study {
            name: String::new(),
            seed: 0,
            fidelity: "full".into(),
            retries: 0,
        };
        let mut first: Option<Span> = None;
        let fid_names: Vec<String> = file
            .items
            .iter()
            .filter_map(|i| match i {
                Item::Fidelity(n) => Some(n.name.name.clone()),
                _ => None,
            })
            .chain(std::iter::once("full".to_string()))
            .collect();
        for item in &file.items {
            let Item::Study { name, block, span } = item else {
                continue;
            };
            if let Some(f) = first {
                self.err(
                    Diagnostic::new(Code::Duplicate, *span, "a spec has one `study`")
                        .label("second study")
                        .also(f, "first study here")
                        .help("merge the two study blocks"),
                );
                continue;
            }
            first = Some(*span);
            study.name = name.value.clone();
            let props = self.props(block, &["seed", "fidelity", "retries"], "study");
            if let Some(p) = props.get("seed") {
                if let Some(s) = self.literal(&p.value, Dim::NONE, "seed") {
                    if s.fract() == 0.0 && (0.0..=9.007e15).contains(&s) {
                        study.seed = s as u64;
                    } else {
                        self.err(
                            Diagnostic::new(
                                Code::OutOfBounds,
                                p.value.span,
                                "seed must be a whole number ≥ 0",
                            )
                            .label("not a valid seed")
                            .help("use a whole number such as `2023`"),
                        );
                    }
                }
            }
            if let Some(p) = props.get("retries") {
                if let Some(n) = self.literal(&p.value, Dim::NONE, "retries") {
                    if n.fract() == 0.0 && (0.0..=MAX_RETRIES as f64).contains(&n) {
                        study.retries = n as u32;
                    } else {
                        self.err(
                            Diagnostic::new(
                                Code::OutOfBounds,
                                p.value.span,
                                format!("retries must be a whole number from 0 to {MAX_RETRIES}"),
                            )
                            .label("not a valid retry count")
                            .help("write `retries 1` to run a failed simulation once more with another seed"),
                        );
                    }
                }
            }
            if let Some(p) = props.get("fidelity") {
                match p.value.as_ident() {
                    Some(id) if fid_names.contains(&id.name) => study.fidelity = id.name.clone(),
                    Some(id) => {
                        let c: Vec<&str> = fid_names.iter().map(String::as_str).collect();
                        self.unknown(
                            Code::UnknownName,
                            "fidelity",
                            id,
                            &c,
                            "define it with `fidelity NAME { mass_scale 10 % }`",
                        );
                    }
                    None => self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            p.value.span,
                            "fidelity must name a fidelity preset",
                        )
                        .label("not a name")
                        .help("write e.g. `fidelity quick`"),
                    ),
                }
            }
        }
        if first.is_none() {
            self.err(
                Diagnostic::new(
                    Code::MissingItem,
                    Span::new(0, 0),
                    "the spec has no `study`",
                )
                .label("expected a study here")
                .help("start the file with `study \"name\" { seed 1 }`"),
            );
        }
        study
    }

    pub(super) fn fidelities(&mut self, file: &ast::File) -> IndexMap<String, Fidelity> {
        let mut out = IndexMap::new();
        let full = Fidelity {
            mass_scale: 1.0,
            coarse_grain: 1.0,
            coarse_grain_of: IndexMap::new(),
        };
        out.insert("full".to_string(), full);
        for item in &file.items {
            let Item::Fidelity(n) = item else { continue };
            let props = self.props(&n.block, &["mass_scale", "coarse_grain"], "fidelity");
            let mass_scale = match props.get("mass_scale") {
                Some(p) => self.bounded(&p.value, Dim::NONE, Bounds::FRACTION, "mass_scale"),
                None => Some(1.0),
            };
            let mut coarse_grain_of = IndexMap::new();
            let coarse_grain = match props.get("coarse_grain") {
                // `coarse_grain (grain 2.5, stem 1.2)`: factors per particle type.
                Some(p) => match &p.value.kind {
                    ValueKind::Record(args) => self
                        .coarse_grain_per_particle(args, &mut coarse_grain_of)
                        .then_some(1.0),
                    _ => self.bounded(&p.value, Dim::NONE, Bounds::AT_LEAST_ONE, "coarse_grain"),
                },
                None => Some(1.0),
            };
            if let (Some(mass_scale), Some(coarse_grain)) = (mass_scale, coarse_grain) {
                out.insert(
                    n.name.name.clone(),
                    Fidelity {
                        mass_scale,
                        coarse_grain,
                        coarse_grain_of,
                    },
                );
            }
        }
        out
    }

    /// `(PARTICLE FACTOR, ...)`; false after reporting a problem.
    fn coarse_grain_per_particle(
        &mut self,
        args: &[ast::Arg],
        out: &mut IndexMap<String, f64>,
    ) -> bool {
        let mut ok = true;
        for a in args {
            let Some(k) = &a.key else { continue };
            if !self.particles.contains_key(&k.name) {
                let names: Vec<String> = self.particles.keys().cloned().collect();
                let names: Vec<&str> = names.iter().map(String::as_str).collect();
                self.unknown(
                    Code::UnknownName,
                    "particle",
                    k,
                    &names,
                    "define it with `particle NAME { ... }`",
                );
                ok = false;
                continue;
            }
            match self.bounded(&a.value, Dim::NONE, Bounds::AT_LEAST_ONE, "coarse_grain") {
                Some(x) => {
                    out.insert(k.name.clone(), x);
                }
                None => ok = false,
            }
        }
        ok
    }

    pub(super) fn materials(&mut self, file: &ast::File) -> IndexMap<String, Material> {
        let mut out = IndexMap::new();
        for item in &file.items {
            let Item::Material(n) = item else { continue };
            let what = format!("material `{}`", n.name.name);
            let props = self.props(
                &n.block,
                &["density", "poisson", "shear_modulus", "youngs_modulus"],
                &what,
            );
            let density = self
                .required(&props, "density", &what, "1000 kg/m3")
                .and_then(|p| {
                    self.val(
                        &p.value,
                        Dim::DENSITY,
                        Bounds::POSITIVE,
                        "density",
                        Refs::Params,
                    )
                });
            let poisson = self
                .required(&props, "poisson", &what, "0.3")
                .and_then(|p| {
                    self.val(
                        &p.value,
                        Dim::NONE,
                        Bounds::POISSON,
                        "poisson ratio",
                        Refs::Params,
                    )
                });
            let (g, e) = (props.get("shear_modulus"), props.get("youngs_modulus"));
            let moduli = match (g, e) {
                (Some(g), None) => self
                    .val(
                        &g.value,
                        Dim::PRESSURE,
                        Bounds::POSITIVE,
                        "shear modulus",
                        Refs::Params,
                    )
                    .map(|g| (g, None)),
                (None, Some(e)) => {
                    let ev = self.val(
                        &e.value,
                        Dim::PRESSURE,
                        Bounds::POSITIVE,
                        "youngs modulus",
                        Refs::Params,
                    );
                    match (ev, poisson.as_ref()) {
                        (Some(Val::Fixed(e)), Some(Val::Fixed(nu))) => {
                            Some((Val::Fixed(e / (2.0 * (1.0 + nu))), Some(Val::Fixed(e))))
                        }
                        (Some(ev), Some(_)) => {
                            // G follows E at run time when either is a parameter.
                            Some((ev.clone(), Some(ev)))
                        }
                        _ => None,
                    }
                }
                (Some(g), Some(e)) => {
                    self.err(
                        Diagnostic::new(
                            Code::Duplicate,
                            e.key.span,
                            format!("{what} gives both a shear and a Young's modulus"),
                        )
                        .label("second modulus")
                        .also(g.key.span, "shear modulus here")
                        .help("give one: G = E / (2 (1 + ν))"),
                    );
                    None
                }
                (None, None)
                    if props.misspelt("shear_modulus") || props.misspelt("youngs_modulus") =>
                {
                    None
                }
                (None, None) => {
                    self.err(
                        Diagnostic::new(
                            Code::MissingProperty,
                            props.span(),
                            format!("{what} has no modulus"),
                        )
                        .label("`shear_modulus` or `youngs_modulus` missing")
                        .help("add `shear_modulus 1 MPa` (or `youngs_modulus 2.6 MPa`)"),
                    );
                    None
                }
            };
            // Fixed constants far from any real material's: a warning with the numbers.
            let modulus = match (props.get("youngs_modulus"), &moduli) {
                (Some(p), Some((_, Some(Val::Fixed(e))))) => Some((p, *e)),
                _ => match (props.get("shear_modulus"), &moduli) {
                    (Some(p), Some((Val::Fixed(g), _))) => Some((p, *g)),
                    _ => None,
                },
            };
            let rho = match (props.get("density"), &density) {
                (Some(p), Some(Val::Fixed(x))) => Some((p, *x)),
                _ => None,
            };
            for (found, range, unit) in [
                (rho, DENSITY_PLAUSIBLE, "kg/m3"),
                (modulus, MODULUS_PLAUSIBLE, "Pa"),
            ] {
                if let Some((p, x)) = found {
                    if !(range.0..=range.1).contains(&x) {
                        self.err(implausible(&what, p, x, range, unit));
                    }
                }
            }
            if let (Some(density), Some(poisson), Some((shear_modulus, youngs_modulus))) =
                (density, poisson, moduli)
            {
                out.insert(
                    n.name.name.clone(),
                    Material {
                        density,
                        poisson,
                        shear_modulus,
                        youngs_modulus,
                    },
                );
            }
        }
        out
    }

    pub(super) fn particles(&mut self, file: &ast::File) -> IndexMap<String, ParticleType> {
        let mut out = IndexMap::new();
        for item in &file.items {
            let Item::Particle(n) = item else { continue };
            let what = format!("particle `{}`", n.name.name);
            let props = self.props(&n.block, &["material", "shape"], &what);
            let material = self
                .required(&props, "material", &what, "steel")
                .and_then(|p| self.material_ref(&p.value));
            let shape = self
                .required(&props, "shape", &what, "sphere(diameter 1 mm)")
                .and_then(|p| self.particle_shape(&p.value));
            if let (Some(material), Some((shape, sizes))) = (material, shape) {
                out.insert(
                    n.name.name.clone(),
                    ParticleType {
                        material,
                        shape,
                        sizes,
                    },
                );
            }
        }
        out
    }

    /// A particle's shape, and its size distribution when the sphere's size is one.
    fn particle_shape(&mut self, v: &ast::Value) -> Option<(Shape, Vec<SizeClass>)> {
        if let ValueKind::Call(call) = &v.kind {
            if call.name.name == "sphere" {
                let dist = ["diameter", "radius"].into_iter().find_map(|k| {
                    let a = call.named(k)?;
                    let ValueKind::Call(d) = &a.value.kind else {
                        return None;
                    };
                    words(Place::Distribution)
                        .any(|w| w == d.name.name)
                        .then_some((k, d))
                });
                if let Some((key, d)) = dist {
                    self.args_only(call, &["diameter", "radius"], "sphere");
                    if call.named("diameter").is_some() && call.named("radius").is_some() {
                        self.radius_arg(call, "sphere");
                        return None;
                    }
                    let half = if key == "diameter" { 0.5 } else { 1.0 };
                    let (smallest, classes) = self.size_distribution(d, key)?;
                    return Some((
                        Shape::Sphere {
                            radius: smallest * half,
                        },
                        classes,
                    ));
                }
            }
        }
        self.shape(v).map(|s| (s, Vec::new()))
    }

    fn shape(&mut self, v: &ast::Value) -> Option<Shape> {
        let ValueKind::Call(call) = &v.kind else {
            self.err(
                Diagnostic::new(Code::WrongValue, v.span, format!("a shape is a call such as `sphere(diameter 1 mm)`, found {}", v.describe()))
                    .label("not a shape")
                    .help("shapes: sphere(diameter D), cylinder(length L, diameter D, spheres N), clump(sphere(at (x, y, z) mm, radius r), ...)"),
            );
            return None;
        };
        match call.name.name.as_str() {
            "sphere" => {
                self.args_only(call, &["diameter", "radius"], "sphere");
                self.radius_arg(call, "sphere")
                    .map(|radius| Shape::Sphere { radius })
            }
            "cylinder" => {
                self.args_only(call, &["length", "diameter", "spheres"], "cylinder");
                let length = self
                    .arg(call, "length", "cylinder", "5.5 mm")
                    .and_then(|a| {
                        self.bounded(&a.value, Dim::LENGTH, Bounds::POSITIVE, "cylinder length")
                    });
                let diameter = self
                    .arg(call, "diameter", "cylinder", "2 mm")
                    .and_then(|a| {
                        self.bounded(&a.value, Dim::LENGTH, Bounds::POSITIVE, "cylinder diameter")
                    });
                let spheres = self
                    .arg(call, "spheres", "cylinder", "5")
                    .and_then(|a| self.count(&a.value, 1, "sphere count"));
                let (length, diameter, spheres) = (length?, diameter?, spheres?);
                if spheres > 1 && length < diameter {
                    let span = call.named("length").map_or(call.span, |a| a.span);
                    self.err(
                        Diagnostic::new(
                            Code::OutOfBounds,
                            span,
                            "a multi-sphere cylinder must be at least as long as it is wide",
                        )
                        .label("shorter than its diameter")
                        .help("use a sphere, or make the length ≥ the diameter"),
                    );
                    return None;
                }
                Some(Shape::Cylinder {
                    length,
                    diameter,
                    spheres,
                })
            }
            "clump" => {
                let mut spheres = Vec::new();
                let mut ok = true;
                for a in &call.args {
                    match (&a.key, &a.value.kind) {
                        (None, ValueKind::Call(s)) if s.name.name == "sphere" => {
                            self.args_only(s, &["at", "diameter", "radius"], "clump sphere");
                            let at =
                                self.arg(s, "at", "clump sphere", "(0, 0, 0) mm")
                                    .and_then(|a| {
                                        self.fixed_vector(&a.value, Dim::LENGTH, "sphere offset")
                                    });
                            let r = self.radius_arg(s, "clump sphere");
                            match (at, r) {
                                (Some(at), Some(r)) => spheres.push((at, r)),
                                _ => ok = false,
                            }
                        }
                        _ => {
                            ok = false;
                            self.err(
                                Diagnostic::new(Code::WrongValue, a.span, "a clump lists spheres")
                                    .label("not a sphere")
                                    .help("write `sphere(at (x, y, z) mm, radius r mm)`"),
                            );
                        }
                    }
                }
                if spheres.is_empty() && ok {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            call.span,
                            "a clump needs at least one sphere",
                        )
                        .label("empty clump")
                        .help("write `clump(sphere(at (0, 0, 0) mm, radius 1 mm), ...)`"),
                    );
                    return None;
                }
                ok.then_some(Shape::Clump { spheres })
            }
            other => {
                let mut d = Diagnostic::new(
                    Code::UnknownName,
                    call.name.span,
                    format!("unknown particle shape `{other}`"),
                )
                .label("not a shape");
                d = d.did_you_mean(
                    other,
                    ["sphere", "cylinder", "clump"],
                    "shapes: sphere, cylinder, clump",
                );
                self.err(d);
                None
            }
        }
    }

    /// `diameter D` or `radius r` → radius in m.
    fn radius_arg(&mut self, call: &ast::Call, what: &str) -> Option<f64> {
        match (call.named("diameter"), call.named("radius")) {
            (Some(d), None) => self
                .bounded(
                    &d.value,
                    Dim::LENGTH,
                    Bounds::POSITIVE,
                    &format!("{what} diameter"),
                )
                .map(|d| d / 2.0),
            (None, Some(r)) => self.bounded(
                &r.value,
                Dim::LENGTH,
                Bounds::POSITIVE,
                &format!("{what} radius"),
            ),
            (Some(_), Some(r)) => {
                self.err(
                    Diagnostic::new(
                        Code::Duplicate,
                        r.span,
                        format!("{what} gives both a diameter and a radius"),
                    )
                    .label("second size")
                    .help("give one of them"),
                );
                None
            }
            (None, None) => {
                self.err(
                    Diagnostic::new(
                        Code::MissingProperty,
                        call.span,
                        format!("{what} has no size"),
                    )
                    .label("`diameter` or `radius` missing")
                    .help(format!("write `{}(diameter 1 mm)`", call.name.name)),
                );
                None
            }
        }
    }

    /// A required named argument of a call.
    pub(crate) fn arg<'c>(
        &mut self,
        call: &'c ast::Call,
        key: &str,
        what: &str,
        example: &str,
    ) -> Option<&'c ast::Arg> {
        let a = call.named(key);
        if a.is_none() {
            self.err(
                Diagnostic::new(
                    Code::MissingProperty,
                    call.span,
                    format!("{what} has no `{key}`"),
                )
                .label(format!("`{key}` missing"))
                .help(format!("add `{key} {example}` inside the parentheses")),
            );
        }
        a
    }

    /// Report named arguments outside `allowed` and positional ones (this call takes none).
    pub(crate) fn args_only(&mut self, call: &ast::Call, allowed: &[&str], what: &str) {
        self.args_allowed(call, allowed, what, 0);
    }

    /// Like [`Self::args_only`], allowing up to `positional` unnamed arguments.
    pub(crate) fn args_allowed(
        &mut self,
        call: &ast::Call,
        allowed: &[&str],
        what: &str,
        positional: usize,
    ) {
        let mut seen: Vec<&str> = Vec::new();
        let mut npos = 0;
        for a in &call.args {
            let Some(k) = &a.key else {
                npos += 1;
                if npos > positional {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            a.span,
                            format!("{what} takes named arguments"),
                        )
                        .label("unnamed argument")
                        .help(format!(
                            "write `name value`; {what} takes: {}",
                            allowed.join(", ")
                        )),
                    );
                }
                continue;
            };
            if !allowed.contains(&k.name.as_str()) {
                let mut d = Diagnostic::new(
                    Code::UnknownProperty,
                    k.span,
                    format!("unknown argument `{}` of {what}", k.name),
                )
                .label("not an argument here");
                d = d.did_you_mean(
                    &k.name,
                    allowed.iter().copied(),
                    format!("{what} takes: {}", allowed.join(", ")),
                );
                self.err(d);
            } else if seen.contains(&k.name.as_str()) {
                self.err(
                    Diagnostic::new(
                        Code::Duplicate,
                        k.span,
                        format!("`{}` is given twice", k.name),
                    )
                    .label("second value")
                    .help("keep one of them"),
                );
            }
            seen.push(&k.name);
        }
    }

    pub(super) fn contact(&mut self, file: &ast::File) -> Option<Contact> {
        let mut result = None;
        let mut first: Option<Span> = None;
        for item in &file.items {
            let Item::Contact { effects, span } = item else {
                continue;
            };
            if let Some(f) = first {
                self.err(
                    Diagnostic::new_given_twice(
                        "a spec has one `contact` line",
                        *span,
                        "second contact model",
                        f,
                    )
                    .help("combine them: `contact hertz_mindlin + rolling(constant_torque) + jkr`"),
                );
                continue;
            }
            first = Some(*span);
            let mut contact = Contact {
                base: ContactBase::HertzMindlin,
                rolling: None,
                jkr: false,
            };
            let mut ok = true;
            let mut seen: Vec<(&str, Span)> = Vec::new();
            for (i, e) in effects.iter().enumerate() {
                let name = e.name.name.as_str();
                if let Some((_, s)) = seen.iter().find(|(n, _)| *n == name) {
                    self.err(
                        Diagnostic::new(
                            Code::ContactModel,
                            e.span,
                            format!("`{name}` appears twice in the contact model"),
                        )
                        .label("repeated")
                        .also(*s, "first here")
                        .help("list each effect once"),
                    );
                    ok = false;
                    continue;
                }
                seen.push((name, e.span));
                match (i, name) {
                    (0, "hertz_mindlin") => {}
                    (0, _) => {
                        self.err(
                            Diagnostic::new(Code::ContactModel, e.span, format!("the contact model must start with its base, found `{name}`"))
                                .label("not a base model")
                                .help("start with `hertz_mindlin`, then add effects: `contact hertz_mindlin + jkr`"),
                        );
                        ok = false;
                    }
                    (_, "rolling") => {
                        let arg = e
                            .args
                            .first()
                            .and_then(|a| a.value.as_ident())
                            .map(|i| i.name.as_str());
                        contact.rolling = match arg {
                            Some("constant_torque") | Some("type_a") => {
                                Some(Rolling::ConstantTorque)
                            }
                            Some("epsd") | Some("type_c") => Some(Rolling::Epsd),
                            _ => {
                                let span = e.args.first().map_or(e.span, |a| a.span);
                                self.err(
                                    Diagnostic::new(Code::ContactModel, span, "rolling resistance needs a model")
                                        .label("expected `constant_torque` or `epsd`")
                                        .help("write `rolling(constant_torque)` (EDEM type A) or `rolling(epsd)` (type C)"),
                                );
                                ok = false;
                                None
                            }
                        };
                    }
                    (_, "jkr") => contact.jkr = true,
                    (_, "hertz_mindlin") => {
                        self.err(
                            Diagnostic::new(
                                Code::ContactModel,
                                e.span,
                                "`hertz_mindlin` is a base model, not an effect",
                            )
                            .label("base used as an effect")
                            .help("give the base once, first"),
                        );
                        ok = false;
                    }
                    (_, other) => {
                        let mut d = Diagnostic::new(
                            Code::ContactModel,
                            e.name.span,
                            format!("unknown contact effect `{other}`"),
                        )
                        .label("not an effect");
                        d = d.did_you_mean(
                            other,
                            ["rolling", "jkr"],
                            "effects: rolling(constant_torque | epsd), jkr",
                        );
                        self.err(d);
                        ok = false;
                    }
                }
            }
            if ok {
                result = Some(contact);
            }
        }
        if first.is_none() {
            self.err(
                Diagnostic::new(Code::MissingItem, Span::new(0, 0), "the spec has no `contact` model")
                    .label("expected a contact model")
                    .help("add `contact hertz_mindlin` (with `+ rolling(constant_torque)`, `+ jkr` as needed)"),
            );
        }
        result
    }

    pub(super) fn interactions(
        &mut self,
        file: &ast::File,
        particles: &IndexMap<String, ParticleType>,
        tests: &IndexMap<String, Test>,
        contact: &Option<Contact>,
    ) -> Vec<Interaction> {
        let keys = InteractionKey::ALL.map(InteractionKey::name);
        type Vals = [Option<Val>; 4];
        let mut given: IndexMap<(String, String), (Vals, Span)> = IndexMap::new();
        let mut default: Option<(Vals, Span)> = None;
        // Where each pair was written (`a ~ b`), for the pairs that never meet.
        let mut pair_spans: Vec<((String, String), Span)> = Vec::new();
        // Which keys each block writes: a key written with a bad value is already reported,
        // so it is not reported again as missing.
        let mut written: IndexMap<Option<(String, String)>, [bool; 4]> = IndexMap::new();
        let mat_order: IndexMap<String, usize> = self
            .materials
            .keys()
            .enumerate()
            .map(|(i, k)| (k.clone(), i))
            .collect();
        let order = |m: &str| mat_order.get(m).copied().unwrap_or(usize::MAX);
        for item in &file.items {
            let Item::Interaction { pair, block, span } = item else {
                continue;
            };
            let what = match pair {
                Some((a, b)) => format!("interaction `{} ~ {}`", a.name, b.name),
                None => "interaction default".to_string(),
            };
            let props = self.props(block, &keys, &what);
            let pair_label = match pair {
                Some((a, b)) => format!("{} ~ {}", a.name, b.name),
                None => "default".to_string(),
            };
            let mut vals: Vals = [None, None, None, None];
            let wrote = keys.map(|k| props.get(k).is_some());
            for key in InteractionKey::ALL {
                let i = key as usize;
                if let Some(p) = props.get(key.name()) {
                    let (dim, bounds) = key.quantity();
                    vals[i] = self.val(
                        &p.value,
                        dim,
                        bounds,
                        &format!("{pair_label} {}", key.words()),
                        Refs::Params,
                    );
                    if let (Some(c), Some(v)) = (contact, &vals[i]) {
                        let active = *v != Val::Fixed(0.0);
                        if active && key == InteractionKey::SurfaceEnergy && !c.jkr {
                            self.err(
                                Diagnostic::new(
                                    Code::EffectNotEnabled,
                                    p.key.span,
                                    "surface energy has no effect without JKR cohesion",
                                )
                                .label("ignored by the contact model")
                                .help("add `+ jkr` to the `contact` line, or remove this line"),
                            );
                        }
                        if active && key == InteractionKey::RollingFriction && c.rolling.is_none() {
                            self.err(
                                Diagnostic::new(Code::EffectNotEnabled, p.key.span, "rolling friction has no effect without a rolling-resistance model")
                                    .label("ignored by the contact model")
                                    .help("add `+ rolling(constant_torque)` to the `contact` line, or remove this line"),
                            );
                        }
                    }
                }
            }
            let Some((a, b)) = pair else {
                if let Some((_, first)) = &default {
                    self.err(
                        Diagnostic::new_given_twice(
                            "`interaction default` is given twice",
                            *span,
                            "second default",
                            *first,
                        )
                        .help("keep one"),
                    );
                } else {
                    default = Some((vals, *span));
                    written.insert(None, wrote);
                }
                continue;
            };
            let mut ok = true;
            for id in [a, b] {
                if !self.materials.contains_key(&id.name) {
                    ok = false;
                    let v = ast::Value {
                        kind: ValueKind::Path(vec![id.clone()]),
                        span: id.span,
                    };
                    self.material_ref(&v);
                }
            }
            if !ok {
                continue;
            }
            let key = if order(&a.name) <= order(&b.name) {
                (a.name.clone(), b.name.clone())
            } else {
                (b.name.clone(), a.name.clone())
            };
            if let Some((_, first)) = given.get(&key) {
                self.err(
                    Diagnostic::new_given_twice(
                        format!("interaction `{} ~ {}` is given twice", key.0, key.1),
                        *span,
                        "second definition",
                        *first,
                    )
                    .help("`a ~ b` and `b ~ a` are the same pair: keep one"),
                );
                continue;
            }
            written.insert(Some(key.clone()), wrote);
            pair_spans.push((key.clone(), a.span.join(b.span)));
            given.insert(key, (vals, *span));
        }
        // The pairs that meet: particle–particle and particle–wall.
        let mut particle_mats: Vec<String> =
            particles.values().map(|p| p.material.clone()).collect();
        particle_mats.sort_by_key(|m| order(m));
        particle_mats.dedup();
        let mut wall_mats: Vec<String> = tests
            .values()
            .flat_map(|t| t.bodies.values().map(|b| b.material.clone()))
            .collect();
        wall_mats.sort_by_key(|m| order(m));
        wall_mats.dedup();
        let mut pairs: Vec<(String, String)> = Vec::new();
        for (i, a) in particle_mats.iter().enumerate() {
            for b in particle_mats[i..].iter().chain(wall_mats.iter()) {
                let p = if order(a) <= order(b) {
                    (a.clone(), b.clone())
                } else {
                    (b.clone(), a.clone())
                };
                if !pairs.contains(&p) {
                    pairs.push(p);
                }
            }
        }
        pairs.sort_by_key(|(a, b)| (order(a), order(b)));
        // A particle or test with errors of its own is not in `particles` or `tests`: the
        // materials it uses are unknown, so no pair is called unused then.
        let declared = |kw: fn(&Item) -> bool| file.items.iter().filter(|i| kw(i)).count();
        if declared(|i| matches!(i, Item::Particle(_))) == particles.len()
            && declared(|i| matches!(i, Item::Test(_))) == tests.len()
        {
            for ((a, b), span) in &pair_spans {
                if !pairs.contains(&(a.clone(), b.clone())) {
                    self.unused_pair(a, b, *span, &particle_mats, &wall_mats);
                }
            }
        }
        let mut out = Vec::new();
        let mut missing_pairs: Vec<(String, Span)> = Vec::new();
        let contact_span = file.items.iter().find_map(|i| match i {
            Item::Contact { span, .. } => Some(*span),
            _ => None,
        });
        for (a, b) in pairs {
            let pair_vals = given.get(&(a.clone(), b.clone()));
            let mut vals: [Option<Val>; 4] = [None, None, None, None];
            let mut from_default = false;
            for (i, v) in vals.iter_mut().enumerate() {
                *v = pair_vals.and_then(|(pv, _)| pv[i].clone());
                if v.is_none() {
                    if let Some(d) = default.as_ref().and_then(|(dv, _)| dv[i].clone()) {
                        *v = Some(d);
                        from_default = true;
                    }
                }
            }
            // Without a value anywhere, the effects a contact model may leave out are 0.
            for key in InteractionKey::ALL
                .into_iter()
                .filter(|k| k.zero_unless_given())
            {
                vals[key as usize].get_or_insert(Val::Fixed(0.0));
            }
            let missing: Vec<&str> = keys
                .iter()
                .zip(&vals)
                .filter(|(_, v)| v.is_none())
                .map(|(k, _)| *k)
                .collect();
            let pair_key = Some((a.clone(), b.clone()));
            let was_written = |k: usize| {
                [&pair_key, &None]
                    .iter()
                    .any(|w| written.get(*w).is_some_and(|ws| ws[k]))
            };
            if missing
                .iter()
                .any(|m| keys.iter().position(|k| k == m).is_some_and(was_written))
            {
                // A value was given but is invalid: that error is reported already.
                continue;
            }
            if !missing.is_empty() {
                if pair_vals.is_none() && default.is_none() {
                    let span = pair_span(&self.materials, &a, &b)
                        .or(contact_span)
                        .unwrap_or_default();
                    missing_pairs.push((format!("{a} ~ {b}"), span));
                } else if let Some((_, span)) = pair_vals.or(default.as_ref()) {
                    self.err(
                        Diagnostic::new(
                            Code::MissingProperty,
                            *span,
                            format!("interaction `{a} ~ {b}` has no {}", missing.join(" or ")),
                        )
                        .label("incomplete interaction")
                        .help(format!(
                            "add `{} ...` here or in `interaction default`",
                            missing[0]
                        )),
                    );
                }
                continue;
            }
            let [Some(restitution), Some(static_friction), Some(rolling_friction), Some(surface_energy)] =
                vals
            else {
                continue;
            };
            out.push(Interaction {
                a,
                b,
                restitution,
                static_friction,
                rolling_friction,
                surface_energy,
                from_default,
            });
        }
        if let Some((first, span)) = missing_pairs.first() {
            let names: Vec<&str> = missing_pairs.iter().map(|(n, _)| n.as_str()).collect();
            let message = if names.len() == 1 {
                format!("materials `{first}` meet but have no interaction")
            } else {
                format!(
                    "{} material pairs meet but have no interaction: {}",
                    names.len(),
                    names.join(", ")
                )
            };
            self.err(
                Diagnostic::new(Code::MissingInteraction, *span, message)
                    .label("pairs meet through this material")
                    .help(format!("add `interaction {first} {{ restitution 0.5  static_friction 0.5 }}` for each pair, or one `interaction default {{ ... }}`")),
            );
        }
        out
    }

    pub(super) fn parameters(&mut self, file: &ast::File) -> IndexMap<String, Parameter> {
        let mut out = IndexMap::new();
        for item in &file.items {
            let Item::Parameter(p) = item else { continue };
            if out.contains_key(&p.name.name) {
                continue; // duplicate, reported in `declare`
            }
            let ValueKind::Range(lo, hi) = &p.range.kind else {
                continue;
            };
            let unit_of = |v: &ast::Value| match &v.kind {
                ValueKind::Number { unit: Some(u), .. } => Some(u.clone()),
                _ => None,
            };
            // `0.1 .. 0.8 J/m2`: a unit written once applies to both ends.
            let shared = unit_of(hi).or_else(|| unit_of(lo));
            let dim = shared
                .as_ref()
                .and_then(|u| parse_unit(&u.text))
                .map_or(Dim::NONE, |(_, d)| d);
            let with_unit = |v: &ast::Value| match (&v.kind, &shared) {
                (ValueKind::Number { value, unit: None }, Some(u)) => ast::Value {
                    kind: ValueKind::Number {
                        value: *value,
                        unit: Some(u.clone()),
                    },
                    span: v.span,
                },
                _ => v.clone(),
            };
            let what = format!("range of `{}`", p.name.name);
            let (Some(low), Some(high)) = (
                self.literal(&with_unit(lo), dim, &what),
                self.literal(&with_unit(hi), dim, &what),
            ) else {
                continue;
            };
            if low >= high {
                self.err(
                    Diagnostic::new(Code::EmptyRange, p.range.span, format!("the range of `{}` is empty: low must be below high", p.name.name))
                        .label(format!("{} .. {}", super::trim_number(low), super::trim_number(high)))
                        .help("write the range as `low .. high` with low < high; to hold a parameter still, add `fixed VALUE`"),
                );
                continue;
            }
            let mut fixed = None;
            if let Some(f) = &p.fixed {
                if let Some(x) = self.literal(
                    &with_unit(f),
                    dim,
                    &format!("fixed value of `{}`", p.name.name),
                ) {
                    if x < low || x > high {
                        self.err(
                            Diagnostic::new(
                                Code::FixedOutsideRange,
                                f.span,
                                format!(
                                    "the fixed value of `{}` lies outside its range",
                                    p.name.name
                                ),
                            )
                            .label("outside the range")
                            .also(p.range.span, "range here")
                            .help(
                                "fix the parameter at a value inside its range, or widen the range",
                            ),
                        );
                    } else {
                        fixed = Some(x);
                    }
                }
            }
            let unit = shared.map(|u| u.text).unwrap_or_default();
            let label = p
                .label
                .as_ref()
                .map(|l| l.value.clone())
                .unwrap_or_else(|| p.name.name.clone());
            out.insert(
                p.name.name.clone(),
                Parameter {
                    label,
                    low,
                    high,
                    dim,
                    unit,
                    fixed,
                    used_by: Vec::new(),
                    span: p.name.span.join(p.range.span),
                },
            );
        }
        for u in &self.uses {
            if let Some(p) = out.get_mut(&u.param) {
                if !p.used_by.contains(&u.what) {
                    p.used_by.push(u.what.clone());
                }
            }
        }
        self.check_param_uses(&out);
        self.check_expr_uses(&out);
        for (name, p) in &out {
            if p.used_by.is_empty() {
                self.err(
                    Diagnostic::new(
                        Code::UnusedParameter,
                        self.params[name].name.span,
                        format!("parameter `{name}` is declared but never used"),
                    )
                    .label("never used")
                    .help(format!(
                        "use it as a value, e.g. `static_friction {name}`, or delete it"
                    )),
                );
            }
        }
        out
    }
}

impl Checker<'_> {
    /// W0506: the interaction `a ~ b` (at `span`) is never used: particles meet particles
    /// and bodies, bodies never meet each other, and here neither way makes `a` meet `b`.
    fn unused_pair(
        &mut self,
        a: &str,
        b: &str,
        span: Span,
        particle_mats: &[String],
        wall_mats: &[String],
    ) {
        let in_particles = |m: &str| particle_mats.iter().any(|p| p == m);
        let (why, help) = match (in_particles(a), in_particles(b)) {
            (false, false) => (
                if a == b {
                    format!("no particle is made of `{a}`")
                } else {
                    format!("no particle is made of `{a}` or `{b}`")
                },
                "particles meet particles and bodies, but bodies never touch each other: \
                 delete this interaction, or give a particle one of these materials"
                    .to_string(),
            ),
            (pa, _) => {
                let other = if pa { b } else { a };
                debug_assert!(!wall_mats.iter().any(|w| w == other));
                (
                    format!("no particle or body is made of `{other}`"),
                    format!(
                        "give a particle or a body `material {other}`, or delete this interaction"
                    ),
                )
            }
        };
        self.err(
            Diagnostic::new(
                Code::UnusedInteraction,
                span,
                format!("interaction `{a} ~ {b}` is never used: {why}"),
            )
            .label("these materials never meet")
            .help(help),
        );
    }
}

/// Where to report a missing pair: the later of the two materials' definitions.
/// The four coefficients of an `interaction` block, in the order its values are kept
/// (`[_; 4]` indexed by `key as usize`) and [`Interaction`]'s fields.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum InteractionKey {
    Restitution,
    StaticFriction,
    RollingFriction,
    SurfaceEnergy,
}

impl InteractionKey {
    const ALL: [InteractionKey; 4] = [
        InteractionKey::Restitution,
        InteractionKey::StaticFriction,
        InteractionKey::RollingFriction,
        InteractionKey::SurfaceEnergy,
    ];
    /// The key as the spec writes it.
    fn name(self) -> &'static str {
        match self {
            InteractionKey::Restitution => "restitution",
            InteractionKey::StaticFriction => "static_friction",
            InteractionKey::RollingFriction => "rolling_friction",
            InteractionKey::SurfaceEnergy => "surface_energy",
        }
    }
    /// The key in a diagnostic's words.
    fn words(self) -> &'static str {
        match self {
            InteractionKey::Restitution => "restitution",
            InteractionKey::StaticFriction => "static friction",
            InteractionKey::RollingFriction => "rolling friction",
            InteractionKey::SurfaceEnergy => "surface energy",
        }
    }
    /// Its dimension and the values it may take.
    fn quantity(self) -> (Dim, Bounds) {
        match self {
            InteractionKey::Restitution => (Dim::NONE, Bounds::RESTITUTION),
            InteractionKey::StaticFriction | InteractionKey::RollingFriction => {
                (Dim::NONE, Bounds::NON_NEGATIVE)
            }
            InteractionKey::SurfaceEnergy => (Dim::SURFACE_ENERGY, Bounds::NON_NEGATIVE),
        }
    }
    /// An effect the contact model may leave out: 0 when no block gives it.
    fn zero_unless_given(self) -> bool {
        matches!(
            self,
            InteractionKey::RollingFriction | InteractionKey::SurfaceEnergy
        )
    }
}

fn pair_span(materials: &IndexMap<String, Span>, a: &str, b: &str) -> Option<Span> {
    match (materials.get(a), materials.get(b)) {
        (Some(x), Some(y)) => Some(if x.start > y.start { *x } else { *y }),
        (x, y) => x.or(y).copied(),
    }
}

/// Densities of real solids and granular materials, kg/m3: from below aerogels' (a few
/// kg/m3) to above osmium's (22 590 kg/m3). Outside: most likely a unit slip.
pub const DENSITY_PLAUSIBLE: (f64, f64) = (1.0, 25_000.0);
/// Elastic moduli of real materials, Pa: from soft gels (1 kPa) to diamond (about 1.2 TPa).
/// DEM often softens particles, but by some decades, not below a kilopascal.
pub const MODULUS_PLAUSIBLE: (f64, f64) = (1e3, 1.2e12);

/// W0304: a material constant far outside what real materials have.
fn implausible(
    what: &str,
    p: &ast::Property,
    x: f64,
    (lo, hi): (f64, f64),
    unit: &str,
) -> Diagnostic {
    let effect = if p.key.name == "density" {
        if x < lo {
            "the particles weigh next to nothing: a fill by mass needs astronomically many"
        } else {
            "the particles are heavier than any solid"
        }
    } else if x < lo {
        "the particles barely push back: they sink into each other and the run fails or loses them"
    } else {
        "the time step shrinks with the square root of the modulus: the runs take far longer"
    };
    Diagnostic::new(
        Code::Implausible,
        p.value.span,
        format!(
            "{what}: {} {x:e} {unit} is outside what real materials have ({lo:e} to {hi:e} {unit})",
            p.key.name
        ),
    )
    .label("implausible value")
    .help(format!("{effect}; is the unit right?"))
}
