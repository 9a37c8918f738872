//! Configuration errors and the conversions every front end needs (seconds and milliseconds
//! to the loop's integer units, a scenario's rate in Hz to a whole rate), so that a library
//! user gets the same checks, in the same words, as `pkm rt` and `pkm plant serve`.

/// The highest loop or plant rate accepted (Hz).
pub const MAX_RATE_HZ: u32 = 100_000;

/// A configuration value outside what is allowed: names the setting, the value and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: allowed {allowed}")]
pub struct ConfigError {
    /// The setting (a field name such as `record_every`, or the option it came from).
    pub field: String,
    /// The rejected value, as given.
    pub value: String,
    /// What is allowed.
    pub allowed: &'static str,
}

impl ConfigError {
    /// An error for `field` with `value`.
    pub fn new(field: impl Into<String>, value: impl std::fmt::Display, allowed: &'static str) -> Self {
        Self {
            field: field.into(),
            value: value.to_string(),
            allowed,
        }
    }
}

/// A rate in Hz as the loop's whole number of Hz (1 to [`MAX_RATE_HZ`]).
pub fn whole_rate(field: &str, hz: f64) -> Result<u32, ConfigError> {
    if hz.is_finite() && hz.fract() == 0.0 && hz >= 1.0 && hz <= MAX_RATE_HZ as f64 {
        Ok(hz as u32)
    } else {
        Err(ConfigError::new(field, hz, "a whole number of Hz from 1 to 100000"))
    }
}

/// Checks an integer rate (1 to [`MAX_RATE_HZ`] Hz).
pub fn check_rate(field: &str, hz: u32) -> Result<(), ConfigError> {
    if (1..=MAX_RATE_HZ).contains(&hz) {
        Ok(())
    } else {
        Err(ConfigError::new(field, hz, "1 to 100000 Hz"))
    }
}

/// A non-negative, finite value.
pub fn non_negative(field: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(ConfigError::new(field, v, "a finite value ≥ 0"))
    }
}

/// A positive, finite value.
pub fn positive(field: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(ConfigError::new(field, v, "a finite value > 0"))
    }
}

/// A duration of `v × unit_ns` nanoseconds (`unit_ns` = 1e9 for seconds, 1e6 for ms, 1e3 for
/// µs), finite and ≥ 0 (> 0 unless `allow_zero`), at most about 584 years.
pub fn to_ns(field: &str, v: f64, unit_ns: f64, allow_zero: bool) -> Result<u64, ConfigError> {
    let ns = v * unit_ns;
    let ok = v.is_finite() && ns < u64::MAX as f64 && (if allow_zero { v >= 0.0 } else { v > 0.0 });
    if ok {
        Ok(ns.round() as u64)
    } else if allow_zero {
        Err(ConfigError::new(field, v, "a finite value ≥ 0"))
    } else {
        Err(ConfigError::new(field, v, "a finite value > 0"))
    }
}

/// A duration of `seconds` at `rate_hz` as a whole number of cycles (rounded), finite, ≥ 0.
pub fn to_cycles(field: &str, seconds: f64, rate_hz: u32) -> Result<u64, ConfigError> {
    let c = seconds * rate_hz as f64;
    if seconds.is_finite() && seconds >= 0.0 && c < u64::MAX as f64 {
        Ok(c.round() as u64)
    } else {
        Err(ConfigError::new(field, seconds, "a finite duration ≥ 0 s"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_reject_what_they_cannot_represent() {
        assert_eq!(whole_rate("control_rate", 10_000.0), Ok(10_000));
        for bad in [0.0, -1.0, 0.5, 1000.5, 2e5, f64::NAN, f64::INFINITY] {
            let e = whole_rate("control_rate", bad).unwrap_err();
            assert_eq!(e.field, "control_rate");
            assert!(e.to_string().contains("whole number of Hz"), "{e}");
        }
        assert!(check_rate("rate_hz", 0).is_err());
        assert!(check_rate("rate_hz", 100_001).is_err());
        assert!(check_rate("rate_hz", 1).is_ok());
        assert_eq!(to_ns("t", 1.5, 1e6, false), Ok(1_500_000));
        assert_eq!(to_ns("t", 0.0, 1e6, true), Ok(0));
        assert!(to_ns("t", 0.0, 1e6, false).is_err());
        assert!(to_ns("t", -1.0, 1e6, true).is_err());
        assert!(to_ns("t", f64::NAN, 1e6, true).is_err());
        assert!(to_ns("t", 1e300, 1e9, true).is_err());
        assert_eq!(to_cycles("grace", 0.2, 10_000), Ok(2_000));
        assert!(to_cycles("grace", -0.1, 10_000).is_err());
        assert!(positive("x", 0.0).is_err());
        assert_eq!(non_negative("x", 0.0), Ok(0.0));
        let e = ConfigError::new("record_every", 0, "≥ 1");
        assert_eq!(e.to_string(), "record_every = 0: allowed ≥ 1");
    }
}
