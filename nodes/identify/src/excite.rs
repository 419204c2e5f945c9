//! Excitation signals for identification: a windowed multisine of the cart position.
//!
//! `y(t) = w(t) Σ_k A_k sin(ω_k t + φ_k)` on `[0, T]`, 0 outside, with a quintic-smoothstep ramp window w
//! of length `ramp_s` at both ends (so y, ẏ and ÿ start and end at 0: the cart starts and stops at
//! rest at the rail centre). Frequencies are log-spaced in `[f_min, f_max]`, the amplitudes give
//! every component the same acceleration amplitude (A_k ∝ 1/ω_k²), Schroeder phases keep the
//! crest factor low, and the whole signal is scaled to the largest amplitude that respects
//! `|y| ≤ max_position`, `|ẏ| ≤ max_velocity`, `|ÿ| ≤ max_accel` (checked on a 1 ms grid; the
//! acceleration u = ÿ is analytic, not differenced).

use serde::{Deserialize, Serialize};

use crate::IdentError;

/// Design of a [`Multisine`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultisineSpec {
    /// Duration T \[s\].
    pub duration_s: f64,
    /// Lowest frequency \[Hz\].
    pub f_min_hz: f64,
    /// Highest frequency \[Hz\].
    pub f_max_hz: f64,
    /// Number of sine components (≥ 1).
    pub components: usize,
    /// Ramp in and out \[s\] (≤ T/2).
    pub ramp_s: f64,
    /// Largest |y| \[m\] (the rail half-length with a margin).
    pub max_position_m: f64,
    /// Largest |ẏ| \[m/s\].
    pub max_velocity_m_s: f64,
    /// Largest |ÿ| \[m/s²\].
    pub max_accel_m_s2: f64,
}

impl Default for MultisineSpec {
    /// 10 s, 0.3–5 Hz, 12 components, 1 s ramps, |y| ≤ 0.3 m, |ẏ| ≤ 1.5 m/s, |ÿ| ≤ 8 m/s².
    fn default() -> Self {
        MultisineSpec {
            duration_s: 10.0,
            f_min_hz: 0.3,
            f_max_hz: 5.0,
            components: 12,
            ramp_s: 1.0,
            max_position_m: 0.3,
            max_velocity_m_s: 1.5,
            max_accel_m_s2: 8.0,
        }
    }
}

/// A designed multisine: position, velocity and acceleration at any time.
#[derive(Debug, Clone, PartialEq)]
pub struct Multisine {
    spec: MultisineSpec,
    amp: Vec<f64>,
    omega: Vec<f64>,
    phase: Vec<f64>,
}

impl Multisine {
    /// Designs the signal; errors name the spec field that is out of range.
    pub fn new(spec: MultisineSpec) -> Result<Multisine, IdentError> {
        let bad = |m: &str| Err(IdentError::Options(format!("multisine: {m}")));
        let s = &spec;
        if !(s.duration_s > 0.0 && s.duration_s.is_finite()) {
            return bad("duration_s must be > 0");
        }
        if !(s.f_min_hz > 0.0 && s.f_max_hz >= s.f_min_hz && s.f_max_hz.is_finite()) {
            return bad("need 0 < f_min_hz <= f_max_hz");
        }
        if s.components == 0 || s.components > 200 {
            return bad("components must be 1..=200");
        }
        if !(s.ramp_s > 0.0 && 2.0 * s.ramp_s <= s.duration_s) {
            return bad("ramp_s must be in (0, duration_s/2]");
        }
        if !(s.max_position_m > 0.0 && s.max_velocity_m_s > 0.0 && s.max_accel_m_s2 > 0.0) {
            return bad("limits must be > 0");
        }
        let k = s.components;
        let omega: Vec<f64> = (0..k)
            .map(|i| {
                let r = if k == 1 {
                    0.0
                } else {
                    i as f64 / (k - 1) as f64
                };
                std::f64::consts::TAU * s.f_min_hz * (s.f_max_hz / s.f_min_hz).powf(r)
            })
            .collect();
        let phase: Vec<f64> = (0..k)
            .map(|i| -std::f64::consts::PI * (i * (i + 1)) as f64 / k as f64)
            .collect();
        let amp: Vec<f64> = omega.iter().map(|w| 1.0 / (w * w)).collect();
        let mut m = Multisine {
            spec,
            amp,
            omega,
            phase,
        };
        let (mut py, mut pv, mut pa) = (0.0f64, 0.0f64, 0.0f64);
        let steps = (m.spec.duration_s / 1e-3).ceil() as usize;
        for i in 0..=steps {
            let (y, v, a) = m.eval(i as f64 * 1e-3);
            py = py.max(y.abs());
            pv = pv.max(v.abs());
            pa = pa.max(a.abs());
        }
        let scale = (m.spec.max_position_m / py)
            .min(m.spec.max_velocity_m_s / pv)
            .min(m.spec.max_accel_m_s2 / pa);
        for a in &mut m.amp {
            *a *= scale;
        }
        Ok(m)
    }

