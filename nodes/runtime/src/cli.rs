//! Value parsers for command-line arguments (plain functions, usable as clap value parsers):
//! numbers that must be finite and in range, durations, lists.

use std::time::Duration;

/// Parses a duration in seconds that must be finite and >= 0.
pub fn seconds(s: &str) -> Result<Duration, String> {
    let v: f64 = s.trim().parse().map_err(|e| format!("{s:?}: {e}"))?;
    if !(v.is_finite() && v >= 0.0) {
        return Err(format!("{s:?}: must be a finite number of seconds >= 0"));
    }
    Ok(Duration::from_secs_f64(v))
}

/// Parses a number that must be finite and > 0.
pub fn positive(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|e| format!("{s:?}: {e}"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{s:?}: must be a finite number > 0"));
    }
    Ok(v)
}

/// Parses a number that must be finite and >= 0.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|e| format!("{s:?}: {e}"))?;
    if !(v.is_finite() && v >= 0.0) {
        return Err(format!("{s:?}: must be a finite number >= 0"));
    }
    Ok(v)
}

/// Parses comma-separated finite numbers.
pub fn numbers(s: &str) -> Result<Vec<f64>, String> {
    s.split(',')
        .map(|p| {
            let v: f64 = p.trim().parse().map_err(|e| format!("{p:?}: {e}"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("{p:?}: not finite"))
            }
        })
        .collect()
}
