//! The readers' regression corpus: every past crash input in `tests/fuzz_corpus/<format>/`
//! gives the outcome `tests/fuzz_corpus/EXPECTED` lists for it (a clean error with its
//! location, or acceptance), through the same check as the fuzzer (`tests/fuzz/mod.rs`).
//! Past crashes too large to keep as files (100,000 nested brackets, files without end) are
//! generated here, as are the paths the crashes took beyond the readers (a manifest with
//! `fps:`, the motion library's resampling, the ground fit).

mod fuzz;

#[path = "../../sim/tests/corpus_support/mod.rs"]
mod corpus_support;

use corpus_support::{expectations, in_memory_limited_child};
use fuzz::{Ctx, Format, Outcome};
use motion::library::{MotionLibrary, MAX_RESAMPLED_FRAMES};
use motion::readers::{bvh, deepmimic, MAX_FILE_BYTES};
use motion::MotionError;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_corpus")
}

#[test]
fn every_corpus_file_gives_its_expected_outcome() {
    in_memory_limited_child("corpus_files_under_a_memory_limit");
}

#[test]
#[ignore = "run by every_corpus_file_gives_its_expected_outcome, under a memory limit"]
fn corpus_files_under_a_memory_limit() {
    let ctx = Ctx::new();
    let mut expected = expectations(&corpus_dir());
    let mut problems = Vec::new();
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(corpus_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    let mut checked = 0;
    for dir in dirs {
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let format = Format::from_name(&name)
            .unwrap_or_else(|| panic!("corpus folder {name} is not a fuzzed format"));
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        for path in files {
            let rel = format!("{name}/{}", path.file_name().unwrap().to_string_lossy());
            let Some(want) = expected.remove(&rel) else {
                problems.push(format!(
                    "{rel}: not listed in EXPECTED (a new crash? fix the reader, then list \
                     the file with the error it gives)"
                ));
                continue;
            };
            let input = std::fs::read(&path).unwrap();
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                let shallow = fuzz::check(&ctx, format, &input, false)?;
                let deep = fuzz::check(&ctx, format, &input, true)?;
                Ok::<_, String>((shallow, deep))
            }));
            checked += 1;
            let got = match r {
                Err(p) => {
                    problems.push(format!("{rel}: panicked: {}", fuzz::panic_message(&*p)));
                    continue;
                }
                Ok(Err(bad)) => {
                    problems.push(format!("{rel}: {bad}"));
                    continue;
                }
                Ok(Ok(got)) => got,
            };
            match (want.as_str(), got) {
                ("read", (Outcome::Accepted, _)) => {}
                (want, (_, Outcome::Rejected(msg))) if want != "read" => {
                    if !msg.contains(want) {
                        problems.push(format!("{rel}: error {msg:?} does not contain {want:?}"));
                    }
                }
                (want, got) => problems.push(format!("{rel}: expected {want:?}, got {got:?}")),
            }
        }
    }
    for rel in expected.keys() {
        problems.push(format!("{rel}: listed in EXPECTED but missing"));
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    assert!(checked >= 10, "only {checked} corpus files");
}

/// Issue #21: 100,000 nested `[` took the YAML parser over 10 s.
#[test]
fn a_manifest_of_100k_nested_brackets_is_refused_at_once() {
    for text in [
        format!("clips: {}", "[".repeat(100_000)),
        format!("clips:\n  - {}", "{a: ".repeat(100_000)),
    ] {
        let t0 = Instant::now();
        let e = motion::manifest::parse(&text, Path::new("deep.yaml")).unwrap_err();
        let s = e.to_string();
        assert!(s.contains("nest deeper than 32"), "{s}");
        assert!(s.starts_with("deep.yaml:"), "{s}");
        assert!(t0.elapsed().as_secs_f64() < 1.0, "{:?}", t0.elapsed());
    }
    // Brackets inside quoted scalars and comments are not nesting.
    let text = format!(
        "clips:  # {}\n  - file: builtin:default_walk\n    name: 'it''s {}'\n",
        "[".repeat(40),
        "[".repeat(40)
    );
    motion::manifest::parse(&text, Path::new("ok.yaml")).unwrap();
}

