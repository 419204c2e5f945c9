//! The SQP iteration: the problem's fixed data, the iterate, what carries from one QP to
//! the next, and [`solve`], which runs evaluation, step direction (`direction.rs`),
//! convergence and infeasibility tests, penalty update and line search (`search.rs`).

use super::direction::{direction, Direction};
use super::kkt::PStructure;
use super::qp::{QpData, QpSol};
use super::search::{line_search, Acceptance, Accepted, Filter};
use super::sparse::{inf_norm, l1_norm};
use super::{IterLog, Nlp, SqpOptions, SqpResult, SqpStatus};

/// First proximal floor of δ after a strongly cut step.
const PROX_0: f64 = 1e-3;
/// Largest proximal floor.
const PROX_MAX: f64 = 1.0;
/// ‖c‖∞ below which, after a full step, the QP multipliers are kept for the Hessian
/// (docs/planning.md has the measurement behind the value).
const NEWTON_PRIMAL: f64 = 1e-2;

/// The problem's fixed data: dimensions, bounds, the free variables and the sparsity.
pub(super) struct Problem<'a> {
    pub(super) nlp: &'a dyn Nlp,
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) lo: Vec<f64>,
    pub(super) hi: Vec<f64>,
    /// Variables with lo < hi (the QP's variables) and each variable's position among them.
    pub(super) free: Vec<usize>,
    pub(super) pos: Vec<Option<usize>>,
    pub(super) jpat: Vec<(usize, usize)>,
    pub(super) hpat: Vec<(usize, usize)>,
    /// The Jacobian entries (indices into `jpat`) per row.
    pub(super) jrows: Vec<Vec<usize>>,
}

impl<'a> Problem<'a> {
    fn new(nlp: &'a dyn Nlp) -> Self {
        let n = nlp.n();
        let m = nlp.m();
        let (lo, hi) = nlp.bounds();
        let free: Vec<usize> = (0..n).filter(|&i| lo[i] < hi[i]).collect();
        let mut pos = vec![None; n];
        for (k, &i) in free.iter().enumerate() {
            pos[i] = Some(k);
        }
        let jpat = nlp.jacobian_pattern();
        let hpat = nlp.hessian_pattern();
        let mut jrows: Vec<Vec<usize>> = vec![Vec::new(); m];
        for (k, &(r, _)) in jpat.iter().enumerate() {
            jrows[r].push(k);
        }
        Self {
            nlp,
            n,
            m,
            lo,
            hi,
            free,
            pos,
            jpat,
            hpat,
            jrows,
        }
    }

    /// `v` projected onto the bounds of variable i.
    pub(super) fn project(&self, i: usize, v: f64) -> f64 {
        v.clamp(self.lo[i].min(self.hi[i]), self.hi[i].max(self.lo[i]))
    }

    fn bound_violation(&self, z: &[f64]) -> f64 {
        (0..self.n).fold(0.0f64, |a, i| {
            a.max(self.lo[i] - z[i]).max(z[i] - self.hi[i])
        })
    }
}

/// The iterate: z, λ, c(z), f(z) and the derivatives at (z, λ).
pub(super) struct Point {
    pub(super) z: Vec<f64>,
    pub(super) lambda: Vec<f64>,
    pub(super) c: Vec<f64>,
    pub(super) f: f64,
    pub(super) grad: Vec<f64>,
    /// J and the convexified and exact Hessians, in the problem's pattern order.
    pub(super) jac: Vec<f64>,
    pub(super) hess: Vec<f64>,
    pub(super) hess_exact: Vec<f64>,
}

