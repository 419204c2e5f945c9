//! The N-link pendulum on a cart driven by a prescribed cart acceleration.
//!
//! # Derivation (general N, docs/model.md)
//!
//! Absolute link angles φ = S θ (S lower-triangular ones, φ_i = θ_1 + … + θ_i).
//! A point at distance s along link i sits at
//! `x = y + Σ_{k<i} L_k sin φ_k + s sin φ_i`, `z = Σ_{k<i} L_k cos φ_k + s cos φ_i`
//! (z up, a positive angle leans the link towards +y). With
//!
//! * a_ii = m_i l_i² + I_i + L_i² Σ_{k>i} m_k,
//!   a_ij = L_i (m_j l_j + L_j Σ_{k>j} m_k) for i < j (symmetric),
//! * b_i = m_i l_i + L_i Σ_{k>i} m_k,
//!
//! the links' kinetic and potential energies are
//! `T = ½ φ̇ᵀ M(φ) φ̇ + ẏ Σ b_i cos φ_i φ̇_i + ½ (Σ m_i) ẏ²`, `M_ij = a_ij cos(φ_i − φ_j)`,
//! `V = g Σ b_i cos φ_i`. Lagrange's equations in φ (the ẏ terms cancel) are
//!
//! `M(φ) φ̈ + h(φ, φ̇) = g (b∘sin φ) − (b∘cos φ) u`, `h_j = Σ_k a_jk sin(φ_j − φ_k) φ̇_k²`.
//!
//! The relative coordinates are a constant linear map, so the θ equations are
//! Sᵀ times the φ equations plus the friction torques −c_i θ̇_i, which do
//! virtual work on the relative joint rates:
//!
//! `(Sᵀ M S) θ̈ = Sᵀ [g (b∘sin φ) − (b∘cos φ) u − h] − diag(c) θ̇`.
//!
//! `(Sᵀ v)_i = Σ_{j≥i} v_j`, which reproduces paper 1's n_i and (with the
//! h7 correction of docs/model.md) r_i.

use std::fmt;
use std::str::FromStr;

use nalgebra::{DMatrix, DVector};

use crate::ad::{Dual, Dual2, Scalar};
use crate::rig::{LinkParams, Rig, MAX_LINKS};

/// Evaluates `$e` with `$N` a constant equal to the link count `$n` (1..=[`MAX_LINKS`]; any
/// other count is taken as [`MAX_LINKS`], callers validate it): the fixed-size dispatch of
/// the dynamics.
macro_rules! by_links {
    ($n:expr, $N:ident => $e:expr) => {
        match $n {
            1 => {
                const $N: usize = 1;
                $e
            }
            2 => {
                const $N: usize = 2;
                $e
            }
            3 => {
                const $N: usize = 3;
                $e
            }
            4 => {
                const $N: usize = 4;
                $e
            }
            _ => {
                const $N: usize = 5;
                $e
            }
        }
    };
}
// `by_links!` lists every link count.
const _: () = assert!(MAX_LINKS == 5);

/// Errors of the model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// Link parameters or gravity out of range (see [`Rig::validate`]).
    #[error("invalid model parameters: {0}")]
    InvalidParameters(String),
    /// A vector or slice has the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    WrongLength {
        /// Which argument.
        what: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// An equilibrium for a different number of links was passed.
    #[error("equilibrium has {got} links, the model has {expected}")]
    EquilibriumMismatch {
        /// Links of the model.
        expected: usize,
        /// Links of the equilibrium.
        got: usize,
    },
    /// An equilibrium string could not be parsed.
    #[error("cannot parse equilibrium {0:?}: expected 1..=5 of `up`/`down` joined by `-`, e.g. `down-up-up`")]
    ParseEquilibrium(String),
    /// An equilibrium string names the wrong number of links for the model.
    #[error("equilibrium {text:?} names {got} links, expected {expected}")]
    EquilibriumLinkCount {
        /// The text.
        text: String,
        /// Links required.
        expected: usize,
        /// Links named.
        got: usize,
    },
}

/// Pose of one link at an equilibrium, in ABSOLUTE terms (relative to the vertical).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkPose {
    /// Centre of mass above the pivot (φ_i ≡ 0 mod 2π).
    Up,
    /// Centre of mass below the pivot (φ_i ≡ π mod 2π).
    Down,
}

/// One of the 2^N rest equilibria: each link up or down in absolute terms.
///
/// Text form: the poses from the cart upwards joined by `-`, e.g. `up-up-up`,
/// `down-up-down` (parsing is case-insensitive, printing is lower case).
///
/// Convention for the relative angles ([`Equilibrium::relative_angles`]): each
/// θ_i is wrapped to [−π, π), so every entry is either 0 or −π. The hanging
/// equilibrium is θ = [−π, 0, 0] (paper 1, eq. 4); `down-up-up` is
/// θ = [−π, −π, 0] (absolute φ = [−π, −2π, −2π]).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Equilibrium {
    poses: Vec<LinkPose>,
}

impl Equilibrium {
    /// From explicit poses (cart upwards); 1..=[`MAX_LINKS`] of them.
    pub fn new(poses: Vec<LinkPose>) -> Result<Self, ModelError> {
        if poses.is_empty() || poses.len() > MAX_LINKS {
            return Err(ModelError::ParseEquilibrium(format!(
                "<{} poses>",
                poses.len()
            )));
        }
        Ok(Self { poses })
    }

    /// All links up (the usual control target). `n` is clamped to 1..=[`MAX_LINKS`].
    pub fn upright(n: usize) -> Self {
        Self {
            poses: vec![LinkPose::Up; n.clamp(1, MAX_LINKS)],
        }
    }

