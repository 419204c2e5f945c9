//! The identifiable parameter combinations of the N-link cart pendulum with the cart
//! acceleration as the input, and their mapping to and from rig files.
//!
//! # What is identifiable
//!
//! With u = ÿ prescribed, the link dynamics (`pendulum_model::chain`, docs/model.md) are
//!
//! `Sᵀ M(φ) S θ̈ = Sᵀ [g (b∘sin φ) − (b∘cos φ) u − h(φ, φ̇)] − diag(c) θ̇`,
//! `M_ij = a_ij cos(φ_i − φ_j)`, `h_j = Σ_k a_jk sin(φ_j − φ_k) φ̇_k²`,
//!
//! and they depend on the masses, lengths, centres of mass and inertias only through
//!
//! * `a_ii = m_i l_i² + I_i + L_i² Σ_{k>i} m_k` \[kg m²\] (N of them),
//! * `b_i = m_i l_i + L_i Σ_{k>i} m_k` \[kg m\] (N),
//! * `a_ij = L_i b_j` for i < j \[kg m²\] — so the off-diagonal terms add only the pivot
//!   distances `L_1 … L_{N−1}` \[m\],
//! * the joint friction coefficients `c_i` \[N m s/rad\] (N).
//!
//! For the triple pendulum these are paper 1's combinations: `a11 = h1 + h4`, `a22 = h2 + h5`,
//! `a33 = h3`, `b1 = h6`, `b2 = h7`, `b3 = h8`, `a12 = h9 = L1 h7`, `a13 = h10 = L1 h8`,
//! `a23 = h11 = L2 h8` (h4 and h5 are not identifiable on their own: they only appear added to
//! h1 and h2).
//!
//! Multiplying every a, b and c by the same factor leaves θ̈ unchanged (the equations are
//! homogeneous in them: the cart acceleration, not a force, is the input), so **one overall
//! scale is not identifiable**. The fit fixes `b_1` at the start rig's value (a convention: the
//! scale is carried by the masses, which are weighed) and estimates the 4N − 2 others:
//! `a_11..a_NN, b_2..b_N, c_1..c_N, L_1..L_{N−1}`. The scale-free numbers that are compared and
//! reported are the ratios to b_1 ([`Combos::scale_free`]).
//!
//! # Back to a rig file ([`Combos::to_rig`])
//!
//! m_i, l_i, I_i are 3N unknowns for 2N combinations (+ the scale): the convention is to keep
//! the start rig's **masses** m_i (weighed) and top-link length L_N (it does not enter the
//! dynamics), take the identified pivot distances L_1..L_{N−1}, and choose the overall scale k
//! (a, b, c → k·a, k·b, k·c, which changes nothing in the dynamics) that keeps the centres of
//! mass closest (relative least squares) to the start rig's, within the range where every
//! centre of mass and inertia is positive. Then `l_i = (k b_i − L_i Σ_{k>i} m_k)/m_i`,
//! `I_i = k a_ii − m_i l_i² − L_i² Σ_{k>i} m_k`, `c_i ← k c_i`. If no scale makes every l_i and
//! I_i positive, the combinations cannot come from a physical rig with those masses and
//! [`crate::IdentError::NotPhysical`] says which link fails.

use pendulum_model::chain::{ChainCoeffs, Coefficient};
use pendulum_model::{LinkParams, Rig, Scalar, MAX_LINKS};
use serde::Serialize;

use crate::IdentError;

/// The identifiable combinations of an N-link rig (N = 1..=[`MAX_LINKS`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Combos {
    /// a_ii \[kg m²\], length N.
    pub a_diag: Vec<f64>,
    /// b_i \[kg m\], length N.
    pub b: Vec<f64>,
    /// c_i \[N m s/rad\], length N.
    pub c: Vec<f64>,
    /// Pivot distances L_1..L_{N−1} \[m\], length N − 1.
    pub lengths: Vec<f64>,
    /// Gravity g \[m/s²\] (known, not fitted).
    pub gravity: f64,
}

/// Kind of a fitted parameter (decides its unit and how it is named).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ParamKind {
    /// a_ii \[kg m²\].
    Inertia,
    /// b_i \[kg m\].
    Moment,
    /// c_i \[N m s/rad\].
    Friction,
    /// L_i \[m\].
    Length,
}

