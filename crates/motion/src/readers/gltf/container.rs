//! glTF container level: the GLB header and chunks, the JSON document (parsed and validated by
//! the `gltf` crate), buffer data (GLB `BIN` chunk, `data:` URIs, external files) and
//! bounds-checked accessor decoding.
//!
//! The GLB container is split here rather than by the `gltf` crate so that every malformed
//! header is reported with its byte offset (and none can trip an arithmetic overflow).

use crate::readers::error::{Location, ReadError};
use base64::Engine as _;
use glam::DVec4;
use std::path::Path;

/// A parsed glTF document with its buffers.
pub(super) struct Container {
    pub doc: ::gltf::Document,
    /// Data of each buffer (at least the declared `byteLength`).
    pub buffers: Vec<Vec<u8>>,
    /// For a GLB: file offset of the `BIN` chunk's data (buffer 0 when it uses the chunk).
    pub bin_offset: Option<u64>,
    /// Name for messages.
    pub file: String,
}

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

fn u32_at(bytes: &[u8], at: usize) -> Option<u32> {
    let b = bytes.get(at..at + 4)?;
    Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// Splits a GLB into its JSON chunk (and its file offset) and optional BIN chunk.
fn split_glb<'a>(bytes: &'a [u8], file: &str) -> Result<GlbParts<'a>, ReadError> {
    let err = |at: usize, msg: String| ReadError::at_byte(file, at as u64, msg);
    let version =
        u32_at(bytes, 4).ok_or_else(|| err(bytes.len(), "GLB header is cut short".into()))?;
    if version != 2 {
        return Err(err(
            4,
            format!("GLB version {version}, only 2 is supported"),
        ));
    }
    let length = u32_at(bytes, 8)
        .ok_or_else(|| err(bytes.len(), "GLB header is cut short".into()))?
        as usize;
    if length != bytes.len() {
        return Err(err(
            8,
            format!(
                "GLB header says {length} bytes, the file has {}",
                bytes.len()
            ),
        ));
    }
    let mut chunks = Vec::new();
    let mut at = 12usize;
    while at < bytes.len() {
        let (Some(len), Some(ty)) = (u32_at(bytes, at), u32_at(bytes, at + 4)) else {
            return Err(err(at, "chunk header is cut short".into()));
        };
        let start = at + 8;
        let end = start
            .checked_add(len as usize)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| {
                err(
                    at,
                    format!("chunk of {len} bytes runs past the end of the file"),
                )
            })?;
        chunks.push((at, ty, start, end));
        at = end;
    }
    let Some(&(json_at, ty, start, end)) = chunks.first() else {
        return Err(err(12, "GLB has no JSON chunk".into()));
    };
    if ty != CHUNK_JSON {
        return Err(err(json_at + 4, "first GLB chunk is not JSON".into()));
    }
    let bin = match chunks.get(1) {
        Some(&(_, CHUNK_BIN, s, e)) => Some((s, &bytes[s..e])),
        _ => None,
    };
    Ok(GlbParts {
        json: &bytes[start..end],
        json_offset: start,
        bin,
    })
}

struct GlbParts<'a> {
    json: &'a [u8],
    json_offset: usize,
    bin: Option<(usize, &'a [u8])>,
}

/// Byte offset of 1-based (line, column) in `text` (serde_json counts columns in bytes).
fn offset_of(text: &[u8], line: usize, column: usize) -> usize {
    let mut at = 0;
    for _ in 1..line {
        match text[at..].iter().position(|&b| b == b'\n') {
            Some(i) => at += i + 1,
            None => return text.len(),
        }
    }
    (at + column.saturating_sub(1)).min(text.len())
}

