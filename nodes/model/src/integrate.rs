//! ODE integrators: fixed-step classic RK4 (the real-time path) and adaptive
//! Dormand–Prince 5(4) (the independent reference).

use nalgebra::DVector;

use crate::ad::Scalar;
use crate::chain::{CartPendulum, ModelError};

/// One classic RK4 step of the autonomous ODE ẋ = f(x) with the input held over the step:
/// the project's one RK4. `f(x, k)` writes ẋ at `x` into `k`; an error from it ends the
/// step (and is returned, `out` then unspecified). Generic over the scalar (`f64` for
/// simulation, dual numbers for the identification's exact Jacobians) and over the array
/// size D; only the first `len` entries (≤ D) are integrated, the rest of `out` is copied
/// from `x`, so a fixed array can hold a smaller state. Allocation-free; dt \[s\].
#[inline]
pub fn rk4<S: Scalar, const D: usize, E>(
    mut f: impl FnMut(&[S; D], &mut [S; D]) -> Result<(), E>,
    x: &[S; D],
    len: usize,
    dt: f64,
    out: &mut [S; D],
) -> Result<(), E> {
    let len = len.min(D);
    let z = S::cst(0.0);
    let (mut k1, mut k2, mut k3, mut k4) = ([z; D], [z; D], [z; D], [z; D]);
    let mut tmp = *x;
    // Stage state x + c·k.
    let stage = |tmp: &mut [S; D], c: f64, k: &[S; D]| {
        for i in 0..len {
            tmp[i] = x[i] + k[i] * c;
        }
    };
    f(x, &mut k1)?;
    stage(&mut tmp, 0.5 * dt, &k1);
    f(&tmp, &mut k2)?;
    stage(&mut tmp, 0.5 * dt, &k2);
    f(&tmp, &mut k3)?;
    stage(&mut tmp, dt, &k3);
    f(&tmp, &mut k4)?;
    let w = dt / 6.0;
    *out = *x;
    for i in 0..len {
        out[i] = x[i] + (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]) * w;
    }
    Ok(())
}

/// One classic RK4 step ([`rk4`]) of the cart pendulum, input u \[m/s²\] held constant over
/// the step (zero-order hold), step dt \[s\]. Allocation-free; `x` and `out` have length
/// 2N+3 (else an error).
pub fn rk4_step_into(
    model: &CartPendulum,
    x: &[f64],
    u: f64,
    dt: f64,
    out: &mut [f64],
) -> Result<(), ModelError> {
    let d = model.state_dim();
    if x.len() != d || out.len() != d {
        return Err(ModelError::WrongLength {
            what: if x.len() != d { "x" } else { "out" },
            expected: d,
            got: if x.len() != d { x.len() } else { out.len() },
        });
    }
    // The link count N and the state dimension D = 2N+3 as constants: fixed-size stages.
    match model.n_links() {
        1 => rk4_fixed::<1, 5>(model, x, u, dt, out),
        2 => rk4_fixed::<2, 7>(model, x, u, dt, out),
        3 => rk4_fixed::<3, 9>(model, x, u, dt, out),
        4 => rk4_fixed::<4, 11>(model, x, u, dt, out),
        _ => rk4_fixed::<5, 13>(model, x, u, dt, out),
    }
}

/// [`rk4_step_into`] for N links at state dimension D = 2N+3 (every length checked equal to
/// it by the caller).
#[inline]
fn rk4_fixed<const N: usize, const D: usize>(
    model: &CartPendulum,
    x: &[f64],
    u: f64,
    dt: f64,
    out: &mut [f64],
) -> Result<(), ModelError> {
    let (Some(x), Some(out)) = (x.first_chunk::<D>(), out.first_chunk_mut::<D>()) else {
        return Err(ModelError::WrongLength {
            what: "x",
            expected: D,
            got: x.len(),
        });
    };
    rk4::<f64, D, ModelError>(
        |x, k| {
            model.derivative_n::<N>(x, u, k);
            Ok(())
        },
        x,
        D,
        dt,
        out,
    )
}

/// One classic RK4 step of the cart pendulum (allocating convenience form of
/// [`rk4_step_into`]). A state of the wrong length yields an all-NaN vector.
pub fn rk4_step(model: &CartPendulum, x: &DVector<f64>, u: f64, dt: f64) -> DVector<f64> {
    let d = model.state_dim();
    let mut out = DVector::zeros(d);
    match rk4_step_into(model, x.as_slice(), u, dt, out.as_mut_slice()) {
        Ok(()) => out,
        Err(_) => DVector::from_element(d, f64::NAN),
    }
}

