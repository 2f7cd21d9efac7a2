//! NumPy `.npz` files: a zip archive (stored, no compression) of `.npy` arrays, format v1.0:
//! the magic `\x93NUMPY`, version 1.0, a little-endian u16 header length, then a Python dict
//! literal `{'descr': '<f8', 'fortran_order': False, 'shape': (T, N), }` padded with spaces
//! and a final `\n` to a multiple of 64 bytes, then the data in C order.

use super::ExportError;
use std::io::{Read, Write};
use std::path::Path;

/// One array to store.
pub enum NpyArray<'a> {
    /// Little-endian f64 values with a shape (`&[]` = a scalar).
    F64 {
        /// The array's dimensions.
        shape: Vec<usize>,
        /// Its values in C (row-major) order; as many as the product of `shape`.
        data: &'a [f64],
    },
    /// Fixed-width unicode strings (`<U{n}`), one dimension.
    Str(&'a [String]),
}

fn npy_bytes(arr: &NpyArray) -> Vec<u8> {
    let (descr, shape, body): (String, Vec<usize>, Vec<u8>) = match arr {
        NpyArray::F64 { shape, data } => (
            "<f8".into(),
            shape.clone(),
            data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ),
        NpyArray::Str(s) => {
            let width = s
                .iter()
                .map(|x| x.chars().count())
                .max()
                .unwrap_or(0)
                .max(1);
            let mut body = Vec::with_capacity(s.len() * width * 4);
            for x in s.iter() {
                let mut n = 0;
                for c in x.chars() {
                    body.extend((c as u32).to_le_bytes());
                    n += 1;
                }
                body.extend(std::iter::repeat_n(0u8, (width - n) * 4));
            }
            (format!("<U{width}"), vec![s.len()], body)
        }
    };
    let shape_s = match shape.len() {
        0 => "()".to_string(),
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_s}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + body.len());
    out.extend(b"\x93NUMPY\x01\x00");
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(body);
    out
}

/// Writes `arrays` (`name` without `.npy`) to an `.npz` file.
pub fn write(path: &Path, arrays: &[(&str, NpyArray)]) -> Result<(), ExportError> {
    let file = std::fs::File::create(path).map_err(|e| ExportError::file(path, e))?;
    let mut zip = zip::ZipWriter::new(file);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .large_file(false);
    for (name, arr) in arrays {
        zip.start_file(format!("{name}.npy"), opts)
            .map_err(|e| ExportError::file(path, e))?;
        zip.write_all(&npy_bytes(arr))
            .map_err(|e| ExportError::file(path, e))?;
    }
    zip.finish().map_err(|e| ExportError::file(path, e))?;
    Ok(())
}

/// An array read from an `.npz` as f64 (`<f8`, `<f4`, `<i8`, `<i4`, `<u8`, `<u4`; C order).
#[derive(Debug, Clone, PartialEq)]
pub struct F64Array {
    /// The array's dimensions.
    pub shape: Vec<usize>,
    /// Its values in C (row-major) order.
    pub data: Vec<f64>,
}

/// Reads array `name` (without `.npy`) from an `.npz` as f64 (integers converted).
pub fn read_f64(path: &Path, name: &str) -> Result<F64Array, ExportError> {
    let file = std::fs::File::open(path).map_err(|e| ExportError::file(path, e))?;
    let mut zip = zip::ZipArchive::new(file)
        .map_err(|e| ExportError::file(path, format!("not an .npz (zip) file: {e}")))?;
    let mut entry = zip
        .by_name(&format!("{name}.npy"))
        .map_err(|_| ExportError::file(path, format!("has no array {name:?}")))?;
    let mut bytes = Vec::new();
    entry
        .read_to_end(&mut bytes)
        .map_err(|e| ExportError::file(path, e))?;
    parse_npy_f64(&bytes).map_err(|m| ExportError::file(path, format!("array {name:?}: {m}")))
}

fn parse_npy_f64(b: &[u8]) -> Result<F64Array, String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("not a .npy array".into());
    }
    let (hlen, start) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = b
        .get(start..start + hlen)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or("truncated header")?;
    let field = |key: &str| -> Option<&str> {
        let i = header.find(&format!("'{key}':"))? + key.len() + 3;
        Some(header[i..].trim_start())
    };
    let descr = field("descr").ok_or("no descr")?;
    // Floats, and integers (numpy.savez(fps=30) stores an int64), little-endian or 1 byte.
    let (kind, width) = match descr.get(..5).unwrap_or("") {
        "'<f8'" => ('f', 8),
        "'<f4'" => ('f', 4),
        "'<i8'" => ('i', 8),
        "'<i4'" => ('i', 4),
        "'<u8'" => ('u', 8),
        "'<u4'" => ('u', 4),
        _ => {
            return Err(format!(
                "dtype {} is not <f8, <f4, <i8, <i4, <u8 or <u4",
                descr.split(',').next().unwrap_or("")
            ))
        }
    };
    if field("fortran_order").is_some_and(|f| f.starts_with("True")) {
        return Err("Fortran order is not supported".into());
    }
    let sh = field("shape").ok_or("no shape")?;
    let close = sh.find(')').ok_or("bad shape")?;
    let shape: Vec<usize> = sh[1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("bad shape entry {s:?}"))
        })
        .collect::<Result<_, _>>()?;
    let n: usize = shape.iter().product();
    let data = &b[start + hlen..];
    if data.len() < n * width {
        return Err(format!(
            "holds {} bytes, shape needs {}",
            data.len(),
            n * width
        ));
    }
    let values = (0..n)
        .map(|i| {
            let c = &data[i * width..(i + 1) * width];
            let b8 = || c.try_into().unwrap_or([0; 8]);
            let b4 = || c.try_into().unwrap_or([0; 4]);
            match (kind, width) {
                ('f', 8) => f64::from_le_bytes(b8()),
                ('f', _) => f32::from_le_bytes(b4()) as f64,
                ('i', 8) => i64::from_le_bytes(b8()) as f64,
                ('i', _) => i32::from_le_bytes(b4()) as f64,
                (_, 8) => u64::from_le_bytes(b8()) as f64,
                _ => u32::from_le_bytes(b4()) as f64,
            }
        })
        .collect();
    Ok(F64Array {
        shape,
        data: values,
    })
}

/// Reads a clip written by the retarget CLI or by `numpy.savez(q=[T, nq], fps=…)`.
pub fn read_clip(path: &Path, model: &sim::Model) -> Result<crate::Clip, ExportError> {
    let q = read_f64(path, "q")?;
    if q.shape.len() != 2 || q.shape[1] != model.nq || q.shape[0] == 0 {
        return Err(ExportError::file(
            path,
            format!(
                "q has shape {:?}, the model needs [T, {}]",
                q.shape, model.nq
            ),
        ));
    }
    let fps = read_f64(path, "fps")?;
    let fps = *fps
        .data
        .first()
        .ok_or_else(|| ExportError::file(path, "fps is empty"))?;
    let clip = crate::Clip {
        name: path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        fps,
        nq: model.nq,
        nv: model.nv,
        frames: q.data,
        looping: false,
    };
    clip.validate(model)
        .map_err(|e| ExportError::file(path, e))?;
    Ok(clip)
}