    /// All links down (hanging, the swing-up start). `n` is clamped to 1..=[`MAX_LINKS`].
    pub fn hanging(n: usize) -> Self {
        Self {
            poses: vec![LinkPose::Down; n.clamp(1, MAX_LINKS)],
        }
    }

    /// The 2^n equilibria of an n-link chain, in lexicographic order with `up`
    /// before `down` (`up-up-up`, `up-up-down`, …, `down-down-down`).
    /// Empty if n is not in 1..=[`MAX_LINKS`].
    pub fn all(n: usize) -> Vec<Self> {
        if n == 0 || n > MAX_LINKS {
            return Vec::new();
        }
        (0..1usize << n)
            .map(|k| Self {
                poses: (0..n)
                    .map(|i| {
                        if k >> (n - 1 - i) & 1 == 1 {
                            LinkPose::Down
                        } else {
                            LinkPose::Up
                        }
                    })
                    .collect(),
            })
            .collect()
    }

    /// Parses and checks that the text names exactly `n` links.
    pub fn parse_for(text: &str, n: usize) -> Result<Self, ModelError> {
        let eq: Self = text.parse()?;
        if eq.n_links() != n {
            return Err(ModelError::EquilibriumLinkCount {
                text: text.to_string(),
                expected: n,
                got: eq.n_links(),
            });
        }
        Ok(eq)
    }

    /// Poses from the cart upwards.
    pub fn poses(&self) -> &[LinkPose] {
        &self.poses
    }

    /// Number of links N.
    pub fn n_links(&self) -> usize {
        self.poses.len()
    }

    /// Relative joint angles θ \[rad\], each 0 or −π (wrapped to [−π, π)).
    pub fn relative_angles(&self) -> Vec<f64> {
        let mut prev_down = false;
        self.poses
            .iter()
            .map(|&p| {
                let down = p == LinkPose::Down;
                let flip = down != prev_down;
                prev_down = down;
                if flip {
                    -std::f64::consts::PI
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// Absolute angles φ = S θ \[rad\] of [`Self::relative_angles`] (multiples of −π).
    pub fn absolute_angles(&self) -> Vec<f64> {
        let mut acc = 0.0;
        self.relative_angles()
            .into_iter()
            .map(|t| {
                acc += t;
                acc
            })
            .collect()
    }

    /// The equilibrium as a state vector of length 2N+3: y = 0, θ from
    /// [`Self::relative_angles`], ẏ = 0, θ̇ = 0, ∫y = 0.
    pub fn state(&self) -> DVector<f64> {
        let n = self.n_links();
        let mut x = DVector::zeros(2 * n + 3);
        for (i, t) in self.relative_angles().into_iter().enumerate() {
            x[1 + i] = t;
        }
        x
    }

    /// cos φ_i at the equilibrium: +1 up, −1 down.
    fn cos_abs(&self) -> Vec<f64> {
        self.poses
            .iter()
            .map(|p| match p {
                LinkPose::Up => 1.0,
                LinkPose::Down => -1.0,
            })
            .collect()
    }
}

impl fmt::Display for Equilibrium {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.poses.iter().enumerate() {
            if i > 0 {
                f.write_str("-")?;
            }
            f.write_str(match p {
                LinkPose::Up => "up",
                LinkPose::Down => "down",
            })?;
        }
        Ok(())
    }
}

impl FromStr for Equilibrium {
    type Err = ModelError;

    /// Parses `up-down-up` etc. (case-insensitive, surrounding whitespace
    /// ignored) with 1..=[`MAX_LINKS`] links. Use [`Equilibrium::parse_for`]
    /// to also check the link count.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || ModelError::ParseEquilibrium(s.to_string());
        let poses = s
            .trim()
            .split('-')
            .map(|w| {
                if w.eq_ignore_ascii_case("up") {
                    Ok(LinkPose::Up)
                } else if w.eq_ignore_ascii_case("down") {
                    Ok(LinkPose::Down)
                } else {
                    Err(bad())
                }
            })
            .collect::<Result<Vec<_>, _>>()?;
        Self::new(poses).map_err(|_| bad())
    }
}

/// A coefficient of the chain's equations that multiplies the state scalar `S`: `f64` (the
/// model's own coefficients, from the link parameters) or the dual number `S` itself (the
/// identification's derivatives with respect to the coefficients).
pub trait Coefficient<S>: Copy {
    /// The coefficient as a state scalar.
    fn lift(self) -> S;
    /// `s · self`.
    fn times(self, s: S) -> S;
}

impl<S: Scalar> Coefficient<S> for f64 {
    #[inline]
    fn lift(self) -> S {
        S::cst(self)
    }
    #[inline]
    fn times(self, s: S) -> S {
        s * self
    }
}

impl<const D: usize> Coefficient<Dual<D>> for Dual<D> {
    #[inline]
    fn lift(self) -> Dual<D> {
        self
    }
    #[inline]
    fn times(self, s: Dual<D>) -> Dual<D> {
        s * self
    }
}

/// The coefficients of the N-link chain's equations of motion (see the module docs) in a
/// coefficient type `P`: the one dynamics core. [`CartPendulum`] holds them in `f64`, built
/// from the link parameters; the identification holds them as dual numbers (the
/// identifiable combinations) and differentiates with respect to them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainCoeffs<P> {
    /// Number of links N (1..=[`MAX_LINKS`]).
    pub n: usize,
    /// g \[m/s²\].
    pub gravity: f64,
    /// a_ij of the absolute-coordinate mass matrix \[kg m²\] (symmetric, a_ij = L_i b_j for
    /// i < j).
    pub a: [[P; MAX_LINKS]; MAX_LINKS],
    /// b_i cart coupling and gravity coefficients \[kg m\].
    pub b: [P; MAX_LINKS],
    /// c_i joint friction \[N m s/rad\] on the relative joint rates.
    pub c: [P; MAX_LINKS],
}

impl<P: Scalar> ChainCoeffs<P> {
    /// From the diagonal a_ii, b_i, c_i (length N each, N ≤ [`MAX_LINKS`]) and the lengths
    /// L_1..L_{N−1} \[m\]: the off-diagonal a_ij = L_i b_j (i < j) follow.
    // a, b and the lengths are indexed with the same link indices, as in the formulas.
    #[allow(clippy::needless_range_loop)]
    pub fn from_combinations(a_diag: &[P], b: &[P], c: &[P], lengths: &[P], gravity: f64) -> Self {
        let n = a_diag.len().min(MAX_LINKS);
        let z = P::cst(0.0);
        let mut out = ChainCoeffs {
            n,
            gravity,
            a: [[z; MAX_LINKS]; MAX_LINKS],
            b: [z; MAX_LINKS],
            c: [z; MAX_LINKS],
        };
        for i in 0..n {
            out.a[i][i] = a_diag[i];
            out.b[i] = b[i];
            out.c[i] = c[i];
        }
        for i in 0..n {
            for j in i + 1..n {
                out.a[i][j] = lengths[i] * b[j];
                out.a[j][i] = out.a[i][j];
            }
        }
        out
    }
}

impl<P: Copy> ChainCoeffs<P> {
    /// Joint accelerations θ̈ \[rad/s²\] at relative angles θ \[rad\], rates θ̇ \[rad/s\]
    /// (length ≥ N each) and cart acceleration u \[m/s²\], into `out` (length ≥ N), in any
    /// [`Scalar`], dispatched to the link count as a constant (fixed-size arrays, loops the
    /// compiler unrolls). False if a slice is shorter than N (`out` untouched) or the mass
    /// matrix is not numerically positive definite (only possible for non-finite input;
    /// `out` is then NaN).
    pub fn accelerations<S: Scalar>(
        &self,
        theta: &[S],
        theta_dot: &[S],
        u: S,
        out: &mut [S],
    ) -> bool
    where
        P: Coefficient<S>,
    {
        by_links!(self.n, N => self.accel_n::<S, N>(theta, theta_dot, u, out))
    }

