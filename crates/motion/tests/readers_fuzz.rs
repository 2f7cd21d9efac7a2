//! Bounded, deterministic fuzzing of every reader (the generators and checks are
//! `tests/fuzz/mod.rs`): random bytes, random format tokens, and random mutations of the real
//! files, some taken on through conversion, retargeting and a motion library. Any panic, or an
//! error that does not name the file, fails the test with the input described and saved under
//! the temp directory. `cargo run --release -p motion --example fuzz` runs the same cases in
//! any number and writes failing inputs into the regression corpus (`tests/fuzz_corpus/`).

mod fuzz;

use fuzz::{Ctx, Format};

const SEED: u64 = 0x6d6f_7469_6f6e; // "motion"

/// Cases per format here: a few seconds in all in release mode.
const CASES: usize = 600;

/// Every 8th accepted input also goes through the later stages.
const DEEP_EVERY: usize = 8;

fn fuzz_format(format: Format) {
    let ctx = Ctx::new();
    let s = fuzz::run(&ctx, format, SEED, CASES, DEEP_EVERY, |_, _, _| true);
    println!(
        "{}: {} cases, {} accepted ({} through the later stages), {} rejected, {} failed, {:.2} s",
        format.name(),
        s.cases,
        s.accepted,
        s.deep,
        s.rejected,
        s.failures.len(),
        s.seconds
    );
    if let Some(f) = s.failures.first() {
        let path = std::env::temp_dir().join(format!(
            "motion-fuzz-{}.{}",
            f.what.replace(['/', ' '], "_"),
            format.ext(&f.input)
        ));
        let _ = std::fs::write(&path, &f.input);
        panic!(
            "{}: {} (input saved to {}; {} failures in all)",
            f.what,
            f.message,
            path.display(),
            s.failures.len()
        );
    }
    assert!(s.rejected > 0, "no input was refused");
}

#[test]
fn fuzz_bvh() {
    fuzz_format(Format::Bvh);
}

#[test]
fn fuzz_asf() {
    fuzz_format(Format::Asf);
}

#[test]
fn fuzz_amc() {
    fuzz_format(Format::Amc);
}

#[test]
fn fuzz_deepmimic() {
    fuzz_format(Format::DeepMimic);
}

#[test]
fn fuzz_gltf() {
    fuzz_format(Format::Gltf);
}

#[test]
fn fuzz_manifest() {
    fuzz_format(Format::Manifest);
}

#[test]
fn fuzz_mjcf() {
    fuzz_format(Format::Mjcf);
}
