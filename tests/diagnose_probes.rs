//! Where `calib diagnose` may recommend a new measurement (`identify::probe_points`): a
//! declared but unmeasured value of one condition is tried with every measured value of
//! the others, not only beside the first measured condition set — an effect that shows
//! at a finer grain size only on a wide pedestal must be found there.

use calib::check::{check, MemoryFiles};
use calib::diagnose::identify::probe_points;

const SPEC: &str = r#"
study "probes" { seed 1 }
material sand  { density 2650 kg/m3  poisson 0.25  shear_modulus 0.5 MPa }
material steel { density 7850 kg/m3  poisson 0.3   shear_modulus 0.5 MPa }
particle grain { material sand  shape sphere(diameter 3 mm) }
contact hertz_mindlin
parameter mu "friction" in 0.2 .. 0.9
interaction sand ~ sand  { restitution 0.3  static_friction mu }
interaction sand ~ steel { restitution 0.3  static_friction 0.5 }
test heap {
  condition plate_d in [10 mm, 13 mm, 16 mm]
  condition size    in [1, 0.6]
  body plate cylinder(diameter plate_d, height 3 mm) { material steel }
  body table plane() { material steel }
  factory pour {
    region cylinder(at (0, 0, 20 mm), diameter 8 mm, height 8 mm)
    feed grain(mass 2.5 g, rate 12.5 g/s, scale size)
  }
  run { timestep 20 %  end settled(max 0.8 s, speed 10 mm/s, window 0.05 s) }
  response height = pile_height(on plate)
}
measure heap.height from "data/m.csv"
"#;

/// Measured at size 1 on the three pedestals: the places offered are size 0.6 on each
/// of them (three), and nothing already measured — the measured 13 mm (read from the
/// file as 13 × 0.001 = 0.013000000000000001) is the declared 13 mm (0.013).
#[test]
fn an_unmeasured_value_is_tried_with_every_measured_set_of_the_others() {
    let mut files = MemoryFiles::default();
    files.0.insert(
        "data/m.csv".into(),
        "plate_d [mm],size,value [mm],sd [mm],n\n10,1,6.5,1,8\n13,1,7.7,0.3,8\n16,1,7.9,0.6,8\n"
            .into(),
    );
    let (spec, d) = check(SPEC, &files);
    let spec = spec.unwrap_or_else(|| panic!("{d:?}"));
    let points = probe_points(&spec);
    let places: Vec<(f64, f64)> = points
        .iter()
        .map(|(t, at, rs)| {
            assert_eq!(t, "heap");
            assert_eq!(rs, &["height".to_string()]);
            let v = |n: &str| at.iter().find(|(k, _)| k == n).map(|x| x.1).unwrap();
            (v("plate_d"), v("size"))
        })
        .collect();
    assert_eq!(places.len(), 3, "{places:?}");
    for plate in [0.010, 0.013, 0.016] {
        assert!(
            places
                .iter()
                .any(|(p, s)| (p - plate).abs() < 1e-12 && *s == 0.6),
            "size 0.6 on the {plate} m pedestal is missing: {places:?}"
        );
    }
    assert!(places.iter().all(|(_, s)| *s == 0.6), "{places:?}");
}
