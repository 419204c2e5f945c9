//! `pendulum linearize`: the rig's model linearised at an equilibrium, and its LQR gain.

use anyhow::Context as _;
use pendulum_controller::{LqBalance, LqConfig, LqWeights};
use pendulum_model::{CartPendulum, Equilibrium, Rig};
use pendulum_ros::args::Args;
use serde::Serialize;

use crate::CliError;

/// Usage of the group.
pub const USAGE: &str = "\
  pendulum linearize --rig FILE [--equilibrium up-up-up] [--lqr [--q Q1,..] [--r R]]
      A ((2N+3)x(2N+3)) and B ((2N+3)x1) of the model at the equilibrium (state
      [y, theta1..N, ydot, theta1dot..N, int y]), their eigenvalues, and with --lqr the LQR
      gain K (u = -K (x - x_eq)) with its closed-loop eigenvalues and Riccati residual, as JSON";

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

/// Runs `pendulum linearize <args>`.
pub fn run(args: &[String]) -> Result<(), CliError> {
    let mut a = Args::parse(args.iter().cloned(), &["lqr"], USAGE)?;
    let rig_path: String = a.required("rig")?;
    let eq = a.opt("equilibrium");
    let with_lqr = a.flag("lqr");
    let q = a.opt("q");
    let r = a.opt("r");
    a.finish()?;

    let rig = Rig::load(&rig_path).map_err(anyhow::Error::from)?;
    let model = CartPendulum::new(&rig).map_err(anyhow::Error::from)?;
    let n = model.n_links();
    let eq = match eq {
        None => Equilibrium::upright(n),
        Some(e) => Equilibrium::parse_for(&e, n).map_err(anyhow::Error::from)?,
    };
    let (am, bm) = model.linearize(&eq).map_err(anyhow::Error::from)?;
    let eigenvalues = am
        .complex_eigenvalues()
        .iter()
        .map(|c| [c.re, c.im])
        .collect();
    let lqr = if with_lqr {
        let mut cfg = LqConfig::upright(n);
        cfg.equilibrium = eq.clone();
        if let Some(q) = q {
            cfg.weights.q = LqWeights::parse_q(&q).map_err(anyhow::Error::from)?;
        }
        if let Some(r) = r {
            cfg.weights.r = r.parse().with_context(|| format!("--r {r:?}"))?;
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
        if q.is_some() || r.is_some() {
            return Err(CliError::usage("--q and --r need --lqr", USAGE));
        }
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
