//! Threads of their own for the requests that must answer whatever else is going on: one for
//! reads (`status`, `stats`, `controller_list`, which only copy the loop's board) and one for
//! the safe requests (`estop`, `disarm`, which go through the loop's safety lane). Nothing
//! else runs on them, so they never wait for tokio's blocking pool, a file or a mutex another
//! request holds. A connection has at most one request in flight, so a queue holds at most
//! one job per connection.

use std::panic::AssertUnwindSafe;
use std::sync::mpsc;

use tokio::sync::oneshot;

use super::protocol::{ErrorBody, ReplyErrorKind};

type Job = Box<dyn FnOnce() + Send>;

/// One thread taking jobs in order; it ends when the lane is dropped.
#[derive(Debug)]
pub struct Lane {
    jobs: mpsc::Sender<Job>,
}

impl Lane {
    pub fn spawn(name: &str) -> std::io::Result<Lane> {
        let (jobs, rx) = mpsc::channel::<Job>();
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                for job in rx {
                    // A panic fails its own request (its reply sender is dropped), not the lane.
                    let _ = std::panic::catch_unwind(AssertUnwindSafe(job));
                }
            })?;
        Ok(Lane { jobs })
    }

    /// Runs `f` on the lane's thread; a panic in it becomes an `internal` error.
    pub async fn run<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, ErrorBody> {
        let (tx, rx) = oneshot::channel();
        let sent = self.jobs.send(Box::new(move || {
            let _ = tx.send(f());
        }));
        let internal = || {
            ErrorBody::new(
                ReplyErrorKind::Internal,
                "the daemon failed answering this request (logged); it was not carried out",
            )
        };
        if sent.is_err() {
            tracing::error!("control plane: a request lane has stopped");
            return Err(internal());
        }
        rx.await.map_err(|_| {
            tracing::error!("control plane: the service panicked answering a request");
            internal()
        })
    }
}
