//! The deadbeat design (docs/deadbeat.md): pre-stabilising state feedback, the
//! 2nd-order smoothing element, ZOH discretisation of the augmented plant, the
//! step/pulse response sequences, and the N-step input sequences.
//!
//! ## Augmented plant
//!
//! Plant (linearised rotary pendulum, n = 4): `ẋ = A x + B V`, `x = [θ, α, θ̇, α̇]`.
//! Pre-stabilised by `V = −K x + w` with eig(A − BK) = the chosen poles.
//! Smoothing element `G_f(s) = ωn²/(s² + 2ζωn s + ωn²)` from the deadbeat input
//! `u` to `w`. Augmented state (dimension n + 2 = 6), balanced so that every
//! entry carries volts or radians of comparable size (docs/deadbeat.md;
//! the filter's rate is scaled by 1/ωn):
//!
//! ```text
//! ξ = [θ, α, θ̇, α̇, w, ẇ/ωn]
//! ξ̇ = F ξ + G u,   F = [[A − BK, B, 0], [0, 0, ωn], [0, −ωn, −2ζωn]],   G = [0, 0, 0, 0, 0, ωn]ᵀ
//! ```
//!
//! Units: rad, rad, rad/s, rad/s, V, V; u in V. The motor voltage is
//! `V = −K x + w`.
//!
//! ## N-step problem
//!
//! In deviations from a target equilibrium (ξ*, u_ss) — `e = ξ − ξ*`,
//! `v = u − u_ss` — ZOH at period T gives `e_{k+1} = Φ e_k + Γ v_k`. The
//! sequence v_0…v_{N−1} with `e_N = 0` and `v_k = 0` for k ≥ N makes the
//! continuous-time error zero for all t ≥ N·T (not only at samples), because
//! the filter states are part of e. The constraint is `J v = −Φᴺ e_0` with
//! `J = [Φᴺ⁻¹Γ … ΦΓ Γ]` (6×N): N = n+2 = 6 is the minimum and the solution is
//! unique; N > 6 takes the minimiser of `½ Σ_{k=1..N} e_kᵀ Q e_k + ½ r Σ v_k²`
//! subject to it (KKT system, the paper's eq. 7); with an input bound
//! |u_k| ≤ u_max that is active, the same QP with bounds is solved by clarabel.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector, RowDVector};

use crate::expm::{expm, zoh};
use crate::DeadbeatError;

/// Augmented state dimension (plant 4 + filter 2).
pub const AUG_DIM: usize = 6;
/// Plant state dimension.
pub const PLANT_DIM: usize = 4;
/// Index of the filter output w in ξ.
pub const FILTER_W: usize = 4;
/// Index of the scaled filter rate ẇ/ωn in ξ.
pub const FILTER_RATE: usize = 5;

/// A complex pole `re + j·im` [rad/s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pole {
    /// Real part [1/s].
    pub re: f64,
    /// Imaginary part [rad/s].
    pub im: f64,
}

/// The paper's pre-stabilising poles: roots of (s+10)²(s²+4s+16).
pub fn paper_poles() -> Vec<Pole> {
    let w = 12f64.sqrt();
    vec![
        Pole { re: -10.0, im: 0.0 },
        Pole { re: -10.0, im: 0.0 },
        Pole { re: -2.0, im: w },
        Pole { re: -2.0, im: -w },
    ]
}

/// Coefficients `[1, c_1, …, c_n]` of `Π (s − p_i)` (real; the poles must be
/// closed under conjugation, checked to 1e-9 relative, and in the open left
/// half plane).
pub fn characteristic_polynomial(poles: &[Pole]) -> Result<Vec<f64>, DeadbeatError> {
    if poles.iter().any(|p| !p.re.is_finite() || !p.im.is_finite()) {
        return Err(DeadbeatError::Config("poles must be finite".into()));
    }
    if let Some(p) = poles.iter().find(|p| p.re >= 0.0) {
        return Err(DeadbeatError::Config(format!(
            "pole {}{:+}j is not in the open left half plane",
            p.re, p.im
        )));
    }
    // Complex product, then check the imaginary parts vanish.
    let mut re = vec![1.0];
    let mut im = vec![0.0];
    for p in poles {
        let mut nre = vec![0.0; re.len() + 1];
        let mut nim = vec![0.0; re.len() + 1];
        for k in 0..re.len() {
            nre[k] += re[k];
            nim[k] += im[k];
            nre[k + 1] += -p.re * re[k] + p.im * im[k];
            nim[k + 1] += -p.re * im[k] - p.im * re[k];
        }
        re = nre;
        im = nim;
    }
    let scale = re.iter().map(|v| v.abs()).fold(1.0, f64::max);
    if im.iter().any(|v| v.abs() > 1e-9 * scale) {
        return Err(DeadbeatError::Config(
            "complex poles must come in conjugate pairs".into(),
        ));
    }
    Ok(re)
}

