//! Tensors on the wire: little-endian bytes with a dtype and a row-major shape.
//!
//! Decoding validates everything a client can get wrong (dtype, shape, byte count, finiteness)
//! and says what was wrong; encoding writes rows in place so a large batch is converted once.

use crate::error::ApiError;
use crate::pb::{DType, Tensor};
use bytes::Bytes;

/// Size in bytes of one element of `dtype` (0 for an unspecified dtype).
pub fn dtype_size(dtype: DType) -> usize {
    match dtype {
        DType::DtypeUnspecified => 0,
        DType::DtypeFloat32 | DType::DtypeInt32 => 4,
        DType::DtypeFloat64 | DType::DtypeInt64 => 8,
        DType::DtypeUint8 => 1,
    }
}

/// Reads a float tensor of exactly `shape` (float32 or float64) into f64 values.
/// `what` names the tensor in error messages (e.g. "actions").
pub fn decode_f64(
    tensor: Option<&Tensor>,
    what: &str,
    shape: &[usize],
) -> Result<Vec<f64>, ApiError> {
    let tensor = tensor.ok_or_else(|| ApiError::invalid(format!("{what} is missing")))?;
    let dtype = DType::try_from(tensor.dtype).map_err(|_| {
        ApiError::invalid(format!("{what} has an unknown dtype code {}", tensor.dtype))
    })?;
    if !matches!(dtype, DType::DtypeFloat32 | DType::DtypeFloat64) {
        return Err(ApiError::invalid(format!(
            "{what} must be float32 or float64, got {}",
            dtype.as_str_name()
        )));
    }
    check_shape(tensor, what, shape)?;
    let n: usize = shape.iter().product();
    let size = dtype_size(dtype);
    if tensor.data.len() != n * size {
        return Err(ApiError::invalid(format!(
            "{what} has {} data bytes, but shape {:?} of {} needs {}",
            tensor.data.len(),
            shape,
            dtype.as_str_name(),
            n * size
        )));
    }
    let values: Vec<f64> = match dtype {
        DType::DtypeFloat32 => tensor
            .data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
            .collect(),
        _ => tensor
            .data
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8-byte chunk")))
            .collect(),
    };
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        let row_len = shape.last().copied().unwrap_or(1).max(1);
        return Err(ApiError::invalid(format!(
            "{what} holds a non-finite value ({}) at row {}, column {}",
            values[k],
            k / row_len,
            k % row_len
        )));
    }
    Ok(values)
}

fn check_shape(tensor: &Tensor, what: &str, shape: &[usize]) -> Result<(), ApiError> {
    let ok = tensor.shape.len() == shape.len()
        && tensor
            .shape
            .iter()
            .zip(shape)
            .all(|(&a, &b)| a >= 0 && a as usize == b);
    if ok {
        Ok(())
    } else {
        Err(ApiError::invalid(format!(
            "{what} has shape {:?}, expected {:?}",
            tensor.shape, shape
        )))
    }
}

