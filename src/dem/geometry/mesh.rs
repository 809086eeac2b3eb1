//! Triangle-mesh walls from STL bytes (binary or ASCII), with a uniform grid over the
//! triangles so a sphere query only visits the triangles near it.

use super::resolve::{push_contact, resolve};
use super::{Surface, Vec3, WallContact};
use thiserror::Error;

/// Why STL bytes could not become a mesh.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum StlError {
    #[error("STL truncated: {expected} bytes expected, {found} present")]
    Truncated { expected: usize, found: usize },
    #[error("binary STL declares {count} triangles but holds {len} bytes (expected {expected})")]
    BadCount {
        count: u32,
        len: usize,
        expected: usize,
    },
    #[error("ASCII STL line {line}: {message}")]
    Ascii { line: usize, message: String },
    #[error("triangle {triangle} has a non-finite vertex")]
    NonFinite { triangle: usize },
    #[error("scale must be finite and > 0 (got {0})")]
    BadScale(f64),
    #[error("the mesh has no (non-degenerate) triangles")]
    Empty,
    #[error("too many triangles ({0}); at most 2^31 − 1")]
    TooMany(usize),
}

/// Which part of a triangle a closest point lies on (Ericson, Real-Time Collision
/// Detection §5.1.5: vertex, edge or face Voronoi region).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TriRegion {
    VertexA,
    VertexB,
    VertexC,
    EdgeAB,
    EdgeBC,
    EdgeCA,
    Face,
}

/// Closest point of triangle (`a`, `b`, `c`) to `p` and the region it lies in
/// (Ericson §5.1.5). The triangle must not be degenerate.
pub fn closest_point_on_triangle(p: &Vec3, a: &Vec3, b: &Vec3, c: &Vec3) -> (Vec3, TriRegion) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (*a, TriRegion::VertexA);
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (*b, TriRegion::VertexB);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, TriRegion::EdgeAB);
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (*c, TriRegion::VertexC);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, TriRegion::EdgeCA);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, TriRegion::EdgeBC);
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (a + ab * v + ac * w, TriRegion::Face)
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Tri {
    v: [Vec3; 3],
    /// Unit normal from the winding (right-hand rule).
    n: Vec3,
    lo: Vec3,
    hi: Vec3,
    /// Index of the triangle in the input (the contact feature id).
    id: u32,
}

impl Tri {
    #[inline]
    fn closest(&self, q: &Vec3) -> Vec3 {
        match closest_point_on_triangle(q, &self.v[0], &self.v[1], &self.v[2]) {
            // Project along the unit normal: exact in-plane position, so the contact
            // normal is the face normal to rounding even for a centre near the face.
            (_, TriRegion::Face) => q - self.n * self.n.dot(&(q - self.v[0])),
            (p, _) => p,
        }
    }

    /// The closest point to `q` when `q` lies within 2 `tol` of the triangle's box, else
    /// a vertex (farther than `tol` from `q`, as the closest point is): all that
    /// `resolve` asks of a feature it tests `q` against, without the closest-point work
    /// for the triangles nowhere near.
    #[inline]
    fn closest_if_near(&self, q: &Vec3, tol: f64) -> Vec3 {
        let m = 2.0 * tol;
        if (0..3).any(|k| q[k] < self.lo[k] - m || q[k] > self.hi[k] + m) {
            self.v[0]
        } else {
            self.closest(q)
        }
    }
}

/// A triangle mesh wall (thin, two-sided). Contact features are the triangles' indices
/// in the input; a touch at an edge or vertex shared by several triangles is reported
/// once.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    tris: Vec<Tri>,
    lo: Vec3,
    hi: Vec3,
    tol: f64,
    // Uniform grid: cell (i, j, k) holds items[start[c]..start[c + 1]],
    // c = i + dims[0] (j + dims[1] k).
    cell: f64,
    dims: [usize; 3],
    start: Vec<u32>,
    items: Vec<u32>,
    /// Per triangle: the cell of its box's low corner (where a query visits it first).
    first: Vec<[usize; 3]>,
    /// Per cell: the union of its triangles' boxes (low corner, high corner), so a query
    /// skips the cells whose triangles are all out of reach (a sphere on a fine flat mesh
    /// spans dozens of cells of which a few hold triangles near its contact).
    cell_box: Vec<[Vec3; 2]>,
}

/// Squared distance from `c` to the box `lo`..`hi` (0 inside).
#[inline(always)]
fn box_dist2(c: &Vec3, lo: &Vec3, hi: &Vec3) -> f64 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let e = (lo[k] - c[k]).max(c[k] - hi[k]).max(0.0);
        d2 += e * e;
    }
    d2
}