/// Single-input pole placement by Ackermann's formula:
/// `K = [0 … 0 1] 𝒞⁻¹ p(A)` (K 1×n) so that eig(A − BK) = `poles`.
/// A n×n, B n×1. An uncontrollable pair is an error
/// ([`DeadbeatError::Uncontrollable`]).
pub fn place(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    poles: &[Pole],
) -> Result<RowDVector<f64>, DeadbeatError> {
    let n = a.nrows();
    if a.ncols() != n || b.nrows() != n || b.ncols() != 1 || poles.len() != n {
        return Err(DeadbeatError::Config(format!(
            "place: A {}x{}, B {}x{}, {} poles",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols(),
            poles.len()
        )));
    }
    let coef = characteristic_polynomial(poles)?;
    let mut ctrb = DMatrix::zeros(n, n);
    let mut col = b.clone();
    for j in 0..n {
        ctrb.set_column(j, &col.column(0));
        col = a * col;
    }
    let sv = ctrb.clone().svd(false, false).singular_values;
    let (smax, smin) = (sv.max(), sv.min());
    if !gt(smin, 1e-12 * smax) {
        return Err(DeadbeatError::Uncontrollable(smin / smax));
    }
    // p(A) by Horner.
    let mut pa = DMatrix::identity(n, n) * coef[0];
    for c in &coef[1..] {
        pa = a * pa + DMatrix::identity(n, n) * *c;
    }
    let mut en = RowDVector::zeros(n);
    en[n - 1] = 1.0;
    // Solve 𝒞ᵀ yᵀ = e_n, i.e. y = e_n 𝒞⁻¹.
    let y = ctrb
        .transpose()
        .lu()
        .solve(&en.transpose())
        .ok_or(DeadbeatError::Uncontrollable(0.0))?;
    Ok(y.transpose() * pa)
}

/// Design parameters (all checked by [`Augmented::new`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DesignParams {
    /// Pre-stabilising poles (4, conjugate-closed, Re < 0) [rad/s].
    pub poles: Vec<Pole>,
    /// ωn of the smoothing element [rad/s], > 0.
    pub omega_n: f64,
    /// ζ of the smoothing element, > 0.
    pub zeta: f64,
    /// Deadbeat sample period T \[s\], > 0.
    pub period: f64,
}

/// The augmented plant and its ZOH discretisation.
#[derive(Debug, Clone)]
pub struct Augmented {
    /// Pre-stabilising gain K (1×4) [V/rad, V s/rad].
    pub k: RowDVector<f64>,
    /// F (6×6), see the module docs.
    pub f: DMatrix<f64>,
    /// G (6×1).
    pub g: DMatrix<f64>,
    /// Φ = e^{FT} (6×6).
    pub phi: DMatrix<f64>,
    /// Γ = ∫₀ᵀ e^{Fσ} dσ G (6×1).
    pub gamma: DVector<f64>,
    /// The parameters.
    pub params: DesignParams,
    /// Φ^k for k = 0.. (grown on demand).
    phi_pow: Vec<DMatrix<f64>>,
    /// Unit tick of the digital pre-stabilising feedback, if any.
    digital: Option<f64>,
}

/// A target equilibrium of the augmented plant: ξ* (6) and the steady input u_ss \[V\].
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// ξ*.
    pub xi: DVector<f64>,
    /// u_ss \[V\].
    pub u_ss: f64,
}

/// An N-step input sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// u_0 … u_{N−1} \[V\] (absolute: v_k + u_ss); u_k = u_ss for k ≥ N.
    pub u: Vec<f64>,
    /// u_ss \[V\].
    pub u_ss: f64,
    /// ‖e_N‖₂ of the linear model for this sequence (balanced units).
    pub terminal_error: f64,
    /// Whether the input bound was active (solved by clarabel).
    pub bounded: bool,
    /// Whether the terminal condition is met exactly (false only for a
    /// least-squares tail, [`Augmented::solve_tail`]).
    pub exact: bool,
}

/// Weights of the N > n+2 problem.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// Diagonal of Q on e_1 … e_N (6, ≥ 0).
    pub q: Vec<f64>,
    /// r > 0 on v_k².
    pub r: f64,
}

impl Default for Weights {
    /// Q = 0, r = 1: the minimum-norm solution.
    fn default() -> Self {
        Weights {
            q: vec![0.0; AUG_DIM],
            r: 1.0,
        }
    }
}

