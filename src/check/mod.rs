//! Syntax tree → typed [`Spec`]: names resolved, units converted to SI once, physical
//! bounds and design feasibility checked. Every problem becomes a diagnostic; the pass
//! carries on and returns a spec only when there are no errors.

mod body;
mod design;
mod items;
mod liggghts;
mod measure;
pub mod preflight;
mod sizes;
pub mod spec;
mod test_block;
mod values;

pub use spec::*;

use crate::diagnostics::{did_you_mean, Code, Diagnostic, Diagnostics};
use crate::span::Span;
use crate::syntax::{self, ast};
use crate::units::Dim;
use indexmap::IndexMap;

/// What the checker may ask of the world: the CLI answers from the file system, relative to
/// the spec's folder; the language server and tests may answer from memory.
pub trait Files {
    fn exists(&self, path: &str) -> bool;
    fn read(&self, path: &str) -> Option<String>;
}

/// No files at all: every reference to a file is reported missing.
pub struct NoFiles;

impl Files for NoFiles {
    fn exists(&self, _: &str) -> bool {
        false
    }
    fn read(&self, _: &str) -> Option<String> {
        None
    }
}

/// Files held in memory (tests, the language server's open documents).
#[derive(Default)]
pub struct MemoryFiles(pub IndexMap<String, String>);

impl Files for MemoryFiles {
    fn exists(&self, path: &str) -> bool {
        self.0.contains_key(path)
    }
    fn read(&self, path: &str) -> Option<String> {
        self.0.get(path).cloned()
    }
}

/// Parse and check one spec. The spec is `Some` only when there are no errors.
pub fn check(source: &str, files: &dyn Files) -> (Option<Spec>, Diagnostics) {
    check_with(source, files, &Options::default())
}

/// How to check: choices the command line makes over the spec.
#[derive(Clone, Debug, Default)]
pub struct Options {
    /// Run the tests on the built-in engine on this backend instead (`--backend liggghts`);
    /// its limits are checked as if the spec had said so.
    pub backend_override: Option<Backend>,
}

/// [`check`] with options.
pub fn check_with(source: &str, files: &dyn Files, opts: &Options) -> (Option<Spec>, Diagnostics) {
    let (file, mut diags) = syntax::parse(source);
    let mut c = Checker::new(&file, files);
    c.backend_override = opts.backend_override.clone();
    c.after_syntax_error = diags.has_errors();
    c.unknown_units = diags
        .iter()
        .filter(|d| d.code == Code::UnknownUnit)
        .map(|d| d.span().start)
        .collect();
    let spec = c.run(&file);
    diags.extend(c.diags);
    let spec = if diags.has_errors() { None } else { spec };
    (spec, diags)
}

/// Where a value may refer to names.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Refs {
    /// Literals only.
    None,
    /// Literals or parameters.
    Params,
    /// Literals or the current test's conditions.
    Conditions,
}

/// An interval of physically admissible values, in SI.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Bounds {
    lo: f64,
    lo_open: bool,
    hi: f64,
    hi_open: bool,
}

impl Bounds {
    pub const ANY: Bounds = Bounds {
        lo: f64::NEG_INFINITY,
        lo_open: true,
        hi: f64::INFINITY,
        hi_open: true,
    };
    pub const POSITIVE: Bounds = Bounds {
        lo: 0.0,
        lo_open: true,
        hi: f64::INFINITY,
        hi_open: true,
    };
    pub const NON_NEGATIVE: Bounds = Bounds {
        lo: 0.0,
        lo_open: false,
        hi: f64::INFINITY,
        hi_open: true,
    };
    pub const RESTITUTION: Bounds = Bounds {
        lo: 0.0,
        lo_open: true,
        hi: 1.0,
        hi_open: false,
    };
    pub const POISSON: Bounds = Bounds {
        lo: -1.0,
        lo_open: true,
        hi: 0.5,
        hi_open: true,
    };
    pub const FRACTION: Bounds = Bounds {
        lo: 0.0,
        lo_open: true,
        hi: 1.0,
        hi_open: false,
    };
    /// A rough layer's coverage: (0, 0.5], below the jamming limit of random discs.
    pub const COVERAGE: Bounds = Bounds {
        lo: 0.0,
        lo_open: true,
        hi: 0.5,
        hi_open: false,
    };
    pub const AT_LEAST_ONE: Bounds = Bounds {
        lo: 1.0,
        lo_open: false,
        hi: f64::INFINITY,
        hi_open: true,
    };