impl Combos {
    /// The combinations of a (validated) rig.
    pub fn from_rig(rig: &Rig) -> Result<Combos, IdentError> {
        rig.validate().map_err(IdentError::Rig)?;
        let links = &rig.links;
        let n = links.len();
        let mut above = vec![0.0; n];
        for i in (0..n.saturating_sub(1)).rev() {
            above[i] = above[i + 1] + links[i + 1].mass;
        }
        Ok(Combos {
            a_diag: (0..n)
                .map(|i| {
                    let l = &links[i];
                    l.mass * l.com * l.com + l.inertia + l.length * l.length * above[i]
                })
                .collect(),
            b: (0..n)
                .map(|i| links[i].mass * links[i].com + links[i].length * above[i])
                .collect(),
            c: links.iter().map(|l| l.friction).collect(),
            lengths: links[..n - 1].iter().map(|l| l.length).collect(),
            gravity: rig.gravity,
        })
    }

    /// Number of links N.
    pub fn n_links(&self) -> usize {
        self.a_diag.len()
    }

    /// Number of fitted parameters, 4N − 2 (b_1 is the fixed scale).
    pub fn n_params(&self) -> usize {
        4 * self.n_links() - 2
    }

    /// Name, kind and the 0-based link index of fitted parameter `k` (< [`Self::n_params`]),
    /// in the order of [`Self::to_log`]: `a11..aNN, b2..bN, c1..cN, L1..L(N−1)`.
    pub fn param_info(&self, k: usize) -> (String, ParamKind, usize) {
        let n = self.n_links();
        if k < n {
            (format!("a{}{}", k + 1, k + 1), ParamKind::Inertia, k)
        } else if k < 2 * n - 1 {
            let i = k - n + 1;
            (format!("b{}", i + 1), ParamKind::Moment, i)
        } else if k < 3 * n - 1 {
            let i = k - (2 * n - 1);
            (format!("c{}", i + 1), ParamKind::Friction, i)
        } else {
            let i = k - (3 * n - 1);
            (format!("L{}", i + 1), ParamKind::Length, i)
        }
    }

    /// The fitted parameter `k` (natural units, see [`Self::param_info`]).
    pub fn param(&self, k: usize) -> f64 {
        let (_, kind, i) = self.param_info(k);
        match kind {
            ParamKind::Inertia => self.a_diag[i],
            ParamKind::Moment => self.b[i],
            ParamKind::Friction => self.c[i],
            ParamKind::Length => self.lengths[i],
        }
    }

    /// The fitted parameters as logarithms (length 4N − 2): the fit works in log space, so
    /// every a_ii, b_i, c_i, L_i stays positive. A zero friction maps to ln(1e-12 N m s/rad).
    pub fn to_log(&self) -> Vec<f64> {
        (0..self.n_params())
            .map(|k| self.param(k).max(1e-12).ln())
            .collect()
    }

    /// The combinations from log parameters `z` (length 4N − 2) and the fixed b_1 \[kg m\];
    /// `self` supplies N and g.
    pub fn from_log(&self, z: &[f64], b1: f64) -> Combos {
        let n = self.n_links();
        let mut out = self.clone();
        out.b[0] = b1;
        for (k, &zk) in z.iter().enumerate().take(self.n_params()) {
            let (_, kind, i) = self.param_info(k);
            let v = zk.exp();
            match kind {
                ParamKind::Inertia => out.a_diag[i] = v,
                ParamKind::Moment => out.b[i] = v,
                ParamKind::Friction => out.c[i] = v,
                ParamKind::Length => out.lengths[i] = v,
            }
        }
        debug_assert_eq!(out.a_diag.len(), n);
        out
    }

    /// The scale-free numbers (ratios to b_1, and the pivot distances), which is what the
    /// recorded data determine: `(name, value, unit)`, in the order a11/b1.., a_ij/b1 (i<j), b_i/b1
    /// (i ≥ 2), c_i/b1, L_i. Paper 1's names for the triple are in the module docs.
    pub fn scale_free(&self) -> Vec<(String, f64, &'static str)> {
        let n = self.n_links();
        let b1 = self.b[0];
        let mut v = Vec::new();
        for i in 0..n {
            v.push((format!("a{}{}/b1", i + 1, i + 1), self.a_diag[i] / b1, "m"));
        }
        for i in 0..n {
            for j in i + 1..n {
                v.push((
                    format!("a{}{}/b1", i + 1, j + 1),
                    self.lengths[i] * self.b[j] / b1,
                    "m",
                ));
            }
        }
        for i in 1..n {
            v.push((format!("b{}/b1", i + 1), self.b[i] / b1, "1"));
        }
        for i in 0..n {
            v.push((format!("c{}/b1", i + 1), self.c[i] / b1, "m/s"));
        }
        for i in 0..n - 1 {
            v.push((format!("L{}", i + 1), self.lengths[i], "m"));
        }
        v
    }

