//! The language's words: the item keywords and which calls and properties exist, where,
//! and what each means. One table, read by the checker (its did-you-mean lists), the
//! language server (hover and completion: nothing there is written by hand) and kept in
//! step with docs/language.md by `tests/check_vocabulary.rs` (every word here is
//! documented there) and with the parser's [`super::ITEM_KEYWORDS`] by a test below.

/// Where a word is used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// Starts an item of the file (`study`, `material`, ...: [`super::ITEM_KEYWORDS`]).
    Item,
    /// A keyword inside an item (`default`, `fixed`, `in`, ...).
    Keyword,
    /// Starts an item of a test (`body`, `factory`, ...).
    TestItem,
    /// A property of a body's block.
    BodyProperty,
    /// A body's shape.
    BodyShape,
    /// A response function.
    Response,
    /// A size distribution (a sphere's `diameter` or `radius`).
    Distribution,
    /// A function in an expression.
    Function,
    /// A rough layer (`rough spheres(...)`).
    Rough,
}

/// One word: what it is and what it means (Markdown, for hover and completion).
#[derive(Clone, Copy, Debug)]
pub struct Word {
    pub word: &'static str,
    pub place: Place,
    pub doc: &'static str,
}

const fn w(word: &'static str, place: Place, doc: &'static str) -> Word {
    Word { word, place, doc }
}

