//! Helpers shared by the reader tests.
#![allow(dead_code)]

use motion::readers::ReadError;
use std::panic::{catch_unwind, AssertUnwindSafe};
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

/// Path of a data file, which must exist.
pub fn data_file(rel: &str) -> PathBuf {
    let p = data_dir().join(rel);
    assert!(p.is_file(), "data file {} is missing", p.display());
    p
}

/// Reads a data file's bytes.
pub fn data_bytes(rel: &str) -> Vec<u8> {
    std::fs::read(data_file(rel)).unwrap()
}

/// Reads a data file as text.
pub fn data_text(rel: &str) -> String {
    String::from_utf8(data_bytes(rel)).unwrap()
}

/// Runs `f`, turning a panic into a test failure that describes the input.
pub fn no_panic<T>(what: &str, f: impl FnOnce() -> T) -> T {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(v) => v,
        Err(e) => {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!("reader panicked on {what}: {msg}");
        }
    }
}

/// The error of a result that must be one (without printing a whole parsed clip otherwise).
pub fn must_fail<T>(r: Result<T, ReadError>, what: &str) -> ReadError {
    match r {
        Ok(_) => panic!("{what}: parsed without error"),
        Err(e) => e,
    }
}

/// Asserts that an error names `file` and has a line or byte location.
pub fn assert_located(err: &ReadError, file: &str) {
    assert_eq!(err.file, file, "error names the wrong file: {err}");
    assert!(
        err.line().is_some() || err.byte_offset().is_some(),
        "error has no line or byte offset: {err}"
    );
    assert!(err.to_string().starts_with(file), "{err}");
}

/// Byte positions at which to cut a file of `len` bytes: a spread of fractions plus the edges.
pub fn cut_points(len: usize) -> Vec<usize> {
    let mut v: Vec<usize> = [
        0.0, 0.001, 0.01, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 0.999,
    ]
    .iter()
    .map(|f| (len as f64 * f) as usize)
    .collect();
    v.push(len.saturating_sub(1));
    v.push(len.saturating_sub(2));
    v.sort_unstable();
    v.dedup();
    v
}

/// Largest index `<= i` on a char boundary of `s`.
pub fn floor_boundary(s: &str, mut i: usize) -> usize {
    i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// Runs this crate's `export-clip` binary with `args`.
pub fn export_clip(args: &[&Path]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_export-clip"))
        .args(args)
        .output()
        .expect("export-clip runs")
}

/// A command-line tool's refusal: exit status 2 and one line on stderr that mentions `needle`.
pub fn assert_fails_with(out: &std::process::Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains(needle), "{err:?} should mention {needle:?}");
}
