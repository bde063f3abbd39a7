//! Which lake version a reader asks for: a number from `motionlake delta log`, or a time.

use crate::versions::LakeVersion;

/// A reader's choice of lake version (`--as-of`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AsOf {
    /// The newest lake version.
    Newest,
    /// Lake version N.
    Version(i64),
    /// The newest lake version pushed at or before this UTC time, kept as
    /// `YYYY-MM-DDTHH:MM:SS.mmmZ`: the spelling of lake_versions' `pushed_at`, so that comparing
    /// the text compares the times.
    Time(String),
}

impl AsOf {
    /// Parses `--as-of`: a lake version (`41`), or a UTC time (`2026-12-24`, `2026-12-24T22:00`,
    /// `2026-12-24T22:00:05Z`, `2026-12-24 22:00:05.250`). A time without a clock is midnight,
    /// as in Spark's `TIMESTAMP AS OF '2026-12-24'`.
    pub fn parse(text: &str) -> Result<AsOf, String> {
        let t = text.trim();
        if !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit()) {
            return match t.parse::<i64>() {
                Ok(v) if v >= 1 => Ok(AsOf::Version(v)),
                _ => Err(format!("'{text}': lake versions are numbered from 1")),
            };
        }
        parse_time(t).map(AsOf::Time).ok_or_else(|| {
            format!("'{text}' is neither a lake version (a number from `motionlake delta log`) nor a UTC time such as 2026-12-24 or 2026-12-24T22:00:00Z")
        })
    }

    /// The version this choice names among `history` (oldest first, as
    /// [`crate::versions::history`] returns it).
    pub fn pick(&self, history: Vec<LakeVersion>) -> Option<LakeVersion> {
        match self {
            AsOf::Newest => history.into_iter().last(),
            AsOf::Version(v) => history.into_iter().find(|l| l.lake_version == *v),
            AsOf::Time(t) => history.into_iter().filter(|l| l.pushed_at.as_str() <= t.as_str()).max_by_key(|l| l.lake_version),
        }
    }
}

/// `YYYY-MM-DD[(T| )HH:MM[:SS[.fff]]][Z]` to `YYYY-MM-DDTHH:MM:SS.mmmZ`, with every field in range.
fn parse_time(t: &str) -> Option<String> {
    let t = t.strip_suffix('Z').or_else(|| t.strip_suffix('z')).unwrap_or(t);
    let (date, clock) = match t.find(['T', 't', ' ']) {
        Some(i) => (&t[..i], Some(&t[i + 1..])),
        None => (t, None),
    };
    let num = |s: &str, digits: usize, lo: u32, hi: u32| -> Option<u32> {
        (s.len() == digits && s.bytes().all(|b| b.is_ascii_digit())).then(|| s.parse().ok()).flatten().filter(|v| (lo..=hi).contains(v))
    };
    let mut d = date.split('-');
    let (y, m, day) = (num(d.next()?, 4, 1970, 9999)?, num(d.next()?, 2, 1, 12)?, d.next()?);
    if d.next().is_some() {
        return None;
    }
    let leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
    let days = [31, if leap { 29 } else { 28 }, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31][m as usize - 1];
    let day = num(day, 2, 1, days)?;
    let (mut h, mut min, mut s, mut ms) = (0, 0, 0, 0);
    if let Some(clock) = clock {
        let (hms, frac) = match clock.split_once('.') {
            Some((a, b)) => (a, Some(b)),
            None => (clock, None),
        };
        let mut c = hms.split(':');
        h = num(c.next()?, 2, 0, 23)?;
        min = num(c.next()?, 2, 0, 59)?;
        if let Some(sec) = c.next() {
            s = num(sec, 2, 0, 59)?;
        }
        if c.next().is_some() || (frac.is_some() && hms.len() != 8) {
            return None;
        }
        if let Some(frac) = frac {
            if frac.is_empty() || !frac.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            // Milliseconds, as pushed_at has them; finer digits only make the time later within one.
            ms = format!("{:0<3}", &frac[..frac.len().min(3)]).parse().ok()?;
        }
    }
    Some(format!("{y:04}-{m:02}-{day:02}T{h:02}:{min:02}:{s:02}.{ms:03}Z"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn version(n: i64, at: &str) -> LakeVersion {
        LakeVersion { lake_version: n, snapshot: format!("run{n}"), pushed_at: at.into(), tables: Vec::new() }
    }

    #[test]
    fn versions_and_utc_times_parse_and_nonsense_does_not() {
        assert_eq!(AsOf::parse("41"), Ok(AsOf::Version(41)));
        assert_eq!(AsOf::parse("2026-12-24"), Ok(AsOf::Time("2026-12-24T00:00:00.000Z".into())));
        assert_eq!(AsOf::parse("2026-12-24T22:05"), Ok(AsOf::Time("2026-12-24T22:05:00.000Z".into())));
        assert_eq!(AsOf::parse("2026-12-24 22:05:09.5Z"), Ok(AsOf::Time("2026-12-24T22:05:09.500Z".into())));
        assert_eq!(AsOf::parse("2024-02-29T23:59:59.123456Z"), Ok(AsOf::Time("2024-02-29T23:59:59.123Z".into())));
        for bad in ["0", "-3", "", "yesterday", "2026-02-29", "2026-13-01", "2026-12-24T24:00", "2026-12-24T22", "2026-12-24T22:00+01:00", "2026-12-24T22:00.5", "26-12-24", "99999999999999999999"] {
            assert!(AsOf::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_time_picks_the_newest_version_pushed_by_then() {
        let history = || vec![version(1, "2026-12-24T10:00:00.000Z"), version(2, "2026-12-24T22:00:00.000Z"), version(3, "2026-12-25T03:00:00.000Z")];
        let pick = |s: &str| AsOf::parse(s).unwrap().pick(history()).map(|v| v.lake_version);
        assert_eq!(pick("2026-12-24T22:00:00Z"), Some(2));
        assert_eq!(pick("2026-12-24T21:59:59.999"), Some(1));
        assert_eq!(pick("2026-12-25"), Some(2));
        assert_eq!(pick("2026-12-26"), Some(3));
        assert_eq!(pick("2026-12-24"), None);
        assert_eq!(pick("2"), Some(2));
        assert_eq!(pick("4"), None);
        assert_eq!(AsOf::Newest.pick(history()).map(|v| v.lake_version), Some(3));
    }
}
