//! Response sizes, estimated from a request before any work is done and checked against the
//! server's message limit: a response that could not be sent is refused, not computed.

use crate::error::ApiError;

/// Upper bound of the bytes of a response besides its tensors' data (field tags, lengths,
/// dtypes and shapes of its few tensors).
pub const FRAME_BYTES: u64 = 4096;

/// The estimated encoded size (bytes) of a response of `count` items of `per_item` bytes each
/// plus `fixed` bytes; over `limit` bytes it is refused with RESOURCE_EXHAUSTED, saying the
/// estimate, the limit and the most items that fit. `rpc` and `items` name the request and its
/// items in the message (e.g. "QueryDynamics", "states").
pub fn check(
    rpc: &str,
    items: &str,
    count: usize,
    per_item: u64,
    fixed: u64,
    limit: usize,
) -> Result<u64, ApiError> {
    let bytes = (count as u64)
        .saturating_mul(per_item)
        .saturating_add(fixed);
    if bytes <= limit as u64 {
        return Ok(bytes);
    }
    let fit = (limit as u64).saturating_sub(fixed) / per_item.max(1);
    Err(ApiError::exhausted(format!(
        "a {rpc} response of {count} {items} would take about {bytes} bytes, over the server's \
         message limit of {limit} bytes; at most {fit} {items} fit in one request"
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn over_the_limit_says_the_estimate_the_limit_and_what_fits() {
        assert_eq!(check("Q", "states", 10, 100, 50, 1050), Ok(1050));
        let e = check("QueryDynamics", "states", 11, 100, 50, 1050).unwrap_err();
        assert_eq!(e.code, tonic::Code::ResourceExhausted);
        assert_eq!(
            e.message,
            "a QueryDynamics response of 11 states would take about 1150 bytes, over the \
             server's message limit of 1050 bytes; at most 10 states fit in one request"
        );
    }
}
