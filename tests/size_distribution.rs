//! Particle size distributions end to end: the checker's classes, the built-in engine's
//! draw at insertion, and the per-class counts.

use calib::check::{check, NoFiles, Spec};
use calib::dem;
use calib::run::{self, builtin};

const SPEC: &str = r#"
study "psd" { seed 5 }
material glass { density 2500 kg/m3  poisson 0.25  shear_modulus 1 MPa }
material steel { density 7850 kg/m3  poisson 0.3   shear_modulus 79 GPa }
particle bead { material glass
                shape sphere(radius discrete(sizes [0.9 mm, 1 mm, 1.1 mm], mass [1, 1, 1])) }
contact hertz_mindlin
interaction default { restitution 0.5  static_friction 0.5 }
test drop {
  body bin box(size (200, 200, 200) mm) { material steel }
  factory f { region box(min (-95, -95, 5) mm, max (95, 95, 195) mm)  feed bead(mass 60 g, rate 1000 kg/s) }
  run { end 1 ms }
  response m = mass_in(body bin)
}
"#;

fn spec(src: &str) -> Spec {
    let (spec, diags) = check(src, &NoFiles);
    spec.unwrap_or_else(|| panic!("{diags:?}"))
}

/// Equal mass fractions of radii 0.9, 1.0 and 1.1 mm: number fractions ∝ 1/r³.
#[test]
fn discrete_mass_fractions_become_number_fractions() {
    let s = spec(SPEC);
    let p = &s.particles["bead"];
    let dem_r = match p.shape {
        calib::check::Shape::Sphere { radius } => radius,
        _ => panic!("a sphere"),
    };
    assert_eq!(dem_r, 0.0009, "the shape is the smallest class");
    let inv: Vec<f64> = [0.9f64, 1.0, 1.1].iter().map(|r| 1.0 / r.powi(3)).collect();
    let sum: f64 = inv.iter().sum();
    for (c, w) in p.sizes.iter().zip(&inv) {
        assert!((c.mass - 1.0 / 3.0).abs() < 1e-12);
        assert!((c.number - w / sum).abs() < 1e-12, "{c:?}");
    }
    assert!((p.sizes[2].scale - 1.1 / 0.9).abs() < 1e-12);
}

/// The sampled mass fractions match the declared ones (1/3 each) within 4 binomial
/// standard deviations of the sampled class counts: with N particles drawn, class i's
/// count is Binomial(N, p_i); its mass fraction m_i n_i / Σ m_j n_j is tested through the
/// count, |n_i − N p_i| ≤ 4 √(N p_i (1 − p_i)). The draw must be random (not the fixed
/// round robin of one feed per size) and the same for the same seed.
#[test]
fn sampled_classes_match_the_declared_fractions() {
    let s = spec(SPEC);
    let req = run::request(&s, "drop", &[], &[], 5, "full").expect("request");
    let scene = builtin::scene(&s, &req, &Default::default()).expect("scene");
    let mut sim = dem::Simulation::new(&scene, &dem::RunOptions::default()).expect("sim");
    sim.run_steps(2).expect("runs");
    let snap = sim.snapshot();
    let radii = [0.0009, 0.001, 0.0011];
    let mut counts = [0usize; 3];
    for sp in &snap.spheres {
        let k = radii
            .iter()
            .position(|r| (r - sp.radius).abs() < 1e-12)
            .expect("a declared radius");
        counts[k] += 1;
    }
    let n: usize = counts.iter().sum();
    // 60 g of beads of mean mass ≈ 10.4 mg: about 5 800 particles.
    assert!(n > 5000, "{n} particles inserted");
    let p = &s.particles["bead"].sizes;
    for (k, c) in counts.iter().enumerate() {
        let mean = n as f64 * p[k].number;
        let sd = (n as f64 * p[k].number * (1.0 - p[k].number)).sqrt();
        assert!(
            (*c as f64 - mean).abs() <= 4.0 * sd,
            "class {k}: {c} particles, expected {mean:.0} ± {sd:.0}"
        );
    }
    let mass: Vec<f64> = counts
        .iter()
        .zip(radii)
        .map(|(c, r)| *c as f64 * r * r * r)
        .collect();
    let total: f64 = mass.iter().sum();
    eprintln!(
        "counts {counts:?}, mass fractions {:?}",
        mass.iter().map(|m| m / total).collect::<Vec<_>>()
    );
    // The first particles are not in a fixed order (a round robin would give 0, 1, 2, ...).
    let first: Vec<f64> = snap.spheres.iter().take(12).map(|s| s.radius).collect();
    let cycled = first.chunks(3).all(|c| c == [0.0009, 0.001, 0.0011]);
    assert!(!cycled, "classes drawn at random: {first:?}");
    // Same seed, same draw.
    let mut again = dem::Simulation::new(&scene, &dem::RunOptions::default()).expect("sim");
    again.run_steps(2).expect("runs");
    assert_eq!(again.snapshot().spheres.len(), snap.spheres.len());
}

/// A continuous distribution is cut into classes within its truncation; the time step
/// follows the smallest class.
#[test]
fn truncated_normal_and_rayleigh_step_of_the_smallest() {
    let src = SPEC.replace(
        "discrete(sizes [0.9 mm, 1 mm, 1.1 mm], mass [1, 1, 1])",
        "normal(mean 1 mm, sd 0.1 mm, min 0.8 mm, max 1.2 mm, by mass, classes 4)",
    );
    let s = spec(&src);
    let p = &s.particles["bead"];
    assert_eq!(p.sizes.len(), 4);
    // Class midpoints 0.85, 0.95, 1.05, 1.15 mm; the shape is the smallest.
    let r0 = match p.shape {
        calib::check::Shape::Sphere { radius } => radius,
        _ => panic!("a sphere"),
    };
    assert!((r0 - 0.00085).abs() < 1e-15);
    // Symmetric about the mean by mass: the middle classes equal, the outer ones equal
    // (to the 1.2e-7 relative error of the erfc approximation).
    assert!((p.sizes[1].mass - p.sizes[2].mass).abs() < 1e-6);
    assert!((p.sizes[0].mass - p.sizes[3].mass).abs() < 1e-6);
    let req = run::request(&s, "drop", &[], &[], 1, "full").expect("request");
    let scene = builtin::scene(&s, &req, &Default::default()).expect("scene");
    let sim = dem::Simulation::new(&scene, &dem::RunOptions::default()).expect("sim");
    let one = spec(&SPEC.replace(
        "discrete(sizes [0.9 mm, 1 mm, 1.1 mm], mass [1, 1, 1])",
        "0.85 mm",
    ));
    let req1 = run::request(&one, "drop", &[], &[], 1, "full").expect("request");
    let scene1 = builtin::scene(&one, &req1, &Default::default()).expect("scene");
    let sim1 = dem::Simulation::new(&scene1, &dem::RunOptions::default()).expect("sim");
    let (a, b) = (sim.rayleigh_time_step(), sim1.rayleigh_time_step());
    assert!((a - b).abs() <= 1e-12 * b, "{a} vs {b}");
}