impl Augmented {
    /// The augmented plant of `(a, b)` (4×4, 4×1) with `params`.
    pub fn new(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        params: &DesignParams,
    ) -> Result<Self, DeadbeatError> {
        if a.shape() != (PLANT_DIM, PLANT_DIM) || b.shape() != (PLANT_DIM, 1) {
            return Err(DeadbeatError::Config(format!(
                "plant must be 4x4, 4x1; got {:?}, {:?}",
                a.shape(),
                b.shape()
            )));
        }
        let p = params;
        if !(p.omega_n.is_finite() && p.omega_n > 0.0) {
            return Err(DeadbeatError::Config(format!(
                "omega_n = {}: must be finite and > 0",
                p.omega_n
            )));
        }
        if !(p.zeta.is_finite() && p.zeta > 0.0) {
            return Err(DeadbeatError::Config(format!(
                "zeta = {}: must be finite and > 0",
                p.zeta
            )));
        }
        if !(p.period.is_finite() && p.period > 0.0) {
            return Err(DeadbeatError::Config(format!(
                "period = {}: must be finite and > 0",
                p.period
            )));
        }
        let k = place(a, b, &p.poles)?;
        let mut f = DMatrix::zeros(AUG_DIM, AUG_DIM);
        f.view_mut((0, 0), (4, 4)).copy_from(&(a - b * &k));
        f.view_mut((0, FILTER_W), (4, 1)).copy_from(b);
        f[(FILTER_W, FILTER_RATE)] = p.omega_n;
        f[(FILTER_RATE, FILTER_W)] = -p.omega_n;
        f[(FILTER_RATE, FILTER_RATE)] = -2.0 * p.zeta * p.omega_n;
        let mut g = DMatrix::zeros(AUG_DIM, 1);
        g[(FILTER_RATE, 0)] = p.omega_n;
        let (phi, gamma) = zoh(&f, &g, p.period)?;
        Ok(Augmented {
            k,
            phi_pow: vec![DMatrix::identity(AUG_DIM, AUG_DIM), phi.clone()],
            f,
            g,
            phi,
            gamma: gamma.column(0).into_owned(),
            params: p.clone(),
            digital: None,
        })
    }

    /// The augmented plant as the controller runs it: the pre-stabilising
    /// feedback `V_k = −K x_k + w_k` applied once per unit tick `tick` \[s\]
    /// with V held over the tick (ZOH), the smoothing element exact in
    /// continuous time. T must be a whole number M of ticks; then
    /// `Φ = A_dᴹ`, `Γ = Σ_{i<M} A_dⁱ B_d` with the tick map
    /// `ξ_{k+1} = A_d ξ_k + B_d u`. K is still placed in continuous time (the
    /// poles are s-plane poles). An equilibrium of the continuous design is an
    /// equilibrium of this one (V is then constant), so the deadbeat property —
    /// zero error for t ≥ N·T, between ticks too — holds for the digital loop
    /// exactly.
    pub fn new_digital(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        params: &DesignParams,
        tick: f64,
    ) -> Result<Self, DeadbeatError> {
        let mut aug = Self::new(a, b, params)?;
        if !(tick.is_finite() && tick > 0.0) {
            return Err(DeadbeatError::Config(format!("tick {tick}: must be > 0")));
        }
        let m = params.period / tick;
        if !(m.round() >= 1.0 && (m - m.round()).abs() < 1e-6) {
            return Err(DeadbeatError::Config(format!(
                "period {} is not a whole number of ticks {tick}",
                params.period
            )));
        }
        let (ad, bd) = aug.tick_map(tick)?;
        let mut phi = DMatrix::identity(AUG_DIM, AUG_DIM);
        let mut gamma = DVector::zeros(AUG_DIM);
        for _ in 0..m.round() as usize {
            gamma = &ad * gamma + &bd;
            phi = &ad * phi;
        }
        aug.phi_pow = vec![DMatrix::identity(AUG_DIM, AUG_DIM), phi.clone()];
        aug.phi = phi;
        aug.gamma = gamma;
        aug.digital = Some(tick);
        Ok(aug)
    }

    /// The unit tick of a digital design (`None`: the pre-stabilising
    /// feedback is continuous).
    pub fn tick(&self) -> Option<f64> {
        self.digital
    }