    /// A rig with these combinations: see the module docs for the convention (start rig's
    /// masses, top length, limits and sensors kept; the scale chosen to keep the centres of
    /// mass closest to the start's). Errors if no positive centres of mass and inertias exist.
    pub fn to_rig(&self, start: &Rig, name: &str) -> Result<Rig, IdentError> {
        let n = self.n_links();
        if start.links.len() != n {
            return Err(IdentError::Rig(format!(
                "start rig has {} links, the combinations {n}",
                start.links.len()
            )));
        }
        let m: Vec<f64> = start.links.iter().map(|l| l.mass).collect();
        let mut len: Vec<f64> = self.lengths.clone();
        len.push(start.links[n - 1].length);
        let mut above = vec![0.0; n];
        for i in (0..n - 1).rev() {
            above[i] = above[i + 1] + m[i + 1];
        }
        // Feasible scale interval (lo, hi) from l_i(k) > 0 and I_i(k) > 0.
        let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
        let mut worst = String::new();
        for i in 0..n {
            let (a, b, lm) = (self.a_diag[i], self.b[i], len[i] * above[i]);
            // l_i > 0  <=>  k > L_i M_i / b_i
            lo = lo.max(lm / b);
            // I_i(k) = k a − (k b − lm)²/m − L_i lm > 0: −(b²/m) k² + (a + 2 b lm/m) k − (lm²/m + L lm) > 0
            let qa = -b * b / m[i];
            let qb = a + 2.0 * b * lm / m[i];
            let qc = -(lm * lm / m[i] + len[i] * lm);
            let disc = qb * qb - 4.0 * qa * qc;
            if disc.is_nan() || disc <= 0.0 {
                worst = format!(
                    "link {}: a{}{} = {a:.4e} kg m^2 is too small for b{} = {b:.4e} kg m with mass {} kg",
                    i + 1,
                    i + 1,
                    i + 1,
                    i + 1,
                    m[i]
                );
                lo = f64::INFINITY;
                break;
            }
            let r1 = (-qb + disc.sqrt()) / (2.0 * qa);
            let r2 = (-qb - disc.sqrt()) / (2.0 * qa);
            lo = lo.max(r1.min(r2));
            hi = hi.min(r1.max(r2));
            if lo >= hi && worst.is_empty() {
                worst = format!("link {}", i + 1);
            }
        }
        if lo.is_nan() || hi.is_nan() || lo >= hi {
            return Err(IdentError::NotPhysical(format!(
                "no scale gives positive centres of mass and inertias with the start rig's masses \
                 ({worst}); the combinations are inconsistent with those masses"
            )));
        }
        // Relative least squares on the centres of mass: l_i(k)/l_i^s = k u_i − v_i.
        let (mut num, mut den) = (0.0, 0.0);
        for i in 0..n {
            let ls = start.links[i].com;
            let u = self.b[i] / (m[i] * ls);
            let v = len[i] * above[i] / (m[i] * ls);
            num += u * (1.0 + v);
            den += u * u;
        }
        let margin = 0.01 * (hi - lo).min(lo.max(1e-300));
        let k = (num / den).clamp(lo + margin, hi - margin);
        let mut rig = start.clone();
        rig.name = name.to_string();
        for i in 0..n {
            let com = (k * self.b[i] - len[i] * above[i]) / m[i];
            let inertia = k * self.a_diag[i] - m[i] * com * com - len[i] * len[i] * above[i];
            rig.links[i] = LinkParams {
                length: len[i],
                mass: m[i],
                com,
                inertia,
                friction: k * self.c[i],
            };
        }
        rig.validate().map_err(IdentError::NotPhysical)?;
        Ok(rig)
    }
}

/// The combinations in any [`Scalar`] (for derivatives with respect to them): the model's
/// own dynamics coefficients ([`ChainCoeffs`]), so the fit, the friction tracker and
/// `pendulum validate` run the model's equations.
pub type CombosS<S> = ChainCoeffs<S>;

/// What the identification adds to [`CombosS`]: construction from f64 combinations and
/// the link-state RK4 step with the cart acceleration prescribed.
pub trait LinkDynamics<S>: Sized {
    /// From f64 combinations (constants: zero derivatives).
    fn from_combos(c: &Combos) -> Self;
    /// One RK4 step of length h \[s\] of the link state `x = [θ_1..θ_N, θ̇_1..θ̇_N]`
    /// (length 2N of the 2·[`MAX_LINKS`] slots) with u \[m/s²\] held. False (and `x`
    /// unchanged) if the mass matrix lost positive definiteness on the way.
    fn rk4(&self, x: &mut [S; 2 * MAX_LINKS], u: f64, h: f64) -> bool;
}

