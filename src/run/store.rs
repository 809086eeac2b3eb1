//! The content-addressed result store. A run's identity is the SHA-256 of a canonical
//! encoding of everything its result depends on (the scene its request lowers to, the
//! test as specified with its responses and backend, the fidelity, the request, the
//! engine version); its record lives at `<root>/runs/<hash>.json`, written through a
//! temporary file and a rename so a kill never leaves half a record.

use super::RunRequest;
use crate::check::Spec;
pub use crate::dem::end::Ended;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::PathBuf;

/// Bumped whenever the engine's results change for the same inputs (r2: per-sphere Verlet
/// skins change the summation order; r3: clumps turn by the closed-form symmetric top or a
/// one-corrector midpoint rule, without libm sin/cos; `settled` measured where the
/// responses measure, the responses leave out particles in flight and fail one by one).
pub const ENGINE_VERSION: &str = concat!("calib-dem ", env!("CARGO_PKG_VERSION"), " r4");

/// What a finished run left behind.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub hash: String,
    pub request: RunRequestRecord,
    pub outcome: Outcome,
    /// Wall time of the run, s (over all its sittings when it was continued).
    pub wall_s: f64,
    pub engine: String,
    /// The simulated times (s) at which the run was continued from a checkpoint, in order
    /// (absent for a run made in one go).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub resumed: Vec<f64>,
}

impl RunRecord {
    /// A response of a successful run, SI; `None` when the run failed or lacks it.
    pub fn response(&self, name: &str) -> Option<f64> {
        match &self.outcome {
            Outcome::Ok { responses, .. } => {
                responses.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
            }
            Outcome::Failed { .. } => None,
        }
    }

    /// Why the run or one of its responses failed (`None`: every response measured).
    pub fn failure(&self) -> Option<String> {
        match &self.outcome {
            Outcome::Failed { reason } => Some(reason.clone()),
            Outcome::Ok { failed, .. } if !failed.is_empty() => Some(
                failed
                    .iter()
                    .map(|(n, why)| format!("response `{n}`: {why}"))
                    .collect::<Vec<_>>()
                    .join("; "),
            ),
            Outcome::Ok { .. } => None,
        }
    }

    /// Why response `name` is missing: the run's failure or the response's own.
    pub fn missing(&self, name: &str) -> Option<String> {
        match &self.outcome {
            Outcome::Failed { reason } => Some(reason.clone()),
            Outcome::Ok {
                responses, failed, ..
            } => match failed.iter().find(|(n, _)| n == name) {
                Some((_, why)) => Some(format!("response `{name}`: {why}")),
                None if !responses.iter().any(|(n, _)| n == name) => {
                    Some(format!("response `{name}` was not recorded"))
                }
                None => None,
            },
        }
    }

    /// The run reached its maximum time with its settle (or convergence) criterion unmet.
    pub fn unsettled(&self) -> bool {
        matches!(
            self.outcome,
            Outcome::Ok {
                ended: Some(Ended::Unsettled),
                ..
            }
        )
    }
}

/// The request as stored (the parameter point as an ordered list).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRequestRecord {
    pub test: String,
    pub conditions: Vec<(String, f64)>,
    pub point: Vec<(String, f64)>,
    pub seed: u64,
    pub fidelity: String,
}

impl From<&RunRequestRecord> for RunRequest {
    fn from(r: &RunRequestRecord) -> Self {
        RunRequest {
            test: r.test.clone(),
            conditions: r.conditions.clone(),
            point: r.point.iter().cloned().collect(),
            seed: r.seed,
            fidelity: r.fidelity.clone(),
        }
    }
}

