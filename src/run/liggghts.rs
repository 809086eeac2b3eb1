//! The LIGGGHTS backend: a run request becomes a LIGGGHTS-PUBLIC 3.8 input (materials,
//! Hertz with tangential history, rolling friction `cdt`/`epsd2`, `sjkr` cohesion where the
//! spec opts for it, walls as a primitive plane or ASCII STL meshes, one insertion per feed,
//! the run control and a final dump); LIGGGHTS runs it in a temporary folder, and the test's
//! responses come from its dump through the built-in engine's response functions
//! ([`crate::run::builtin::responses`]).
//!
//! The scene is the built-in backend's own lowering ([`crate::run::builtin::scene`]): parameter values,
//! coarse-graining, factory regions and the time step are those the built-in engine would
//! use, so the two backends differ only in the engine. What LIGGGHTS cannot express is
//! rejected by the checker (`src/check/liggghts.rs`); what slips through is an error here,
//! never an approximation. See `docs/liggghts.md`.

mod dump;
mod input;
mod process;
mod tessellation;

pub use dump::parse_dump;
pub use input::{input, Input};
pub use process::run;

/// The version of the input calib writes, part of a LIGGGHTS run's identity
/// ([`crate::run::store::run_hash`]): bumped when the same request gives another input or
/// another outcome. i2: rough layers as frozen atoms, `sink`, the built-in settle region,
/// seeds drawn 1000 apart (i1 gave run seeds 2 and 3 the same insertion seeds). i3: a
/// size distribution whose insertions came up short is an error (its stored i2 runs poured
/// another size mix).
pub const INPUT_VERSION: &str = "liggghts-input i3";

/// The input file's name in the work folder.
pub const INPUT: &str = "in.calib";
/// The final dump's name.
pub const FINAL_DUMP: &str = "final.dump";
/// Intermediate dumps (discharge rates), all frames in one file.
pub const FRAMES_DUMP: &str = "frames.dump";
/// Columns of every dump, in this order.
const COLUMNS: &str = "id type x y z vx vy vz omegax omegay omegaz radius mass";