    /// [`Self::accelerations`] for N links; false (and `out` untouched) if a slice is shorter.
    pub(crate) fn accel_n<S: Scalar, const N: usize>(
        &self,
        theta: &[S],
        theta_dot: &[S],
        u: S,
        out: &mut [S],
    ) -> bool
    where
        P: Coefficient<S>,
    {
        let (Some(theta), Some(theta_dot), Some(out)) = (
            theta.first_chunk::<N>(),
            theta_dot.first_chunk::<N>(),
            out.first_chunk_mut::<N>(),
        ) else {
            return false;
        };
        let z = S::cst(0.0);
        let (s, co, pd) = absolute(theta, theta_dot);
        let mut m = self.mass_theta(&s, &co);
        // φ̇_k², once per link (the same value in every row below).
        let mut pd2 = [z; N];
        for k in 0..N {
            pd2[k] = pd[k] * pd[k];
        }
        // absolute-coordinate generalized forces f_j
        let mut f = [z; N];
        for j in 0..N {
            let mut h = z;
            for k in 0..N {
                if k != j {
                    // sin(φ_j − φ_k)
                    h += self.a[j][k].times((s[j] * co[k] - co[j] * s[k]) * pd2[k]);
                }
            }
            f[j] = self.b[j].times(s[j] * self.gravity - co[j] * u) - h;
        }
        // rhs_i = Σ_{j≥i} f_j − c_i θ̇_i
        let mut rhs = [z; N];
        let mut acc = z;
        for i in (0..N).rev() {
            acc += f[i];
            rhs[i] = acc - self.c[i].times(theta_dot[i]);
        }
        let ok = cholesky_solve_n(&mut m, &mut rhs);
        for i in 0..N {
            out[i] = if ok { rhs[i] } else { S::cst(f64::NAN) };
        }
        ok
    }

