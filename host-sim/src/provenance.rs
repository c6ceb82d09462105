//! What reproduces an output: the crate version and the git commit of the build.

use serde_json::{json, Value};

/// The crate version.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
/// The git commit the binary was built from (`-dirty` if tracked files differed).
pub const GIT_COMMIT: &str = env!("FIP_GIT_COMMIT");

/// `{"version": ..., "git_commit": ...}`.
pub fn json() -> Value {
    json!({ "version": VERSION, "git_commit": GIT_COMMIT })
}
