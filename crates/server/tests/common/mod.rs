//! Helpers shared by the server tests: the shared data and small dataset manifests on it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// `<repo>/../shared/data`, or `$SHARED_DATA`. Panics (fails the test) when it is missing, so a
/// machine without the data cannot pass silently.
pub fn data_dir() -> PathBuf {
    let dir = match std::env::var_os("SHARED_DATA") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
    };
    assert!(
        dir.is_dir(),
        "shared data directory {} is missing (set SHARED_DATA to its path)",
        dir.display()
    );
    dir
}

/// A fresh temporary folder for the test `tag` (of this process).
pub fn tmp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("server-test-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes `dir/name` (e.g. `walk.yaml`, so the dataset is named `walk`): a manifest of the
/// DeepMimic clips `deepmimic/<clip>.txt` of the shared data, through `${SHARED_DATA}` (its
/// default: [`data_dir`]).
pub fn deepmimic_manifest(dir: &Path, name: &str, clips: &[&str]) -> PathBuf {
    let shared = data_dir();
    let mut text = format!(
        "vars:\n  SHARED_DATA: {}\nclips:\n",
        std::path::absolute(&shared).unwrap().display()
    );
    for c in clips {
        text.push_str(&format!("  - file: ${{SHARED_DATA}}/deepmimic/{c}.txt\n"));
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}