    /// Relative-coordinate mass matrix M_θ = Sᵀ M(φ) S from sin/cos φ (N = the chain's link
    /// count).
    #[inline]
    fn mass_theta<S: Scalar, const N: usize>(&self, s: &[S; N], co: &[S; N]) -> [[S; N]; N]
    where
        P: Coefficient<S>,
    {
        let z = S::cst(0.0);
        // r[j][k] = Σ_{l≥k} M_jl ; M_jl = a_jl cos(φ_j − φ_l)
        let mut r = [[z; N]; N];
        for j in 0..N {
            let mut acc = z;
            for l in (0..N).rev() {
                if l == j {
                    acc += self.a[j][l].lift();
                } else {
                    acc += self.a[j][l].times(co[j] * co[l] + s[j] * s[l]);
                }
                r[j][l] = acc;
            }
        }
        let mut m = [[z; N]; N];
        for k in 0..N {
            let mut acc = z;
            for i in (0..N).rev() {
                acc += r[i][k];
                m[i][k] = acc;
            }
        }
        m
    }
}

/// Absolute angles' sines and cosines and the absolute rates φ̇ of an N-link chain.
#[inline]
fn absolute<S: Scalar, const N: usize>(
    theta: &[S; N],
    theta_dot: &[S; N],
) -> ([S; N], [S; N], [S; N]) {
    let z = S::cst(0.0);
    let (mut s, mut co, mut pd) = ([z; N], [z; N], [z; N]);
    let (mut phi, mut phid) = (z, z);
    for i in 0..N {
        phi += theta[i];
        phid += theta_dot[i];
        s[i] = phi.sin();
        co[i] = phi.cos();
        pd[i] = phid;
    }
    (s, co, pd)
}

/// The N-link cart pendulum (N = 1..=[`MAX_LINKS`]) with input u = ÿ [m/s^2].
///
/// State layout (length 2N+3), see the crate docs:
/// `x = [y, θ_1..θ_N, ẏ, θ̇_1..θ̇_N, ∫y dt]` in m, rad, m/s, rad/s, m·s.
#[derive(Debug, Clone, PartialEq)]
pub struct CartPendulum {
    n: usize,
    links: Vec<LinkParams>,
    /// The coefficients of the equations of motion, from the links.
    coeffs: ChainCoeffs<f64>,
}

/// Most local variables of [`AccelDerivatives`]: 2·[`MAX_LINKS`] + 1.
pub const LOCAL_VARS: usize = 2 * MAX_LINKS + 1;

/// θ̈ and its exact first and second derivatives at one point, from
/// [`CartPendulum::accel_derivatives`]. Local variables `w = [θ_1..θ_N, θ̇_1..θ̇_N, u]`
/// (the first 2N+1 of [`LOCAL_VARS`] slots; the rest are zero).
#[derive(Debug, Clone, PartialEq)]
pub struct AccelDerivatives {
    /// Number of links N.
    pub n: usize,
    /// θ̈_i [rad/s^2], i < N.
    pub accel: [f64; MAX_LINKS],
    /// `grad[i][a] = ∂θ̈_i/∂w_a`.
    pub grad: [[f64; LOCAL_VARS]; MAX_LINKS],
    /// `hess[i][a][b] = ∂²θ̈_i/∂w_a∂w_b` (symmetric in a, b).
    pub hess: [[[f64; LOCAL_VARS]; LOCAL_VARS]; MAX_LINKS],
}

/// θ̈ and its exact first derivatives at one point, from [`CartPendulum::accel_gradient`]:
/// the value and gradient parts of [`AccelDerivatives`] (the same numbers, to the bit).
#[derive(Debug, Clone, PartialEq)]
pub struct AccelGradient {
    /// Number of links N.
    pub n: usize,
    /// θ̈_i [rad/s^2], i < N.
    pub accel: [f64; MAX_LINKS],
    /// `grad[i][a] = ∂θ̈_i/∂w_a`, `w = [θ_1..θ_N, θ̇_1..θ̇_N, u]`.
    pub grad: [[f64; LOCAL_VARS]; MAX_LINKS],
}

impl CartPendulum {
    /// Builds the model of a (validated) rig.
    pub fn new(rig: &Rig) -> Result<Self, ModelError> {
        Self::from_links(&rig.links, rig.gravity)
    }

    /// Builds the model from link parameters (cart upwards) and gravity g [m/s^2].
    /// Checks 1..=[`MAX_LINKS`] links, finite values, g, L, m, l, I > 0, c >= 0.
    pub fn from_links(links: &[LinkParams], gravity: f64) -> Result<Self, ModelError> {
        let n = links.len();
        let bad = |m: String| Err(ModelError::InvalidParameters(m));
        if n == 0 || n > MAX_LINKS {
            return bad(format!("{n} links, must be 1..={MAX_LINKS}"));
        }
        if !(gravity.is_finite() && gravity > 0.0) {
            return bad(format!("gravity = {gravity}: must be finite and > 0"));
        }
        for (i, l) in links.iter().enumerate() {
            for (name, v) in [
                ("length", l.length),
                ("mass", l.mass),
                ("com", l.com),
                ("inertia", l.inertia),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return bad(format!("links[{i}].{name} = {v}: must be finite and > 0"));
                }
            }
            if !(l.friction.is_finite() && l.friction >= 0.0) {
                return bad(format!(
                    "links[{i}].friction = {}: must be finite and >= 0",
                    l.friction
                ));
            }
        }
        // mass_above[i] = Σ_{k>i} m_k
        let mut mass_above = [0.0; MAX_LINKS];
        for i in (0..n.saturating_sub(1)).rev() {
            mass_above[i] = mass_above[i + 1] + links[i + 1].mass;
        }
        let mut a = [[0.0; MAX_LINKS]; MAX_LINKS];
        let mut b = [0.0; MAX_LINKS];
        let mut c = [0.0; MAX_LINKS];
        for i in 0..n {
            let li = &links[i];
            b[i] = li.mass * li.com + li.length * mass_above[i];
            c[i] = li.friction;
            a[i][i] = li.mass * li.com * li.com + li.inertia + li.length.powi(2) * mass_above[i];
            for j in i + 1..n {
                let lj = &links[j];
                a[i][j] = li.length * (lj.mass * lj.com + lj.length * mass_above[j]);
                a[j][i] = a[i][j];
            }
        }
        Ok(Self {
            n,
            links: links.to_vec(),
            coeffs: ChainCoeffs {
                n,
                gravity,
                a,
                b,
                c,
            },
        })
    }

    /// Number of links N.
    pub fn n_links(&self) -> usize {
        self.n
    }

    /// State dimension 2N+3.
    pub fn state_dim(&self) -> usize {
        2 * self.n + 3
    }

    /// Gravity g [m/s^2].
    pub fn gravity(&self) -> f64 {
        self.coeffs.gravity
    }

    /// Link parameters, cart upwards.
    pub fn links(&self) -> &[LinkParams] {
        &self.links
    }

