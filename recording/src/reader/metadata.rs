//! The metadata scanner: a recording's metadata records without decompressing anything.

use super::length_prefix::parse_record_checked;
use super::{ReadError, MAX_CHUNK_BYTES};
use mcap::records::{op, Record};
use std::collections::BTreeMap;
use std::os::unix::fs::FileExt;
use std::path::Path;

/// The metadata records of `path` by name (a later record replaces an earlier one), found
/// without decompressing anything: a walk over the top-level records that skips every other
/// record by its length. It stops at the footer or where the file is cut off, and skips a
/// malformed metadata record, as [`read_recording`] does; metadata inside a chunk (which the
/// pipeline never writes) is not seen. For a tool that must know a recording's configuration
/// before it streams the samples ([`read_recording_streamed`]).
///
/// [`read_recording`]: super::read_recording
/// [`read_recording_streamed`]: super::read_recording_streamed
pub fn read_metadata(path: &Path) -> Result<BTreeMap<String, BTreeMap<String, String>>, ReadError> {
    let io = |source| ReadError::Io {
        path: path.to_owned(),
        source,
    };
    let file = crate::input::open_input(path).map_err(io)?;
    let total = file.metadata().map_err(io)?.len();
    let mut magic = [0u8; 8];
    if file.read_exact_at(&mut magic, 0).is_err() || magic != *mcap::MAGIC {
        let got = usize::try_from(total)
            .unwrap_or(usize::MAX)
            .min(magic.len());
        let mut head = [0u8; 8];
        let _ = file.read_exact_at(&mut head[..got], 0);
        let reason = if total == 0 {
            "it is empty".to_owned()
        } else if got < magic.len() && head[..got] == mcap::MAGIC[..got] {
            format!("it is only {total} bytes long, a cut-off MCAP magic")
        } else {
            "it does not start with the MCAP magic".to_owned()
        };
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
            reason,
        });
    }
    let mut metadata = BTreeMap::new();
    let mut offset = mcap::MAGIC.len() as u64;
    let mut head = [0u8; 9];
    while offset + 9 <= total && file.read_exact_at(&mut head, offset).is_ok() {
        let opcode = head[0];
        let mut len = [0u8; 8];
        len.copy_from_slice(&head[1..]);
        let len = u64::from_le_bytes(len);
        let Some(end) = (offset + 9).checked_add(len).filter(|&end| end <= total) else {
            break; // cut off here
        };
        if opcode == op::FOOTER {
            break;
        }
        if opcode == op::METADATA {
            let mut body = vec![
                0u8;
                usize::try_from(len)
                    .unwrap_or(usize::MAX)
                    .min(MAX_CHUNK_BYTES)
            ];
            if body.len() as u64 == len && file.read_exact_at(&mut body, offset + 9).is_ok() {
                if let Ok(Record::Metadata(m)) = parse_record_checked(op::METADATA, &body) {
                    metadata.insert(m.name, m.metadata);
                }
            }
        }
        offset = end;
    }
    Ok(metadata)
}
