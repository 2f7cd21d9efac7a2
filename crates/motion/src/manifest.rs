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
//! Errors name the manifest and the line of the offending entry.

use crate::clip::{Clip, MotionError};
use crate::library::MotionLibrary;
use serde::Deserialize;
use sim::Model;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    pub clips: Vec<ClipEntry>,
}

/// One `clips` entry.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ClipEntry {
    pub file: String,
    #[serde(default = "one")]
    pub weight: f64,
    #[serde(default)]
    pub start: Option<f64>,
    #[serde(default)]
    pub end: Option<f64>,
    #[serde(default, rename = "loop")]
    pub looping: Option<bool>,
    #[serde(default)]
    pub name: Option<String>,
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

/// Parses manifest text; `file` is used in error messages.
pub fn parse(text: &str, file: &Path) -> Result<Manifest, MotionError> {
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
    let text = std::fs::read_to_string(path).map_err(|source| MotionError::Io {
        path: path.to_path_buf(),
        source,
    })?;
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
        let clip = load_entry(entry, &manifest, dir, &model).map_err(|e| match e {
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
) -> Result<Clip, MotionError> {
    use crate::retarget::{self, mapping::MappingFile, RetargetOptions};
    let at = |e: &dyn std::fmt::Display| MotionError::Config(format!("{}: {e}", file.display()));
    let skeleton = entry
        .skeleton
        .as_deref()
        .map(|s| entry_path(s, manifest, dir))
        .transpose()?;
    let map = match entry.map.as_deref() {
        Some(m) => Some(MappingFile::load(&entry_path(m, manifest, dir)?).map_err(|e| at(&e))?),
        None => None,
    };
    let options = map
        .as_ref()
        .map(RetargetOptions::from_map)
        .unwrap_or_default();
    let source =
        retarget::source::load_source(file, skeleton.as_deref(), entry.animation.as_deref())
            .map_err(|e| at(&e))?;
    let name = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let r =
        retarget::retarget(&source, model, map.as_ref(), &options, &name).map_err(|e| at(&e))?;
    Ok(r.clip)
}

/// One entry → one clip on the model (range cut, loop flag, resampling).
fn load_entry(
    entry: &ClipEntry,
    manifest: &Manifest,
    dir: &Path,
    model: &Arc<Model>,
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
            "bvh" | "amc" | "gltf" | "glb" => retargeted(entry, manifest, dir, &file, model)?,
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
