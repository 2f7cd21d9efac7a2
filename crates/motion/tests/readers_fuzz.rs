//! Bounded, deterministic fuzzing of every reader: random bytes, random format tokens, and
//! random mutations of the real files. Any panic fails the test with the input described (and
//! saved under the temp directory); errors must name the file and a location.

mod common;

use common::*;
use motion::readers::{asf_amc, bvh, deepmimic, gltf as gltf_reader, ReadError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SEED: u64 = 0x6d6f_7469_6f6e; // "motion"

/// Runs one parse on `input`, failing with a description and a saved copy if it panics.
fn run<T>(what: &str, input: &[u8], f: impl FnOnce() -> Result<T, ReadError>) {
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    match r {
        Ok(Ok(_)) => {}
        Ok(Err(e)) => {
            assert!(
                !e.file.is_empty() && !e.message.is_empty(),
                "{what}: empty error {e:?}"
            );
        }
        Err(_) => {
            let path = std::env::temp_dir()
                .join(format!("motion-fuzz-{}.bin", what.replace(['/', ' '], "_")));
            let _ = std::fs::write(&path, input);
            panic!(
                "reader panicked on {what} (input saved to {})",
                path.display()
            );
        }
    }
}

fn random_bytes(rng: &mut ChaCha8Rng, max: usize) -> Vec<u8> {
    let n = rng.random_range(0..max);
    (0..n).map(|_| rng.random()).collect()
}

/// Random sequences of a format's own tokens, numbers and specials, so parsing gets deep.
fn random_tokens(rng: &mut ChaCha8Rng, vocab: &[&str], n: usize) -> String {
    const SPECIAL: [&str; 12] = [
        "nan",
        "inf",
        "-1e999",
        "99999999999",
        "-0",
        "1e308",
        "0",
        "{",
        "}",
        "\n",
        "[",
        "]",
    ];
    let mut s = String::new();
    for _ in 0..rng.random_range(0..n) {
        match rng.random_range(0..4) {
            0 => s.push_str(SPECIAL[rng.random_range(0..SPECIAL.len())]),
            1 => s.push_str(&format!("{}", rng.random_range(-1000.0..1000.0f64))),
            _ => s.push_str(vocab[rng.random_range(0..vocab.len())]),
        }
        s.push(if rng.random_bool(0.2) { '\n' } else { ' ' });
    }
    s
}

/// Applies 1–6 random edits: byte flips, random bytes, insertions, deletions, duplications,
/// special numbers and truncation.
fn mutate(rng: &mut ChaCha8Rng, input: &[u8]) -> Vec<u8> {
    const SPECIAL: [&[u8]; 9] = [
        b"nan",
        b"inf",
        b"1e999",
        b"99999999999",
        b"-",
        b"",
        b"{",
        b"}",
        b"\"x\"",
    ];
    let mut v = input.to_vec();
    for _ in 0..rng.random_range(1..=6) {
        let len = v.len();
        let at = if len == 0 {
            0
        } else {
            rng.random_range(0..len)
        };
        match rng.random_range(0..7) {
            0 if len > 0 => v[at] ^= 1 << rng.random_range(0..8),
            1 if len > 0 => v[at] = rng.random(),
            2 => {
                let extra = random_bytes(rng, 16);
                v.splice(at..at, extra);
            }
            3 => {
                let end = (at + rng.random_range(0..64)).min(len);
                v.drain(at..end);
            }
            4 => {
                let end = (at + rng.random_range(0..256)).min(len);
                let copy = v[at..end].to_vec();
                v.splice(at..at, copy);
            }
            5 => {
                // Replace the number starting at or after `at` with a special value.
                if let Some(start) = v[at..]
                    .iter()
                    .position(|b| b.is_ascii_digit())
                    .map(|p| at + p)
                {
                    let end = start
                        + v[start..]
                            .iter()
                            .position(|b| !(b.is_ascii_digit() || *b == b'.'))
                            .unwrap_or(v.len() - start);
                    let s = SPECIAL[rng.random_range(0..SPECIAL.len())].to_vec();
                    v.splice(start..end, s);
                }
            }
            _ => v.truncate(at),
        }
    }
    v
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn fuzz_bvh() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let real = data_bytes("bvh_cmu/02_01.bvh");
    let vocab = [
        "HIERARCHY",
        "ROOT",
        "JOINT",
        "End",
        "Site",
        "OFFSET",
        "CHANNELS",
        "3",
        "6",
        "Xposition",
        "Yrotation",
        "Zrotation",
        "MOTION",
        "Frames:",
        "Frame",
        "Time:",
        "{",
        "}",
    ];
    let opts = [bvh::BvhOptions::default(), bvh::BvhOptions::cmu()];
    for i in 0..400 {
        let b = random_bytes(&mut rng, 512);
        run(&format!("bvh random {i}"), &b, || {
            bvh::parse(&text(&b), "f.bvh", &opts[i % 2])
        });
        let t = format!(
            "HIERARCHY\nROOT r\n{{\n{}",
            random_tokens(&mut rng, &vocab, 80)
        );
        run(&format!("bvh tokens {i}"), t.as_bytes(), || {
            bvh::parse(&t, "f.bvh", &opts[i % 2])
        });
    }
    for i in 0..150 {
        let b = mutate(&mut rng, &real);
        run(&format!("bvh mutation {i}"), &b, || {
            bvh::parse(&text(&b), "f.bvh", &opts[i % 2])
        });
    }
}

#[test]
fn fuzz_asf_amc() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED + 1);
    let asf = data_bytes("cmu_asf_amc/09-run.asf");
    let amc = data_bytes("cmu_asf_amc/09_06-run.amc");
    let (asf_t, amc_t) = (text(&asf), text(&amc));
    let vocab = [
        ":root",
        ":bonedata",
        ":hierarchy",
        ":units",
        "begin",
        "end",
        "name",
        "direction",
        "length",
        "axis",
        "XYZ",
        "dof",
        "rx",
        "ry",
        "rz",
        "limits",
        "(",
        ")",
        "order",
        "TX",
        "RX",
        "root",
        "lfemur",
    ];
    let opts = asf_amc::AsfAmcOptions::default();
    for i in 0..400 {
        let b = random_bytes(&mut rng, 512);
        run(&format!("asf random {i}"), &b, || {
            asf_amc::parse(&text(&b), "f.asf", &amc_t, "f.amc", &opts)
        });
        run(&format!("amc random {i}"), &b, || {
            asf_amc::parse(&asf_t, "f.asf", &text(&b), "f.amc", &opts)
        });
        let t = random_tokens(&mut rng, &vocab, 120);
        run(&format!("asf tokens {i}"), t.as_bytes(), || {
            asf_amc::parse(&t, "f.asf", &amc_t, "f.amc", &opts)
        });
    }
    for i in 0..150 {
        let b = mutate(&mut rng, &asf);
        run(&format!("asf mutation {i}"), &b, || {
            asf_amc::parse(&text(&b), "f.asf", &amc_t, "f.amc", &opts)
        });
        let b = mutate(&mut rng, &amc);
        run(&format!("amc mutation {i}"), &b, || {
            asf_amc::parse(&asf_t, "f.asf", &text(&b), "f.amc", &opts)
        });
    }
}

