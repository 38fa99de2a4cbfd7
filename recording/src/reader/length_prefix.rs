//! The length-prefix guard: every length prefix inside a record is checked against the
//! record's size before the `mcap` crate parses it.

use mcap::records::{op, Record};

/// `mcap::parse_record`, after checking that every length prefix inside the record fits in
/// it. The mcap crate reserves a string's or map's stated length before reading it, so a
/// damaged prefix (up to 4 GiB) would make it allocate that much: on a small companion
/// computer, an abort on a bad file. Found by the `read_mcap` fuzz target.
pub(super) fn parse_record_checked(opcode: u8, data: &[u8]) -> Result<Record<'_>, String> {
    check_length_prefixes(opcode, data)?;
    mcap::parse_record(opcode, data).map_err(|e| e.to_string())
}

/// The length-prefixed fields of each record type (MCAP spec), checked against what is left.
fn check_length_prefixes(opcode: u8, data: &[u8]) -> Result<(), String> {
    let mut fields = Prefixes { rest: data };
    let ok = match opcode {
        op::HEADER => fields.string() && fields.string(),
        op::SCHEMA => fields.skip(2) && fields.string() && fields.string() && fields.bytes32(),
        op::CHANNEL => fields.skip(4) && fields.string() && fields.string() && fields.string_map(),
        op::CHUNK => fields.skip(28) && fields.string() && fields.bytes64(),
        op::MESSAGE_INDEX => fields.skip(2) && fields.bytes32(),
        op::CHUNK_INDEX => fields.skip(32) && fields.bytes32() && fields.skip(8) && fields.string(),
        op::ATTACHMENT => fields.skip(16) && fields.string() && fields.string() && fields.bytes64(),
        op::ATTACHMENT_INDEX => fields.skip(40) && fields.string() && fields.string(),
        op::STATISTICS => fields.skip(42) && fields.bytes32(),
        op::METADATA => fields.string() && fields.string_map(),
        op::METADATA_INDEX => fields.skip(16) && fields.string(),
        _ => true,
    };
    if ok {
        Ok(())
    } else {
        Err(format!(
            "a length inside the record (opcode 0x{opcode:02x}, {} bytes) runs past its end",
            data.len()
        ))
    }
}

/// A cursor over a record's fields that only checks lengths.
struct Prefixes<'a> {
    rest: &'a [u8],
}

impl Prefixes<'_> {
    fn skip(&mut self, n: usize) -> bool {
        match self.rest.get(n..) {
            Some(rest) => {
                self.rest = rest;
                true
            }
            None => false,
        }
    }

    fn prefixed(&mut self, width: usize) -> Option<&[u8]> {
        let (len, rest) = (self.rest.get(..width)?, self.rest.get(width..)?);
        let mut le = [0u8; 8];
        le[..width].copy_from_slice(len);
        let len = usize::try_from(u64::from_le_bytes(le)).ok()?;
        let (body, rest) = (rest.get(..len)?, rest.get(len..)?);
        self.rest = rest;
        Some(body)
    }

    fn string(&mut self) -> bool {
        self.prefixed(4).is_some()
    }

    fn bytes32(&mut self) -> bool {
        self.prefixed(4).is_some()
    }

    fn bytes64(&mut self) -> bool {
        self.prefixed(8).is_some()
    }

    /// A map<string, string>: its byte length, then key and value strings that tile it.
    fn string_map(&mut self) -> bool {
        let Some(body) = self.prefixed(4) else {
            return false;
        };
        let mut entries = Prefixes { rest: body };
        while !entries.rest.is_empty() {
            if !(entries.string() && entries.string()) {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut out = (s.len() as u32).to_le_bytes().to_vec();
        out.extend_from_slice(s.as_bytes());
        out
    }

    fn metadata_record(name: &str, entries: &[(&str, &str)]) -> Vec<u8> {
        let mut map = Vec::new();
        for (k, v) in entries {
            map.extend(string(k));
            map.extend(string(v));
        }
        let mut out = string(name);
        out.extend((map.len() as u32).to_le_bytes());
        out.extend(map);
        out
    }

    #[test]
    fn a_well_formed_record_parses_as_before() {
        let data = metadata_record("session", &[("prefix", "quad"), ("flow", "live")]);
        match parse_record_checked(op::METADATA, &data) {
            Ok(Record::Metadata(m)) => {
                assert_eq!(m.name, "session");
                assert_eq!(m.metadata["prefix"], "quad");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_length_past_the_end_is_refused_before_anything_is_allocated() {
        let mut data = metadata_record("session", &[("prefix", "quad")]);
        // The first string of the map claims 2.8 GB, as the fuzzer's case did.
        let at = 4 + "session".len() + 4;
        data[at..at + 4].copy_from_slice(&2_808_345_826u32.to_le_bytes());
        let err = parse_record_checked(op::METADATA, &data).unwrap_err();
        assert!(err.contains("runs past its end"), "{err}");
        // Every cut of a good record is refused or parsed, never more.
        let good = metadata_record("m", &[("a", "b")]);
        for n in 0..good.len() {
            let _ = parse_record_checked(op::METADATA, &good[..n]);
        }
    }

    #[test]
    fn the_writer_s_own_summary_records_pass_the_check() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let mut rec =
            crate::writer::Recorder::create(&path, &crate::writer::RecorderOptions::default())
                .unwrap();
        rec.write_imu(&shared::ImuSample::default(), 1).unwrap();
        rec.write_metadata("session", [("k".to_owned(), "v".to_owned())].into())
            .unwrap();
        rec.finish().unwrap();
        let r = crate::reader::read_recording(&path).unwrap();
        assert!(r.complete, "{:?}", r.note);
        assert!(r.note.is_none(), "{:?}", r.note);
        assert_eq!(r.metadata["session"]["k"], "v");
    }
}