impl Mesh {
    /// Parse STL bytes (binary or ASCII, detected), multiplying coordinates by `scale`
    /// (e.g. 0.001 for a model in mm).
    pub fn from_stl(bytes: &[u8], scale: f64) -> Result<Mesh, StlError> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(StlError::BadScale(scale));
        }
        let raw = parse_stl(bytes)?;
        let tris = raw
            .iter()
            .map(|t| t.map(|v| Vec3::new(v[0] as f64, v[1] as f64, v[2] as f64) * scale))
            .collect();
        Mesh::from_triangles(tris)
    }

    /// Build a mesh from triangles (world units). Degenerate (zero-area) triangles are
    /// dropped; feature ids stay the input indices.
    pub fn from_triangles(input: Vec<[Vec3; 3]>) -> Result<Mesh, StlError> {
        if input.len() >= (1 << 31) {
            return Err(StlError::TooMany(input.len()));
        }
        let mut tris = Vec::with_capacity(input.len());
        for (i, v) in input.into_iter().enumerate() {
            if !v.iter().all(|p| p.iter().all(|x| x.is_finite())) {
                return Err(StlError::NonFinite { triangle: i });
            }
            let cross = (v[1] - v[0]).cross(&(v[2] - v[0]));
            let scale2 = (v[1] - v[0])
                .norm_squared()
                .max((v[2] - v[0]).norm_squared());
            let area2 = cross.norm();
            if !area2.is_finite() || area2 <= 1e-12 * scale2 {
                continue;
            }
            let lo = v[0].inf(&v[1]).inf(&v[2]);
            let hi = v[0].sup(&v[1]).sup(&v[2]);
            tris.push(Tri {
                v,
                n: cross / area2,
                lo,
                hi,
                id: i as u32,
            });
        }
        if tris.is_empty() {
            return Err(StlError::Empty);
        }
        let (mut lo, mut hi) = (tris[0].lo, tris[0].hi);
        for t in &tris {
            lo = lo.inf(&t.lo);
            hi = hi.sup(&t.hi);
        }
        let ext = hi - lo;
        let tol = 1e-9 * (1.0 + ext.norm());
        // Cell size: the mean triangle extent, coarsened until the grid has at most
        // ~8 cells per triangle.
        let mean: f64 = tris.iter().map(|t| (t.hi - t.lo).max()).sum::<f64>() / tris.len() as f64;
        let mut cell = mean.max(ext.max() / 1024.0).max(tol);
        let limit = 8 * tris.len() + 64;
        let dims = loop {
            let d = [0, 1, 2].map(|k| ((ext[k] / cell).floor() as usize + 1).max(1));
            let n = d[0].saturating_mul(d[1]).saturating_mul(d[2]);
            if n <= limit {
                break d;
            }
            cell *= 1.25 * (n as f64 / limit as f64).cbrt();
        };
        let mut mesh = Mesh {
            tris,
            lo,
            hi,
            tol,
            cell,
            dims,
            start: Vec::new(),
            items: Vec::new(),
            first: Vec::new(),
            cell_box: Vec::new(),
        };
        mesh.fill_grid();
        Ok(mesh)
    }

    /// Number of (non-degenerate) triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// Triangle vertices (in input order of the kept triangles) and their winding normals.
    pub fn triangles(&self) -> impl Iterator<Item = ([Vec3; 3], Vec3)> + '_ {
        self.tris.iter().map(|t| (t.v, t.n))
    }

    /// [`Surface::contacts`] without the grid: every triangle is tested, in input order.
    /// The reference the grid is tested against (`tests/geom_mesh.rs`); O(triangles).
    pub fn contacts_brute_force(
        &self,
        c: &Vec3,
        radius: f64,
        reach: f64,
        out: &mut Vec<WallContact>,
    ) {
        let start = out.len();
        for (t, tri) in self.tris.iter().enumerate() {
            let p = tri.closest(c);
            let fallback = if (c - p).dot(&tri.n) >= 0.0 {
                tri.n
            } else {
                -tri.n
            };
            push_contact(c, p, fallback, radius, reach, t as u32, out);
        }
        resolve(out, start, self.tol, |f, q| {
            self.tris[f as usize].closest_if_near(q, self.tol)
        });
        for w in &mut out[start..] {
            w.feature = self.tris[w.feature as usize].id;
        }
    }

    #[inline]
    fn cell_of(&self, x: f64, k: usize) -> usize {
        let f = ((x - self.lo[k]) / self.cell).floor();
        if f <= 0.0 {
            0
        } else {
            (f as usize).min(self.dims[k] - 1)
        }
    }

    #[inline]
    fn cell_range(&self, lo: &Vec3, hi: &Vec3) -> ([usize; 3], [usize; 3]) {
        (
            [0, 1, 2].map(|k| self.cell_of(lo[k], k)),
            [0, 1, 2].map(|k| self.cell_of(hi[k], k)),
        )
    }

    #[inline]
    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    fn fill_grid(&mut self) {
        let n_cells = self.dims[0] * self.dims[1] * self.dims[2];
        let mut count = vec![0u32; n_cells + 1];
        let ranges: Vec<_> = self
            .tris
            .iter()
            .map(|t| self.cell_range(&t.lo, &t.hi))
            .collect();
        let each = |f: &mut dyn FnMut(usize, usize)| {
            for (t, (a, b)) in ranges.iter().enumerate() {
                for k in a[2]..=b[2] {
                    for j in a[1]..=b[1] {
                        for i in a[0]..=b[0] {
                            f(t, self.index(i, j, k));
                        }
                    }
                }
            }
        };
        each(&mut |_, c| count[c + 1] += 1);
        for c in 0..n_cells {
            count[c + 1] += count[c];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; count[n_cells] as usize];
        each(&mut |t, c| {
            items[fill[c] as usize] = t as u32;
            fill[c] += 1;
        });
        let inf = Vec3::repeat(f64::INFINITY);
        self.cell_box = (0..n_cells)
            .map(|c| {
                items[count[c] as usize..count[c + 1] as usize].iter().fold(
                    [inf, -inf],
                    |[lo, hi], &t| {
                        let tri = &self.tris[t as usize];
                        [lo.inf(&tri.lo), hi.sup(&tri.hi)]
                    },
                )
            })
            .collect();
        self.start = count;
        self.items = items;
        self.first = ranges.iter().map(|r| r.0).collect();
    }
}

