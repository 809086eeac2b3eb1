//! A test's bodies: their shapes, rough layers, motions, and references to them.

use super::spec::*;
use super::{Bounds, Checker, Refs};
use crate::diagnostics::{Code, Diagnostic};
use crate::span::Span;
use crate::syntax::ast::{self, ValueKind};
use crate::syntax::vocabulary::{words, Place};
use crate::units::Dim;
use indexmap::IndexMap;

impl Checker<'_> {
    pub(super) fn body(
        &mut self,
        name: &ast::Ident,
        shape: &ast::Call,
        block: Option<&ast::Block>,
    ) -> Option<Body> {
        let what = format!("body `{}`", name.name);
        let len = |c: &mut Self, call: &ast::Call, key: &str, ex: &str| {
            c.arg(
                call,
                key,
                &format!("{} `{}`", call.name.name, name.name),
                ex,
            )
            .and_then(|a| {
                c.val(
                    &a.value,
                    Dim::LENGTH,
                    Bounds::POSITIVE,
                    &format!("{} {key}", call.name.name),
                    Refs::Conditions,
                )
            })
        };
        let body_shape = match shape.name.name.as_str() {
            "plane" => {
                self.args_only(shape, &[], "plane");
                Some(BodyShape::Plane)
            }
            "box" => {
                self.args_only(shape, &["size", "open_top"], "box");
                let size = self
                    .arg(shape, "size", "box", "(100, 100, 50) mm")
                    .and_then(|a| self.vector(&a.value, Dim::LENGTH, "box size", Refs::Conditions));
                let open_top = match shape.named("open_top") {
                    Some(a) => self.flag(&a.value, "open_top")?,
                    None => true,
                };
                let size_span = shape.named("size").map_or(shape.span, |a| a.value.span);
                let flat = size
                    .as_ref()
                    .is_some_and(|s| s.iter().any(|v| v.fixed().is_some_and(|x| x <= 0.0)));
                if flat {
                    self.err(
                        Diagnostic::new(
                            Code::OutOfBounds,
                            size_span,
                            "a box's size must be > 0 in every coordinate",
                        )
                        .label("zero or negative size")
                        .help(
                            "give the box's width, depth and height, e.g. `size (100, 100, 50) mm`",
                        ),
                    );
                    return None;
                }
                size.map(|size| BodyShape::Box { size, open_top })
            }
            "cylinder" => {
                self.args_only(shape, &["diameter", "height", "capped"], "cylinder");
                let d = len(self, shape, "diameter", "66 mm");
                let h = len(self, shape, "height", "28 mm");
                let capped = match shape.named("capped") {
                    None => Some(Caps::Bottom),
                    Some(a) => match a.value.as_ident().map(|i| i.name.as_str()) {
                        Some("none") => Some(Caps::None),
                        Some("bottom") => Some(Caps::Bottom),
                        Some("top") => Some(Caps::Top),
                        Some("both") => Some(Caps::Both),
                        _ => {
                            self.err(
                                Diagnostic::new(
                                    Code::WrongValue,
                                    a.value.span,
                                    "`capped` takes none, bottom, top or both",
                                )
                                .label("not a cap choice")
                                .help("write `capped bottom` for a container"),
                            );
                            None
                        }
                    },
                };
                match (d, h, capped) {
                    (Some(diameter), Some(height), Some(capped)) => Some(BodyShape::Cylinder {
                        diameter,
                        height,
                        capped,
                    }),
                    _ => None,
                }
            }
            "cone" => {
                self.args_only(shape, &["top", "bottom", "height"], "cone");
                let top = len(self, shape, "top", "144 mm");
                let bottom = len(self, shape, "bottom", "16.5 mm");
                let height = len(self, shape, "height", "150 mm");
                match (top, bottom, height) {
                    (Some(top), Some(bottom), Some(height)) => Some(BodyShape::Cone {
                        top,
                        bottom,
                        height,
                    }),
                    _ => None,
                }
            }
            "mesh" => {
                self.args_allowed(shape, &["scale"], "mesh", 1);
                let path = match shape.positional().next().map(|a| &a.value) {
                    Some(ast::Value {
                        kind: ValueKind::Str(s),
                        span,
                    }) => {
                        if !self.files.exists(s) {
                            self.err(
                                Diagnostic::new(
                                    Code::FileNotFound,
                                    *span,
                                    format!("mesh file `{s}` does not exist"),
                                )
                                .label("no such file")
                                .help("paths are relative to the folder of the spec"),
                            );
                        }
                        Some(s.clone())
                    }
                    _ => {
                        self.err(
                            Diagnostic::new(
                                Code::MissingProperty,
                                shape.span,
                                "a mesh needs its STL file",
                            )
                            .label("no file")
                            .help("write `mesh(\"parts/funnel.stl\", scale 1 mm)`"),
                        );
                        None
                    }
                };
                let scale = match shape.named("scale") {
                    Some(a) => self.bounded(&a.value, Dim::LENGTH, Bounds::POSITIVE, "mesh scale"),
                    None => Some(1.0),
                };
                match (path, scale) {
                    (Some(path), Some(scale)) => Some(BodyShape::Mesh { path, scale }),
                    _ => None,
                }
            }
            other => {
                let mut d = Diagnostic::new(
                    Code::UnknownName,
                    shape.name.span,
                    format!("unknown body shape `{other}`"),
                )
                .label("not a body shape");
                let shapes: Vec<&str> = words(Place::BodyShape).collect();
                d = d.did_you_mean(
                    other,
                    shapes.iter().copied(),
                    format!("body shapes: {}", shapes.join(", ")),
                );
                self.err(d);
                None
            }
        };
        let empty = ast::Block {
            props: Vec::new(),
            span: name.span,
        };
        let props = self.props(
            block.unwrap_or(&empty),
            &["material", "at", "motion*", "rough"],
            &what,
        );
        let material = match props.get("material") {
            Some(p) => self.material_ref(&p.value),
            None => {
                self.err(
                    Diagnostic::new(
                        Code::MissingProperty,
                        name.span,
                        format!("{what} has no material"),
                    )
                    .label("material missing")
                    .help("add `{ material steel }` after the shape"),
                );
                None
            }
        };
        let position = match props.get("at") {
            Some(p) => self.vector(&p.value, Dim::LENGTH, "position", Refs::Conditions),
            None => Some([Val::Fixed(0.0), Val::Fixed(0.0), Val::Fixed(0.0)]),
        };
        let mut motion = Vec::new();
        for p in props.all("motion") {
            if let Some(m) = self.motion(&p.value) {
                motion.push(m);
            }
        }
        let rough = match (props.get("rough"), &body_shape) {
            (Some(p), Some(shape)) => Some(self.rough(&p.value, shape)?),
            _ => None,
        };
        Some(Body {
            shape: body_shape?,
            material: material?,
            position: position?,
            motion,
            rough,
        })
    }

    /// `rough spheres(radius R, coverage C, seed S, face top|bottom)`: a layer of fixed
    /// spheres on a flat face of `shape` (a cylinder's cap, a box's floor or closed lid).
    fn rough(&mut self, v: &ast::Value, shape: &BodyShape) -> Option<Rough> {
        let example = "write `rough spheres(radius 1 mm, coverage 50 %, seed 1)`";
        let call = match &v.kind {
            ValueKind::Call(c) if c.name.name == "spheres" => c,
            _ => {
                self.err(
                    Diagnostic::new(
                        Code::WrongValue,
                        v.span,
                        "a rough surface is `spheres(...)`",
                    )
                    .label("not a layer of spheres")
                    .help(example),
                );
                return None;
            }
        };
        self.args_only(call, &["radius", "coverage", "seed", "face"], "spheres");
        let radius = self.arg(call, "radius", "spheres", "1 mm").and_then(|a| {
            self.bounded(
                &a.value,
                Dim::LENGTH,
                Bounds::POSITIVE,
                "fixed sphere radius",
            )
        });
        let coverage = self
            .arg(call, "coverage", "spheres", "50 %")
            .and_then(|a| self.bounded(&a.value, Dim::NONE, Bounds::COVERAGE, "coverage"));
        let seed = match call.named("seed") {
            Some(a) => self.count(&a.value, 0, "seed").map(u64::from),
            None => Some(0),
        };
        // The faces the shape has: (top, bottom).
        let (top, bottom) = match shape {
            BodyShape::Cylinder { capped, .. } => (
                matches!(capped, Caps::Top | Caps::Both),
                matches!(capped, Caps::Bottom | Caps::Both),
            ),
            BodyShape::Box { open_top, .. } => (!open_top, true),
            _ => (false, false),
        };
        if !(top || bottom) {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    "only a cylinder's cap or a box's floor or lid can be rough",
                )
                .label("no flat face here")
                .help("put the rough layer on a `cylinder(...)` or `box(...)` with a cap"),
            );
            return None;
        }
        let face = match call.named("face") {
            None if bottom => Some(Face::Bottom),
            None => Some(Face::Top),
            Some(a) => match a.value.as_ident().map(|i| i.name.as_str()) {
                Some("top") if top => Some(Face::Top),
                Some("bottom") if bottom => Some(Face::Bottom),
                Some(f @ ("top" | "bottom")) => {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            a.value.span,
                            format!("the body has no {f} face"),
                        )
                        .label("no such face")
                        .help(if top {
                            "write `face top`, or give the cylinder `capped both`"
                        } else {
                            "write `face bottom`, or close the top (`capped both`, `open_top no`)"
                        }),
                    );
                    None
                }
                _ => {
                    self.err(
                        Diagnostic::new(
                            Code::WrongValue,
                            a.value.span,
                            "`face` takes top or bottom",
                        )
                        .label("not a face")
                        .help("write `face top`"),
                    );
                    None
                }
            },
        };
        Some(Rough {
            radius: radius?,
            coverage: coverage?,
            seed: seed?,
            face: face?,
        })
    }

    fn flag(&mut self, v: &ast::Value, what: &str) -> Option<bool> {
        match v.as_ident().map(|i| i.name.as_str()) {
            Some("yes") | Some("true") => Some(true),
            Some("no") | Some("false") => Some(false),
            _ => {
                self.err(
                    Diagnostic::new(
                        Code::WrongValue,
                        v.span,
                        format!("`{what}` takes yes or no"),
                    )
                    .label("not yes/no")
                    .help(format!("write `{what} yes`")),
                );
                None
            }
        }
    }

    fn motion(&mut self, v: &ast::Value) -> Option<Motion> {
        let ValueKind::Call(call) = &v.kind else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    "a motion is `translate(...)` or `rotate(...)`",
                )
                .label("not a motion")
                .help("write `motion translate(velocity (0, 0, 5) mm/s)`"),
            );
            return None;
        };
        let stop = |c: &mut Self| match call.named("stop") {
            Some(a) => c
                .bounded(&a.value, Dim::TIME, Bounds::NON_NEGATIVE, "motion stop")
                .map(Some),
            None => Some(None),
        };
        let time = |c: &mut Self, key: &str, default: f64| match call.named(key) {
            Some(a) => c.bounded(
                &a.value,
                Dim::TIME,
                Bounds::NON_NEGATIVE,
                &format!("motion {key}"),
            ),
            None => Some(default),
        };
        match call.name.name.as_str() {
            "translate" => {
                self.args_only(call, &["velocity", "start", "stop"], "translate");
                let velocity = self
                    .arg(call, "velocity", "translate", "(0, 0, 5) mm/s")
                    .and_then(|a| self.fixed_vector(&a.value, Dim::VELOCITY, "velocity"));
                let (start, stop) = (time(self, "start", 0.0), stop(self));
                let (start, stop) = self.motion_window(call, start, stop);
                Some(Motion::Translate {
                    velocity: velocity?,
                    start: start?,
                    stop: stop?,
                })
            }
            "rotate" => {
                self.args_only(call, &["axis", "speed", "pivot", "start", "stop"], "rotate");
                let axis = self
                    .arg(call, "axis", "rotate", "(1, 0, 0)")
                    .and_then(|a| self.fixed_vector(&a.value, Dim::NONE, "rotation axis"));
                let speed = self.arg(call, "speed", "rotate", "30 rpm").and_then(|a| {
                    self.bounded(
                        &a.value,
                        Dim::ANGULAR_VELOCITY,
                        Bounds::ANY,
                        "rotation speed",
                    )
                });
                let pivot = match call.named("pivot") {
                    Some(a) => self.fixed_vector(&a.value, Dim::LENGTH, "pivot"),
                    None => Some([0.0; 3]),
                };
                let (start, stop) = (time(self, "start", 0.0), stop(self));
                let (start, stop) = self.motion_window(call, start, stop);
                let axis = axis?;
                let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
                if n == 0.0 {
                    self.err(
                        Diagnostic::new(
                            Code::OutOfBounds,
                            call.span,
                            "the rotation axis is the zero vector",
                        )
                        .label("no direction")
                        .help("give a direction such as `(1, 0, 0)`"),
                    );
                    return None;
                }
                Some(Motion::Rotate {
                    axis: axis.map(|x| x / n),
                    speed: speed?,
                    pivot: pivot?,
                    start: start?,
                    stop: stop?,
                })
            }
            other => {
                self.err(
                    Diagnostic::new(
                        Code::UnknownName,
                        call.name.span,
                        format!("unknown motion `{other}`"),
                    )
                    .label("not a motion")
                    .help("motions: translate(velocity ...), rotate(axis ..., speed ...)"),
                );
                None
            }
        }
    }

    /// A motion's `start` must come before its `stop`.
    fn motion_window(
        &mut self,
        call: &ast::Call,
        start: Option<f64>,
        stop: Option<Option<f64>>,
    ) -> (Option<f64>, Option<Option<f64>>) {
        if let (Some(a), Some(Some(b))) = (start, stop) {
            if a >= b {
                let span = call.named("stop").map_or(call.span, |x| x.span);
                self.err(
                    Diagnostic::new(
                        Code::EmptyRange,
                        span,
                        "the motion stops before it starts",
                    )
                    .label("`stop` not after `start`")
                    .help("give a `stop` time later than `start`, or leave `stop` out to move until the end"),
                );
                return (None, None);
            }
        }
        (start, stop)
    }

    pub(super) fn body_ref(
        &mut self,
        v: &ast::Value,
        bodies: &IndexMap<String, Body>,
        spans: &IndexMap<String, Span>,
    ) -> Option<String> {
        let Some(id) = v.as_ident() else {
            self.err(
                Diagnostic::new(
                    Code::WrongValue,
                    v.span,
                    format!("expected a body name, found {}", v.describe()),
                )
                .label("not a name")
                .help("name a body of this test"),
            );
            return None;
        };
        if spans.contains_key(&id.name) {
            return bodies.contains_key(&id.name).then(|| id.name.clone());
        }
        let names: Vec<&str> = spans.keys().map(String::as_str).collect();
        self.unknown(
            Code::UnknownName,
            "body",
            id,
            &names,
            "define it in the test: `body NAME cylinder(...) { material steel }`",
        );
        None
    }
}