/// Parses and validates the JSON, then loads the buffers. External URIs are resolved against
/// `base` (the directory of the file) and refused when `base` is `None`.
pub(super) fn open(bytes: &[u8], file: &str, base: Option<&Path>) -> Result<Container, ReadError> {
    let (json, json_offset, bin) = if bytes.starts_with(GLB_MAGIC) {
        let parts = split_glb(bytes, file)?;
        (parts.json, Some(parts.json_offset), parts.bin)
    } else {
        (bytes, None, None)
    };
    let root = ::gltf::Gltf::from_slice_without_validation(json)
        .map_err(|e| document_error(e, json, json_offset, file))?
        .document
        .into_json();
    check_before_validation(&root, file)?;
    let doc = ::gltf::Document::from_json(root)
        .map_err(|e| document_error(e, json, json_offset, file))?;
    let mut buffers = Vec::new();
    let mut bin_offset = None;
    for buffer in doc.buffers() {
        let i = buffer.index();
        let item = format!("buffers[{i}]");
        let at_item = |msg: String| ReadError::new(file, Location::Item(item.clone()), msg);
        let data = match buffer.source() {
            ::gltf::buffer::Source::Bin => {
                let (offset, data) = bin.ok_or_else(|| {
                    at_item("refers to a GLB BIN chunk the file does not have".into())
                })?;
                bin_offset = Some(offset as u64);
                data.to_vec()
            }
            ::gltf::buffer::Source::Uri(uri) => load_uri(uri, base).map_err(at_item)?,
        };
        if data.len() < buffer.length() {
            return Err(at_item(format!(
                "holds {} bytes but declares byteLength {}",
                data.len(),
                buffer.length()
            )));
        }
        buffers.push(data);
    }
    Ok(Container {
        doc,
        buffers,
        bin_offset,
        file: file.to_string(),
    })
}

/// The checks the `gltf` crate's validation assumes: it indexes `accessors` with a mesh
/// primitive's `POSITION` attribute unchecked (and panics when the index is out of range).
fn check_before_validation(root: &::gltf::json::Root, file: &str) -> Result<(), ReadError> {
    use ::gltf::json::mesh::Semantic;
    use ::gltf::json::validation::Checked;
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let Some(index) = primitive
                .attributes
                .get(&Checked::Valid(Semantic::Positions))
            else {
                continue;
            };
            if index.value() >= root.accessors.len() {
                let item = format!("meshes[{m}].primitives[{p}].attributes.POSITION");
                let msg = format!(
                    "accessor {} does not exist (the file has {} accessors)",
                    index.value(),
                    root.accessors.len()
                );
                return Err(ReadError::new(file, Location::Item(item), msg));
            }
        }
    }
    Ok(())
}

fn document_error(
    e: ::gltf::Error,
    json: &[u8],
    json_offset: Option<usize>,
    file: &str,
) -> ReadError {
    match e {
        ::gltf::Error::Deserialize(e) => {
            let msg = e.to_string();
            let msg = msg
                .rfind(" at line ")
                .map_or(msg.clone(), |i| msg[..i].to_string());
            let loc = match (json_offset, e.line()) {
                (_, 0) => Location::File,
                (Some(base), line) => {
                    Location::Byte((base + offset_of(json, line, e.column())) as u64)
                }
                (None, line) => Location::LineColumn(line, e.column()),
            };
            ReadError::new(file, loc, format!("invalid glTF JSON: {msg}"))
        }
        ::gltf::Error::Validation(errors) => {
            let (path, first) = errors
                .first()
                .map(|(p, e)| (p.to_string(), e.to_string()))
                .unwrap_or_default();
            let more = if errors.len() > 1 {
                format!(" (and {} more validation errors)", errors.len() - 1)
            } else {
                String::new()
            };
            ReadError::new(
                file,
                Location::Item(path),
                format!("invalid glTF: {first}{more}"),
            )
        }
        other => ReadError::in_file(file, format!("invalid glTF: {other}")),
    }
}

/// Data of a buffer URI: `data:…;base64,…` or a file relative to `base`.
fn load_uri(uri: &str, base: Option<&Path>) -> Result<Vec<u8>, String> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, payload) = rest
            .split_once(";base64,")
            .ok_or_else(|| "only base64 data URIs are supported".to_string())?;
        return base64::engine::general_purpose::STANDARD
            .decode(payload.trim())
            .map_err(|e| format!("bad base64 data URI: {e}"));
    }
    if uri.contains("://") {
        return Err(format!("buffer URI '{uri}' is not a relative file path"));
    }
    let Some(base) = base else {
        return Err(format!(
            "external buffer '{uri}' cannot be resolved when parsing bytes; use load()"
        ));
    };
    let path = base.join(percent_decode(uri));
    crate::readers::read_bounded(&path, crate::readers::MAX_FILE_BYTES)
        .map_err(|e| format!("cannot read external buffer {}: {e}", path.display()))
}

