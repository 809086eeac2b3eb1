//! What the LIGGGHTS backend cannot express, as diagnostics: a test that runs on
//! LIGGGHTS-PUBLIC (`backend liggghts`, or `--backend liggghts`) must not silently run a
//! different model from the one the spec describes.

use super::spec::*;
use super::Checker;
use crate::diagnostics::{Code, Diagnostic};
use crate::syntax::ast::{self, Item, TestItem};
use indexmap::IndexMap;

impl Checker<'_> {
    pub(super) fn liggghts_limits(
        &mut self,
        file: &ast::File,
        tests: &IndexMap<String, Test>,
        particles: &IndexMap<String, ParticleType>,
        contact: Option<&Contact>,
    ) {
        let jkr_span = file.items.iter().find_map(|i| match i {
            Item::Contact { effects, .. } => effects
                .iter()
                .find(|e| e.name.name == "jkr")
                .map(|e| e.span),
            _ => None,
        });
        for t in file.items.iter().filter_map(|i| match i {
            Item::Test(t) => Some(t),
            _ => None,
        }) {
            let Some(test) = tests.get(&t.name.name) else {
                continue;
            };
            let Backend::Liggghts(l) = &test.backend else {
                continue;
            };
            let tname = &t.name.name;
            // Where the test chose LIGGGHTS: its `backend` item, or (from the command line)
            // the test's name.
            let (chosen, chosen_label) = t
                .items
                .iter()
                .find_map(|i| match i {
                    TestItem::Property(p) if p.key.name == "backend" => Some(p.value.span),
                    _ => None,
                })
                .map_or(
                    (
                        t.name.span,
                        format!("`{tname}` runs on LIGGGHTS (--backend)"),
                    ),
                    |s| (s, format!("`{tname}` runs on LIGGGHTS")),
                );
            let jkr = contact.is_some_and(|c| c.jkr);
            match (jkr, &l.cohesion) {
                (true, None) => self.err(
                    Diagnostic::new(
                        Code::LiggghtsNoJkr,
                        jkr_span.unwrap_or(chosen),
                        "LIGGGHTS-PUBLIC has no JKR cohesion model",
                    )
                    .label("JKR asked for here")
                    .also(chosen, chosen_label.clone())
                    .help(
                        "the nearest LIGGGHTS model is simplified JKR, a different law (force = \
                         energy density × contact area, no pull-off hysteresis); opt in with \
                         `backend liggghts(cohesion sjkr(energy_density 1e5 J/m3))` (or `sjkr2`), \
                         or run this test on the built-in engine",
                    ),
                ),
                (false, Some(_)) => self.err(
                    Diagnostic::new(
                        Code::LiggghtsUnsupported,
                        chosen,
                        "`cohesion sjkr` stands in for JKR, but the contact model has no `jkr`",
                    )
                    .label("cohesion without a cohesive contact model")
                    .help("add `+ jkr` to the contact line, or drop `cohesion` here"),
                ),
                _ => {}
            }
            // Multi-sphere particles fed by this test.
            let mut reported: Vec<&str> = Vec::new();
            for f in test.factories.values() {
                for feed in &f.feeds {
                    let name = feed.particle.as_str();
                    let Some(p) = particles.get(name) else {
                        continue;
                    };
                    if matches!(p.shape, Shape::Sphere { .. }) || reported.contains(&name) {
                        continue;
                    }
                    reported.push(name);
                    let span = self.particles.get(name).copied().unwrap_or(chosen);
                    self.err(
                        Diagnostic::new(
                            Code::LiggghtsUnsupported,
                            span,
                            format!("multi-sphere particle `{name}` cannot run on LIGGGHTS yet"),
                        )
                        .label("not a single sphere")
                        .also(chosen, chosen_label.clone())
                        .help(
                            "calib does not translate clumps and sphere-cylinders to LIGGGHTS' \
                             `fix multisphere` yet: feed spheres in this test, or run it on the \
                             built-in engine",
                        ),
                    );
                }
            }
            // `end converged(...)`: the response is calib's, measured during the run.
            if test.run.converge.is_some() {
                let span = t
                    .items
                    .iter()
                    .find_map(|i| match i {
                        TestItem::Run { block, .. } => block.get("end").map(|p| p.value.span),
                        _ => None,
                    })
                    .unwrap_or(chosen);
                self.err(
                    Diagnostic::new(
                        Code::LiggghtsUnsupported,
                        span,
                        "`end converged(...)` cannot run on LIGGGHTS",
                    )
                    .label("the response is measured by calib, during the run")
                    .also(chosen, chosen_label.clone())
                    .help(
                        "LIGGGHTS cannot compute calib's responses while it runs: end the run \
                         with `settled(...)` (translated) or a time, or run this test on the \
                         built-in engine",
                    ),
                );
            }
            // Moving bodies.
            for it in &t.items {
                let TestItem::Body { name, .. } = it else {
                    continue;
                };
                let Some(b) = test.bodies.get(&name.name) else {
                    continue;
                };
                if !b.motion.is_empty() {
                    self.err(
                        Diagnostic::new(
                            Code::LiggghtsUnsupported,
                            name.span,
                            format!("moving body `{}` cannot run on LIGGGHTS yet", name.name),
                        )
                        .label("has a motion")
                        .also(chosen, chosen_label.clone())
                        .help(
                            "calib does not translate motions to LIGGGHTS' `fix move/mesh` \
                             yet: run this test on the built-in engine",
                        ),
                    );
                }
            }
        }
    }
}
