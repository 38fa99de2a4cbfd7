//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>).
//!
//! A signed frame carries the incompatibility flag `0x01` and 13 bytes after its CRC: the link
//! id, a 48-bit timestamp (10 µs units since 2015-01-01 00:00 UTC) and the first 6 bytes of
//! SHA-256(secret key ‖ the frame up to its CRC ‖ link id ‖ timestamp). The secret is 32 bytes
//! shared by both ends; [`SigningKey::load`] reads it from a file.
//!
//! - [`Signer`]: signs outgoing frames; its timestamps never go back and never repeat (each is
//!   at least the last one + 1, as the specification asks, even when the host's clock steps
//!   back).
//! - [`Verifier`]: with a key configured, an incoming frame is taken only if it is signed with
//!   that key and its timestamp is newer than the last one of its stream (system, component,
//!   link id); a new stream's first timestamp may be at most a minute old. Everything else
//!   (MAVLink 1, unsigned, a wrong key, a replay) is refused and counted.
//!
//! The key file holds the secret as 64 hexadecimal digits (an optional newline after them),
//! or as exactly 32 raw bytes: `openssl rand -hex 32 > mavlink.key && chmod 600 mavlink.key`.
//!
//! ```
//! use mavlink_wire::signing::{SigningKey, Signer, Verifier, Verdict};
//! let key = SigningKey::from_bytes([7; 32]);
//! let mut signer = Signer::new(key.clone(), 1);
//! let mut frame = vec![0xFD, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0x12, 0x34];
//! signer.sign(&mut frame, 50);
//! assert_eq!(frame.len(), 12 + 13);
//! let mut verifier = Verifier::new(key);
//! assert_eq!(verifier.check(&frame), Verdict::Valid);
//! assert_eq!(verifier.check(&frame), Verdict::Replayed);
//! ```

use mavlink::calculate_crc;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Incompatibility flag of a signed MAVLink 2 frame.
pub const IFLAG_SIGNED: u8 = 0x01;
/// Bytes a signature adds after the CRC.
pub const SIGNATURE_LEN: usize = 13;
/// 2015-01-01 00:00:00 UTC, Unix seconds: where MAVLink's signing timestamps count from.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// A new stream's first timestamp may be this old (one minute, in 10 µs units).
const NEW_STREAM_MAX_AGE: u64 = 60 * 100_000;
/// Streams remembered; beyond that the oldest-seen are forgotten (a flood of made-up ids
/// cannot grow the table without bound).
const MAX_STREAMS: usize = 256;

/// The shared secret.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never in a log.
        f.write_str("SigningKey(..)")
    }
}

/// A key file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// It cannot be read.
    #[error("cannot read the MAVLink signing key {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// It holds neither 64 hex digits nor 32 bytes.
    #[error(
        "the MAVLink signing key {path} holds {len} bytes: expected the 32-byte secret as 64 \
         hexadecimal digits (e.g. `openssl rand -hex 32 > {path}`) or as 32 raw bytes"
    )]
    Format {
        /// The file.
        path: PathBuf,
        /// Its length.
        len: usize,
    },
}

impl SigningKey {
    /// The key of these 32 bytes.
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// Reads a key file (module docs). Gives a warning to log when the file is readable by
    /// others than its owner's group (the secret is what keeps strangers off the link).
    pub fn load(path: &Path) -> Result<(Self, Option<String>), KeyError> {
        use std::os::unix::fs::PermissionsExt;
        let read_err = |source| KeyError::Read {
            path: path.to_owned(),
            source,
        };
        let meta = std::fs::metadata(path).map_err(read_err)?;
        if !meta.is_file() {
            return Err(read_err(std::io::Error::other("not a regular file")));
        }
        // A key is 65 bytes at most; a larger file is no key (and is not read whole).
        if meta.len() > 1024 {
            return Err(KeyError::Format {
                path: path.to_owned(),
                len: usize::try_from(meta.len()).unwrap_or(usize::MAX),
            });
        }
        let bytes = std::fs::read(path).map_err(read_err)?;
        let key = Self::parse(&bytes).ok_or_else(|| KeyError::Format {
            path: path.to_owned(),
            len: bytes.len(),
        })?;
        let mode = meta.permissions().mode();
        let warning = (mode & 0o004 != 0).then(|| {
            format!(
                "the MAVLink signing key {} is readable by every user (mode {:o}): chmod 600 it",
                path.display(),
                mode & 0o777
            )
        });
        Ok((key, warning))
    }

    /// The secret from a key file's bytes: 64 hex digits (optionally a newline), or 32 bytes.
    fn parse(bytes: &[u8]) -> Option<Self> {
        let text = bytes
            .strip_suffix(b"\n")
            .map(|t| t.strip_suffix(b"\r").unwrap_or(t))
            .unwrap_or(bytes);
        if text.len() == 64 && text.iter().all(u8::is_ascii_hexdigit) {
            let mut key = [0u8; 32];
            for (k, pair) in key.iter_mut().zip(text.chunks_exact(2)) {
                let hex = std::str::from_utf8(pair).ok()?;
                *k = u8::from_str_radix(hex, 16).ok()?;
            }
            return Some(Self(key));
        }
        <[u8; 32]>::try_from(bytes).ok().map(Self)
    }
}

