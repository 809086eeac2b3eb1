//! Neighbour lists: the cell grid, the Verlet pair list in neighbour blocks, the carry-over
//! of contact history, body-pair groups, wall candidates and the periodic spatial sort.

use super::*;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::atomic::AtomicU32;

/// Spheres per task of the neighbour search.
const NEIGHBOUR_RUN: usize = 256;

/// The multiplicative hash of rustc's `FxHasher` (no SipHash: the keys are body indices,
/// not attacker-chosen). Deterministic: it has no random seed.
#[derive(Default)]
struct FxHasher(u64);

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

impl Simulation {
    // ----------------------------------------------------------------- neighbours

    pub(super) fn rebuild(&mut self) {
        self.rebuilds += 1;
        self.need_rebuild = false;
        let ns = self.sph.pos_r.len();
        // Grid over the spheres' bounding box.
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &self.sph.pos_r {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let mut h = self.cell;
        let cap = (8 * ns + 4096) as f64;
        let dims_for = |h: f64| -> [usize; 3] {
            [0, 1, 2].map(|d| {
                if ns == 0 {
                    1
                } else {
                    ((hi[d] - lo[d]) / h).floor() as usize + 1
                }
            })
        };
        let mut dims = dims_for(h);
        while (dims[0] as f64) * (dims[1] as f64) * (dims[2] as f64) > cap {
            h *= 1.5;
            dims = dims_for(h);
        }
        // Periodic spatial sort of bodies along a Morton (Z-order) curve of the cells:
        // cache-friendly, and contiguous index ranges (the neighbour blocks) are compact
        // regions, so few pairs cross blocks.
        let morton_of = |p: &[f64; 4]| -> usize {
            let c = [0, 1, 2].map(|d| (((p[d] - lo[d]) / h) as usize).min(dims[d] - 1));
            morton3(c[0] as u64, c[1] as u64, c[2] as u64) as usize
        };
        // Spheres removed since the last rebuild: their pairs' indices moved.
        let removed = self.removed_map.take().map(|mut m| {
            m.resize(ns, u32::MAX);
            m
        });
        let mut old_of_new: Option<Vec<u32>> = removed.clone();
        if ns > 0 && (self.rebuilds % SORT_EVERY == 1) {
            let sorted = self.spatial_sort(&morton_of);
            old_of_new = Some(match &removed {
                Some(m) => sorted.iter().map(|&k| m[k as usize]).collect(),
                None => sorted,
            });
        }
        // The search grid. Its cells stay at the nominal size whatever the spheres' box: a
        // dense table of cells when the box holds at most `cap` of them, else a dense table
        // of rows (y, z) whose spheres are sorted by their x cell (a short binary search per
        // row: the sugarcane funnel's tall box), else the occupied cells only, as sorted keys
        // (a particle metres from the rest). A coarsened dense table is left for a box
        // beyond any key. The candidates found are the same with every index (each is
        // tested by its distance, and each sphere's list is sorted), so the pair list,
        // hence every result, does not depend on the choice; only the Morton sort above
        // uses `h`.
        let nominal = dims_for(self.cell);
        let cells3 = (nominal[0] as f64) * (nominal[1] as f64) * (nominal[2] as f64);
        let rows = (nominal[1] as f64) * (nominal[2] as f64);
        let kind = match self.cells {
            CellIndex::Auto if cells3 <= cap => CellIndex::Dense,
            CellIndex::Auto if rows <= cap => CellIndex::Rows,
            CellIndex::Auto => CellIndex::Sparse,
            CellIndex::Rows if rows > cap => CellIndex::Sparse,
            k => k,
        };
        let (kind, h, dims) = match kind {
            CellIndex::Dense | CellIndex::Auto => (CellIndex::Dense, h, dims),
            // a box beyond any key: the coarse dense grid
            _ if cells3 >= 1e18 => (CellIndex::Dense, h, dims),
            k => (k, self.cell, nominal),
        };
        let cell_of = |p: &[f64; 4]| -> [usize; 3] {
            [0, 1, 2].map(|d| (((p[d] - lo[d]) / h) as usize).min(dims[d] - 1))
        };
        // below 1e18 cells: a key fits a u64
        let key_of = |p: &[f64; 4]| -> u64 {
            let c = cell_of(p).map(|c| c as u64);
            (c[2] * dims[1] as u64 + c[1]) * dims[0] as u64 + c[0]
        };
        let (citems, index) = match kind {
            CellIndex::Sparse => {
                let mut keyed: Vec<(u64, u32)> = (0..ns)
                    .map(|s| (key_of(&self.sph.pos_r[s]), s as u32))
                    .collect();
                keyed.sort_unstable();
                let (keys, items): (Vec<u64>, Vec<u32>) = keyed.into_iter().unzip();
                (items, Cells::Sparse { keys, nx: dims[0] })
            }
            CellIndex::Rows => {
                let row_x: Vec<(usize, u64)> = self
                    .sph
                    .pos_r
                    .iter()
                    .map(|p| {
                        let c = cell_of(p);
                        (c[2] * dims[1] + c[1], c[0] as u64)
                    })
                    .collect();
                let start = counting_sort(&row_x, dims[1] * dims[2], |&(r, _)| r);
                let mut order = start.items;
                // within a row, by x cell
                for r in 0..dims[1] * dims[2] {
                    let seg = &mut order[start.start[r] as usize..start.start[r + 1] as usize];
                    if seg.len() > 1 {
                        seg.sort_unstable_by_key(|&s| (row_x[s as usize].1, s));
                    }
                }
                let x = order.iter().map(|&s| row_x[s as usize].1).collect();
                (
                    order,
                    Cells::Rows {
                        start: start.start,
                        x,
                    },
                )
            }
            _ => {
                let cells: Vec<usize> = self.sph.pos_r.iter().map(|p| key_of(p) as usize).collect();
                let sorted = counting_sort(&cells, dims[0] * dims[1] * dims[2], |&c| c);
                (
                    sorted.items,
                    Cells::Dense {
                        start: sorted.start,
                        nx: dims[0],
                    },
                )
            }
        };
        let index = &index;
        let citems = &citems;
        // Each sphere's skin covers what it travels in about SKIN_STEPS steps at its
        // present speed, within [the scene's skin, SKIN_CAP_RADII · r_max]: a pair is a
        // candidate within r_i + r_j + (s_i + s_j)/2, and the lists are rebuilt when any
        // sphere has moved half its own skin, so no contact is missed whatever the skins.
        // Fast spheres (a falling stream) get wide skins and the packed bed narrow ones:
        // one skin for all rebuilt every few steps while anything fell fast.
        let (dt, s_lo) = (self.p.dt, self.skin);
        let s_hi = (SKIN_CAP_RADII * self.r_max).max(s_lo);
        self.sph.skin = self
            .sph
            .vel
            .iter()
            .map(|v| {
                let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                (2.0 * SKIN_STEPS * speed * dt).clamp(s_lo, s_hi)
            })
            .collect();
        let s_max = self.sph.skin.iter().copied().fold(s_lo, f64::max);
        let sskin = &self.sph.skin;
        let gap = self.p.gap;
        let reach_extra = self.r_max + 0.5 * s_max + gap;
        let pr = &self.sph.pos_r;
        let sbody = &self.sph.body;
        // The candidate pairs of sphere i (another body, within the cut) found from its
        // side: a half stencil, the cells after its own in key order (z, y, x) and, in its
        // own cell, the spheres after it. Every pair is found exactly once, from the sphere
        // in the earlier cell: the cut is symmetric (the same sums either way) and each
        // sphere's reach covers every cut it is part of. The rows' spans depend on the
        // sphere's cells alone: consecutive spheres (in Morton order, mostly in one cell)
        // reuse them. A pair is kept as (lower index, higher index) in one u64.
        let near = |i: usize, out: &mut Vec<u64>, memo: &mut Spans| {
            let a = pr[i];
            let reach = a[3] + 0.5 * sskin[i] + reach_extra;
            let c0 = [0, 1, 2]
                .map(|d| (((a[d] - reach - lo[d]) / h).floor().max(0.0) as usize).min(dims[d] - 1));
            let c1 = [0, 1, 2]
                .map(|d| (((a[d] + reach - lo[d]) / h).floor().max(0.0) as usize).min(dims[d] - 1));
            let own = cell_of(&a);
            if memo.range != Some((c0, c1, own)) {
                memo.range = Some((c0, c1, own));
                memo.spans.clear();
                let own_row = own[2] * dims[1] + own[1];
                memo.own = index.span(own_row, own[0], own[0]);
                for cz in own[2]..=c1[2] {
                    let y0 = if cz == own[2] { own[1] } else { c0[1] };
                    for cy in y0..=c1[1] {
                        let row = cz * dims[1] + cy;
                        if row == own_row {
                            if own[0] < c1[0] {
                                memo.spans.push(index.span(row, own[0] + 1, c1[0]));
                            }
                        } else {
                            memo.spans.push(index.span(row, c0[0], c1[0]));
                        }
                    }
                }
            }
            let mut test = |j: usize| {
                if sbody[j] == sbody[i] {
                    return;
                }
                let b = pr[j];
                let (dx, dy, dz) = (b[0] - a[0], b[1] - a[1], b[2] - a[2]);
                let cut = a[3] + b[3] + 0.5 * (sskin[i] + sskin[j]) + gap;
                if dx * dx + dy * dy + dz * dz < cut * cut {
                    let (p, q) = (i.min(j) as u64, i.max(j) as u64);
                    out.push(p << 32 | q);
                }
            };
            let (o0, o1) = memo.own;
            for &j in &citems[o0..o1] {
                if j as usize > i {
                    test(j as usize);
                }
            }
            for &(s0, s1) in &memo.spans {
                for &j in &citems[s0..s1] {
                    test(j as usize);
                }
            }
        };
        // One flat list: spheres in runs of NEIGHBOUR_RUN, each run filling its own flat
        // vector of pairs, which are then put in order of their lower sphere (a counting
        // sort) and each sphere's partners sorted. The result depends on the spheres
        // alone, not on the threads.
        let run = |r: usize| -> Vec<u64> {
            let (i0, i1) = (r * NEIGHBOUR_RUN, ((r + 1) * NEIGHBOUR_RUN).min(ns));
            let mut items = Vec::with_capacity(8 * (i1 - i0));
            let mut memo = Spans::default();
            for i in i0..i1 {
                near(i, &mut items, &mut memo);
            }
            items
        };
        let nruns = ns.div_ceil(NEIGHBOUR_RUN);
        let runs: Vec<Vec<u64>> = if self.threads == 1 {
            (0..nruns).map(run).collect()
        } else {
            (0..nruns).into_par_iter().map(run).collect()
        };
        let mut nstart = vec![0u32; ns + 1];
        for &pq in runs.iter().flatten() {
            nstart[(pq >> 32) as usize + 1] += 1;
        }
        for k in 0..ns {
            nstart[k + 1] += nstart[k];
        }
        let mut fill = nstart.clone();
        let mut nlist = vec![0u32; nstart[ns] as usize];
        for &pq in runs.iter().flatten() {
            let p = (pq >> 32) as usize;
            nlist[fill[p] as usize] = pq as u32;
            fill[p] += 1;
        }
        for k in 0..ns {
            let l = &mut nlist[nstart[k] as usize..nstart[k + 1] as usize];
            if l.len() > 1 {
                l.sort_unstable();
            }
        }
        let list = |i: usize| &nlist[nstart[i] as usize..nstart[i + 1] as usize];
        // Blocks: contiguous runs of bodies (and their spheres) whose count depends only
        // on the scene size, never on the thread count. Pairs inside a block are summed by
        // scatter in the pair pass; pairs across blocks are stored and gathered.
        let nb = self.bodies.len();
        let nblocks = {
            let want = (ns / self.block_spheres).clamp(1, 16);
            1usize << (usize::BITS - 1 - want.leading_zeros())
        };
        let mut blocks: Vec<Block> = Vec::with_capacity(nblocks);
        {
            let mut b0 = 0;
            for kb in 0..nblocks {
                let target = ns * (kb + 1) / nblocks;
                let mut b1 = b0;
                while b1 < nb && (kb + 1 == nblocks || (self.bodies[b1].first as usize) < target) {
                    b1 += 1;
                }
                if b1 > b0 {
                    let s0 = self.bodies[b0].first as usize;
                    let s1 = if b1 < nb {
                        self.bodies[b1].first as usize
                    } else {
                        ns
                    };
                    blocks.push(Block {
                        b0,
                        b1,
                        s0,
                        s1,
                        k0: 0,
                        k1: 0,
                    });
                }
                b0 = b1;
            }
        }
        // Intra-block pairs block by block (ascending i, j), then cross pairs (ascending i, j).
        let total = nlist.len();
        let mut pi = Vec::with_capacity(total);
        let mut pj = Vec::with_capacity(total);
        let mut seg = vec![[0u32; 2]; ns];
        for blk in blocks.iter_mut() {
            blk.k0 = pi.len();
            for (i, sg) in seg.iter_mut().enumerate().take(blk.s1).skip(blk.s0) {
                sg[0] = pi.len() as u32;
                for &j in list(i).iter().take_while(|&&j| (j as usize) < blk.s1) {
                    pi.push(i as u32);
                    pj.push(j);
                }
                sg[1] = pi.len() as u32;
            }
            blk.k1 = pi.len();
        }
        let kc0 = pi.len();
        let mut pstart = Vec::with_capacity(ns + 1);
        for blk in &blocks {
            for i in blk.s0..blk.s1 {
                pstart.push(pi.len() as u32);
                for &j in list(i).iter().skip_while(|&&j| (j as usize) < blk.s1) {
                    pi.push(i as u32);
                    pj.push(j);
                }
            }
        }
        pstart.push(pi.len() as u32);
        // Carry the contact history over (old pairs of sphere a: its intra segment, then
        // its cross range; both sorted by j).
        let old_start = std::mem::take(&mut self.pairs.cross_start);
        let old_seg = std::mem::take(&mut self.pairs.intra);
        let old_j = std::mem::take(&mut self.pairs.j);
        let old_hist = std::mem::take(&mut self.pairs.hist);
        let lookup = |oi: u32, oj: u32| -> History {
            let (a, b) = if oi < oj { (oi, oj) } else { (oj, oi) };
            let a = a as usize;
            if a + 1 >= old_start.len() || a >= old_seg.len() {
                return History::default();
            }
            for (s0, s1) in [
                (old_seg[a][0] as usize, old_seg[a][1] as usize),
                (old_start[a] as usize, old_start[a + 1] as usize),
            ] {
                if let Ok(k) = old_j[s0..s1].binary_search(&b) {
                    return old_hist[s0 + k];
                }
            }
            History::default()
        };
        let phist: Vec<History> = pi
            .iter()
            .zip(&pj)
            .map(|(&i, &j)| match &old_of_new {
                Some(m) => lookup(m[i as usize], m[j as usize]),
                None => lookup(i, j),
            })
            .collect();
        // Transposed index of the cross pairs: by j, in pair order.
        let mut jstart = vec![0u32; ns + 1];
        for &j in &pj[kc0..] {
            jstart[j as usize + 1] += 1;
        }
        for k in 0..ns {
            jstart[k + 1] += jstart[k];
        }
        let mut fill = jstart.clone();
        let mut jlist = vec![0u32; pj.len() - kc0];
        for (k, &j) in pj.iter().enumerate().skip(kc0) {
            jlist[fill[j as usize] as usize] = k as u32;
            fill[j as usize] += 1;
        }
        self.pairs.out = vec![PairOut::default(); pi.len() - kc0];
        // Flag carried-over histories as active so the pair pass clears them if the pair
        // has separated (their `pout` entries are zero until then).
        self.pairs.active = phist
            .iter()
            .map(|h| u8::from(*h != History::default()))
            .collect();
        self.acc = vec![[0.0; 7]; ns];
        self.pairs.consts = pi
            .iter()
            .zip(&pj)
            .map(|(&i, &j)| {
                let (ri, rj) = (self.sph.pos_r[i as usize][3], self.sph.pos_r[j as usize][3]);
                let (mi, mj) = (
                    self.sph.body_mass[i as usize],
                    self.sph.body_mass[j as usize],
                );
                [ri * rj / (ri + rj), mi * mj / (mi + mj)]
            })
            .collect();
        // Body-pair groups: the sphere pairs of two clumps act in parallel on the same
        // two masses (see `pair_pass`). Numbered by first appearance; the numbering does
        // not change any result (only the count of each group is read).
        {
            let mut map: HashMap<u64, u32, BuildHasherDefault<FxHasher>> = HashMap::default();
            let mut next = 0u32;
            self.pairs.group = pi
                .iter()
                .zip(&pj)
                .map(|(&i, &j)| {
                    let (bi, bj) = (self.sph.body[i as usize], self.sph.body[j as usize]);
                    let single =
                        self.bodies[bi as usize].count == 1 && self.bodies[bj as usize].count == 1;
                    let g = if single {
                        next
                    } else {
                        let key = (u64::from(bi.min(bj)) << 32) | u64::from(bi.max(bj));
                        *map.entry(key).or_insert(next)
                    };
                    if g == next {
                        next += 1;
                    }
                    g
                })
                .collect();
            // Counts of the carried-over contacts; from here on the pair kernel counts.
            self.pairs.group_count = vec![0; next as usize];
            self.pairs.group_next = (0..next).map(|_| AtomicU32::new(0)).collect();
            if (next as usize) < self.pairs.group.len() {
                for (g, &a) in self.pairs.group.iter().zip(&self.pairs.active) {
                    self.pairs.group_count[*g as usize] += u32::from(a);
                }
            }
        }
        self.pairs.i = pi;
        self.pairs.j = pj;
        self.pairs.cross_start = pstart;
        self.pairs.intra = seg;
        self.pairs.cross0 = kc0;
        self.pairs.blocks = blocks;
        self.pairs.hist = phist;
        self.pairs.jstart = jstart;
        self.pairs.jlist = jlist;
        // Wall candidates and build positions.
        let sskin = &self.sph.skin;
        let walls = &self.walls;
        let now = &self.wall_now;
        let mask = |s: usize| -> u64 {
            let p = pr[s];
            let c = Vec3::new(p[0], p[1], p[2]);
            let mut m = 0u64;
            for (k, w) in walls.iter().enumerate() {
                let Some(wn) = now.get(k) else {
                    return u64::MAX;
                };
                if wn.moving {
                    m |= 1 << k;
                    continue;
                }
                let local = wn.rot.inverse() * (c - wn.trans);
                if w.surface.touches(&local, p[3], sskin[s] + gap) {
                    m |= 1 << k;
                }
            }
            m
        };
        self.sph.wall_mask = if self.threads == 1 {
            (0..ns).map(mask).collect()
        } else {
            (0..ns)
                .into_par_iter()
                .with_min_len(256)
                .map(mask)
                .collect()
        };
        self.sph.at_build = self.sph.pos_r.iter().map(|p| [p[0], p[1], p[2]]).collect();
    }

    /// Makes the near list: the listed pairs within r_i + r_j + gap + the near skin
    /// (with 1 % to spare for rounding), in pair order, for the vector kernels. A pair
    /// left out is apart now, so its history is cleared here as the contact test would
    /// (if it was active); and it stays apart until some sphere has moved half the near
    /// skin since (`place` reports it, and the list is made again before the next pair
    /// pass), so the lanes test only these pairs and find the same contacts.
    pub(super) fn build_near(&mut self) {
        self.need_near = false;
        let pr = &self.sph.pos_r;
        self.sph.at_near.clear();
        self.sph
            .at_near
            .extend(pr.iter().map(|p| [p[0], p[1], p[2]]));
        let p = &mut self.pairs;
        p.near_k.clear();
        p.near_i.clear();
        p.near_j.clear();
        if self.kernel == Kernel::Scalar {
            return;
        }
        let reach = self.p.gap + 1.01 * self.near_skin;
        let n = p.i.len();
        // Room for every pair: each is stored at the list's end, which advances past the
        // near ones only (no branch on the test, taken by about half the pairs).
        p.near_k.resize(n + 4, 0);
        p.near_i.resize(n + 4, 0);
        p.near_j.resize(n + 4, 0);
        let m = super::lanes::near_list(
            self.kernel,
            pr,
            (&p.i, &p.j),
            reach,
            (&mut p.hist, &mut p.active),
            (&mut p.near_k, &mut p.near_i, &mut p.near_j),
        );
        p.near_k.truncate(m);
        p.near_i.truncate(m);
        p.near_j.truncate(m);
    }

    /// Reorders bodies (and their sphere blocks) by the grid cell of their first sphere.
    /// Returns, for each new sphere index, its old index.
    fn spatial_sort(&mut self, cell_of: &dyn Fn(&[f64; 4]) -> usize) -> Vec<u32> {
        let mut order: Vec<(usize, u64, usize)> = self
            .bodies
            .iter()
            .enumerate()
            .map(|(k, b)| (cell_of(&self.sph.pos_r[b.first as usize]), b.id, k))
            .collect();
        order.sort_unstable();
        let mut bodies = Vec::with_capacity(self.bodies.len());
        let mut old_of_new = Vec::with_capacity(self.sph.pos_r.len());
        for &(_, _, k) in &order {
            let mut b = self.bodies[k].clone();
            let first = old_of_new.len() as u32;
            for s in b.first..b.first + b.count {
                old_of_new.push(s);
            }
            b.first = first;
            bodies.push(b);
        }
        self.adopt(bodies, &old_of_new);
        old_of_new
    }

    /// Takes `bodies` (reordered or fewer) with their spheres: sphere `k` now is sphere
    /// `old_of_new[k]` before. The rebuild's own arrays (skins, wall masks, build
    /// positions) follow too, so the state is whole until it runs.
    pub(super) fn adopt(&mut self, bodies: Vec<Body>, old_of_new: &[u32]) {
        fn perm<T: Copy>(v: &[T], m: &[u32]) -> Vec<T> {
            m.iter().map(|&o| v[o as usize]).collect()
        }
        let s = &mut self.sph;
        s.pos_r = perm(&s.pos_r, old_of_new);
        s.vel = perm(&s.vel, old_of_new);
        s.omega = perm(&s.omega, old_of_new);
        s.body_mass = perm(&s.body_mass, old_of_new);
        s.roll_c = perm(&s.roll_c, old_of_new);
        s.material = perm(&s.material, old_of_new);
        s.offset = perm(&s.offset, old_of_new);
        s.at_build = perm(&s.at_build, old_of_new);
        s.skin = perm(&s.skin, old_of_new);
        s.wall_mask = perm(&s.wall_mask, old_of_new);
        s.body = bodies
            .iter()
            .enumerate()
            .flat_map(|(k, b)| std::iter::repeat_n(k as u32, b.count as usize))
            .collect();
        self.bodies = bodies;
    }
}

/// Interleaves the low 21 bits of three cell coordinates (Morton / Z-order key).
fn morton3(x: u64, y: u64, z: u64) -> u64 {
    fn spread(mut v: u64) -> u64 {
        v &= 0x1f_ffff;
        v = (v | (v << 32)) & 0x1f_0000_0000_ffff;
        v = (v | (v << 16)) & 0x1f_0000_ff00_00ff;
        v = (v | (v << 8)) & 0x100f_00f0_0f00_f00f;
        v = (v | (v << 4)) & 0x10c3_0c30_c30c_30c3;
        v = (v | (v << 2)) & 0x1249_2492_4924_9249;
        v
    }
    spread(x) | (spread(y) << 1) | (spread(z) << 2)
}

#[cfg(test)]
mod tests {
    use super::morton3;
    #[test]
    fn morton_interleaves_bits() {
        assert_eq!(morton3(1, 0, 0), 1);
        assert_eq!(morton3(0, 1, 0), 2);
        assert_eq!(morton3(0, 0, 1), 4);
        assert_eq!(morton3(3, 0, 0), 9);
        assert_eq!(morton3(0x1f_ffff, 0x1f_ffff, 0x1f_ffff), (1u64 << 63) - 1);
    }
}

/// Which search grid a rebuild uses (the results are the same bits with each).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellIndex {
    /// A dense table of cells when the spheres' box holds at most the cap of them, else a
    /// table of rows when the rows fit the cap, else the occupied cells' keys.
    Auto,
    /// Always a dense table (its cells coarsened until they fit the cap).
    Dense,
    /// A dense table of rows (y, z) of nominal cells, each row's spheres sorted by x cell
    /// (the occupied cells' keys when even the rows do not fit the cap).
    Rows,
    /// Always the occupied cells' keys, at the nominal size.
    Sparse,
}

