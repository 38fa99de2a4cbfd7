//! `attitude fuse` as a pipeline: read → filter → write in threads joined by bounded channels,
//! so the stages overlap on the machine's cores instead of running one after another.
//!
//! ```text
//!  reader thread (+ its chunk decoders) ──samples──> filter (this thread) ──estimates──> writer thread
//! ```
//!
//! Batches travel in file order and the filter is the one `fuser::fuse_offline` runs, one
//! sample after another, so the output has the bytes of the phased command. Nothing is kept
//! but the batches in flight: the memory does not grow with the file.

use anyhow::{anyhow, Result};
use fuser::filter::Filter;
use shared::{Attitude, ImuSample};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::time::{Duration, Instant};

/// Batches in flight between two stages (each about one chunk, ≈ 1000 samples): enough to
/// ride out a stage's hiccup, little memory.
const QUEUE_BATCHES: usize = 8;
/// Samples per batch when the input is already in memory.
const BATCH_SAMPLES: usize = 4096;

/// What the pipeline produced.
#[derive(Debug, Default)]
pub struct Outcome {
    /// Estimates written.
    pub estimates: usize,
    /// Time spent in the filter's steps.
    pub filter_time: Duration,
}

/// Runs `filter` over the batches `produce` sends (it runs on a thread of its own and returns
/// what it read, `R`), handing every batch and its estimates to `write` on a third thread.
/// `produce` must stop when its send fails (the pipeline gave up). Returns the producer's
/// result and the outcome.
pub fn run<R: Send>(
    filter: &mut dyn Filter,
    produce: impl FnOnce(SyncSender<Vec<ImuSample>>) -> Result<R> + Send,
    mut write: impl FnMut(Vec<ImuSample>, Vec<Attitude>) -> Result<()> + Send,
) -> Result<(R, Outcome)> {
    let (sample_tx, sample_rx) = sync_channel::<Vec<ImuSample>>(QUEUE_BATCHES);
    std::thread::scope(|scope| {
        let producer = scope.spawn(move || produce(sample_tx));
        let mut outcome = Outcome::default();
        let (out_tx, out_rx) = sync_channel::<(Vec<ImuSample>, Vec<Attitude>)>(QUEUE_BATCHES);
        let writer = scope.spawn(move || -> Result<()> {
            for (samples, estimates) in out_rx {
                write(samples, estimates)?;
            }
            Ok(())
        });
        let filtered = filter_batches(filter, sample_rx, &mut outcome, |batch, estimates| {
            // A failed send means the writer stopped on an error: it says which.
            out_tx.send((batch, estimates)).is_ok()
        });
        drop(out_tx);
        let written = writer
            .join()
            .map_err(|_| anyhow!("the writing thread failed"))?;
        let read = producer
            .join()
            .map_err(|_| anyhow!("the reading thread failed"))?;
        // The reader's error first: a damaged input explains a writer that stopped.
        let read = read?;
        written?;
        filtered?;
        Ok((read, outcome))
    })
}

/// The filter stage: every batch through `filter`, in order; `deliver` takes the batch and its
/// estimates and says whether to go on.
fn filter_batches(
    filter: &mut dyn Filter,
    samples: Receiver<Vec<ImuSample>>,
    outcome: &mut Outcome,
    mut deliver: impl FnMut(Vec<ImuSample>, Vec<Attitude>) -> bool,
) -> Result<()> {
    for batch in samples {
        let start = Instant::now();
        let estimates: Vec<Attitude> = batch.iter().map(|s| filter.step(s)).collect();
        outcome.filter_time += start.elapsed();
        outcome.estimates += estimates.len();
        if !deliver(batch, estimates) {
            break;
        }
    }
    Ok(())
}

/// Sends `samples` in batches (the producer for an input already in memory).
pub fn send_in_batches(samples: &[ImuSample], tx: &SyncSender<Vec<ImuSample>>) {
    for batch in samples.chunks(BATCH_SAMPLES) {
        if tx.send(batch.to_vec()).is_err() {
            return;
        }
    }
}

/// A batch sink for [`super::stream_input`] that forwards the samples to `tx` and stops the
/// read once the pipeline has given up.
pub fn forward(
    tx: &SyncSender<Vec<ImuSample>>,
) -> impl FnMut(recording::Batch) -> ControlFlow<()> + '_ {
    move |batch| {
        if batch.samples.is_empty() {
            return ControlFlow::Continue(());
        }
        match tx.send(batch.samples) {
            Ok(()) => ControlFlow::Continue(()),
            Err(_) => ControlFlow::Break(()),
        }
    }
}

/// The name of the file written before it becomes `output`: hidden, beside it, so that a run
/// that fails (a damaged input found halfway) leaves any old output whole.
pub fn partial_path(output: &Path) -> PathBuf {
    let name = output
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    output.with_file_name(format!(".{name}.partial"))
}
