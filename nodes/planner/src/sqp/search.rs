//! Globalisation: the backtracking line search along the QP step, with the filter of
//! Wächter & Biegler (2006) on (θ = ‖c‖₁, f) or the Armijo test on the ℓ1 merit
//! `φ = f + ν‖c‖₁`, and one second-order correction (Maratos effect).

use super::active_set::{eqp_solution, EqpData};
use super::direction::Direction;
use super::driver::{Memory, Point, Problem, StepBox, Totals};
use super::qp::{solve_qp, QpData, QpOutcome, QpSol};
use super::sparse::l1_norm;
use super::{Globalisation, SqpOptions};

/// Filter margins γ_θ and γ_f and switching-condition constants δ, s_θ, s_φ of
/// Wächter & Biegler (2006), IPOPT's values.
const FILTER_GAMMA_THETA: f64 = 1e-5;
const FILTER_GAMMA_F: f64 = 1e-5;
const FILTER_DELTA: f64 = 1.0;
const FILTER_S_THETA: f64 = 1.1;
const FILTER_S_PHI: f64 = 2.3;
/// ‖c‖∞ below which a rejected full step gets its second-order correction.
const SOC_PRIMAL: f64 = 1e-3;

/// The filter: (θ, f) pairs a trial point must not be dominated by. θ_max bounds the
/// infeasibility; below θ_min steps are f-type (they need Armijo decrease of f).
pub(super) struct Filter {
    entries: Vec<(f64, f64)>,
    theta_max: f64,
    theta_min: f64,
}

impl Filter {
    /// The empty filter for a start point with ‖c‖₁ = `theta_start`.
    pub(super) fn new(theta_start: f64) -> Self {
        let theta_start = theta_start.max(1.0);
        Self {
            entries: Vec::new(),
            theta_max: 1e4 * theta_start,
            theta_min: 1e-4 * theta_start,
        }
    }

    /// Adds the point (θ0, f0) that a step left, with the margins.
    pub(super) fn augment(&mut self, theta0: f64, f0: f64) {
        self.entries.push((
            (1.0 - FILTER_GAMMA_THETA) * theta0,
            f0 - FILTER_GAMMA_F * theta0,
        ));
    }
}

/// The acceptance test of trial points at one iterate (f0, θ0) along a step with
/// directional derivative `gp` of f, merit penalty `nu` and predicted merit derivative
/// `dphi`.
pub(super) struct Acceptance<'a> {
    pub(super) filter: &'a Filter,
    pub(super) nu: f64,
    pub(super) gp: f64,
    pub(super) dphi: f64,
    pub(super) f0: f64,
    pub(super) theta0: f64,
    pub(super) opts: &'a SqpOptions,
}

impl Acceptance<'_> {
    /// Acceptance of a trial point (f_t, θ_t = ‖c‖₁) at step length a, by the merit test
    /// (`merit`) or the filter: None if rejected, Some(true) if accepted and the filter is
    /// to be augmented with the current point.
    fn test(&self, merit: bool, f_t: f64, th_t: f64, a: f64) -> Option<bool> {
        if !(f_t.is_finite() && th_t.is_finite()) {
            return None;
        }
        let phi0 = self.f0 + self.nu * self.theta0;
        // A rounding allowance: near a solution f and φ change by less than their
        // rounding error and an exact comparison rejects every step.
        let roundoff = 10.0 * f64::EPSILON * (1.0 + phi0.abs());
        let opts = self.opts;
        if merit {
            let phi = f_t + self.nu * th_t;
            // In filter mode (the fallback) the point left is added to the filter, so
            // that later steps cannot return to it.
            return (phi <= phi0 + opts.armijo * a * self.dphi.min(0.0) + roundoff)
                .then_some(opts.globalisation == Globalisation::Filter);
        }
        let filter = self.filter;
        if th_t >= filter.theta_max
            || filter
                .entries
                .iter()
                .any(|&(th, fj)| th_t >= th && f_t >= fj)
        {
            return None;
        }
        let (gp, theta0) = (self.gp, self.theta0);
        let switching =
            gp < 0.0 && a * (-gp).powf(FILTER_S_PHI) > FILTER_DELTA * theta0.powf(FILTER_S_THETA);
        let armijo = f_t <= self.f0 + opts.armijo * a * gp + roundoff;
        if switching && theta0 <= filter.theta_min {
            return armijo.then_some(false);
        }
        let decrease = th_t <= (1.0 - FILTER_GAMMA_THETA) * theta0
            || f_t <= self.f0 - FILTER_GAMMA_F * theta0 + roundoff;
        decrease.then_some(!(switching && armijo))
    }
}

/// An accepted trial point.
pub(super) struct Accepted {
    pub(super) z: Vec<f64>,
    pub(super) c: Vec<f64>,
    pub(super) f: f64,
    /// Step length (1 for a second-order correction).
    pub(super) alpha: f64,
    /// The filter is to be augmented with the point left.
    pub(super) augment: bool,
}

