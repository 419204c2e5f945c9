//! `pendulum linearize`: the rig's model linearised at an equilibrium, and its LQR gain.

use anyhow::Context as _;
use pendulum_controller::{LqBalance, LqConfig};
use pendulum_model::{CartPendulum, Equilibrium, Rig};
use pendulum_runtime::cli as parse;
use serde::Serialize;

use crate::values;
use crate::CliError;

/// The rig's model linearised at an equilibrium (and its LQR gain), as JSON.
///
/// A ((2N+3)x(2N+3)) and B ((2N+3)x1) of the model at the equilibrium, with state [y, theta1..N,
/// ydot, theta1dot..N, int y], and their eigenvalues, on stdout. With --lqr also the LQR gain K (u
/// = -K (x - x_eq)) of pendulum-controller's balancing design, its closed-loop eigenvalues and the
/// Riccati residual.
#[derive(clap::Args, Debug, Clone)]
pub struct LinearizeArgs {
    /// Rig file (YAML), e.g. nodes/model/rigs/triple-table2.yaml.
    #[arg(long, value_name = "FILE")]
    pub rig: String,
    /// Equilibrium, one pose per link from the cart up, e.g. up-up-up or down-up-down
    /// (default: every link up).
    #[arg(long, value_name = "E", value_parser = values::equilibrium)]
    pub equilibrium: Option<String>,
    /// Also design the LQR at the equilibrium and print its gain.
    #[arg(long)]
    pub lqr: bool,
    /// With --lqr: diagonal of Q, 2N+3 comma-separated values >= 0 in state order (default:
    /// pendulum-controller's).
    #[arg(long, value_name = "Q1,..", value_parser = values::weights, requires = "lqr")]
    pub q: Option<std::vec::Vec<f64>>,
    /// With --lqr: input weight R > 0 [(m/s^2)^-2] (default: pendulum-controller's).
    #[arg(long, value_name = "R", value_parser = parse::positive, requires = "lqr")]
    pub r: Option<f64>,
}

#[derive(Serialize)]
struct Lqr {
    q: Vec<f64>,
    r: f64,
    k: Vec<f64>,
    closed_loop_eigenvalues: Vec<[f64; 2]>,
    riccati_residual: f64,
}

#[derive(Serialize)]
struct Linearization {
    rig: String,
    equilibrium: String,
    state: Vec<String>,
    x_eq: Vec<f64>,
    a: Vec<Vec<f64>>,
    b: Vec<Vec<f64>>,
    eigenvalues: Vec<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    lqr: Option<Lqr>,
}

fn rows(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

fn state_names(n: usize) -> Vec<String> {
    let mut s = vec!["y".to_string()];
    s.extend((1..=n).map(|i| format!("theta{i}")));
    s.push("ydot".into());
    s.extend((1..=n).map(|i| format!("theta{i}dot")));
    s.push("int_y".into());
    s
}

/// Runs `pendulum linearize`.
pub fn run(a: &LinearizeArgs) -> Result<(), CliError> {
    let rig = Rig::load(&a.rig).map_err(anyhow::Error::from)?;
    let model = CartPendulum::new(&rig).map_err(anyhow::Error::from)?;
    let n = model.n_links();
    let eq = match &a.equilibrium {
        None => Equilibrium::upright(n),
        Some(e) => Equilibrium::parse_for(e, n).map_err(anyhow::Error::from)?,
    };
    let (am, bm) = model.linearize(&eq).map_err(anyhow::Error::from)?;
    let eigenvalues = am
        .complex_eigenvalues()
        .iter()
        .map(|c| [c.re, c.im])
        .collect();
    let lqr = if a.lqr {
        let mut cfg = LqConfig::upright(n);
        cfg.equilibrium = eq.clone();
        if let Some(q) = &a.q {
            cfg.weights.q = q.clone();
        }
        if let Some(r) = a.r {
            cfg.weights.r = r;
        }
        let (q, r) = (cfg.weights.q.clone(), cfg.weights.r);
        let c = LqBalance::new(&rig, cfg).map_err(anyhow::Error::from)?;
        Some(Lqr {
            q,
            r,
            k: c.gain().to_vec(),
            closed_loop_eigenvalues: c
                .closed_loop_eigenvalues()
                .iter()
                .map(|&(re, im)| [re, im])
                .collect(),
            riccati_residual: c.riccati_residual(),
        })
    } else {
        None
    };
    let out = Linearization {
        rig: rig.name.clone(),
        equilibrium: eq.to_string(),
        state: state_names(n),
        x_eq: eq.state().as_slice().to_vec(),
        a: rows(&am),
        b: rows(&bm),
        eigenvalues,
        lqr,
    };
    println!("{}", serde_json::to_string_pretty(&out).context("to JSON")?);
    Ok(())
}
