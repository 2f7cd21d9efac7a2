//! Dataset manifests: YAML files that list clips with weights and optional time ranges.
//!
//! ```yaml
//! # datasets/walk.yaml
//! vars:                      # defaults of ${NAME} variables, paths relative to this file;
//!   SHARED_DATA: ../../shared/data   # an environment variable of the same name overrides
//! fps: 30                    # optional: resample every clip to this rate (Hz)
//! clips:
//!   - file: ${SHARED_DATA}/deepmimic/humanoid3d_walk.txt   # relative paths: to this file
//!     weight: 1.0            # optional, default 1; must be > 0 (normalised over the clips)
//!     start: 0.2             # optional time range (s) within the clip; default: all of it
//!     end: 1.0
//!     loop: false            # optional; default: the file's loop flag, or false with a range
//!     name: walk_part        # optional; default: the file stem
//!     format: deepmimic      # optional; default from the extension (.txt/.json: deepmimic)
//!     category: walk         # optional, informational (walk, run, dance, ...); not used
//! retarget:                  # optional: retarget options of every BVH, ASF/AMC, glTF clip
//!   temporal: false          # (those of a mapping file's [options]; an entry's map wins)
//! excluded:                  # optional: files left out of the dataset; never loaded
//!   - file: ${SHARED_DATA}/cmu_asf_amc/07_05-walk.amc
//!     skeleton: ${SHARED_DATA}/cmu_asf_amc/07-walk.asf   # optional, as in clips
//!     reason: "the retargeted feet slide"   # required, not empty: why it is left out
//!     name: slow_walk        # optional
//!     category: walk         # optional
//! ```
//!
//! `${NAME}` in a `file` is replaced by the environment variable `NAME` when it is set, else by
//! `vars.NAME` resolved against the manifest's folder; an unknown variable is an error. Every
//! clip is converted onto the library's model: DeepMimic clips (`.txt`, `.json`) with
//! [`crate::deepmimic_convert::load_on_ground`] (exact joint angles, root height fitted to the
//! model's floor); BVH (`.bvh`), ASF/AMC (`.amc` with `skeleton: FILE.asf`) and glTF
//! (`.glb`/`.gltf`, optional `animation: NAME`) are retargeted with [`crate::retarget`]
//! (optional `map: FILE` for a mapping file). The project's own generated clip is named by
//! `file: builtin:default_walk`.
//!
//! `category` and the whole `excluded` list are kept in the parsed [`Manifest`] for tools and
//! readers; loading ignores them (an excluded file is neither read nor checked to exist). An
//! excluded entry must say why in `reason`.
//!
//! Errors name the manifest and the line of the offending entry.

use crate::clip::{Clip, MotionError};
use crate::library::MotionLibrary;
use crate::retarget::cache::RetargetCache;
use crate::retarget::mapping::MapOptions;
use serde::Deserialize;
use sim::Model;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Largest manifest read, bytes; the real ones are a few kB (mapping files have the same limit,
/// [`crate::retarget::mapping::MAX_MAPPING_BYTES`]).
pub const MAX_MANIFEST_BYTES: u64 = 1 << 20;

/// Deepest nesting of YAML flow collections (`[` and `{`) accepted in a manifest. The YAML
/// parser takes quadratic time in this depth (100,000 nested `[` took over 10 s before failing
/// on its own recursion limit); a manifest needs depth 2 at most.
pub const MAX_FLOW_DEPTH: usize = 32;

/// The `file` value naming the project's generated walking clip.
pub const BUILTIN_DEFAULT_WALK: &str = "builtin:default_walk";

/// A parsed manifest (before loading any clip).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Variable defaults (paths relative to the manifest).
    #[serde(default)]
    pub vars: BTreeMap<String, String>,
    /// Resampling rate for every clip (Hz).
    #[serde(default)]
    pub fps: Option<f64>,
    /// The clips of the dataset, in order (clip indices of the library follow it).
    pub clips: Vec<ClipEntry>,
    /// Files left out of the dataset, each with its reason (never loaded).
    #[serde(default)]
    pub excluded: Vec<ExcludedEntry>,
    /// Retarget options of every BVH, ASF/AMC and glTF entry (a mapping file's `[options]`
    /// override them per entry).
    #[serde(default)]
    pub retarget: MapOptions,
}

