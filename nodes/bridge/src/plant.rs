//! The virtual unit's plant: the cart pendulum driven through the real drive chain instead of a
//! prescribed acceleration.
//!
//! ## Drive chain (BLDC with PWM/Dir, paper 1 Fig. 5 and 11)
//!
//! `duty d ∈ [−1, 1]` (sign = direction) → mean winding voltage `V = d · V_bus` (synchronous
//! 6-step PWM) → winding current `i = (V − K_e ω) / R`, clamped to ±`current_limit_a` (the
//! DRV8301's cycle-by-cycle current limit; the electrical time constant L/R ≈ 0.1–0.3 ms of this
//! motor class is below one 1 kHz tick and is neglected) → torque `τ = K_t i` (SI: K_e = K_t)
//! → timing-belt pulley of radius r: belt force `F = τ / r`, motor speed `ω = ẏ / r`, rotor
//! inertia reflected as a mass `J / r²` → cart of mass M with Coulomb (smoothed by tanh over
//! `coulomb_smoothing_m_s`) and viscous friction, and the links' reaction. With the outputs
//! disabled (disarmed or watchdog tripped) the driver's gates are off: i = 0, the cart coasts.
//!
//! ## Cart force balance with the links' reaction
//!
//! Only the model's public API is used. The links' horizontal momentum is
//! `p = (Σm) ẏ + Σ b_i cos φ_i φ̇_i`, `b_i = m_i l_i + L_i Σ_{k>i} m_k`, φ the absolute angles, so
//!
//! `(M + J/r² + Σm) ÿ + Σ b_i cos φ_i φ̈_i(ÿ) = F − F_friction + Σ b_i sin φ_i φ̇_i²`.
//!
//! θ̈ is affine in ÿ: `θ̈(ÿ) = θ̈(0) + ÿ (θ̈(1) − θ̈(0))` from
//! [`CartPendulum::derivative_into`] at u = 0 and u = 1; φ̈ are its running sums. That makes
//! the balance linear in ÿ, solved every RK4 stage. The coefficient of ÿ is the effective mass
//! of cart + links (a Schur complement of the positive-definite mass matrix), > 0.
//!
//! ## Defaults: an 80 W-class BLDC (paper 1 uses an 80 W BLDC with a BOOSTXL-DRV8301)
//!
//! 24 V bus; K_t = 0.07 N·m/A; R = 0.6 Ω (line to line); rotor J = 2.4·10⁻⁵ kg·m²; current limit
//! 10 A (the DRV8301 board's continuous rating); 20-tooth GT2 pulley, r = 40 mm / 2π = 6.37 mm
//! (the rig file's 100 000 counts/m on a 4000-count motor encoder); cart 0.8 kg (not given in
//! the paper: a 3D-printed cart with encoder and V-slot wheels); friction 1.5 N Coulomb +
//! 3 N·s/m viscous. These give a no-load speed of V_bus/K_e · r = 2.18 m/s (rail limit 2 m/s)
//! and a current-limited acceleration of about 57 m/s² with the links at rest (controller limit
//! 30 m/s²). Typical 57-mm 80 W BLDCs: 24 V, 3000 rpm, 0.25 N·m rated, 0.75 N·m peak.

use pendulum_model::{CartPendulum, Rig};

/// Parameters of the drive chain and the cart. SI units throughout.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveChain {
    /// DC bus voltage \[V\].
    pub bus_voltage_v: f64,
    /// Winding resistance, line to line \[Ω\].
    pub resistance_ohm: f64,
    /// Torque constant K_t \[N·m/A\] (= back-EMF constant K_e \[V·s/rad\]).
    pub torque_constant_nm_per_a: f64,
    /// Driver current limit \[A\].
    pub current_limit_a: f64,
    /// Rotor inertia \[kg·m²\].
    pub rotor_inertia_kgm2: f64,
    /// Belt pulley pitch radius \[m\].
    pub pulley_radius_m: f64,
    /// Cart mass without the links \[kg\].
    pub cart_mass_kg: f64,
    /// Coulomb friction of the cart on the rail \[N\].
    pub coulomb_friction_n: f64,
    /// Velocity over which the Coulomb friction is smoothed (tanh) \[m/s\].
    pub coulomb_smoothing_m_s: f64,
    /// Viscous friction of cart, belt and motor \[N·s/m\].
    pub viscous_friction_ns_per_m: f64,
}