impl<S: Scalar + Coefficient<S>> LinkDynamics<S> for CombosS<S> {
    fn from_combos(c: &Combos) -> Self {
        let f = |v: &[f64]| v.iter().map(|&x| S::cst(x)).collect::<Vec<S>>();
        CombosS::from_combinations(&f(&c.a_diag), &f(&c.b), &f(&c.c), &f(&c.lengths), c.gravity)
    }

    fn rk4(&self, x: &mut [S; 2 * MAX_LINKS], u: f64, h: f64) -> bool {
        let n = self.n;
        let u = S::cst(u);
        let f = |x: &[S; 2 * MAX_LINKS], k: &mut [S; 2 * MAX_LINKS]| -> Result<(), ()> {
            let (pos, vel) = k.split_at_mut(n);
            pos.copy_from_slice(&x[n..2 * n]);
            if self.accelerations(&x[..n], &x[n..2 * n], u, &mut vel[..n]) {
                Ok(())
            } else {
                Err(())
            }
        };
        let x0 = *x;
        pendulum_model::integrate::rk4(f, &x0, 2 * n, h, x).is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_model::{rig::builtin, CartPendulum};

    /// The combinations of a rig ([`Combos::from_rig`], by the identification's own formulas)
    /// give the dynamics of the model built from its link parameters at random states:
    /// |Δθ̈| < 1e-10 rad/s².
    #[test]
    fn matches_the_model_crate() {
        for text in [builtin::SINGLE, builtin::DOUBLE, builtin::TRIPLE_TABLE2] {
            let rig = Rig::from_yaml_str(text).unwrap();
            let model = CartPendulum::new(&rig).unwrap();
            let c = Combos::from_rig(&rig).unwrap();
            let cs = CombosS::<f64>::from_combos(&c);
            let n = rig.links.len();
            let mut rng = pendulum_model::SplitMix64::new(7);
            let mut rnd = || rng.uniform_in(-1.0, 1.0);
            for _ in 0..50 {
                let th: Vec<f64> = (0..n).map(|_| 3.0 * rnd()).collect();
                let thd: Vec<f64> = (0..n).map(|_| 5.0 * rnd()).collect();
                let u = 20.0 * rnd();
                let want = model.accelerations(&th, &thd, u).unwrap();
                let mut got = [0.0; MAX_LINKS];
                assert!(cs.accelerations(&th, &thd, u, &mut got));
                for i in 0..n {
                    assert!(
                        (got[i] - want[i]).abs() < 1e-10,
                        "{} vs {}",
                        got[i],
                        want[i]
                    );
                }
            }
        }
    }

    /// to_rig reproduces the combinations (up to the scale) and keeps the start masses; from
    /// the true rig as the start it gives back the true rig (relative error < 1e-9).
    #[test]
    fn to_rig_round_trip() {
        let rig = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
        let c = Combos::from_rig(&rig).unwrap();
        let back = c.to_rig(&rig, "x").unwrap();
        for (a, b) in back.links.iter().zip(&rig.links) {
            for (x, y) in [
                (a.mass, b.mass),
                (a.com, b.com),
                (a.inertia, b.inertia),
                (a.friction, b.friction),
                (a.length, b.length),
            ] {
                assert!((x - y).abs() <= 1e-9 * y.abs(), "{x} vs {y}");
            }
        }
        // A start with other masses: same scale-free combinations.
        let mut start = rig.clone();
        start.links[0].mass *= 1.15;
        start.links[1].mass *= 0.9;
        start.links[2].mass *= 1.1;
        let r = c.to_rig(&start, "y").unwrap();
        let c2 = Combos::from_rig(&r).unwrap();
        for ((n1, v1, _), (_, v2, _)) in c.scale_free().iter().zip(c2.scale_free()) {
            assert!((v1 - v2).abs() <= 1e-9 * v1.abs(), "{n1}: {v1} vs {v2}");
        }
        assert_eq!(r.links[1].mass, start.links[1].mass);
    }

    /// Combinations that no positive inertia can realise are refused, naming the link.
    #[test]
    fn non_physical_is_refused() {
        let rig = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
        let mut c = Combos::from_rig(&rig).unwrap();
        c.a_diag[1] = 1e-6; // far below b2²/m2
        let e = c.to_rig(&rig, "x").unwrap_err().to_string();
        assert!(e.contains("link 2"), "{e}");
    }
}