    pub fn contains(&self, v: f64) -> bool {
        let lo_ok = if self.lo_open {
            v > self.lo
        } else {
            v >= self.lo
        };
        let hi_ok = if self.hi_open {
            v < self.hi
        } else {
            v <= self.hi
        };
        v.is_finite() && lo_ok && hi_ok
    }
    /// "in (0, 1]", "> 0", "≥ 0"
    pub fn describe(&self, scale: f64) -> String {
        let f = |v: f64| trim_number(v / scale);
        match (self.lo.is_finite(), self.hi.is_finite()) {
            (true, true) => format!(
                "in {}{}, {}{}",
                if self.lo_open { "(" } else { "[" },
                f(self.lo),
                f(self.hi),
                if self.hi_open { ")" } else { "]" }
            ),
            (true, false) => format!("{} {}", if self.lo_open { ">" } else { "≥" }, f(self.lo)),
            (false, true) => format!("{} {}", if self.hi_open { "<" } else { "≤" }, f(self.hi)),
            (false, false) => "finite".to_string(),
        }
    }
}

pub(crate) fn trim_number(v: f64) -> String {
    let s = format!("{v}");
    if s.len() > 12 {
        format!("{v:.6e}")
    } else {
        s
    }
}

/// A use of a parameter, checked once all parameters are known.
struct ParamUse {
    param: String,
    dim: Dim,
    bounds: Bounds,
    what: String,
    span: Span,
}

pub(crate) struct Checker<'a> {
    pub(crate) diags: Diagnostics,
    files: &'a dyn Files,
    /// Declared parameters by name: (span of name, dim of range once lowered).
    params: IndexMap<String, ast::Parameter>,
    materials: IndexMap<String, Span>,
    particles: IndexMap<String, Span>,
    broken: Vec<(String, String)>,
    uses: Vec<ParamUse>,
    /// Arithmetic values that refer to parameters, checked once they are lowered.
    expr_uses: Vec<values::ExprUse>,
    /// The current test's zipped condition groups (`conditions zip(a, b)`).
    zips: Vec<Vec<String>>,
    /// The current test's conditions while checking a test.
    conditions: IndexMap<String, spec::Condition>,
    condition_spans: IndexMap<String, Span>,
    /// Part of the file was lost to a syntax error: diagnostics about what is missing
    /// (items, pairs, uses) would only be echoes of it, so they are not reported.
    pub(crate) after_syntax_error: bool,
    /// Where the parser found an unknown unit (`24.5°`): the number before it, read
    /// without a unit, is not also reported as missing one.
    unknown_units: Vec<usize>,
    /// `--backend`: replaces the built-in backend of every test.
    backend_override: Option<Backend>,
}

impl<'a> Checker<'a> {
    fn new(file: &ast::File, files: &'a dyn Files) -> Self {
        Checker {
            diags: Diagnostics::new(),
            files,
            params: IndexMap::new(),
            materials: IndexMap::new(),
            particles: IndexMap::new(),
            broken: file.broken.clone(),
            uses: Vec::new(),
            expr_uses: Vec::new(),
            zips: Vec::new(),
            conditions: IndexMap::new(),
            condition_spans: IndexMap::new(),
            after_syntax_error: false,
            unknown_units: Vec::new(),
            backend_override: None,
        }
    }

    pub(crate) fn err(&mut self, d: Diagnostic) {
        let echo = matches!(
            d.code,
            Code::MissingItem
                | Code::MissingInteraction
                | Code::UnusedParameter
                | Code::UnusedInteraction
        );
        if self.after_syntax_error && echo {
            return;
        }
        if d.code == Code::MissingUnit && self.unknown_units.contains(&d.span().end) {
            return;
        }
        self.diags.push(d);
    }

