//! Recorded experiments: encoder angles and the applied cart acceleration, per sample.
//!
//! From a recording (`pendulum_recorder::Bag`, already read into memory) the fit needs
//! `/<ns>/rcp/sample` (`pendulum_msgs/msg/RcpSample`: the encoder counts, the unit's clock and
//! the sequence of the command applied from that sample on) and `/<ns>/rcp/command`
//! (`pendulum_msgs/msg/RcpCommand`: the DAC voltage carrying the acceleration, and FLAG_ARM).
//! The input held over `[t_k, t_{k+1})` is the command whose sequence sample k reports as
//! `last_command_sequence` (the unit's semantics: the command applied at tick k), or 0 while no
//! armed command has been applied.

use std::collections::HashMap;

use pendulum_model::Sensors;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{RcpCommand, RcpSample};
use pendulum_recorder::Bag;

use crate::IdentError;

/// One recorded experiment, uniformly sampled.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    /// Label (e.g. the bag's file name).
    pub name: String,
    /// Sample period \[s\].
    pub dt: f64,
    /// Measured relative joint angles θ \[rad\] (paper coordinates), `theta[k][i]` for sample k
    /// (at t_k = k·dt) and link i; every row has length N.
    pub theta: Vec<Vec<f64>>,
    /// Cart acceleration u_k \[m/s²\] held over `[t_k, t_{k+1})`, one per sample.
    pub u: Vec<f64>,
    /// Encoder resolution of each link \[rad/count\] (the quantisation step), length N.
    pub resolution: Vec<f64>,
    /// Cart position y_k \[m\] from the cart encoder, one per sample (empty if unknown).
    pub cart: Vec<f64>,
}

impl Experiment {
    /// Number of links N.
    pub fn n_links(&self) -> usize {
        self.resolution.len()
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.theta.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.theta.is_empty()
    }

    /// Duration \[s\] (samples × dt).
    pub fn duration(&self) -> f64 {
        self.len() as f64 * self.dt
    }