    /// The tick map `(A_d, B_d)` (6×6, 6) of the digital loop at tick `h` \[s\].
    pub fn tick_map(&self, h: f64) -> Result<(DMatrix<f64>, DVector<f64>), DeadbeatError> {
        let (a, b) = self.open_loop();
        let (pp, gp) = zoh(&a, &b, h)?;
        let (pf, gf) = zoh(
            &self.f.view((FILTER_W, FILTER_W), (2, 2)).into_owned(),
            &self.g.view((FILTER_W, 0), (2, 1)).into_owned(),
            h,
        )?;
        let mut ad = DMatrix::zeros(AUG_DIM, AUG_DIM);
        ad.view_mut((0, 0), (4, 4))
            .copy_from(&(&pp - &gp * &self.k));
        ad.view_mut((0, FILTER_W), (4, 1)).copy_from(&gp);
        ad.view_mut((FILTER_W, FILTER_W), (2, 2)).copy_from(&pf);
        let mut bd = DVector::zeros(AUG_DIM);
        bd[FILTER_W] = gf[(0, 0)];
        bd[FILTER_RATE] = gf[(1, 0)];
        Ok((ad, bd))
    }

    /// The plant's own (A, B) (4×4, 4×1), recovered from F = A − BK and B.
    pub fn open_loop(&self) -> (DMatrix<f64>, DMatrix<f64>) {
        let b = self.f.view((0, FILTER_W), (4, 1)).into_owned();
        let a = self.f.view((0, 0), (4, 4)).into_owned() + &b * &self.k;
        (a, b)
    }

    fn phi_power(&mut self, k: usize) -> &DMatrix<f64> {
        while self.phi_pow.len() <= k {
            let next = &self.phi * self.phi_pow.last().unwrap_or(&self.phi);
            self.phi_pow.push(next);
        }
        &self.phi_pow[k]
    }

    /// Φ^k (6×6).
    pub fn phi_pow(&mut self, k: usize) -> DMatrix<f64> {
        self.phi_power(k).clone()
    }

    /// The plant voltage V = −K x + w \[V\] at augmented state `xi` (6).
    pub fn plant_voltage(&self, xi: &DVector<f64>) -> f64 {
        -(self.k.columns(0, PLANT_DIM) * xi.rows(0, PLANT_DIM))[0] + xi[FILTER_W]
    }

    /// Exact continuous-time propagation: ξ(τ) from ξ(0) = `xi` with u held for
    /// τ \[s\] (≥ 0).
    pub fn propagate(
        &self,
        xi: &DVector<f64>,
        u: f64,
        tau: f64,
    ) -> Result<DVector<f64>, DeadbeatError> {
        let (p, g) = zoh(&self.f, &self.g, tau)?;
        Ok(p * xi + g.column(0) * u)
    }

    /// The equilibrium at which the output `c·ξ` (c 1×6) equals `y`:
    /// solves `[[F, G], [c, 0]] [ξ*; u_ss] = [0; y]`. When that matrix is
    /// singular — the output's DC gain is zero, as for the pendulum angle
    /// (paper eq. 17's numerator −8.053 s²) — the target cannot be held:
    /// [`DeadbeatError::ImpossibleTarget`].
    pub fn target_for_output(&self, c: &RowDVector<f64>, y: f64) -> Result<Target, DeadbeatError> {
        if c.len() != AUG_DIM || !y.is_finite() || c.iter().any(|v| !v.is_finite()) {
            return Err(DeadbeatError::Config(
                "output row must be 6 finite numbers".into(),
            ));
        }
        let mut m = DMatrix::zeros(AUG_DIM + 1, AUG_DIM + 1);
        m.view_mut((0, 0), (AUG_DIM, AUG_DIM)).copy_from(&self.f);
        m.view_mut((0, AUG_DIM), (AUG_DIM, 1)).copy_from(&self.g);
        m.view_mut((AUG_DIM, 0), (1, AUG_DIM)).copy_from(c);
        let sv = m.clone().svd(false, false).singular_values;
        let ratio = sv.min() / sv.max();
        if !gt(ratio, 1e-10) {
            return Err(DeadbeatError::ImpossibleTarget(format!(
                "the output's DC gain is zero (σ_min/σ_max = {ratio:.1e}): no equilibrium has c·ξ = {y}"
            )));
        }
        let mut rhs = DVector::zeros(AUG_DIM + 1);
        rhs[AUG_DIM] = y;
        let sol = m
            .lu()
            .solve(&rhs)
            .ok_or_else(|| DeadbeatError::ImpossibleTarget("singular".into()))?;
        Ok(Target {
            xi: sol.rows(0, AUG_DIM).into_owned(),
            u_ss: sol[AUG_DIM],
        })
    }

