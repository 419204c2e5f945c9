//! Rotary (Furuta) inverted pendulum driven by a DC motor (paper 2: Kim, Kim,
//! Lee; docs/model.md), rig files for it, energy and linearisation.
//!
//! ## Coordinates and state
//!
//! * `θ` \[rad\]: arm angle about the (vertical) motor axis, positive
//!   counter-clockwise seen from above; multi-turn (not wrapped).
//! * `α` \[rad\]: pendulum angle from the **upward** vertical, in the plane
//!   perpendicular to the arm; α = 0 upright (unstable), α = ±π hanging. A
//!   positive α leans the pendulum towards the arm's direction of positive
//!   motion: the point at distance s along the pendulum is at
//!   `L_r e_r(θ) + s sin α e_t(θ) + s cos α e_z` with `e_r = (cos θ, sin θ, 0)`,
//!   `e_t = (−sin θ, cos θ, 0)`. So a positive arm acceleration makes the
//!   pendulum fall back (α̈ < 0 near upright).
//! * State `x = [θ, α, θ̇, α̇]` in rad, rad, rad/s, rad/s (length 4).
//! * Input: motor voltage `V` \[V\]; the motor torque on the arm is
//!   `τ = k_t (V − k_m θ̇) / R_m` [N m] (armature inductance neglected).
//!
//! ## Equations of motion (full Furuta model, slender pendulum)
//!
//! With `Ĵ_p = J_p + m_p l_p²` (pendulum about its pivot, axial inertia
//! neglected), `J_0 = J_r + J_h + J_m + m_p L_r²`, `s = sin α`, `c = cos α`:
//!
//! ```text
//! (J_0 + Ĵ_p s²) θ̈ + m_p l_p L_r c α̈ = τ − D_r θ̇ − 2 Ĵ_p s c θ̇ α̇ + m_p l_p L_r s α̇²
//! m_p l_p L_r c θ̈ + Ĵ_p α̈            = −D_p α̇ + Ĵ_p s c θ̇² + m_p g l_p s
//! ```
//!
//! from the Lagrangian `T − V` with
//! `T = ½ (J_0 + Ĵ_p s²) θ̇² + m_p l_p L_r c θ̇ α̇ + ½ Ĵ_p α̇²`,
//! `V = m_p g l_p c` (Cazzolato & Prime's model with the principal inertias
//! of a slender rod).

use std::path::Path;

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::rig::RigError;

/// The rotary rig files shipped with the crate, embedded as text.
pub mod builtin {
    /// `rigs/rotary-qube2.yaml`: a QUBE-Servo 2 class rig with paper 2's encoders.
    pub const ROTARY_QUBE2: &str = include_str!("../rigs/rotary-qube2.yaml");
}

/// Index of θ (arm angle) in the state.
pub const ARM: usize = 0;
/// Index of α (pendulum angle from upright) in the state.
pub const PENDULUM: usize = 1;
/// Index of θ̇ in the state.
pub const ARM_RATE: usize = 2;
/// Index of α̇ in the state.
pub const PENDULUM_RATE: usize = 3;
/// State dimension (θ, α, θ̇, α̇).
pub const STATE_DIM: usize = 4;

/// DC motor parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// R_m, terminal resistance \[Ω\], > 0.
    pub resistance: f64,
    /// k_t, torque constant [N m/A], > 0.
    pub torque_constant: f64,
    /// k_m, back-EMF constant [V s/rad], ≥ 0.
    pub back_emf_constant: f64,
    /// J_m, rotor inertia [kg m²], ≥ 0.
    pub rotor_inertia: f64,
    /// Largest |V| the amplifier delivers \[V\], > 0.
    pub voltage_limit: f64,
}

