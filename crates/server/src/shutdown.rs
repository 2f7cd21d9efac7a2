//! The shutdown's pieces: a listener that can be closed under tonic, and the signals.
//!
//! The first signal starts the drain: every new rollout request is refused at once with
//! UNAVAILABLE (`ServerState::drain`), StepStreams end after their current step, health reports
//! NOT_SERVING; after the drain delay the listening socket is closed, so that connection
//! attempts are refused at once instead of waiting in its backlog (tonic stops accepting, but
//! holds the listener until every connection has closed), and the requests in flight get the
//! shutdown timeout. A second signal ends the drain at once.

use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use tokio::sync::mpsc;
use tokio_stream::Stream;
use tonic::transport::server::TcpIncoming;

/// The connections accepted on a listener until [`Closer::close`] drops it.
pub struct ClosableIncoming(Arc<Mutex<Option<TcpIncoming>>>);

/// Closes the listener of a [`ClosableIncoming`].
pub struct Closer(Arc<Mutex<Option<TcpIncoming>>>);

impl ClosableIncoming {
    /// The incoming connections of `incoming`, and the [`Closer`] that ends them.
    pub fn new(incoming: TcpIncoming) -> (Self, Closer) {
        let shared = Arc::new(Mutex::new(Some(incoming)));
        (ClosableIncoming(shared.clone()), Closer(shared))
    }
}

impl Closer {
    /// Closes the listening socket: later connection attempts are refused.
    pub fn close(&self) {
        let listener = self.0.lock().unwrap_or_else(|e| e.into_inner()).take();
        drop(listener);
    }
}

impl Stream for ClosableIncoming {
    type Item = std::io::Result<tokio::net::TcpStream>;

    fn poll_next(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        let mut guard = self.0.lock().unwrap_or_else(|e| e.into_inner());
        match guard.as_mut() {
            Some(incoming) => Pin::new(incoming).poll_next(cx),
            None => Poll::Ready(None),
        }
    }
}

/// The next shutdown signal; never, once the sender of `signals` is gone.
pub async fn next_signal(signals: &mut mpsc::Receiver<()>) {
    if signals.recv().await.is_none() {
        std::future::pending::<()>().await;
    }
}
