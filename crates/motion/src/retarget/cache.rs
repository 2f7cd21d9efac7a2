//! A content-addressed cache of retargeted clips on disk, so that a dataset of motion capture
//! (BVH, ASF/AMC, glTF binary) is retargeted once, not every time a server starts.
//!
//! # Key
//! SHA-256 over, each length-prefixed and labelled: [`CACHE_FORMAT`], the digest of this
//! crate's and `sim`'s source and of Cargo.lock at build time (`MOTION_CODE_DIGEST`, see
//! build.rs: other code, other keys), the bytes of the motion file, of the skeleton (`.asf`) and
//! of the mapping file, the glTF animation name, the clip name, the target model (its full
//! `Debug` form: every parameter, floats written exactly) and the [`RetargetOptions`]. Any
//! change to an input is a different key, so an entry is never stale; old entries are simply
//! not read again (delete the folder to reclaim the space).
//!
//! # Entry
//! `<dir>/<key>.clip`, little-endian: the magic `b"RTGCLIP\0"`, the format (u32), the key
//! (u32 length + ASCII), the clip (name: u32 length + UTF-8; fps: f64; nq, nv: u64; looping:
//! u8; frames: u64 count + f64 values) and a SHA-256 of everything before it. An entry that is
//! unreadable, truncated, fails its checksum or holds another key is a miss (counted as
//! rejected) and is overwritten. Entries are written to a temporary file and renamed into
//! place, so concurrent servers never read half an entry.

use super::RetargetOptions;
use crate::clip::Clip;
use sha2::{Digest, Sha256};
use sim::Model;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Version of the key derivation and of the entry layout; bump it when either changes.
pub const CACHE_FORMAT: u32 = 1;

/// Digest of the code that computes retargets (build.rs).
pub const CODE_DIGEST: &str = env!("MOTION_CODE_DIGEST");

const MAGIC: &[u8; 8] = b"RTGCLIP\0";

/// Largest entry read (bytes): 64 M frame values, far above any real clip.
const MAX_ENTRY_BYTES: u64 = 512 << 20;

/// What a cache did since it was opened.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Clips read from the cache.
    pub hits: usize,
    /// Clips not in the cache (retargeted, then stored).
    pub misses: usize,
    /// Entries present but unusable (truncated, corrupt, another key): also counted in `misses`.
    pub rejected: usize,
    /// Entries written.
    pub stored: usize,
    /// Entries that could not be written (the clip was still used).
    pub write_failures: usize,
}

impl CacheStats {
    /// What happened since `before` (counts of the same cache taken earlier).
    pub fn since(&self, before: &CacheStats) -> CacheStats {
        CacheStats {
            hits: self.hits - before.hits,
            misses: self.misses - before.misses,
            rejected: self.rejected - before.rejected,
            stored: self.stored - before.stored,
            write_failures: self.write_failures - before.write_failures,
        }
    }
}

/// A retarget cache in one folder (created on the first write).
#[derive(Debug)]
pub struct RetargetCache {
    dir: PathBuf,
    stats: Mutex<CacheStats>,
}

/// A cache key: 64 lowercase hex digits.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct CacheKey(String);

impl CacheKey {
    /// The 64 hex digits (the entry's file name in the cache folder).
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// Everything a retarget depends on, for [`RetargetCache::key`].
#[derive(Debug, Clone, Copy)]
pub struct KeyInputs<'a> {
    /// Bytes of the motion file (BVH, AMC, GLB).
    pub motion: &'a [u8],
    /// Bytes of the ASF skeleton of an AMC motion.
    pub skeleton: Option<&'a [u8]>,
    /// Bytes of the mapping file.
    pub map: Option<&'a [u8]>,
    /// The glTF animation's name.
    pub animation: Option<&'a str>,
    /// The clip's name.
    pub name: &'a str,
    /// The target model (its structure and parameters enter the key).
    pub model: &'a Model,
    /// The retarget options in effect.
    pub options: &'a RetargetOptions,
}

/// Why an entry could not be used.
#[derive(Debug)]
enum Unusable {
    /// No entry (not an error).
    Absent,
    /// The entry exists but cannot be used; the text says why.
    Bad(String),
}

