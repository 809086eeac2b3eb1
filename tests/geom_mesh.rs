//! Triangle meshes: STL parsing (binary and ASCII), closest points (Ericson §5.1.5), the
//! single contact at edges shared by coplanar triangles, and STL error handling.
//! Reference for contacts: the analytic `Plane` / box distance; tolerance 1e-12 m.

mod seeded;
use calib::dem::geometry::{
    closest_point_on_triangle, Mesh, Plane, StlError, Surface, TriRegion, Vec3, WallContact,
};
use proptest::prelude::*;

const TOL: f64 = 1e-12;

/// The 12 triangles of the cube [0, 1]³ (outward winding).
fn cube() -> Vec<[[f32; 3]; 3]> {
    let mut t = Vec::new();
    for axis in 0..3 {
        for side in [0.0f32, 1.0] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let p = |a: f32, b: f32| {
                let mut q = [0.0f32; 3];
                q[axis] = side;
                q[u] = a;
                q[v] = b;
                q
            };
            let (a, b, c, d) = (p(0.0, 0.0), p(1.0, 0.0), p(1.0, 1.0), p(0.0, 1.0));
            if side == 1.0 {
                t.push([a, b, c]);
                t.push([a, c, d]);
            } else {
                t.push([a, c, b]);
                t.push([a, d, c]);
            }
        }
    }
    t
}

fn binary_stl(tris: &[[[f32; 3]; 3]]) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b[..5].copy_from_slice(b"solid"); // a binary header may start with "solid"
    b.extend((tris.len() as u32).to_le_bytes());
    for t in tris {
        b.extend([0u8; 12]);
        for v in t {
            for x in v {
                b.extend(x.to_le_bytes());
            }
        }
        b.extend([0u8; 2]);
    }
    b
}

fn ascii_stl(tris: &[[[f32; 3]; 3]]) -> String {
    let mut s = String::from("solid cube\n");
    for t in tris {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for v in t {
            s += &format!("      vertex {:e} {:e} {:e}\n", v[0], v[1], v[2]);
        }
        s += "    endloop\n  endfacet\n";
    }
    s + "endsolid cube\n"
}

fn contacts(s: &dyn Surface, c: Vec3, r: f64) -> Vec<WallContact> {
    let mut out = Vec::new();
    s.contacts(&c, r, 0.0, &mut out);
    out
}

#[test]
fn ascii_and_binary_cube_are_identical() {
    let bin = Mesh::from_stl(&binary_stl(&cube()), 0.01).unwrap();
    let asc = Mesh::from_stl(ascii_stl(&cube()).as_bytes(), 0.01).unwrap();
    assert_eq!(bin.len(), 12);
    assert_eq!(bin, asc);
    let (lo, hi) = bin.bounds();
    assert!(lo.norm() < TOL && (hi - Vec3::repeat(0.01)).norm() < TOL);
}

#[test]
fn closest_point_regions() {
    let (a, b, c) = (Vec3::zeros(), Vec3::x(), Vec3::y());
    let cases = [
        (
            Vec3::new(0.2, 0.2, 1.0),
            Vec3::new(0.2, 0.2, 0.0),
            TriRegion::Face,
        ),
        (Vec3::new(-1.0, -1.0, 0.5), a, TriRegion::VertexA),
        (Vec3::new(2.0, -0.1, 0.0), b, TriRegion::VertexB),
        (Vec3::new(-0.1, 3.0, 0.0), c, TriRegion::VertexC),
        (
            Vec3::new(0.5, -1.0, 0.3),
            Vec3::new(0.5, 0.0, 0.0),
            TriRegion::EdgeAB,
        ),
        (
            Vec3::new(-1.0, 0.5, 0.3),
            Vec3::new(0.0, 0.5, 0.0),
            TriRegion::EdgeCA,
        ),
        (
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.5, 0.5, 0.0),
            TriRegion::EdgeBC,
        ),
    ];
    for (p, q, region) in cases {
        let (got, r) = closest_point_on_triangle(&p, &a, &b, &c);
        assert_eq!(r, region, "{p:?}");
        assert!((got - q).norm() < TOL, "{p:?}");
    }
}

/// Two triangles covering [−1, 1]² at z = 0, split along the diagonal y = x.
fn square() -> Mesh {
    let (a, b, c, d) = (
        Vec3::new(-1.0, -1.0, 0.0),
        Vec3::new(1.0, -1.0, 0.0),
        Vec3::new(1.0, 1.0, 0.0),
        Vec3::new(-1.0, 1.0, 0.0),
    );
    Mesh::from_triangles(vec![[a, b, c], [a, c, d]]).unwrap()
}

