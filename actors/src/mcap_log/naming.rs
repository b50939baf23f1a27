//! Log file names: `<vehicle>-<UTC date-time>` stems shared by the MCAP and Rerun loggers.
//!
//! The date-time is ISO 8601 basic format (`20261214T004124Z`): it sorts as text, and has no
//! colons, which some file systems and tools refuse in names. Converted from Unix time by hand
//! (Howard Hinnant's `civil_from_days`) rather than pulling in a date crate for one string.

/// A vehicle name made safe for a file name: letters, digits, `.`, `_` and `-` are kept, any
/// other character becomes `_`; an empty name becomes `vehicle`.
pub fn sanitize(name: &str) -> String {
    let cleaned: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .collect();
    // A leading dot would hide the file on Unix.
    let cleaned = cleaned.trim_start_matches('.').to_string();
    if cleaned.is_empty() {
        "vehicle".into()
    } else {
        cleaned
    }
}

/// `YYYYMMDDTHHMMSSZ` of a wall time in nanoseconds since the Unix epoch.
pub fn utc_basic(wall_ns: u64) -> String {
    let secs = wall_ns / 1_000_000_000;
    let days = secs / 86_400;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

/// RFC 3339 with nanoseconds (`2026-12-14T00:41:24.123456789Z`), for metadata.
pub fn utc_rfc3339(wall_ns: u64) -> String {
    let secs = wall_ns / 1_000_000_000;
    let nanos = wall_ns % 1_000_000_000;
    let days = secs / 86_400;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{nanos:09}Z",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

/// (year, month 1–12, day 1–31) of a day count since 1970-01-01, proleptic Gregorian.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_epoch_is_the_first_second_of_1970() {
        assert_eq!(utc_basic(0), "19700101T000000Z");
    }

    #[test]
    fn a_leap_day_and_a_time_of_day_format_as_utc() {
        // 2024-02-29T13:45:06.000000007Z = 1709214306 s since the epoch (date -u -d).
        let ns = 1_709_214_306 * 1_000_000_000 + 7;
        assert_eq!(utc_basic(ns), "20240229T134506Z");
        assert_eq!(utc_rfc3339(ns), "2024-02-29T13:45:06.000000007Z");
    }

    #[test]
    fn the_last_second_of_a_year_rolls_into_the_next() {
        // 2026-12-31T23:59:59Z = 1798761599 s.
        assert_eq!(utc_basic(1_798_761_599 * 1_000_000_000), "20261231T235959Z");
        assert_eq!(utc_basic(1_798_761_600 * 1_000_000_000), "20270101T000000Z");
    }

    #[test]
    fn vehicle_names_lose_characters_unsafe_in_file_names() {
        assert_eq!(sanitize("parcel 1/a:b"), "parcel_1_a_b");
        assert_eq!(sanitize("px4-x500_v2.1"), "px4-x500_v2.1");
        assert_eq!(sanitize(""), "vehicle");
        assert_eq!(sanitize("..hidden"), "hidden");
    }
}