    /// Index of y in the state.
    pub fn idx_y(&self) -> usize {
        0
    }
    /// Index of θ_{i+1} (i = 0..N) in the state.
    pub fn idx_theta(&self, i: usize) -> usize {
        1 + i
    }
    /// Index of ẏ in the state.
    pub fn idx_ydot(&self) -> usize {
        self.n + 1
    }
    /// Index of θ̇_{i+1} (i = 0..N) in the state.
    pub fn idx_theta_dot(&self, i: usize) -> usize {
        self.n + 2 + i
    }
    /// Index of ∫y dt in the state.
    pub fn idx_int_y(&self) -> usize {
        2 * self.n + 2
    }

    /// Forward kinematics: the points of the chain at cart position `y` \[m\] and relative
    /// angles `theta` \[rad\] (length N), in the plane of motion as `[along the rail, up]`
    /// \[m\] from the rail centre at the pivot height (the coordinates of the crate doc).
    /// N + 1 points: the pivot of link 1 (on the cart), the pivots of links 2..N, and the top
    /// of link N (its `length` from its pivot). The one place the geometry of the chain is
    /// written; the TF publisher and the URDF tests use it.
    pub fn joint_points(&self, y: f64, theta: &[f64]) -> Result<Vec<[f64; 2]>, ModelError> {
        if theta.len() != self.n {
            return Err(ModelError::WrongLength {
                what: "theta",
                expected: self.n,
                got: theta.len(),
            });
        }
        let mut p = [y, 0.0];
        let mut phi = 0.0;
        let mut out = Vec::with_capacity(self.n + 1);
        out.push(p);
        for (link, t) in self.links.iter().zip(theta) {
            phi += t;
            p = [
                p[0] + link.length * phi.sin(),
                p[1] + link.length * phi.cos(),
            ];
            out.push(p);
        }
        Ok(out)
    }

    /// Core of the dynamics in any [`Scalar`], dispatched to the model's link count as a
    /// constant (fixed-size arrays, loops the compiler unrolls, no bounds checks); slices
    /// must have length N (checked by callers). Returns false if the mass matrix is not
    /// numerically positive definite (only possible for non-finite input); `out` is then NaN.
    fn accel_core<S: Scalar>(&self, theta: &[S], theta_dot: &[S], u: S, out: &mut [S]) -> bool {
        self.coeffs.accelerations(theta, theta_dot, u, out)
    }

    /// The relative-coordinate mass matrix `M_θ = Sᵀ M(φ) S` (N×N) [kg m^2] at relative
    /// angles θ \[rad\] (length N): the matrix multiplying θ̈ in the equations of motion.
    pub fn mass_matrix(&self, theta: &[f64]) -> Result<DMatrix<f64>, ModelError> {
        self.check_len("theta", theta.len(), self.n)?;
        Ok(by_links!(self.n, N => self.mass_matrix_n::<N>(theta)))
    }

    fn mass_matrix_n<const N: usize>(&self, theta: &[f64]) -> DMatrix<f64> {
        let Some(theta) = theta.first_chunk::<N>() else {
            return DMatrix::from_element(self.n, self.n, f64::NAN);
        };
        let (s, co, _) = absolute(theta, &[0.0; N]);
        let m = self.coeffs.mass_theta(&s, &co);
        DMatrix::from_fn(N, N, |i, j| m[i][j])
    }

    /// Joint accelerations θ̈ in any [`Scalar`] (e.g. [`crate::ad::Dual2`] for exact
    /// derivatives): relative angles θ \[rad\], rates θ̇ [rad/s] (length N each), cart
    /// acceleration u [m/s^2]; θ̈ [rad/s^2] is written into `out` (length N). The same
    /// code as the `f64` path ([`Self::derivative_into`]). A mass matrix that is not
    /// numerically positive definite (non-finite input) gives NaN values.
    pub fn accelerations_generic<S: Scalar>(
        &self,
        theta: &[S],
        theta_dot: &[S],
        u: S,
        out: &mut [S],
    ) -> Result<(), ModelError> {
        self.check_len("theta", theta.len(), self.n)?;
        self.check_len("theta_dot", theta_dot.len(), self.n)?;
        self.check_len("out", out.len(), self.n)?;
        self.accel_core(theta, theta_dot, u, out);
        Ok(())
    }

    /// Exact θ̈ with first and second derivatives (forward-mode AD, [`crate::ad::Dual2`])
    /// with respect to the local variables `w = [θ_1..θ_N, θ̇_1..θ̇_N, u]` (2N+1 of them;
    /// θ̈ does not depend on y, ẏ, ∫y). Units: θ \[rad\], θ̇ [rad/s], u [m/s^2].
    pub fn accel_derivatives(
        &self,
        theta: &[f64],
        theta_dot: &[f64],
        u: f64,
    ) -> Result<AccelDerivatives, ModelError> {
        self.check_len("theta", theta.len(), self.n)?;
        self.check_len("theta_dot", theta_dot.len(), self.n)?;
        Ok(match self.n {
            1 => self.accel_derivatives_d::<3>(theta, theta_dot, u),
            2 => self.accel_derivatives_d::<5>(theta, theta_dot, u),
            3 => self.accel_derivatives_d::<7>(theta, theta_dot, u),
            4 => self.accel_derivatives_d::<9>(theta, theta_dot, u),
            _ => self.accel_derivatives_d::<11>(theta, theta_dot, u),
        })
    }