/// What carries from one iteration's QP to the next.
pub(super) struct Memory {
    pub(super) pstruct: PStructure,
    /// δ of the last successful inertia correction.
    pub(super) last_delta: f64,
    /// ρ of the augmented exact-Hessian QP.
    pub(super) rho_aug: f64,
    /// Proximal floor of δ (a Levenberg–Marquardt-like trust region on the exact-Hessian
    /// step): raised after a step the line search had to cut below 1/16, lowered after a
    /// full step. With R = 0 the input has no curvature of its own and the QP steps run
    /// from bound to bound.
    pub(super) prox: f64,
    /// Working set of the active-set QP solve (per free variable: +1 upper, −1 lower
    /// bound, 0 free), from the last QP solution.
    pub(super) side: Vec<i8>,
    /// Bounds active at the last QP solution, (variable, bound value): the augmented
    /// term's bounds.
    pub(super) active: Vec<(usize, f64)>,
    /// Bound multipliers of the last QP (naming the blocking bound of an infeasible run).
    pub(super) last_mu_lo: Vec<f64>,
    pub(super) last_mu_hi: Vec<f64>,
}

impl Memory {
    /// The working set (unless the active-set method set it) and the active bounds of
    /// the QP solution `sol` at z.
    fn record(&mut self, prob: &Problem, z: &[f64], sol: &QpSol, step: &StepBox, eqp_used: bool) {
        if !eqp_used {
            for (fi, &i) in prob.free.iter().enumerate() {
                let tol = 1e-7 * (1.0 + (z[i] + sol.p[i]).abs());
                self.side[fi] = if sol.mu_hi[i] > 1e-9 && (step.ub_step[fi] - sol.p[i]).abs() <= tol
                {
                    1
                } else if sol.mu_lo[i] > 1e-9 && (sol.p[i] - step.lb_step[fi]).abs() <= tol {
                    -1
                } else {
                    0
                };
            }
        }
        self.last_mu_lo.clone_from(&sol.mu_lo);
        self.last_mu_hi.clone_from(&sol.mu_hi);
        self.active.clear();
        for &i in &prob.free {
            let zn = z[i] + sol.p[i];
            let tol = 1e-7 * (1.0 + zn.abs());
            if sol.mu_hi[i] > 1e-9 && (prob.hi[i] - zn).abs() <= tol {
                self.active.push((i, prob.hi[i]));
            } else if sol.mu_lo[i] > 1e-9 && (zn - prob.lo[i]).abs() <= tol {
                self.active.push((i, prob.lo[i]));
            }
        }
    }
}

/// The step bounds of one iteration in the free variables, and ∇f there.
pub(super) struct StepBox {
    /// Largest |p_i| per variable, all n ([`Nlp::step_limit`]).
    pub(super) limit: Vec<f64>,
    pub(super) grad_free: Vec<f64>,
    pub(super) ub_step: Vec<f64>,
    pub(super) lb_step: Vec<f64>,
}

impl StepBox {
    fn new(prob: &Problem, pt: &Point) -> Self {
        let limit: Vec<f64> = (0..prob.n).map(|i| prob.nlp.step_limit(&pt.z, i)).collect();
        let grad_free = prob.free.iter().map(|&i| pt.grad[i]).collect();
        let ub_step = prob
            .free
            .iter()
            .map(|&i| (prob.hi[i] - pt.z[i]).min(limit[i]))
            .collect();
        let lb_step = prob
            .free
            .iter()
            .map(|&i| -(pt.z[i] - prob.lo[i]).min(limit[i]))
            .collect();
        Self {
            limit,
            grad_free,
            ub_step,
            lb_step,
        }
    }
}

/// Merit and elastic penalties, and the restoration's state.
pub(super) struct Penalty {
    /// ν of the ℓ1 merit function.
    pub(super) nu: f64,
    /// ν of the elastic QP.
    pub(super) elastic_nu: f64,
    /// The last step left the linearised constraints inconsistent: restore again.
    pub(super) elastic_next: bool,
    /// Iterations in a row whose elastic QP at the largest penalty did not reduce ‖c‖.
    infeasible_streak: usize,
}

