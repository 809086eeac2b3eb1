//! The piles of a campaign's report (`plots/pile_<stage>_<n>.svg`): the final state of the
//! runs [`pile::pile_runs`] picks, seen from the side. The store keeps records, not
//! particle states, so a run's [`PileView`] is kept beside its record, in
//! `<store>/piles/<hash>.json`, once drawn. A run drawn for the first time is run again
//! (a request gives the same numbers on any thread count), and each of its repose angles
//! must come out bit for bit as its record holds it, else its pile is not drawn.

use crate::check::{Backend, Spec};
use crate::dem::response;
use crate::report::pile::{self, PileView};
use crate::report::Plot;
use crate::run::builtin::{self, Meshes};
use crate::run::campaign::Campaign;
use crate::run::store::{write_atomic, DirStore, Lookup, RunRecord, Store};
use crate::run::RunRequest;
use serde::{Deserialize, Serialize};

/// A run's pile views, by response name.
type Views = Vec<(String, PileView)>;

/// What the store keeps of a run's piles: its hash and a view per repose-angle response.
#[derive(Serialize, Deserialize)]
struct Kept {
    hash: String,
    views: Views,
}

/// The pile plots of `c` (stage `pile`) and the piles not drawn, each as "file: why".
/// Runs not drawn before are run again, one after the other on `jobs` threads (the
/// engine's numbers are the same on any count); `note` tells the user so.
pub fn piles(
    spec: &Spec,
    c: &Campaign,
    store: &DirStore,
    meshes: &Meshes,
    jobs: usize,
    note: &(dyn Fn(&str) + Sync),
) -> (Vec<Plot>, Vec<String>) {
    let chosen = pile::pile_runs(c);
    let views: Vec<Result<Views, String>> = chosen
        .iter()
        .map(|p| views_of(spec, store, meshes, jobs, &c.runs[p.row].hash, note))
        .collect();
    let mut plots = Vec::new();
    let mut skipped = Vec::new();
    for (p, got) in chosen.iter().zip(views) {
        let row = &c.runs[p.row];
        match got {
            Ok(views) => {
                for (k, (name, v)) in views.iter().enumerate() {
                    let file = if k == 0 {
                        format!("plots/{}.svg", p.stem)
                    } else {
                        format!("plots/{}_{name}.svg", p.stem)
                    };
                    let title = format!(
                        "The pile of {}.{name} in {} (seed {}, run {}): the spheres seen from the side, coloured by height, and the mean radial profile with the fitted flank",
                        row.test,
                        p.label,
                        row.seed,
                        &row.hash[..row.hash.len().min(12)]
                    );
                    match pile::view_svg(v, &format!("{}.{name}", row.test)) {
                        Ok(svg) if !svg.contains("NaN") => plots.push(Plot {
                            file,
                            title,
                            stage: "pile",
                            svg,
                        }),
                        Ok(_) => skipped.push(format!("{file}: a value was not finite")),
                        Err(e) => skipped.push(format!("{file}: {e}")),
                    }
                }
            }
            Err(e) => skipped.push(format!("plots/{}.svg: {e}", p.stem)),
        }
    }
    (plots, skipped)
}

/// The pile views of run `hash`: kept in the store, else from running it again (and then
/// kept). None for a test without a repose angle or not on the built-in engine.
fn views_of(
    spec: &Spec,
    store: &DirStore,
    meshes: &Meshes,
    threads: usize,
    hash: &str,
    note: &(dyn Fn(&str) + Sync),
) -> Result<Views, String> {
    let short = &hash[..hash.len().min(12)];
    let rec = match store.lookup(hash) {
        Lookup::Found(r) => r,
        Lookup::Untrusted(why) => return Err(why),
        Lookup::Missing => return Err(format!("run {short} is not in the store")),
    };
    let req = RunRequest::from(&rec.request);
    let builtin_test = spec
        .tests
        .get(&req.test)
        .is_some_and(|t| matches!(t.backend, Backend::Builtin));
    let settings = builtin::repose_settings(spec, &req);
    if !builtin_test || settings.is_empty() {
        return Ok(Vec::new());
    }
    let path = store.root.join("piles").join(format!("{hash}.json"));
    let as_stored = |views: &[(String, PileView)]| {
        views.len() == settings.len()
            && views
                .iter()
                .zip(&settings)
                .all(|((n, v), (m, _))| n == m && Some(v.angle) == rec.response(n))
    };
    if let Some(kept) = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str::<Kept>(&t).ok())
    {
        if kept.hash == hash && as_stored(&kept.views) {
            return Ok(kept.views);
        }
    }
    note(&format!(
        "pile: running {} run {short} again to draw its pile (kept in the store for next time)",
        req.test
    ));
    let views = rerun(spec, meshes, threads, &req, &rec, &settings)?;
    let kept = Kept {
        hash: hash.to_string(),
        views,
    };
    let written = serde_json::to_string(&kept)
        .map_err(|e| e.to_string())
        .and_then(|text| {
            std::fs::create_dir_all(store.root.join("piles"))
                .and_then(|_| write_atomic(&path, text.as_bytes()))
                .map_err(|e| e.to_string())
        });
    if let Err(e) = written {
        note(&format!(
            "pile: cannot keep the pile of run {short} in the store ({e}): it is run again next time"
        ));
    }
    Ok(kept.views)
}

/// Run `req` again on `threads` threads and measure its piles as its responses did; each
/// angle must equal the record's.
fn rerun(
    spec: &Spec,
    meshes: &Meshes,
    threads: usize,
    req: &RunRequest,
    rec: &RunRecord,
    settings: &[(String, response::ReposeOptions)],
) -> Result<Views, String> {
    let out =
        builtin::run(spec, req, meshes, threads.max(1)).map_err(|e| format!("run again: {e}"))?;
    let (steady, _) = response::without_flying(&out.final_snapshot, response::FLIGHT_SPEED);
    let mut views = Vec::new();
    for (name, opts) in settings {
        let Some(stored) = rec.response(name) else {
            return Err(format!("its record has no {name}"));
        };
        let a = response::repose_angle(&steady, opts).map_err(|e| e.to_string())?;
        if a.angle != stored || out.responses.get(name) != Some(&stored) {
            return Err(format!(
                "run again, {name} came out {} rad where the store holds {stored} rad (not the same run: the pile is not drawn)",
                a.angle
            ));
        }
        views.push((name.clone(), PileView::new(&steady, opts, &a)));
    }
    Ok(views)
}
