//! The vocabulary table (`src/syntax/vocabulary.rs`) is what the checker, the language
//! server and docs/language.md share: every word in it is documented, and the checker
//! accepts every body shape and response function it lists.

use calib::check::{check, NoFiles};
use calib::syntax::vocabulary::{words, Place, WORDS};

#[test]
fn every_word_of_the_table_is_in_the_language_reference() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/language.md"))
        .expect("docs/language.md");
    for w in WORDS {
        let forms = [
            format!("`{}", w.word),
            format!("#### {}\n", w.word),
            format!(" {}(", w.word),
        ];
        assert!(
            forms.iter().any(|f| doc.contains(f.as_str())),
            "docs/language.md never writes `{}` ({:?})",
            w.word,
            w.place
        );
    }
}

/// Whether the checker calls something in this test unknown (`message` names what).
fn unknown(body: &str, response: &str, message: &str) -> bool {
    let src = format!(
        "study \"v\" {{ seed 1 }}\n\
         material m {{ density 2500 kg/m3  poisson 0.25  shear_modulus 1 MPa }}\n\
         particle p {{ material m  shape sphere(diameter 2 mm) }}\n\
         contact hertz_mindlin\n\
         interaction default {{ restitution 0.5  static_friction 0.5 }}\n\
         test t {{ body b {body} {{ material m }}\n\
         factory f {{ region box(min (0, 0, 0) mm, max (1, 1, 1) mm)  feed p(mass 1 g, rate 1 g/s) }}\n\
         run {{ end 1 s }}\n  response e = {response} }}\n"
    );
    let (_, diags) = check(&src, &NoFiles);
    let found = diags.iter().any(|d| d.message.contains(message));
    found
}

#[test]
fn the_checker_accepts_every_body_shape_and_response_of_the_table() {
    for shape in words(Place::BodyShape) {
        let body = format!("{shape}()");
        assert!(
            !unknown(&body, "kinetic_energy()", "unknown body shape"),
            "`{shape}` is not a body shape to the checker"
        );
    }
    for r in words(Place::Response) {
        assert!(
            !unknown("plane()", &format!("{r}()"), "unknown response function"),
            "`{r}` is not a response to the checker"
        );
    }
    // And the test can fail: a word outside the table is unknown.
    assert!(unknown(
        "sphere()",
        "kinetic_energy()",
        "unknown body shape"
    ));
}
