//! Long work (a solve, a simulation) on a worker thread while the calling
//! thread, with the GIL released, waits for it: it hands the worker's messages
//! to Python (progress callbacks run on the calling thread, one message at a
//! time while the worker waits) and checks for signals every [`POLL`], so
//! Ctrl-C (`KeyboardInterrupt`) reaches the work through a [`StopFlag`] within
//! that time.

use std::sync::mpsc::{self, RecvTimeoutError, Sender};
use std::time::Duration;

use pyo3::prelude::*;
use sperseus::solve::StopFlag;

use crate::errors::{internal_error, panic_message};

/// How often the waiting thread checks for signals.
pub(crate) const POLL: Duration = Duration::from_millis(50);

/// Stack of the worker thread: as large as the one the library parses models
/// on, since diagram operations recurse (only what is used is committed).
pub(crate) const STACK_BYTES: usize = 256 << 20;

/// The worker's end of the message channel.
pub(crate) struct Reporter<M> {
    tx: Sender<(M, Sender<()>)>,
}

impl<M> Reporter<M> {
    /// Hands `m` to the calling thread and waits until Python has handled it
    /// (so what the handler does, like setting the stop flag, happens before
    /// the work goes on).
    pub(crate) fn send(&self, m: M) {
        let (ack, done) = mpsc::channel();
        if self.tx.send((m, ack)).is_ok() {
            // An error only means the message was dropped unhandled.
            let _ = done.recv();
        }
    }
}

/// What came of the work, and the first Python error seen while waiting: a
/// signal's (`KeyboardInterrupt`) or a message handler's. Either set `stop`.
pub(crate) struct Waited<T> {
    /// The work's result (it ran to its end, early if it obeyed `stop`).
    pub result: T,
    /// The first Python exception raised while waiting.
    pub error: Option<PyErr>,
}

/// Runs `work` on a worker thread with the GIL released. Every message the
/// work sends is handed to `on_message` on the calling thread, with the GIL,
/// until `on_message` fails; signals are checked every [`POLL`] until the
/// first error. The first error
/// (of a signal handler or of `on_message`) sets `stop` and is returned in
/// [`Waited::error`]; the work is always waited for. A panic of the work is a
/// `SperseusError`.
pub(crate) fn run<T, M>(
    py: Python<'_>,
    stop: &StopFlag,
    work: impl FnOnce(&Reporter<M>) -> T + Send,
    mut on_message: impl FnMut(Python<'_>, M) -> PyResult<()> + Send,
) -> PyResult<Waited<T>>
where
    T: Send,
    M: Send,
{
    py.detach(|| {
        let (tx, rx) = mpsc::channel::<(M, Sender<()>)>();
        std::thread::scope(|s| {
            let worker = std::thread::Builder::new()
                .name("sperseus".into())
                .stack_size(STACK_BYTES)
                .spawn_scoped(s, move || {
                    // `tx` is dropped when the work ends, which ends the wait.
                    let reporter = Reporter { tx };
                    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(&reporter)))
                })
                .map_err(|e| internal_error(&format!("cannot start a worker thread: {e}")))?;
            let mut error: Option<PyErr> = None;
            // Messages reach Python until `on_message` fails (after Ctrl-C
            // too: the work's last messages tell where it stopped).
            let mut delivering = true;
            loop {
                let got = rx.recv_timeout(POLL);
                let ended = matches!(got, Err(RecvTimeoutError::Disconnected));
                Python::attach(|py| {
                    if let Ok((m, ack)) = got {
                        if delivering {
                            if let Err(e) = on_message(py, m) {
                                stop.stop();
                                delivering = false;
                                error.get_or_insert(e);
                            }
                        }
                        let _ = ack.send(());
                    }
                    if error.is_none() {
                        if let Err(e) = py.check_signals() {
                            stop.stop();
                            error = Some(e);
                        }
                    }
                });
                if ended {
                    break;
                }
            }
            match worker.join() {
                Ok(Ok(result)) => Ok(Waited { result, error }),
                Ok(Err(panic)) | Err(panic) => Err(internal_error(&panic_message(panic.as_ref()))),
            }
        })
    })
}