fn assert_same_as_plane(mesh: &dyn Surface, c: Vec3, r: f64) {
    let m = contacts(mesh, c, r);
    let p = contacts(&Plane, c, r);
    assert_eq!(m.len(), p.len(), "contact count at {c:?}: {m:?}");
    for (x, y) in m.iter().zip(&p) {
        assert!((x.point - y.point).norm() < TOL, "{c:?}");
        assert!((x.normal - y.normal).norm() < TOL, "{c:?}");
        assert!((x.overlap - y.overlap).abs() < TOL, "{c:?}");
    }
}

#[test]
fn plane_mesh_matches_plane_including_shared_edge() {
    let m = square();
    let r = 0.1;
    // Interior, near the diagonal (within the radius of the other triangle), on it, at
    // the centre, and a sweep rolling across the diagonal.
    for c in [
        Vec3::new(0.5, -0.3, 0.08),
        Vec3::new(0.3, 0.27, 0.05),
        Vec3::new(0.27, 0.3, 0.05),
        Vec3::new(0.25, 0.25, 0.09),
        Vec3::new(0.0, 0.0, 0.02),
    ] {
        assert_same_as_plane(&m, c, r);
    }
    for k in 0..=200 {
        let x = -0.2 + 0.002 * k as f64;
        assert_same_as_plane(&m, Vec3::new(x, 0.1, 0.07), r);
    }
    // At the boundary corner shared by both triangles (−1, −1) from above: one contact.
    assert_eq!(contacts(&m, Vec3::new(-1.0, -1.0, 0.05), r).len(), 1);
}

#[test]
fn tessellated_plane_uses_grid_and_matches_plane() {
    // 100 × 100 squares, 20 000 triangles over [0, 1]²: every query must find exactly
    // the plane contact (the grid must not miss triangles nor double them).
    let n = 100;
    let h = 1.0 / n as f64;
    let mut tris = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let p = |a: usize, b: usize| Vec3::new((i + a) as f64 * h, (j + b) as f64 * h, 0.0);
            tris.push([p(0, 0), p(1, 0), p(1, 1)]);
            tris.push([p(0, 0), p(1, 1), p(0, 1)]);
        }
    }
    let m = Mesh::from_triangles(tris).unwrap();
    let mut s: u64 = 12345;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..2000 {
        let c = Vec3::new(0.05 + 0.9 * rnd(), 0.05 + 0.9 * rnd(), 0.04 * rnd());
        assert_same_as_plane(&m, c, 0.03);
    }
    // Far away: nothing.
    assert!(contacts(&m, Vec3::new(5.0, 5.0, 0.0), 0.1).is_empty());
}

#[test]
fn cube_mesh_face_edge_corner() {
    let m = Mesh::from_stl(&binary_stl(&cube()), 1.0).unwrap();
    // Inside near the bottom face only.
    let c = contacts(&m, Vec3::new(0.3, 0.6, 0.05), 0.1);
    assert_eq!(c.len(), 1);
    assert!((c[0].normal - Vec3::z()).norm() < TOL && (c[0].overlap - 0.05).abs() < TOL);
    // Inside an edge: two faces. Inside a corner: three.
    assert_eq!(contacts(&m, Vec3::new(0.05, 0.5, 0.05), 0.1).len(), 2);
    assert_eq!(contacts(&m, Vec3::new(0.05, 0.95, 0.05), 0.1).len(), 3);
    // Outside across an edge diagonally: one contact at the edge.
    let c = contacts(&m, Vec3::new(1.03, 0.5, 1.04), 0.1);
    assert_eq!(c.len(), 1);
    assert!((c[0].point - Vec3::new(1.0, 0.5, 1.0)).norm() < TOL);
    assert!((c[0].normal - Vec3::new(0.6, 0.0, 0.8)).norm() < TOL);
    // Outside at a corner, diagonally: one contact at the vertex.
    let c = contacts(&m, Vec3::new(1.02, 1.02, 1.02), 0.1);
    assert_eq!(c.len(), 1);
    assert!((c[0].point - Vec3::repeat(1.0)).norm() < TOL);
    // Outside over the top face near the top/side edge: the face only.
    let c = contacts(&m, Vec3::new(0.97, 0.5, 1.05), 0.1);
    assert_eq!(c.len(), 1);
    assert!((c[0].normal - Vec3::z()).norm() < TOL);
}

