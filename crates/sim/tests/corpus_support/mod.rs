//! What the regression-corpus tests of `sim` and `motion` share (`tests/fuzz_corpus.rs` in
//! each crate; motion includes this file by path): the `EXPECTED` list of a corpus folder, and
//! running a test in a child process under a memory limit.

use std::collections::BTreeMap;
use std::path::Path;

/// `<corpus>/EXPECTED`: one `file | outcome` line per corpus file (file relative to the
/// corpus folder; `#` comments and blank lines skipped) → file → outcome.
pub fn expectations(corpus: &Path) -> BTreeMap<String, String> {
    let text = std::fs::read_to_string(corpus.join("EXPECTED")).unwrap();
    let mut out = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (file, want) = line
            .split_once(" | ")
            .unwrap_or_else(|| panic!("EXPECTED:{}: not `file | outcome`", i + 1));
        assert!(
            out.insert(file.to_string(), want.to_string()).is_none(),
            "EXPECTED:{}: {file} listed twice",
            i + 1
        );
    }
    out
}

/// Runs the ignored test `name` of the current test binary in a child process whose address
/// space is limited to 4 GiB (`ulimit -v`): a regression that reads or allocates without bound
/// (the MJCF loader once read `/dev/zero` until the machine's 24 GB were gone; a DeepMimic
/// frame duration of 1e9 s once asked for 16.8 TB) then fails the test instead of exhausting
/// the machine's memory.
pub fn in_memory_limited_child(name: &str) {
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 4194304 && exec \"$0\" \"$@\"")
        .arg(&exe)
        .args([
            name,
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout) + String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && text.contains("1 passed"),
        "{name} (4 GiB address space): {}\n{text}",
        out.status
    );
}
