//! The step direction of one SQP iteration: the exact-Hessian QP (inertia correction,
//! then the active-set method, then the augmented QP in clarabel), else the QP with the
//! problem's convexified Hessian, and the elastic QP (feasibility restoration) when the
//! linearised constraints are inconsistent.

use clarabel::algebra::CscMatrix;

use super::active_set::{eqp_solution, EqpData, EqpFail};
use super::driver::{blocking_bound, Memory, Penalty, Point, Problem, StepBox};
use super::qp::{solve_qp, QpData, QpOutcome, QpSol};
use super::sparse::inf_norm;
use super::{SqpOptions, SqpStatus};

/// First δ of the inertia correction.
pub(super) const DELTA_0: f64 = 1e-4;
/// Smallest remembered δ.
const DELTA_MIN: f64 = 1e-20;
/// Largest δ before the exact Hessian is given up for the iteration.
const DELTA_MAX: f64 = 1e10;
/// Largest number of δ trials of the inertia correction.
const DELTA_TRIALS: usize = 40;
/// Largest growth of the augmented-Lagrangian ρ over [`SqpOptions::augmented_rho`].
const RHO_GROWTH: f64 = 1e2;
/// ρ/δ trials of the augmented objective.
const RHO_TRIALS: usize = 12;
/// Retries of the active-set solve with 10δ after a working set with the wrong inertia.
const EQP_INERTIA_RETRIES: usize = 2;
/// Passes of the augmented exact-Hessian QP, each without the bounds the last one left.
const EXACT_PASSES: usize = 3;

/// The QP step of one iteration and how it was found.
pub(super) struct Direction {
    pub(super) sol: QpSol,
    /// The elastic (restoration) QP gave the step.
    pub(super) elastic: bool,
    /// The step is an exact-Hessian step (active-set or augmented QP).
    pub(super) exact_used: bool,
    /// The step came from the active-set method.
    pub(super) eqp_used: bool,
    /// The bounds of the augmented term of the exact-Hessian QP that gave the step.
    pub(super) act: Vec<(usize, f64)>,
    /// clarabel interior-point iterations and active-set LDLᵀ solves spent.
    pub(super) qp_it: u32,
    pub(super) eqp_it: u32,
}

/// What the exact-Hessian attempt produced.
struct ExactTry {
    sol: Option<QpSol>,
    /// The augmented QP is infeasible: restoration follows (on the same objective).
    elastic: bool,
    eqp_used: bool,
    pq_exact: Option<(CscMatrix<f64>, Vec<f64>)>,
    act: Vec<(usize, f64)>,
}

/// The step at `pt`. With the exact Hessian the regular QP is tried first every iteration
/// (restoration only when needed); otherwise restoration continues while `pen` says the
/// last step's linearised constraints were inconsistent. Err is the status the run ends
/// with (restoration failed or proved the problem locally infeasible).
#[allow(clippy::too_many_arguments)]
pub(super) fn direction(
    prob: &Problem,
    pt: &Point,
    mem: &mut Memory,
    step: &StepBox,
    data: &QpData,
    have_exact: bool,
    pen: &mut Penalty,
    c1: f64,
    opts: &SqpOptions,
) -> Result<Direction, SqpStatus> {
    let (mut qp_it, mut eqp_it) = (0u32, 0u32);
    let mut elastic = pen.elastic_next && !have_exact;
    let mut exact = ExactTry {
        sol: None,
        elastic: false,
        eqp_used: false,
        pq_exact: None,
        act: data.active.to_vec(),
    };
    if have_exact && !elastic {
        exact = exact_direction(prob, pt, mem, step, data, opts, (&mut qp_it, &mut eqp_it));
        elastic = exact.elastic;
    }
    let exact_used = exact.sol.is_some();
    let mut sol = exact.sol;
    if !elastic && sol.is_none() {
        match solve_qp(data, None, opts) {
            QpOutcome::Solved(s) => {
                qp_it += s.iterations;
                sol = Some(s);
            }
            QpOutcome::Infeasible(k) => {
                qp_it += k;
                elastic = true;
            }
            // clarabel may stall instead of certifying infeasibility: restore
            QpOutcome::Failed(_) => elastic = true,
        }
    }
    if elastic {
        let de = match &exact.pq_exact {
            Some(pq) => QpData {
                aug: mem.rho_aug,
                pq: Some(pq),
                ..*data
            },
            None => *data,
        };
        sol = Some(restoration(prob, pt, mem, &de, pen, c1, opts, &mut qp_it)?);
    }
    let Some(sol) = sol else {
        return Err(SqpStatus::QpFailed("no QP solution".into()));
    };
    Ok(Direction {
        sol,
        elastic,
        exact_used,
        eqp_used: exact.eqp_used,
        act: exact.act,
        qp_it,
        eqp_it,
    })
}

