//! First-order forward-mode dual numbers: the value and the gradient with respect to `D` seed
//! variables. The fit needs only first derivatives (Gauss–Newton / Levenberg–Marquardt), so this
//! is the cheap sibling of [`pendulum_model::Dual2`] (which also carries the Hessian, D² work
//! per operation). Implements [`pendulum_model::Scalar`], so the same generic dynamics run in
//! `f64` and in `Dual<D>`.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

use pendulum_model::Scalar;

/// Value `v` and gradient `g` (length D) with respect to the seed variables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<const D: usize> {
    /// Value.
    pub v: f64,
    /// ∂v/∂w_i for the D seeds w.
    pub g: [f64; D],
}

impl<const D: usize> Dual<D> {
    /// Seed variable `i` (`i < D`) with value `v`; an out-of-range `i` gives a constant.
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = Self::cst(v);
        if i < D {
            d.g[i] = 1.0;
        }
        d
    }

    /// `exp(self)`.
    pub fn exp(self) -> Self {
        let e = self.v.exp();
        self.chain(e, e)
    }

    #[inline]
    fn chain(self, f: f64, f1: f64) -> Self {
        let mut g = [0.0; D];
        for (o, s) in g.iter_mut().zip(&self.g) {
            *o = f1 * s;
        }
        Dual { v: f, g }
    }
}

impl<const D: usize> Scalar for Dual<D> {
    #[inline]
    fn cst(v: f64) -> Self {
        Dual { v, g: [0.0; D] }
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
        for (a, b) in self.g.iter_mut().zip(&o.g) {
            *a += b;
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
        for (a, b) in self.g.iter_mut().zip(&o.g) {
            *a -= b;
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
        let mut g = [0.0; D];
        for i in 0..D {
            g[i] = self.g[i] * o.v + self.v * o.g[i];
        }
        Dual { v: self.v * o.v, g }
    }
}
impl<const D: usize> Div for Dual<D> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        let r = 1.0 / o.v;
        let q = self.v * r;
        let mut g = [0.0; D];
        for i in 0..D {
            g[i] = (self.g[i] - q * o.g[i]) * r;
        }
        Dual { v: q, g }
    }
}
impl<const D: usize> Mul<f64> for Dual<D> {
    type Output = Self;
    #[inline]
    fn mul(mut self, c: f64) -> Self {
        self.v *= c;
        for a in &mut self.g {
            *a *= c;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// f(x, y) = sin(x y) / sqrt(1 + x²) + cos(y) · exp(x): gradient against central
    /// differences (h = 1e-6, tolerance 1e-8).
    #[test]
    fn gradient_matches_finite_differences() {
        let f = |x: Dual<2>, y: Dual<2>| (x * y).sin() / (x * x + 1.0).sqrt() + y.cos() * x.exp();
        let fv = |a: f64, b: f64| (a * b).sin() / (1.0 + a * a).sqrt() + b.cos() * a.exp();
        let (x0, y0) = (0.7, -1.3);
        let d = f(Dual::var(x0, 0), Dual::var(y0, 1));
        let h = 1e-6;
        let fx = (fv(x0 + h, y0) - fv(x0 - h, y0)) / (2.0 * h);
        let fy = (fv(x0, y0 + h) - fv(x0, y0 - h)) / (2.0 * h);
        assert!((d.v - fv(x0, y0)).abs() < 1e-15);
        assert!((d.g[0] - fx).abs() < 1e-8, "{} vs {fx}", d.g[0]);
        assert!((d.g[1] - fy).abs() < 1e-8, "{} vs {fy}", d.g[1]);
    }
}