impl Penalty {
    /// ν ≥ 1.1‖λ‖∞ for descent; allowed to fall by half per iteration so that a
    /// restoration phase (large elastic ν) does not freeze the line search afterwards.
    fn update(&mut self, lam_inf: f64, elastic: bool, opts: &SqpOptions) {
        let nu_req = 1.1 * lam_inf + 1e-3;
        self.nu = if self.nu < nu_req {
            nu_req.max(2.0 * self.nu).min(if elastic {
                self.elastic_nu.max(nu_req)
            } else {
                f64::INFINITY
            })
        } else {
            nu_req
                .max(0.5 * self.nu)
                .max(opts.merit_penalty.min(self.nu))
        };
        if !elastic {
            self.elastic_nu = opts.merit_penalty.max(self.nu);
        }
    }
}

/// Counters of the whole run.
#[derive(Default)]
pub(super) struct Totals {
    /// clarabel interior-point iterations.
    pub(super) qp: u64,
    /// Active-set LDLᵀ solves.
    pub(super) eqp: u64,
}

/// What a run reports besides its point: the counters, the iteration log and the last
/// dual residual.
struct Run {
    totals: Totals,
    history: Vec<IterLog>,
    dual_res: f64,
}

impl Run {
    /// The result with status `status` at `pt` with multipliers `lambda` (the point's if
    /// None) after `it` iterations.
    fn end(
        self,
        prob: &Problem,
        status: SqpStatus,
        pt: Point,
        lambda: Option<Vec<f64>>,
        it: usize,
    ) -> SqpResult {
        SqpResult {
            status,
            objective: pt.f,
            primal_residual: inf_norm(&pt.c),
            dual_residual: self.dual_res,
            bound_violation: prob.bound_violation(&pt.z),
            z: pt.z,
            lambda: lambda.unwrap_or(pt.lambda),
            iterations: it,
            qp_iterations: self.totals.qp,
            active_set_solves: self.totals.eqp,
            history: self.history,
        }
    }
}

/// The start point (z0 projected onto the bounds, λ0 or zeros) and the initial memory
/// and penalties.
fn start(
    prob: &Problem,
    z0: &[f64],
    lambda0: Option<&[f64]>,
    opts: &SqpOptions,
) -> (Point, Memory, Penalty) {
    let (n, m) = (prob.n, prob.m);
    let z: Vec<f64> = (0..n)
        .map(|i| prob.project(i, z0.get(i).copied().unwrap_or(0.0)))
        .collect();
    let mut c = vec![0.0; m];
    prob.nlp.constraints(&z, &mut c);
    let pt = Point {
        lambda: match lambda0 {
            Some(l) if l.len() == m => l.to_vec(),
            _ => vec![0.0; m],
        },
        f: prob.nlp.objective(&z),
        c,
        grad: vec![0.0; n],
        jac: vec![0.0; prob.jpat.len()],
        hess: vec![0.0; prob.hpat.len()],
        hess_exact: vec![0.0; prob.hpat.len()],
        z,
    };
    let mem = Memory {
        pstruct: PStructure::new(prob.free.len(), m, &prob.pos, &prob.hpat, &prob.jpat),
        last_delta: 0.0,
        rho_aug: opts.augmented_rho,
        prox: 0.0,
        side: vec![0i8; prob.free.len()],
        active: Vec::new(),
        last_mu_lo: vec![0.0; n],
        last_mu_hi: vec![0.0; n],
    };
    let pen = Penalty {
        nu: opts.merit_penalty,
        elastic_nu: opts.merit_penalty,
        elastic_next: false,
        infeasible_streak: 0,
    };
    (pt, mem, pen)
}

/// The QP at `pt` with the convexified Hessian, the step box `step` and the bounds
/// `active` of the last QP.
fn qp_data<'a>(
    prob: &'a Problem,
    pt: &'a Point,
    step: &'a StepBox,
    active: &'a [(usize, f64)],
) -> QpData<'a> {
    QpData {
        limit: &step.limit,
        free: &prob.free,
        pos: &prob.pos,
        z: &pt.z,
        lo: &prob.lo,
        hi: &prob.hi,
        grad: &pt.grad,
        c: &pt.c,
        jpat: &prob.jpat,
        jac: &pt.jac,
        hpat: &prob.hpat,
        hess: &pt.hess,
        aug: 0.0,
        active,
        jrows: &prob.jrows,
        pq: None,
    }
}