/// Why an adaptive integration failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntegrateError {
    /// Bad tolerances, unsorted output times, non-finite times, etc.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// The right-hand side returned a vector of the wrong length.
    #[error("right-hand side returned length {got}, state has length {expected}")]
    WrongLength {
        /// State length.
        expected: usize,
        /// Returned length.
        got: usize,
    },
    /// The error control asked for a step below the minimum step.
    #[error("step size underflow at t = {t}: h = {h:e}")]
    StepSizeUnderflow {
        /// Time reached \[s\].
        t: f64,
        /// Step size that was too small \[s\].
        h: f64,
    },
    /// The step budget ([`Dopri5Options::max_steps`]) was exhausted.
    #[error("maximum number of steps ({steps}) reached at t = {t}")]
    MaxSteps {
        /// Time reached \[s\].
        t: f64,
        /// Step attempts made.
        steps: usize,
    },
    /// The state or its derivative became non-finite and smaller steps did not help.
    #[error("non-finite state or derivative at t = {t}")]
    NonFiniteState {
        /// Time reached \[s\].
        t: f64,
    },
}

/// Settings of [`dopri5`] / [`dopri5_at`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dopri5Options {
    /// Relative tolerance (> 0).
    pub rtol: f64,
    /// Absolute tolerance (> 0), in state units.
    pub atol: f64,
    /// Maximum number of step attempts (accepted + rejected).
    pub max_steps: usize,
    /// Minimum |step| \[s\]; the effective minimum is also at least 16·ε·|t|.
    pub h_min: f64,
    /// Maximum |step| \[s\].
    pub h_max: f64,
    /// Initial |step| \[s\]; 0 chooses it automatically (Hairer's heuristic).
    pub h_init: f64,
}

impl Default for Dopri5Options {
    /// rtol 1e-8, atol 1e-10, 1 000 000 steps, no explicit minimum/maximum step, automatic initial step.
    fn default() -> Self {
        Self {
            rtol: 1e-8,
            atol: 1e-10,
            max_steps: 1_000_000,
            h_min: 0.0,
            h_max: f64::INFINITY,
            h_init: 0.0,
        }
    }
}

/// Work counters of an adaptive integration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Dopri5Stats {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Right-hand-side evaluations.
    pub evaluations: usize,
}

/// Result of [`dopri5_at`]: the state at each requested time.
#[derive(Debug, Clone, PartialEq)]
pub struct Dopri5Output {
    /// The requested times \[s\] (copied).
    pub times: Vec<f64>,
    /// `x(times[k])`; the integrator stepped exactly onto each time.
    pub states: Vec<DVector<f64>>,
    /// Work counters.
    pub stats: Dopri5Stats,
}

// Dormand–Prince 5(4) tableau.
const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// 5th-order weights minus embedded 4th-order weights.
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];

/// Integrates x' = f(t, x) from (t0, x0) to t1 (forwards or backwards) with
/// adaptive Dormand–Prince 5(4); returns x(t1) and the work counters.
pub fn dopri5<F>(
    f: F,
    t0: f64,
    x0: &DVector<f64>,
    t1: f64,
    opts: &Dopri5Options,
) -> Result<(DVector<f64>, Dopri5Stats), IntegrateError>
where
    F: FnMut(f64, &DVector<f64>) -> DVector<f64>,
{
    let mut out = dopri5_at(f, t0, x0, &[t1], opts)?;
    Ok((out.states.pop().unwrap_or_else(|| x0.clone()), out.stats))
}

