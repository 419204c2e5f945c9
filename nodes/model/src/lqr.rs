//! Continuous-time infinite-horizon LQR: the algebraic Riccati equation
//! `AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0` and the gain `K = R⁻¹ Bᵀ P`.
//!
//! Method (`care`):
//! 1. Matrix sign function of the Hamiltonian `H = [A, −G; −Q, −Aᵀ]`,
//!    `G = B R⁻¹ Bᵀ`, by the Newton iteration `Z ← (Z/c + c Z⁻¹)/2` with
//!    determinant scaling `c = |det Z|^(1/2n)` (dropped near convergence).
//! 2. The stable invariant subspace is `ker(W + I)`, `W = sign(H)`; it is the
//!    graph `[I; P]` of the stabilising solution, so P solves the
//!    overdetermined system `[W12; W22 + I] P = −[W11 + I; W21]` (least
//!    squares by SVD; rank deficiency means (A, B) is not stabilisable).
//! 3. Symmetrise and polish with up to 3 Newton–Kleinman steps (each a
//!    Lyapunov equation, solved as an n²×n² Kronecker system by LU —
//!    fine for n ≤ ~15), keeping a step only if it lowers the residual.
//! 4. Check that all eigenvalues of `A − BK` have negative real part.

use nalgebra::{Complex, DMatrix};

/// Why the Riccati equation could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LqrError {
    /// Shapes do not fit: A n×n, B n×m, Q n×n, R m×m with n, m ≥ 1.
    #[error("dimension mismatch: {0}")]
    DimensionMismatch(String),
    /// An input contains NaN or infinity.
    #[error("{0} has a non-finite entry")]
    NonFinite(&'static str),
    /// Q or R is not symmetric.
    #[error("{0} is not symmetric")]
    NotSymmetric(&'static str),
    /// R is not symmetric positive definite (Cholesky failed).
    #[error("R is not positive definite")]
    RNotPositiveDefinite,
    /// There is no stabilising solution: (A, B) not stabilisable, or the
    /// Hamiltonian has eigenvalues on (or numerically at) the imaginary axis.
    #[error("no stabilising solution: {0}")]
    NoStabilizingSolution(String),
    /// The iteration did not reach an acceptable residual.
    #[error("no convergence: relative residual {residual:e} after polishing")]
    NoConvergence {
        /// Relative residual reached.
        residual: f64,
    },
}

/// Stabilising solution of the CARE.
#[derive(Debug, Clone, PartialEq)]
pub struct CareSolution {
    /// P (n×n), symmetric positive semi-definite.
    pub p: DMatrix<f64>,
    /// Relative residual, see [`care_residual`].
    pub residual: f64,
    /// Newton iterations of the matrix sign function.
    pub sign_iterations: usize,
    /// Accepted Newton–Kleinman polishing steps.
    pub newton_steps: usize,
}

/// LQR gain and by-products.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrGain {
    /// K = R⁻¹ Bᵀ P (m×n); the control law is u = −K x.
    pub k: DMatrix<f64>,
    /// P (n×n), the stabilising CARE solution.
    pub p: DMatrix<f64>,
    /// Eigenvalues of A − B K [1/s] (all with negative real part).
    pub closed_loop_eigenvalues: Vec<Complex<f64>>,
    /// Relative CARE residual, see [`care_residual`].
    pub residual: f64,
}

/// Relative residual `‖AᵀP + PA − P B R⁻¹ Bᵀ P + Q‖_F / ‖Q‖_F` (divided by
/// `max(‖P B R⁻¹ Bᵀ P‖_F, 1e-300)` instead when Q = 0). NaN if R is singular
/// or shapes do not fit.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    if check_dims(a, b, q, r).is_err() || p.shape() != a.shape() {
        return f64::NAN;
    }
    match r.clone().cholesky() {
        Some(chol) => residual_g(a, &(b * chol.solve(&b.transpose())), q, p),
        None => f64::NAN,
    }
}

