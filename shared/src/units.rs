//! Durations and sizes as people type them on a command line: `10s`, `250ms`, `2min`;
//! `512MiB`, `1G`.

use std::time::Duration;

/// A value that does not parse, with what was expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid {what} {text:?}: expected {expected}")]
pub struct BadUnit {
    /// What kind of value.
    pub what: &'static str,
    /// The text given.
    pub text: String,
    /// What is accepted.
    pub expected: &'static str,
}

fn split_number(text: &str) -> (&str, &str) {
    let t = text.trim();
    let at = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(at);
    (number, unit.trim())
}

/// Parses `10`, `10s`, `1.5s`, `250ms`, `2min`, `1h` (a bare number is seconds).
pub fn parse_duration(text: &str) -> Result<Duration, BadUnit> {
    let bad = || {
        BadUnit {
        what: "time",
        text: text.to_owned(),
        expected: "a number of seconds with an optional unit (ns, us, ms, s, min, h), e.g. 10s, 250ms, 2min",
    }
    };
    let (number, unit) = split_number(text);
    let scale = match unit {
        "" | "s" => 1.0,
        "ms" => 1e-3,
        "us" | "µs" => 1e-6,
        "ns" => 1e-9,
        "m" | "min" => 60.0,
        "h" => 3600.0,
        _ => return Err(bad()),
    };
    number
        .parse::<f64>()
        .ok()
        .and_then(|n| Duration::try_from_secs_f64(n * scale).ok())
        .ok_or_else(bad)
}

/// Parses `4096`, `64K`, `512MiB`, `1.5G` into bytes (K, M, G are powers of 1024, as are
/// KiB, MiB, GiB; kB, MB, GB are powers of 1000).
pub fn parse_size(text: &str) -> Result<u64, BadUnit> {
    let bad = || BadUnit {
        what: "size",
        text: text.to_owned(),
        expected: "bytes with an optional unit (K, KiB, kB, M, MiB, MB, G, GiB, GB), e.g. 512MiB",
    };
    let (number, unit) = split_number(text);
    let scale: f64 = match unit {
        "" | "B" => 1.0,
        "K" | "KiB" | "k" => 1024.0,
        "kB" | "KB" => 1e3,
        "M" | "MiB" => 1024.0 * 1024.0,
        "MB" => 1e6,
        "G" | "GiB" => 1024.0 * 1024.0 * 1024.0,
        "GB" => 1e9,
        _ => return Err(bad()),
    };
    let bytes = number.parse::<f64>().map_err(|_| bad())? * scale;
    if bytes.is_finite() && bytes >= 0.0 && bytes < u64::MAX as f64 {
        Ok(bytes.round() as u64)
    } else {
        Err(bad())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_take_units() {
        assert_eq!(parse_duration("10"), Ok(Duration::from_secs(10)));
        assert_eq!(parse_duration("10s"), Ok(Duration::from_secs(10)));
        assert_eq!(parse_duration("250ms"), Ok(Duration::from_millis(250)));
        assert_eq!(parse_duration("2min"), Ok(Duration::from_secs(120)));
        assert_eq!(parse_duration(" 1.5s "), Ok(Duration::from_millis(1500)));
        for bad in ["", "s", "10 parsecs", "-3s", "1e999", "1.2.3s"] {
            assert!(parse_duration(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn sizes_take_units() {
        assert_eq!(parse_size("4096"), Ok(4096));
        assert_eq!(parse_size("64K"), Ok(65536));
        assert_eq!(parse_size("512MiB"), Ok(512 << 20));
        assert_eq!(parse_size("2MB"), Ok(2_000_000));
        assert_eq!(parse_size("1.5G"), Ok(3 << 29));
        for bad in ["", "MiB", "-1", "12 apples", "1e30GB"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
    }
}
