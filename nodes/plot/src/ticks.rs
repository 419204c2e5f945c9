//! "Nice" axis ticks (1, 2 or 5 × 10^k) and their labels.

/// Upper bound on the number of ticks [`nice_ticks`] will ever generate.
const MAX_TICKS: f64 = 1000.0;

/// A tick step written as `mantissa × 10^exponent`, `mantissa` ∈ {1, 2, 5}.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Step {
    mantissa: i64,
    exponent: i32,
}

impl Step {
    /// The nice step closest to `raw` (thresholds 1.5, 3 and 7 on the normalised mantissa).
    fn near(raw: f64) -> Self {
        if !(raw.is_finite() && raw > 0.0) {
            return Self {
                mantissa: 1,
                exponent: 0,
            };
        }
        let mut exponent = (raw.log10() + 1e-9).floor() as i32;
        let f = raw / pow10(exponent);
        let mantissa = if f < 1.5 {
            1
        } else if f < 3.0 {
            2
        } else if f < 7.0 {
            5
        } else {
            exponent += 1;
            1
        };
        Self { mantissa, exponent }
    }

    /// The next smaller nice step (5 → 2 → 1 → 0.5 …).
    fn smaller(self) -> Self {
        match self.mantissa {
            5 => Self {
                mantissa: 2,
                ..self
            },
            2 => Self {
                mantissa: 1,
                ..self
            },
            _ => Self {
                mantissa: 5,
                exponent: self.exponent - 1,
            },
        }
    }

    fn value(self) -> f64 {
        scaled(self.mantissa, self.exponent)
    }
}

/// `10^k` as an `f64`.
fn pow10(k: i32) -> f64 {
    10f64.powi(k)
}

/// `n × 10^k`, computed so that e.g. `3 × 10^-1` is exactly the literal `0.3`.
fn scaled(n: i64, k: i32) -> f64 {
    if k >= 0 {
        n as f64 * pow10(k)
    } else {
        n as f64 / pow10(-k)
    }
}

/// The "nice" step (1, 2 or 5 × 10^k) nearest to `raw`.
///
/// The mantissa of `raw` is rounded with thresholds 1.5, 3 and 7: e.g. `0.2 → 0.2`,
/// `3.16 → 5`, `0.07 → 0.1`, `2.9 → 2`. Non-positive or non-finite input gives `1`.
pub fn nice_step(raw: f64) -> f64 {
    Step::near(raw).value()
}

/// Tick values for an axis spanning `min..=max`, aiming at about `target` intervals.
///
/// The step is [`nice_step`]`((max - min) / target)`; the ticks are the multiples of that
/// step that lie inside `[min, max]` (inclusive, with a 1e-9-step tolerance), so the axis
/// range itself is never widened. If fewer than two multiples fit, the step is reduced
/// along 5 → 2 → 1 → 0.5 … (at most four times) until two do. Values are computed as
/// `i × step` (no accumulation), so `0..1` gives exactly `0, 0.2, 0.4, 0.6, 0.8, 1`.
///
/// Known answers: `nice_ticks(0.0, 1.0, 5) == [0, 0.2, 0.4, 0.6, 0.8, 1]`,
/// `nice_ticks(-3.7, 12.1, 5) == [0, 5, 10]` (step 5; −5 and 15 lie outside the range),
/// `nice_ticks(-3.7, 12.1, 8) == [-2, 0, 2, …, 12]`.
///
/// Degenerate input never panics: `min == max` gives `[min]`, a reversed or non-finite
/// range gives `[]`, `target == 0` is treated as 1.
pub fn nice_ticks(min: f64, max: f64, target: usize) -> Vec<f64> {
    if !(min.is_finite() && max.is_finite()) || max < min {
        return Vec::new();
    }
    if max == min {
        return vec![min];
    }
    let mut step = Step::near((max - min) / target.max(1) as f64);
    let mut ticks = ticks_for(min, max, step);
    for _ in 0..4 {
        if ticks.len() >= 2 {
            break;
        }
        step = step.smaller();
        ticks = ticks_for(min, max, step);
    }
    ticks
}

/// The step [`nice_ticks`] used for `ticks` (difference of the first two), or `fallback`.
pub(crate) fn step_of(ticks: &[f64], fallback: f64) -> f64 {
    match ticks {
        [a, b, ..] => b - a,
        _ => fallback,
    }
}

fn ticks_for(min: f64, max: f64, step: Step) -> Vec<f64> {
    let s = step.value();
    if !(s.is_finite() && s > 0.0) {
        return Vec::new();
    }
    let first = (min / s - 1e-9).ceil();
    let last = (max / s + 1e-9).floor();
    if !(first.is_finite() && last.is_finite()) || last - first > MAX_TICKS || last < first {
        return Vec::new();
    }
    let (first, last) = (first as i64, last as i64);
    (first..=last)
        .map(|i| scaled(i.saturating_mul(step.mantissa), step.exponent))
        .collect()
}