impl RetargetCache {
    /// A cache in `dir` (nothing is created until an entry is stored).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        RetargetCache {
            dir: dir.into(),
            stats: Mutex::new(CacheStats::default()),
        }
    }

    /// The folder of the entries.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The counts so far.
    pub fn stats(&self) -> CacheStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn count(&self, f: impl FnOnce(&mut CacheStats)) {
        f(&mut self.stats.lock().unwrap_or_else(|p| p.into_inner()));
    }

    /// The key of a retarget of these inputs with the code of this build.
    pub fn key(inputs: &KeyInputs) -> CacheKey {
        let mut h = Sha256::new();
        let mut part = |label: &str, bytes: Option<&[u8]>| {
            h.update((label.len() as u64).to_le_bytes());
            h.update(label.as_bytes());
            match bytes {
                None => h.update([0u8]),
                Some(b) => {
                    h.update([1u8]);
                    h.update((b.len() as u64).to_le_bytes());
                    h.update(b);
                }
            }
        };
        part("format", Some(&CACHE_FORMAT.to_le_bytes()));
        part("code", Some(CODE_DIGEST.as_bytes()));
        part("motion", Some(inputs.motion));
        part("skeleton", inputs.skeleton);
        part("map", inputs.map);
        part("animation", inputs.animation.map(str::as_bytes));
        part("name", Some(inputs.name.as_bytes()));
        part("model", Some(format!("{:?}", inputs.model).as_bytes()));
        part("options", Some(format!("{:?}", inputs.options).as_bytes()));
        CacheKey(hex(&h.finalize()))
    }

    /// The path of the entry of `key`.
    pub fn entry_path(&self, key: &CacheKey) -> PathBuf {
        self.dir.join(format!("{}.clip", key.0))
    }

    /// The cached clip of `key`, or `None` (a miss; an unusable entry is logged and counted).
    pub fn get(&self, key: &CacheKey) -> Option<Clip> {
        match self.read(key) {
            Ok(clip) => {
                self.count(|s| s.hits += 1);
                Some(clip)
            }
            Err(Unusable::Absent) => {
                self.count(|s| s.misses += 1);
                None
            }
            Err(Unusable::Bad(why)) => {
                log::warn!(
                    "retarget cache: ignoring {} ({why}); retargeting again",
                    self.entry_path(key).display()
                );
                self.count(|s| {
                    s.misses += 1;
                    s.rejected += 1;
                });
                None
            }
        }
    }

    /// Stores `clip` under `key`; a failure is logged and counted, never an error (the cache
    /// only saves time).
    pub fn put(&self, key: &CacheKey, clip: &Clip) {
        match self.write(key, clip) {
            Ok(()) => self.count(|s| s.stored += 1),
            Err(e) => {
                log::warn!(
                    "retarget cache: cannot write {}: {e}",
                    self.entry_path(key).display()
                );
                self.count(|s| s.write_failures += 1);
            }
        }
    }

    /// The cached clip of `key`, else `compute()`'s, stored for next time.
    pub fn get_or_compute<E>(
        &self,
        key: &CacheKey,
        compute: impl FnOnce() -> Result<Clip, E>,
    ) -> Result<Clip, E> {
        if let Some(clip) = self.get(key) {
            return Ok(clip);
        }
        let clip = compute()?;
        self.put(key, &clip);
        Ok(clip)
    }

    fn read(&self, key: &CacheKey) -> Result<Clip, Unusable> {
        let path = self.entry_path(key);
        let bytes = match crate::readers::read_bounded(&path, MAX_ENTRY_BYTES) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(Unusable::Absent),
            Err(e) => return Err(Unusable::Bad(format!("cannot read: {e}"))),
        };
        decode(&bytes, key).map_err(Unusable::Bad)
    }

    fn write(&self, key: &CacheKey, clip: &Clip) -> std::io::Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        let path = self.entry_path(key);
        // A name of our own (process and thread) so that concurrent writers never share it.
        let tmp = self.dir.join(format!(
            ".{}.{}.{:?}.tmp",
            key.0,
            std::process::id(),
            std::thread::current().id()
        ));
        std::fs::write(&tmp, encode(key, clip))?;
        std::fs::rename(&tmp, &path).inspect_err(|_| {
            let _ = std::fs::remove_file(&tmp);
        })
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The entry's bytes (layout in the module docs).
fn encode(key: &CacheKey, clip: &Clip) -> Vec<u8> {
    let mut out = Vec::with_capacity(128 + 8 * clip.frames.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&CACHE_FORMAT.to_le_bytes());
    out.extend_from_slice(&(key.0.len() as u32).to_le_bytes());
    out.extend_from_slice(key.0.as_bytes());
    out.extend_from_slice(&(clip.name.len() as u32).to_le_bytes());
    out.extend_from_slice(clip.name.as_bytes());
    out.extend_from_slice(&clip.fps.to_le_bytes());
    out.extend_from_slice(&(clip.nq as u64).to_le_bytes());
    out.extend_from_slice(&(clip.nv as u64).to_le_bytes());
    out.push(clip.looping as u8);
    out.extend_from_slice(&(clip.frames.len() as u64).to_le_bytes());
    for v in &clip.frames {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let sum = Sha256::digest(&out);
    out.extend_from_slice(&sum);
    out
}

/// A cursor over an entry's bytes; every read is bounds-checked and says what was cut short.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| format!("truncated at byte {} (reading {what})", self.at))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        Ok(self.take(N, what)?.try_into().expect("N bytes"))
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    fn f64(&mut self, what: &str) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    fn string(&mut self, what: &str) -> Result<String, String> {
        let n = self.u32(what)? as usize;
        let b = self.take(n, what)?;
        String::from_utf8(b.to_vec()).map_err(|_| format!("{what} is not UTF-8"))
    }
}