/// Arm (rotary link) parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmParams {
    /// L_r, motor axis to the pendulum pivot \[m\], > 0.
    pub length: f64,
    /// m_r \[kg\] (documentation; it enters only through `inertia`), ≥ 0.
    pub mass: f64,
    /// J_r, arm inertia about the motor axis [kg m²], ≥ 0.
    pub inertia: f64,
    /// J_h, hub inertia about the motor axis [kg m²], ≥ 0.
    pub hub_inertia: f64,
    /// D_r, viscous damping on θ̇ [N m s/rad], ≥ 0.
    pub damping: f64,
}

/// Pendulum parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PendulumParams {
    /// L_p, total length \[m\], > 0 (documentation and plots).
    pub length: f64,
    /// m_p \[kg\], > 0.
    pub mass: f64,
    /// l_p, pivot to centre of mass \[m\], > 0.
    pub com: f64,
    /// J_p, inertia about the centre of mass (perpendicular axes) [kg m²], ≥ 0.
    pub inertia: f64,
    /// D_p, viscous damping on α̇ [N m s/rad], ≥ 0.
    pub damping: f64,
}

/// Encoder resolutions of the rotary rig.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotarySensors {
    /// Arm encoder [counts/rev] (pulses/rev × 4 in quadrature), > 0.
    pub arm_counts_per_rev: u32,
    /// Pendulum encoder [counts/rev], > 0.
    pub pendulum_counts_per_rev: u32,
}

/// A rotary pendulum rig file (`rigs/rotary-qube2.yaml`). All SI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotaryRig {
    /// Human-readable name.
    pub name: String,
    /// g [m/s²], > 0.
    pub gravity: f64,
    /// DC motor.
    pub motor: MotorParams,
    /// Arm.
    pub arm: ArmParams,
    /// Pendulum.
    pub pendulum: PendulumParams,
    /// Encoders.
    pub sensors: RotarySensors,
}

impl RotaryRig {
    /// Parses and validates a rotary rig from YAML text.
    pub fn from_yaml_str(text: &str) -> Result<Self, RigError> {
        Self::parse(text, "<string>")
    }

    /// Reads, parses and validates a rotary rig file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, RigError> {
        let p = path.as_ref().display().to_string();
        let text = std::fs::read_to_string(path.as_ref()).map_err(|error| RigError::Io {
            path: p.clone(),
            error,
        })?;
        Self::parse(&text, &p)
    }

    /// The shipped QUBE-Servo 2 class rig.
    pub fn qube2() -> Self {
        // The embedded file is checked by a test; a failure here is a build defect.
        Self::from_yaml_str(builtin::ROTARY_QUBE2).unwrap_or_else(|_| Self::fallback())
    }

    fn fallback() -> Self {
        RotaryRig {
            name: "rotary-qube2".into(),
            gravity: 9.81,
            motor: MotorParams {
                resistance: 8.4,
                torque_constant: 0.042,
                back_emf_constant: 0.042,
                rotor_inertia: 4.0e-6,
                voltage_limit: 10.0,
            },
            arm: ArmParams {
                length: 0.085,
                mass: 0.095,
                inertia: 5.7198e-5,
                hub_inertia: 6.5e-7,
                damping: 0.0015,
            },
            pendulum: PendulumParams {
                length: 0.129,
                mass: 0.024,
                com: 0.0645,
                inertia: 3.3282e-5,
                damping: 0.00005,
            },
            sensors: RotarySensors {
                arm_counts_per_rev: 8000,
                pendulum_counts_per_rev: 4096,
            },
        }
    }

    fn parse(text: &str, path: &str) -> Result<Self, RigError> {
        let rig: RotaryRig = serde_yaml_ng::from_str(text).map_err(|e| RigError::Parse {
            path: path.to_string(),
            message: e.to_string(),
        })?;
        rig.validate().map_err(|message| RigError::Invalid {
            path: path.to_string(),
            message,
        })?;
        Ok(rig)
    }

    /// Checks every number: finite, and positive or non-negative as documented.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |n: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{n} = {v}: must be finite and > 0"))
            }
        };
        let nonneg = |n: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{n} = {v}: must be finite and >= 0"))
            }
        };
        pos("gravity", self.gravity)?;
        pos("motor.resistance", self.motor.resistance)?;
        pos("motor.torque_constant", self.motor.torque_constant)?;
        nonneg("motor.back_emf_constant", self.motor.back_emf_constant)?;
        nonneg("motor.rotor_inertia", self.motor.rotor_inertia)?;
        pos("motor.voltage_limit", self.motor.voltage_limit)?;
        pos("arm.length", self.arm.length)?;
        nonneg("arm.mass", self.arm.mass)?;
        nonneg("arm.inertia", self.arm.inertia)?;
        nonneg("arm.hub_inertia", self.arm.hub_inertia)?;
        nonneg("arm.damping", self.arm.damping)?;
        pos("pendulum.length", self.pendulum.length)?;
        pos("pendulum.mass", self.pendulum.mass)?;
        pos("pendulum.com", self.pendulum.com)?;
        nonneg("pendulum.inertia", self.pendulum.inertia)?;
        nonneg("pendulum.damping", self.pendulum.damping)?;
        if self.sensors.arm_counts_per_rev == 0 || self.sensors.pendulum_counts_per_rev == 0 {
            return Err("sensors: counts per rev must be > 0".into());
        }
        Ok(())
    }
}