impl Default for DriveChain {
    fn default() -> Self {
        DriveChain {
            bus_voltage_v: 24.0,
            resistance_ohm: 0.6,
            torque_constant_nm_per_a: 0.07,
            current_limit_a: 10.0,
            rotor_inertia_kgm2: 2.4e-5,
            pulley_radius_m: 0.040 / std::f64::consts::TAU,
            cart_mass_kg: 0.8,
            coulomb_friction_n: 1.5,
            coulomb_smoothing_m_s: 0.005,
            viscous_friction_ns_per_m: 3.0,
        }
    }
}

/// Errors of the plant.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// The model rejected the rig.
    #[error("model: {0}")]
    Model(#[from] pendulum_model::ModelError),
    /// A drive parameter out of range.
    #[error("drive chain: {0}")]
    Param(String),
    /// A state of the wrong length or not finite.
    #[error("state: {0}")]
    State(String),
}

impl DriveChain {
    /// Checks that every parameter is finite and positive (friction ≥ 0).
    pub fn validate(&self) -> Result<(), PlantError> {
        let pos = [
            ("bus_voltage_v", self.bus_voltage_v),
            ("resistance_ohm", self.resistance_ohm),
            ("torque_constant_nm_per_a", self.torque_constant_nm_per_a),
            ("current_limit_a", self.current_limit_a),
            ("pulley_radius_m", self.pulley_radius_m),
            ("cart_mass_kg", self.cart_mass_kg),
            ("coulomb_smoothing_m_s", self.coulomb_smoothing_m_s),
        ];
        for (n, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(PlantError::Param(format!(
                    "{n} = {v}: must be finite and > 0"
                )));
            }
        }
        for (n, v) in [
            ("rotor_inertia_kgm2", self.rotor_inertia_kgm2),
            ("coulomb_friction_n", self.coulomb_friction_n),
            ("viscous_friction_ns_per_m", self.viscous_friction_ns_per_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PlantError::Param(format!(
                    "{n} = {v}: must be finite and >= 0"
                )));
            }
        }
        Ok(())
    }

    /// Winding current \[A\] at duty `d` (clamped to ±1) and cart velocity `v` \[m/s\]; 0 when
    /// `enabled` is false.
    pub fn current(&self, d: f64, enabled: bool, v: f64) -> f64 {
        if !enabled || !d.is_finite() {
            return 0.0;
        }
        let omega = v / self.pulley_radius_m;
        let volts = d.clamp(-1.0, 1.0) * self.bus_voltage_v;
        ((volts - self.torque_constant_nm_per_a * omega) / self.resistance_ohm)
            .clamp(-self.current_limit_a, self.current_limit_a)
    }

    /// Belt force on the cart \[N\] for a winding current \[A\].
    pub fn belt_force(&self, current: f64) -> f64 {
        self.torque_constant_nm_per_a * current / self.pulley_radius_m
    }

    /// Friction force on the cart \[N\] (opposing `v`).
    pub fn friction(&self, v: f64) -> f64 {
        self.coulomb_friction_n * (v / self.coulomb_smoothing_m_s).tanh()
            + self.viscous_friction_ns_per_m * v
    }

    /// Cart mass plus the rotor inertia reflected through the pulley \[kg\].
    pub fn cart_equivalent_mass(&self) -> f64 {
        self.cart_mass_kg + self.rotor_inertia_kgm2 / self.pulley_radius_m.powi(2)
    }
}

/// The cart's dynamics with the links' reaction, on top of the model's public API.
#[derive(Debug, Clone)]
pub struct CartDynamics {
    model: CartPendulum,
    /// b_i \[kg·m\].
    b: Vec<f64>,
    /// Σ m_i \[kg\].
    link_mass: f64,
    d0: Vec<f64>,
    d1: Vec<f64>,
}

impl CartDynamics {
    /// For `model`'s links.
    pub fn new(model: CartPendulum) -> Self {
        let links = model.links();
        let n = links.len();
        let b = (0..n)
            .map(|i| {
                let above: f64 = links[i + 1..].iter().map(|l| l.mass).sum();
                links[i].mass * links[i].com + links[i].length * above
            })
            .collect();
        let d = model.state_dim();
        CartDynamics {
            link_mass: links.iter().map(|l| l.mass).sum(),
            b,
            d0: vec![0.0; d],
            d1: vec![0.0; d],
            model,
        }
    }

