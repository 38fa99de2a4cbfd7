//! How a read ends, in words for people: complete, or cut off (where, and inside what), or
//! damaged, and how much was recovered.

use super::apply::State;
use mcap::records::op;
use mcap::McapError;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};

/// Where the read loop stopped.
pub(super) struct Walk {
    /// Bytes up to the end of the last record read whole.
    pub(super) offset: u64,
    /// The footer was reached.
    pub(super) footer: bool,
    /// Why the `mcap` crate's reader stopped before the end, if it did.
    pub(super) stopped: Option<McapError>,
}

/// Completes the recording from where the read stopped: [`Recording::complete`], the bytes
/// recovered, the counts by topic and the note.
///
/// [`Recording::complete`]: super::Recording::complete
pub(super) fn conclude(st: &mut State, file: &mut File, walk: Walk) {
    let (offset, total_bytes) = (walk.offset, st.rec.total_bytes);
    match walk.stopped {
        None if walk.footer => {
            st.rec.complete = true;
            st.rec.recovered_bytes = offset + mcap::MAGIC.len() as u64;
        }
        None => {
            if ends_with_magic(file, total_bytes) {
                st.damaged(
                    offset,
                    format!(
                        "the records end at byte {offset} without a footer although the file \
                         was closed (its end magic is there): a damaged record length; what \
                         the {} bytes after it held is lost",
                        total_bytes.saturating_sub(offset)
                    ),
                );
            }
            st.notes.push("the file ends without a footer".to_owned())
        }
        Some(e) => {
            let what = describe_tail(file, offset, total_bytes);
            if ends_with_magic(file, total_bytes) {
                // A closed file (its end magic is there) that cannot be read to its end: not a
                // logger cut off, but damage, and everything from here on is lost.
                st.damaged(
                    offset,
                    format!(
                        "reading stopped ({what}): {e}; the file was closed, so this is damage, \
                         and everything after byte {offset} ({} bytes) is lost",
                        total_bytes.saturating_sub(offset)
                    ),
                );
            }
            match e {
                McapError::UnexpectedEof if offset == total_bytes => st.notes.push(
                    "the file ends after a complete record but without summary and footer: \
                     the recording was not closed (crash or kill?); no closed chunk was lost"
                        .to_owned(),
                ),
                McapError::UnexpectedEof
                | McapError::RecordTooLarge { .. }
                | McapError::ChunkTooLarge(_) => st.notes.push(format!(
                    "the file is truncated: it ends inside {what}; the recording was not closed \
                     (crash, kill or full disk?) and everything after byte {offset} is lost"
                )),
                other => st.notes.push(format!(
                    "reading stopped at byte {offset} ({what}): {other}; everything after it is lost"
                )),
            }
        }
    }
    if !st.rec.complete && st.notes.is_empty() {
        st.notes.push("the file is incomplete".to_owned());
    }
    if st.rec.complete && st.rec.recovered_bytes < total_bytes {
        st.notes.push(format!(
            "{} bytes after the end magic were ignored",
            total_bytes - st.rec.recovered_bytes
        ));
    }
    if st.rec.complete {
        st.check_against_summary();
    }
    st.count_by_topic();
    if !st.notes.is_empty() {
        let mut note = st.notes.join("; ");
        if !st.rec.complete {
            note.push_str(&format!(
                ". Recovered {} of {} bytes: {} chunk(s), {} samples, {} attitudes, {} health reports",
                st.rec.recovered_bytes,
                total_bytes,
                st.rec.chunks,
                st.rec.samples.len() + st.streamed,
                // Counted, not decoded, when the attitudes were not asked for.
                st.rec.attitude_count(),
                st.rec.health.len() + st.streamed_health
            ));
        }
        st.rec.note = Some(note);
    }
}

/// Names the record that starts at `offset` (for the note of a truncated file).
fn describe_tail(file: &mut File, offset: u64, total: u64) -> String {
    let mut head = [0u8; 9 + 16];
    let got = file
        .seek(SeekFrom::Start(offset))
        .and_then(|_| {
            let mut n = 0;
            while n < head.len() {
                match file.read(&mut head[n..])? {
                    0 => break,
                    k => n += k,
                }
            }
            Ok(n)
        })
        .unwrap_or(0);
    if got < 9 {
        return format!("a record header at byte {offset}");
    }
    let opcode = head[0];
    let mut len_bytes = [0u8; 8];
    len_bytes.copy_from_slice(&head[1..9]);
    let len = u64::from_le_bytes(len_bytes);
    let have = total.saturating_sub(offset + 9);
    let kind = match opcode {
        op::CHUNK => "a chunk",
        op::MESSAGE_INDEX => "a message index",
        op::METADATA => "a metadata record",
        op::DATA_END | op::STATISTICS | op::SCHEMA | op::CHANNEL => "the summary",
        op::CHUNK_INDEX | op::METADATA_INDEX | op::SUMMARY_OFFSET => "the summary",
        op::FOOTER => "the footer",
        _ => "a record",
    };
    if len == u64::MAX {
        // The writer patches a chunk's length when it closes the chunk.
        return format!("{kind} at byte {offset} that was never closed ({have} bytes written)");
    }
    let mut s = format!(
        "{kind} (opcode 0x{opcode:02x}) at byte {offset}, {have} of its {len} bytes present"
    );
    if opcode == op::CHUNK && got >= 25 {
        let mut t = [0u8; 8];
        t.copy_from_slice(&head[9..17]);
        let start = u64::from_le_bytes(t);
        t.copy_from_slice(&head[17..25]);
        let end = u64::from_le_bytes(t);
        s.push_str(&format!(
            ", whose messages (log time {start}–{end} ns) are lost"
        ));
    }
    s
}

/// Whether the last bytes of the file are the MCAP magic (the writer's last write on close).
fn ends_with_magic(file: &mut File, total: u64) -> bool {
    let n = mcap::MAGIC.len() as u64;
    if total < 2 * n {
        return false;
    }
    let mut tail = [0u8; 8];
    file.seek(SeekFrom::Start(total - n))
        .and_then(|_| file.read_exact(&mut tail))
        .is_ok()
        && tail == *mcap::MAGIC
}
