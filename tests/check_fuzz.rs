//! Property tests of the checker on hostile input: random text, the two good specs mutated
//! (deletions, grammar tokens inserted, numbers swapped for extreme values) and cut short
//! at every character boundary. For every input:
//! - `check` does not panic;
//! - every label's span lies within the text, on char boundaries;
//! - the JSON, short and terminal renderings succeed;
//! - a spec is returned iff there are no errors;
//! - no number in a returned spec is NaN or infinite.

mod seeded;
use calib::check::{check, NoFiles, Spec};
use calib::diagnostics::{render, Severity};
use proptest::prelude::*;
use proptest::sample::Index;
use serde::ser::{self, Serialize};

const QUICKSTART: &str = include_str!("../specs/quickstart.calib");
const SUGARCANE: &str = include_str!("../specs/sugarcane_stl.calib");
/// A spec written with arithmetic, derived and zipped conditions.
const EXPRESSIONS: &str = include_str!("../examples/hidden_effect/user.calib");

/// Grammar tokens, units, keywords, names and odd characters to insert.
const TOKENS: &[&str] = &[
    "{",
    "}",
    "..",
    "±",
    "+-",
    "(",
    ")",
    ",",
    "[",
    "]",
    "=",
    "~",
    "+",
    "*",
    "-",
    "min(",
    "sqrt(",
    "zip(",
    "conditions",
    ".",
    "\"",
    "#",
    "\n",
    "/",
    "^",
    "0",
    "-0",
    "-1",
    "2.5",
    "1e400",
    "-1e308",
    "mm",
    "kg/m3",
    "kg/m^3",
    "%",
    "deg",
    "rpm",
    "J/m2",
    "m/s2",
    "g/s",
    "GPa",
    "study",
    "fidelity",
    "material",
    "particle",
    "contact",
    "interaction",
    "parameter",
    "test",
    "measure",
    "design",
    "default",
    "body",
    "factory",
    "run",
    "response",
    "condition",
    "fixed",
    "in",
    "at",
    "from",
    "n",
    "x1",
    "steel",
    "glass",
    "funnel",
    "cup",
    "sphere",
    "cylinder",
    "cone",
    "mesh",
    "box",
    "settled",
    "converged",
    "sink",
    "repose_angle",
    "plackett_burman",
    "box_behnken",
    "target",
    "é",
    "𝜇",
    "\t",
];

/// Extreme and degenerate numbers to put where the specs have numbers.
const NUMBERS: &[&str] = &[
    "-1e308",
    "1e308",
    "1e400",
    "-1e400",
    "1e-400",
    "0",
    "-0",
    "0.0",
    "-1",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e",
    "1.",
    ".5",
    "99999999999999999999999",
    "4294967296",
    "18446744073709551616",
    "0.000000000000001",
];

// ---- a serializer that visits every float of a spec

#[derive(Default)]
struct Floats {
    bad: Vec<String>,
    path: Vec<String>,
}

#[derive(Debug)]
struct SerError(String);
impl std::fmt::Display for SerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for SerError {}
impl ser::Error for SerError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        SerError(msg.to_string())
    }
}

type R = Result<(), SerError>;

impl Floats {
    fn float(&mut self, v: f64) -> R {
        if !v.is_finite() {
            self.bad.push(format!("{} = {v}", self.path.join(".")));
        }
        Ok(())
    }
    fn field<T: ?Sized + Serialize>(&mut self, key: &str, value: &T) -> R {
        self.path.push(key.to_string());
        let r = value.serialize(&mut *self);
        self.path.pop();
        r
    }
}

/// Serializer methods for values that hold no float.
macro_rules! ignore {
    ($($m:ident: $t:ty;)*) => {$(
        fn $m(self, _: $t) -> R {
            Ok(())
        }
    )*};
}