    /// The design.
    pub fn spec(&self) -> &MultisineSpec {
        &self.spec
    }

    /// (y \[m\], ẏ \[m/s\], ÿ \[m/s²\]) at time t \[s\] (0 outside [0, T]).
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let tt = self.spec.duration_s;
        if !(0.0..=tt).contains(&t) {
            return (0.0, 0.0, 0.0);
        }
        let r = self.spec.ramp_s;
        // Window on the ramps, τ the distance to the nearer end.
        let (tau, sign) = if t < r {
            (t, 1.0)
        } else if t > tt - r {
            (tt - t, -1.0)
        } else {
            (r, 0.0)
        };
        let (w, wd, wdd) = if sign == 0.0 {
            (1.0, 0.0, 0.0)
        } else {
            // Quintic smoothstep in x = τ/r: w, w', w'' are 0 at x = 0 and (1, 0, 0) at x = 1.
            let x = tau / r;
            let w = x * x * x * (10.0 + x * (-15.0 + 6.0 * x));
            let d = 30.0 * x * x * (1.0 - x) * (1.0 - x) / r;
            let dd = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (r * r);
            (w, sign * d, dd)
        };
        let (mut s, mut sd, mut sdd) = (0.0, 0.0, 0.0);
        for ((a, om), ph) in self.amp.iter().zip(&self.omega).zip(&self.phase) {
            let (sn, cs) = (om * t + ph).sin_cos();
            s += a * sn;
            sd += a * om * cs;
            sdd -= a * om * om * sn;
        }
        (w * s, wd * s + w * sd, wdd * s + 2.0 * wd * sd + w * sdd)
    }

    /// Cart acceleration u \[m/s²\] at t \[s\].
    pub fn acceleration(&self, t: f64) -> f64 {
        self.eval(t).2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Within the limits; starts and ends at rest; ÿ and ẏ agree with central differences of
    /// y (tolerance 1e-5 relative to the limit); integrating the ZOH of u (held over 1 ms
    /// samples, midpoint values) keeps the cart within 1 mm of y(t).
    #[test]
    fn limits_rest_and_derivatives() {
        let spec = MultisineSpec::default();
        let m = Multisine::new(spec.clone()).unwrap();
        let (mut py, mut pv, mut pa) = (0.0f64, 0.0f64, 0.0f64);
        let h = 1e-5;
        for i in 0..10_000 {
            let t = i as f64 * 1e-3 + 3e-4;
            let (y, v, a) = m.eval(t);
            py = py.max(y.abs());
            pv = pv.max(v.abs());
            pa = pa.max(a.abs());
            if t > h && t < spec.duration_s - h {
                let (yp, vp, _) = m.eval(t + h);
                let (ym, vm, _) = m.eval(t - h);
                assert!(((yp - ym) / (2.0 * h) - v).abs() < 1e-5 * spec.max_velocity_m_s);
                assert!(((vp - vm) / (2.0 * h) - a).abs() < 1e-4 * spec.max_accel_m_s2);
            }
        }
        assert!(py <= spec.max_position_m * 1.001 && pv <= spec.max_velocity_m_s * 1.001);
        assert!(pa <= spec.max_accel_m_s2 * 1.001);
        // Active: at least one limit reached within 1 %.
        assert!(
            py > 0.99 * spec.max_position_m
                || pv > 0.99 * spec.max_velocity_m_s
                || pa > 0.99 * spec.max_accel_m_s2
        );
        let (y0, v0, a0) = m.eval(0.0);
        let (y1, v1, a1) = m.eval(spec.duration_s);
        for v in [y0, v0, y1, v1] {
            assert!(v.abs() < 1e-12, "{v}");
        }
        assert!(a0.abs() < 1e-9 && a1.abs() < 1e-9, "{a0} {a1}");
        let (mut y, mut v) = (0.0, 0.0);
        let dt = 1e-3;
        let mut worst: f64 = 0.0;
        for k in 0..10_000 {
            let u = m.acceleration((k as f64 + 0.5) * dt);
            y += v * dt + 0.5 * u * dt * dt;
            v += u * dt;
            worst = worst.max((y - m.eval((k + 1) as f64 * dt).0).abs());
        }
        assert!(worst < 1e-3, "ZOH cart departs from y(t) by {worst} m");
    }
}
