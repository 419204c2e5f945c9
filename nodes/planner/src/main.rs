//! `pendulum-planner`: the planner as a ROS 2 node. Plans (or loads from the on-disk
//! cache) the transition given on the command line at start-up and publishes it on
//! `/<ns>/plan` (reliable, transient-local, keep-last 1: a controller that joins later
//! still gets it). A `Plan` message with empty `times` on `/<ns>/plan_request` asks for
//! another transition (its from/to/input_weight/intervals/scheme are read).
//!
//! Cache: `<dir>/<key>.json`, key = hash of the planner version, the rig file text, the
//! request and the LQ weights; dir = `--cache-dir`, else `$PENDULUM_PLAN_CACHE`, else
//! `$XDG_CACHE_HOME/pendulum/plans`, else `~/.cache/pendulum/plans`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use pendulum_model::Rig;
use pendulum_msgs::{Header, Plan as PlanMsg, Time};
use pendulum_planner::plan::{cache_key, make_plan, to_msg, PlanFile};
use pendulum_planner::planner::PlanRequest;
use pendulum_planner::tvlqr::LqWeights;
use pendulum_planner::verify::VerifyOptions;
use pendulum_ros::args::Args;
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{RosEnv, RosNode};

const USAGE: &str = "\
usage: pendulum-planner --rig FILE [options]
  --rig FILE          rig file (YAML)
  --from E --to E     transition planned at start-up (default down..down -> up..up)
  --R R               input weight (default 0.1)
  --intervals N       collocation intervals (default 60)
  --scheme S          hermite-simpson (default) or trapezoidal
  --max-rate W        bound on every |joint rate| [rad/s] (default 20; 0: free)
  --ymax Y            bound on the cart's |y| in the plan [m] (default: the rig's limit;
                      the swing-up scripts use 0.4, inside the controller's safe stop)
  --refinements K     mesh refinement rounds (default 0)
  --lq-q Q,..         TVLQR weights: diagonal of Q, 2N+3 values (default 200 on y and the
                      angles, 1 on the rates, 10 on int y)
  --lq-r R            TVLQR input weight (default 0.1)
  --ns NAME           topic namespace (default cart_pendulum)
  --cache-dir DIR     plan cache (default $PENDULUM_PLAN_CACHE, $XDG_CACHE_HOME/pendulum/plans, ~/.cache/pendulum/plans)
  --no-cache          always plan
  --once              publish the start-up plan, wait --linger seconds, exit
  --linger S          with --once (default 2)";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-planner: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn cache_dir(opt: Option<String>) -> Option<PathBuf> {
    if let Some(d) = opt {
        return Some(d.into());
    }
    if let Ok(d) = std::env::var("PENDULUM_PLAN_CACHE") {
        return Some(d.into());
    }
    if let Ok(d) = std::env::var("XDG_CACHE_HOME") {
        return Some(PathBuf::from(d).join("pendulum/plans"));
    }
    std::env::var("HOME")
        .ok()
        .map(|h| PathBuf::from(h).join(".cache/pendulum/plans"))
}

struct Planner {
    text: String,
    rig: Rig,
    cache: Option<PathBuf>,
    weights: LqWeights,
}

impl Planner {
    fn get(&self, req: &PlanRequest) -> anyhow::Result<PlanFile> {
        let key = cache_key(&self.text, req, &self.weights);
        let path = self.cache.as_ref().map(|d| d.join(format!("{key}.json")));
        if let Some(p) = &path {
            if let Ok(s) = std::fs::read_to_string(p) {
                match serde_json::from_str::<PlanFile>(&s) {
                    Ok(plan) => {
                        eprintln!(
                            "pendulum-planner: {} -> {} from cache {}",
                            req.from,
                            req.to,
                            p.display()
                        );
                        return Ok(plan);
                    }
                    Err(e) => eprintln!(
                        "pendulum-planner: ignoring bad cache file {}: {e}",
                        p.display()
                    ),
                }
            }
        }
        let t0 = Instant::now();
        let plan = make_plan(
            &self.text,
            &self.rig,
            req,
            &VerifyOptions::default(),
            &self.weights,
        )?;
        eprintln!(
            "pendulum-planner: {} -> {}: {}, T = {:.4} s, {} iterations, {:.2} s{}",
            req.from,
            req.to,
            plan.status,
            plan.duration,
            plan.total_iterations,
            t0.elapsed().as_secs_f64(),
            if plan.usable() {
                ""
            } else {
                " — NOT USABLE (see status/verification)"
            }
        );
        if let (Some(p), true) = (&path, plan.status.converged()) {
            if let Some(d) = p.parent() {
                let _ = std::fs::create_dir_all(d);
            }
            let tmp = p.with_extension("tmp");
            std::fs::write(&tmp, serde_json::to_string(&plan)?)
                .and_then(|_| std::fs::rename(&tmp, p))
                .with_context(|| format!("cannot write cache {}", p.display()))?;
        }
        Ok(plan)
    }
}