impl From<&RunRequest> for RunRequestRecord {
    fn from(r: &RunRequest) -> Self {
        RunRequestRecord {
            test: r.test.clone(),
            conditions: r.conditions.clone(),
            point: r.point.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            seed: r.seed,
            fidelity: r.fidelity.clone(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Outcome {
    /// Response values in SI (those that could be measured).
    Ok {
        responses: Vec<(String, f64)>,
        particles: usize,
        steps: u64,
        simulated_s: f64,
        /// Standard uncertainties of the responses that have one, SI (absent in
        /// records written before they were kept).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        uncertainties: Vec<(String, f64)>,
        /// Responses that could not be measured, with the reason (absent in records
        /// written before responses failed alone).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        failed: Vec<(String, String)>,
        /// How the run ended (absent for backends that do not say, and in older records).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        ended: Option<Ended>,
        /// Bodies in flight at the end, left out of the responses.
        #[serde(default, skip_serializing_if = "is_zero")]
        in_flight: usize,
        /// Bodies a sink removed.
        #[serde(default, skip_serializing_if = "is_zero")]
        removed: usize,
    },
    /// The run could not produce its responses (unstable, a response undefined, ...).
    Failed { reason: String },
}

/// What the store holds under a hash. (A lookup's answer is used at once, never kept in
/// bulk: the size of `Found` does not matter.)
#[derive(Clone, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Lookup {
    Missing,
    Found(RunRecord),
    /// Something is there but cannot be trusted (why): it is computed again.
    Untrusted(String),
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Where results are kept. The campaign only asks and tells through this trait.
pub trait Store: Sync {
    fn get(&self, hash: &str) -> Option<RunRecord>;
    /// Like [`Store::get`], and says why a record that is there is not returned.
    fn lookup(&self, hash: &str) -> Lookup {
        self.get(hash).map_or(Lookup::Missing, Lookup::Found)
    }
    /// Keep a record; when it is a success, a checkpoint of the same run
    /// ([`Store::keep_partial`]) is dropped.
    fn put(&self, record: &RunRecord) -> Result<(), String>;
    /// Drop a record (one about to be computed again, so that its stale version cannot be
    /// mistaken for the new one).
    fn forget(&self, hash: &str) -> Result<(), String>;
    /// The last checkpoint kept of a run in progress, when it is whole (a store that
    /// keeps none has none).
    fn partial(&self, _hash: &str) -> Option<Vec<u8>> {
        None
    }
    /// Keep a checkpoint of a run in progress in place of its last, whole or not at all
    /// (a store that keeps none does nothing).
    fn keep_partial(&self, _hash: &str, _bytes: &[u8]) -> Result<(), String> {
        Ok(())
    }
}

/// Records in a folder (default `.calib/` beside the spec).
pub struct DirStore {
    pub root: PathBuf,
}

/// The SHA-256 (hex) of a record's compact JSON: stored beside it as `checksum`, so that a
/// record edited by hand or damaged on disk is not trusted.
pub fn checksum(record: &RunRecord) -> String {
    let bytes = serde_json::to_vec(record).unwrap_or_default();
    Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl DirStore {
    fn partial_path(&self, hash: &str) -> PathBuf {
        self.root.join("partial").join(format!("{hash}.ckpt"))
    }
    /// How many records the store holds, and the hashes of the runs it holds a
    /// checkpoint of (runs in progress), in name order.
    pub fn contents(&self) -> (usize, Vec<String>) {
        let names = |dir: &str, ext: &str| -> Vec<String> {
            let mut v: Vec<String> = std::fs::read_dir(self.root.join(dir))
                .into_iter()
                .flatten()
                .flatten()
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().to_string();
                    let hash = name.strip_suffix(ext)?;
                    (!hash.starts_with('.')).then(|| hash.to_string())
                })
                .collect();
            v.sort();
            v
        };
        (names("runs", ".json").len(), names("partial", ".ckpt"))
    }
}

impl Store for DirStore {
    fn get(&self, hash: &str) -> Option<RunRecord> {
        match self.lookup(hash) {
            Lookup::Found(r) => Some(r),
            _ => None,
        }
    }
    /// A record is trusted when it parses, names the hash it is stored under, and its
    /// `checksum` is that of its content. A record without a checksum (written before
    /// calib kept one) is trusted as it was: see docs/campaign.md.
    fn lookup(&self, hash: &str) -> Lookup {
        let path = self.root.join("runs").join(format!("{hash}.json"));
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Lookup::Missing;
        };
        let short = &hash[..hash.len().min(12)];
        let untrusted = |why: String| Lookup::Untrusted(format!("stored run {short}: {why}"));
        let mut value: serde_json::Value = match serde_json::from_str(&text) {
            Ok(v) => v,
            Err(e) => return untrusted(format!("not a record ({e})")),
        };
        let stored_sum = value
            .as_object_mut()
            .and_then(|o| o.remove("checksum"))
            .and_then(|c| c.as_str().map(str::to_string));
        let record: RunRecord = match serde_json::from_value(value) {
            Ok(r) => r,
            Err(e) => return untrusted(format!("not a record ({e})")),
        };
        if record.hash != hash {
            return untrusted(format!(
                "the record says it is run {}",
                &record.hash[..record.hash.len().min(12)]
            ));
        }
        match stored_sum {
            Some(sum) if sum != checksum(&record) => {
                untrusted("its content does not match its checksum (edited or damaged)".into())
            }
            _ => Lookup::Found(record),
        }
    }
    fn put(&self, record: &RunRecord) -> Result<(), String> {
        let dir = self.root.join("runs");
        std::fs::create_dir_all(&dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        let mut value = serde_json::to_value(record).map_err(|e| e.to_string())?;
        if let Some(o) = value.as_object_mut() {
            o.insert("checksum".into(), checksum(record).into());
        }
        let text = serde_json::to_string_pretty(&value).map_err(|e| e.to_string())?;
        let path = dir.join(format!("{}.json", record.hash));
        write_atomic(&path, text.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        // A successful record supersedes the run's checkpoint. A failed one does not: the
        // failure may have been the environment's (a cluster task at its time limit), and
        // the run computed again continues from the checkpoint.
        if record.failure().is_none() {
            let _ = std::fs::remove_file(self.partial_path(&record.hash));
        }
        Ok(())
    }
    /// `<store>/partial/<hash>.ckpt`: the SHA-256 of the checkpoint's bytes (32 bytes),
    /// then the bytes; one whose digest does not match is not used.
    fn partial(&self, hash: &str) -> Option<Vec<u8>> {
        // What a write killed half-way left (a temporary of another process): the run
        // is about to be computed here, so nobody else is writing it.
        let stale = format!(".{hash}.ckpt.");
        let mine = format!(".{}.tmp", std::process::id());
        for e in std::fs::read_dir(self.root.join("partial"))
            .into_iter()
            .flatten()
            .flatten()
        {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with(&stale) && name.ends_with(".tmp") && !name.ends_with(&mine) {
                let _ = std::fs::remove_file(e.path());
            }
        }
        let bytes = std::fs::read(self.partial_path(hash)).ok()?;
        let (sum, body) = bytes.split_at_checked(32)?;
        (Sha256::digest(body).as_slice() == sum).then(|| body.to_vec())
    }
    fn keep_partial(&self, hash: &str, bytes: &[u8]) -> Result<(), String> {
        let path = self.partial_path(hash);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)
                .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        }
        let mut whole = Sha256::digest(bytes).to_vec();
        whole.extend_from_slice(bytes);
        write_atomic(&path, &whole).map_err(|e| format!("cannot write {}: {e}", path.display()))
    }
    fn forget(&self, hash: &str) -> Result<(), String> {
        let path = self.root.join("runs").join(format!("{hash}.json"));
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(format!("cannot remove {}: {e}", path.display()))
            }
            _ => Ok(()),
        }
    }
}