/// One `clips` entry.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ClipEntry {
    /// The motion file (relative to the manifest; `${VAR}`s allowed), or
    /// [`BUILTIN_DEFAULT_WALK`].
    pub file: String,
    /// Sampling weight (> 0; normalised over the clips); default 1.
    #[serde(default = "one")]
    pub weight: f64,
    /// Start of the time range within the clip (s); default 0.
    #[serde(default)]
    pub start: Option<f64>,
    /// End of the time range within the clip (s); default the clip's end.
    #[serde(default)]
    pub end: Option<f64>,
    /// `loop:` whether the clip loops; default the file's loop flag, or false with a range.
    #[serde(default, rename = "loop")]
    pub looping: Option<bool>,
    /// The clip's name; default the file stem.
    #[serde(default)]
    pub name: Option<String>,
    /// The file format (`deepmimic`, `bvh`, `amc`, `gltf`, `glb`); default from the extension.
    #[serde(default)]
    pub format: Option<String>,
    /// ASF/AMC: the skeleton (`.asf`) of an `.amc` motion (relative to the manifest; `${VAR}`s
    /// allowed).
    #[serde(default)]
    pub skeleton: Option<String>,
    /// glTF: the animation's name (default: the first).
    #[serde(default)]
    pub animation: Option<String>,
    /// BVH, ASF/AMC, glTF: a retargeting mapping file (see [`crate::retarget::mapping`]).
    #[serde(default)]
    pub map: Option<String>,
    /// Motion category (walk, run, dance, ...); informational, loading ignores it.
    #[serde(default)]
    pub category: Option<String>,
}

/// One `excluded` entry: a file that is not part of the dataset, and why. Nothing of it is
/// loaded or checked beyond its `reason` (which [`parse`] requires, non-empty).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExcludedEntry {
    /// The file left out, as a `clips` entry would name it.
    pub file: String,
    /// Why the file is left out; required and not empty (after trimming).
    #[serde(default)]
    pub reason: Option<String>,
    /// ASF/AMC: the skeleton of an `.amc` motion, as in `clips`.
    #[serde(default)]
    pub skeleton: Option<String>,
    /// A name for the excluded clip, as in `clips` (informational).
    #[serde(default)]
    pub name: Option<String>,
    /// Motion category, as in `clips`.
    #[serde(default)]
    pub category: Option<String>,
}

fn one() -> f64 {
    1.0
}

fn manifest_error(file: &Path, line: usize, message: impl Into<String>) -> MotionError {
    MotionError::Manifest {
        file: file.to_path_buf(),
        line,
        message: message.into(),
    }
}

/// 1-based line of the first line containing `needle` (0 if none).
fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .map_or(0, |i| i + 1)
}

/// 1-based line of the first line after line `after` (1-based; 0 = from the start) containing
/// `needle` (0 if none).
fn line_of_after(text: &str, after: usize, needle: &str) -> usize {
    text.lines()
        .skip(after)
        .position(|l| l.contains(needle))
        .map_or(0, |i| after + i + 1)
}

/// Every excluded entry has a non-empty `reason`.
fn check_excluded(m: &Manifest, text: &str, file: &Path) -> Result<(), MotionError> {
    let start = text
        .lines()
        .position(|l| l.starts_with("excluded:"))
        .unwrap_or(0);
    let mut after = start;
    for (i, entry) in m.excluded.iter().enumerate() {
        let line = line_of_after(text, after, &entry.file);
        after = after.max(line);
        let has_reason = entry
            .reason
            .as_deref()
            .is_some_and(|r| !r.trim().is_empty());
        if !has_reason {
            return Err(manifest_error(
                file,
                line,
                format!(
                    "excluded[{i}] {:?}: reason is missing or empty (say why the file is left \
                     out)",
                    entry.file
                ),
            ));
        }
    }
    Ok(())
}