impl ser::Serializer for &mut Floats {
    type Ok = ();
    type Error = SerError;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = Self;
    type SerializeMap = Self;
    type SerializeStruct = Self;
    type SerializeStructVariant = Self;
    ignore! {serialize_bool: bool; serialize_i8: i8; serialize_i16: i16; serialize_i32: i32; serialize_i64: i64; serialize_u8: u8; serialize_u16: u16; serialize_u32: u32; serialize_u64: u64; serialize_char: char; serialize_str: &str; serialize_bytes: &[u8]; serialize_unit_struct: &'static str; }
    fn serialize_f32(self, v: f32) -> R {
        self.float(f64::from(v))
    }
    fn serialize_f64(self, v: f64) -> R {
        self.float(v)
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> R {
        Ok(())
    }
    fn serialize_none(self) -> R {
        Ok(())
    }
    fn serialize_some<T: ?Sized + Serialize>(self, v: &T) -> R {
        v.serialize(self)
    }
    fn serialize_unit(self) -> R {
        Ok(())
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(self, _: &'static str, v: &T) -> R {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        v: &T,
    ) -> R {
        self.field(variant, v)
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self, SerError> {
        Ok(self)
    }
    fn serialize_tuple(self, _: usize) -> Result<Self, SerError> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, SerError> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, SerError> {
        Ok(self)
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self, SerError> {
        Ok(self)
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, SerError> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, SerError> {
        Ok(self)
    }
}

/// The compound serializers: every element or field is walked under a path segment.
macro_rules! compound {
    ($($tr:ident :: $method:ident ( $($key:ident)? ) => $seg:expr;)*) => {$(
        impl ser::$tr for &mut Floats {
            type Ok = ();
            type Error = SerError;
            fn $method<T: ?Sized + Serialize>(&mut self, $($key: &'static str,)? v: &T) -> R {
                self.field($seg, v)
            }
            fn end(self) -> R {
                Ok(())
            }
        }
    )*};
}

compound! {
    SerializeSeq::serialize_element() => "[]";
    SerializeTuple::serialize_element() => "()";
    SerializeTupleStruct::serialize_field() => "()";
    SerializeTupleVariant::serialize_field() => "()";
    SerializeStruct::serialize_field(key) => key;
    SerializeStructVariant::serialize_field(key) => key;
}

impl ser::SerializeMap for &mut Floats {
    type Ok = ();
    type Error = SerError;
    fn serialize_key<T: ?Sized + Serialize>(&mut self, _: &T) -> R {
        Ok(())
    }
    fn serialize_value<T: ?Sized + Serialize>(&mut self, v: &T) -> R {
        self.field("{}", v)
    }
    fn end(self) -> R {
        Ok(())
    }
}

/// The paths of every NaN or infinite number in a spec.
fn non_finite(spec: &Spec) -> Vec<String> {
    let mut f = Floats::default();
    spec.serialize(&mut f)
        .expect("the float walk does not fail");
    f.bad
}

// ---- the invariants

fn invariants(src: &str) -> Result<(), TestCaseError> {
    let (spec, diags) = check(src, &NoFiles);
    let has_errors = diags.has_errors();
    let diags = diags.into_sorted();
    for d in &diags {
        prop_assert!(!d.labels.is_empty(), "{:?} has no label", d.code);
        prop_assert!(!d.message.is_empty());
        prop_assert!(
            !d.message.contains(['\n', '\r']),
            "{:?} message spans lines: {:?}",
            d.code,
            d.message
        );
        prop_assert_eq!(d.severity, d.code.severity());
        for l in &d.labels {
            let s = l.span;
            prop_assert!(
                s.start <= s.end && s.end <= src.len(),
                "{:?} span {:?} outside the text of {} bytes",
                d.code,
                s,
                src.len()
            );
            prop_assert!(
                src.is_char_boundary(s.start) && src.is_char_boundary(s.end),
                "{:?} span {:?} not on char boundaries",
                d.code,
                s
            );
        }
    }
    let json = render::to_json("fuzz.calib", src, &diags);
    prop_assert_eq!(json.len(), diags.len());
    prop_assert!(serde_json::to_string(&json).is_ok());
    let short = render::to_short("fuzz.calib", src, &diags);
    prop_assert_eq!(short.lines().count(), diags.len());
    let term = render::to_terminal("fuzz.calib", src, &diags, false);
    prop_assert!(diags.is_empty() || !term.is_empty());
    prop_assert_eq!(
        spec.is_some(),
        !has_errors,
        "a spec must be returned iff there are no errors: {:?}",
        diags
            .iter()
            .filter(|d| d.severity == Severity::Error)
            .map(|d| &d.message)
            .collect::<Vec<_>>()
    );
    if let Some(spec) = &spec {
        let bad = non_finite(spec);
        prop_assert!(bad.is_empty(), "non-finite values in the spec: {:?}", bad);
        prop_assert!(serde_json::to_string(spec).is_ok());
    }
    Ok(())
}

fn run(src: &str) {
    if let Err(e) = invariants(src) {
        panic!("{e}\ninput: {src:?}");
    }
}

// ---- mutations

#[derive(Clone, Debug)]
enum Edit {
    Delete(Index, usize),
    Insert(Index, &'static str),
    Number(Index, &'static str),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<Index>(), 1usize..6).prop_map(|(i, n)| Edit::Delete(i, n)),
        (any::<Index>(), prop::sample::select(TOKENS)).prop_map(|(i, t)| Edit::Insert(i, t)),
        (any::<Index>(), prop::sample::select(NUMBERS)).prop_map(|(i, t)| Edit::Number(i, t)),
    ]
}

/// Byte ranges of the numbers in a text (digits, `.`, `e`, sign).
fn numbers(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit()
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'));
        if starts {
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            let mut j = i;
            while j < b.len() && (b[j].is_ascii_digit() || b[j] == b'.' || b[j] == b'e') {
                j += 1;
            }
            out.push((start, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn apply(src: &str, edits: &[Edit]) -> String {
    let mut s = src.to_string();
    for e in edits {
        let bounds: Vec<usize> = s
            .char_indices()
            .map(|(i, _)| i)
            .chain(std::iter::once(s.len()))
            .collect();
        match e {
            Edit::Delete(i, n) => {
                let k = i.index(bounds.len());
                let end = bounds[(k + n).min(bounds.len() - 1)];
                s.replace_range(bounds[k]..end, "");
            }
            Edit::Insert(i, t) => {
                let at = bounds[i.index(bounds.len())];
                s.insert_str(at, &format!(" {t} "));
            }
            Edit::Number(i, t) => {
                let nums = numbers(&s);
                if !nums.is_empty() {
                    let (a, b) = nums[i.index(nums.len())];
                    s.replace_range(a..b, t);
                }
            }
        }
    }
    s
}

#[test]
fn the_good_specs_hold_the_invariants_and_check_clean() {
    for src in [QUICKSTART, SUGARCANE] {
        run(src);
        let (spec, diags) = check(src, &NoFiles);
        assert!(spec.is_some() && diags.is_empty(), "{diags:?}");
    }
}

#[test]
fn quickstart_cut_at_every_char_boundary() {
    for (at, _) in QUICKSTART.char_indices() {
        run(&QUICKSTART[..at]);
    }
}

#[test]
fn sugarcane_cut_at_every_char_boundary() {
    for (at, _) in SUGARCANE.char_indices() {
        run(&SUGARCANE[..at]);
    }
}

#[test]
fn every_number_of_the_good_specs_swapped_for_every_extreme_value() {
    for src in [QUICKSTART, SUGARCANE] {
        for (a, b) in numbers(src) {
            for n in NUMBERS {
                let mut s = src.to_string();
                s.replace_range(a..b, n);
                run(&s);
            }
        }
    }
}

proptest! {
    #![proptest_config(seeded::config(512))]

    #[test]
    fn random_text(s in any::<String>()) {
        invariants(&s)?;
    }

    #[test]
    fn random_token_soup(toks in prop::collection::vec(prop::sample::select(TOKENS), 0..80)) {
        invariants(&toks.join(" "))?;
    }
}

proptest! {
    #![proptest_config(seeded::config(1000))]

    #[test]
    fn mutated_quickstart(edits in prop::collection::vec(edit(), 1..5)) {
        invariants(&apply(QUICKSTART, &edits))?;
    }

    #[test]
    fn mutated_sugarcane(edits in prop::collection::vec(edit(), 1..5)) {
        invariants(&apply(SUGARCANE, &edits))?;
    }
}

/// The quickstart on one line (comments dropped): a valid spec with no line break.
fn one_line(src: &str) -> String {
    src.lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join(" ")
}

// Issue 16: nesting depth and line length. Fixed budgets (cases) so that CI time is bounded:
// each case checks a text of up to some 100 000 brackets or 200 KB on one line.
proptest! {
    #![proptest_config(seeded::config(24))]

    /// Brackets nested up to 100 000 deep, opened (and perhaps closed) anywhere in the
    /// quickstart: never a crash; beyond the limit, outside comments and strings, E0003.
    #[test]
    fn deep_nesting_anywhere(
        depth in 0usize..100_000,
        open in prop::sample::select(&["(", "[", "{"][..]),
        closed in any::<bool>(),
        at in any::<Index>(),
    ) {
        let bounds: Vec<usize> = (0..=QUICKSTART.len()).filter(|&i| QUICKSTART.is_char_boundary(i)).collect();
        let i = bounds[at.index(bounds.len())];
        let close = match open { "(" => ")", "[" => "]", _ => "}" };
        let mut ins = open.repeat(depth);
        if closed {
            ins.push_str(&close.repeat(depth));
        }
        let mut src = QUICKSTART.to_string();
        src.insert_str(i, &ins);
        invariants(&src)?;
        // At the end of the file (outside any comment or string): never below the limit;
        // above it for `[` (lists nest in lists, so the parser would go that deep; `((`
        // and `{{` inside a value are syntax errors at once).
        let src = format!("{QUICKSTART}\nstudy \"z\" {{ seed {ins} }}\n");
        let (_, diags) = check(&src, &NoFiles);
        let deep = diags.iter().any(|d| d.code.as_str() == "E0003");
        let over = depth + 1 > calib::syntax::MAX_NESTING;
        prop_assert!(!deep || over);
        if open == "[" {
            prop_assert_eq!(deep, over);
        }
    }

    /// A single line of up to 200 KB: the spec on one line, then random tokens.
    #[test]
    fn long_single_lines(
        toks in prop::collection::vec(prop::sample::select(TOKENS), 1..40),
        len in 0usize..200_000,
    ) {
        let mut src = one_line(QUICKSTART);
        let filler = toks.join(" ").replace('\n', " ");
        while src.len() < len {
            src.push(' ');
            src.push_str(&filler);
        }
        invariants(&src)?;
    }
}

/// The float walk is no test that cannot fail: plant one infinite value in a checked spec
/// (serde_json would write it `null`) and it must be found, by name.
#[test]
fn the_float_walk_finds_an_infinite_value() {
    let (spec, diags) = check(QUICKSTART, &NoFiles);
    let mut spec = spec.unwrap_or_else(|| panic!("{diags:?}"));
    assert!(non_finite(&spec).is_empty());
    let (_, p) = spec
        .parameters
        .get_index_mut(0)
        .expect("quickstart has parameters");
    p.high = f64::INFINITY;
    let bad = non_finite(&spec);
    assert_eq!(bad.len(), 1, "{bad:?}");
    assert!(bad[0].contains("high"), "{bad:?}");
}

/// Regression (found by `mutated_quickstart`): a `^` glued to the end of an item that
/// parsed (`contact hertz_mindlin^2`) made the unknown-unit rewrite reach back before the
/// failing item and slice the text backwards.
#[test]
fn caret_glued_to_a_parsed_item_does_not_panic() {
    let src = QUICKSTART.replacen("contact hertz_mindlin", "contact hertz_mindlin^2", 1);
    assert_ne!(src, QUICKSTART);
    let (spec, diags) = check(&src, &NoFiles);
    assert!(spec.is_none());
    assert!(diags
        .iter()
        .any(|d| d.code.as_str() == "E0001" || d.code.as_str() == "E0002"));
}

// ---- the expression grammar

/// A random expression: its text, and its value when it is made of plain numbers only
/// (computed here independently of the checker, in the order the grammar gives: `*` and
/// `/` before `+` and `-`, left to right).
#[derive(Clone, Debug)]
struct ExprCase {
    text: String,
    value: Option<f64>,
    /// A `+` or `-` at the top: in parentheses on the right of another.
    sum: bool,
}

fn expr_case() -> impl Strategy<Value = ExprCase> {
    let leaf = prop_oneof![
        (1u32..50).prop_map(|n| ExprCase {
            text: n.to_string(),
            value: Some(f64::from(n)),
            sum: false,
        }),
        (1u32..50).prop_map(|n| ExprCase {
            text: format!("{}.5", n),
            value: Some(f64::from(n) + 0.5),
            sum: false,
        }),
        prop::sample::select(&["size", "2 mm", "fill", "3 g", "x1", "nope", "0.2 s"][..]).prop_map(
            |t| ExprCase {
                text: t.to_string(),
                value: None,
                sum: false,
            }
        ),
    ];
    leaf.prop_recursive(4, 24, 3, |inner| {
        prop_oneof![
            (
                inner.clone(),
                prop::sample::select(&["*", "/"][..]),
                inner.clone()
            )
                .prop_map(|(a, op, b)| {
                    // Both sides in parentheses, so the value follows without precedence.
                    let value = match (a.value, b.value) {
                        (Some(x), Some(y)) if op == "*" => Some(x * y),
                        (Some(x), Some(y)) => Some(x / y),
                        _ => None,
                    };
                    ExprCase {
                        text: format!("({}) {op} ({})", a.text, b.text),
                        value,
                        sum: false,
                    }
                }),
            (
                inner.clone(),
                prop::sample::select(&["+", "-"][..]),
                inner.clone()
            )
                .prop_map(|(a, op, b)| {
                    let value = match (a.value, b.value) {
                        (Some(x), Some(y)) if op == "+" => Some(x + y),
                        (Some(x), Some(y)) => Some(x - y),
                        _ => None,
                    };
                    // Left to right: a sum on the right goes in parentheses.
                    let rhs = if b.sum {
                        format!("({})", b.text)
                    } else {
                        b.text
                    };
                    ExprCase {
                        text: format!("{} {op} {rhs}", a.text),
                        value,
                        sum: true,
                    }
                }),
            inner.clone().prop_map(|a| ExprCase {
                value: a.value.map(|x| -x),
                text: format!("-({})", a.text),
                sum: false,
            }),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| ExprCase {
                value: a.value.zip(b.value).map(|(x, y)| x.max(y)),
                text: format!("max({}, {})", a.text, b.text),
                sum: false,
            }),
            inner.clone().prop_map(|a| ExprCase {
                value: a.value.map(f64::sqrt),
                text: format!("sqrt({})", a.text),
                sum: false,
            }),
        ]
    })
}

/// A spec with the expression in a condition's list, a derived condition, a body
/// dimension and an interaction value.
fn expression_spec(e: &str) -> String {
    format!(
        r#"study "fuzz" {{ seed 1 }}
material glass {{ density 2500 kg/m3  poisson 0.25  shear_modulus 1 MPa }}
material steel {{ density 7850 kg/m3  poisson 0.3   shear_modulus 79 GPa }}
particle bead {{ material glass  shape sphere(diameter 2 mm) }}
contact hertz_mindlin + rolling(constant_torque)
parameter x1 in 0.2 .. 0.4
interaction default {{ restitution 0.5  static_friction 0.5  rolling_friction {e} }}
interaction glass ~ glass {{ restitution 0.5  static_friction x1 }}
test pour {{
  condition k in [{e}]
  condition size in [1, 2]
  condition fill in [10 g, 20 g]
  conditions zip(size, fill)
  condition d = {e}
  body funnel cone(top 60 mm, bottom 10 mm, height 50 mm) {{ material steel  at (0, 0, 60) mm }}
  body cup    cylinder(diameter {e}, height 10 mm) {{ material steel }}
  factory f {{ region funnel.top  feed bead(mass {e}, rate 40 g/s) }}
  run {{ end settled(max 3 s) }}
  response angle = repose_angle(on cup)
}}
"#
    )
}

proptest! {
    #![proptest_config(seeded::config(400))]

    /// Any expression in any place: the invariants hold, the formatter keeps the
    /// diagnostics, and an expression of plain numbers is folded to its value (relative
    /// 1e-12: the checker rounds an expression to 15 significant digits).
    #[test]
    fn expressions_anywhere(e in expr_case()) {
        let src = expression_spec(&e.text);
        invariants(&src)?;
        let formatted = calib::syntax::format::format(&src);
        if let Ok(f) = &formatted {
            let a: Vec<String> = check(&src, &NoFiles).1.into_sorted().iter().map(|d| d.message.clone()).collect();
            let b: Vec<String> = check(f, &NoFiles).1.into_sorted().iter().map(|d| d.message.clone()).collect();
            prop_assert_eq!(a, b, "formatting changed the diagnostics of {:?}", e.text);
        }
        let (file, diags) = calib::syntax::parse(&src);
        prop_assert!(!diags.has_errors(), "{:?} does not parse: {:?}", e.text, diags);
        prop_assert!(!file.items.is_empty());
        let single = format!(
            "study \"s\" {{ seed 1 }}\ntest t {{\n  condition k in [{}]\n}}\n",
            e.text
        );
        if let Some(want) = e.value.filter(|v| v.is_finite()) {
            let (file, _) = calib::syntax::parse(&single);
            prop_assert!(!file.items.is_empty());
            let (_, diags) = check(&src, &NoFiles);
            let k_errors = diags.iter().any(|d| d.message.contains("condition `k`"));
            if !k_errors {
                // The condition `k` of a test that checks clean holds the value.
                if let (Some(spec), _) = check(&src.replace(&format!("rolling_friction {}", e.text), "rolling_friction 0.1")
                    .replace(&format!("diameter {}, height 10", e.text), "diameter 40 mm, height 10")
                    .replace(&format!("mass {}, rate", e.text), "mass 20 g, rate")
                    .replace(&format!("condition d = {}", e.text), "condition d = 2 * size"), &NoFiles) {
                    let got = spec.tests["pour"].conditions["k"].values[0];
                    prop_assert!((got - want).abs() <= 1e-12 * want.abs().max(1e-300), "{} = {} but the checker says {}", e.text, want, got);
                }
            }
        }
    }

    #[test]
    fn mutated_expression_spec(edits in prop::collection::vec(edit(), 1..5)) {
        invariants(&apply(EXPRESSIONS, &edits))?;
    }
}

#[test]
fn quickstart_with_every_short_run_deleted() {
    let bounds: Vec<usize> = QUICKSTART
        .char_indices()
        .map(|(i, _)| i)
        .chain(std::iter::once(QUICKSTART.len()))
        .collect();
    for n in 1..6 {
        for k in 0..bounds.len() {
            let end = bounds[(k + n).min(bounds.len() - 1)];
            let mut s = QUICKSTART.to_string();
            s.replace_range(bounds[k]..end, "");
            run(&s);
        }
    }
}