/// A campaign's hold on a store: an advisory lock on `<store>/lock` (which names the
/// holder's process), released when dropped or when the process ends in any way, so a
/// lock left by a killed campaign never blocks the next one.
pub struct StoreLock {
    _file: std::fs::File,
}

/// Why [`lock_store`] took no lock.
#[derive(Debug, PartialEq)]
pub enum NoLock {
    /// Another campaign holds it (what its lock file says).
    Held(String),
    /// The store cannot be written (read-only): it can still be read.
    ReadOnly(String),
}

/// Take the lock of the store at `root` for one campaign: two campaigns on one store
/// would each compute the runs the other is computing. (`File::try_lock` is std from Rust
/// 1.89; the toolchain is newer than the crate's declared minimum.)
#[allow(clippy::incompatible_msrv)]
pub fn lock_store(root: &std::path::Path) -> Result<StoreLock, NoLock> {
    use std::io::Write;
    let ro = |e: std::io::Error| NoLock::ReadOnly(format!("{}: {e}", root.display()));
    std::fs::create_dir_all(root).map_err(ro)?;
    let path = root.join("lock");
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(ro)?;
    match file.try_lock() {
        Ok(()) => {
            let _ = file.set_len(0);
            let since = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            let _ = write!(
                file,
                "calib pid {} since {since} (Unix time)",
                std::process::id()
            );
            Ok(StoreLock { _file: file })
        }
        Err(std::fs::TryLockError::WouldBlock) => Err(NoLock::Held(
            std::fs::read_to_string(&path)
                .map(|t| t.trim().to_string())
                .unwrap_or_default(),
        )),
        Err(std::fs::TryLockError::Error(e)) => Err(ro(e)),
    }
}

/// Write a file through a temporary file beside it and a rename, so a reader (or a kill)
/// never sees half of it. The temporary name carries the process id: two processes (two
/// cluster tasks) writing the same file do not share a temporary.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map_or("file".into(), |n| n.to_string_lossy().to_string());
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// An in-memory store (tests).
#[derive(Default)]
pub struct MemoryStore(pub std::sync::Mutex<indexmap::IndexMap<String, RunRecord>>);

