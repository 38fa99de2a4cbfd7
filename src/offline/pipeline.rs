//! `attitude fuse` as a pipeline: read → filter → write in threads joined by bounded channels,
//! so the stages overlap on the machine's cores instead of running one after another.
//!
//! ```text
//!  reader thread (+ its chunk decoders) ──samples──> filter (this thread) ──estimates──> CSV writer thread
//! ```
//!
//! Batches travel in file order and the filter is the one `fuser::fuse_offline` runs, one
//! sample after another, so the output has the bytes of the phased command. An MCAP output is
//! still written after the read (its first records say whether the input was complete, which
//! is known only at the end), but the filter runs while the file is read.

use anyhow::{anyhow, Context, Result};
use fuser::filter::Filter;
use recording::csv::EstimateCsvWriter;
use shared::{Attitude, ImuSample};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::time::{Duration, Instant};

/// Batches in flight between two stages (each about one chunk, ≈ 1000 samples): enough to
/// ride out a stage's hiccup, little memory.
const QUEUE_BATCHES: usize = 8;
/// Samples per batch when the input is already in memory (a CSV file).
const BATCH_SAMPLES: usize = 4096;

/// Where the estimates go.
pub enum Sink {
    /// An estimate CSV, written by a thread of its own while the filter runs; `final_path` is
    /// where it is renamed to once complete.
    Csv {
        /// The file being written.
        partial: PathBuf,
        /// The output.
        final_path: PathBuf,
    },
    /// Kept in memory (with the samples), for an MCAP output written afterwards.
    Memory,
}

/// What the pipeline produced.
#[derive(Debug, Default)]
pub struct Outcome {
    /// Estimates written or kept.
    pub estimates: usize,
    /// With [`Sink::Memory`]: every sample and its estimate, in order.
    pub samples: Vec<ImuSample>,
    /// With [`Sink::Memory`]: the estimates.
    pub attitudes: Vec<Attitude>,
    /// Time spent in the filter's steps.
    pub filter_time: Duration,
}

/// Runs `filter` over the batches `produce` sends (it runs on a thread of its own and returns
/// what it read, `R`), writing the estimates to `sink`. `produce` must stop when its send fails
/// (the pipeline gave up). Returns the producer's result and the outcome; on any error the
/// partial CSV is removed.
pub fn run<R: Send>(
    filter: &mut dyn Filter,
    produce: impl FnOnce(SyncSender<Vec<ImuSample>>) -> Result<R> + Send,
    sink: &Sink,
) -> Result<(R, Outcome)> {
    let result = run_inner(filter, produce, sink);
    if result.is_err() {
        if let Sink::Csv { partial, .. } = sink {
            let _ = std::fs::remove_file(partial);
        }
    }
    result
}

fn run_inner<R: Send>(
    filter: &mut dyn Filter,
    produce: impl FnOnce(SyncSender<Vec<ImuSample>>) -> Result<R> + Send,
    sink: &Sink,
) -> Result<(R, Outcome)> {
    let (sample_tx, sample_rx) = sync_channel::<Vec<ImuSample>>(QUEUE_BATCHES);
    std::thread::scope(|scope| {
        let producer = scope.spawn(move || produce(sample_tx));
        let mut outcome = Outcome::default();
        let filtered = match sink {
            Sink::Csv { partial, .. } => {
                let (estimate_tx, estimate_rx) = sync_channel::<Vec<Attitude>>(QUEUE_BATCHES);
                let writer = scope.spawn(move || write_csv(partial, estimate_rx));
                let filtered = filter_batches(filter, sample_rx, &mut outcome, |_, estimates| {
                    // A failed send means the writer stopped on an error: it says which.
                    estimate_tx.send(estimates).is_ok()
                });
                drop(estimate_tx);
                let written = writer
                    .join()
                    .map_err(|_| anyhow!("the CSV writing thread failed"))?;
                written?;
                filtered
            }
            Sink::Memory => {
                let mut samples = Vec::new();
                let mut attitudes = Vec::new();
                let filtered =
                    filter_batches(filter, sample_rx, &mut outcome, |mut batch, mut est| {
                        samples.append(&mut batch);
                        attitudes.append(&mut est);
                        true
                    });
                outcome.samples = samples;
                outcome.attitudes = attitudes;
                filtered
            }
        };
        let read = producer
            .join()
            .map_err(|_| anyhow!("the reading thread failed"))??;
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

/// The CSV stage: formats and writes every batch of estimates.
fn write_csv(path: &Path, estimates: Receiver<Vec<Attitude>>) -> Result<()> {
    let mut w = EstimateCsvWriter::create(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    for batch in estimates {
        w.write(&batch)?;
    }
    w.finish()?;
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

/// A sample sink for `recording::read_recording_streamed` that forwards to `tx` and stops the
/// read once the pipeline has given up.
pub fn forward(
    tx: &SyncSender<Vec<ImuSample>>,
) -> impl FnMut(Vec<ImuSample>) -> ControlFlow<()> + '_ {
    move |batch| match tx.send(batch) {
        Ok(()) => ControlFlow::Continue(()),
        Err(_) => ControlFlow::Break(()),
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

/// Moves a finished CSV to its place.
pub fn commit(sink: &Sink) -> Result<()> {
    if let Sink::Csv {
        partial,
        final_path,
    } = sink
    {
        // The old output is removed first: renaming over an existing file makes ext4 write the
        // new one out to disk at once (its `auto_da_alloc` safeguard), which costs a fifth of a
        // second for a 10-minute recording; a rename to a free name does not.
        match std::fs::remove_file(final_path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("cannot replace {}", final_path.display()))
            }
            _ => {}
        }
        std::fs::rename(partial, final_path).with_context(|| {
            format!(
                "cannot move {} to {}",
                partial.display(),
                final_path.display()
            )
        })?;
    }
    Ok(())
}