/// Errors of the rotary model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RotaryError {
    /// The rig's numbers are out of range.
    #[error("rotary rig: {0}")]
    Rig(String),
    /// A vector of the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    WrongLength {
        /// Which argument.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A non-finite state or input.
    #[error("{0} is not finite")]
    NotFinite(&'static str),
    /// The mass matrix is singular (cannot happen for a valid rig).
    #[error("singular mass matrix")]
    Singular,
}

/// The rotary pendulum model: derived constants of a [`RotaryRig`].
#[derive(Debug, Clone, PartialEq)]
pub struct RotaryPendulum {
    rig: RotaryRig,
    /// J_0 = J_r + J_h + J_m + m_p L_r² [kg m²].
    j0: f64,
    /// Ĵ_p = J_p + m_p l_p² [kg m²].
    jp: f64,
    /// m_p l_p L_r [kg m²].
    coupling: f64,
    /// m_p g l_p [N m].
    gravity_torque: f64,
}

impl RotaryPendulum {
    /// The model of a validated rig (validated again here).
    pub fn new(rig: &RotaryRig) -> Result<Self, RotaryError> {
        rig.validate().map_err(RotaryError::Rig)?;
        let (a, p, m) = (&rig.arm, &rig.pendulum, &rig.motor);
        Ok(RotaryPendulum {
            j0: a.inertia + a.hub_inertia + m.rotor_inertia + p.mass * a.length * a.length,
            jp: p.inertia + p.mass * p.com * p.com,
            coupling: p.mass * p.com * a.length,
            gravity_torque: p.mass * rig.gravity * p.com,
            rig: rig.clone(),
        })
    }

    /// The rig.
    pub fn rig(&self) -> &RotaryRig {
        &self.rig
    }

    /// Forward kinematics at arm angle `theta` and pendulum angle `alpha` \[rad\] (the
    /// coordinates of the module doc): the pendulum pivot (end of the arm) and the pendulum's
    /// far end, as `[x, y, z]` \[m\] in the base frame (origin on the motor axis at the arm's
    /// height, z up, θ = 0 along x). The one place this geometry is written.
    pub fn points(&self, theta: f64, alpha: f64) -> [[f64; 3]; 2] {
        let (st, ct) = theta.sin_cos();
        let (sa, ca) = alpha.sin_cos();
        let (lr, lp) = (self.rig.arm.length, self.rig.pendulum.length);
        let pivot = [lr * ct, lr * st, 0.0];
        // L_r e_r + L_p sin α e_t + L_p cos α e_z.
        let end = [pivot[0] - lp * sa * st, pivot[1] + lp * sa * ct, lp * ca];
        [pivot, end]
    }