/// Moves to the accepted point: the proximal floor of δ after an exact-Hessian step
/// (÷10 after a full step, raised after one cut below 1/16 near feasibility), the active
/// bounds kept only where the new point sits on them, and the multipliers moved with the
/// step (λ ← λ + α(λ_QP − λ)) on the exact-Hessian path, taken from the QP otherwise.
fn take_step(pt: &mut Point, mem: &mut Memory, dir: Direction, acc: Accepted, primal: f64) {
    pt.z = acc.z;
    pt.c = acc.c;
    pt.f = acc.f;
    let alpha = acc.alpha;
    if dir.exact_used {
        if alpha >= 1.0 {
            mem.prox = if mem.prox > 1e-8 {
                mem.prox / 10.0
            } else {
                0.0
            };
        } else if alpha <= 1.0 / 16.0 && primal < 1e-3 {
            mem.prox = (10.0 * mem.prox).clamp(PROX_0, PROX_MAX);
        }
    }
    let z = &pt.z;
    mem.active
        .retain(|&(i, b)| (z[i] - b).abs() <= 1e-9 * (1.0 + b.abs()));
    if dir.exact_used {
        for (l, s) in pt.lambda.iter_mut().zip(&dir.sol.lambda) {
            *l += alpha * (s - *l);
        }
    } else {
        pt.lambda = dir.sol.lambda;
    }
}

/// Evaluates the derivatives at `pt` (also the exact Hessian if wanted) and returns
/// whether the exact Hessian is available, or None if a value is not finite. With the
/// exact Hessian, after the first iteration, λ is replaced by the least-squares
/// multipliers `argmin ‖∇f + Jᵀλ‖` (active bounds absorbing their residual): independent
/// of the last QP's regularisation, which otherwise feeds back (large δ → large QP
/// multipliers → larger indefinite Hessian → larger δ). After a full step at a nearly
/// feasible point the QP's multipliers are kept instead: Newton's method on the KKT
/// conditions needs them for its fast local convergence.
fn evaluate(
    prob: &Problem,
    pt: &mut Point,
    mem: &mut Memory,
    it: usize,
    last_full_step: bool,
    opts: &SqpOptions,
) -> Option<bool> {
    let want_exact = opts.augmented_rho > 0.0;
    let have_exact = prob.nlp.derivatives(
        &pt.z,
        &pt.lambda,
        &mut pt.grad,
        &mut pt.jac,
        &mut pt.hess,
        want_exact.then_some(&mut pt.hess_exact[..]),
    ) && want_exact;
    if pt
        .grad
        .iter()
        .chain(&pt.jac)
        .chain(&pt.hess)
        .any(|v| !v.is_finite())
    {
        return None;
    }
    let keep_qp_multipliers = last_full_step && inf_norm(&pt.c) < NEWTON_PRIMAL;
    if have_exact && it > 0 && !keep_qp_multipliers {
        let mut rhs: Vec<f64> = prob.free.iter().map(|&i| -pt.grad[i]).collect();
        rhs.extend(std::iter::repeat_n(0.0, prob.m));
        let ls = mem
            .pstruct
            .least_squares_multipliers(&pt.jac, &mem.active, &prob.pos, &mut rhs);
        if let Some(l) = ls {
            pt.lambda = l;
            prob.nlp.derivatives(
                &pt.z,
                &pt.lambda,
                &mut pt.grad,
                &mut pt.jac,
                &mut pt.hess,
                Some(&mut pt.hess_exact),
            );
        }
    }
    Some(have_exact)
}

