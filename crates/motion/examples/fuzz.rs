//! The seeded mutation fuzzer of every reader (`tests/fuzz/mod.rs`, the same cases as
//! `tests/readers_fuzz.rs`) in any number, with figures per format:
//!
//! ```text
//! cargo run --release -p motion --example fuzz -- --seed 1 --mutants-per-format 5000 \
//!     [--formats bvh,asf,amc,deepmimic,gltf,manifest,mjcf] [--deep-every 4] [--case-timeout 30] \
//!     [--skip 17,250]
//! ```
//!
//! Every input that fails (panics, or is refused with an error that does not name the file)
//! is written into the regression corpus: `crates/motion/tests/fuzz_corpus/<format>/` (MJCF:
//! `crates/sim/tests/fuzz_corpus/mjcf/`), as `found-<seed>-<case>.<ext>`; `tests/fuzz_corpus.rs`
//! then fails on it until the reader is fixed and the file has its expected error in
//! `EXPECTED`. An input that aborts the process (stack overflow, a failed allocation) cannot
//! be caught: each input is written to `$TMPDIR/motion-fuzz-in-flight.<ext>` before it runs
//! (its format and case number to `$TMPDIR/motion-fuzz-in-flight.case`), so the last one is
//! there after an abort; `--skip` with those case numbers runs the same cases without them.
//! One that runs longer than `--case-timeout` seconds is saved into the corpus as
//! `hang-<seed>-<case>.<ext>` and ends the run (exit 2).
//!
//! Prints one Markdown table row per format: cases, accepted, accepted inputs taken through the
//! later stages, rejected, failures, seconds, and peak resident memory while that format ran
//! (`VmHWM`, reset between formats through `/proc/self/clear_refs`; Linux only, else blank).
//! Exit status 1 when any case failed.

#[path = "../tests/fuzz/mod.rs"]
mod fuzz;

use fuzz::{Ctx, Format, FORMATS};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

struct Args {
    seed: u64,
    mutants: usize,
    formats: Vec<Format>,
    deep_every: usize,
    case_timeout: f64,
    /// Case numbers not to run (in every format).
    skip: Vec<usize>,
}

fn usage() -> ! {
    eprintln!(
        "usage: fuzz [--seed N] [--mutants-per-format N] [--formats a,b,...] [--deep-every N] \
         [--case-timeout S] [--skip N,N,...]\nformats: {}",
        FORMATS.map(|f| f.name()).join(", ")
    );
    std::process::exit(64);
}

fn parse_args() -> Args {
    let mut a = Args {
        seed: 1,
        mutants: 1000,
        formats: FORMATS.to_vec(),
        deep_every: 4,
        case_timeout: 30.0,
        skip: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().unwrap_or_else(|| usage());
        let num = |v: &str| v.parse::<u64>().unwrap_or_else(|_| usage());
        match flag.as_str() {
            "--seed" => a.seed = num(&value),
            "--mutants-per-format" => a.mutants = num(&value) as usize,
            "--deep-every" => a.deep_every = num(&value) as usize,
            "--case-timeout" => a.case_timeout = value.parse().unwrap_or_else(|_| usage()),
            "--skip" => a.skip = value.split(',').map(|v| num(v.trim()) as usize).collect(),
            "--formats" => {
                a.formats = value
                    .split(',')
                    .map(|f| Format::from_name(f.trim()).unwrap_or_else(|| usage()))
                    .collect()
            }
            _ => usage(),
        }
    }
    a
}

/// The corpus folder of `format`.
fn corpus_dir(format: Format) -> PathBuf {
    let root = fuzz::repo_dir().join("crates");
    match format {
        Format::Mjcf => root.join("sim/tests/fuzz_corpus/mjcf"),
        f => root.join("motion/tests/fuzz_corpus").join(f.name()),
    }
}

/// Peak resident memory since the last reset (kB), from `/proc/self/status`.
fn peak_rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Resets the peak resident memory to the current one (Linux: `5` into `clear_refs`).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn save(format: Format, name: &str, input: &[u8]) -> PathBuf {
    let dir = corpus_dir(format);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.{}", format.ext(input)));
    std::fs::write(&path, input).unwrap();
    path
}

/// The case in flight, for the watchdog.
struct InFlight {
    format: Format,
    case: usize,
    input: Vec<u8>,
}

fn main() {
    let args = parse_args();
    let ctx = Ctx::new();
    let in_flight_dir = std::env::temp_dir();
    println!(
        "seed {}, {} mutants per format, every {}th accepted input through the later stages; \
         an aborted case leaves its input at {}",
        args.seed,
        args.mutants,
        args.deep_every,
        in_flight_dir.join("motion-fuzz-in-flight.*").display()
    );
    let epoch = Instant::now();
    let started = Arc::new(AtomicU64::new(u64::MAX));
    let current = Arc::new(Mutex::new(None::<InFlight>));
    {
        let (started, current) = (started.clone(), current.clone());
        let (timeout_ms, seed) = ((args.case_timeout * 1000.0) as u64, args.seed);
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(200));
            let t = started.load(Ordering::SeqCst);
            let now = epoch.elapsed().as_millis() as u64;
            if t != u64::MAX && now.saturating_sub(t) > timeout_ms {
                let guard = current.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(c) = guard.as_ref() {
                    let p = save(c.format, &format!("hang-{seed}-{}", c.case), &c.input);
                    eprintln!(
                        "{} case {} runs longer than {} s: saved to {}",
                        c.format.name(),
                        c.case,
                        timeout_ms / 1000,
                        p.display()
                    );
                }
                std::process::exit(2);
            }
        });
    }
    println!("\n| format | cases | accepted | through later stages | rejected | failures | s | peak RSS (MiB) |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut any_failed = false;
    let case_file = in_flight_dir.join("motion-fuzz-in-flight.case");
    for &format in &args.formats {
        reset_peak_rss();
        let in_flight = in_flight_dir.join(format!("motion-fuzz-in-flight.{}", format.ext(b"")));
        let s = fuzz::run(
            &ctx,
            format,
            args.seed,
            args.mutants,
            args.deep_every,
            |case, _, input| {
                if args.skip.contains(&case) {
                    return false;
                }
                let _ = std::fs::write(&in_flight, input);
                let _ = std::fs::write(&case_file, format!("{} {case}\n", format.name()));
                *current.lock().unwrap() = Some(InFlight {
                    format,
                    case,
                    input: input.to_vec(),
                });
                started.store(epoch.elapsed().as_millis() as u64, Ordering::SeqCst);
                true
            },
        );
        started.store(u64::MAX, Ordering::SeqCst);
        let _ = std::fs::remove_file(&in_flight);
        let _ = std::fs::remove_file(&case_file);
        let peak = peak_rss_kb().map_or(String::new(), |kb| format!("{:.0}", kb as f64 / 1024.0));
        println!(
            "| {} | {} | {} | {} | {} | {} | {:.1} | {peak} |",
            format.name(),
            s.cases,
            s.accepted,
            s.deep,
            s.rejected,
            s.failures.len(),
            s.seconds
        );
        for f in &s.failures {
            any_failed = true;
            let p = save(format, &format!("found-{}-{}", args.seed, f.case), &f.input);
            eprintln!("{}: {} -> {}", f.what, f.message, p.display());
        }
    }
    if any_failed {
        std::process::exit(1);
    }
}