fn now() -> Time {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    Time {
        sec: d.as_secs() as i32,
        nanosec: d.subsec_nanos(),
    }
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&["no-cache", "once"], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let text =
        std::fs::read_to_string(&rig_path).with_context(|| format!("cannot read {rig_path}"))?;
    let rig = Rig::from_yaml_str(&text).with_context(|| rig_path.clone())?;
    let n = rig.links.len();
    let from: String = args.get("from", vec!["down"; n].join("-"))?;
    let to: String = args.get("to", vec!["up"; n].join("-"))?;
    let mut req = PlanRequest::new(&rig, &from, &to);
    req.r_weight = args.get("R", 0.1)?;
    req.intervals = args.get("intervals", req.intervals)?;
    let rate: f64 = args.get(
        "max-rate",
        pendulum_planner::planner::SWINGUP_MAX_JOINT_RATE,
    )?;
    req.max_joint_rate = (rate > 0.0).then_some(rate);
    req.limits.position = args.get("ymax", req.limits.position)?;
    if !(req.limits.position > 0.0 && req.limits.position <= rig.limits.position) {
        anyhow::bail!(
            "--ymax {}: must be in (0, {}] m (the rig's limit)",
            req.limits.position,
            rig.limits.position
        );
    }
    req.max_refinements = args.get("refinements", 0)?;
    let lq_q = args.opt("lq-q");
    let lq_r: Option<f64> = match args.opt("lq-r") {
        None => None,
        Some(t) => Some(t.parse().with_context(|| format!("--lq-r {t:?}"))?),
    };
    let weights = LqWeights::from_options(n, lq_q.as_deref(), lq_r).map_err(anyhow::Error::msg)?;
    if let Some(s) = args.opt("scheme") {
        req.scheme = s.parse().map_err(|e: String| anyhow::anyhow!(e))?;
    }
    let ns: String = args.get("ns", topics::CART_PENDULUM.to_string())?;
    let no_cache = args.flag("no-cache");
    let once = args.flag("once");
    let linger: f64 = args.get("linger", 2.0)?;
    let cache = if no_cache {
        None
    } else {
        cache_dir(args.opt("cache-dir"))
    };
    args.finish()?;
    let planner = Planner {
        text,
        rig,
        cache,
        weights,
    };
    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let topics = RigTopics::new(&ns);
    let mut node = RosNode::new(&topics.node("planner"), &env)?;
    let qos = pendulum_ros::qos::latched();
    let publisher = node.publisher::<PlanMsg>(&topics.plan(), &qos)?;
    let requests = node.subscription::<PlanMsg>(&topics.node("plan_request"), &qos)?;
    let publish = |p: &PlanFile| -> anyhow::Result<()> {
        let header = Header {
            stamp: now(),
            frame_id: p.rig_name.clone(),
        };
        publisher
            .publish(to_msg(p, header))
            .map_err(|e| anyhow::anyhow!("publish plan: {e:?}"))
    };
    let first = planner.get(&req)?;
    publish(&first)?;
    if once {
        let end = Instant::now() + Duration::from_secs_f64(linger);
        while Instant::now() < end && !shutdown.requested() {
            std::thread::sleep(Duration::from_millis(20));
        }
        return Ok(());
    }
    while !shutdown.requested() {
        match requests.take() {
            Ok(Some((m, _))) if m.times.is_empty() => {
                let mut r = req.clone();
                r.from = m.from_equilibrium;
                r.to = m.to_equilibrium;
                r.r_weight = m.input_weight;
                if m.intervals >= 2 {
                    r.intervals = m.intervals as usize;
                }
                if let Ok(s) = m.scheme.parse() {
                    r.scheme = s;
                }
                match planner.get(&r) {
                    Ok(p) => publish(&p)?,
                    Err(e) => eprintln!(
                        "pendulum-planner: request {} -> {} rejected: {e}",
                        r.from, r.to
                    ),
                }
            }
            Ok(Some(_)) => {}
            Ok(None) => std::thread::sleep(Duration::from_millis(50)),
            Err(e) => eprintln!("pendulum-planner: bad request: {e:?}"),
        }
    }
    Ok(())
}