impl Mesh {
    /// Calls `f(t, triangle)` for each triangle that may lie within `range` of `c` (each
    /// once, in grid order) until `f` returns true; returns whether one did.
    #[inline]
    fn near_triangles(&self, c: &Vec3, range: f64, mut f: impl FnMut(u32, &Tri) -> bool) -> bool {
        let (qlo, qhi) = (c.add_scalar(-range), c.add_scalar(range));
        if (0..3).any(|k| qhi[k] < self.lo[k] - self.tol || qlo[k] > self.hi[k] + self.tol) {
            return false;
        }
        // A triangle (or a cell's triangles) whose box, or plane, is farther than `range`
        // from the centre cannot report a contact (its closest point lies in its box and
        // on its plane); `tol` keeps the test conservative against rounding, so the
        // contacts are exactly those of testing every triangle in the query box.
        let lim = range + self.tol;
        let lim2 = lim * lim;
        let (a, b) = self.cell_range(&qlo, &qhi);
        for k in a[2]..=b[2] {
            for j in a[1]..=b[1] {
                for i in a[0]..=b[0] {
                    let cell = self.index(i, j, k);
                    let items =
                        &self.items[self.start[cell] as usize..self.start[cell + 1] as usize];
                    if items.is_empty() {
                        continue;
                    }
                    let [blo, bhi] = &self.cell_box[cell];
                    if box_dist2(c, blo, bhi) > lim2 {
                        continue;
                    }
                    for &t in items {
                        let tri = &self.tris[t as usize];
                        if (0..3).any(|m| tri.hi[m] < qlo[m] || tri.lo[m] > qhi[m]) {
                            continue;
                        }
                        if box_dist2(c, &tri.lo, &tri.hi) > lim2
                            || tri.n.dot(&(c - tri.v[0])).abs() > lim
                        {
                            continue;
                        }
                        // Visit a triangle only in the first cell it shares with the query.
                        let fc = &self.first[t as usize];
                        let first = [fc[0].max(a[0]), fc[1].max(a[1]), fc[2].max(a[2])];
                        if first != [i, j, k] {
                            continue;
                        }
                        if f(t, tri) {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }
}

impl Surface for Mesh {
    fn contacts(&self, c: &Vec3, radius: f64, reach: f64, out: &mut Vec<WallContact>) {
        let start = out.len();
        self.near_triangles(c, radius + reach, |t, tri| {
            let p = tri.closest(c);
            let fallback = if (c - p).dot(&tri.n) >= 0.0 {
                tri.n
            } else {
                -tri.n
            };
            push_contact(c, p, fallback, radius, reach, t, out);
            false
        });
        resolve(out, start, self.tol, |f, q| {
            self.tris[f as usize].closest_if_near(q, self.tol)
        });
        for w in &mut out[start..] {
            w.feature = self.tris[w.feature as usize].id;
        }
    }
    /// Whether any triangle is within reach, without resolving the contacts (the nearest
    /// one always survives `resolve`, so this is `contacts` non-empty).
    fn touches(&self, c: &Vec3, radius: f64, reach: f64) -> bool {
        self.near_triangles(c, radius + reach, |_, tri| {
            radius - (c - tri.closest(c)).norm() > -reach
        })
    }
    fn bounds(&self) -> (Vec3, Vec3) {
        (self.lo, self.hi)
    }
}

/// Triangles of an STL file, single precision as stored.
type RawTri = [[f32; 3]; 3];

fn parse_stl(bytes: &[u8]) -> Result<Vec<RawTri>, StlError> {
    let binary_len = |n: u32| 84usize.saturating_add((n as usize).saturating_mul(50));
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]);
        if binary_len(n) == bytes.len() {
            return parse_binary(bytes, n);
        }
    }
    let text_start = bytes
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .unwrap_or(bytes.len());
    if bytes[text_start..].starts_with(b"solid") {
        if let Ok(text) = std::str::from_utf8(bytes) {
            match parse_ascii(text) {
                Ok(t) => return Ok(t),
                // Text that looks like an ASCII STL: its own error; otherwise (a binary
                // header starting with "solid"), the binary error below.
                Err(e) if text.contains("facet") => return Err(e),
                Err(_) => {}
            }
        }
    }
    if bytes.len() < 84 {
        return Err(StlError::Truncated {
            expected: 84,
            found: bytes.len(),
        });
    }
    let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]);
    let expected = binary_len(n);
    if expected > bytes.len() {
        Err(StlError::Truncated {
            expected,
            found: bytes.len(),
        })
    } else {
        Err(StlError::BadCount {
            count: n,
            len: bytes.len(),
            expected,
        })
    }
}