impl Store for MemoryStore {
    fn get(&self, hash: &str) -> Option<RunRecord> {
        self.0.lock().ok()?.get(hash).cloned()
    }
    fn put(&self, record: &RunRecord) -> Result<(), String> {
        self.0
            .lock()
            .map_err(|e| e.to_string())?
            .insert(record.hash.clone(), record.clone());
        Ok(())
    }
    fn forget(&self, hash: &str) -> Result<(), String> {
        self.0.lock().map_err(|e| e.to_string())?.shift_remove(hash);
        Ok(())
    }
}

/// What a run's identity is computed from. Bumped when that changes, so no stored run is
/// mistaken for one named the new way (2: the lowered scene replaced the hand-picked
/// materials, particles, contact model and interactions). Naming a mesh body by its
/// file's bytes as well as its path (`MeshFile::sha256`) needed no bump: it changed only
/// the identities of mesh bodies, and into texts no earlier identity could have had.
pub const IDENTITY_VERSION: u32 = 2;

#[derive(Serialize)]
struct Identity<'a> {
    identity: u32,
    engine: &'a str,
    /// The test as specified: bodies, factories, run control, responses, end criteria
    /// and backend (with its tables or command).
    test: Option<&'a crate::check::Test>,
    fidelity: Option<&'a crate::check::Fidelity>,
    request: RunRequestRecord,
    /// The lowered scene ([`crate::run::builtin::identity_scene`]), every field of it, or
    /// why the request cannot be lowered.
    scene: String,
    /// For recorded backends: which table and which of the matching rows.
    extra: &'a str,
}

/// The canonical text of a lowered scene: its `Debug` form, every field, in order, floats
/// in shortest round-trip form (the same on every machine). What the run computes from is
/// what names it: no field of the scene can be left out of the hash.
pub fn scene_identity(scene: &crate::dem::Scene) -> String {
    format!("{scene:?}")
}

/// The identity hash of a request (hex SHA-256). `extra` distinguishes runs whose result
/// depends on more than the request (a recorded table's stage and row).
pub fn run_hash(spec: &Spec, req: &RunRequest, extra: &str) -> String {
    let scene = match super::builtin::identity_scene(spec, req) {
        Ok(scene) => scene_identity(&scene),
        Err(e) => format!("not lowered: {e}"),
    };
    // A LIGGGHTS run also depends on the input calib writes for it.
    let engine = match spec.tests.get(&req.test).map(|t| &t.backend) {
        Some(crate::check::Backend::Liggghts(_)) => {
            format!("{ENGINE_VERSION} + {}", super::liggghts::INPUT_VERSION)
        }
        _ => ENGINE_VERSION.to_string(),
    };
    let id = Identity {
        identity: IDENTITY_VERSION,
        engine: &engine,
        test: spec.tests.get(&req.test),
        fidelity: spec.fidelities.get(&req.fidelity),
        request: req.into(),
        scene,
        extra,
    };
    // serde_json writes floats in shortest round-trip form: the encoding is canonical.
    digest(&serde_json::to_vec(&id).unwrap_or_default())
}