    /// The model.
    pub fn model(&self) -> &CartPendulum {
        &self.model
    }

    /// b_i = m_i l_i + L_i Σ_{k>i} m_k \[kg·m\].
    pub fn b(&self) -> &[f64] {
        &self.b
    }

    /// Σ m_i of the links \[kg\].
    pub fn link_mass(&self) -> f64 {
        self.link_mass
    }

    /// Horizontal momentum of the links \[kg·m/s\]: (Σm) ẏ + Σ b_i cos φ_i φ̇_i.
    pub fn link_momentum(&self, x: &[f64]) -> f64 {
        let n = self.b.len();
        let (mut phi, mut phid, mut p) = (0.0, 0.0, self.link_mass * x[n + 1]);
        for i in 0..n {
            phi += x[1 + i];
            phid += x[n + 2 + i];
            p += self.b[i] * phi.cos() * phid;
        }
        p
    }

    /// ẋ (length 2N+3) of the cart of equivalent mass `cart_mass` \[kg\] under the horizontal
    /// force `force` \[N\] (belt minus friction), with ÿ solved from the force balance. Returns
    /// ÿ \[m/s²\].
    pub fn derivative_into(
        &mut self,
        x: &[f64],
        cart_mass: f64,
        force: f64,
        out: &mut [f64],
    ) -> Result<f64, PlantError> {
        let n = self.b.len();
        self.model.derivative_into(x, 0.0, &mut self.d0)?;
        self.model.derivative_into(x, 1.0, &mut self.d1)?;
        let (mut phi, mut phid, mut b0, mut b1) = (0.0, 0.0, 0.0, 0.0);
        let mut lhs = cart_mass + self.link_mass;
        let mut rhs = force;
        for i in 0..n {
            phi += x[1 + i];
            phid += x[n + 2 + i];
            let a0 = self.d0[n + 2 + i];
            b0 += a0;
            b1 += self.d1[n + 2 + i] - a0;
            let (s, c) = phi.sin_cos();
            lhs += self.b[i] * c * b1;
            rhs += self.b[i] * (s * phid * phid - c * b0);
        }
        let ydd = rhs / lhs;
        if out.len() != self.d0.len() {
            return Err(PlantError::State(format!(
                "derivative buffer of {} entries, need {}",
                out.len(),
                self.d0.len()
            )));
        }
        for ((o, &a), &b) in out.iter_mut().zip(&self.d0).zip(&self.d1) {
            *o = a + ydd * (b - a);
        }
        Ok(ydd)
    }
}

/// The cart pendulum with its drive chain, integrated with RK4 (duty held over a step).
#[derive(Debug, Clone)]
pub struct DrivenPlant {
    dyn_: CartDynamics,
    drive: DriveChain,
    cart_mass: f64,
    x: Vec<f64>,
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
    rail_limit: f64,
    /// Cart acceleration of the last stage-1 evaluation \[m/s²\].
    last_accel: f64,
    /// Winding current at the start of the last step \[A\].
    last_current: f64,
    /// Steps at which the cart was held at a rail end.
    pub end_stop_steps: u64,
}

impl DrivenPlant {
    /// A plant of `rig` with `drive`, starting at state `x0` (length 2N+3).
    pub fn new(rig: &Rig, drive: DriveChain, x0: &[f64]) -> Result<Self, PlantError> {
        drive.validate()?;
        let model = CartPendulum::new(rig)?;
        let d = model.state_dim();
        if x0.len() != d || x0.iter().any(|v| !v.is_finite()) {
            return Err(PlantError::State(format!(
                "initial state must be {d} finite numbers, got {x0:?}"
            )));
        }
        Ok(DrivenPlant {
            dyn_: CartDynamics::new(model),
            cart_mass: drive.cart_equivalent_mass(),
            drive,
            x: x0.to_vec(),
            k: std::array::from_fn(|_| vec![0.0; d]),
            tmp: vec![0.0; d],
            rail_limit: rig.limits.position,
            last_accel: 0.0,
            last_current: 0.0,
            end_stop_steps: 0,
        })
    }

    /// The state `[y, θ, ẏ, θ̇, ∫y]`.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The drive parameters.
    pub fn drive(&self) -> &DriveChain {
        &self.drive
    }