/// Every word of the table.
pub const WORDS: &[Word] = &[
    // First: a word of two places means its item here (`material`, `at`: `doc` reads the first).
    w("study", Place::Item, "`study \"title\" { seed N  fidelity F }`: the study's title, its random seed and the fidelity a run uses unless told otherwise"),
    w("fidelity", Place::Item, "`fidelity NAME { ... }`: a level of simulation detail (e.g. `coarse_grain`), chosen with `--fidelity` or in `study`"),
    w("material", Place::Item, "`material NAME { density ..  poisson ..  shear_modulus | youngs_modulus .. }`: a bulk material's constants"),
    w("particle", Place::Item, "`particle NAME { material M  shape sphere(...) | cylinder(...) | clump(...) }`: a particle type and its shape"),
    w("contact", Place::Item, "`contact hertz_mindlin + rolling(...) + jkr`: the contact model and its added effects"),
    w("interaction", Place::Item, "`interaction A ~ B { restitution ..  static_friction ..  rolling_friction .. }`: the contact constants of a pair of materials (`interaction default` for all other pairs)"),
    w("parameter", Place::Item, "`parameter NAME \"label\" in LOW .. HIGH [fixed V]`: a calibrated factor and its range; `fixed` holds it at a value"),
    w("test", Place::Item, "`test NAME { body ..  factory ..  run { .. }  response .. }`: a bench test, simulated by the engine or a backend"),
    w("measure", Place::Item, "`measure TEST.RESPONSE = VALUE [± SD] [(n N)]` or `from \"file.csv\"`: what the real test measured"),
    w("design", Place::Item, "`design { screen ..  climb ..  surface ..  optimise ..  verify .. }`: the sequence of experimental designs"),
    w("default", Place::Keyword, "`interaction default { ... }`: the constants of every pair of materials not named"),
    w("fixed", Place::Keyword, "`fixed V`: hold a parameter at this value instead of calibrating it"),
    w("in", Place::Keyword, "`in LOW .. HIGH`: a parameter's range (or a condition's list of values)"),
    w("at", Place::Keyword, "`at (condition value, ...)`: the conditions a measurement was taken at"),
    w("from", Place::Keyword, "`from \"file.csv\"`: measurements read from a table beside the spec"),
    w("body", Place::TestItem, "`body NAME shape(...) { material M  at (x, y, z) mm  rough spheres(...) }`: a wall or container of the test"),
    w("factory", Place::TestItem, "`factory NAME { region ..  feed PARTICLE(mass .., rate ..) }`: where and how particles are created"),
    w("run", Place::TestItem, "`run { timestep ..  end .. }`: how long and with what time step the test is simulated"),
    w("response", Place::TestItem, "`response NAME = function(...)`: a quantity measured on the simulated test"),
    w("condition", Place::TestItem, "`condition NAME in [v1, v2, ...]` or `condition NAME = EXPR`: a test setting varied between measurements, or one that follows from the others"),
    w("conditions", Place::TestItem, "`conditions zip(a, b, ...)`: the named conditions vary together, value by value (`conditions cross`: every combination, the default)"),
    w("backend", Place::TestItem, "`backend builtin | liggghts(...) | external(command \"...\") | recorded(...)`: what computes the test's responses"),
    w("material", Place::BodyProperty, "`material M`: the body's material (its interactions with the particles' materials apply)"),
    w("at", Place::BodyProperty, "`at (x, y, z) mm`: the body's base point (bottom centre of a box or cylinder, outlet of a cone)"),
    w("motion", Place::BodyProperty, "`motion translate(velocity .., start .., stop ..)` or `rotate(axis .., speed .., pivot ..)`: a prescribed motion (may be given several times)"),
    w("rough", Place::BodyProperty, "`rough spheres(radius R, coverage C, seed S, face top|bottom)`: a layer of fixed (glued) spheres on a cylinder's cap or a box's floor or lid"),
    w("plane", Place::BodyShape, "`plane()`: a horizontal plane through `at`, particles above"),
    w("box", Place::BodyShape, "`box(size (x, y, z) mm, open_top yes)`: a box centred on `at` in x and y, bottom face at its z"),
    w("cylinder", Place::BodyShape, "`cylinder(diameter D, height H, capped bottom)`: a vertical cylinder; `capped` none, bottom, top or both"),
    w("cone", Place::BodyShape, "`cone(top D1, bottom D2, height H)`: a funnel with its outlet (`bottom`) at `at`"),
    w("mesh", Place::BodyShape, "`mesh(\"file.stl\", scale 1 mm)`: a triangle mesh from an STL file"),
    w("repose_angle", Place::Response, "`repose_angle(on BODY)`: the angle of repose of the pile on the body"),
    w("pile_height", Place::Response, "`pile_height(on BODY)`: the height of the pile on the body"),
    w("mass_in", Place::Response, "`mass_in(body BODY)`: the particle mass inside the body"),
    w("bulk_density", Place::Response, "`bulk_density(body BODY)`: the bulk density inside the body"),
    w("discharge_rate", Place::Response, "`discharge_rate(from BODY, window T0 .. T1)`: the mass flow out of the body's outlet"),
    w("kinetic_energy", Place::Response, "`kinetic_energy()`: the particles' total kinetic energy"),
    w("discrete", Place::Distribution, "`discrete(sizes [...], mass [...])` or `(..., number [...])`: sizes and their shares by mass or by number"),
    w("normal", Place::Distribution, "`normal(mean M, sd S, min A, max B, by number|mass, classes K)`: a truncated normal distribution of size, cut into K classes"),
    w("lognormal", Place::Distribution, "`lognormal(median M, sigma S, min A, max B, by .., classes K)`: ln(size) normal"),
    w("rosin_rammler", Place::Distribution, "`rosin_rammler(size D, spread N, min A, max B, classes K)`: mass passing 1 − exp(−(d/D)^N)"),
    w("sieve", Place::Distribution, "`sieve(\"psd.csv\")`: a sieve table: header `size [mm], mass [%]` (or `number`), one row per class"),
    w("min", Place::Function, "`min(a, b, ...)` in an expression: the smallest of values of one dimension (as an argument, `min` is a lower end: `normal(min 0.8 mm, ..)`)"),
    w("max", Place::Function, "`max(a, b, ...)` in an expression: the largest of values of one dimension (as an argument, `max` is an upper end or a time limit: `settled(max 5 s)`)"),
    w("sqrt", Place::Function, "`sqrt(x)`: the square root (even unit exponents only)"),
    w("spheres", Place::Rough, "`spheres(radius R, coverage C, seed S, face F)`: fixed spheres of radius R covering the fraction C (≤ 50 %) of the face, placed at random from seed S"),
];

/// The words of one place, in table order.
pub fn words(place: Place) -> impl Iterator<Item = &'static str> {
    WORDS
        .iter()
        .filter(move |w| w.place == place)
        .map(|w| w.word)
}

/// What `word` means, from the first entry of that word.
pub fn doc(word: &str) -> Option<&'static str> {
    WORDS.iter().find(|w| w.word == word).map(|w| w.doc)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The parser's item keywords are the table's items, in the same order.
    #[test]
    fn the_item_keywords_are_the_tables() {
        assert_eq!(
            words(Place::Item).collect::<Vec<_>>(),
            super::super::ITEM_KEYWORDS
        );
    }
}