/// The leading dimension of a tensor whose trailing dimensions must be `tail`; for queries
/// whose batch size is chosen by the client.
pub fn leading_dim(tensor: Option<&Tensor>, what: &str, tail: &[usize]) -> Result<usize, ApiError> {
    let tensor = tensor.ok_or_else(|| ApiError::invalid(format!("{what} is missing")))?;
    if tensor.shape.len() != tail.len() + 1 || tensor.shape[0] < 0 {
        return Err(ApiError::invalid(format!(
            "{what} has shape {:?}, expected [n, {}]",
            tensor.shape,
            tail.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    Ok(tensor.shape[0] as usize)
}

/// A float32 tensor being filled row by row; `bytes` has its final size.
pub struct F32Tensor {
    /// Dimensions (the first is the row axis).
    pub shape: Vec<usize>,
    /// The values, little-endian float32, row-major.
    pub bytes: Vec<u8>,
}

impl F32Tensor {
    /// A tensor of `shape` filled with zeros.
    pub fn zeros(shape: &[usize]) -> Self {
        let n: usize = shape.iter().product();
        F32Tensor {
            shape: shape.to_vec(),
            bytes: vec![0; n * 4],
        }
    }

    /// Bytes of one row along the first axis.
    pub fn row_bytes(&self) -> usize {
        self.shape[1..].iter().product::<usize>() * 4
    }

    /// The wire message (dtype float32, the shape, the bytes as they are).
    pub fn into_proto(self) -> Tensor {
        Tensor {
            dtype: DType::DtypeFloat32 as i32,
            shape: self.shape.iter().map(|&d| d as i64).collect(),
            data: Bytes::from(self.bytes),
        }
    }
}

/// Writes `values` as little-endian float32 into `row` (which holds exactly that many).
#[inline]
pub fn write_f32(row: &mut [u8], values: &[f64]) {
    debug_assert_eq!(row.len(), values.len() * 4);
    for (dst, v) in row.chunks_exact_mut(4).zip(values) {
        dst.copy_from_slice(&(*v as f32).to_le_bytes());
    }
}

/// A float64 tensor from values.
pub fn f64_tensor(shape: &[usize], values: &[f64]) -> Tensor {
    debug_assert_eq!(shape.iter().product::<usize>(), values.len());
    let mut bytes = Vec::with_capacity(values.len() * 8);
    for v in values {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    Tensor {
        dtype: DType::DtypeFloat64 as i32,
        shape: shape.iter().map(|&d| d as i64).collect(),
        data: Bytes::from(bytes),
    }
}

/// A float32 tensor from values.
pub fn f32_tensor(shape: &[usize], values: &[f64]) -> Tensor {
    let mut t = F32Tensor::zeros(shape);
    write_f32(&mut t.bytes, values);
    t.into_proto()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensor(dtype: DType, shape: &[i64], data: Vec<u8>) -> Tensor {
        Tensor {
            dtype: dtype as i32,
            shape: shape.to_vec(),
            data: Bytes::from(data),
        }
    }

    #[test]
    fn float32_and_float64_round_trip() {
        let v = [1.5f64, -2.25, 0.0, 3.0];
        let t32 = f32_tensor(&[2, 2], &v);
        assert_eq!(decode_f64(Some(&t32), "x", &[2, 2]).unwrap(), v);
        let t64 = f64_tensor(&[2, 2], &v);
        assert_eq!(decode_f64(Some(&t64), "x", &[2, 2]).unwrap(), v);
    }

    #[test]
    fn errors_name_what_is_wrong() {
        let t = tensor(DType::DtypeFloat32, &[2, 3], vec![0; 24]);
        let e = decode_f64(Some(&t), "actions", &[2, 4]).unwrap_err();
        assert!(
            e.message.contains("shape [2, 3], expected [2, 4]"),
            "{}",
            e.message
        );
        let t = tensor(DType::DtypeInt32, &[2], vec![0; 8]);
        let e = decode_f64(Some(&t), "actions", &[2]).unwrap_err();
        assert!(e.message.contains("float32 or float64"), "{}", e.message);
        let t = tensor(DType::DtypeFloat32, &[2], vec![0; 7]);
        let e = decode_f64(Some(&t), "actions", &[2]).unwrap_err();
        assert!(e.message.contains("7 data bytes"), "{}", e.message);
        let mut bytes = vec![0u8; 8];
        bytes[4..].copy_from_slice(&f32::NAN.to_le_bytes());
        let t = tensor(DType::DtypeFloat32, &[1, 2], bytes);
        let e = decode_f64(Some(&t), "actions", &[1, 2]).unwrap_err();
        assert!(
            e.message.contains("non-finite") && e.message.contains("column 1"),
            "{}",
            e.message
        );
        let e = decode_f64(None, "actions", &[1]).unwrap_err();
        assert!(e.message.contains("missing"));
    }
}