fn parse_binary(bytes: &[u8], n: u32) -> Result<Vec<RawTri>, StlError> {
    let f = |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    (0..n as usize)
        .map(|t| {
            let base = 84 + 50 * t + 12; // skip the stored normal
            let tri: RawTri = [0, 1, 2].map(|v| [0, 1, 2].map(|k| f(base + 12 * v + 4 * k)));
            if tri.iter().flatten().all(|x| x.is_finite()) {
                Ok(tri)
            } else {
                Err(StlError::NonFinite { triangle: t })
            }
        })
        .collect()
}

fn parse_ascii(text: &str) -> Result<Vec<RawTri>, StlError> {
    let err = |line: usize, message: &str| StlError::Ascii {
        line: line + 1,
        message: message.to_string(),
    };
    let mut tris = Vec::new();
    let mut verts: Vec<[f32; 3]> = Vec::with_capacity(3);
    let mut in_facet = false;
    let mut ended = false;
    for (ln, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        let Some(key) = words.next() else { continue };
        match key {
            "solid" if ln == 0 || tris.is_empty() && !in_facet => {}
            "facet" => {
                if in_facet {
                    return Err(err(ln, "facet inside a facet"));
                }
                in_facet = true;
                verts.clear();
            }
            "outer" | "endloop" => {
                if !in_facet {
                    return Err(err(ln, "loop outside a facet"));
                }
            }
            "vertex" => {
                if !in_facet {
                    return Err(err(ln, "vertex outside a facet"));
                }
                if verts.len() == 3 {
                    return Err(err(ln, "more than 3 vertices in a facet"));
                }
                let mut v = [0f32; 3];
                for x in &mut v {
                    let w = words
                        .next()
                        .ok_or_else(|| err(ln, "vertex needs 3 numbers"))?;
                    *x = w
                        .parse::<f32>()
                        .map_err(|_| err(ln, &format!("`{w}` is not a number")))?;
                }
                if !v.iter().all(|x| x.is_finite()) {
                    return Err(StlError::NonFinite {
                        triangle: tris.len(),
                    });
                }
                verts.push(v);
            }
            "endfacet" => {
                if !in_facet || verts.len() != 3 {
                    return Err(err(ln, "a facet needs exactly 3 vertices"));
                }
                tris.push([verts[0], verts[1], verts[2]]);
                in_facet = false;
            }
            "endsolid" => {
                if in_facet {
                    return Err(err(ln, "endsolid inside a facet"));
                }
                ended = true;
                break;
            }
            other => return Err(err(ln, &format!("unexpected `{other}`"))),
        }
    }
    if !ended {
        return Err(StlError::Ascii {
            line: text.lines().count(),
            message: "truncated: no `endsolid`".to_string(),
        });
    }
    Ok(tris)
}
