//! Interpolation of a collocation plan between its points, as the collocation scheme
//! itself assumes it (Kelly 2017, §4): shared by the planner (re-simulation, TVLQR,
//! mesh refinement) and the controller (the reference x*(t), u*(t) at every sample).
//!
//! A plan is `times` (P, increasing, seconds), `states` (P × (2N+3)), `inputs` (P, m/s²)
//! and, for the state interpolant, the dynamics `f(x_j, u_j)` at the points.
//!
//! * [`Scheme::Trapezoidal`]: P = K+1 knots; u linear, x quadratic with ẋ linear between
//!   the knot derivatives.
//! * [`Scheme::HermiteSimpson`]: P = 2K+1 (knots at even j, interval midpoints at odd j);
//!   u the quadratic through (u_a, u_m, u_b), x the cubic Hermite polynomial through the
//!   knot states and knot derivatives (the midpoint state equals it by the Hermite
//!   defect at a converged solution).
//!
//! Times outside [t_0, t_{P−1}] are clamped.

use serde::{Deserialize, Serialize};

/// Collocation scheme of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// Trapezoidal: input piecewise linear, state piecewise quadratic.
    Trapezoidal,
    /// Hermite–Simpson (separated): input piecewise quadratic, state piecewise cubic.
    HermiteSimpson,
}

impl std::str::FromStr for Scheme {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "trapezoidal" | "trap" => Ok(Scheme::Trapezoidal),
            "hermite-simpson" | "hs" => Ok(Scheme::HermiteSimpson),
            _ => Err(format!(
                "unknown scheme {s:?}: expected hermite-simpson or trapezoidal"
            )),
        }
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Scheme::Trapezoidal => "trapezoidal",
            Scheme::HermiteSimpson => "hermite-simpson",
        })
    }
}

impl Scheme {
    /// Points per interval step: 1 (trapezoidal) or 2 (Hermite–Simpson, with midpoints).
    pub fn step(self) -> usize {
        match self {
            Scheme::Trapezoidal => 1,
            Scheme::HermiteSimpson => 2,
        }
    }

    /// Whether `points` is a valid point count of this scheme (≥ 2; odd for
    /// Hermite–Simpson).
    pub fn valid_points(self, points: usize) -> bool {
        match self {
            Scheme::Trapezoidal => points >= 2,
            Scheme::HermiteSimpson => points >= 3 && points % 2 == 1,
        }
    }

    /// The interval of the scheme containing t (clamped): the indices (a, b) of its knots
    /// (b = a + [`Self::step`]) and s = t − t_a \[s\]. Needs [`Self::valid_points`].
    pub fn interval(self, times: &[f64], t: f64) -> (usize, usize, f64) {
        let p = times.len();
        let step = self.step();
        let t = t.clamp(times[0], times[p - 1]);
        let j = times.partition_point(|&s| s <= t).clamp(1, p - 1) - 1;
        let a = (j / step * step).min(p - 1 - step);
        (a, a + step, t - times[a])
    }

    /// u(t) from the plan's points `times`, `inputs` [m/s²]; 0 for an empty plan.
    pub fn input_at(self, times: &[f64], inputs: &[f64], t: f64) -> f64 {
        match times.len() {
            0 => return 0.0,
            1 => return inputs[0],
            _ => {}
        }
        if !self.valid_points(times.len()) {
            return Scheme::Trapezoidal.input_at(times, inputs, t);
        }
        let (a, b, s) = self.interval(times, t);
        let r = s / (times[b] - times[a]);
        match self {
            Scheme::Trapezoidal => inputs[a] + r * (inputs[b] - inputs[a]),
            Scheme::HermiteSimpson => {
                // Lagrange quadratic through r = 0, ½, 1.
                let (ua, um, ub) = (inputs[a], inputs[a + 1], inputs[b]);
                ua * 2.0 * (r - 0.5) * (r - 1.0) - um * 4.0 * r * (r - 1.0)
                    + ub * 2.0 * r * (r - 0.5)
            }
        }
    }