/// Relative dual residual at z with the QP multipliers: stationarity
/// `‖∇f + Jᵀλ + μ‖∞` and complementarity `max |μ_i|·dist(z_i, bound)` over
/// max(1, ‖λ‖∞).
fn dual_residual(prob: &Problem, pt: &Point, sol: &QpSol) -> f64 {
    let lam_scale = inf_norm(&sol.lambda).max(1.0);
    let mut stat = pt.grad.clone();
    for (k, &(r, cc)) in prob.jpat.iter().enumerate() {
        stat[cc] += pt.jac[k] * sol.lambda[r];
    }
    let mut dres: f64 = 0.0;
    let mut compl: f64 = 0.0;
    for &i in &prob.free {
        dres = dres.max((stat[i] + sol.mu[i]).abs());
        if prob.hi[i].is_finite() {
            compl = compl.max(sol.mu_hi[i].abs() * (prob.hi[i] - pt.z[i]).abs());
        }
        if prob.lo[i].is_finite() {
            compl = compl.max(sol.mu_lo[i].abs() * (pt.z[i] - prob.lo[i]).abs());
        }
    }
    dres.max(compl) / lam_scale
}

/// Whether this iteration shows local infeasibility: the elastic QP at the largest
/// penalty has not reduced ‖c‖ three times in a row, or gave a zero step at an infeasible
/// point. Then the blocking bound (or the most violated constraint) names it.
fn local_infeasibility(
    prob: &Problem,
    pt: &Point,
    mem: &Memory,
    dir: &Direction,
    pen: &mut Penalty,
    c1: f64,
    opts: &SqpOptions,
) -> Option<String> {
    if dir.elastic && pen.elastic_nu >= opts.max_penalty && dir.sol.lin_infeas > 0.9 * c1 {
        pen.infeasible_streak += 1;
    } else {
        pen.infeasible_streak = 0;
    }
    let primal = inf_norm(&pt.c);
    let stuck = dir.elastic && inf_norm(&dir.sol.p) < 1e-10 && primal > opts.tol_primal;
    if pen.infeasible_streak < 3 && !stuck {
        return None;
    }
    Some(
        blocking_bound(prob.nlp, &prob.free, &mem.last_mu_lo, &mem.last_mu_hi).unwrap_or_else(
            || {
                let (r, _) = pt.c.iter().enumerate().fold((0, 0.0), |a, (i, v)| {
                    if v.abs() > a.1 {
                        (i, v.abs())
                    } else {
                        a
                    }
                });
                prob.nlp.constraint_name(r)
            },
        ),
    )
}

