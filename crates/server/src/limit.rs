//! Requests over the message limit get RESOURCE_EXHAUSTED (DESIGN.md: over limits), not the
//! OUT_OF_RANGE of tonic's decoder.
//!
//! [`MessageLimitLayer`] wraps the request body of every call of the rollout service in a
//! [`LimitedBody`], which reads the 5-byte prefix of each gRPC message (compressed flag, then
//! the length, big-endian u32) as the bytes pass. A message longer than the limit ends the body
//! with a RESOURCE_EXHAUSTED status, which tonic's decoder passes on as the call's status: the
//! check comes before tonic's own (at the same limit) and before the message's bytes are read.
//! A unary call is answered with it; a StepStream ends with it (after the messages before it).

use crate::error::ApiError;
use bytes::Bytes;
use http_body::{Body as HttpBody, Frame, SizeHint};
use std::pin::Pin;
use std::task::{ready, Context, Poll};
use tonic::body::Body;
use tonic::Status;

/// Calls whose path starts with this (the rollout service) are checked.
const ROLLOUT_PATH: &str = "/rollout.v1.Rollout/";

/// The layer of [`MessageLimit`]: requests of the rollout service over `limit` bytes.
#[derive(Clone, Copy, Debug)]
pub struct MessageLimitLayer {
    /// Largest request message (bytes): the server's `max_message_bytes`.
    pub limit: usize,
}

impl<S> tower_layer::Layer<S> for MessageLimitLayer {
    type Service = MessageLimit<S>;

    fn layer(&self, inner: S) -> MessageLimit<S> {
        MessageLimit {
            inner,
            limit: self.limit,
        }
    }
}

/// A service whose rollout calls' request bodies are [`LimitedBody`]s.
#[derive(Clone, Debug)]
pub struct MessageLimit<S> {
    inner: S,
    limit: usize,
}

impl<S> tower_service::Service<http::Request<Body>> for MessageLimit<S>
where
    S: tower_service::Service<http::Request<Body>>,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = S::Future;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), S::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<Body>) -> S::Future {
        let Some(method) = req.uri().path().strip_prefix(ROLLOUT_PATH) else {
            return self.inner.call(req);
        };
        let method = method.to_string();
        let limit = self.limit;
        self.inner
            .call(req.map(|body| Body::new(LimitedBody::new(body, method, limit))))
    }
}

/// A request body that ends with RESOURCE_EXHAUSTED at the prefix of a message over `limit`
/// bytes (the bytes of the messages before it pass unchanged).
pub struct LimitedBody {
    inner: Body,
    /// The rollout method called (e.g. "Step"), for the message.
    method: String,
    limit: usize,
    /// The message prefix read so far (`have` bytes of 5).
    prefix: [u8; 5],
    have: usize,
    /// Bytes of the current message still to pass.
    left: u64,
    /// The status to end with, after the bytes before the offending prefix have passed.
    error: Option<Status>,
}

impl LimitedBody {
    /// Wraps the body of a call to rollout method `method`, with messages of at most `limit`
    /// bytes.
    pub fn new(inner: Body, method: String, limit: usize) -> Self {
        LimitedBody {
            inner,
            method,
            limit,
            prefix: [0; 5],
            have: 0,
            left: 0,
            error: None,
        }
    }

    /// Reads the message prefixes in `data`; at one over the limit, returns where in `data`
    /// that prefix starts (0 when it began in an earlier chunk) and the status to end with.
    fn scan(&mut self, data: &[u8]) -> Option<(usize, Status)> {
        let mut i = 0;
        let mut prefix_start = 0;
        while i < data.len() {
            if self.left > 0 {
                let n = self.left.min((data.len() - i) as u64);
                self.left -= n;
                i += n as usize;
                continue;
            }
            if self.have == 0 {
                prefix_start = i;
            }
            self.prefix[self.have] = data[i];
            self.have += 1;
            i += 1;
            if self.have == self.prefix.len() {
                self.have = 0;
                let p = &self.prefix;
                let len = u32::from_be_bytes([p[1], p[2], p[3], p[4]]) as u64;
                if len > self.limit as u64 {
                    return Some((prefix_start, self.too_large(len)));
                }
                self.left = len;
            }
        }
        None
    }

    fn too_large(&self, len: u64) -> Status {
        ApiError::exhausted(format!(
            "the {} request message is {len} bytes, over the server's message limit of {} \
             bytes (--max-message-mib)",
            self.method, self.limit
        ))
        .into_status()
    }
}

impl HttpBody for LimitedBody {
    type Data = Bytes;
    type Error = Status;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Status>>> {
        let this = &mut *self;
        if let Some(status) = this.error.take() {
            return Poll::Ready(Some(Err(status)));
        }
        let frame = match ready!(Pin::new(&mut this.inner).poll_frame(cx)) {
            Some(Ok(frame)) => frame,
            other => return Poll::Ready(other),
        };
        let data = match frame.into_data() {
            Ok(data) => data,
            Err(trailers) => return Poll::Ready(Some(Ok(trailers))),
        };
        Poll::Ready(Some(match this.scan(&data) {
            None => Ok(Frame::data(data)),
            Some((0, status)) => Err(status),
            Some((before, status)) => {
                this.error = Some(status);
                Ok(Frame::data(data.slice(..before)))
            }
        }))
    }

    fn is_end_stream(&self) -> bool {
        self.error.is_none() && self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        // Possibly fewer bytes than the inner body's.
        let mut hint = SizeHint::new();
        hint.set_upper(self.inner.size_hint().upper().unwrap_or(u64::MAX));
        hint
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(len: u32) -> Vec<u8> {
        let mut m = vec![0];
        m.extend_from_slice(&len.to_be_bytes());
        m.resize(5 + len as usize, 7);
        m
    }

    #[test]
    fn finds_the_first_message_over_the_limit() {
        let body = || LimitedBody::new(Body::empty(), "Step".into(), 10);
        let mut bytes = message(10);
        bytes.extend(message(3));
        let over = bytes.len();
        bytes.extend(message(11));
        // In one chunk: the bytes before the offending prefix may pass.
        let (at, status) = body().scan(&bytes).expect("the 11-byte message is over");
        assert_eq!(at, over);
        assert_eq!(status.code(), tonic::Code::ResourceExhausted);
        assert_eq!(
            status.message(),
            "the Step request message is 11 bytes, over the server's message limit of 10 bytes \
             (--max-message-mib)"
        );
        // Split: the chunk that completes a prefix begun in an earlier chunk passes nothing.
        let mut b = body();
        assert!(b.scan(&bytes[..over + 2]).is_none());
        let (at, _) = b.scan(&bytes[over + 2..]).expect("over");
        assert_eq!(at, 0);
        // Messages at the limit pass, also split anywhere.
        let mut b = body();
        for chunk in message(10).repeat(3).chunks(4) {
            assert!(b.scan(chunk).is_none());
        }
    }
}
