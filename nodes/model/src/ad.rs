//! Forward-mode automatic differentiation for the chain dynamics.
//!
//! [`Scalar`] is the arithmetic the dynamics ([`crate::CartPendulum::accelerations_generic`])
//! are written in; it is implemented for `f64` (the real-time path, unchanged code), for
//! [`Dual`], a first-order forward-mode dual number carrying the value and the gradient with
//! respect to `D` seed variables (D operations per arithmetic operation: what Jacobians
//! need), and for [`Dual2`], which also carries the (symmetric) Hessian (D² per operation).
//! One evaluation of the dynamics in `Dual<D>` gives the exact value and Jacobian of θ̈, in
//! `Dual2<D>` also the Hessians — no finite differences, no second copy of the equations.
//!
//! [`Dual`]'s value and gradient rules are the first-order part of [`Dual2`]'s, operation for
//! operation (division too: `a / b = a · (1/b)`), so both give the same value and gradient to
//! the last bit.
//!
//! Propagation rules (a, b duals; f a scalar function):
//! `(ab)' = a'b + ab'`, `(ab)'' = a''b + a'b'ᵀ + b'a'ᵀ + ab''`,
//! `f(a)' = f'(a) a'`, `f(a)'' = f'(a) a'' + f''(a) a'a'ᵀ`.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// Arithmetic needed by the generic dynamics: a field with `sin`, `cos`, `sqrt`, mixed
/// operations with `f64` constants and access to the real value (used for the
/// positive-definiteness test of the Cholesky factorisation).
pub trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + Mul<f64, Output = Self>
    + Add<f64, Output = Self>
{
    /// The constant `v` (zero derivatives).
    fn cst(v: f64) -> Self;
    /// The real value.
    fn value(&self) -> f64;
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
    /// Square root (of a positive value).
    fn sqrt(self) -> Self;
}

impl Scalar for f64 {
    #[inline]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline]
    fn value(&self) -> f64 {
        *self
    }
    #[inline]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
}

/// First-order dual number in `D` seed variables: value `v` and gradient `g` (length D).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<const D: usize> {
    /// Value.
    pub v: f64,
    /// Gradient with respect to the seeds.
    pub g: [f64; D],
}

impl<const D: usize> Dual<D> {
    /// The seed variable number `i` (0-based, `i < D`) with value `v`: gradient e_i.
    /// An out-of-range `i` gives a constant.
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = Self::cst(v);
        if i < D {
            d.g[i] = 1.0;
        }
        d
    }

    /// `f(self)` from f = f(v) and f' at v.
    #[inline]
    fn chain(self, f: f64, f1: f64) -> Self {
        let mut out = Self::cst(f);
        for i in 0..D {
            out.g[i] = f1 * self.g[i];
        }
        out
    }
}

impl<const D: usize> Scalar for Dual<D> {
    #[inline]
    fn cst(v: f64) -> Self {
        Self { v, g: [0.0; D] }
    }
    #[inline]
    fn value(&self) -> f64 {
        self.v
    }
    #[inline]
    fn sin(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(s, c)
    }
    #[inline]
    fn cos(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(c, -s)
    }
    #[inline]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, 0.5 / r)
    }
}

impl<const D: usize> Add for Dual<D> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self += o;
        self
    }
}

impl<const D: usize> AddAssign for Dual<D> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.v += o.v;
        for i in 0..D {
            self.g[i] += o.g[i];
        }
    }
}

impl<const D: usize> Sub for Dual<D> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self -= o;
        self
    }
}

impl<const D: usize> SubAssign for Dual<D> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        self.v -= o.v;
        for i in 0..D {
            self.g[i] -= o.g[i];
        }
    }
}

impl<const D: usize> Neg for Dual<D> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self * -1.0
    }
}

impl<const D: usize> Mul for Dual<D> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let mut out = Self::cst(self.v * o.v);
        for i in 0..D {
            out.g[i] = self.g[i] * o.v + self.v * o.g[i];
        }
        out
    }
}

impl<const D: usize> Div for Dual<D> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let r = 1.0 / o.v;
        self * o.chain(r, -r * r)
    }
}

impl<const D: usize> Mul<f64> for Dual<D> {
    type Output = Self;
    #[inline]
    fn mul(mut self, c: f64) -> Self {
        self.v *= c;
        for i in 0..D {
            self.g[i] *= c;
        }
        self
    }
}

impl<const D: usize> Add<f64> for Dual<D> {
    type Output = Self;
    #[inline]
    fn add(mut self, c: f64) -> Self {
        self.v += c;
        self
    }
}

/// Second-order dual number in `D` seed variables: value `v`, gradient `g` (length D) and
/// Hessian `h` (D×D, symmetric, stored in full, row-major `h[i][j] = ∂²/∂w_i∂w_j`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual2<const D: usize> {
    /// Value.
    pub v: f64,
    /// Gradient with respect to the seeds.
    pub g: [f64; D],
    /// Hessian with respect to the seeds.
    pub h: [[f64; D]; D],
}

impl<const D: usize> Dual2<D> {
    /// The seed variable number `i` (0-based, `i < D`) with value `v`: gradient e_i, Hessian 0.
    /// An out-of-range `i` gives a constant.
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = Self::cst(v);
        if i < D {
            d.g[i] = 1.0;
        }
        d
    }

    /// `f(self)` from f = f(v), f' and f'' at v.
    #[inline]
    fn chain(self, f: f64, f1: f64, f2: f64) -> Self {
        let mut out = Self::cst(f);
        for i in 0..D {
            out.g[i] = f1 * self.g[i];
            for j in 0..D {
                out.h[i][j] = f1 * self.h[i][j] + f2 * self.g[i] * self.g[j];
            }
        }
        out
    }
}