/// Backtracking (halving) from the full step: with the filter, first the filter test on
/// every step length, then the merit test on the same direction; with the merit
/// globalisation only the merit test. A rejected full step at a nearly feasible point
/// gets one second-order correction. None if no step length down to
/// [`SqpOptions::min_step`] passes.
#[allow(clippy::too_many_arguments)]
pub(super) fn line_search(
    prob: &Problem,
    pt: &Point,
    dir: &Direction,
    mem: &mut Memory,
    step: &StepBox,
    data: &QpData,
    acc: &Acceptance,
    primal: f64,
    totals: &mut Totals,
) -> Option<Accepted> {
    let opts = acc.opts;
    let modes: &[bool] = match opts.globalisation {
        Globalisation::Filter => &[false, true],
        Globalisation::Merit => &[true],
    };
    let mut z_trial = vec![0.0; prob.n];
    let mut c_trial = vec![0.0; prob.m];
    for &merit in modes {
        let mut alpha = 1.0;
        let mut soc_tried = false;
        while alpha >= opts.min_step {
            for (i, zt) in z_trial.iter_mut().enumerate() {
                *zt = prob.project(i, pt.z[i] + alpha * dir.sol.p[i]);
            }
            prob.nlp.constraints(&z_trial, &mut c_trial);
            let f_trial = prob.nlp.objective(&z_trial);
            let th_trial = l1_norm(&c_trial);
            if let Some(augment) = acc.test(merit, f_trial, th_trial, alpha) {
                return Some(Accepted {
                    z: z_trial,
                    c: c_trial,
                    f: f_trial,
                    alpha,
                    augment,
                });
            }
            if alpha == 1.0
                && !soc_tried
                && primal < SOC_PRIMAL
                && !dir.elastic
                && (merit || th_trial >= acc.theta0)
            {
                soc_tried = true;
                let soc =
                    second_order_correction(prob, pt, dir, mem, step, data, &c_trial, opts, totals);
                if let Some(s2) = soc {
                    let zs: Vec<f64> = (0..prob.n)
                        .map(|i| prob.project(i, pt.z[i] + s2.p[i]))
                        .collect();
                    let mut cs = vec![0.0; prob.m];
                    prob.nlp.constraints(&zs, &mut cs);
                    let fs = prob.nlp.objective(&zs);
                    if let Some(augment) = acc.test(merit, fs, l1_norm(&cs), 1.0) {
                        return Some(Accepted {
                            z: zs,
                            c: cs,
                            f: fs,
                            alpha,
                            augment,
                        });
                    }
                }
            }
            alpha *= 0.5;
        }
    }
    None
}

/// The second-order correction: the step's QP again with the constraints `c(z + p) − Jp`
/// — the same KKT matrix from the step's working set for an active-set step, else the
/// step's (augmented) QP in clarabel.
#[allow(clippy::too_many_arguments)]
fn second_order_correction(
    prob: &Problem,
    pt: &Point,
    dir: &Direction,
    mem: &mut Memory,
    step: &StepBox,
    data: &QpData,
    c_trial: &[f64],
    opts: &SqpOptions,
    totals: &mut Totals,
) -> Option<QpSol> {
    let mut c_soc = c_trial.to_vec();
    for (k, &(r, cc)) in prob.jpat.iter().enumerate() {
        c_soc[r] -= pt.jac[k] * dir.sol.p[cc];
    }
    if dir.eqp_used {
        let eqp_in = EqpData {
            hpat: &prob.hpat,
            hess: &pt.hess_exact,
            jac: &pt.jac,
            grad_free: &step.grad_free,
            c: &c_soc,
            lb: &step.lb_step,
            ub: &step.ub_step,
            pos: &prob.pos,
            delta: mem.last_delta,
        };
        let mut soc_side = mem.side.clone();
        return match mem.pstruct.active_set_qp(&eqp_in, &mut soc_side) {
            Ok(e) => {
                totals.eqp += e.solves as u64;
                Some(eqp_solution(e, &prob.free, &soc_side, prob.n))
            }
            Err(k) => {
                totals.eqp += k.solves() as u64;
                None
            }
        };
    }
    let pq_soc = dir.exact_used.then(|| {
        mem.pstruct.build(
            &pt.hess_exact,
            &pt.jac,
            &pt.grad,
            &c_soc,
            &pt.z,
            &prob.free,
            &dir.act,
            &prob.pos,
            mem.rho_aug,
            mem.last_delta,
        )
    });
    let d2 = match &pq_soc {
        Some(pq) => QpData {
            c: &c_soc,
            aug: mem.rho_aug,
            pq: Some(pq),
            ..*data
        },
        None => QpData { c: &c_soc, ..*data },
    };
    match solve_qp(&d2, None, opts) {
        QpOutcome::Solved(s2) => {
            totals.qp += s2.iterations as u64;
            Some(s2)
        }
        _ => None,
    }
}
