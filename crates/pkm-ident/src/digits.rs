//! Numbers in words: significant digits in plain decimal notation.

/// `v` with `digits` significant digits, in plain decimal notation (valid TOML and JSON).
pub fn significant(v: f64, digits: usize) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let mag = v.abs().log10().floor() as i64;
    let decimals = (digits as i64 - 1 - mag).max(0) as usize;
    format!("{v:.decimals$}")
}