#[test]
fn fuzz_deepmimic() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED + 2);
    let real = data_bytes("deepmimic/humanoid3d_walk.txt");
    let vocab = [
        "{",
        "}",
        "[",
        "]",
        ",",
        ":",
        "\"Loop\"",
        "\"wrap\"",
        "\"none\"",
        "\"Frames\"",
        "0.5",
        "1",
        "null",
        "true",
    ];
    let opts = deepmimic::DeepMimicOptions::default();
    for i in 0..400 {
        let b = random_bytes(&mut rng, 512);
        run(&format!("deepmimic random {i}"), &b, || {
            deepmimic::parse(&text(&b), "f.txt", &opts)
        });
        let t = format!(
            "{{\"Loop\": \"wrap\", \"Frames\": [[{}",
            random_tokens(&mut rng, &vocab, 120)
        );
        run(&format!("deepmimic tokens {i}"), t.as_bytes(), || {
            deepmimic::parse(&t, "f.txt", &opts)
        });
    }
    for i in 0..300 {
        let b = mutate(&mut rng, &real);
        run(&format!("deepmimic mutation {i}"), &b, || {
            deepmimic::parse(&text(&b), "f.txt", &opts)
        });
    }
}

/// Splits a GLB into its JSON and BIN chunk contents.
fn glb_parts(b: &[u8]) -> (Vec<u8>, Vec<u8>) {
    let json_len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let json = b[20..20 + json_len].to_vec();
    let bin = b[20 + json_len + 8..].to_vec();
    (json, bin)
}

/// A GLB with consistent lengths from JSON and BIN contents.
fn glb(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = b"glTF".to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(bin);
    out
}

#[test]
fn fuzz_gltf() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED + 3);
    let opts = gltf_reader::GltfOptions::default();
    for i in 0..400 {
        let mut b = random_bytes(&mut rng, 512);
        if i % 2 == 0 && b.len() >= 4 {
            b[..4].copy_from_slice(b"glTF");
        }
        run(&format!("gltf random {i}"), &b, || {
            gltf_reader::parse(&b, "f.glb", &opts)
        });
    }
    for file in ["RiggedSimple.glb", "CesiumMan.glb", "Fox.glb"] {
        let real = data_bytes(&format!("gltf/{file}"));
        let (json, bin) = glb_parts(&real);
        for i in 0..100 {
            // Whole-file mutations (mostly stopped by the header), then JSON-chunk and
            // BIN-chunk mutations inside a consistent container.
            let b = mutate(&mut rng, &real);
            run(&format!("{file} mutation {i}"), &b, || {
                gltf_reader::parse(&b, "f.glb", &opts)
            });
            let b = glb(&mutate(&mut rng, &json), &bin);
            run(&format!("{file} json mutation {i}"), &b, || {
                gltf_reader::parse(&b, "f.glb", &opts)
            });
            let mut bin2 = bin.clone();
            for _ in 0..rng.random_range(1..64) {
                let at = rng.random_range(0..bin2.len());
                bin2[at] = rng.random();
            }
            let b = glb(&json, &bin2);
            run(&format!("{file} bin mutation {i}"), &b, || {
                gltf_reader::parse(&b, "f.glb", &opts)
            });
            // The JSON alone, as a .gltf text whose buffer cannot be resolved.
            let j = mutate(&mut rng, &json);
            run(&format!("{file} gltf-text mutation {i}"), &j, || {
                gltf_reader::parse(&j, "f.gltf", &opts)
            });
        }
    }
}