impl<const D: usize> Scalar for Dual2<D> {
    #[inline]
    fn cst(v: f64) -> Self {
        Self {
            v,
            g: [0.0; D],
            h: [[0.0; D]; D],
        }
    }
    #[inline]
    fn value(&self) -> f64 {
        self.v
    }
    #[inline]
    fn sin(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(s, c, -s)
    }
    #[inline]
    fn cos(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(c, -s, -c)
    }
    #[inline]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, 0.5 / r, -0.25 / (r * self.v))
    }
}

impl<const D: usize> Add for Dual2<D> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self += o;
        self
    }
}

impl<const D: usize> AddAssign for Dual2<D> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.v += o.v;
        for i in 0..D {
            self.g[i] += o.g[i];
            for j in 0..D {
                self.h[i][j] += o.h[i][j];
            }
        }
    }
}

impl<const D: usize> Sub for Dual2<D> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self -= o;
        self
    }
}

impl<const D: usize> SubAssign for Dual2<D> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        self.v -= o.v;
        for i in 0..D {
            self.g[i] -= o.g[i];
            for j in 0..D {
                self.h[i][j] -= o.h[i][j];
            }
        }
    }
}

impl<const D: usize> Neg for Dual2<D> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self * -1.0
    }
}

impl<const D: usize> Mul for Dual2<D> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let mut out = Self::cst(self.v * o.v);
        for i in 0..D {
            out.g[i] = self.g[i] * o.v + self.v * o.g[i];
            for j in 0..D {
                out.h[i][j] = self.h[i][j] * o.v
                    + self.v * o.h[i][j]
                    + self.g[i] * o.g[j]
                    + o.g[i] * self.g[j];
            }
        }
        out
    }
}

impl<const D: usize> Div for Dual2<D> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let r = 1.0 / o.v;
        self * o.chain(r, -r * r, 2.0 * r * r * r)
    }
}

impl<const D: usize> Mul<f64> for Dual2<D> {
    type Output = Self;
    #[inline]
    fn mul(mut self, c: f64) -> Self {
        self.v *= c;
        for i in 0..D {
            self.g[i] *= c;
            for j in 0..D {
                self.h[i][j] *= c;
            }
        }
        self
    }
}

impl<const D: usize> Add<f64> for Dual2<D> {
    type Output = Self;
    #[inline]
    fn add(mut self, c: f64) -> Self {
        self.v += c;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f(x, y) = sin(x y) / sqrt(1 + x²) + cos(y): derivatives by hand vs the dual numbers.
    #[test]
    fn known_derivatives() {
        let (x0, y0) = (0.7, -1.3);
        let x = Dual2::<2>::var(x0, 0);
        let y = Dual2::<2>::var(y0, 1);
        let f = (x * y).sin() / (x * x + 1.0).sqrt() + y.cos();
        // By central differences of the analytic value (independent path), h = 1e-4.
        let fv = |a: f64, b: f64| (a * b).sin() / (1.0 + a * a).sqrt() + b.cos();
        let h = 1e-4;
        let fx = (fv(x0 + h, y0) - fv(x0 - h, y0)) / (2.0 * h);
        let fy = (fv(x0, y0 + h) - fv(x0, y0 - h)) / (2.0 * h);
        let fxx = (fv(x0 + h, y0) - 2.0 * fv(x0, y0) + fv(x0 - h, y0)) / (h * h);
        let fyy = (fv(x0, y0 + h) - 2.0 * fv(x0, y0) + fv(x0, y0 - h)) / (h * h);
        let fxy = (fv(x0 + h, y0 + h) - fv(x0 + h, y0 - h) - fv(x0 - h, y0 + h)
            + fv(x0 - h, y0 - h))
            / (4.0 * h * h);
        assert!((f.v - fv(x0, y0)).abs() < 1e-15);
        assert!((f.g[0] - fx).abs() < 1e-7, "{} {}", f.g[0], fx);
        assert!((f.g[1] - fy).abs() < 1e-7);
        assert!((f.h[0][0] - fxx).abs() < 1e-5, "{} {}", f.h[0][0], fxx);
        assert!((f.h[1][1] - fyy).abs() < 1e-5);
        assert!((f.h[0][1] - fxy).abs() < 1e-5);
        assert_eq!(f.h[0][1], f.h[1][0]);
    }

    /// The first-order dual gives the same value and gradient as the second-order one, to
    /// the bit, on an expression with every operation.
    #[test]
    fn first_order_is_the_first_order_part_of_dual2() {
        fn f<S: Scalar>(x: S, y: S) -> S {
            let mut a = (x * y).sin() / (x * x + 1.0).sqrt() + y.cos() * 3.0;
            a -= -(x - y) / (y * y + 2.0);
            a += x;
            a
        }
        for (x0, y0) in [(0.7, -1.3), (-2.1, 0.4), (1e-3, 5.0)] {
            let a = f(Dual::<2>::var(x0, 0), Dual::<2>::var(y0, 1));
            let b = f(Dual2::<2>::var(x0, 0), Dual2::<2>::var(y0, 1));
            assert_eq!(a.v.to_bits(), b.v.to_bits());
            assert_eq!(a.g[0].to_bits(), b.g[0].to_bits());
            assert_eq!(a.g[1].to_bits(), b.g[1].to_bits());
            // Against f64 only to rounding: a dual divides as a · (1/b).
            assert!((a.v - f(x0, y0)).abs() <= 1e-15 * (1.0 + a.v.abs()));
        }
        assert_eq!(Dual::<2>::var(1.0, 5).g, [0.0; 2]);
    }
}
