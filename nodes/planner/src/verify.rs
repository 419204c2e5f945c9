//! Verification of a plan by a second code path: the input is interpolated as the
//! collocation scheme assumes (piecewise linear for trapezoidal, piecewise quadratic
//! through knot–midpoint–knot for Hermite–Simpson) and the model is re-simulated with the
//! adaptive Dormand–Prince integrator ([`pendulum_model::dopri5_at`], rtol 1e-10,
//! atol 1e-12), interval by interval (the input is smooth inside each interval), from the
//! planned start state. The state error ‖x_sim(t_j) − x*(t_j)‖∞ at every plan point is
//! reported; the open-loop replay of an unstable plant drifts, so only the error within
//! [`VerifyOptions::window`] is judged (docs/planning.md).

use nalgebra::DVector;
use pendulum_model::{dopri5_at, CartPendulum, Dopri5Options, IntegrateError};
use serde::{Deserialize, Serialize};

use crate::collocation::Scheme;

/// What to check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VerifyOptions {
    /// Judged window from t = 0 \[s\].
    pub window: f64,
    /// Largest acceptable ‖x_sim − x*‖∞ in the window (mixed units: m, rad, m/s, rad/s, m·s).
    pub tolerance: f64,
}

impl Default for VerifyOptions {
    /// Window 0.5 s, tolerance 0.05 (rad, rad/s, m, m/s). The error in the window is the
    /// collocation error amplified by the unstable plant, and what matters is whether the
    /// feedback can absorb it: measured, the double pendulum's 30-interval plan (error 0.041)
    /// swings up under the 2-DOF controller in closed loop while its feedforward-only replay
    /// departs at 2.1 s; a 60-interval triple plan has 0.058, a 100-interval one 0.0084.
    fn default() -> Self {
        Self {
            window: 0.5,
            tolerance: 0.05,
        }
    }
}

/// Result of [`resimulate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verification {
    /// ‖x_sim(t_j) − x*(t_j)‖∞ at every plan point.
    pub errors: Vec<f64>,
    /// Largest error for t ≤ window.
    pub max_error_in_window: f64,
    /// Largest error over the whole plan.
    pub max_error: f64,
    /// Error at T.
    pub final_error: f64,
    /// Time where the error first exceeds the tolerance \[s\] (None: never).
    pub first_exceeds_at: Option<f64>,
    /// The options used.
    pub options: VerifyOptions,
    /// max_error_in_window ≤ tolerance.
    pub accurate: bool,
    /// Right-hand-side evaluations of the integrator.
    pub evaluations: usize,
}

/// The input at time t \[s\] of a plan (points `times`, `inputs`) as the scheme interpolates
/// it; clamped to [0, T] ([`Scheme::input_at`]).
pub fn input_at(scheme: Scheme, times: &[f64], inputs: &[f64], t: f64) -> f64 {
    scheme.input_at(times, inputs, t)
}

/// Re-simulates `inputs` (interpolated per `scheme`) from `states[0]` and compares with
/// `states` at `times`.
pub fn resimulate(
    model: &CartPendulum,
    scheme: Scheme,
    times: &[f64],
    states: &[Vec<f64>],
    inputs: &[f64],
    opts: &VerifyOptions,
) -> Result<Verification, IntegrateError> {
    let p = times.len();
    if p < 2 || states.len() != p || inputs.len() != p {
        return Err(IntegrateError::InvalidArgument(format!(
            "plan with {p} times, {} states, {} inputs",
            states.len(),
            inputs.len()
        )));
    }
    let dopts = Dopri5Options {
        rtol: 1e-10,
        atol: 1e-12,
        ..Default::default()
    };
    let step = match scheme {
        Scheme::Trapezoidal => 1,
        Scheme::HermiteSimpson => 2,
    };
    let mut x = DVector::from_column_slice(&states[0]);
    let mut sim = vec![x.clone()];
    let mut evaluations = 0;
    let mut j = 0;
    while j < p - 1 {
        let end = (j + step).min(p - 1);
        let t0 = times[j];
        let (ta, tb) = (times[j], times[end]);
        let (ua, ub) = (inputs[j], inputs[end]);
        let um = if step == 2 {
            inputs[j + 1]
        } else {
            0.5 * (ua + ub)
        };
        let u = |t: f64| -> f64 {
            let s = (t - ta) / (tb - ta);
            if step == 1 {
                ua + s * (ub - ua)
            } else {
                ua * 2.0 * (s - 0.5) * (s - 1.0) - um * 4.0 * s * (s - 1.0)
                    + ub * 2.0 * s * (s - 0.5)
            }
        };
        let out = dopri5_at(
            |t, x: &DVector<f64>| model.derivative(x, u(t)),
            t0,
            &x,
            &times[j + 1..=end],
            &dopts,
        )?;
        evaluations += out.stats.evaluations;
        x = out.states.last().cloned().unwrap_or(x);
        sim.extend(out.states);
        j = end;
    }
    let errors: Vec<f64> = sim
        .iter()
        .zip(states)
        .map(|(a, b)| {
            a.iter()
                .zip(b)
                .fold(0.0f64, |m, (u, v)| m.max((u - v).abs()))
        })
        .collect();
    let in_window = errors
        .iter()
        .zip(times)
        .filter(|(_, &t)| t <= opts.window + 1e-12)
        .fold(0.0f64, |m, (e, _)| m.max(*e));
    let first = errors
        .iter()
        .zip(times)
        .find(|(e, _)| **e > opts.tolerance)
        .map(|(_, &t)| t);
    Ok(Verification {
        max_error_in_window: in_window,
        max_error: errors.iter().fold(0.0f64, |m, e| m.max(*e)),
        final_error: *errors.last().unwrap_or(&f64::NAN),
        first_exceeds_at: first,
        options: *opts,
        accurate: in_window <= opts.tolerance,
        errors,
        evaluations,
    })
}