    /// The target "arm at `theta` \[rad\], pendulum upright, at rest".
    pub fn arm_target(&self, theta: f64) -> Result<Target, DeadbeatError> {
        let mut c = RowDVector::zeros(AUG_DIM);
        c[0] = 1.0;
        self.target_for_output(&c, theta)
    }

    /// Step response h_0 … h_len of the output `c·ξ` (unit step of u from rest, at the samples).
    pub fn step_response(&self, c: &RowDVector<f64>, len: usize) -> Vec<f64> {
        let mut xi = DVector::zeros(AUG_DIM);
        let mut h = Vec::with_capacity(len + 1);
        for _ in 0..=len {
            h.push((c * &xi)[0]);
            xi = &self.phi * xi + &self.gamma;
        }
        h
    }

    /// Pulse response g_0 … g_len, `g_i = h_i − h_{i−1}` (g_0 = h_0 = 0).
    pub fn pulse_response(&self, c: &RowDVector<f64>, len: usize) -> Vec<f64> {
        let h = self.step_response(c, len);
        (0..=len)
            .map(|i| if i == 0 { h[0] } else { h[i] - h[i - 1] })
            .collect()
    }

    /// The paper's eq. (4): `J_k` ((n+3)×(N+1) = 7×(N+1)) of the output `c·ξ`
    /// for a step target from rest: row r is `[g_{N+r}, …, g_{r+1}, h_r]`, so
    /// that `J_k [u_0 … u_N]ᵀ = [y_N … y_{N+6}]ᵀ` with u_k = u_N for k ≥ N.
    pub fn paper_j(&self, c: &RowDVector<f64>, n_steps: usize) -> DMatrix<f64> {
        let rows = AUG_DIM + 1;
        let g = self.pulse_response(c, n_steps + rows);
        let h = self.step_response(c, n_steps + rows);
        DMatrix::from_fn(rows, n_steps + 1, |r, j| {
            if j == n_steps {
                h[r]
            } else {
                g[n_steps + r - j]
            }
        })
    }

    /// The paper's solution for a unit step of the output `c·ξ` from rest
    /// (eqs. 3–7 with Q = 0, R = I): `[u_0 … u_N]` with `J_k u = 1`. N = 6
    /// solves the square system; N > 6 takes the minimum-norm solution
    /// `Jᵀ(JJᵀ)⁻¹ 1`; N < 6 is [`DeadbeatError::Infeasible`]. A singular
    /// `J_k` (zero DC gain) is [`DeadbeatError::ImpossibleTarget`].
    pub fn paper_step_sequence(
        &self,
        c: &RowDVector<f64>,
        n_steps: usize,
    ) -> Result<Vec<f64>, DeadbeatError> {
        if n_steps < AUG_DIM {
            return Err(DeadbeatError::Infeasible {
                horizon: n_steps,
                minimum: AUG_DIM,
                residual: f64::NAN,
            });
        }
        let j = self.paper_j(c, n_steps);
        let sv = j.clone().svd(false, false).singular_values;
        let ratio = sv.min() / sv.max();
        if !gt(ratio, 1e-10) {
            return Err(DeadbeatError::ImpossibleTarget(format!(
                "J_k is singular (σ_min/σ_max = {ratio:.1e}): the output cannot hold a step"
            )));
        }
        let ones = DVector::from_element(AUG_DIM + 1, 1.0);
        // Minimum-norm solution by the SVD (not through J Jᵀ, which would
        // square J's condition number).
        let u = j
            .svd(true, true)
            .solve(&ones, 0.0)
            .map_err(|e| DeadbeatError::Numerical(e.to_string()))?;
        Ok(u.as_slice().to_vec())
    }

    /// 2-norm condition number σ_max/σ_min of the paper's `J_k` for the output
    /// `c·ξ` (∞ when singular): how many digits the output form loses.
    pub fn paper_j_condition(&self, c: &RowDVector<f64>, n_steps: usize) -> f64 {
        let sv = self.paper_j(c, n_steps).svd(false, false).singular_values;
        sv.max() / sv.min()
    }