/// Fails, naming the line, where YAML flow collections nest deeper than [`MAX_FLOW_DEPTH`]:
/// a scan of brackets outside quoted scalars and comments, linear in the text, before the YAML
/// parser sees it. (Brackets inside plain scalars are counted too: a conservative overcount.)
fn check_flow_depth(text: &str, file: &Path) -> Result<(), MotionError> {
    #[derive(PartialEq)]
    enum In {
        Plain,
        Single,
        Double,
        Comment,
    }
    let mut state = In::Plain;
    let (mut depth, mut line) = (0usize, 1usize);
    let mut prev = '\n';
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match state {
            In::Plain => match c {
                '[' | '{' => {
                    depth += 1;
                    if depth > MAX_FLOW_DEPTH {
                        return Err(manifest_error(
                            file,
                            line,
                            format!("'[' and '{{' nest deeper than {MAX_FLOW_DEPTH}"),
                        ));
                    }
                }
                ']' | '}' => depth = depth.saturating_sub(1),
                // A quote opens a quoted scalar only where a token starts.
                '\'' | '"' if prev.is_whitespace() || "[{,:-?".contains(prev) => {
                    state = if c == '"' { In::Double } else { In::Single };
                }
                '#' if prev.is_whitespace() => state = In::Comment,
                _ => {}
            },
            // `''` inside a single-quoted scalar is an escaped quote.
            In::Single if c == '\'' && chars.next_if_eq(&'\'').is_none() => state = In::Plain,
            In::Double if c == '"' => state = In::Plain,
            In::Double if c == '\\' && chars.next_if_eq(&'\n').is_some() => line += 1,
            In::Double if c == '\\' => {
                chars.next();
            }
            In::Comment if c == '\n' => state = In::Plain,
            _ => {}
        }
        if c == '\n' {
            line += 1;
        }
        prev = c;
    }
    Ok(())
}

/// Parses manifest text; `file` is used in error messages.
pub fn parse(text: &str, file: &Path) -> Result<Manifest, MotionError> {
    if text.len() as u64 > MAX_MANIFEST_BYTES {
        return Err(manifest_error(
            file,
            0,
            format!(
                "{} bytes, more than the limit of {MAX_MANIFEST_BYTES}",
                text.len()
            ),
        ));
    }
    check_flow_depth(text, file)?;
    let m: Manifest = serde_norway::from_str(text).map_err(|e| {
        let line = e.location().map_or(0, |l| l.line());
        let msg = e.to_string();
        // serde's message carries " at line L column C"; the line is reported separately.
        let msg = match msg.find(" at line ") {
            Some(i) => msg[..i].to_string(),
            None => msg,
        };
        manifest_error(file, line, msg)
    })?;
    if m.clips.is_empty() {
        return Err(manifest_error(
            file,
            line_of(text, "clips"),
            "no clips listed",
        ));
    }
    if let Some(fps) = m.fps {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(manifest_error(
                file,
                line_of(text, "fps"),
                format!("fps {fps} is not a positive number"),
            ));
        }
    }
    check_excluded(&m, text, file)?;
    Ok(m)
}