fn rms_norm(v: &DVector<f64>, scale: &DVector<f64>) -> f64 {
    let n = v.len().max(1) as f64;
    (v.iter()
        .zip(scale.iter())
        .map(|(a, s)| (a / s).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

/// Integrates x' = f(t, x) from (t0, x0) and returns the state at each of
/// `times`, which must be monotone (non-decreasing for forward, non-increasing
/// for backward integration) and on one side of t0; the integrator steps
/// exactly onto every requested time. Error control: the RMS over components
/// of `err_i / (atol + rtol·max(|x_i|, |x_new_i|))` must be ≤ 1.
/// Never panics; failures are reported as [`IntegrateError`].
pub fn dopri5_at<F>(
    mut f: F,
    t0: f64,
    x0: &DVector<f64>,
    times: &[f64],
    opts: &Dopri5Options,
) -> Result<Dopri5Output, IntegrateError>
where
    F: FnMut(f64, &DVector<f64>) -> DVector<f64>,
{
    let bad = |m: String| Err(IntegrateError::InvalidArgument(m));
    if !(opts.rtol > 0.0 && opts.rtol.is_finite() && opts.atol > 0.0 && opts.atol.is_finite()) {
        return bad(format!(
            "rtol = {}, atol = {}: must be finite and > 0",
            opts.rtol, opts.atol
        ));
    }
    if !(opts.h_min >= 0.0 && opts.h_max > 0.0 && opts.h_init >= 0.0 && opts.h_init.is_finite()) {
        return bad("h_min >= 0, h_max > 0 and finite h_init >= 0 required".into());
    }
    if !t0.is_finite() || times.iter().any(|t| !t.is_finite()) {
        return bad("times must be finite".into());
    }
    let dim = x0.len();
    let mut stats = Dopri5Stats::default();
    let t_last = times.last().copied().unwrap_or(t0);
    let dir = if t_last >= t0 { 1.0 } else { -1.0 };
    let mut prev = t0;
    for &t in times {
        if (t - prev) * dir < 0.0 {
            return bad(format!(
                "output times must be monotone from t0 = {t0} towards {t_last}"
            ));
        }
        prev = t;
    }
    if x0.iter().any(|v| !v.is_finite()) {
        return Err(IntegrateError::NonFiniteState { t: t0 });
    }

    let mut eval = |t: f64, x: &DVector<f64>, stats: &mut Dopri5Stats| {
        stats.evaluations += 1;
        let k = f(t, x);
        if k.len() != dim {
            Err(IntegrateError::WrongLength {
                expected: dim,
                got: k.len(),
            })
        } else {
            Ok(k)
        }
    };

    let mut t = t0;
    let mut x = x0.clone();
    let mut k1 = eval(t, &x, &mut stats)?;
    if k1.iter().any(|v| !v.is_finite()) {
        return Err(IntegrateError::NonFiniteState { t });
    }

    // Initial step size (Hairer, Nørsett, Wanner: Solving ODEs I, II.4).
    let span = (t_last - t0).abs();
    let mut h = if opts.h_init > 0.0 {
        opts.h_init
    } else {
        let sc = x.map(|v| opts.atol + opts.rtol * v.abs());
        let d0 = rms_norm(&x, &sc);
        let d1 = rms_norm(&k1, &sc);
        let h0 = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6
        } else {
            0.01 * d0 / d1
        };
        let h0 = h0.min(span.max(f64::MIN_POSITIVE));
        let x1 = &x + &k1 * (dir * h0);
        let k = eval(t + dir * h0, &x1, &mut stats)?;
        let d2 = rms_norm(&(k - &k1), &sc) / h0;
        let m = d1.max(d2);
        let h1 = if m <= 1e-15 || !m.is_finite() {
            (h0 * 1e-3).max(1e-6)
        } else {
            (0.01 / m).powf(0.2)
        };
        (100.0 * h0).min(h1)
    };
    h = h.min(opts.h_max);

    let mut states = Vec::with_capacity(times.len());
    let mut k: [DVector<f64>; 7] = std::array::from_fn(|_| DVector::zeros(dim));
    let mut last_rejected = false;
    let mut nonfinite = false;
    for &target in times {
        while (target - t) * dir > 0.0 {
            if stats.accepted + stats.rejected >= opts.max_steps {
                return Err(IntegrateError::MaxSteps {
                    t,
                    steps: stats.accepted + stats.rejected,
                });
            }
            let remaining = (target - t).abs();
            let h_min = opts
                .h_min
                .max(16.0 * f64::EPSILON * t.abs().max(target.abs()));
            let last = h >= remaining;
            let hs = if last { remaining } else { h };
            if !last && hs < h_min {
                return Err(if nonfinite {
                    IntegrateError::NonFiniteState { t }
                } else {
                    IntegrateError::StepSizeUnderflow { t, h: hs }
                });
            }
            let hd = dir * hs;
            k[0].copy_from(&k1);
            // Stage 7 is evaluated at the 5th-order solution x_new (FSAL).
            let mut x_new = x.clone();
            for s in 1..7 {
                let mut xs = x.clone();
                for (j, kj) in k.iter().enumerate().take(s) {
                    if A[s][j] != 0.0 {
                        xs.axpy(hd * A[s][j], kj, 1.0);
                    }
                }
                k[s] = eval(t + C[s] * hd, &xs, &mut stats)?;
                if s == 6 {
                    x_new.copy_from(&xs);
                }
            }
            let mut err = DVector::zeros(dim);
            for (j, kj) in k.iter().enumerate() {
                if E[j] != 0.0 {
                    err.axpy(hd * E[j], kj, 1.0);
                }
            }
            let sc = DVector::from_fn(dim, |i, _| {
                opts.atol + opts.rtol * x[i].abs().max(x_new[i].abs())
            });
            let e = rms_norm(&err, &sc);
            let finite = e.is_finite() && k[6].iter().all(|v| v.is_finite());
            if finite && e <= 1.0 {
                stats.accepted += 1;
                t = if last { target } else { t + hd };
                x = x_new;
                k1.copy_from(&k[6]);
                let mut fac = (0.9 * e.max(1e-10).powf(-0.2)).clamp(0.2, 10.0);
                if last_rejected {
                    fac = fac.min(1.0);
                }
                // keep the regular step size when only the output time clipped it
                h = if last { h.max(hs * fac) } else { hs * fac };
                h = h.min(opts.h_max);
                last_rejected = false;
                nonfinite = false;
            } else {
                stats.rejected += 1;
                nonfinite = !finite;
                let fac = if finite {
                    (0.9 * e.powf(-0.2)).clamp(0.2, 1.0)
                } else {
                    0.2
                };
                h = hs * fac;
                last_rejected = true;
                if h < h_min {
                    return Err(if nonfinite {
                        IntegrateError::NonFiniteState { t }
                    } else {
                        IntegrateError::StepSizeUnderflow { t, h }
                    });
                }
            }
        }
        states.push(x.clone());
    }
    Ok(Dopri5Output {
        times: times.to_vec(),
        states,
        stats,
    })
}
