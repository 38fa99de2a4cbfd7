//! What a recording says about how it was made: the logger's `session` metadata record.

use crate::config::Config;
use shared::time::realtime_ns;
use shared::CommonConfig;
use std::collections::BTreeMap;

/// The `session` metadata record: logger version, start time, prefix, flow, output, host.
pub fn session_metadata(
    common: &CommonConfig,
    cfg: &Config,
    host: &str,
) -> BTreeMap<String, String> {
    let now = realtime_ns();
    let flow = match common.flow {
        shared::FlowMode::Live => "live",
        shared::FlowMode::AsFastAsPossible => "as-fast-as-possible",
    };
    [
        ("logger_version", env!("CARGO_PKG_VERSION").to_owned()),
        ("start_time_ns", now.to_string()),
        ("start_time_utc", utc_string(now)),
        ("prefix", common.prefix.clone()),
        ("flow", flow.to_owned()),
        ("output", cfg.output.display().to_string()),
        ("hostname", host.to_owned()),
        ("pid", std::process::id().to_string()),
        ("chunk_duration_s", cfg.chunk_duration_s.to_string()),
        ("chunk_size_bytes", cfg.chunk_size_bytes.to_string()),
        (
            "compression",
            format!("zstd level {}", cfg.compression_level),
        ),
        (
            "profile",
            if cfg.topics.is_some() {
                "topics".to_owned()
            } else {
                cfg.profile.name().to_owned()
            },
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v))
    .chain(cfg.plan().metadata())
    .collect()
}

/// `YYYY-MM-DDTHH:MM:SS.mmmZ` for ns since the Unix epoch.
pub fn utc_string(ns: u64) -> String {
    let since_epoch = time::Duration::new((ns / 1_000_000_000) as i64, (ns % 1_000_000_000) as i32);
    // u64 nanoseconds end in the year 2554, well inside `time`'s years: nothing saturates.
    let t = time::OffsetDateTime::UNIX_EPOCH.saturating_add(since_epoch);
    format!(
        "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:03}Z",
        t.year(),
        u8::from(t.month()),
        t.day(),
        t.hour(),
        t.minute(),
        t.second(),
        t.millisecond()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The calendar this module wrote by hand before `time` did it: the reference.
    fn hand_written_utc_string(ns: u64) -> String {
        let secs = ns / 1_000_000_000;
        let millis = (ns % 1_000_000_000) / 1_000_000;
        let days = (secs / 86_400) as i64;
        let rem = secs % 86_400;
        // Howard Hinnant's civil_from_days.
        let z = days + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z - era * 146_097;
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let day = doy - (153 * mp + 2) / 5 + 1;
        let month = if mp < 10 { mp + 3 } else { mp - 9 };
        let year = yoe + era * 400 + i64::from(month <= 2);
        format!(
            "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{millis:03}Z",
            rem / 3600,
            (rem / 60) % 60,
            rem % 60
        )
    }

    #[test]
    fn utc_strings_are_those_of_the_hand_written_calendar_from_1970_to_2554() {
        // Every day at a time of day that moves through the day, and each day's last
        // millisecond; leap days (2000, 2024, 2400), non-leap centuries (2100, 2200, 2300)
        // and the last instant a u64 holds among them.
        let day_ns = 86_400 * 1_000_000_000u64;
        let mut instants = vec![0, u64::MAX, u64::MAX - 999_999];
        for day in 0..(u64::MAX / day_ns) {
            instants.push(day * day_ns + (day * 7_919_000_003) % day_ns);
            instants.push(day * day_ns + day_ns - 1);
        }
        for ns in instants {
            assert_eq!(utc_string(ns), hand_written_utc_string(ns), "{ns} ns");
        }
        for (ns, text) in [
            (951_782_400_000_000_000, "2000-02-29T00:00:00.000Z"),
            (1_709_164_800_000_000_000, "2024-02-29T00:00:00.000Z"),
            (4_107_456_000_000_000_000, "2100-02-28T00:00:00.000Z"),
            (4_107_542_400_000_000_000, "2100-03-01T00:00:00.000Z"),
            (13_574_563_200_000_000_000, "2400-02-29T00:00:00.000Z"),
        ] {
            assert_eq!(utc_string(ns), text);
        }
    }

    #[test]
    fn utc_strings_match_known_instants() {
        assert_eq!(utc_string(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(
            utc_string(1_700_000_000_123_000_000),
            "2023-11-14T22:13:20.123Z"
        );
        assert_eq!(
            utc_string(951_782_400_000_000_000),
            "2000-02-29T00:00:00.000Z"
        );
    }
}
