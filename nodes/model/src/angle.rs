//! Angle wrapping, one convention for the whole project: (−π, π] in radians and
//! (−180°, 180°] in degrees. A value already in range is returned unchanged (bit for bit, and
//! without a remainder: the real-time loops wrap every joint on every sample, and the common
//! case is an angle in range); NaN stays NaN, ±∞ gives NaN.

use std::f64::consts::{PI, TAU};

/// `a` \[rad\] wrapped into (−π, π].
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    wrap(a, PI, TAU)
}

/// `d` \[deg\] wrapped into (−180°, 180°].
#[inline]
pub fn wrap_deg(d: f64) -> f64 {
    wrap(d, 180.0, 360.0)
}

#[inline]
fn wrap(a: f64, half: f64, full: f64) -> f64 {
    if a > -half && a <= half {
        return a;
    }
    let w = a.rem_euclid(full);
    if w > half {
        w - full
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(-PI), PI);
        assert_eq!(wrap_pi(-0.5), -0.5);
        assert_eq!(wrap_pi(1e-300), 1e-300);
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(7.0) - (7.0 - TAU)).abs() < 1e-12);
        assert!((wrap_pi(-7.0) - (TAU - 7.0)).abs() < 1e-12);
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(370.0), 10.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert!(wrap_pi(f64::NAN).is_nan() && wrap_deg(f64::INFINITY).is_nan());
    }

    /// Property: the result is in range and differs from the input by a whole number of turns.
    #[test]
    fn in_range_and_whole_turns_away() {
        let mut a = -1000.0;
        while a < 1000.0 {
            let w = wrap_pi(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            let turns = (a - w) / TAU;
            assert!((turns - turns.round()).abs() < 1e-9, "{a} -> {w}");
            a += 0.37;
        }
    }
}
