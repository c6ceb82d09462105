//! What reproduces an output: the crate version and the git commit of the build, and the hex
//! spelling of the fingerprints (SHA-256) that name its inputs.

use serde_json::{json, Value};

/// The crate version.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
/// The git commit the binary was built from (`-dirty` if tracked files differed).
pub const GIT_COMMIT: &str = env!("FIP_GIT_COMMIT");

/// `{"version": ..., "git_commit": ...}`.
pub fn json() -> Value {
    json!({ "version": VERSION, "git_commit": GIT_COMMIT })
}

/// Lower-case hex of `bytes` (how a fingerprint is written: a file's SHA-256, a design's).
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
