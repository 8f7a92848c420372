//! The numbers the binaries' command lines take, as clap value parsers: each refuses a
//! value out of its range (NaN, an infinity, a negative number of seconds) with a short
//! error naming what it wanted, instead of taking it silently.

/// A number of seconds: finite and ≥ 0.
pub fn seconds(s: &str) -> Result<f64, String> {
    number(s, "a number of seconds (finite, ≥ 0)", |v| v >= 0.0)
}

/// A rate, per second: finite and > 0.
pub fn rate(s: &str) -> Result<f64, String> {
    number(s, "a rate per second (finite, > 0)", |v| v > 0.0)
}

/// A rate, per second, where 0 means none: finite and ≥ 0.
pub fn rate_or_zero(s: &str) -> Result<f64, String> {
    number(s, "a rate per second (finite, ≥ 0)", |v| v >= 0.0)
}

/// A tolerance that can be met: finite and > 0.
pub fn positive_tolerance(s: &str) -> Result<f64, String> {
    number(s, "a tolerance (finite, > 0)", |v| v > 0.0)
}

/// A number of seconds to wait: finite and > 0.
pub fn timeout(s: &str) -> Result<f64, String> {
    number(s, "a timeout in seconds (finite, > 0)", |v| v > 0.0)
}

/// Any finite number (a coordinate, a heading, a speed): the range is the server's to
/// check.
pub fn finite(s: &str) -> Result<f64, String> {
    number(s, "a finite number", |_| true)
}

/// `s` as a finite number that passes `ok`, else why it is not `what`.
fn number(s: &str, what: &str, ok: impl Fn(f64) -> bool) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && ok(v) => Ok(v),
        _ => Err(format!("`{s}` is not {what}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_number_takes_its_range_and_names_what_it_wanted() {
        assert_eq!(seconds("0"), Ok(0.0));
        assert_eq!(seconds("2.5"), Ok(2.5));
        assert_eq!(rate("20"), Ok(20.0));
        assert_eq!(rate_or_zero("0"), Ok(0.0));
        assert_eq!(positive_tolerance("0.05"), Ok(0.05));
        assert!(
            positive_tolerance("0").is_err(),
            "a tolerance of 0 is never met"
        );
        for bad in ["-1", "nan", "NaN", "inf", "-inf", "1e400", "ten", ""] {
            let err = seconds(bad).expect_err(bad);
            assert!(err.contains("seconds") && err.contains(bad), "{bad}: {err}");
            assert!(rate(bad).expect_err(bad).contains("rate"), "{bad}");
            assert!(rate_or_zero(bad).is_err(), "{bad}");
            assert!(positive_tolerance(bad).is_err(), "{bad}");
        }
        assert!(rate("0").is_err(), "a rate of 0 never comes round");
        assert_eq!(timeout("0.5"), Ok(0.5));
        assert!(timeout("0").is_err(), "a timeout of 0 waits for nothing");
        assert_eq!(finite("-2.5"), Ok(-2.5));
        for bad in ["nan", "inf", "-inf", "1e400", "x"] {
            assert!(timeout(bad).is_err() && finite(bad).is_err(), "{bad}");
        }
    }
}