    fn accel_derivatives_d<const D: usize>(
        &self,
        theta: &[f64],
        theta_dot: &[f64],
        u: f64,
    ) -> AccelDerivatives {
        let n = self.n;
        let zero = Dual2::<D>::cst(0.0);
        let mut th = [zero; MAX_LINKS];
        let mut thd = [zero; MAX_LINKS];
        for i in 0..n {
            th[i] = Dual2::var(theta[i], i);
            thd[i] = Dual2::var(theta_dot[i], n + i);
        }
        let ud = Dual2::var(u, 2 * n);
        let mut out = [zero; MAX_LINKS];
        self.accel_core(&th[..n], &thd[..n], ud, &mut out[..n]);
        let mut r = AccelDerivatives {
            n,
            accel: [0.0; MAX_LINKS],
            grad: [[0.0; LOCAL_VARS]; MAX_LINKS],
            hess: [[[0.0; LOCAL_VARS]; LOCAL_VARS]; MAX_LINKS],
        };
        for (i, o) in out.iter().enumerate().take(n) {
            r.accel[i] = o.v;
            for a in 0..D {
                r.grad[i][a] = o.g[a];
                for b in 0..D {
                    r.hess[i][a][b] = o.h[a][b];
                }
            }
        }
        r
    }

    /// Exact θ̈ with its first derivatives (forward-mode AD, [`crate::ad::Dual`]) with respect
    /// to `w = [θ_1..θ_N, θ̇_1..θ̇_N, u]`: what [`Self::accel_derivatives`] gives without the
    /// Hessians, at a fraction of the work (2N+1 instead of (2N+1)² operations per
    /// arithmetic operation). Units: θ \[rad\], θ̇ [rad/s], u [m/s^2].
    pub fn accel_gradient(
        &self,
        theta: &[f64],
        theta_dot: &[f64],
        u: f64,
    ) -> Result<AccelGradient, ModelError> {
        self.check_len("theta", theta.len(), self.n)?;
        self.check_len("theta_dot", theta_dot.len(), self.n)?;
        Ok(by_links!(self.n, N => self.accel_gradient_n::<N>(theta, theta_dot, u)))
    }

    /// [`Self::accel_gradient`] without the u column (`grad[i][2N]` is 0, the other entries
    /// the same to the bit): what a Jacobian in the state alone (A, not B) needs, with one
    /// seed fewer.
    pub fn accel_state_gradient(
        &self,
        theta: &[f64],
        theta_dot: &[f64],
        u: f64,
    ) -> Result<AccelGradient, ModelError> {
        self.check_len("theta", theta.len(), self.n)?;
        self.check_len("theta_dot", theta_dot.len(), self.n)?;
        Ok(by_links!(self.n, N => self.accel_state_gradient_n::<N>(theta, theta_dot, u)))
    }

    fn accel_gradient_n<const N: usize>(
        &self,
        theta: &[f64],
        theta_dot: &[f64],
        u: f64,
    ) -> AccelGradient {
        // D = 2N + 1 seeds; `[(); 2 * N + 1]` is not expressible on stable, hence the match.
        match N {
            1 => self.accel_gradient_d::<N, 3>(theta, theta_dot, u),
            2 => self.accel_gradient_d::<N, 5>(theta, theta_dot, u),
            3 => self.accel_gradient_d::<N, 7>(theta, theta_dot, u),
            4 => self.accel_gradient_d::<N, 9>(theta, theta_dot, u),
            _ => self.accel_gradient_d::<N, 11>(theta, theta_dot, u),
        }
    }

    fn accel_state_gradient_n<const N: usize>(
        &self,
        theta: &[f64],
        theta_dot: &[f64],
        u: f64,
    ) -> AccelGradient {
        // D = 2N seeds (u is a constant).
        match N {
            1 => self.accel_gradient_d::<N, 2>(theta, theta_dot, u),
            2 => self.accel_gradient_d::<N, 4>(theta, theta_dot, u),
            3 => self.accel_gradient_d::<N, 6>(theta, theta_dot, u),
            4 => self.accel_gradient_d::<N, 8>(theta, theta_dot, u),
            _ => self.accel_gradient_d::<N, 10>(theta, theta_dot, u),
        }
    }

    /// θ̈ in `Dual<D>` seeded on θ, θ̇ and (if D > 2N) u.
    fn accel_gradient_d<const N: usize, const D: usize>(
        &self,
        theta: &[f64],
        theta_dot: &[f64],
        u: f64,
    ) -> AccelGradient {
        let zero = Dual::<D>::cst(0.0);
        let mut th = [zero; N];
        let mut thd = [zero; N];
        for i in 0..N {
            th[i] = Dual::var(theta[i], i);
            thd[i] = Dual::var(theta_dot[i], N + i);
        }
        let ud = Dual::var(u, 2 * N);
        let mut out = [zero; N];
        self.coeffs.accel_n::<Dual<D>, N>(&th, &thd, ud, &mut out);
        let mut r = AccelGradient {
            n: N,
            accel: [0.0; MAX_LINKS],
            grad: [[0.0; LOCAL_VARS]; MAX_LINKS],
        };
        for (i, o) in out.iter().enumerate() {
            r.accel[i] = o.v;
            r.grad[i][..D].copy_from_slice(&o.g);
        }
        r
    }

    /// Exact Jacobians of [`Self::derivative`] at an arbitrary state x (length 2N+3) and
    /// input u [m/s^2], from [`Self::accel_gradient`]: A = ∂ẋ/∂x ((2N+3)×(2N+3)),
    /// B = ∂ẋ/∂u ((2N+3)×1). Same shapes and meaning as [`Self::jacobian_fd`].
    pub fn jacobian(
        &self,
        x: &DVector<f64>,
        u: f64,
    ) -> Result<(DMatrix<f64>, DMatrix<f64>), ModelError> {
        let d = self.state_dim();
        self.check_len("x", x.len(), d)?;
        let n = self.n;
        let ad =
            self.accel_gradient(&x.as_slice()[1..n + 1], &x.as_slice()[n + 2..2 * n + 2], u)?;
        let mut a = DMatrix::zeros(d, d);
        let mut b = DMatrix::zeros(d, 1);
        for i in 0..=n {
            a[(i, n + 1 + i)] = 1.0;
        }
        b[(n + 1, 0)] = 1.0;
        for i in 0..n {
            for j in 0..n {
                a[(n + 2 + i, 1 + j)] = ad.grad[i][j];
                a[(n + 2 + i, n + 2 + j)] = ad.grad[i][n + j];
            }
            b[(n + 2 + i, 0)] = ad.grad[i][2 * n];
        }
        a[(2 * n + 2, 0)] = 1.0;
        Ok((a, b))
    }