/// The signing timestamp now: 10 µs units since 2015-01-01 (0 if the clock is before that).
pub fn timestamp_now() -> u64 {
    let unix_10us = shared::time::realtime_ns() / 10_000;
    unix_10us.saturating_sub(SIGNING_EPOCH_UNIX_S * 100_000)
}

fn signature(key: &SigningKey, signed_part: &[u8], link_id: u8, timestamp: u64) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(signed_part);
    h.update([link_id]);
    h.update(&timestamp.to_le_bytes()[..6]);
    let digest = h.finalize();
    let mut sig = [0u8; 6];
    sig.copy_from_slice(&digest[..6]);
    sig
}

/// Signs outgoing frames (module docs).
#[derive(Debug, Clone)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    last: u64,
}

impl Signer {
    /// A signer of link `link_id` with `key`.
    pub fn new(key: SigningKey, link_id: u8) -> Self {
        Self {
            key,
            link_id,
            last: 0,
        }
    }

    /// Signs the MAVLink 2 frame in `frame` (whole, unsigned, its CRC computed with
    /// `extra_crc`): sets the flag, recomputes the CRC and appends the signature. A MAVLink 1
    /// frame, or one already signed, is left as it is.
    pub fn sign(&mut self, frame: &mut Vec<u8>, extra_crc: u8) {
        if frame.len() < 12 || frame[0] != 0xFD || frame[2] & IFLAG_SIGNED != 0 {
            return;
        }
        frame[2] |= IFLAG_SIGNED;
        let crc_at = 10 + usize::from(frame[1]);
        if frame.len() != crc_at + 2 {
            return;
        }
        let crc = calculate_crc(&frame[1..crc_at], extra_crc);
        frame[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
        // Monotonic, as the specification asks: never the same twice, never back.
        let timestamp = timestamp_now().max(self.last + 1) & 0xFFFF_FFFF_FFFF;
        self.last = timestamp;
        let sig = signature(&self.key, frame, self.link_id, timestamp);
        frame.push(self.link_id);
        frame.extend_from_slice(&timestamp.to_le_bytes()[..6]);
        frame.extend_from_slice(&sig);
    }
}

/// What [`Verifier::check`] says of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with our key, newer than its stream's last.
    Valid,
    /// Not signed (or MAVLink 1).
    Unsigned,
    /// Signed, but not with our key (or damaged).
    BadSignature,
    /// Signed with our key, but not newer than its stream's last (or a new stream's first
    /// timestamp over a minute old): a replay.
    Replayed,
}

/// Checks incoming frames (module docs).
#[derive(Debug, Clone)]
pub struct Verifier {
    key: SigningKey,
    streams: HashMap<(u8, u8, u8), u64>,
}

impl Verifier {
    /// A verifier with `key`.
    pub fn new(key: SigningKey) -> Self {
        Self {
            key,
            streams: HashMap::new(),
        }
    }

    /// The verdict on one whole frame (from its start byte to its end).
    pub fn check(&mut self, frame: &[u8]) -> Verdict {
        if frame.len() < 10 + 2 + SIGNATURE_LEN || frame[0] != 0xFD || frame[2] & IFLAG_SIGNED == 0
        {
            return Verdict::Unsigned;
        }
        let signed_len = frame.len() - SIGNATURE_LEN;
        let (signed_part, tail) = frame.split_at(signed_len);
        let link_id = tail[0];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&tail[1..7]);
        let timestamp = u64::from_le_bytes(ts);
        if signature(&self.key, signed_part, link_id, timestamp) != tail[7..13] {
            return Verdict::BadSignature;
        }
        let stream = (frame[5], frame[6], link_id);
        match self.streams.get(&stream) {
            Some(&last) if timestamp <= last => return Verdict::Replayed,
            Some(_) => {}
            None => {
                if timestamp + NEW_STREAM_MAX_AGE < timestamp_now() {
                    return Verdict::Replayed;
                }
                if self.streams.len() >= MAX_STREAMS {
                    // Forget the stream with the oldest timestamp.
                    if let Some(oldest) =
                        self.streams.iter().min_by_key(|(_, &t)| t).map(|(k, _)| *k)
                    {
                        self.streams.remove(&oldest);
                    }
                }
            }
        }
        self.streams.insert(stream, timestamp);
        Verdict::Valid
    }
}

/// Checks a configured signing key file (module [`crate::signing`]); the error names `key`.
pub fn check_signing_key(
    key: &'static str,
    path: Option<&std::path::Path>,
) -> Result<(), shared::config::ConfigError> {
    let Some(path) = path else {
        return Ok(());
    };
    SigningKey::load(path)
        .map(drop)
        .map_err(|e| shared::config::ConfigError::OutOfRange {
            key,
            value: format!("{:?} ({e})", path.display().to_string()),
            expected: "a file holding the 32-byte secret as 64 hexadecimal digits or 32 raw bytes",
        })
}