/// Decodes `%XX` escapes of a URI path (invalid escapes are kept as written).
fn percent_decode(uri: &str) -> String {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// What an accessor must hold.
#[derive(Clone, Copy)]
pub(super) struct Expect {
    /// Components per element (1 SCALAR, 3 VEC3, 4 VEC4).
    pub dims: usize,
    /// Whether normalised integer components are allowed (rotations).
    pub normalized_ok: bool,
}

impl Container {
    fn accessor_error(&self, index: usize, at: Option<u64>, msg: String) -> ReadError {
        match at {
            Some(b) => ReadError::at_byte(&self.file, b, format!("accessors[{index}]: {msg}")),
            None => ReadError::new(
                &self.file,
                Location::Item(format!("accessors[{index}]")),
                msg,
            ),
        }
    }

    /// Decodes an accessor into elements of up to four f64 components (unused ones 0),
    /// checking type, bounds and finiteness.
    pub fn read(&self, acc: &::gltf::Accessor, expect: Expect) -> Result<Vec<DVec4>, ReadError> {
        use ::gltf::accessor::DataType;
        let index = acc.index();
        let fail = |msg: String| self.accessor_error(index, None, msg);
        if acc.sparse().is_some() {
            return Err(fail("sparse accessors are not supported".into()));
        }
        let dims = acc.dimensions().multiplicity();
        if dims != expect.dims {
            return Err(fail(format!(
                "has {dims} components per element, expected {}",
                expect.dims
            )));
        }
        let ty = acc.data_type();
        let normalized = acc.normalized();
        type Decode = fn(&[u8]) -> f64;
        let (size, decode): (usize, Decode) = match ty {
            DataType::F32 => (4, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64),
            DataType::I8 if expect.normalized_ok && normalized => {
                (1, |b| (b[0] as i8 as f64 / 127.0).max(-1.0))
            }
            DataType::U8 if expect.normalized_ok && normalized => (1, |b| b[0] as f64 / 255.0),
            DataType::I16 if expect.normalized_ok && normalized => (2, |b| {
                (i16::from_le_bytes([b[0], b[1]]) as f64 / 32767.0).max(-1.0)
            }),
            DataType::U16 if expect.normalized_ok && normalized => {
                (2, |b| u16::from_le_bytes([b[0], b[1]]) as f64 / 65535.0)
            }
            _ => {
                return Err(fail(format!(
                    "component type {ty:?} (normalized {normalized}) is not allowed here"
                )))
            }
        };
        let view = acc.view().ok_or_else(|| fail("has no bufferView".into()))?;
        let data = &self.buffers[view.buffer().index()];
        let (v_off, v_len) = (view.offset(), view.length());
        let view_end = v_off.checked_add(v_len).filter(|&e| e <= data.len());
        let Some(view_end) = view_end else {
            return Err(fail(format!(
                "bufferView {} runs past its buffer",
                view.index()
            )));
        };
        let view_data = &data[v_off..view_end];
        let elem = size * dims;
        let stride = view.stride().unwrap_or(elem);
        if stride < elem {
            return Err(fail(format!(
                "byteStride {stride} is smaller than an element ({elem})"
            )));
        }
        let count = acc.count();
        let start = acc.offset();
        let file_at = |off: usize| {
            (view.buffer().index() == 0)
                .then_some(self.bin_offset)
                .flatten()
                .map(|b| b + (v_off + off) as u64)
        };
        let end = count
            .checked_sub(1)
            .and_then(|c| c.checked_mul(stride))
            .and_then(|x| x.checked_add(start))
            .and_then(|x| x.checked_add(elem));
        match end {
            Some(end) if end <= view_data.len() => {}
            _ => {
                return Err(self.accessor_error(
                    index,
                    file_at(start.min(v_len)),
                    format!("{count} elements at offset {start} do not fit in bufferView {} ({v_len} bytes)", view.index()),
                ))
            }
        }
        let mut out = Vec::with_capacity(count);
        for k in 0..count {
            let at = start + k * stride;
            let mut v = [0.0f64; 4];
            for (c, slot) in v.iter_mut().enumerate().take(dims) {
                *slot = decode(&view_data[at + c * size..at + (c + 1) * size]);
                if !slot.is_finite() {
                    return Err(self.accessor_error(
                        index,
                        file_at(at),
                        format!("element {k} is not finite"),
                    ));
                }
            }
            out.push(DVec4::from_array(v));
        }
        Ok(out)
    }
}