/// Label for tick `value` on an axis whose tick spacing is `step`.
///
/// Uses just enough decimals for the step (`step 0.2 → "0.4"`, `step 5 → "10"`,
/// `step 0.05 → "0.15"`); values within 1e-9 steps of zero print as `"0"` (never `"-0"`).
/// For very large or very small steps (≥ 1e6 or < 1e-4) it switches to compact exponent
/// form such as `"1.5e6"` or `"-2e-5"`.
pub fn format_tick(value: f64, step: f64) -> String {
    if !value.is_finite() {
        return format!("{value}");
    }
    let step = if step.is_finite() && step > 0.0 {
        step.abs()
    } else {
        1.0
    };
    if value.abs() < step * 1e-9 {
        return "0".to_string();
    }
    let k = (step.log10() + 1e-9).floor() as i32;
    if (-4..6).contains(&k) {
        let decimals = (-k).max(0) as usize;
        return format!("{value:.decimals$}");
    }
    // Exponent form: value = n × 10^k with n an integer; strip trailing zeros of n.
    let mut n = (value / pow10(k)).round() as i64;
    let mut e = k;
    if n == 0 {
        return "0".to_string();
    }
    while n % 10 == 0 {
        n /= 10;
        e += 1;
    }
    let digits = n.unsigned_abs().to_string();
    let exp = e + digits.len() as i32 - 1;
    let sign = if n < 0 { "-" } else { "" };
    let (head, tail) = digits.split_at(1);
    if tail.is_empty() {
        format!("{sign}{head}e{exp}")
    } else {
        format!("{sign}{head}.{tail}e{exp}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_step_known_answers() {
        assert_eq!(nice_step(0.2), 0.2);
        assert_eq!(nice_step(3.16), 5.0);
        assert_eq!(nice_step(2.9), 2.0);
        assert_eq!(nice_step(0.07), 0.1);
        assert_eq!(nice_step(1.0), 1.0);
        assert_eq!(nice_step(1499.0), 1000.0);
        assert_eq!(nice_step(0.0), 1.0);
        assert_eq!(nice_step(f64::NAN), 1.0);
    }

    #[test]
    fn unit_range() {
        assert_eq!(nice_ticks(0.0, 1.0, 5), vec![0.0, 0.2, 0.4, 0.6, 0.8, 1.0]);
    }

    #[test]
    fn awkward_range() {
        assert_eq!(nice_ticks(-3.7, 12.1, 5), vec![0.0, 5.0, 10.0]);
        let expect: Vec<f64> = (-1..=6).map(|i| f64::from(i) * 2.0).collect();
        assert_eq!(nice_ticks(-3.7, 12.1, 8), expect);
    }

    #[test]
    fn always_two_ticks_when_possible() {
        // Step 0.5 would only hit 1.0; reduced to 0.2 → 0.8, 1.0, 1.2.
        let t = nice_ticks(0.79, 1.21, 1);
        assert!(t.len() >= 2, "{t:?}");
        assert!(t.iter().all(|&v| (0.79..=1.21).contains(&v)));
    }

    #[test]
    fn degenerate_ranges() {
        assert_eq!(nice_ticks(2.0, 2.0, 5), vec![2.0]);
        assert!(nice_ticks(2.0, 1.0, 5).is_empty());
        assert!(nice_ticks(f64::NAN, 1.0, 5).is_empty());
        assert!(nice_ticks(0.0, f64::INFINITY, 5).is_empty());
        assert!(!nice_ticks(0.0, 1.0, 0).is_empty());
        assert!(nice_ticks(-1e308, 1e308, 5).len() <= 1001);
        assert!(nice_ticks(1.0, 1.0 + 1e-15, 5).len() <= 1001);
    }

    #[test]
    fn labels() {
        assert_eq!(format_tick(0.4, 0.2), "0.4");
        assert_eq!(format_tick(10.0, 5.0), "10");
        assert_eq!(format_tick(0.15, 0.05), "0.15");
        assert_eq!(format_tick(-1e-17, 0.1), "0");
        assert_eq!(format_tick(-0.0, 1.0), "0");
        assert_eq!(format_tick(-2.5, 0.5), "-2.5");
        assert_eq!(format_tick(1_500_000.0, 500_000.0), "1500000");
        assert_eq!(format_tick(3e6, 1e6), "3e6");
        assert_eq!(format_tick(1.5e7, 5e6), "1.5e7");
        assert_eq!(format_tick(-2e-5, 1e-5), "-2e-5");
        assert_eq!(format_tick(300.0, 100.0), "300");
    }
}
