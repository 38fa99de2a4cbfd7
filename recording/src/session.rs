//! Writing a whole session with the CDR encoding on a second thread: one thread encodes the
//! messages of a batch of samples and attitudes while the other hands the previous batch to
//! the MCAP writer (whose compression runs in the calling thread).
//!
//! The encoding thread visits samples and attitudes exactly as
//! [`crate::writer::write_session_sequentially`] does and the writing thread makes the same
//! [`Recorder`] calls in the same order, closing chunks at the same points, so the file has
//! the same bytes; only sooner.

use crate::cdr::{self, CdrError};
use crate::writer::{Channel, MessageSink, Recorder, WriteError};
use shared::{Attitude, AttitudeStatus, ImuSample};
use std::sync::mpsc::{sync_channel, SyncSender};

/// Samples (with their attitudes) per batch.
const BATCH_SAMPLES: usize = 2048;
/// Batches encoded ahead of the writer.
const BATCHES_AHEAD: usize = 4;

/// One encoded message: where its bytes are in the batch.
struct Message {
    channel: Channel,
    sequence: u32,
    publish_time: u64,
    start: usize,
    end: usize,
    /// Of an `/attitude/detail`: the attitude's status, and whether it has a detail (what
    /// decides whether the detail is due).
    detail_of: Option<(AttitudeStatus, bool)>,
}

/// The messages one `write_imu` or `write_attitude` call would write, after which the chunk
/// may close.
struct Group {
    log_time_ns: u64,
    /// End of the group's messages in [`Batch::messages`].
    end: usize,
}

#[derive(Default)]
struct Batch {
    bytes: Vec<u8>,
    messages: Vec<Message>,
    groups: Vec<Group>,
    /// An encoding failure after the groups above: the topic and why.
    error: Option<(&'static str, CdrError)>,
}

impl Batch {
    fn push(&mut self, channel: Channel, sequence: u32, publish_time: u64, data: &[u8]) {
        let start = self.bytes.len();
        self.bytes.extend_from_slice(data);
        self.messages.push(Message {
            channel,
            sequence,
            publish_time,
            start,
            end: self.bytes.len(),
            detail_of: None,
        });
    }

    fn end_group(&mut self, log_time_ns: u64) {
        self.groups.push(Group {
            log_time_ns,
            end: self.messages.len(),
        });
    }

    /// What `Recorder::write_imu` writes.
    fn imu(&mut self, s: &ImuSample) -> Result<(), CdrError> {
        let msgs = cdr::encode_imu(s)?;
        let (seq, t) = (s.seq as u32, s.t_device_ns);
        self.push(Channel::ImuData, seq, t, &msgs.imu);
        self.push(Channel::ImuSample, seq, t, &msgs.sample);
        if let Some(r) = &msgs.reference {
            self.push(Channel::ImuReference, seq, t, r);
        }
        if let Some(m) = &msgs.mag {
            self.push(Channel::ImuMag, seq, t, m);
        }
        self.end_group(s.t_device_ns);
        Ok(())
    }