/// The SHA-256 of `bytes`, in hex: a run's identity, a mesh file's content.
pub fn digest(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A record written before responses failed alone (no `failed`, `ended`, ...) still
    /// reads.
    #[test]
    fn old_records_still_read() {
        let text = r#"{"hash":"h","request":{"test":"t","conditions":[],"point":[],"seed":1,
            "fidelity":"full"},"outcome":{"status":"ok","responses":[["y",0.5]],
            "particles":3,"steps":10,"simulated_s":0.1},"wall_s":1.0,"engine":"e"}"#;
        let r: RunRecord = serde_json::from_str(text).expect("an old record parses");
        assert_eq!(r.response("y"), Some(0.5));
        assert!(r.failure().is_none() && !r.unsettled());
    }

    /// A record read back from a DirStore holds the very floats that were written: a
    /// resumed campaign (or one whose runs were computed by cluster tasks) reports the same
    /// digits as one that computed its runs in memory. Reference: 0.9391069473213379 is a
    /// value that serde_json's default (not correctly rounded) parser reads back one ulp off.
    #[test]
    fn dir_store_round_trips_floats_exactly() {
        let root = std::env::temp_dir().join(format!("calib-store-rt-{}", std::process::id()));
        let store = DirStore { root: root.clone() };
        let values = [0.9391069473213379, 1.0 / 3.0, 2.0f64.sqrt() * 1e-7, 5e-324];
        let rec = RunRecord {
            hash: "h".into(),
            request: RunRequestRecord {
                test: "t".into(),
                conditions: vec![],
                point: vec![("x".into(), 0.1 + 0.2)],
                seed: u64::MAX,
                fidelity: "full".into(),
            },
            outcome: Outcome::Ok {
                responses: values.iter().map(|v| ("y".to_string(), *v)).collect(),
                particles: 1,
                steps: 1,
                simulated_s: 0.7,
                uncertainties: vec![("y".to_string(), 0.1)],
                failed: vec![("z".into(), "no pile flank found: too small".into())],
                ended: Some(Ended::Unsettled),
                in_flight: 2,
                removed: 0,
            },
            wall_s: 1.0,
            engine: ENGINE_VERSION.into(),
            resumed: Vec::new(),
        };
        store.put(&rec).expect("put");
        let back = store.get("h").expect("get");
        assert_eq!(back, rec, "bit-exact round trip");
        assert!(back.unsettled());
        assert_eq!(back.response("z"), None);
        assert!(back.missing("z").is_some_and(|m| m.contains("too small")));
        assert!(back.missing("y").is_none());
        // Issue 16: a response changed by hand (×1.5) is caught by the checksum.
        let path = root.join("runs/h.json");
        let text = std::fs::read_to_string(&path).expect("read");
        let y = values[1].to_string();
        let tampered = text.replacen(&y, &(values[1] * 1.5).to_string(), 1);
        assert_ne!(tampered, text);
        std::fs::write(&path, &tampered).expect("tamper");
        assert!(
            matches!(store.lookup("h"), Lookup::Untrusted(ref w) if w.contains("checksum")),
            "{:?}",
            store.lookup("h")
        );
        assert!(store.get("h").is_none());
        // A record stored under another run's hash is not that run.
        std::fs::write(root.join("runs/g.json"), &text).expect("copy");
        assert!(matches!(store.lookup("g"), Lookup::Untrusted(_)));
        // A record of before the checksum is read as it was.
        let mut old: serde_json::Value = serde_json::from_str(&text).expect("json");
        old.as_object_mut().expect("object").remove("checksum");
        std::fs::write(&path, old.to_string()).expect("old");
        assert_eq!(store.lookup("h"), Lookup::Found(rec.clone()));
        store.put(&rec).expect("put");
        store.forget("h").expect("forget");
        assert!(store.get("h").is_none());
        let _ = std::fs::remove_dir_all(root);
    }

    /// A checkpoint comes back whole or not at all; a failed record keeps it (the run
    /// computed again continues from it), a successful one drops it.
    #[test]
    fn dir_store_keeps_checkpoints_until_the_run_succeeds() {
        let root = std::env::temp_dir().join(format!("calib-store-ckpt-{}", std::process::id()));
        let store = DirStore { root: root.clone() };
        assert_eq!(store.partial("h"), None);
        store.keep_partial("h", b"state one").expect("keep");
        // A temporary left by a write killed half-way is cleared when the run is taken up.
        let left = root.join("partial/.h.ckpt.4242424.tmp");
        std::fs::write(&left, b"half").expect("leftover");
        assert!(store.partial("h").is_some() && !left.exists());
        store.keep_partial("h", b"state two").expect("keep");
        assert_eq!(store.partial("h").as_deref(), Some(&b"state two"[..]));
        let path = root.join("partial/h.ckpt");
        let mut bytes = std::fs::read(&path).expect("read");
        *bytes.last_mut().expect("byte") ^= 1;
        std::fs::write(&path, &bytes).expect("damage");
        assert_eq!(store.partial("h"), None, "a damaged checkpoint is not used");
        std::fs::write(&path, &bytes[..10]).expect("cut");
        assert_eq!(store.partial("h"), None, "nor one cut short");
        store.keep_partial("h", b"state three").expect("keep");
        let mut rec = RunRecord {
            hash: "h".into(),
            request: RunRequestRecord {
                test: "t".into(),
                conditions: vec![],
                point: vec![],
                seed: 1,
                fidelity: "full".into(),
            },
            outcome: Outcome::Failed {
                reason: "SLURM task 1_0 left no result: TIMEOUT".into(),
            },
            wall_s: 1.0,
            engine: ENGINE_VERSION.into(),
            resumed: vec![0.5],
        };
        store.put(&rec).expect("put");
        assert!(
            store.partial("h").is_some(),
            "a failure keeps the checkpoint"
        );
        rec.outcome = Outcome::Ok {
            responses: vec![("y".into(), 1.0)],
            particles: 1,
            steps: 1,
            simulated_s: 1.0,
            uncertainties: vec![],
            failed: vec![],
            ended: None,
            in_flight: 0,
            removed: 0,
        };
        store.put(&rec).expect("put");
        assert_eq!(store.partial("h"), None, "a success drops it");
        assert_eq!(store.get("h"), Some(rec), "`resumed` round-trips");
        let _ = std::fs::remove_dir_all(root);
    }
}