/// Result of [`resimulate_closed_loop`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoopCheck {
    /// max(|y_sim − y*|, |θ_sim,i − θ*_i|) at every plan point (m, rad): the positions
    /// only, the quantities the controller's tracking limit and the swing-up's success
    /// criterion judge (rates differ by up to ~1 rad/s in the fast part of a swing-up that
    /// tracks within 2°).
    pub errors: Vec<f64>,
    /// Largest error over the plan.
    pub max_error: f64,
    /// Tolerance it was judged against (that of [`VerifyOptions`]).
    pub tolerance: f64,
    /// max_error ≤ tolerance.
    pub accurate: bool,
    /// Right-hand-side evaluations of the integrator.
    pub evaluations: usize,
}

/// The second check for plans that start at an unstable equilibrium, where the open-loop
/// replay of [`resimulate`] is dominated by the instability within the window: the model
/// re-simulated with the plan's own feedback, `u = u*(t) − K(t)(x − x*(t))` (u* and x* as
/// the scheme interpolates them, K linear between the points), by Dormand–Prince (rtol
/// 1e-10, atol 1e-12) over the whole plan from x*(0). A plan that is a trajectory of the
/// model up to its collocation error stays close to itself; one whose defects the feedback
/// has to fight, or whose gains do not stabilise it, does not. Judged on the positions
/// (see [`ClosedLoopCheck::errors`]) against `tolerance` (m, rad). `gains`: one row K(t_j)
/// of length 2N+3 per plan point.
pub fn resimulate_closed_loop(
    model: &CartPendulum,
    scheme: Scheme,
    times: &[f64],
    states: &[Vec<f64>],
    inputs: &[f64],
    gains: &[Vec<f64>],
    tolerance: f64,
) -> Result<ClosedLoopCheck, IntegrateError> {
    let p = times.len();
    if p < 2
        || states.len() != p
        || inputs.len() != p
        || gains.len() != p
        || !scheme.valid_points(p)
    {
        return Err(IntegrateError::InvalidArgument(format!(
            "plan with {p} times, {} states, {} inputs, {} gains",
            states.len(),
            inputs.len(),
            gains.len()
        )));
    }
    let nx = states[0].len();
    let derivs: Vec<Vec<f64>> = states
        .iter()
        .zip(inputs)
        .map(|(x, &u)| {
            let mut f = vec![0.0; nx];
            if model.derivative_into(x, u, &mut f).is_err() {
                f.iter_mut().for_each(|v| *v = f64::NAN);
            }
            f
        })
        .collect();
    let mut xs = vec![0.0; nx];
    let rhs = |t: f64, x: &DVector<f64>| -> DVector<f64> {
        let mut xr = vec![0.0; nx];
        scheme.state_into(times, states, &derivs, t, &mut xr);
        let j = times.partition_point(|&s| s <= t).clamp(1, p - 1) - 1;
        let w = ((t - times[j]) / (times[j + 1] - times[j])).clamp(0.0, 1.0);
        let mut u = scheme.input_at(times, inputs, t);
        for i in 0..nx {
            let k = gains[j][i] * (1.0 - w) + gains[j + 1][i] * w;
            u -= k * (x[i] - xr[i]);
        }
        model.derivative(x, u)
    };
    let dopts = Dopri5Options {
        rtol: 1e-10,
        atol: 1e-12,
        ..Default::default()
    };
    let x0 = DVector::from_column_slice(&states[0]);
    let out = dopri5_at(rhs, times[0], &x0, &times[1..], &dopts)?;
    let positions = (nx - 3) / 2 + 1; // y and the N angles
    let mut errors = vec![0.0];
    for (x, want) in out.states.iter().zip(&states[1..]) {
        xs.copy_from_slice(x.as_slice());
        errors.push(
            xs[..positions]
                .iter()
                .zip(want)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs())),
        );
    }
    let max_error = errors.iter().fold(0.0f64, |m, e| m.max(*e));
    Ok(ClosedLoopCheck {
        max_error,
        tolerance,
        accurate: max_error <= tolerance,
        errors,
        evaluations: out.stats.evaluations,
    })
}