    /// J = [Φᴺ⁻¹Γ … ΦΓ Γ] (6×N) and Φᴺ.
    fn reach(&mut self, n_steps: usize) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut j = DMatrix::zeros(AUG_DIM, n_steps);
        for col in 0..n_steps {
            self.phi_power(n_steps);
            let g = &self.phi_pow[n_steps - 1 - col] * &self.gamma;
            j.set_column(col, &g);
        }
        (j, self.phi_power(n_steps).clone())
    }

    /// The N-step sequence from the deviation `e0 = ξ_0 − ξ*` (6) to the
    /// target with steady input `u_ss` \[V\]: unique for N = 6, KKT
    /// (weighted minimum-norm) for N > 6, clarabel when `input_limit`
    /// (|u_k| ≤ limit \[V\]) is active. N < 6 gives
    /// [`DeadbeatError::Infeasible`] unless e0 happens to be reachable
    /// (residual ≤ 1e-10·‖Φᴺe0‖); a bound that cannot be met in N steps
    /// gives [`DeadbeatError::HorizonTooShort`].
    pub fn solve(
        &mut self,
        e0: &DVector<f64>,
        n_steps: usize,
        u_ss: f64,
        weights: &Weights,
        input_limit: Option<f64>,
    ) -> Result<Sequence, DeadbeatError> {
        check_problem(e0, n_steps, u_ss, weights, input_limit)?;
        let (j, phin) = self.reach(n_steps);
        let rhs = -(&phin * e0);
        let sv = j.clone().svd(false, false).singular_values;
        let (smax, smin) = (sv.max(), sv.min());
        if n_steps < AUG_DIM {
            let tail = self.solve_tail(e0, n_steps, u_ss)?;
            let scale = rhs.norm().max(f64::MIN_POSITIVE);
            if tail.terminal_error > 1e-10 * scale {
                return Err(DeadbeatError::Infeasible {
                    horizon: n_steps,
                    minimum: AUG_DIM,
                    residual: tail.terminal_error / scale,
                });
            }
            return Ok(tail);
        }
        if !gt(smin, 1e-13 * smax) {
            return Err(DeadbeatError::SingularJ(smin / smax));
        }
        // Objective ½ vᵀ H v + pᵀ v.
        let (h, p) = self.objective(e0, n_steps, weights);
        let v = kkt(&h, &p, &j, &rhs)?;
        let within = |v: &DVector<f64>, lim: f64| v.iter().all(|x| (x + u_ss).abs() <= lim);
        let (v, bounded) = match input_limit {
            Some(lim) if !within(&v, lim * (1.0 + 1e-12)) => {
                (bounded_qp(&h, &p, &j, &rhs, u_ss, lim, n_steps)?, true)
            }
            _ => (v, false),
        };
        let terminal_error = (&j * &v - &rhs).norm();
        let scale = rhs.norm() + e0.norm();
        let tol = if bounded { 1e-6 } else { 1e-9 };
        if !le(terminal_error, tol * scale.max(1e-300)) && scale > 0.0 {
            return Err(DeadbeatError::Numerical(format!(
                "terminal error {terminal_error:e} of {scale:e}"
            )));
        }
        Ok(Sequence {
            u: v.iter().map(|x| x + u_ss).collect(),
            u_ss,
            terminal_error,
            bounded,
            exact: true,
        })
    }

    /// Least-squares tail for a shrinking horizon shorter than 6: the
    /// minimum-norm minimiser of ‖e_M‖ (SVD, singular values below 1e-12·σ_max
    /// dropped). On the nominal trajectory it reproduces the nominal sequence
    /// (the state then lies in the reachable subspace); off it, it is the
    /// closest the remaining steps can get. `exact` reports whether e_M = 0
    /// was met (to 1e-10 relative).
    pub fn solve_tail(
        &mut self,
        e0: &DVector<f64>,
        n_steps: usize,
        u_ss: f64,
    ) -> Result<Sequence, DeadbeatError> {
        check_problem(e0, n_steps, u_ss, &Weights::default(), None)?;
        let (j, phin) = self.reach(n_steps);
        let rhs = -(&phin * e0);
        let svd = j.clone().svd(true, true);
        let tol = 1e-12 * svd.singular_values.max();
        let v = svd
            .solve(&rhs, tol)
            .map_err(|e| DeadbeatError::Numerical(e.to_string()))?;
        let terminal_error = (&j * &v - &rhs).norm();
        Ok(Sequence {
            u: v.iter().map(|x| x + u_ss).collect(),
            u_ss,
            terminal_error,
            bounded: false,
            exact: terminal_error <= 1e-10 * rhs.norm().max(f64::MIN_POSITIVE),
        })
    }

    /// H = S_uᵀ Q̄ S_u + r I and p = S_uᵀ Q̄ Φ-free response, where
    /// e_k = Φ^k e0 + Σ_{j<k} Φ^{k−1−j} Γ v_j, k = 1..N.
    fn objective(
        &mut self,
        e0: &DVector<f64>,
        n_steps: usize,
        w: &Weights,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let mut h = DMatrix::identity(n_steps, n_steps) * w.r;
        let mut p = DVector::zeros(n_steps);
        if w.q.iter().all(|&q| q == 0.0) {
            return (h, p);
        }
        let q = DMatrix::from_diagonal(&DVector::from_column_slice(&w.q));
        self.phi_power(n_steps);
        let markov: Vec<DVector<f64>> = (0..n_steps)
            .map(|i| &self.phi_pow[i] * &self.gamma)
            .collect();
        for k in 1..=n_steps {
            // Rows of S_u for e_k: column j < k is Φ^{k−1−j} Γ.
            let mut su = DMatrix::zeros(AUG_DIM, n_steps);
            for jj in 0..k {
                su.set_column(jj, &markov[k - 1 - jj]);
            }
            let free = self.phi_power(k) * e0;
            let qsu = &q * &su;
            h += su.transpose() * &qsu;
            p += qsu.transpose() * free;
        }
        (h, p)
    }
}

