//! The file system as the front ends (the command line and the language server) see it:
//! the checker's file questions answered from disk, relative to the spec's folder. Below
//! both, so neither reaches into the other; the core passes only ask through
//! [`crate::check::Files`].

use crate::check::Files;
use std::path::{Path, PathBuf};

/// Answers the checker's file questions from disk, relative to the spec's folder.
pub struct DiskFiles {
    pub root: PathBuf,
}

impl DiskFiles {
    pub fn beside(spec: &Path) -> Self {
        DiskFiles {
            root: spec.parent().map(Path::to_path_buf).unwrap_or_default(),
        }
    }
    fn resolve(&self, path: &str) -> PathBuf {
        self.root.join(path)
    }
}

impl Files for DiskFiles {
    fn exists(&self, path: &str) -> bool {
        self.resolve(path).is_file()
    }
    fn read(&self, path: &str) -> Option<String> {
        std::fs::read_to_string(self.resolve(path)).ok()
    }
}