fn model() -> Arc<sim::Model> {
    Arc::new(sim::mjcf::load_file(fuzz::repo_dir().join("models/amp_humanoid.xml")).unwrap())
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motion-corpus-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Issue #21: the crashes of DeepMimic frame durations came through a manifest (the server's
/// `--dataset`): 1e9 s aborted on a 27 TB allocation when resampled (`fps:`), 1e-300 s panicked
/// with "capacity overflow" in the ground fit. Now the reader refuses them, naming the line.
#[test]
fn absurd_frame_durations_are_refused_through_a_manifest() {
    let model = model();
    let dir = temp_dir("durations");
    for dt in ["1e9", "1e-300", "1e308"] {
        let clip = corpus_dir().join(format!("deepmimic/frame_duration_{dt}.txt"));
        for fps in ["", "fps: 30\n"] {
            let manifest = dir.join("m.yaml");
            std::fs::write(
                &manifest,
                format!("{fps}clips:\n  - file: {}\n", clip.display()),
            )
            .unwrap();
            let e = motion::manifest::load_library(&manifest, model.clone()).unwrap_err();
            let s = e.to_string();
            let want = format!("frame_duration_{dt}.txt:5:");
            assert!(s.contains(&want), "{dt} {fps:?}: {s}");
            assert!(s.contains(&format!(": frame 0: duration {dt} s")), "{s}");
            assert!(s.contains("is outside [0.0001, 10] s"), "{s}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The library's own guards, for rates and durations that do not come from a reader.
#[test]
fn resampling_and_the_ground_fit_are_bounded() {
    let model = model();
    let clip = motion::default_clip::generate(&model).unwrap();
    let lib = MotionLibrary::new(model.clone(), vec![(clip, 1.0)]).unwrap();
    let e = lib.resampled_clip(0, 1e12).unwrap_err().to_string();
    assert!(
        e.contains(&format!("more than {MAX_RESAMPLED_FRAMES} frames")),
        "{e}"
    );
    assert!(lib.resampled_clip(0, f64::MAX).is_err());
    assert!(lib.resampled_clip(0, 30.0).is_ok());
    // Window sizes from absurd rates are capped by the clip's length, not allocated.
    let lowest = [0.0, 0.1, -0.2, 0.05];
    for fps in [1e-300, 1e300, f64::INFINITY] {
        assert_eq!(
            motion::retarget::ground::ground_offsets(&lowest, fps).len(),
            4
        );
        assert_eq!(
            motion::retarget::ground::lift_offsets(&lowest, fps).len(),
            4
        );
    }
}

/// Paths that are not regular files, or too large, are refused before reading (a reader of
/// `/dev/zero` would read until memory ran out).
#[test]
fn devices_directories_and_oversized_files_are_refused() {
    in_memory_limited_child("devices_directories_and_oversized_files_under_a_memory_limit");
}

#[test]
#[ignore = "run by devices_directories_and_oversized_files_are_refused, under a memory limit"]
fn devices_directories_and_oversized_files_under_a_memory_limit() {
    let dir = temp_dir("files");
    let big = dir.join("big.bvh");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len(MAX_FILE_BYTES + 1).unwrap(); // sparse: no disk used
    drop(f);
    let cases: [(&Path, &str); 3] = [
        (Path::new("/dev/zero"), "not a regular file"),
        (&dir, "not a regular file"),
        (
            &big,
            &format!("{} bytes, more than the limit", MAX_FILE_BYTES + 1),
        ),
    ];
    for (path, want) in cases {
        let e = bvh::load(path, &Default::default()).unwrap_err();
        assert_eq!(e.file, path.display().to_string());
        assert!(e.to_string().contains(want), "{e}");
        let e = deepmimic::load(path, &Default::default()).unwrap_err();
        assert!(e.to_string().contains(want), "{e}");
    }
    let e = motion::manifest::load_library(Path::new("/dev/zero"), model()).unwrap_err();
    assert!(matches!(e, MotionError::Io { .. }), "{e}");
    assert!(e.to_string().contains("not a regular file"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