    /// x(t) into `out` (length 2N+3) from the knot states `states` and their derivatives
    /// `derivs` = f(x_j, u_j) (both P rows of 2N+3). Needs [`Self::valid_points`].
    pub fn state_into(
        self,
        times: &[f64],
        states: &[Vec<f64>],
        derivs: &[Vec<f64>],
        t: f64,
        out: &mut [f64],
    ) {
        let (a, b, s) = self.interval(times, t);
        let h = times[b] - times[a];
        let (xa, xb, fa, fb) = (&states[a], &states[b], &derivs[a], &derivs[b]);
        match self {
            Scheme::Trapezoidal => {
                for i in 0..out.len() {
                    out[i] = xa[i] + fa[i] * s + (fb[i] - fa[i]) * (s * s / (2.0 * h));
                }
            }
            Scheme::HermiteSimpson => {
                let tau = s / h;
                let (t2, t3) = (tau * tau, tau * tau * tau);
                let (c0, c1) = (2.0 * t3 - 3.0 * t2 + 1.0, h * (t3 - 2.0 * t2 + tau));
                let (c2, c3) = (-2.0 * t3 + 3.0 * t2, h * (t3 - t2));
                for i in 0..out.len() {
                    out[i] = c0 * xa[i] + c1 * fa[i] + c2 * xb[i] + c3 * fb[i];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Hermite–Simpson state interpolant reproduces cubics exactly and the input
    /// interpolant quadratics, on an uneven grid.
    #[test]
    fn exact_on_polynomials_of_the_scheme_order() {
        let times = [0.0, 0.1, 0.2, 0.5, 0.8];
        let x = |t: f64| 1.0 - 2.0 * t + 3.0 * t * t - 4.0 * t * t * t;
        let xd = |t: f64| -2.0 + 6.0 * t - 12.0 * t * t;
        let u = |t: f64| 0.5 + t - 2.0 * t * t;
        let states: Vec<Vec<f64>> = times.iter().map(|&t| vec![x(t)]).collect();
        let derivs: Vec<Vec<f64>> = times.iter().map(|&t| vec![xd(t)]).collect();
        let inputs: Vec<f64> = times.iter().map(|&t| u(t)).collect();
        let mut out = [0.0];
        for k in 0..=80 {
            let t = k as f64 * 0.01;
            Scheme::HermiteSimpson.state_into(&times, &states, &derivs, t, &mut out);
            assert!((out[0] - x(t)).abs() < 1e-13, "t={t}");
            let ui = Scheme::HermiteSimpson.input_at(&times, &inputs, t);
            assert!((ui - u(t)).abs() < 1e-13, "t={t}");
        }
        // Trapezoidal: exact for quadratic x with linear derivative, linear u.
        let x2 = |t: f64| 1.0 + t - 3.0 * t * t;
        let xd2 = |t: f64| 1.0 - 6.0 * t;
        let states: Vec<Vec<f64>> = times.iter().map(|&t| vec![x2(t)]).collect();
        let derivs: Vec<Vec<f64>> = times.iter().map(|&t| vec![xd2(t)]).collect();
        let inputs: Vec<f64> = times.iter().map(|&t| 2.0 - t).collect();
        for k in 0..=80 {
            let t = k as f64 * 0.01;
            Scheme::Trapezoidal.state_into(&times, &states, &derivs, t, &mut out);
            assert!((out[0] - x2(t)).abs() < 1e-13, "t={t}");
            let ui = Scheme::Trapezoidal.input_at(&times, &inputs, t);
            assert!((ui - (2.0 - t)).abs() < 1e-13);
        }
        // clamped outside the plan
        assert_eq!(Scheme::Trapezoidal.input_at(&times, &inputs, -1.0), 2.0);
        assert!((Scheme::Trapezoidal.input_at(&times, &inputs, 9.0) - 1.2).abs() < 1e-15);
    }
}