    /// Was a `kw name` item lost to a syntax error? Then its uses are not reported.
    fn is_broken(&self, kw: &str, name: &str) -> bool {
        self.broken.iter().any(|(k, n)| k == kw && n == name)
    }

    /// Report an unknown name of kind `what` (`material`, `particle`, ...), with a
    /// did-you-mean among `candidates`.
    pub(crate) fn unknown(
        &mut self,
        code: Code,
        what: &str,
        id: &ast::Ident,
        candidates: &[&str],
        hint: &str,
    ) {
        if self.is_broken(what, &id.name) {
            return;
        }
        let mut d = Diagnostic::new(code, id.span, format!("unknown {what} `{}`", id.name))
            .label(format!("no {what} of this name"));
        d = match did_you_mean(&id.name, candidates.iter().copied()) {
            Some(s) => d.help(format!("did you mean `{s}`?")),
            None if candidates.is_empty() => d.help(hint.to_string()),
            None => d.help(format!("{what}s defined here: {}", candidates.join(", "))),
        };
        self.err(d);
    }

    fn run(&mut self, file: &ast::File) -> Option<Spec> {
        self.declare(file);
        let study = self.study(file);
        let fidelities = self.fidelities(file);
        if !fidelities.contains_key(&study.fidelity) {
            // reported in `study`
        }
        let materials = self.materials(file);
        let particles = self.particles(file);
        let contact = self.contact(file);
        let tests = self.tests(file);
        let interactions = self.interactions(file, &particles, &tests, &contact);
        let parameters = self.parameters(file);
        let measurements = self.measurements(file, &tests);
        let design = self.design(file, &parameters, &measurements, &tests);
        self.liggghts_limits(file, &tests, &particles, contact.as_ref());
        if !self
            .diags
            .iter()
            .any(|d| d.code.severity() == crate::diagnostics::Severity::Error)
        {
            self.preflight(
                file,
                &materials,
                &particles,
                (&study.fidelity, &fidelities),
                (&parameters, &interactions, contact.as_ref()),
                &tests,
            );
        }
        let fid_name = study.fidelity.clone();
        if !fidelities.contains_key(&fid_name) {
            return None;
        }
        Some(Spec {
            study,
            fidelities,
            materials,
            particles,
            contact: contact?,
            interactions,
            parameters,
            tests,
            measurements,
            design,
            mesh_digests: IndexMap::new(),
        })
    }

    /// First pass: the names every later pass may refer to, and duplicates.
    fn declare(&mut self, file: &ast::File) {
        let mut seen: IndexMap<(&str, String), Span> = IndexMap::new();
        for item in &file.items {
            let (kind, id) = match item {
                ast::Item::Fidelity(n) => ("fidelity", &n.name),
                ast::Item::Material(n) => ("material", &n.name),
                ast::Item::Particle(n) => ("particle", &n.name),
                ast::Item::Parameter(p) => ("parameter", &p.name),
                ast::Item::Test(t) => ("test", &t.name),
                _ => continue,
            };
            if let Some(first) = seen.get(&(kind, id.name.clone())) {
                let d = Diagnostic::new_defined_twice(
                    &format!("{kind} `{}`", id.name),
                    id.span,
                    *first,
                )
                .help(format!("rename one of them or delete the second `{kind}`"));
                self.err(d);
                continue;
            }
            seen.insert((kind, id.name.clone()), id.span);
            match item {
                ast::Item::Material(n) => {
                    self.materials.insert(n.name.name.clone(), n.name.span);
                }
                ast::Item::Particle(n) => {
                    self.particles.insert(n.name.name.clone(), n.name.span);
                }
                ast::Item::Parameter(p) => {
                    self.params.insert(p.name.name.clone(), p.clone());
                }
                _ => {}
            }
        }
    }