/// The exact-Hessian step: δ by the inertia correction, then the active-set method from
/// the last working set (one LDLᵀ per pass instead of clarabel's 15–40 interior-point
/// iterations), else the augmented QP `P = H + δI + ρ(JᵀJ + Σ_active)` in clarabel. The
/// ρ term of a bound active at the last QP biases the solution once the QP leaves that
/// bound (½ρ(p_i − d_i)² is not zero off it, and the step need not descend on the merit),
/// so such bounds are dropped and the QP solved again.
fn exact_direction(
    prob: &Problem,
    pt: &Point,
    mem: &mut Memory,
    step: &StepBox,
    data: &QpData,
    opts: &SqpOptions,
    (qp_it, eqp_it): (&mut u32, &mut u32),
) -> ExactTry {
    let mut out = ExactTry {
        sol: None,
        elastic: false,
        eqp_used: false,
        pq_exact: None,
        act: data.active.to_vec(),
    };
    for pass in 1..=EXACT_PASSES {
        let Some(delta) = inertia_delta(prob, pt, mem, &out.act) else {
            break;
        };
        if pass == 1 {
            if let Some(s) = active_set_direction(prob, pt, mem, step, delta, eqp_it) {
                out.sol = Some(s);
                out.eqp_used = true;
                break;
            }
        }
        out.pq_exact = augmented_objective(prob, pt, mem, &out.act, delta, opts);
        let Some(pq) = &out.pq_exact else {
            break;
        };
        let de = QpData {
            aug: mem.rho_aug,
            pq: Some(pq),
            ..*data
        };
        match solve_qp(&de, None, opts) {
            QpOutcome::Solved(s) => {
                *qp_it += s.iterations;
                let before = out.act.len();
                out.act
                    .retain(|&(i, b)| (pt.z[i] + s.p[i] - b).abs() <= 1e-7 * (1.0 + b.abs()));
                if out.act.len() == before {
                    out.sol = Some(s);
                    break;
                }
                out.pq_exact = None;
            }
            QpOutcome::Infeasible(k) => {
                *qp_it += k;
                out.elastic = true;
                break;
            }
            QpOutcome::Failed(_) => break,
        }
    }
    out
}

/// Inertia correction (IPOPT-style): the smallest δ of the schedule 0 (or the proximal
/// floor), then 1e-4·100^k (or the last δ/3·8^k), for which the reduced Hessian of
/// `H + δI` on the null space of J and the bounds `act` is positive definite; δ is
/// remembered. None if no δ up to [`DELTA_MAX`] works.
fn inertia_delta(
    prob: &Problem,
    pt: &Point,
    mem: &mut Memory,
    act: &[(usize, f64)],
) -> Option<f64> {
    let mut delta = mem.prox;
    let mut trials = 0;
    loop {
        if mem
            .pstruct
            .reduced_positive_definite(&pt.hess_exact, &pt.jac, act, &prob.pos, delta)
        {
            mem.last_delta = delta;
            return Some(delta);
        }
        trials += 1;
        delta = if delta == 0.0 {
            if mem.last_delta == 0.0 {
                DELTA_0
            } else {
                (mem.last_delta / 3.0).max(DELTA_MIN)
            }
        } else if mem.last_delta == 0.0 {
            100.0 * delta
        } else {
            8.0 * delta
        };
        if delta > DELTA_MAX || trials > DELTA_TRIALS {
            return None;
        }
    }
}