/// Expands `${NAME}` variables in `s` (module docs).
fn expand(s: &str, vars: &BTreeMap<String, String>, dir: &Path) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find("${") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 2..];
        let j = after
            .find('}')
            .ok_or_else(|| format!("unterminated variable in {s:?}"))?;
        let name = &after[..j];
        let value = match std::env::var(name) {
            Ok(v) if !v.is_empty() => v,
            _ => match vars.get(name) {
                // Absolute, so that the later resolution of relative file paths against `dir`
                // does not apply `dir` a second time when the manifest path is relative.
                Some(v) => std::path::absolute(dir.join(v))
                    .unwrap_or_else(|_| dir.join(v))
                    .display()
                    .to_string(),
                None => {
                    return Err(format!(
                        "unknown variable ${{{name}}} (set the environment variable or add it under vars:)"
                    ))
                }
            },
        };
        out.push_str(&value);
        rest = &after[j + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// Loads every clip of the manifest at `path` onto `model` and builds the library.
pub fn load_library(path: &Path, model: Arc<Model>) -> Result<MotionLibrary, MotionError> {
    load_library_cached(path, model, None)
}

/// [`load_library`], with the retargeted clips (BVH, ASF/AMC, `.glb`) read from and stored in
/// `cache` ([`crate::retarget::cache`]); a `.gltf` with its separate buffers is always
/// retargeted. With or without the cache, the library is the same bit for bit.
pub fn load_library_cached(
    path: &Path,
    model: Arc<Model>,
    cache: Option<&RetargetCache>,
) -> Result<MotionLibrary, MotionError> {
    let bytes = crate::readers::read_bounded(path, MAX_MANIFEST_BYTES).map_err(|source| {
        MotionError::Io {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let text = String::from_utf8(bytes)
        .map_err(|e| manifest_error(path, 0, format!("not UTF-8 text: {e}")))?;
    let manifest = parse(&text, path)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut clips = Vec::with_capacity(manifest.clips.len());
    for entry in &manifest.clips {
        let line = line_of(&text, &entry.file);
        let err = |msg: String| manifest_error(path, line, msg);
        if !(entry.weight.is_finite() && entry.weight > 0.0) {
            return Err(err(format!(
                "weight {} of {:?} is not a positive number",
                entry.weight, entry.file
            )));
        }
        let clip = load_entry(entry, &manifest, dir, &model, cache).map_err(|e| match e {
            MotionError::Config(m) => err(m),
            other => other,
        })?;
        clips.push((clip, entry.weight));
    }
    MotionLibrary::new(model, clips)
}

/// A manifest path value (`${VAR}`s expanded), relative paths resolved against `dir`.
fn entry_path(value: &str, manifest: &Manifest, dir: &Path) -> Result<PathBuf, MotionError> {
    let p = PathBuf::from(expand(value, &manifest.vars, dir).map_err(MotionError::Config)?);
    Ok(if p.is_relative() { dir.join(p) } else { p })
}

/// A BVH, ASF/AMC or glTF entry retargeted onto `model`.
fn retargeted(
    entry: &ClipEntry,
    manifest: &Manifest,
    dir: &Path,
    file: &Path,
    model: &Model,
    cache: Option<&RetargetCache>,
) -> Result<Clip, MotionError> {
    use crate::retarget::{self, cache::KeyInputs, mapping::MappingFile, RetargetOptions};
    let at = |e: &dyn std::fmt::Display| MotionError::Config(format!("{}: {e}", file.display()));
    let skeleton = entry
        .skeleton
        .as_deref()
        .map(|s| entry_path(s, manifest, dir))
        .transpose()?;
    let map_path = entry
        .map
        .as_deref()
        .map(|m| entry_path(m, manifest, dir))
        .transpose()?;
    let map = match &map_path {
        Some(m) => Some(MappingFile::load(m).map_err(|e| at(&e))?),
        None => None,
    };
    let defaults = RetargetOptions::default().with(&manifest.retarget);
    let options = match &map {
        Some(map) => defaults.with(&map.options),
        None => defaults,
    };
    let name = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let compute = || {
        let source =
            retarget::source::load_source(file, skeleton.as_deref(), entry.animation.as_deref())
                .map_err(|e| at(&e))?;
        let r = retarget::retarget(&source, model, map.as_ref(), &options, &name)
            .map_err(|e| at(&e))?;
        Ok(r.clip)
    };
    // A `.gltf` may name buffers in other files, which the key would not cover.
    let self_contained = !file
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gltf"));
    let Some(cache) = cache.filter(|_| self_contained) else {
        return compute();
    };
    // Unreadable inputs are left to the readers, whose errors say what is wrong.
    let read = |p: &Path| crate::readers::read_bounded(p, crate::readers::MAX_FILE_BYTES).ok();
    // `None`: unreadable; `Some(None)`: no such input.
    let read_optional = |p: Option<&Path>| match p {
        None => Some(None),
        Some(p) => read(p).map(Some),
    };
    let (Some(motion), Some(skeleton_bytes), Some(map_bytes)) = (
        read(file),
        read_optional(skeleton.as_deref()),
        read_optional(map_path.as_deref()),
    ) else {
        return compute();
    };
    let key = RetargetCache::key(&KeyInputs {
        motion: &motion,
        skeleton: skeleton_bytes.as_deref(),
        map: map_bytes.as_deref(),
        animation: entry.animation.as_deref(),
        name: &name,
        model,
        options: &options,
    });
    cache.get_or_compute(&key, compute)
}

/// One entry → one clip on the model (range cut, loop flag, resampling).
fn load_entry(
    entry: &ClipEntry,
    manifest: &Manifest,
    dir: &Path,
    model: &Arc<Model>,
    cache: Option<&RetargetCache>,
) -> Result<Clip, MotionError> {
    let mut clip = if entry.file == BUILTIN_DEFAULT_WALK {
        crate::default_clip::generate(model)?
    } else {
        let file = entry_path(&entry.file, manifest, dir)?;
        let format = match &entry.format {
            Some(f) => f.to_ascii_lowercase(),
            None => match file.extension().and_then(|e| e.to_str()) {
                Some("txt") | Some("json") => "deepmimic".to_string(),
                Some(e) => e.to_ascii_lowercase(),
                None => String::new(),
            },
        };
        match format.as_str() {
            "deepmimic" => crate::deepmimic_convert::load_on_ground(&file, model)?.0,
            "bvh" | "amc" | "gltf" | "glb" => {
                retargeted(entry, manifest, dir, &file, model, cache)?
            }
            other => {
                return Err(MotionError::Config(format!(
                    "{}: unknown clip format {other:?} (known: deepmimic, bvh, amc, gltf, glb)",
                    file.display()
                )))
            }
        }
    };
    if let Some(name) = &entry.name {
        clip.name = name.clone();
    }
    let ranged = entry.start.is_some() || entry.end.is_some();
    let looping = entry.looping.unwrap_or(clip.looping && !ranged);
    if ranged || manifest.fps.is_some() || looping != clip.looping {
        let one = MotionLibrary::new(model.clone(), vec![(clip, 1.0)])?;
        let c = one.clip(0);
        let start = entry.start.unwrap_or(0.0);
        let end = entry.end.unwrap_or(c.duration());
        let fps = manifest.fps.unwrap_or(c.fps);
        clip = one
            .cut_clip(0, start, end, fps, looping, c.name.clone())
            .map_err(|e| MotionError::Config(e.to_string()))?;
    }
    Ok(clip)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "\
clips:
  - file: builtin:default_walk
    category: walk
  - file: b.txt
excluded:
  - file: c.amc
    reason: \"joint limits\"
    skeleton: c.asf
    name: c_walk
    category: walk
  - file: d.txt
    reason: too short
";

    #[test]
    fn categories_and_excluded_entries_parse() {
        let m = parse(TEXT, Path::new("m.yaml")).unwrap();
        assert_eq!(m.clips[0].category.as_deref(), Some("walk"));
        assert_eq!(m.clips[1].category, None);
        assert_eq!(
            m.excluded,
            vec![
                ExcludedEntry {
                    file: "c.amc".into(),
                    reason: Some("joint limits".into()),
                    skeleton: Some("c.asf".into()),
                    name: Some("c_walk".into()),
                    category: Some("walk".into()),
                },
                ExcludedEntry {
                    file: "d.txt".into(),
                    reason: Some("too short".into()),
                    skeleton: None,
                    name: None,
                    category: None,
                },
            ]
        );
        // Without the key: no exclusions.
        let m = parse("clips:\n  - file: a.txt\n", Path::new("m.yaml")).unwrap();
        assert!(m.excluded.is_empty());
    }

    #[test]
    fn an_excluded_entry_needs_a_reason() {
        let cases = [
            // (text, line of the entry)
            ("clips:\n  - file: a.txt\nexcluded:\n  - file: x.txt\n", 4),
            (
                "clips:\n  - file: a.txt\nexcluded:\n  - file: y.txt\n    reason: ok\n  - file: x.txt\n    reason: \"  \"\n",
                6,
            ),
            (
                "clips:\n  - file: x.txt\nexcluded:\n  - file: x.txt\n    reason: \"\"\n",
                4,
            ),
        ];
        for (text, line) in cases {
            let e = parse(text, Path::new("m.yaml")).unwrap_err().to_string();
            assert!(e.starts_with(&format!("m.yaml:{line}: ")), "{text:?}: {e}");
            assert!(e.contains("\"x.txt\"") && e.contains("reason"), "{e}");
        }
        let e = parse(
            "clips:\n  - file: a.txt\nexcluded:\n  - file: x.txt\n    reason: r\n    weight: 1\n",
            Path::new("m.yaml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("weight"), "unknown fields are refused: {e}");
    }

    #[test]
    fn loading_ignores_categories_and_excluded_files() {
        let xml = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/amp_humanoid.xml");
        let model = Arc::new(sim::mjcf::load_file(xml).unwrap());
        let dir = std::env::temp_dir().join(format!("manifest-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.yaml");
        let text = "clips:\n  - file: builtin:default_walk\n    category: walk\nexcluded:\n  - file: does_not_exist.txt\n    reason: missing on purpose\n";
        std::fs::write(&path, text).unwrap();
        let lib = load_library(&path, model).unwrap();
        assert_eq!(lib.num_clips(), 1);
        assert_eq!(lib.clip(0).name, "default_walk");
    }
}