    pub(crate) fn material_ref(&mut self, v: &ast::Value) -> Option<String> {
        let Some(id) = v.as_ident() else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    format!("expected a material name, found {}", v.describe()),
                )
                .label("not a name"),
            );
            return None;
        };
        if self.materials.contains_key(&id.name) {
            return Some(id.name.clone());
        }
        if self.particles.contains_key(&id.name) {
            let d = Diagnostic::new(
                Code::WrongKindOfName,
                id.span,
                format!("`{}` is a particle, not a material", id.name),
            )
            .label("a particle")
            .help("name the particle's material here");
            self.err(d);
            return None;
        }
        let names: Vec<String> = self.materials.keys().cloned().collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        self.unknown(
            Code::UnknownName,
            "material",
            id,
            &names,
            "define it with `material NAME { density ... }`",
        );
        None
    }
}

/// Properties of one block, keyed by name; unknown and repeated keys already reported.
pub(crate) struct Props<'b> {
    map: IndexMap<&'b str, Vec<&'b ast::Property>>,
    span: Span,
    /// Allowed keys that an unknown key was reported as a likely typo of.
    misspelt: Vec<&'static str>,
}

impl<'b> Props<'b> {
    pub fn get(&self, key: &str) -> Option<&'b ast::Property> {
        self.map.get(key).and_then(|v| v.first().copied())
    }
    pub fn all(&self, key: &str) -> &[&'b ast::Property] {
        self.map.get(key).map_or(&[], |v| v.as_slice())
    }
    pub fn span(&self) -> Span {
        self.span
    }
    /// Was `key` written, misspelt (an unknown key was reported with "did you mean `key`")?
    pub fn misspelt(&self, key: &str) -> bool {
        self.misspelt.contains(&key)
    }
}

impl Checker<'_> {
    /// Sort a block's properties. `allowed` keys ending in `*` may repeat.
    pub(crate) fn props<'b>(
        &mut self,
        block: &'b ast::Block,
        allowed: &[&'static str],
        what: &str,
    ) -> Props<'b> {
        let mut map: IndexMap<&'b str, Vec<&'b ast::Property>> = IndexMap::new();
        let mut misspelt = Vec::new();
        let names: Vec<&'static str> = allowed.iter().map(|k| k.trim_end_matches('*')).collect();
        for p in &block.props {
            let key = p.key.name.as_str();
            let Some(i) = names.iter().position(|n| *n == key) else {
                let mut d = Diagnostic::new(
                    Code::UnknownProperty,
                    p.key.span,
                    format!("unknown property `{key}` in {what}"),
                )
                .label("not a property here");
                d = match did_you_mean(key, names.iter().copied()) {
                    Some(s) => {
                        misspelt.push(s);
                        d.help(format!("did you mean `{s}`?"))
                    }
                    None => d.help(format!("{what} takes: {}", names.join(", "))),
                };
                self.err(d);
                continue;
            };
            let entry = map.entry(names[i]).or_default();
            if !entry.is_empty() && !allowed[i].ends_with('*') {
                let d = Diagnostic::new(
                    Code::Duplicate,
                    p.key.span,
                    format!("`{key}` is given twice in {what}"),
                )
                .label("second value")
                .also(entry[0].key.span, "first given here")
                .help("keep one of them");
                self.err(d);
                continue;
            }
            entry.push(p);
        }
        Props {
            map,
            misspelt,
            span: Span::new(block.span.start, (block.span.start + 1).min(block.span.end)),
        }
    }

    /// A required property; reports E0104 at the block when absent.
    pub(crate) fn required<'b>(
        &mut self,
        props: &Props<'b>,
        key: &str,
        what: &str,
        example: &str,
    ) -> Option<&'b ast::Property> {
        let p = props.get(key);
        // A misspelt key is reported as unknown, with the right name: not twice.
        if p.is_none() && !props.misspelt(key) {
            let d = Diagnostic::new(
                Code::MissingProperty,
                props.span(),
                format!("{what} has no `{key}`"),
            )
            .label(format!("`{key}` missing in this block"))
            .help(format!("add `{key} {example}`"));
            self.err(d);
        }
        p
    }
}
