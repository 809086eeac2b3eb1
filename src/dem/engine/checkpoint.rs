//! Checkpoints: the whole state of a run between two steps, as bytes, and a run made again
//! from them. Everything the next step reads is saved as it is, bit for bit — bodies,
//! spheres, the pair list with its contact histories and the counts of the last step, the
//! factories' generators, the settle clock, the snapshots kept so far — so the continued
//! run computes exactly what the uninterrupted one would have, on any thread count. What
//! the scene determines (laws, walls, time step) is built again from the scene and checked
//! against the bytes.

use super::kernels::{PairOut, Rot};
use super::{Block, Body, FactoryState, Pairs, SimError, Simulation, Spheres, WallHist};
use crate::dem::contact::History;
use crate::dem::pack::{pack_struct, Bad, Pack, Reader};
use crate::dem::rng::SplitMix64;
use crate::dem::scene::{RunOptions, Scene};
use crate::dem::snapshot::{BodySnap, Snapshot, SphereSnap};

/// The first bytes of an engine checkpoint, and its layout's version: bump it whenever
/// what is saved changes.
const MAGIC: &[u8; 12] = b"calib-dem\0\0\x01";

pack_struct!(History { xi, roll, bonded });
pack_struct!(PairOut { f, ti, tj });
pack_struct!(WallHist {
    sphere,
    wall,
    feature,
    touched,
    h
});
pack_struct!(Block {
    b0,
    b1,
    s0,
    s1,
    k0,
    k1
});
pack_struct!(SphereSnap {
    centre,
    radius,
    body
});
pack_struct!(BodySnap {
    position,
    velocity,
    angular_velocity,
    mass,
    kind
});
pack_struct!(Snapshot {
    time,
    spheres,
    bodies
});
pack_struct!(Spheres {
    pos_r,
    vel,
    omega,
    body_mass,
    roll_c,
    material,
    body,
    offset,
    at_build,
    at_near,
    skin,
    wall_mask,
});
pack_struct!(Body {
    id,
    template,
    x,
    v,
    q,
    l,
    w,
    mass,
    dt_m,
    half_dt_m,
    inertia,
    inv_inertia,
    rot,
    first,
    count,
    walls,
});
pack_struct!(FactoryState {
    rng,
    inserted,
    done
});

impl Pack for SplitMix64 {
    fn put(&self, w: &mut Vec<u8>) {
        self.state().put(w)
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        Ok(SplitMix64::new(u64::get(r)?))
    }
}

impl Pack for Rot {
    fn put(&self, w: &mut Vec<u8>) {
        match *self {
            Rot::Point => 0u8.put(w),
            Rot::Iso => 1u8.put(w),
            Rot::Axi { axis, inv_t, d } => {
                2u8.put(w);
                (axis, (inv_t, d)).put(w)
            }
            Rot::General => 3u8.put(w),
        }
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        Ok(match u8::get(r)? {
            0 => Rot::Point,
            1 => Rot::Iso,
            2 => {
                let (axis, (inv_t, d)) = <(usize, (f64, f64))>::get(r)?;
                Rot::Axi { axis, inv_t, d }
            }
            3 => Rot::General,
            t => return Err(Bad(format!("{t} is not a rotation kind"))),
        })
    }
}

pack_struct!(Pairs {
    i,
    j,
    cross_start,
    out,
    intra_out,
    hist,
    consts,
    group,
    group_count,
    group_next,
    active,
    jstart,
    jlist,
    intra,
    cross0,
    blocks,
    near_k,
    near_i,
    near_j,
});

/// What the checkpoint must agree on with the simulation it is restored into: the
/// SHA-256 of the scene's `Debug` text (every field of it), the time step's and the
/// snapshot interval's bits, and the saved types' sizes.
type Fixed = ([u8; 32], u64, Option<u64>, [usize; 9]);

/// The sizes of the saved types: a field added to one of them (without a new `MAGIC`)
/// makes the checkpoints of before refused rather than misread.
const LAYOUT: [usize; 9] = {
    use std::mem::size_of;
    [
        size_of::<Body>(),
        size_of::<Spheres>(),
        size_of::<Pairs>(),
        size_of::<History>(),
        size_of::<WallHist>(),
        size_of::<FactoryState>(),
        size_of::<PairOut>(),
        size_of::<Block>(),
        size_of::<Rot>(),
    ]
};

impl Simulation {
    /// What the scene fixes, written first and compared on resuming: a checkpoint of
    /// another scene (or of a scene whose time step came out otherwise) is refused.
    fn fixed(&self) -> Fixed {
        let scene = *self.fingerprint.get_or_init(|| {
            use sha2::{Digest, Sha256};
            Sha256::digest(format!("{:?}", self.scene).as_bytes()).into()
        });
        (
            scene,
            self.p.dt.to_bits(),
            self.snapshot_every.map(f64::to_bits),
            LAYOUT,
        )
    }