/// Solves the NLP from `z0` (projected onto the bounds) with multipliers `lambda0`
/// (zeros if `None`). Deterministic.
pub fn solve(nlp: &dyn Nlp, z0: &[f64], lambda0: Option<&[f64]>, opts: &SqpOptions) -> SqpResult {
    let prob = Problem::new(nlp);
    let (mut pt, mut mem, mut pen) = start(&prob, z0, lambda0, opts);
    let mut run = Run {
        totals: Totals::default(),
        history: Vec::new(),
        dual_res: f64::INFINITY,
    };
    let mut last_full_step = false;
    let mut filter = Filter::new(l1_norm(&pt.c));
    if !pt.f.is_finite() || pt.c.iter().any(|v| !v.is_finite()) {
        return run.end(&prob, SqpStatus::NonFinite, pt, None, 0);
    }
    for it in 0..opts.max_iter {
        let Some(have_exact) = evaluate(&prob, &mut pt, &mut mem, it, last_full_step, opts) else {
            return run.end(&prob, SqpStatus::NonFinite, pt, None, it);
        };
        let step = StepBox::new(&prob, &pt);
        let active_prev = mem.active.clone();
        let data = qp_data(&prob, &pt, &step, &active_prev);
        let c1 = l1_norm(&pt.c);
        let found = direction(
            &prob, &pt, &mut mem, &step, &data, have_exact, &mut pen, c1, opts,
        );
        let dir = match found {
            Ok(d) => d,
            Err(status) => return run.end(&prob, status, pt, None, it),
        };
        run.totals.qp += dir.qp_it as u64;
        run.totals.eqp += dir.eqp_it as u64;
        mem.record(&prob, &pt.z, &dir.sol, &step, dir.eqp_used);
        run.dual_res = dual_residual(&prob, &pt, &dir.sol);
        let primal = inf_norm(&pt.c);
        let mut log = IterLog {
            objective: pt.f,
            primal,
            dual: run.dual_res,
            step: 0.0,
            step_norm: inf_norm(&dir.sol.p),
            penalty: if dir.elastic { pen.elastic_nu } else { pen.nu },
            qp_iterations: dir.qp_it,
            active_set_solves: dir.eqp_it,
            active_set: dir.eqp_used,
            elastic: dir.elastic,
            exact: dir.exact_used,
            delta: mem.last_delta,
        };
        if primal <= opts.tol_primal && run.dual_res <= opts.tol_dual {
            run.history.push(log);
            let lambda = Some(dir.sol.lambda);
            return run.end(&prob, SqpStatus::Converged, pt, lambda, it);
        }
        if let Some(constraint) = local_infeasibility(&prob, &pt, &mem, &dir, &mut pen, c1, opts) {
            run.history.push(log);
            let status = SqpStatus::Infeasible {
                constraint,
                violation: primal,
            };
            return run.end(&prob, status, pt, Some(dir.sol.lambda), it);
        }
        pen.elastic_next = dir.elastic && dir.sol.lin_infeas > 1e-9 * (1.0 + c1);
        pen.update(inf_norm(&dir.sol.lambda), dir.elastic, opts);
        let gp: f64 = pt.grad.iter().zip(&dir.sol.p).map(|(a, b)| a * b).sum();
        let acc = Acceptance {
            filter: &filter,
            nu: pen.nu,
            gp,
            dphi: gp - pen.nu * (c1 - dir.sol.lin_infeas),
            f0: pt.f,
            theta0: c1,
            opts,
        };
        let totals = &mut run.totals;
        let accepted = line_search(
            &prob, &pt, &dir, &mut mem, &step, &data, &acc, primal, totals,
        );
        let Some(accepted) = accepted else {
            run.history.push(log);
            let status = if primal <= opts.tol_primal && run.dual_res <= opts.tol_dual_acceptable {
                SqpStatus::Acceptable { dual: run.dual_res }
            } else {
                SqpStatus::LineSearchFailed
            };
            return run.end(&prob, status, pt, None, it + 1);
        };
        if accepted.augment {
            filter.augment(c1, pt.f);
        }
        log.step = accepted.alpha;
        last_full_step = accepted.alpha >= 1.0 && !dir.elastic;
        run.history.push(log);
        take_step(&mut pt, &mut mem, dir, accepted, primal);
    }
    run.end(&prob, SqpStatus::IterationLimit, pt, None, opts.max_iter)
}

/// The bound family with the largest total multiplier in the last QP, if any is active.
pub(super) fn blocking_bound(
    nlp: &dyn Nlp,
    free: &[usize],
    mu_lo: &[f64],
    mu_hi: &[f64],
) -> Option<String> {
    let mut totals: Vec<(String, f64, usize)> = Vec::new();
    for &i in free {
        for (upper, v) in [(true, mu_hi[i]), (false, mu_lo[i])] {
            if v.abs() > 1e-9 {
                let name = nlp.bound_name(i, upper);
                match totals.iter_mut().find(|t| t.0 == name) {
                    Some(t) => {
                        t.1 += v.abs();
                        t.2 += 1;
                    }
                    None => totals.push((name, v.abs(), 1)),
                }
            }
        }
    }
    totals
        .into_iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(name, _, count)| format!("{name} (active at {count} points)"))
}