    /// The cart dynamics.
    pub fn dynamics(&self) -> &CartDynamics {
        &self.dyn_
    }

    /// Cart acceleration at the start of the last step \[m/s²\].
    pub fn last_acceleration(&self) -> f64 {
        self.last_accel
    }

    /// Winding current at the start of the last step \[A\].
    pub fn last_current(&self) -> f64 {
        self.last_current
    }

    fn deriv(&mut self, which: usize, use_tmp: bool, duty: f64, enabled: bool) -> f64 {
        let n = self.dyn_.b.len();
        let x = if use_tmp { &self.tmp } else { &self.x };
        let v = x[n + 1];
        let i = self.drive.current(duty, enabled, v);
        let f = self.drive.belt_force(i) - self.drive.friction(v);
        // Lengths are fixed at construction; a failure leaves NaN, which propagates.
        let mut out = std::mem::take(&mut self.k[which]);
        let r = self
            .dyn_
            .derivative_into(x, self.cart_mass, f, &mut out)
            .unwrap_or(f64::NAN);
        self.k[which] = out;
        if which == 0 {
            self.last_current = i;
        }
        r
    }

    /// One RK4 step of `dt` seconds with duty `duty` held (outputs disabled when `enabled` is
    /// false). The rail end stops hold the cart (velocity zeroed), counted in
    /// [`end_stop_steps`](Self::end_stop_steps).
    pub fn step(&mut self, duty: f64, enabled: bool, dt: f64) {
        let d = self.x.len();
        self.last_accel = self.deriv(0, false, duty, enabled);
        for j in 0..d {
            self.tmp[j] = self.x[j] + 0.5 * dt * self.k[0][j];
        }
        self.deriv(1, true, duty, enabled);
        for j in 0..d {
            self.tmp[j] = self.x[j] + 0.5 * dt * self.k[1][j];
        }
        self.deriv(2, true, duty, enabled);
        for j in 0..d {
            self.tmp[j] = self.x[j] + dt * self.k[2][j];
        }
        self.deriv(3, true, duty, enabled);
        for j in 0..d {
            self.x[j] +=
                dt / 6.0 * (self.k[0][j] + 2.0 * self.k[1][j] + 2.0 * self.k[2][j] + self.k[3][j]);
        }
        let n = self.dyn_.b.len();
        if self.x[0].abs() > self.rail_limit {
            self.x[0] = self.x[0].clamp(-self.rail_limit, self.rail_limit);
            self.x[n + 1] = 0.0;
            self.end_stop_steps += 1;
        }
    }

    /// Runs one step with an external horizontal force `force` \[N\] on the cart instead of the
    /// drive (no friction): the hook the energy/momentum tests use. Returns ÿ at the start.
    pub fn step_with_force(&mut self, force: f64, dt: f64) -> f64 {
        let d = self.x.len();
        let mut ks: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; d]);
        let mut tmp = self.x.clone();
        let m = self.cart_mass;
        let a = self
            .dyn_
            .derivative_into(&tmp, m, force, &mut ks[0])
            .unwrap_or(f64::NAN);
        for (stage, h) in [(1usize, 0.5), (2, 0.5), (3, 1.0)] {
            for ((t, &x), &k) in tmp.iter_mut().zip(&self.x).zip(&ks[stage - 1]) {
                *t = x + h * dt * k;
            }
            let mut out = std::mem::take(&mut ks[stage]);
            let _ = self.dyn_.derivative_into(&tmp, m, force, &mut out);
            ks[stage] = out;
        }
        for (j, x) in self.x.iter_mut().enumerate() {
            *x += dt / 6.0 * (ks[0][j] + 2.0 * ks[1][j] + 2.0 * ks[2][j] + ks[3][j]);
        }
        a
    }

    /// Cart equivalent mass (cart + reflected rotor) \[kg\].
    pub fn cart_mass(&self) -> f64 {
        self.cart_mass
    }

    /// Sets the state (e.g. to hold the links until the host arms the outputs).
    pub fn set_state(&mut self, x: &[f64]) -> Result<(), PlantError> {
        if x.len() != self.x.len() || x.iter().any(|v| !v.is_finite()) {
            return Err(PlantError::State(format!(
                "state must be {} finite numbers",
                self.x.len()
            )));
        }
        self.x.copy_from_slice(x);
        Ok(())
    }
}