    /// Joint accelerations θ̈ [rad/s^2] for relative angles θ \[rad\], rates θ̇
    /// [rad/s] (both length N) and cart acceleration u [m/s^2].
    pub fn accelerations(
        &self,
        theta: &[f64],
        theta_dot: &[f64],
        u: f64,
    ) -> Result<DVector<f64>, ModelError> {
        self.check_len("theta", theta.len(), self.n)?;
        self.check_len("theta_dot", theta_dot.len(), self.n)?;
        let mut out = DVector::zeros(self.n);
        self.accel_core(theta, theta_dot, u, out.as_mut_slice());
        Ok(out)
    }

    fn check_len(&self, what: &'static str, got: usize, expected: usize) -> Result<(), ModelError> {
        if got == expected {
            Ok(())
        } else {
            Err(ModelError::WrongLength {
                what,
                expected,
                got,
            })
        }
    }

    /// ẋ for state `x` (length 2N+3) and input u [m/s^2], written into `out`
    /// (length 2N+3). Allocation-free; this is the 1 kHz-loop path.
    /// `ẋ = [ẏ, θ̇, u, θ̈, y]`. Non-finite input gives non-finite output, never a panic.
    pub fn derivative_into(&self, x: &[f64], u: f64, out: &mut [f64]) -> Result<(), ModelError> {
        let d = self.state_dim();
        self.check_len("x", x.len(), d)?;
        self.check_len("out", out.len(), d)?;
        by_links!(self.n, N => self.derivative_n::<N>(x, u, out));
        Ok(())
    }

    /// [`Self::derivative_into`] for N links (slices of length 2N+3, checked by the caller;
    /// shorter ones are left alone).
    #[inline]
    pub(crate) fn derivative_n<const N: usize>(&self, x: &[f64], u: f64, out: &mut [f64]) {
        if x.len() < 2 * N + 3 || out.len() < 2 * N + 3 {
            return;
        }
        for i in 0..=N {
            out[i] = x[N + 1 + i];
        }
        out[N + 1] = u;
        self.coeffs
            .accel_n::<f64, N>(&x[1..N + 1], &x[N + 2..2 * N + 2], u, &mut out[N + 2..]);
        out[2 * N + 2] = x[0];
    }

    /// ẋ as a new vector; see [`Self::derivative_into`]. A state of the wrong
    /// length yields a vector of length 2N+3 filled with NaN (use
    /// [`Self::try_derivative`] to get an error instead).
    pub fn derivative(&self, x: &DVector<f64>, u: f64) -> DVector<f64> {
        self.try_derivative(x, u)
            .unwrap_or_else(|_| DVector::from_element(self.state_dim(), f64::NAN))
    }

    /// ẋ as a new vector, with a length check.
    pub fn try_derivative(&self, x: &DVector<f64>, u: f64) -> Result<DVector<f64>, ModelError> {
        let mut out = DVector::zeros(self.state_dim());
        self.derivative_into(x.as_slice(), u, out.as_mut_slice())?;
        Ok(out)
    }

    /// Total mechanical energy of the links \[J\] in the inertial frame:
    /// `½ φ̇ᵀ M φ̇ + ẏ Σ b_i cos φ_i φ̇_i + ½ (Σ m_i) ẏ² + g Σ b_i cos φ_i`
    /// (potential zero at the pivot height of the cart; the cart's own kinetic
    /// energy is excluded). With u = 0, ẏ = 0 and c = 0 it is conserved; in
    /// general `dE/dt = F ẏ − Σ c_i θ̇_i²` with F the horizontal force the cart
    /// exerts on the links. NaN for a state of the wrong length.
    pub fn energy(&self, x: &DVector<f64>) -> f64 {
        if x.len() != self.state_dim() {
            return f64::NAN;
        }
        by_links!(self.n, N => self.energy_n::<N>(x.as_slice()))
    }

    fn energy_n<const N: usize>(&self, xs: &[f64]) -> f64 {
        let (Some(theta), Some(theta_dot)) =
            (xs[1..].first_chunk::<N>(), xs[N + 2..].first_chunk::<N>())
        else {
            return f64::NAN;
        };
        let (s, co, pd) = absolute(theta, theta_dot);
        let yd = xs[N + 1];
        let mut e = 0.0;
        let mut mass = 0.0;
        for i in 0..N {
            mass += self.links[i].mass;
            for j in 0..N {
                e += 0.5 * self.coeffs.a[i][j] * (co[i] * co[j] + s[i] * s[j]) * pd[i] * pd[j];
            }
            e += yd * self.coeffs.b[i] * co[i] * pd[i]
                + self.coeffs.gravity * self.coeffs.b[i] * co[i];
        }
        e + 0.5 * mass * yd * yd
    }