fn residual_g(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>, p: &DMatrix<f64>) -> f64 {
    let pgp = p * g * p;
    let res = a.transpose() * p + p * a - &pgp + q;
    let qn = q.norm();
    let denom = if qn > 0.0 { qn } else { pgp.norm().max(1e-300) };
    res.norm() / denom
}

fn check_dims(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(usize, usize), LqrError> {
    let n = a.nrows();
    let m = b.ncols();
    let dims = |s: String| Err(LqrError::DimensionMismatch(s));
    if n == 0 || a.ncols() != n {
        return dims(format!("A is {}x{}, must be square, n >= 1", n, a.ncols()));
    }
    if b.nrows() != n || m == 0 {
        return dims(format!("B is {}x{}, must be {n}xm, m >= 1", b.nrows(), m));
    }
    if q.shape() != (n, n) {
        return dims(format!("Q is {}x{}, must be {n}x{n}", q.nrows(), q.ncols()));
    }
    if r.shape() != (m, m) {
        return dims(format!("R is {}x{}, must be {m}x{m}", r.nrows(), r.ncols()));
    }
    Ok((n, m))
}

fn check_symmetric(x: &DMatrix<f64>, name: &'static str) -> Result<(), LqrError> {
    let scale = x.amax().max(f64::MIN_POSITIVE);
    if (x - x.transpose()).amax() > 1e-12 * scale {
        Err(LqrError::NotSymmetric(name))
    } else {
        Ok(())
    }
}

/// Solves `Aclᵀ X + X Acl + C = 0` by the Kronecker form `(I⊗Aclᵀ + Aclᵀ⊗I) vec X = −vec C`.
fn lyapunov(acl: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = acl.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let at = acl.transpose();
    let l = eye.kronecker(&at) + at.kronecker(&eye);
    let rhs = DMatrix::from_column_slice(n * n, 1, (-c).as_slice());
    let sol = l.lu().solve(&rhs)?;
    let x = DMatrix::from_column_slice(n, n, sol.as_slice());
    let x = (&x + x.transpose()) * 0.5;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

fn eigenvalues(m: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    let schur = nalgebra::Schur::try_new(m.clone(), f64::EPSILON, 10_000)?;
    Some(schur.complex_eigenvalues().iter().copied().collect())
}

/// Stabilising solution P of `AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0` (see the module
/// docs for the method). A n×n, B n×m, Q n×n symmetric (positive
/// semi-definite), R m×m symmetric positive definite. Never panics.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<CareSolution, LqrError> {
    let (n, _m) = check_dims(a, b, q, r)?;
    for (x, name) in [(a, "A"), (b, "B"), (q, "Q"), (r, "R")] {
        if x.iter().any(|v| !v.is_finite()) {
            return Err(LqrError::NonFinite(name));
        }
    }
    check_symmetric(q, "Q")?;
    check_symmetric(r, "R")?;
    let q = (q + q.transpose()) * 0.5;
    let r = (r + r.transpose()) * 0.5;
    let r_chol = r.clone().cholesky().ok_or(LqrError::RNotPositiveDefinite)?;
    let g = b * r_chol.solve(&b.transpose());
    let g = (&g + g.transpose()) * 0.5;

    // 1. Hamiltonian and its matrix sign function.
    let mut z = DMatrix::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-&g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-&q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let axis = || {
        LqrError::NoStabilizingSolution(
            "the Hamiltonian has eigenvalues on or near the imaginary axis".into(),
        )
    };
    let mut scaling = true;
    let mut converged = false;
    let mut prev_diff = f64::INFINITY;
    let mut sign_iterations = 0;
    for _ in 0..100 {
        sign_iterations += 1;
        let lu = z.clone().lu();
        let c = if scaling {
            let u = lu.u();
            let logdet: f64 = (0..2 * n).map(|i| u[(i, i)].abs().ln()).sum();
            (logdet / (2 * n) as f64).exp()
        } else {
            1.0
        };
        let zinv = lu.try_inverse().ok_or_else(axis)?;
        if !(c.is_finite() && c > 0.0) {
            return Err(axis());
        }
        let z_new = (&z / c + zinv * c) * 0.5;
        if z_new.iter().any(|v| !v.is_finite()) {
            return Err(axis());
        }
        let diff = (&z_new - &z).lp_norm(1) / z_new.lp_norm(1);
        z = z_new;
        if diff < 1e-2 {
            scaling = false;
        }
        // Quadratic convergence: stop at the rounding floor, or when the
        // iteration stops improving once it is already small.
        if diff < 1e-13 || (diff < 1e-8 && diff >= prev_diff) {
            converged = true;
            break;
        }
        prev_diff = diff;
    }
    if !converged {
        return Err(axis());
    }

    // 2. P from the stable invariant subspace ker(W + I).
    let mut lhs = DMatrix::zeros(2 * n, n);
    let mut rhs = DMatrix::zeros(2 * n, n);
    let eye = DMatrix::<f64>::identity(n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(z.view((n, n), (n, n)) + &eye));
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(z.view((0, 0), (n, n)) + &eye)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n))));
    let not_stabilisable = || {
        LqrError::NoStabilizingSolution(
            "the stable invariant subspace is not a graph [I; P]: (A, B) is not stabilisable"
                .into(),
        )
    };
    let svd = nalgebra::SVD::try_new(lhs, true, true, f64::EPSILON, 10_000)
        .ok_or_else(not_stabilisable)?;
    let sv = &svd.singular_values;
    let (smax, smin) = (sv.max(), sv.min());
    if smin.is_nan() || smin <= 1e-12 * smax {
        return Err(not_stabilisable());
    }
    let p = svd.solve(&rhs, 0.0).map_err(|_| not_stabilisable())?;
    let mut p = (&p + p.transpose()) * 0.5;
    if p.iter().any(|v| !v.is_finite()) {
        return Err(not_stabilisable());
    }

    // 3. Newton–Kleinman polishing.
    let mut residual = residual_g(a, &g, &q, &p);
    let mut newton_steps = 0;
    for _ in 0..3 {
        if residual < 1e-15 {
            break;
        }
        let k = r_chol.solve(&(b.transpose() * &p));
        let acl = a - b * &k;
        let c = &q + k.transpose() * &r * &k;
        let Some(p_new) = lyapunov(&acl, &c) else {
            break;
        };
        let res_new = residual_g(a, &g, &q, &p_new);
        if res_new < residual {
            p = p_new;
            residual = res_new;
            newton_steps += 1;
        } else {
            break;
        }
    }

    // 4. Stability of the closed loop.
    let k = r_chol.solve(&(b.transpose() * &p));
    let acl = a - b * &k;
    let eig = eigenvalues(&acl).ok_or_else(not_stabilisable)?;
    if let Some(bad) = eig.iter().find(|e| e.re.is_nan() || e.re >= 0.0) {
        return Err(LqrError::NoStabilizingSolution(format!(
            "closed-loop eigenvalue {} has non-negative real part: (A, B) is not stabilisable",
            bad
        )));
    }
    if residual.is_nan() || residual > 1e-6 {
        return Err(LqrError::NoConvergence { residual });
    }
    Ok(CareSolution {
        p,
        residual,
        sign_iterations,
        newton_steps,
    })
}

/// LQR for `ẋ = A x + B u`, cost `∫ xᵀQx + uᵀRu dt`: solves [`care`] and
/// returns K = R⁻¹ Bᵀ P (m×n), P, the closed-loop eigenvalues of A − BK and
/// the relative residual.
pub fn lqr(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<LqrGain, LqrError> {
    let sol = care(a, b, q, r)?;
    let r_chol = ((r + r.transpose()) * 0.5)
        .cholesky()
        .ok_or(LqrError::RNotPositiveDefinite)?;
    let k = r_chol.solve(&(b.transpose() * &sol.p));
    let closed_loop_eigenvalues = eigenvalues(&(a - b * &k)).ok_or_else(|| {
        LqrError::NoStabilizingSolution("closed-loop eigenvalues did not converge".into())
    })?;
    Ok(LqrGain {
        k,
        p: sol.p,
        closed_loop_eigenvalues,
        residual: sol.residual,
    })
}
