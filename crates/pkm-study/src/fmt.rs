//! How numbers are written in `results.csv`, `report.md` and the tuning's files: the shortest
//! round-trip form of a cell, 4 significant digits in a table, and plain seconds.

/// A number in its shortest round-trip form; empty for NaN and infinities (never a cell that
/// looks like a result and is not one).
pub fn fmt_num(v: f64) -> String {
    if v.is_finite() {
        let mut b = ryu::Buffer::new();
        let s = b.format_finite(v);
        s.strip_suffix(".0").unwrap_or(s).to_string()
    } else {
        String::new()
    }
}

/// A number with 4 significant digits (scientific notation for very small or large ones).
pub fn sig4(v: f64) -> String {
    if !v.is_finite() {
        return "n/a".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.3e}");
    }
    let d = (3 - a.log10().floor() as i32).clamp(0, 8) as usize;
    format!("{v:.d$}")
}

/// Seconds and other plain numbers as written in a scenario: no trailing zeros.
pub fn plain(v: f64) -> String {
    fmt_num(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_round_trip_and_tables_keep_four_digits() {
        for v in [0.1, 1.0 / 3.0, 1e-300, 12345.678, -2.5] {
            assert_eq!(fmt_num(v).parse::<f64>().unwrap(), v);
        }
        assert_eq!(fmt_num(3.0), "3");
        assert_eq!(fmt_num(f64::NAN), "");
        assert_eq!(fmt_num(f64::INFINITY), "");
        assert_eq!(sig4(1.23456), "1.235");
        assert_eq!(sig4(123.456), "123.5");
        assert_eq!(sig4(0.0), "0");
        assert_eq!(sig4(1e-5), "1.000e-5");
        assert_eq!(sig4(f64::NAN), "n/a");
    }
}
