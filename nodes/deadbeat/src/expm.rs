//! Matrix exponential by scaling and squaring with a diagonal [6/6] Padé
//! approximant, and the zero-order-hold discretisation built on it.
//!
//! Method (Moler & Van Loan, "Nineteen dubious ways…", method 3): choose s ≥ 0
//! with ‖A‖₁ / 2^s ≤ 1/2, form the [6/6] Padé approximant
//! `D(A/2^s)⁻¹ N(A/2^s)` and square it s times. For ‖A‖₁ ≤ 1/2 the [6/6]
//! approximant's relative truncation error is below
//! `2^{3−2q} (q!)² / ((2q)! (2q+1)!) ≈ 3·10⁻¹⁷` (q = 6), i.e. at rounding
//! level; the squarings amplify rounding by at most the condition of the
//! problem.

use nalgebra::DMatrix;

/// Errors of [`expm`] and [`zoh`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExpmError {
    /// The matrix is not square (or B's rows do not match A).
    #[error("shape: {0}")]
    Shape(String),
    /// A NaN or infinite entry.
    #[error("matrix has a non-finite entry")]
    NotFinite,
    /// ‖A‖₁ so large that 2^s would overflow the squaring count (> 2^60).
    #[error("norm {0:e} too large for scaling and squaring")]
    TooLarge(f64),
    /// The Padé denominator is singular (cannot happen for ‖A‖ ≤ 1/2; reported anyway).
    #[error("Padé denominator singular")]
    Singular,
}

/// [6/6] Padé coefficients c_k = (2q−k)! q! / ((2q)! k! (q−k)!), q = 6.
const PADE6: [f64; 7] = [
    1.0,
    0.5,
    5.0 / 44.0,
    1.0 / 66.0,
    1.0 / 792.0,
    1.0 / 15840.0,
    1.0 / 665280.0,
];

/// `e^A` of a square matrix A (any size ≥ 0). Never panics.
pub fn expm(a: &DMatrix<f64>) -> Result<DMatrix<f64>, ExpmError> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(ExpmError::Shape(format!(
            "{}x{} is not square",
            n,
            a.ncols()
        )));
    }
    if a.iter().any(|v| !v.is_finite()) {
        return Err(ExpmError::NotFinite);
    }
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    let norm = (0..n)
        .map(|j| a.column(j).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let s = if norm > 0.5 {
        (norm / 0.5).log2().ceil() as i32
    } else {
        0
    };
    if s > 60 {
        return Err(ExpmError::TooLarge(norm));
    }
    let x = a * 0.5f64.powi(s);
    let id = DMatrix::<f64>::identity(n, n);
    let mut num = &id * PADE6[0];
    let mut den = &id * PADE6[0];
    let mut pow = id.clone();
    for (k, c) in PADE6.iter().enumerate().skip(1) {
        pow = &pow * &x;
        num += &pow * *c;
        if k % 2 == 0 {
            den += &pow * *c;
        } else {
            den -= &pow * *c;
        }
    }
    let mut e = den.lu().solve(&num).ok_or(ExpmError::Singular)?;
    for _ in 0..s {
        e = &e * &e;
    }
    if e.iter().any(|v| !v.is_finite()) {
        return Err(ExpmError::NotFinite);
    }
    Ok(e)
}

