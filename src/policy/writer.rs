//! Writes the policy files of a running solve (its checkpoints) on a thread
//! of its own, so the solver does not wait for serialisation and I/O.

use std::cell::Cell;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::{Format, PolicyFile};

/// The least time between two checkpoints that [`CheckpointWriter::due`]
/// asks for (the first is due at once). Building a checkpoint's policy file
/// takes the solver a few milliseconds, which every iteration of a fast solve
/// paid (5-16% of the wall time of the corpus models); a solve killed outright
/// loses at most this much more work, and a stopped one writes its best policy
/// anyway.
pub const CHECKPOINT_INTERVAL: Duration = Duration::from_millis(250);

/// Writes the policy files of a solve's iterations on a thread of its own: each
/// file is written atomically; files that arrive while one is being written are
/// superseded by the newest.
pub struct CheckpointWriter {
    tx: Option<std::sync::mpsc::Sender<PolicyFile>>,
    handle: Option<std::thread::JoinHandle<Option<String>>>,
    /// When the last file was handed over.
    last: Cell<Option<Instant>>,
}

impl CheckpointWriter {
    /// Starts the writer thread for files at `path`, in the format of its
    /// extension ([`Format::for_path`]).
    pub fn start(path: PathBuf) -> Self {
        let format = Format::for_path(&path);
        Self::start_as(path, format)
    }

    /// Starts the writer thread for files at `path` in `format`.
    pub fn start_as(path: PathBuf, format: Format) -> Self {
        let (tx, rx) = std::sync::mpsc::channel::<PolicyFile>();
        let handle = std::thread::spawn(move || {
            let mut error = None;
            while let Ok(mut f) = rx.recv() {
                // Only the newest of the files waiting is worth writing.
                while let Ok(newer) = rx.try_recv() {
                    f = newer;
                }
                if let Err(e) = f.write_unsynced_as(&path, format) {
                    error.get_or_insert(e.to_string());
                }
            }
            error
        });
        CheckpointWriter {
            tx: Some(tx),
            handle: Some(handle),
            last: Cell::new(None),
        }
    }

    /// Whether a checkpoint is due: none was sent yet, or the last one was
    /// sent at least [`CHECKPOINT_INTERVAL`] ago. A solve asks before it builds
    /// one.
    pub fn due(&self) -> bool {
        self.last
            .get()
            .is_none_or(|t| t.elapsed() >= CHECKPOINT_INTERVAL)
    }

    /// Hands a file to the writer (newer files supersede waiting ones).
    pub fn send(&self, f: PolicyFile) {
        self.last.set(Some(Instant::now()));
        if let Some(tx) = &self.tx {
            // The writer only stops when the channel closes.
            let _ = tx.send(f);
        }
    }

    /// Waits for the last file; the first write error, if any.
    pub fn finish(mut self) -> Option<String> {
        drop(self.tx.take());
        match self.handle.take().map(std::thread::JoinHandle::join) {
            Some(Ok(e)) => e,
            Some(Err(_)) => Some("the policy writer thread panicked".into()),
            None => None,
        }
    }
}