fn check_problem(
    e0: &DVector<f64>,
    n_steps: usize,
    u_ss: f64,
    w: &Weights,
    input_limit: Option<f64>,
) -> Result<(), DeadbeatError> {
    if e0.len() != AUG_DIM || e0.iter().any(|v| !v.is_finite()) || !u_ss.is_finite() {
        return Err(DeadbeatError::Config(
            "initial error must be 6 finite numbers and u_ss finite".into(),
        ));
    }
    if n_steps == 0 || n_steps > MAX_HORIZON {
        return Err(DeadbeatError::Config(format!(
            "horizon {n_steps}: must be 1..={MAX_HORIZON}"
        )));
    }
    if w.q.len() != AUG_DIM || w.q.iter().any(|q| !(q.is_finite() && *q >= 0.0)) {
        return Err(DeadbeatError::Config(
            "state weights: 6 finite numbers >= 0".into(),
        ));
    }
    if !(w.r.is_finite() && w.r > 0.0) {
        return Err(DeadbeatError::Config(format!(
            "input weight {}: must be finite and > 0",
            w.r
        )));
    }
    if let Some(l) = input_limit {
        if !(l.is_finite() && l > 0.0) {
            return Err(DeadbeatError::Config(format!(
                "input limit {l}: must be finite and > 0"
            )));
        }
    }
    Ok(())
}

/// Largest horizon accepted.
pub const MAX_HORIZON: usize = 400;

/// Solves the KKT system `[[H, Jᵀ], [J, 0]] [v; λ] = [−p; rhs]`.
fn kkt(
    h: &DMatrix<f64>,
    p: &DVector<f64>,
    j: &DMatrix<f64>,
    rhs: &DVector<f64>,
) -> Result<DVector<f64>, DeadbeatError> {
    let n = h.nrows();
    let m = j.nrows();
    let mut k = DMatrix::zeros(n + m, n + m);
    k.view_mut((0, 0), (n, n)).copy_from(h);
    k.view_mut((0, n), (n, m)).copy_from(&j.transpose());
    k.view_mut((n, 0), (m, n)).copy_from(j);
    let mut b = DVector::zeros(n + m);
    b.rows_mut(0, n).copy_from(&(-p));
    b.rows_mut(n, m).copy_from(rhs);
    let sol = k
        .full_piv_lu()
        .solve(&b)
        .ok_or(DeadbeatError::SingularJ(0.0))?;
    if sol.iter().any(|v| !v.is_finite()) {
        return Err(DeadbeatError::Numerical("KKT solution not finite".into()));
    }
    Ok(sol.rows(0, n).into_owned())
}

