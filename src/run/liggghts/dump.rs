//! Reading LIGGGHTS' `dump custom` output back as snapshots.

use super::COLUMNS;
use crate::dem::snapshot::{BodySnap, Snapshot, SphereSnap};

/// The frames of a LIGGGHTS `dump custom` with [`COLUMNS`] as snapshots (time = step × dt);
/// atom type `t` becomes particle kind `t − 1`.
pub fn parse_dump(text: &str, dt: f64) -> Result<Vec<Snapshot>, String> {
    let mut frames = Vec::new();
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        if !line.starts_with("ITEM: TIMESTEP") {
            continue;
        }
        let step: u64 = lines
            .next()
            .and_then(|l| l.trim().parse().ok())
            .ok_or("a dump frame without its time step")?;
        let mut n: Option<usize> = None;
        let mut cols: Vec<&str> = Vec::new();
        while let Some(l) = lines.next() {
            if l.starts_with("ITEM: NUMBER OF ATOMS") {
                n = lines.next().and_then(|l| l.trim().parse().ok());
            } else if let Some(c) = l.strip_prefix("ITEM: ATOMS") {
                cols = c.split_whitespace().collect();
                break;
            }
        }
        let n = n.ok_or("a dump frame without its atom count")?;
        let col = |name: &str| {
            cols.iter()
                .position(|c| *c == name)
                .ok_or_else(|| format!("the dump has no `{name}` column"))
        };
        let idx: Vec<usize> = COLUMNS
            .split_whitespace()
            .map(col)
            .collect::<Result<_, _>>()?;
        let mut snap = Snapshot {
            time: step as f64 * dt,
            ..Snapshot::default()
        };
        for _ in 0..n {
            let l = lines.next().ok_or("the dump ends inside a frame")?;
            let f: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| format!("a dump line `{l}`: {e}"))?;
            let g = |k: usize| f.get(idx[k]).copied().filter(|x| x.is_finite());
            let v: Option<Vec<f64>> = (0..idx.len()).map(g).collect();
            let v =
                v.ok_or_else(|| format!("a dump line `{l}` has a missing or non-finite value"))?;
            let body = snap.bodies.len() as u32;
            snap.bodies.push(BodySnap {
                position: [v[2], v[3], v[4]],
                velocity: [v[5], v[6], v[7]],
                angular_velocity: [v[8], v[9], v[10]],
                mass: v[12],
                kind: (v[1] as u16).saturating_sub(1),
            });
            snap.spheres.push(SphereSnap {
                centre: [v[2], v[3], v[4]],
                radius: v[11],
                body,
            });
        }
        frames.push(snap);
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dump_frames_parse() {
        let text = "ITEM: TIMESTEP\n100\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS mm mm mm\n\
                    0 1\n0 1\n0 1\nITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz radius mass\n\
                    1 1 0.1 0.2 0.3 0 0 -1 0 0 0 0.001 1e-5\n2 2 0 0 0.01 0 0 0 1 0 0 0.002 8e-5\n";
        let f = parse_dump(text, 1e-5).unwrap();
        assert_eq!(f.len(), 1);
        let s = &f[0];
        assert!((s.time - 1e-3).abs() < 1e-15);
        assert_eq!(s.bodies.len(), 2);
        assert_eq!(s.bodies[1].kind, 1);
        assert_eq!(s.spheres[1].radius, 0.002);
        assert_eq!(s.bodies[0].velocity, [0.0, 0.0, -1.0]);
        assert!(parse_dump(&text.replace("0.002 8e-5", "nan 8e-5"), 1e-5).is_err());
        assert!(parse_dump(&text.replace(" radius mass", " mass"), 1e-5).is_err());
    }
}
