//! A gRPC sink that never holds up the simulation. The SDK's own gRPC sink blocks the logging
//! thread when its queue of 100 messages is full, which is what happens when the viewer stops
//! reading or dies without the connection reporting it, and a recording's drop then waits for that
//! thread for ever. [`LiveSink`] hands messages to a thread of its own through a large bounded
//! queue and never waits: when the queue is full, or the connection reports a failure, it stops
//! taking messages, remembers why, and its flush reports it (within a timeout). A thread stuck in
//! a dead connection is left behind, not joined.

use re_sdk::external::re_grpc_client::write::ClientConnectionState;
use re_sdk::log::LogMsg;
use re_sdk::sink::{GrpcSink, LogSink, SinkFlushError};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Messages the queue holds before the viewer is judged to have stopped taking them (about
/// 10 s of a two-robot grasp streamed every 10 ms).
const QUEUE_MESSAGES: usize = 50_000;

enum Cmd {
    Send(LogMsg),
    Flush {
        timeout: Duration,
        done: SyncSender<Result<(), SinkFlushError>>,
    },
}

/// A gRPC connection to a viewer, guarded as the module describes.
pub struct LiveSink {
    url: String,
    queue: SyncSender<Cmd>,
    failure: Arc<Mutex<Option<String>>>,
    flush_cap: Duration,
}

impl LiveSink {
    /// Connects to the viewer at `uri`; `flush_cap` bounds every flush.
    pub fn new(uri: re_sdk::external::re_uri::ProxyUri, flush_cap: Duration) -> LiveSink {
        let url = uri.to_string();
        let (queue, commands) = mpsc::sync_channel(QUEUE_MESSAGES);
        let failure = Arc::new(Mutex::new(None));
        let sink = GrpcSink::new(uri);
        let thread_failure = failure.clone();
        std::thread::Builder::new()
            .name("flexloop-rerun-live".into())
            .spawn(move || forward(sink, commands, thread_failure))
            .map(drop)
            .unwrap_or_else(|e| {
                *failure.lock().expect("not poisoned") = Some(format!("cannot start: {e}"));
            });
        LiveSink {
            url,
            queue,
            failure,
            flush_cap,
        }
    }

    fn fail(&self, why: String) {
        let mut f = self.failure.lock().expect("not poisoned");
        if f.is_none() {
            *f = Some(why);
        }
    }

    fn failed(&self) -> Option<String> {
        self.failure.lock().expect("not poisoned").clone()
    }
}

/// The thread between the recordings and the SDK's sink.
fn forward(sink: GrpcSink, commands: Receiver<Cmd>, failure: Arc<Mutex<Option<String>>>) {
    let severed = |sink: &GrpcSink| match sink.status() {
        ClientConnectionState::Disconnected(Err(e)) => Some(e.to_string()),
        ClientConnectionState::Disconnected(Ok(())) => Some("the connection closed".into()),
        _ => None,
    };
    for cmd in commands {
        match cmd {
            Cmd::Send(msg) => {
                if let Some(why) = severed(&sink) {
                    failure.lock().expect("not poisoned").get_or_insert(why);
                    continue;
                }
                sink.send(msg);
            }
            Cmd::Flush { timeout, done } => {
                let result = sink
                    .flush_blocking(timeout)
                    .and_then(|()| match severed(&sink) {
                        Some(why) => Err(SinkFlushError::failed(why)),
                        None => Ok(()),
                    });
                done.send(result).ok();
            }
        }
    }
}

impl LogSink for LiveSink {
    fn send(&self, msg: LogMsg) {
        if self.failed().is_some() {
            return;
        }
        match self.queue.try_send(Cmd::Send(msg)) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.fail(format!(
                "the viewer at {} stopped taking data ({QUEUE_MESSAGES} messages waiting)",
                self.url
            )),
            Err(TrySendError::Disconnected(_)) => {
                self.fail(format!("the connection to {} ended", self.url))
            }
        }
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        let failed = |why: String| SinkFlushError::failed(format!("{}: {why}", self.url));
        if let Some(why) = self.failed() {
            return Err(failed(why));
        }
        let timeout = timeout.min(self.flush_cap);
        let (done, result) = mpsc::sync_channel(1);
        match self.queue.try_send(Cmd::Flush { timeout, done }) {
            Ok(()) => {}
            Err(_) => {
                let why = format!("the viewer at {} stopped taking data", self.url);
                self.fail(why.clone());
                return Err(failed(why));
            }
        }
        // The forwarding thread first sends what is queued ahead of the flush, so allow it the
        // same time again.
        match result.recv_timeout(timeout.saturating_mul(2)) {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => {
                self.fail(e.to_string());
                Err(e)
            }
            Err(_) => {
                self.fail(format!(
                    "the viewer at {} did not take the recording within {} s",
                    self.url,
                    timeout.as_secs()
                ));
                Err(SinkFlushError::Timeout)
            }
        }
    }
}