    /// Analytic linearisation at a rest equilibrium with u = 0:
    /// `ẋ ≈ A (x − x_eq) + B u`, A (2N+3)×(2N+3), B (2N+3)×1.
    ///
    /// Rows: ẏ and θ̇ are identities, the ÿ row is zero in A and 1 in B, the
    /// θ̈ rows are `[0, M_θ⁻¹ g Sᵀ diag(b∘cos φ) S, 0, −M_θ⁻¹ diag(c), 0]` and
    /// `B = −M_θ⁻¹ Sᵀ (b∘cos φ)`, the ∫y row is 1 in the y column.
    pub fn linearize(&self, eq: &Equilibrium) -> Result<(DMatrix<f64>, DMatrix<f64>), ModelError> {
        let n = self.n;
        if eq.n_links() != n {
            return Err(ModelError::EquilibriumMismatch {
                expected: n,
                got: eq.n_links(),
            });
        }
        let co = eq.cos_abs();
        // S (lower-triangular ones)
        let s = DMatrix::from_fn(n, n, |i, j| if j <= i { 1.0 } else { 0.0 });
        let m_abs = DMatrix::from_fn(n, n, |i, j| self.coeffs.a[i][j] * co[i] * co[j]);
        let m_theta = s.transpose() * m_abs * &s;
        let g_abs = DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                self.coeffs.gravity * self.coeffs.b[i] * co[i]
            } else {
                0.0
            }
        });
        let k_theta = s.transpose() * g_abs * &s;
        let n_theta = s.transpose() * DVector::from_fn(n, |i, _| self.coeffs.b[i] * co[i]);
        let chol = m_theta.clone().cholesky().ok_or_else(|| {
            ModelError::InvalidParameters("mass matrix not positive definite".into())
        })?;
        let a_th = chol.solve(&k_theta);
        let a_thd = -chol.solve(&DMatrix::from_diagonal(&DVector::from_fn(n, |i, _| {
            self.coeffs.c[i]
        })));
        let b_th = -chol.solve(&n_theta);

        let d = self.state_dim();
        let mut a = DMatrix::zeros(d, d);
        let mut b = DMatrix::zeros(d, 1);
        for i in 0..=n {
            a[(i, n + 1 + i)] = 1.0;
        }
        b[(n + 1, 0)] = 1.0;
        for i in 0..n {
            for j in 0..n {
                a[(n + 2 + i, 1 + j)] = a_th[(i, j)];
                a[(n + 2 + i, n + 2 + j)] = a_thd[(i, j)];
            }
            b[(n + 2 + i, 0)] = b_th[i];
        }
        a[(2 * n + 2, 0)] = 1.0;
        Ok((a, b))
    }

    /// Step of [`Self::jacobian_fd`] for a variable of value v: `1e-5 · (1 + |v|)`.
    /// Central differences then have truncation error ~h²·|f'''|/6 and
    /// rounding error ~ε|f|/h; measured against [`Self::linearize`] at all
    /// equilibria of the Table 2 triple the worst entry differs by 5e-7.
    pub fn fd_step(v: f64) -> f64 {
        1e-5 * (1.0 + v.abs())
    }

    /// Jacobians of [`Self::derivative`] at an arbitrary state x (length 2N+3)
    /// and input u by central differences with step [`Self::fd_step`]:
    /// A = ∂ẋ/∂x ((2N+3)×(2N+3)), B = ∂ẋ/∂u ((2N+3)×1).
    pub fn jacobian_fd(
        &self,
        x: &DVector<f64>,
        u: f64,
    ) -> Result<(DMatrix<f64>, DMatrix<f64>), ModelError> {
        let d = self.state_dim();
        self.check_len("x", x.len(), d)?;
        let mut a = DMatrix::zeros(d, d);
        let mut xp = x.clone();
        let mut fp = DVector::zeros(d);
        let mut fm = DVector::zeros(d);
        for j in 0..d {
            let h = Self::fd_step(x[j]);
            xp[j] = x[j] + h;
            self.derivative_into(xp.as_slice(), u, fp.as_mut_slice())?;
            xp[j] = x[j] - h;
            self.derivative_into(xp.as_slice(), u, fm.as_mut_slice())?;
            xp[j] = x[j];
            a.set_column(j, &((&fp - &fm) / (2.0 * h)));
        }
        let h = Self::fd_step(u);
        self.derivative_into(x.as_slice(), u + h, fp.as_mut_slice())?;
        self.derivative_into(x.as_slice(), u - h, fm.as_mut_slice())?;
        let b = DMatrix::from_column_slice(d, 1, ((&fp - &fm) / (2.0 * h)).as_slice());
        Ok((a, b))
    }
}

/// In-place Cholesky solve of the N×N matrix `m` (symmetric, lower triangle used;
/// overwritten by its factor L) for `rhs` (overwritten by the solution); false if `m` is
/// not numerically positive definite.
#[inline]
pub fn cholesky_solve_n<S: Scalar, const N: usize>(m: &mut [[S; N]; N], rhs: &mut [S; N]) -> bool {
    for j in 0..N {
        let mut d = m[j][j];
        for &v in &m[j][..j] {
            d -= v * v;
        }
        if !(d.value() > 0.0 && d.value().is_finite()) {
            return false;
        }
        let d = d.sqrt();
        m[j][j] = d;
        for i in j + 1..N {
            let mut v = m[i][j];
            let (top, bottom) = m.split_at(i);
            for (a, b) in bottom[0][..j].iter().zip(&top[j][..j]) {
                v -= *a * *b;
            }
            m[i][j] = v / d;
        }
    }
    // forward: L z = rhs
    for i in 0..N {
        let mut v = rhs[i];
        for k in 0..i {
            v -= m[i][k] * rhs[k];
        }
        rhs[i] = v / m[i][i];
    }
    // back: Lᵀ x = z
    for i in (0..N).rev() {
        let mut v = rhs[i];
        for k in i + 1..N {
            v -= m[k][i] * rhs[k];
        }
        rhs[i] = v / m[i][i];
    }
    true
}
