//! The Zenoh key expressions: `attitude/<vehicle>/<topic>`, `<topic>` being the recording's
//! topic without its leading slash (`attitude/quad1/attitude/detail`), plus the two a bridge
//! answers queries on.
//!
//! ```
//! use attitude_bridge::keys;
//! use recording::Channel;
//! assert_eq!(keys::topic_key("quad1", Channel::Attitude), "attitude/quad1/attitude");
//! assert_eq!(keys::topic_key("quad1", Channel::ImuData), "attitude/quad1/imu/data");
//! assert_eq!(keys::vehicle_of("attitude/quad1/status"), Some("quad1"));
//! ```
//!
//! Each message carries a Zenoh attachment of 8 bytes: the bridge's own sequence number of
//! that topic group (little-endian `u64`, +1 per sample it sends), so a receiver counts what
//! the link lost even when a rate limit makes the samples' `seq` step by more than one.

use recording::Channel;

/// The first chunk of every key.
pub const ROOT: &str = "attitude";

/// Key of one recording channel of `vehicle`.
pub fn topic_key(vehicle: &str, channel: Channel) -> String {
    format!(
        "{ROOT}/{vehicle}/{}",
        channel.topic().trim_start_matches('/')
    )
}

/// The queryable that answers with the vehicle's status (JSON, see [`crate::status`]).
pub fn status_key(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/status")
}

/// The queryable that answers with the pipeline's session records (JSON).
pub fn session_key(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/session")
}

/// The vehicle chunk of a key of ours.
pub fn vehicle_of(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    rest.split('/').next().filter(|v| !v.is_empty())
}

/// The attachment of a message: the link sequence number.
pub fn link_seq_attachment(seq: u64) -> [u8; 8] {
    seq.to_le_bytes()
}

/// The link sequence number of an attachment, if it is one.
pub fn link_seq_of(attachment: &[u8]) -> Option<u64> {
    attachment.try_into().ok().map(u64::from_le_bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_channel_has_a_distinct_key_under_its_vehicle() {
        let keys: std::collections::BTreeSet<String> =
            Channel::ALL.iter().map(|&c| topic_key("v", c)).collect();
        assert_eq!(keys.len(), Channel::ALL.len());
        assert!(keys.iter().all(|k| vehicle_of(k) == Some("v")));
    }

    #[test]
    fn a_link_sequence_number_survives_its_attachment() {
        assert_eq!(
            link_seq_of(&link_seq_attachment(123_456_789)),
            Some(123_456_789)
        );
        assert_eq!(link_seq_of(b"short"), None);
    }
}
