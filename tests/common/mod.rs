//! Shared by the integration tests that read real captures.

use std::path::PathBuf;

/// `../shared/data/real/<rel>` from the crate root, or None (with the reason printed) when the
/// real captures are absent, as in a clone outside this workspace.
pub fn real(rel: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/real")
        .join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!(
            "skipped: {} is absent (real captures live outside the repository)",
            p.display()
        );
        None
    }
}