    /// Ĵ_p, pendulum inertia about its pivot [kg m²].
    pub fn pendulum_pivot_inertia(&self) -> f64 {
        self.jp
    }

    /// m_p g l_p [N m]: the pendulum's largest gravity torque.
    pub fn gravity_torque(&self) -> f64 {
        self.gravity_torque
    }

    /// m_p l_p L_r [kg m²]: the arm–pendulum coupling.
    pub fn coupling(&self) -> f64 {
        self.coupling
    }

    /// J_0 = J_r + J_h + J_m + m_p L_r² [kg m²]: the arm-side inertia at α = 0.
    pub fn arm_inertia(&self) -> f64 {
        self.j0
    }

    /// Motor torque τ = k_t (V − k_m θ̇)/R_m [N m] for voltage `v` \[V\] at arm rate
    /// `arm_rate` [rad/s]. No saturation here (the caller clamps V).
    pub fn motor_torque(&self, v: f64, arm_rate: f64) -> f64 {
        let m = &self.rig.motor;
        m.torque_constant * (v - m.back_emf_constant * arm_rate) / m.resistance
    }

    /// Mass matrix M(α) (2×2, rows/columns θ, α) [kg m²].
    pub fn mass_matrix(&self, alpha: f64) -> Matrix2<f64> {
        let (s, c) = alpha.sin_cos();
        Matrix2::new(
            self.j0 + self.jp * s * s,
            self.coupling * c,
            self.coupling * c,
            self.jp,
        )
    }