    /// What `Recorder::write_attitude` writes.
    fn attitude(&mut self, a: &Attitude) -> Result<(), CdrError> {
        let msgs = cdr::encode_attitude(a)?;
        let (seq, t) = (a.seq as u32, a.t_device_ns);
        self.push(Channel::Attitude, seq, t, &msgs.quaternion);
        self.push(Channel::AttitudePose, seq, t, &msgs.pose);
        self.push(Channel::AttitudeEstimate, seq, t, &msgs.estimate);
        self.push(Channel::AttitudeDetail, seq, t, &msgs.detail);
        if let Some(m) = self.messages.last_mut() {
            m.detail_of = Some((a.status, crate::estimate::has_detail(a)));
        }
        self.end_group(a.t_device_ns);
        Ok(())
    }
}

/// Writes every sample, each followed by the attitudes of its `seq`, then the attitudes left
/// over (as `write_session`), encoding on a second thread.
pub(crate) fn write_encoded_ahead(
    rec: &mut Recorder,
    samples: &[ImuSample],
    attitudes: &[Attitude],
) -> Result<(), WriteError> {
    let (tx, rx) = sync_channel::<Batch>(BATCHES_AHEAD);
    std::thread::scope(|scope| {
        scope.spawn(move || encode(samples, attitudes, &tx));
        // Dropping `rx` on an error ends the encoder at its next send.
        for batch in rx {
            write_batch(rec, &batch)?;
            if let Some((topic, source)) = batch.error {
                return Err(rec.encode_err(topic)(source));
            }
        }
        Ok(())
    })
}

fn write_batch(rec: &mut Recorder, batch: &Batch) -> Result<(), WriteError> {
    let mut first = 0;
    for group in &batch.groups {
        for m in &batch.messages[first..group.end] {
            // What the plan leaves out, as `put_imu` and `put_attitude` leave it out.
            let plan = rec.plan_state();
            let due = match (m.channel, m.detail_of) {
                (Channel::AttitudePose, _) => plan.pose_due(m.publish_time),
                (Channel::AttitudeDetail, Some((status, has_detail))) => {
                    plan.detail_due_at(m.publish_time, status, has_detail)
                }
                (channel, _) => plan.has(channel),
            };
            if !due {
                continue;
            }
            let data = &batch.bytes[m.start..m.end];
            rec.put(
                m.channel,
                m.sequence,
                group.log_time_ns,
                m.publish_time,
                data,
            )?;
        }
        first = group.end;
        rec.close_chunk_if_due(group.log_time_ns)?;
    }
    Ok(())
}

/// The encoding thread: batches in write order; stops after an encoding error (sent with the
/// batch it ends) or when the writer has gone.
fn encode(samples: &[ImuSample], attitudes: &[Attitude], tx: &SyncSender<Batch>) {
    let mut next = attitudes.iter().peekable();
    let mut batch = Batch::default();
    let mut in_batch = 0;
    let send = |batch: &mut Batch| tx.send(std::mem::take(batch)).is_ok();
    for s in samples {
        if let Err(e) = batch.imu(s) {
            batch.error = Some(("/imu/sample", e));
            send(&mut batch);
            return;
        }
        while let Some(a) = next.next_if(|a| a.seq == s.seq) {
            if let Err(e) = batch.attitude(a) {
                batch.error = Some(("/attitude/detail", e));
                send(&mut batch);
                return;
            }
        }
        in_batch += 1;
        if in_batch == BATCH_SAMPLES {
            in_batch = 0;
            if !send(&mut batch) {
                return;
            }
        }
    }
    for a in next {
        if let Err(e) = batch.attitude(a) {
            batch.error = Some(("/attitude/detail", e));
            break;
        }
    }
    send(&mut batch);
}

#[cfg(test)]
mod tests {
    use crate::writer::{
        write_session_sequentially, write_session_with_mcap_writer, RecorderOptions,
    };
    use shared::{Attitude, ImuSample, SampleFlags};

    #[test]
    fn encoding_ahead_writes_the_bytes_of_the_sequential_writer() {
        let dir = tempfile::tempdir().unwrap();
        // Several batches, chunks closing by size and by time, optional topics on some
        // samples, an attitude without a sample and one left over at the end.
        let samples: Vec<ImuSample> = (0..5000u64)
            .map(|i| ImuSample {
                seq: i,
                t_device_ns: i * 700_000,
                acc_mps2: [0.1 * i as f64, 0.0, 9.8],
                flags: if i % 3 == 0 {
                    SampleFlags::REFERENCE | SampleFlags::MAG
                } else {
                    SampleFlags::empty()
                },
                ..ImuSample::default()
            })
            .collect();
        let mut attitudes: Vec<Attitude> = samples
            .iter()
            .filter(|s| s.seq % 7 != 0)
            .map(|s| Attitude {
                seq: s.seq,
                t_device_ns: s.t_device_ns,
                ..Attitude::default()
            })
            .collect();
        attitudes.push(Attitude {
            seq: 99_999,
            ..Attitude::default()
        });
        let options = RecorderOptions {
            sync_each_chunk: false,
            chunk_size_bytes: 64 << 10,
            ..RecorderOptions::default()
        };
        let meta = [("m", [("k".to_owned(), "v".to_owned())].into())];
        let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
        let sa = write_session_with_mcap_writer(&a, &options, &meta, &samples, &attitudes).unwrap();
        let sb = write_session_sequentially(&b, &options, &meta, &samples, &attitudes).unwrap();
        assert_eq!(sa, sb);
        assert!(sa.chunks > 10, "{sa:?}");
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    }
}