/// The signer and verifier of a configured key file (none without one), its permissions
/// warning logged.
pub fn load_signing(
    path: Option<&std::path::Path>,
) -> Result<(Option<Signer>, Option<Verifier>), KeyError> {
    let Some(path) = path else {
        return Ok((None, None));
    };
    let (key, warning) = SigningKey::load(path)?;
    if let Some(w) = warning {
        tracing::warn!("{w}");
    }
    tracing::info!(key = %path.display(), "MAVLink 2 signing: signed out, only valid signatures in");
    Ok((Some(Signer::new(key.clone(), 0)), Some(Verifier::new(key))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Decoder, Encoder};
    use crate::dialect::{MavMessage, HEARTBEAT_DATA};
    use std::os::unix::fs::PermissionsExt;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    #[test]
    fn signed_frames_pass_a_verifier_with_the_key_and_nothing_else_does() {
        let key = SigningKey::from_bytes([1; 32]);
        let mut signed = Encoder::new(1, 191).with_signing(Some(Signer::new(key.clone(), 0)));
        let mut plain = Encoder::new(1, 191);
        let mut stranger = Encoder::new(1, 191)
            .with_signing(Some(Signer::new(SigningKey::from_bytes([2; 32]), 0)));
        let mut bytes = Vec::new();
        for _ in 0..3 {
            bytes.extend_from_slice(signed.encode(&heartbeat()));
        }
        let first_len = bytes.len() / 3;
        let good = bytes.len();
        bytes.extend_from_slice(plain.encode(&heartbeat()));
        bytes.extend_from_slice(stranger.encode(&heartbeat()));
        // A replay of the first signed frame.
        let replay = bytes[..first_len].to_vec();
        bytes.extend_from_slice(&replay);
        let mut dec = Decoder::with_signing(Some(Verifier::new(key)));
        dec.push(&bytes);
        let frames: Vec<_> = std::iter::from_fn(|| dec.next_frame()).collect();
        assert_eq!(frames.len(), 3);
        assert!(frames.iter().all(|f| f.message == Some(heartbeat())));
        assert_eq!(dec.counters().auth_rejected, 3);
        assert_eq!(dec.counters().checksum_errors, 0);
        // Without a verifier all of them are frames (the signed ones with a valid CRC too).
        let mut open = Decoder::default();
        open.push(&bytes[..good]);
        assert_eq!(std::iter::from_fn(|| open.next_frame()).count(), 3);
    }

    #[test]
    fn timestamps_never_repeat_and_a_verifier_refuses_the_same_one_twice() {
        let key = SigningKey::from_bytes([3; 32]);
        let mut signer = Signer::new(key.clone(), 5);
        let mut stamps = Vec::new();
        for _ in 0..100 {
            let mut f = vec![0xFD, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0];
            signer.sign(&mut f, 50);
            assert_eq!(f[12], 5, "the link id");
            let mut ts = [0u8; 8];
            ts[..6].copy_from_slice(&f[13..19]);
            stamps.push(u64::from_le_bytes(ts));
        }
        assert!(stamps.windows(2).all(|w| w[1] > w[0]));
        // 10 µs since 2015: the host's clock now, within a second.
        assert!(stamps[0].abs_diff(timestamp_now()) < 100_000);
        let mut v = Verifier::new(key);
        let mut old = vec![0xFD, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0];
        let mut s = Signer::new(SigningKey::from_bytes([3; 32]), 0);
        s.last = timestamp_now() - 2 * NEW_STREAM_MAX_AGE;
        s.sign(&mut old, 50);
        // A new stream must start within a minute of now: this one is, by its timestamp, old.
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&old[13..19]);
        assert!(u64::from_le_bytes(ts) + NEW_STREAM_MAX_AGE >= timestamp_now());
        assert_eq!(v.check(&old), Verdict::Valid);
        assert_eq!(v.check(&old), Verdict::Replayed);
    }

    #[test]
    fn key_files_are_64_hex_digits_or_32_bytes_and_a_world_readable_one_is_warned_of() {
        let dir = std::env::temp_dir().join(format!("attitude-signing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("k");
        let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF\n";
        std::fs::write(&path, hex).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        let (key, warning) = SigningKey::load(&path).unwrap();
        assert_eq!(key.0[1], 0x11);
        assert_eq!(key.0[31], 0xFF);
        assert!(warning.is_none());
        std::fs::write(&path, [9u8; 32]).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let (key, warning) = SigningKey::load(&path).unwrap();
        assert_eq!(key, SigningKey::from_bytes([9; 32]));
        assert!(warning.unwrap().contains("chmod 600"));
        for bad in [
            &b"abc"[..],
            &[0u8; 31],
            &[0u8; 33],
            b"zz112233445566778899aabbccddeeff00112233445566778899aabbccddeeff",
        ] {
            std::fs::write(&path, bad).unwrap();
            let e = SigningKey::load(&path).unwrap_err();
            assert!(e.to_string().contains("64 hexadecimal digits"), "{e}");
        }
        assert!(SigningKey::load(&dir.join("missing")).is_err());
        assert!(SigningKey::load(&dir).is_err(), "a directory");
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(format!("{key:?}"), "SigningKey(..)", "never in a log");
    }
}