    /// `ẋ` for state `x = [θ, α, θ̇, α̇]` and arm torque `tau` [N m] (the motor
    /// equation bypassed; damping included). Non-finite input gives an error.
    pub fn derivative_torque(&self, x: &[f64], tau: f64) -> Result<[f64; 4], RotaryError> {
        if x.len() != STATE_DIM {
            return Err(RotaryError::WrongLength {
                what: "x",
                expected: STATE_DIM,
                got: x.len(),
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(RotaryError::NotFinite("x"));
        }
        if !tau.is_finite() {
            return Err(RotaryError::NotFinite("torque"));
        }
        let (alpha, td, ad) = (x[PENDULUM], x[ARM_RATE], x[PENDULUM_RATE]);
        let (s, c) = alpha.sin_cos();
        let f = Vector2::new(
            tau - self.rig.arm.damping * td - 2.0 * self.jp * s * c * td * ad
                + self.coupling * s * ad * ad,
            -self.rig.pendulum.damping * ad + self.jp * s * c * td * td + self.gravity_torque * s,
        );
        let acc = self
            .mass_matrix(alpha)
            .try_inverse()
            .ok_or(RotaryError::Singular)?
            * f;
        Ok([td, ad, acc[0], acc[1]])
    }

    /// `ẋ` for state `x` and motor voltage `v` \[V\] (no clamping).
    pub fn derivative(&self, x: &[f64], v: f64) -> Result<[f64; 4], RotaryError> {
        if !v.is_finite() {
            return Err(RotaryError::NotFinite("voltage"));
        }
        let td = x.get(ARM_RATE).copied().unwrap_or(0.0);
        self.derivative_torque(x, self.motor_torque(v, td))
    }

    /// Computed torque: the arm torque τ [N m] that gives the arm the
    /// acceleration `arm_accel` [rad/s²] at state `x` (the pendulum's reaction,
    /// Coriolis terms and damping compensated), from the two equations of
    /// motion with α̈ eliminated. NaN for a bad state.
    pub fn torque_for_arm_accel(&self, x: &[f64], arm_accel: f64) -> f64 {
        if x.len() != STATE_DIM {
            return f64::NAN;
        }
        let (alpha, td, ad) = (x[PENDULUM], x[ARM_RATE], x[PENDULUM_RATE]);
        let (s, c) = alpha.sin_cos();
        let m = self.mass_matrix(alpha);
        let h1 = -self.rig.arm.damping * td - 2.0 * self.jp * s * c * td * ad
            + self.coupling * s * ad * ad;
        let h2 =
            -self.rig.pendulum.damping * ad + self.jp * s * c * td * td + self.gravity_torque * s;
        let alpha_acc = (h2 - m[(1, 0)] * arm_accel) / m[(1, 1)];
        m[(0, 0)] * arm_accel + m[(0, 1)] * alpha_acc - h1
    }

    /// The voltage \[V\] that produces arm torque `tau` [N m] at arm rate
    /// `arm_rate` [rad/s] (inverse of [`Self::motor_torque`]; no clamping).
    pub fn voltage_for_torque(&self, tau: f64, arm_rate: f64) -> f64 {
        let m = &self.rig.motor;
        m.resistance * tau / m.torque_constant + m.back_emf_constant * arm_rate
    }

    /// Total mechanical energy T + V [J], potential zero at the pivot height
    /// (so upright at rest is `m_p g l_p`, hanging at rest `−m_p g l_p`).
    /// NaN for a state of the wrong length.
    pub fn energy(&self, x: &[f64]) -> f64 {
        if x.len() != STATE_DIM {
            return f64::NAN;
        }
        let (s, c) = x[PENDULUM].sin_cos();
        let (td, ad) = (x[ARM_RATE], x[PENDULUM_RATE]);
        0.5 * (self.j0 + self.jp * s * s) * td * td
            + self.coupling * c * td * ad
            + 0.5 * self.jp * ad * ad
            + self.gravity_torque * c
    }

    /// Power into the mechanism [W] at state `x` with arm torque `tau`:
    /// `τ θ̇ − D_r θ̇² − D_p α̇²` (= dE/dt along the solution).
    pub fn power(&self, x: &[f64], tau: f64) -> f64 {
        if x.len() != STATE_DIM {
            return f64::NAN;
        }
        let (td, ad) = (x[ARM_RATE], x[PENDULUM_RATE]);
        tau * td - self.rig.arm.damping * td * td - self.rig.pendulum.damping * ad * ad
    }

    /// Energy of the pendulum alone relative to upright at rest [J], as used by
    /// the Åström–Furuta swing-up: `½ Ĵ_p α̇² + m_p g l_p (cos α − 1)`; 0 upright
    /// at rest, `−2 m_p g l_p` hanging at rest.
    pub fn pendulum_energy(&self, alpha: f64, alpha_rate: f64) -> f64 {
        0.5 * self.jp * alpha_rate * alpha_rate + self.gravity_torque * (alpha.cos() - 1.0)
    }

    /// Analytic linearisation `(A, B)` (A 4×4, B 4×1, input V in volts) about
    /// the equilibrium at rest with pendulum angle `alpha_eq` (0 upright or π
    /// hanging; any arm angle). Motor back-EMF and damping included. Other
    /// angles are not equilibria: error.
    pub fn linearize(&self, alpha_eq: f64) -> Result<(DMatrix<f64>, DMatrix<f64>), RotaryError> {
        if !alpha_eq.is_finite() {
            return Err(RotaryError::NotFinite("alpha_eq"));
        }
        if alpha_eq.sin().abs() > 1e-12 {
            return Err(RotaryError::Rig(format!(
                "alpha = {alpha_eq} is not an equilibrium (0 or pi)"
            )));
        }
        let c = alpha_eq.cos();
        let minv = self
            .mass_matrix(alpha_eq)
            .try_inverse()
            .ok_or(RotaryError::Singular)?;
        let m = &self.rig.motor;
        // Generalised forces, linearised: ∂f/∂q (only the gravity term), ∂f/∂q̇.
        let kq = Matrix2::new(0.0, 0.0, 0.0, self.gravity_torque * c);
        let back_emf = m.torque_constant * m.back_emf_constant / m.resistance;
        let kd = Matrix2::new(
            -self.rig.arm.damping - back_emf,
            0.0,
            0.0,
            -self.rig.pendulum.damping,
        );
        let aq = minv * kq;
        let ad = minv * kd;
        let bu = minv * Vector2::new(m.torque_constant / m.resistance, 0.0);
        let mut a = DMatrix::zeros(4, 4);
        a[(0, 2)] = 1.0;
        a[(1, 3)] = 1.0;
        for i in 0..2 {
            for j in 0..2 {
                a[(2 + i, j)] = aq[(i, j)];
                a[(2 + i, 2 + j)] = ad[(i, j)];
            }
        }
        let mut b = DMatrix::zeros(4, 1);
        b[(2, 0)] = bu[0];
        b[(3, 0)] = bu[1];
        Ok((a, b))
    }

    /// Central finite-difference Jacobians `(∂ẋ/∂x, ∂ẋ/∂V)` at any `(x, v)`
    /// (steps `1e-6·max(1, |·|)`): the independent check of [`Self::linearize`].
    pub fn jacobian_fd(
        &self,
        x: &[f64],
        v: f64,
    ) -> Result<(DMatrix<f64>, DMatrix<f64>), RotaryError> {
        let mut a = DMatrix::zeros(4, 4);
        let mut xp = DVector::from_column_slice(x);
        for j in 0..STATE_DIM {
            let h = 1e-6 * xp[j].abs().max(1.0);
            let x0 = xp[j];
            xp[j] = x0 + h;
            let fp = self.derivative(xp.as_slice(), v)?;
            xp[j] = x0 - h;
            let fm = self.derivative(xp.as_slice(), v)?;
            xp[j] = x0;
            for i in 0..STATE_DIM {
                a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
        let h = 1e-6 * v.abs().max(1.0);
        let fp = self.derivative(x, v + h)?;
        let fm = self.derivative(x, v - h)?;
        let b = DMatrix::from_fn(4, 1, |i, _| (fp[i] - fm[i]) / (2.0 * h));
        Ok((a, b))
    }

    /// One classic RK4 step [s] of the state with voltage `v` held (ZOH).
    pub fn rk4_step(&self, x: &[f64], v: f64, dt: f64) -> Result<[f64; 4], RotaryError> {
        let x0: &[f64; STATE_DIM] = match x.first_chunk() {
            Some(x0) if x.len() == STATE_DIM => x0,
            _ => {
                return Err(RotaryError::WrongLength {
                    what: "x",
                    expected: STATE_DIM,
                    got: x.len(),
                })
            }
        };
        let mut out = *x0;
        crate::integrate::rk4(
            |x, k| {
                *k = self.derivative(x, v)?;
                Ok(())
            },
            x0,
            STATE_DIM,
            dt,
            &mut out,
        )?;
        Ok(out)
    }
}

/// Whether a rig file's YAML text describes a rotary rig (it has a top-level
/// `motor` mapping) rather than a cart pendulum: how the nodes pick the model
/// from `--rig FILE`. Text that is not YAML is not rotary.
pub fn is_rotary_rig_text(text: &str) -> bool {
    serde_yaml_ng::from_str::<serde_yaml_ng::Value>(text)
        .ok()
        .and_then(|v| v.get("motor").map(|m| m.is_mapping()))
        .unwrap_or(false)
}

/// [`is_rotary_rig_text`] of a file (false if it cannot be read).
pub fn is_rotary_rig_file(path: impl AsRef<Path>) -> bool {
    std::fs::read_to_string(path).is_ok_and(|t| is_rotary_rig_text(&t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::{dopri5_at, Dopri5Options};

    fn model() -> RotaryPendulum {
        RotaryPendulum::new(&RotaryRig::from_yaml_str(builtin::ROTARY_QUBE2).unwrap()).unwrap()
    }

    #[test]
    fn shipped_rig_parses_and_matches_spec_numbers() {
        let r = RotaryRig::from_yaml_str(builtin::ROTARY_QUBE2).unwrap();
        assert_eq!(r, RotaryRig::fallback());
        assert_eq!(r.motor.resistance, 8.4);
        assert_eq!(r.pendulum.mass, 0.024);
        assert_eq!(r.sensors.arm_counts_per_rev, 8000);
        assert_eq!(r.sensors.pendulum_counts_per_rev, 4096);
        // J_r = m_r L_r^2 / 12 and J_p = m_p L_p^2 / 12 (thin rods), to the 5 digits given.
        assert!((r.arm.inertia - r.arm.mass * r.arm.length.powi(2) / 12.0).abs() < 1e-9);
        assert!(
            (r.pendulum.inertia - r.pendulum.mass * r.pendulum.length.powi(2) / 12.0).abs() < 1e-9
        );
    }

    #[test]
    fn bad_rigs_are_refused() {
        let text = builtin::ROTARY_QUBE2.replace("resistance: 8.4", "resistance: -8.4");
        assert!(matches!(
            RotaryRig::from_yaml_str(&text),
            Err(RigError::Invalid { .. })
        ));
        let text = builtin::ROTARY_QUBE2.replace("gravity: 9.81", "gravity: .nan");
        assert!(RotaryRig::from_yaml_str(&text).is_err());
        let text = builtin::ROTARY_QUBE2.replace("name:", "colour: red\nname:");
        assert!(matches!(
            RotaryRig::from_yaml_str(&text),
            Err(RigError::Parse { .. })
        ));
        let m = model();
        assert!(m.derivative(&[0.0; 3], 0.0).is_err());
        assert!(m.derivative(&[0.0, f64::NAN, 0.0, 0.0], 0.0).is_err());
        assert!(m.derivative(&[0.0; 4], f64::INFINITY).is_err());
        assert!(m.linearize(1.0).is_err());
        assert!(m.energy(&[0.0; 2]).is_nan());
    }

    /// No damping, no torque: the energy is conserved along a large swing with
    /// the arm spinning (dopri5 at rtol 1e-12). Tolerance: 1e-9 relative to the
    /// energy scale m_p g l_p over 5 s.
    #[test]
    fn energy_is_conserved_without_damping_or_input() {
        let mut rig = RotaryRig::qube2();
        rig.arm.damping = 0.0;
        rig.pendulum.damping = 0.0;
        let m = RotaryPendulum::new(&rig).unwrap();
        let x0 = DVector::from_vec(vec![0.3, 2.5, 4.0, -3.0]);
        let e0 = m.energy(x0.as_slice());
        let times: Vec<f64> = (1..=50).map(|i| i as f64 * 0.1).collect();
        let opts = Dopri5Options {
            rtol: 1e-12,
            atol: 1e-14,
            ..Dopri5Options::default()
        };
        let out = dopri5_at(
            |_, x| DVector::from_row_slice(&m.derivative_torque(x.as_slice(), 0.0).unwrap()),
            0.0,
            &x0,
            &times,
            &opts,
        )
        .unwrap();
        let scale = m.gravity_torque();
        let mut worst: f64 = 0.0;
        for x in &out.states {
            worst = worst.max((m.energy(x.as_slice()) - e0).abs() / scale);
        }
        assert!(worst < 1e-9, "energy drift {worst:e} of m g l");
        // The motion is not trivial: the pendulum swings through large angles.
        assert!(out.states.iter().any(|x| (x[1] - 2.5).abs() > 1.0));
    }

    /// With damping and the motor, dE/dt (from the gradient of E along ẋ, by
    /// central differences in time) equals the power τθ̇ − D_r θ̇² − D_p α̇².
    #[test]
    fn energy_rate_equals_power() {
        let m = model();
        for (x, v) in [
            ([0.1, 0.4, 2.0, -5.0], 3.0),
            ([1.0, -2.9, -7.0, 9.0], -6.0),
            ([0.0, 1.5, 0.5, 0.1], 10.0),
        ] {
            let h = 1e-5;
            let xp = m.rk4_step(&x, v, h).unwrap();
            let xm = m.rk4_step(&x, v, -h).unwrap();
            let de = (m.energy(&xp) - m.energy(&xm)) / (2.0 * h);
            let p = m.power(&x, m.motor_torque(v, x[2]));
            assert!(
                (de - p).abs() < 1e-7 * (1.0 + p.abs()),
                "dE/dt {de} vs P {p}"
            );
        }
    }

    /// Analytic A, B at upright and hanging equal central differences of the
    /// nonlinear ẋ to 1e-6 relative (FD truncation ~h² with h = 1e-6).
    #[test]
    fn linearisation_matches_finite_differences() {
        let m = model();
        for alpha in [0.0, std::f64::consts::PI] {
            for theta in [0.0, 1.3] {
                let (a, b) = m.linearize(alpha).unwrap();
                let (af, bf) = m.jacobian_fd(&[theta, alpha, 0.0, 0.0], 0.0).unwrap();
                let scale = a.abs().max().max(1.0);
                assert!((&a - &af).abs().max() < 1e-6 * scale, "A {a} vs {af}");
                assert!(
                    (&b - &bf).abs().max() < 1e-6 * b.abs().max(),
                    "B {b} vs {bf}"
                );
            }
        }
        // Upright is unstable (one real eigenvalue > 0), hanging is stable.
        let (a, _) = m.linearize(0.0).unwrap();
        let ev = a.complex_eigenvalues();
        assert!(ev.iter().any(|e| e.re > 1.0), "{ev}");
        let (a, _) = m.linearize(std::f64::consts::PI).unwrap();
        assert!(a.complex_eigenvalues().iter().all(|e| e.re <= 1e-9));
    }

    /// Sign conventions: positive V spins the arm positive; a positive arm
    /// acceleration makes the upright pendulum fall back (α̈ < 0).
    #[test]
    fn sign_conventions() {
        let m = model();
        let d = m.derivative(&[0.0; 4], 5.0).unwrap();
        assert!(d[2] > 0.0 && d[3] < 0.0);
        // Small-angle pendulum frequency hanging ≈ sqrt(m g l / Ĵ_p) with a fixed arm.
        let w2 = m.gravity_torque() / m.pendulum_pivot_inertia();
        assert!((w2 - 9.81 * 0.0645 / (0.129f64.powi(2) / 3.0)).abs() < 1e-9);
    }

    /// The computed torque realises the requested arm acceleration exactly
    /// (through the full nonlinear ẋ), to 1e-9 relative.
    #[test]
    fn computed_torque_gives_the_arm_acceleration() {
        let m = model();
        for (x, a) in [
            ([0.0, 2.0, 5.0, -3.0], 50.0),
            ([1.0, -0.3, -2.0, 8.0], -120.0),
        ] {
            let tau = m.torque_for_arm_accel(&x, a);
            let d = m.derivative_torque(&x, tau).unwrap();
            assert!((d[2] - a).abs() < 1e-9 * a.abs(), "{} vs {a}", d[2]);
            let v = m.voltage_for_torque(tau, x[2]);
            assert!((m.motor_torque(v, x[2]) - tau).abs() < 1e-12);
        }
    }

    #[test]
    fn rig_kind_is_detected() {
        assert!(is_rotary_rig_text(builtin::ROTARY_QUBE2));
        assert!(!is_rotary_rig_text(crate::rig::builtin::SINGLE));
        assert!(!is_rotary_rig_text("motor: 3"));
        assert!(!is_rotary_rig_text(": not yaml ["));
    }
}