/// The clip of an entry's bytes, checked against `key`.
fn decode(bytes: &[u8], key: &CacheKey) -> Result<Clip, String> {
    const SUM: usize = 32;
    if bytes.len() < MAGIC.len() + SUM {
        return Err(format!("{} bytes, too short for an entry", bytes.len()));
    }
    let (body, sum) = bytes.split_at(bytes.len() - SUM);
    if Sha256::digest(body).as_slice() != sum {
        return Err("checksum mismatch".into());
    }
    let mut r = Reader { bytes: body, at: 0 };
    if r.take(MAGIC.len(), "magic")? != MAGIC {
        return Err("not a retarget cache entry (bad magic)".into());
    }
    let format = r.u32("format")?;
    if format != CACHE_FORMAT {
        return Err(format!("format {format}, expected {CACHE_FORMAT}"));
    }
    if r.string("key")? != key.0 {
        return Err("holds another key".into());
    }
    let name = r.string("name")?;
    let fps = r.f64("fps")?;
    let nq = r.u64("nq")? as usize;
    let nv = r.u64("nv")? as usize;
    let looping = match r.take(1, "looping")?[0] {
        0 => false,
        1 => true,
        b => return Err(format!("looping flag {b}")),
    };
    let n = r.u64("frame count")? as usize;
    let raw = r.take(n.checked_mul(8).ok_or("frame count overflows")?, "frames")?;
    if r.at != body.len() {
        return Err(format!("{} bytes after the frames", body.len() - r.at));
    }
    let frames: Vec<f64> = raw
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    if nq == 0 || !frames.len().is_multiple_of(nq) || !(fps.is_finite() && fps > 0.0) {
        return Err(format!(
            "inconsistent clip ({} values, nq {nq}, fps {fps})",
            frames.len()
        ));
    }
    Ok(Clip {
        name,
        fps,
        nq,
        nv,
        frames,
        looping,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> Model {
        let xml = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/amp_humanoid.xml");
        sim::mjcf::load_file(xml).unwrap()
    }

    fn clip(nq: usize) -> Clip {
        Clip {
            name: "walk ü".into(),
            fps: 120.0,
            nq,
            nv: nq - 1,
            // Values that a lossy encoding would change: subnormal, -0, tiny and huge.
            frames: (0..3 * nq)
                .map(|i| match i % 4 {
                    0 => f64::MIN_POSITIVE / 3.0,
                    1 => -0.0,
                    2 => 1.0 / 3.0 + i as f64,
                    _ => -1e300,
                })
                .collect(),
            looping: true,
        }
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rtgc-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn same_bits(a: &Clip, b: &Clip) -> bool {
        a.name == b.name
            && a.fps.to_bits() == b.fps.to_bits()
            && (a.nq, a.nv, a.looping) == (b.nq, b.nv, b.looping)
            && a.frames.len() == b.frames.len()
            && a.frames
                .iter()
                .zip(&b.frames)
                .all(|(x, y)| x.to_bits() == y.to_bits())
    }

    #[test]
    fn an_entry_round_trips_bit_for_bit() {
        let dir = temp_dir("roundtrip");
        let cache = RetargetCache::new(&dir);
        let key = CacheKey("ab".repeat(32));
        assert!(cache.get(&key).is_none());
        let c = clip(7);
        cache.put(&key, &c);
        let back = cache.get(&key).unwrap();
        assert!(same_bits(&c, &back));
        assert_eq!(
            cache.stats(),
            CacheStats {
                hits: 1,
                misses: 1,
                stored: 1,
                ..Default::default()
            }
        );
        // No temporary files are left behind.
        let names: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        assert_eq!(names.len(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn every_key_input_changes_the_key() {
        let m = model();
        let opts = RetargetOptions::default();
        let base = KeyInputs {
            motion: b"MOTION",
            skeleton: None,
            map: None,
            animation: None,
            name: "a",
            model: &m,
            options: &opts,
        };
        let k = RetargetCache::key(&base);
        assert_eq!(k, RetargetCache::key(&base), "deterministic");
        assert_eq!(k.as_str().len(), 64);
        let mut m2 = m.clone();
        m2.bodies[3].mass += 1e-12;
        let opts2 = RetargetOptions {
            ik_iterations: 11,
            ..RetargetOptions::default()
        };
        let variants = [
            KeyInputs {
                motion: b"MOTIOn",
                ..base
            },
            KeyInputs {
                skeleton: Some(b""),
                ..base
            },
            KeyInputs {
                map: Some(b"[map]"),
                ..base
            },
            KeyInputs {
                animation: Some("run"),
                ..base
            },
            KeyInputs { name: "b", ..base },
            KeyInputs { model: &m2, ..base },
            KeyInputs {
                options: &opts2,
                ..base
            },
        ];
        let mut keys: Vec<CacheKey> = variants.iter().map(RetargetCache::key).collect();
        keys.push(k);
        let n = keys.len();
        keys.sort_by(|a, b| a.0.cmp(&b.0));
        keys.dedup();
        assert_eq!(keys.len(), n, "every input is part of the key");
        // Empty and absent are different inputs, as are the same bytes in two places.
        let a = KeyInputs {
            motion: b"",
            skeleton: Some(b"X"),
            ..base
        };
        let b = KeyInputs {
            motion: b"X",
            skeleton: Some(b""),
            ..base
        };
        assert_ne!(RetargetCache::key(&a), RetargetCache::key(&b));
    }

    #[test]
    fn damaged_entries_are_misses_and_are_replaced() {
        let dir = temp_dir("damaged");
        let cache = RetargetCache::new(&dir);
        let key = CacheKey("cd".repeat(32));
        let c = clip(5);
        let good = encode(&key, &c);
        let other = encode(&CacheKey("ef".repeat(32)), &c);
        let mut flipped = good.clone();
        flipped[good.len() / 2] ^= 1;
        let damaged: Vec<(&str, Vec<u8>)> = vec![
            ("empty", vec![]),
            ("truncated", good[..good.len() - 9].to_vec()),
            ("one bit flipped", flipped),
            ("another key", other),
            ("garbage", vec![0xff; 200]),
        ];
        std::fs::create_dir_all(&dir).unwrap();
        for (what, bytes) in &damaged {
            std::fs::write(cache.entry_path(&key), bytes).unwrap();
            assert!(cache.get(&key).is_none(), "{what}");
        }
        assert_eq!(cache.stats().rejected, damaged.len());
        let mut computed = 0;
        let got = cache
            .get_or_compute::<()>(&key, || {
                computed += 1;
                Ok(c.clone())
            })
            .unwrap();
        assert!(same_bits(&got, &c));
        let again = cache
            .get_or_compute::<()>(&key, || panic!("must be a hit"))
            .unwrap();
        assert!(same_bits(&again, &c));
        assert_eq!(computed, 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn decoding_never_panics_on_cut_or_altered_entries() {
        let key = CacheKey("01".repeat(32));
        let good = encode(&key, &clip(4));
        for cut in 0..good.len() {
            assert!(decode(&good[..cut], &key).is_err());
        }
        // Altered bodies with a recomputed checksum: length fields, flags, counts.
        for at in 0..good.len() - 32 {
            let mut b = good[..good.len() - 32].to_vec();
            b[at] = b[at].wrapping_add(0x80);
            let sum = Sha256::digest(&b);
            b.extend_from_slice(&sum);
            let _ = decode(&b, &key);
        }
    }

    #[test]
    fn an_unwritable_folder_is_counted_not_fatal() {
        let dir = temp_dir("unwritable");
        std::fs::write(&dir, b"a file where the folder should be").unwrap();
        let cache = RetargetCache::new(&dir);
        let key = CacheKey("23".repeat(32));
        let got = cache.get_or_compute::<()>(&key, || Ok(clip(3))).unwrap();
        assert_eq!(got.nq, 3);
        assert_eq!(cache.stats().write_failures, 1);
        std::fs::remove_file(&dir).unwrap();
    }
}