/// Items sorted by a bucket in `0..n` (stable), with each bucket's first position.
struct Buckets {
    start: Vec<u32>,
    items: Vec<u32>,
}

fn counting_sort<T>(of: &[T], n: usize, bucket: impl Fn(&T) -> usize) -> Buckets {
    let mut start = vec![0u32; n + 1];
    for t in of {
        start[bucket(t) + 1] += 1;
    }
    for k in 0..n {
        start[k + 1] += start[k];
    }
    let mut fill = start.clone();
    let mut items = vec![0u32; of.len()];
    for (s, t) in of.iter().enumerate() {
        let b = bucket(t);
        items[fill[b] as usize] = s as u32;
        fill[b] += 1;
    }
    Buckets { start, items }
}

/// The spheres of a search grid, by cell: the first sphere of each cell (dense), of each
/// row with the x cell of each sorted sphere (rows), or each sphere's cell key in sorted
/// order (sparse).
enum Cells {
    Dense { start: Vec<u32>, nx: usize },
    Rows { start: Vec<u32>, x: Vec<u64> },
    Sparse { keys: Vec<u64>, nx: usize },
}

/// The spans of a sphere's own cell and of the cells after it in its cell range (reused
/// while the cells are the same).
#[derive(Default)]
struct Spans {
    range: Option<([usize; 3], [usize; 3], [usize; 3])>,
    own: (usize, usize),
    spans: Vec<(usize, usize)>,
}

impl Cells {
    /// The range of the sorted spheres in cells `x0 ..= x1` of row `row` (y + z · ny).
    fn span(&self, row: usize, x0: usize, x1: usize) -> (usize, usize) {
        match self {
            Cells::Dense { start, nx } => (
                start[row * nx + x0] as usize,
                start[row * nx + x1 + 1] as usize,
            ),
            Cells::Rows { start, x } => {
                let (a, b) = (start[row] as usize, start[row + 1] as usize);
                let xs = &x[a..b];
                let (x0, x1) = (x0 as u64, x1 as u64);
                (
                    a + xs.partition_point(|&c| c < x0),
                    a + xs.partition_point(|&c| c <= x1),
                )
            }
            Cells::Sparse { keys, nx } => {
                let first = (row * nx + x0) as u64;
                let last = (row * nx + x1) as u64;
                (
                    keys.partition_point(|k| *k < first),
                    keys.partition_point(|k| *k <= last),
                )
            }
        }
    }
}