/// The bounded QP: min ½vᵀHv + pᵀv s.t. Jv = rhs, −lim ≤ v + u_ss ≤ lim (clarabel).
fn bounded_qp(
    h: &DMatrix<f64>,
    p: &DVector<f64>,
    j: &DMatrix<f64>,
    rhs: &DVector<f64>,
    u_ss: f64,
    lim: f64,
    n: usize,
) -> Result<DVector<f64>, DeadbeatError> {
    if u_ss.abs() >= lim {
        return Err(DeadbeatError::HorizonTooShort(format!(
            "steady input {u_ss} V is outside the bound {lim} V"
        )));
    }
    // P: upper triangle of H, column-major CSC.
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for c in 0..n {
        for r in 0..=c {
            if h[(r, c)] != 0.0 {
                rowval.push(r);
                nzval.push(h[(r, c)]);
            }
        }
        colptr.push(rowval.len());
    }
    let pm = CscMatrix::new(n, n, colptr, rowval, nzval);
    // A = [J; I; −I], b = [rhs; lim − u_ss; lim + u_ss].
    let m = j.nrows();
    let rows = m + 2 * n;
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for c in 0..n {
        for r in 0..m {
            rowval.push(r);
            nzval.push(j[(r, c)]);
        }
        rowval.push(m + c);
        nzval.push(1.0);
        rowval.push(m + n + c);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    let am = CscMatrix::new(rows, n, colptr, rowval, nzval);
    let mut b: Vec<f64> = rhs.iter().copied().collect();
    b.extend(std::iter::repeat_n(lim - u_ss, n));
    b.extend(std::iter::repeat_n(lim + u_ss, n));
    let cones = [
        SupportedConeT::ZeroConeT(m),
        SupportedConeT::NonnegativeConeT(2 * n),
    ];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .map_err(|e| DeadbeatError::Numerical(format!("clarabel settings: {e}")))?;
    let mut solver = DefaultSolver::new(&pm, p.as_slice(), &am, &b, &cones, settings)
        .map_err(|e| DeadbeatError::Numerical(format!("clarabel setup: {e}")))?;
    solver.solve();
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            return Err(DeadbeatError::HorizonTooShort(format!(
                "|u| <= {lim} V cannot reach the target in {n} samples"
            )))
        }
        s => {
            return Err(DeadbeatError::Numerical(format!(
                "clarabel: {s:?} after {} iterations",
                sol.iterations
            )))
        }
    }
    // Clip the interior-point solution onto the box (it may overshoot by ~1e-10).
    let v = DVector::from_iterator(n, sol.x.iter().map(|v| (v + u_ss).clamp(-lim, lim) - u_ss));
    Ok(v)
}

/// Evaluates ‖e(t)‖ between samples: the continuous-time deviation at
/// `points` equally spaced instants in each of `samples` periods after the
/// start, with the given input sequence (v_k = u_k − u_ss, then 0), by the
/// exact exponential. Returns `(t, ‖e(t)‖₂)` pairs. Used by the tests and
/// the design report.
pub fn continuous_error(
    aug: &Augmented,
    e0: &DVector<f64>,
    seq: &Sequence,
    samples: usize,
    points: usize,
) -> Result<Vec<(f64, f64)>, DeadbeatError> {
    let t = aug.params.period;
    let points = points.max(1);
    let mut e = e0.clone();
    let mut out = vec![(0.0, e.norm())];
    match aug.digital {
        None => {
            let dt = t / points as f64;
            let (pd, gd) = zoh(&aug.f, &aug.g, dt)?;
            let gd = gd.column(0).into_owned();
            for k in 0..samples {
                let v = seq.u.get(k).map_or(0.0, |u| u - seq.u_ss);
                for i in 1..=points {
                    e = &pd * &e + &gd * v;
                    out.push((k as f64 * t + i as f64 * dt, e.norm()));
                }
            }
        }
        Some(h) => {
            // Within a tick: plant with V held, filter driven by v, both exact.
            let ticks = (t / h).round() as usize;
            let (a, b) = aug.open_loop();
            let mut fc = DMatrix::zeros(AUG_DIM, AUG_DIM);
            fc.view_mut((0, 0), (4, 4)).copy_from(&a);
            fc.view_mut((FILTER_W, FILTER_W), (2, 2))
                .copy_from(&aug.f.view((FILTER_W, FILTER_W), (2, 2)));
            let mut gc = DMatrix::zeros(AUG_DIM, 2);
            gc.view_mut((0, 0), (4, 1)).copy_from(&b);
            gc[(FILTER_RATE, 1)] = aug.params.omega_n;
            let sub = points.div_ceil(ticks).max(1);
            let dt = h / sub as f64;
            let (pd, gd) = zoh(&fc, &gc, dt)?;
            for k in 0..samples {
                let v = seq.u.get(k).map_or(0.0, |u| u - seq.u_ss);
                for j in 0..ticks {
                    // Deviation voltage held over the tick.
                    let dv = -(aug.k.columns(0, PLANT_DIM) * e.rows(0, PLANT_DIM))[0] + e[FILTER_W];
                    let inp = DVector::from_vec(vec![dv, v]);
                    for i in 1..=sub {
                        e = &pd * &e + &gd * &inp;
                        out.push(((k * ticks + j) as f64 * h + i as f64 * dt, e.norm()));
                    }
                }
            }
        }
    }
    Ok(out)
}

/// e^{Fτ} for documentation checks.
pub fn transition(aug: &Augmented, tau: f64) -> Result<DMatrix<f64>, DeadbeatError> {
    Ok(expm(&(&aug.f * tau))?)
}

/// `a > b`, false when either is NaN (so `!gt(..)` rejects NaN).
fn gt(a: f64, b: f64) -> bool {
    a > b
}

/// `a <= b`, false when either is NaN.
fn le(a: f64, b: f64) -> bool {
    a <= b
}