/// Zero-order-hold discretisation of `ẋ = A x + B u` at period `t` \[s\]:
/// `(Φ, Γ) = (e^{At}, ∫₀ᵗ e^{Aσ} dσ B)`, from the exponential of the block
/// matrix `[[A, B], [0, 0]]·t` (Van Loan). A n×n, B n×m → Φ n×n, Γ n×m.
pub fn zoh(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    t: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ExpmError> {
    let n = a.nrows();
    let m = b.ncols();
    if a.ncols() != n || b.nrows() != n {
        return Err(ExpmError::Shape(format!(
            "A {}x{}, B {}x{}",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            m
        )));
    }
    if !t.is_finite() {
        return Err(ExpmError::NotFinite);
    }
    let mut big = DMatrix::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    big.view_mut((0, n), (n, m)).copy_from(&(b * t));
    let e = expm(&big)?;
    Ok((
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64) {
        let d = (a - b).abs().max();
        let s = b.abs().max().max(1.0);
        assert!(d <= tol * s, "|diff| {d:e} > {tol:e}·{s}\n{a}\n{b}");
    }

    #[test]
    fn diagonal_rotation_and_nilpotent() {
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![-30.0, 0.0, 2.5, -1e-3]));
        let e = expm(&d).unwrap();
        let want = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
            (-30.0f64).exp(),
            1.0,
            2.5f64.exp(),
            (-1e-3f64).exp(),
        ]));
        // Entry-wise relative: 2^s·ε with s = 7 squarings here.
        for i in 0..4 {
            let rel = (e[(i, i)] - want[(i, i)]).abs() / want[(i, i)];
            assert!(rel < 1e-13, "entry {i}: {rel:e}");
        }
        assert_eq!(e[(0, 1)], 0.0);
        // Rotation: exp([[0, w], [-w, 0]]) = [[cos, sin], [-sin, cos]], w = 40 (11 squarings).
        let w = 40.0f64;
        let r = expm(&DMatrix::from_row_slice(2, 2, &[0.0, w, -w, 0.0])).unwrap();
        let want = DMatrix::from_row_slice(2, 2, &[w.cos(), w.sin(), -w.sin(), w.cos()]);
        close(&r, &want, 1e-13);
        // Nilpotent: exp(N) = I + N + N²/2 exactly.
        let n = DMatrix::from_row_slice(3, 3, &[0.0, 2.0, 3.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0]);
        let want = DMatrix::identity(3, 3) + &n + &n * &n * 0.5;
        close(&expm(&n).unwrap(), &want, 1e-15);
    }

    /// A defective, non-normal matrix against its closed form:
    /// exp([[λ, 1], [0, λ]] t) = e^{λt} [[1, t], [0, 1]].
    #[test]
    fn jordan_block() {
        let (l, t) = (-3.0f64, 2.0f64);
        let j = DMatrix::from_row_slice(2, 2, &[l * t, t, 0.0, l * t]);
        let want = DMatrix::from_row_slice(2, 2, &[1.0, t, 0.0, 1.0]) * (l * t).exp();
        close(&expm(&j).unwrap(), &want, 1e-14);
    }

    /// e^A e^{−A} = I and e^{A}·e^{A} = e^{2A} for a dense matrix with mixed
    /// scales; tolerance 1e-12 (conditioning of the squarings).
    #[test]
    fn group_properties() {
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 80.0, -9.0, 0.2, 0.0, 120.0, -6.0,
                -0.3,
            ],
        ) * 0.05;
        let e = expm(&a).unwrap();
        let ei = expm(&(-&a)).unwrap();
        close(&(&e * &ei), &DMatrix::identity(4, 4), 1e-12);
        close(&(&e * &e), &expm(&(&a * 2.0)).unwrap(), 1e-12);
    }

    /// ZOH of a scalar system: Φ = e^{at}, Γ = (e^{at} − 1)/a · b; and of an
    /// integrator (a = 0): Γ = b t.
    #[test]
    fn zoh_scalar() {
        let (a, b, t) = (-4.0f64, 3.0f64, 0.25f64);
        let (p, g) = zoh(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, b),
            t,
        )
        .unwrap();
        assert!((p[(0, 0)] - (a * t).exp()).abs() < 1e-15);
        assert!((g[(0, 0)] - ((a * t).exp() - 1.0) / a * b).abs() < 1e-15);
        let (_, g) = zoh(&DMatrix::zeros(1, 1), &DMatrix::from_element(1, 1, b), t).unwrap();
        assert!((g[(0, 0)] - b * t).abs() < 1e-15);
    }

    #[test]
    fn bad_input() {
        assert!(matches!(
            expm(&DMatrix::zeros(2, 3)),
            Err(ExpmError::Shape(_))
        ));
        let mut a = DMatrix::zeros(2, 2);
        a[(0, 1)] = f64::NAN;
        assert_eq!(expm(&a), Err(ExpmError::NotFinite));
        assert!(matches!(
            expm(&DMatrix::from_element(1, 1, 1e300)),
            Err(ExpmError::TooLarge(_))
        ));
        assert!(zoh(&DMatrix::zeros(2, 2), &DMatrix::zeros(3, 1), 0.1).is_err());
        assert_eq!(expm(&DMatrix::zeros(0, 0)).unwrap().nrows(), 0);
    }
}