/// The QP by the active-set method from the last working set with `H + δI`. A working set
/// whose reduced Hessian is indefinite (it fixes fewer variables than the bounds δ was
/// chosen for) is retried with 10δ, as IPOPT's inertia correction would. None if it does
/// not settle or a working set is inconsistent (the QP may then be infeasible and need
/// the elastic QP): clarabel takes over.
fn active_set_direction(
    prob: &Problem,
    pt: &Point,
    mem: &mut Memory,
    step: &StepBox,
    delta: f64,
    eqp_it: &mut u32,
) -> Option<QpSol> {
    let mut eqp_delta = delta;
    for attempt in 0..=EQP_INERTIA_RETRIES {
        let eqp_in = EqpData {
            hpat: &prob.hpat,
            hess: &pt.hess_exact,
            jac: &pt.jac,
            grad_free: &step.grad_free,
            c: &pt.c,
            lb: &step.lb_step,
            ub: &step.ub_step,
            pos: &prob.pos,
            delta: eqp_delta,
        };
        let mut trial_side = mem.side.clone();
        match mem.pstruct.active_set_qp(&eqp_in, &mut trial_side) {
            Ok(e) => {
                *eqp_it += e.solves as u32;
                mem.side = trial_side;
                if attempt > 0 {
                    mem.last_delta = eqp_delta;
                }
                return Some(eqp_solution(e, &prob.free, &mem.side, prob.n));
            }
            Err(EqpFail::Inertia(k)) => {
                *eqp_it += k as u32;
                eqp_delta = (10.0 * eqp_delta).max(DELTA_0);
            }
            Err(EqpFail::Other(k)) => {
                *eqp_it += k as u32;
                return None;
            }
        }
    }
    None
}

/// P and q of the augmented exact-Hessian QP: ρ is raised until P is positive definite
/// (Finsler), from a tenth of the last ρ (lowered again when not needed); past
/// ρ₀·[`RHO_GROWTH`], which keeps the QP well conditioned, δ grows instead. None if no
/// (ρ, δ) makes P positive definite.
fn augmented_objective(
    prob: &Problem,
    pt: &Point,
    mem: &mut Memory,
    act: &[(usize, f64)],
    delta: f64,
    opts: &SqpOptions,
) -> Option<(CscMatrix<f64>, Vec<f64>)> {
    let mut delta = delta;
    mem.rho_aug = (mem.rho_aug / 10.0).max(opts.augmented_rho);
    for _ in 0..RHO_TRIALS {
        let (pm, q) = mem.pstruct.build(
            &pt.hess_exact,
            &pt.jac,
            &pt.grad,
            &pt.c,
            &pt.z,
            &prob.free,
            act,
            &prob.pos,
            mem.rho_aug,
            delta,
        );
        if mem.pstruct.positive_definite(&pm) {
            mem.last_delta = delta;
            return Some((pm, q));
        }
        if mem.rho_aug < RHO_GROWTH * opts.augmented_rho {
            mem.rho_aug *= 10.0;
        } else {
            delta = (8.0 * delta).max(DELTA_0);
            if delta > DELTA_MAX {
                return None;
            }
        }
    }
    None
}

/// Feasibility restoration: the elastic QP of `de`, its penalty ν raised (steering) while
/// the linearised infeasibility is not halved. A penalty that stops solving keeps the
/// last solution; at the largest penalty with ‖c‖ above tolerance the problem is locally
/// infeasible, named by its blocking bound.
#[allow(clippy::too_many_arguments)]
fn restoration(
    prob: &Problem,
    pt: &Point,
    mem: &Memory,
    de: &QpData,
    pen: &mut Penalty,
    c1: f64,
    opts: &SqpOptions,
    qp_it: &mut u32,
) -> Result<QpSol, SqpStatus> {
    pen.elastic_nu = pen.elastic_nu.max(pen.nu);
    let mut sol = None;
    loop {
        match solve_qp(de, Some(pen.elastic_nu), opts) {
            QpOutcome::Solved(s) => {
                *qp_it += s.iterations;
                let poor = s.lin_infeas > 0.5 * c1 + 1e-12;
                if poor && pen.elastic_nu < opts.max_penalty {
                    pen.elastic_nu = (pen.elastic_nu * 10.0).min(opts.max_penalty);
                    sol = Some(s);
                    continue;
                }
                return Ok(s);
            }
            QpOutcome::Infeasible(_) => {
                return Err(SqpStatus::QpFailed("elastic QP reported infeasible".into()))
            }
            QpOutcome::Failed(r) => {
                if pen.elastic_nu > opts.merit_penalty {
                    if let Some(s) = sol {
                        return Ok(s);
                    }
                }
                if pen.elastic_nu >= opts.max_penalty && inf_norm(&pt.c) > opts.tol_primal {
                    // clarabel stalls at the infeasible stationary point (p = 0)
                    let constraint =
                        blocking_bound(prob.nlp, &prob.free, &mem.last_mu_lo, &mem.last_mu_hi)
                            .unwrap_or_else(|| "dynamics defects".into());
                    return Err(SqpStatus::Infeasible {
                        constraint,
                        violation: inf_norm(&pt.c),
                    });
                }
                return Err(SqpStatus::QpFailed(r));
            }
        }
    }
}