    /// Range max − min of each link's angle in encoder counts (how much it moved).
    pub fn motion_counts(&self) -> Vec<f64> {
        (0..self.n_links())
            .map(|i| {
                let (lo, hi) = self
                    .theta
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |a, r| {
                        (a.0.min(r[i]), a.1.max(r[i]))
                    });
                (hi - lo) / self.resolution[i]
            })
            .collect()
    }

    /// Only samples `[from, to)` (clamped), e.g. to hold a part out for validation.
    pub fn slice(&self, from: usize, to: usize) -> Experiment {
        let to = to.min(self.len());
        let from = from.min(to);
        Experiment {
            name: format!("{}[{from}..{to}]", self.name),
            dt: self.dt,
            theta: self.theta[from..to].to_vec(),
            u: self.u[from..to].to_vec(),
            resolution: self.resolution.clone(),
            cart: self
                .cart
                .get(from..to)
                .map_or_else(Vec::new, <[f64]>::to_vec),
        }
    }

    /// A copy whose input is the cart acceleration *measured* by the cart encoder instead of
    /// the commanded one: for a drive that does not follow the command exactly (the rig's
    /// velocity loop). u_k (held over `[t_k, t_{k+1})`) becomes 2c of the least-squares
    /// parabola `y ≈ a + b τ + c τ²` through the 2W cart samples k−W+1 … k+W, τ measured from
    /// the interval's midpoint (a Savitzky–Golay second derivative: it passes the pendulum's
    /// frequencies, ≲ 10 Hz, and averages the encoder's quantisation). The first W−1 and
    /// last W samples are dropped. `half_window` = W ≥ 2.
    pub fn with_measured_input(&self, half_window: usize) -> Result<Experiment, IdentError> {
        let w = half_window;
        let k_len = self.len();
        if self.cart.len() != k_len {
            return Err(IdentError::BadData {
                experiment: self.name.clone(),
                why: "no cart positions recorded: the measured input needs the cart encoder".into(),
            });
        }
        if w < 2 || k_len < 2 * w + 10 {
            return Err(IdentError::BadData {
                experiment: self.name.clone(),
                why: format!(
                    "{k_len} samples: too short for a {}-sample acceleration window",
                    2 * w
                ),
            });
        }
        // Weights of the quadratic coefficient for symmetric τ_j = (j + ½)·dt, j = −W..W−1
        // (odd moments vanish, so c decouples from b): c = Σ (τ_j² − m) y_j / Σ (τ_j² − m)².
        let tau2: Vec<f64> = (0..2 * w)
            .map(|j| ((j as f64 - w as f64 + 0.5) * self.dt).powi(2))
            .collect();
        let m = tau2.iter().sum::<f64>() / tau2.len() as f64;
        let den: f64 = tau2.iter().map(|t| (t - m).powi(2)).sum();
        let wts: Vec<f64> = tau2.iter().map(|t| (t - m) / den).collect();
        let from = w - 1;
        let to = k_len - w;
        let mut out = self.slice(from, to);
        out.name = format!("{} (measured input)", self.name);
        for (i, k) in (from..to).enumerate() {
            let c: f64 = (0..2 * w).map(|j| wts[j] * self.cart[k + 1 + j - w]).sum();
            out.u[i] = 2.0 * c;
        }
        Ok(out)
    }

    /// From decoded samples (in order) and the commands sent (any order): encoder counts →
    /// angles with the channel map's zeros and the rig's `sensors` (one joint encoder per link),
    /// the cart position from the cart encoder,
    /// sample times from the unit clock (must be uniform), inputs as in the module docs.
    /// Errors name the problem: no samples, a sequence gap, a non-uniform clock, a command
    /// that was applied but is not in the data, a non-finite value.
    pub fn from_samples(
        name: &str,
        samples: &[RcpSample],
        commands: &[RcpCommand],
        channels: &ChannelMap,
        sensors: &Sensors,
    ) -> Result<Experiment, IdentError> {
        let counts_per_rev = &sensors.link_counts_per_rev;
        let n = counts_per_rev.len();
        let bad = |why: String| IdentError::BadData {
            experiment: name.to_string(),
            why,
        };
        channels
            .validate(n)
            .map_err(|e| bad(format!("channel map: {e}")))?;
        if samples.len() < 10 {
            return Err(bad(format!(
                "{} samples on rcp/sample; at least 10 are needed",
                samples.len()
            )));
        }
        for w in samples.windows(2) {
            if w[1].sequence != w[0].sequence.wrapping_add(1) {
                return Err(bad(format!(
                    "sample sequence gap: {} is followed by {} (a lost sample breaks the \
                     integration of the model)",
                    w[0].sequence, w[1].sequence
                )));
            }
        }
        let t0 = samples[0].unit_time_us as f64;
        let dt_us =
            (samples[samples.len() - 1].unit_time_us as f64 - t0) / (samples.len() - 1) as f64;
        if dt_us.is_nan() || dt_us <= 0.0 {
            return Err(bad("the unit clock does not advance".into()));
        }
        for (k, s) in samples.iter().enumerate() {
            let expect = t0 + k as f64 * dt_us;
            if (s.unit_time_us as f64 - expect).abs() > 0.05 * dt_us + 1.0 {
                return Err(bad(format!(
                    "sample {} at {} us is off the uniform clock ({expect:.0} us expected)",
                    s.sequence, s.unit_time_us
                )));
            }
        }
        let cmds: HashMap<u32, &RcpCommand> = commands.iter().map(|c| (c.sequence, c)).collect();
        let mut theta = Vec::with_capacity(samples.len());
        let mut u = Vec::with_capacity(samples.len());
        let cart: Vec<f64> = samples
            .iter()
            .map(|s| {
                sensors.cart_position(
                    s.encoder[channels.cart_encoder] as f64,
                    channels.cart_zero_m,
                )
            })
            .collect();
        for s in samples {
            let row: Vec<f64> = (0..n)
                .map(|i| {
                    let counts = s.encoder[channels.link_encoders[i]] as f64;
                    sensors.link_angle(i, counts, channels.link_zero_rad[i])
                })
                .collect();
            theta.push(row);
            let uk = if s.last_command_sequence == 0 {
                0.0
            } else {
                match cmds.get(&s.last_command_sequence) {
                    Some(c) if c.flags & RcpCommand::FLAG_ARM != 0 => {
                        channels.volts_to_accel(c.dac[channels.accel_dac])
                    }
                    Some(_) => 0.0,
                    None => {
                        return Err(bad(format!(
                            "sample {} reports command {} applied, which is not on rcp/command \
                             (the cart acceleration of that interval is unknown)",
                            s.sequence, s.last_command_sequence
                        )))
                    }
                }
            };
            if !uk.is_finite() {
                return Err(bad(format!(
                    "command {} is not finite",
                    s.last_command_sequence
                )));
            }
            u.push(uk);
        }
        Ok(Experiment {
            name: name.to_string(),
            dt: dt_us * 1e-6,
            theta,
            u,
            resolution: (0..n).map(|i| sensors.link_resolution(i)).collect(),
            cart,
        })
    }

    /// From a recording: the topics of namespace `ns` (e.g. `cart_pendulum`), see the module
    /// docs. A missing topic is [`IdentError::MissingTopic`], naming it and what it is for.
    pub fn from_bag(
        name: &str,
        bag: &Bag,
        ns: &str,
        channels: &ChannelMap,
        sensors: &Sensors,
    ) -> Result<Experiment, IdentError> {
        let topic_s = format!("/{ns}/rcp/sample");
        let topic_c = format!("/{ns}/rcp/command");
        let missing = |topic: &str, what: &str| IdentError::MissingTopic {
            experiment: name.to_string(),
            topic: topic.to_string(),
            what: what.to_string(),
            found: bag.topics().join(", "),
        };
        if !bag.has_topic(&topic_s) {
            return Err(missing(&topic_s, "the encoder angles"));
        }
        if !bag.has_topic(&topic_c) {
            return Err(missing(&topic_c, "the applied cart acceleration"));
        }
        let decode = |e: pendulum_recorder::BagError| IdentError::BadData {
            experiment: name.to_string(),
            why: e.to_string(),
        };
        let samples: Vec<RcpSample> = bag
            .messages::<RcpSample>(&topic_s)
            .map_err(decode)?
            .into_iter()
            .map(|(_, m)| m)
            .collect();
        let commands: Vec<RcpCommand> = bag
            .messages::<RcpCommand>(&topic_c)
            .map_err(decode)?
            .into_iter()
            .map(|(_, m)| m)
            .collect();
        Experiment::from_samples(name, &samples, &commands, channels, sensors)
    }
}

/// The one rig namespace of a bag: the prefix of its only `…/rcp/sample` topic.
pub fn bag_namespace(bag: &Bag) -> Result<String, IdentError> {
    let ns: Vec<String> = bag
        .topics()
        .into_iter()
        .filter_map(|t| t.strip_suffix("/rcp/sample"))
        .map(|p| p.trim_start_matches('/').to_string())
        .collect();
    match ns.as_slice() {
        [one] => Ok(one.clone()),
        [] => Err(IdentError::MissingTopic {
            experiment: bag.path.display().to_string(),
            topic: "/<ns>/rcp/sample".into(),
            what: "the encoder angles".into(),
            found: bag.topics().join(", "),
        }),
        many => Err(IdentError::BadData {
            experiment: bag.path.display().to_string(),
            why: format!("several rig namespaces ({}); choose one", many.join(", ")),
        }),
    }
}
