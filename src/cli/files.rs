//! The commands' files: reading and checking a spec ([`load`]), its meshes
//! ([`load_meshes`]), the checker's view of the spec's folder ([`DiskFiles`]), and writing
//! a file whole ([`write_atomic`]). Every command (and the language server) reads and
//! writes through here, so no command imports another.

use crate::check::{self, BodyShape, Spec};
use crate::diagnostics::render;
use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

pub use crate::disk::DiskFiles;
pub use crate::run::store::write_atomic;

/// Read and check a spec; diagnostics to stderr. Exit code 1 (errors) or 2 (I/O) on failure.
pub fn load(path: &Path, opts: &check::Options) -> Result<(Spec, String), ExitCode> {
    let source = std::fs::read_to_string(path).map_err(|e| {
        eprintln!("error: cannot read {}: {e}", path.display());
        ExitCode::from(2)
    })?;
    let (spec, diags) = check::check_with(&source, &DiskFiles::beside(path), opts);
    if diags.has_errors() {
        let color = std::io::stderr().is_terminal();
        eprint!(
            "{}",
            render::to_terminal(
                &path.display().to_string(),
                &source,
                &diags.into_sorted(),
                color
            )
        );
    }
    spec.map(|s| (s, source)).ok_or(ExitCode::from(1))
}

/// The STL files of the spec's mesh bodies; their digests are stamped into the spec
/// ([`Spec::mesh_digests`]), so the runs' identities name the bytes read.
pub fn load_meshes(spec: &mut Spec, path: &Path) -> Result<crate::run::builtin::Meshes, ExitCode> {
    let mut meshes = crate::run::builtin::Meshes::new();
    for t in spec.tests.values() {
        for b in t.bodies.values() {
            if let BodyShape::Mesh { path: p, .. } = &b.shape {
                let bytes = std::fs::read(DiskFiles::beside(path).root.join(p)).map_err(|e| {
                    eprintln!("error: cannot read mesh {p}: {e}");
                    ExitCode::from(2)
                })?;
                spec.mesh_digests
                    .insert(p.clone(), crate::run::store::digest(&bytes));
                meshes.insert(p.clone(), bytes);
            }
        }
    }
    Ok(meshes)
}