#[test]
fn stl_errors() {
    let good = binary_stl(&cube());
    assert!(matches!(
        Mesh::from_stl(&good[..50], 1.0),
        Err(StlError::Truncated {
            expected: 84,
            found: 50
        })
    ));
    assert!(matches!(
        Mesh::from_stl(&good[..good.len() - 7], 1.0),
        Err(StlError::Truncated { .. })
    ));
    let mut long = good.clone();
    long.extend([0u8; 9]);
    assert!(matches!(
        Mesh::from_stl(&long, 1.0),
        Err(StlError::BadCount { count: 12, .. })
    ));
    let mut nan = good.clone();
    nan[84 + 50 * 3 + 12 + 4..84 + 50 * 3 + 12 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_eq!(
        Mesh::from_stl(&nan, 1.0),
        Err(StlError::NonFinite { triangle: 3 })
    );
    assert_eq!(
        Mesh::from_stl(&good[..84].iter().map(|_| 0).collect::<Vec<u8>>(), 1.0),
        Err(StlError::Empty)
    );
    assert_eq!(Mesh::from_stl(&good, 0.0), Err(StlError::BadScale(0.0)));
    let ascii = ascii_stl(&cube());
    let bad_num = ascii.replacen("vertex 0e0", "vertex zero", 1);
    assert!(matches!(
        Mesh::from_stl(bad_num.as_bytes(), 1.0),
        Err(StlError::Ascii { line: 4, .. })
    ));
    let cut = &ascii[..ascii.len() / 2];
    assert!(matches!(
        Mesh::from_stl(cut.as_bytes(), 1.0),
        Err(StlError::Ascii { .. })
    ));
    let inf = ascii.replacen("vertex 0e0", "vertex inf", 1);
    assert_eq!(
        Mesh::from_stl(inf.as_bytes(), 1.0),
        Err(StlError::NonFinite { triangle: 0 })
    );
    let four = ascii.replacen("    endloop", "      vertex 1 2 3\n    endloop", 1);
    assert!(matches!(
        Mesh::from_stl(four.as_bytes(), 1.0),
        Err(StlError::Ascii { .. })
    ));
    // Only degenerate triangles.
    let flat = vec![[[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]];
    assert_eq!(
        Mesh::from_stl(&binary_stl(&flat), 1.0),
        Err(StlError::Empty)
    );
}

proptest! {
    #![proptest_config(seeded::config(400))]
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = Mesh::from_stl(&bytes, 1.0);
        let mut solid = b"solid x\n".to_vec();
        solid.extend(&bytes);
        let _ = Mesh::from_stl(&solid, 1.0);
    }

    #[test]
    fn corrupted_binary_never_panics(pos in 0usize..(84 + 50 * 12), byte in any::<u8>(),
                                     cut in 0usize..(84 + 50 * 12 + 1)) {
        let mut b = binary_stl(&cube());
        b[pos] = byte;
        b.truncate(cut.max(pos + 1));
        if let Ok(m) = Mesh::from_stl(&b, 1.0) {
            let mut out = Vec::new();
            m.contacts(&Vec3::new(0.5, 0.5, 0.5), 0.6, 0.0, &mut out);
            prop_assert!(out.iter().all(|c| c.overlap.is_finite() && c.normal.iter().all(|x| x.is_finite())));
        }
    }
}

#[test]
fn rolling_over_a_convex_ridge_is_one_contact() {
    // A roof: two rectangles (2 triangles each) meeting at the ridge x = 0, z = 0, each
    // sloping down at 20°. Reference: distance to the union = min over the two faces of
    // the distance to the finite face (half-planes of the ridge).
    let s = 20f64.to_radians();
    let (dx, dz) = (s.cos(), -s.sin());
    let p = |x: f64, y: f64| Vec3::new(x * dx, y, x * dz);
    let q = |x: f64, y: f64| Vec3::new(-x * dx, y, x * dz);
    let m = Mesh::from_triangles(vec![
        [p(0.0, -1.0), p(1.0, -1.0), p(1.0, 1.0)],
        [p(0.0, -1.0), p(1.0, 1.0), p(0.0, 1.0)],
        [q(0.0, -1.0), q(0.0, 1.0), q(1.0, 1.0)],
        [q(0.0, -1.0), q(1.0, 1.0), q(1.0, -1.0)],
    ])
    .unwrap();
    let r = 0.1;
    for k in 0..=300 {
        let c = Vec3::new(-0.12 + 0.0008 * k as f64, 0.01 * k as f64 / 300.0, 0.05);
        let face_dist = |sgn: f64| {
            let along = (sgn * c.x * dx + c.z * dz).max(0.0); // distance along the face
            (c - Vec3::new(sgn * along * dx, c.y, along * dz)).norm()
        };
        let expect = r - face_dist(1.0).min(face_dist(-1.0));
        let got = contacts(&m, c, r);
        assert_eq!(got.len(), 1, "at x = {}: {got:?}", c.x);
        assert!((got[0].overlap - expect).abs() < TOL, "at x = {}", c.x);
    }
}

/// An `n` × `n` mesh of `h`-sized squares, two triangles each, vertex heights `z(i, j)`.
fn height_mesh(n: usize, h: f64, z: impl Fn(usize, usize) -> f64) -> Mesh {
    let p = |i: usize, j: usize| Vec3::new(i as f64 * h, j as f64 * h, z(i, j));
    let mut tris = Vec::new();
    for i in 0..n {
        for j in 0..n {
            tris.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
            tris.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
        }
    }
    Mesh::from_triangles(tris).unwrap()
}

/// The grid index (with its cell and triangle boxes and plane distances) against testing
/// every triangle, for 3 000 random spheres of 1 mm with a 0.2 mm reach, centres within ±`zr` of
/// the mesh: the same contacts, bit for bit (point, normal, overlap, feature), in the same
/// number; and `touches` exactly when there is a contact. Where a touch at a shared edge
/// or vertex is reported once, the two searches may keep it through different triangles
/// (the first visited): such contacts must agree in point and normal to the mesh
/// tolerance (1e-9 of the mesh size) instead. Returns how many spheres touch.
fn grid_matches_brute_force(m: &Mesh, size: f64, zr: f64, rnd: &mut dyn FnMut() -> f64) -> usize {
    let (mut touched, mut exact) = (0, 0);
    for _ in 0..3000 {
        let c = Vec3::new(size * rnd(), size * rnd(), zr * (2.0 * rnd() - 1.0));
        let (r, reach) = (1e-3, 2e-4);
        let mut grid = Vec::new();
        m.contacts(&c, r, reach, &mut grid);
        let mut brute = Vec::new();
        m.contacts_brute_force(&c, r, reach, &mut brute);
        assert_eq!(grid.len(), brute.len(), "at {c:?}: {grid:?} vs {brute:?}");
        assert_eq!(
            m.touches(&c, r, reach),
            !brute.is_empty(),
            "touches at {c:?}"
        );
        touched += usize::from(!grid.is_empty());
        for g in &grid {
            if brute.contains(g) {
                exact += 1;
                continue;
            }
            let tol = 1e-9 * (1.0 + size);
            let near = brute
                .iter()
                .any(|b| (b.point - g.point).norm() <= tol && (b.normal - g.normal).norm() <= 1e-9);
            assert!(near, "at {c:?}: grid contact {g:?} not in {brute:?}");
        }
    }
    eprintln!("{touched} of 3000 spheres touch; {exact} contacts bit-identical");
    touched
}

fn lcg(mut s: u64) -> impl FnMut() -> f64 {
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// On a rough 39 762-triangle surface (141 × 141 squares of 1 mm, heights random in
/// ±0.3 mm, like the rough pedestal top of the sugarcane study).
#[test]
fn grid_index_matches_brute_force_on_rough_mesh() {
    let n = 141;
    let mut rnd = lcg(987654321);
    let z: Vec<f64> = (0..(n + 1) * (n + 1))
        .map(|_| 3e-4 * (2.0 * rnd() - 1.0))
        .collect();
    let m = height_mesh(n, 1e-3, |i, j| z[i * (n + 1) + j]);
    assert!(m.len() > 39_000);
    let touched = grid_matches_brute_force(&m, n as f64 * 1e-3, 1.5e-3, &mut rnd);
    assert!(
        touched > 1000,
        "too few spheres touch the surface: {touched}"
    );
}

/// On a flat floor of 39 762 triangles of 0.33 mm (`calib bench --floor-triangles 40000`):
/// a sphere resting on it spans dozens of cells and coplanar triangles, of which the boxes
/// keep the few under its contact.
#[test]
fn grid_index_matches_brute_force_on_fine_flat_mesh() {
    let n = 141;
    let m = height_mesh(n, 3.3e-4, |_, _| 0.0);
    let touched = grid_matches_brute_force(&m, n as f64 * 3.3e-4, 1.5e-3, &mut lcg(12345));
    assert!(
        (1000..2900).contains(&touched),
        "spheres touching the surface: {touched} (some must touch, some not)"
    );
}