    /// The run's state between two steps, as bytes (see the module's note). Taking it
    /// changes nothing in the run.
    pub fn checkpoint(&self) -> Vec<u8> {
        let mut w = Vec::with_capacity(64 + 200 * self.sph.pos_r.len());
        w.extend_from_slice(MAGIC);
        self.fixed().put(&mut w);
        (self.time, self.steps, &self.bodies, &self.sph).put(&mut w);
        (&self.pairs, &self.acc, self.need_rebuild, self.need_near).put(&mut w);
        (self.near_skin, self.rebuilds, &self.factories).put(&mut w);
        (
            self.created_mass,
            self.next_id,
            self.settle_since,
            self.settled,
        )
            .put(&mut w);
        (&self.removed_map, &self.snaps, self.next_snap).put(&mut w);
        w
    }

    /// The simulation of `scene` continued from `bytes` ([`Simulation::checkpoint`] of a
    /// run of the same scene): its next step is the one the checkpointed run would have
    /// taken next. `opts` may name another thread count (the results do not depend on
    /// it); its seed and snapshot interval must be the run's.
    pub fn from_checkpoint(
        scene: &Scene,
        opts: &RunOptions,
        bytes: &[u8],
    ) -> Result<Simulation, SimError> {
        let mut sim = Simulation::new(scene, opts)?;
        sim.restore(bytes)
            .map_err(|Bad(why)| SimError::Checkpoint(why))?;
        Ok(sim)
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), Bad> {
        let head = bytes
            .get(..MAGIC.len())
            .ok_or_else(|| Bad("too short to be a checkpoint".into()))?;
        if head != MAGIC {
            return Err(Bad("not a checkpoint of this engine's layout".into()));
        }
        let mut r = Reader::new(&bytes[MAGIC.len()..]);
        let (scene, dt, every, layout): Fixed = Pack::get(&mut r)?;
        let here = self.fixed();
        let other = if layout != here.3 {
            Some("written by a calib whose engine keeps other state (another build)")
        } else if scene != here.0 {
            Some("a checkpoint of another scene")
        } else if (dt, every) != (here.1, here.2) {
            Some("a checkpoint of another time step or snapshot interval")
        } else {
            None
        };
        if let Some(why) = other {
            return Err(Bad(why.into()));
        }
        (self.time, self.steps, self.bodies, self.sph) = Pack::get(&mut r)?;
        (self.pairs, self.acc, self.need_rebuild, self.need_near) = Pack::get(&mut r)?;
        (self.near_skin, self.rebuilds, self.factories) = Pack::get(&mut r)?;
        (
            self.created_mass,
            self.next_id,
            self.settle_since,
            self.settled,
        ) = Pack::get(&mut r)?;
        (self.removed_map, self.snaps, self.next_snap) = Pack::get(&mut r)?;
        r.finish()?;
        self.consistent()?;
        self.resumed = true;
        self.body_cuts = (None, Vec::new());
        self.update_walls();
        Ok(())
    }

    /// The lengths that index one another agree (so a damaged checkpoint that still
    /// decodes cannot index out of bounds).
    fn consistent(&self) -> Result<(), Bad> {
        let ns = self.sph.pos_r.len();
        let s = &self.sph;
        let lens = [
            s.vel.len(),
            s.omega.len(),
            s.body_mass.len(),
            s.roll_c.len(),
            s.material.len(),
            s.body.len(),
            s.offset.len(),
            s.at_build.len(),
            s.skin.len(),
            s.wall_mask.len(),
        ];
        let spheres_ok = lens.iter().all(|&n| n == ns)
            && s.body.iter().all(|&b| (b as usize) < self.bodies.len())
            && s.material.iter().all(|&m| (m as usize) < self.p.nmat);
        let bodies_ok = self.bodies.iter().all(|b| {
            (b.template as usize) < self.props.len()
                && (b.first as usize + b.count as usize) <= ns
                && b.walls.iter().all(|h| (h.wall as usize) < self.walls.len())
        });
        let p = &self.pairs;
        let np = p.i.len();
        let pairs_ok = p.j.len() == np
            && p.hist.len() == np
            && p.active.len() == np
            && p.group.len() == np
            && p.consts.len() == np
            && p.cross0 <= np
            && p.i
                .iter()
                .chain(&p.j)
                .all(|&k| (k as usize) < ns || self.need_rebuild)
            && p.group_next.len() == p.group_count.len();
        let factories_ok = self
            .factories
            .iter()
            .zip(&self.scene.factories)
            .all(|(st, f)| st.inserted.len() == f.items.len());
        if spheres_ok && bodies_ok && pairs_ok && factories_ok {
            Ok(())
        } else {
            Err(Bad("its arrays disagree with one another (damaged)".into()))
        }
    }
}
