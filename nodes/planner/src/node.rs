//! The planner as a [`Node`]: plans the start-up transition, answers plan requests, and
//! keeps finished plans in the [`PlanStore`] it is given.
//!
//! Solving takes from well under a second (a single link) to a minute (the triple's
//! transitions) and runs inside the handler, blocking the node meanwhile: acceptable for a
//! node that is its own process and whose only output is the latched plan (no loop waits on
//! it; a late controller still gets the plan when it comes).

use pendulum_model::Rig;
use pendulum_msgs::{DiagnosticStatus, Header, Plan as PlanMsg, Time};
use pendulum_runtime::topics::RigTopics;
use pendulum_runtime::{Context, Message, Node, ParamDecl, ParamValue, Ports, Qos, Report};

use crate::plan::{cache_key, make_plan, to_msg, PlanFile};
use crate::planner::{PlanError, PlanRequest};
use crate::store::PlanStore;
use crate::tvlqr::LqWeights;
use crate::verify::VerifyOptions;

/// Input: plan requests.
pub const IN_REQUEST: usize = 0;
/// Output: the latched plan.
pub const OUT_PLAN: usize = 0;
/// Timer: `--once` is over.
const TIMER_ONCE: usize = 0;

/// What the planner node plans with.
#[derive(Debug, Clone)]
pub struct PlannerConfig {
    /// Topic namespace.
    pub ns: String,
    /// The rig file's text (hashed into each plan and its cache key).
    pub rig_text: String,
    /// The rig it parses to.
    pub rig: Rig,
    /// The transition planned at start-up; requests change its from, to, input weight,
    /// intervals and scheme.
    pub startup: PlanRequest,
    /// TVLQR weights of the gains.
    pub weights: LqWeights,
    /// Publish the start-up plan, then finish this long [s] later (requests are not served).
    pub once_linger_s: Option<f64>,
}

/// How the node got a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Found in the store.
    Store,
    /// Solved now.
    Solved,
}

/// The planner node (see the crate doc for its topics).
pub struct PlannerNode {
    name: String,
    topics: RigTopics,
    cfg: PlannerConfig,
    store: Option<Box<dyn PlanStore>>,
    published: u64,
    requests: u64,
    rejected: u64,
    from_store: u64,
    solved: u64,
    store_errors: u64,
    /// The last plan published: from, to, status, usable.
    last: Option<(String, String, String, bool)>,
}

impl PlannerNode {
    /// A planner of `cfg` that caches in `store` (`None`: always plans).
    pub fn new(cfg: PlannerConfig, store: Option<Box<dyn PlanStore>>) -> Self {
        let topics = RigTopics::new(&cfg.ns);
        PlannerNode {
            name: topics.node("planner"),
            topics,
            cfg,
            store,
            published: 0,
            requests: 0,
            rejected: 0,
            from_store: 0,
            solved: 0,
            store_errors: 0,
            last: None,
        }
    }

    /// Plans published so far.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Requests refused so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The plan of `req`: from the store if it holds one for this rig, request and weights,
    /// else solved (and stored when it converged). A store that fails is logged and
    /// bypassed.
    pub fn get(&mut self, req: &PlanRequest) -> Result<(PlanFile, Source), PlanError> {
        let key = cache_key(&self.cfg.rig_text, req, &self.cfg.weights);
        if let Some(store) = self.store.as_mut() {
            match store.load(&key) {
                Ok(Some(plan)) => {
                    log::info!(
                        "{} -> {} from cache {}",
                        req.from,
                        req.to,
                        store.location(&key)
                    );
                    self.from_store += 1;
                    return Ok((plan, Source::Store));
                }
                Ok(None) => {}
                Err(e) => {
                    self.store_errors += 1;
                    log::warn!("ignoring bad cache file {e}");
                }
            }
        }
        let plan = make_plan(
            &self.cfg.rig_text,
            &self.cfg.rig,
            req,
            &VerifyOptions::default(),
            &self.cfg.weights,
        )?;
        self.solved += 1;
        log::info!(
            "{} -> {}: {}, T = {:.4} s, {} iterations{}",
            req.from,
            req.to,
            plan.status,
            plan.duration,
            plan.total_iterations,
            if plan.usable() {
                ""
            } else {
                " — NOT USABLE (see status/verification)"
            }
        );
        if let (Some(store), true) = (self.store.as_mut(), plan.status.converged()) {
            if let Err(e) = store.save(&key, &plan) {
                self.store_errors += 1;
                log::warn!("cannot write cache {e}; the plan is published anyway");
            }
        }
        Ok((plan, Source::Solved))
    }

    /// Publishes `p` stamped `now` (when its request was handled: the node's clock does not
    /// move while it solves).
    fn publish(&mut self, p: &PlanFile, now: Time, ctx: &mut Context<'_>) {
        let header = Header {
            stamp: now,
            frame_id: p.rig_name.clone(),
        };
        ctx.publish(OUT_PLAN, to_msg(p, header));
        self.published += 1;
        self.last = Some((
            p.request.from.clone(),
            p.request.to.clone(),
            p.status.to_string(),
            p.usable(),
        ));
    }

    /// The request a `Plan` message with empty `times` asks for: the start-up request with
    /// its from, to, input weight, and (when given and valid) intervals and scheme.
    pub fn request_of(&self, m: &PlanMsg) -> PlanRequest {
        let mut r = self.cfg.startup.clone();
        r.from = m.from_equilibrium.clone();
        r.to = m.to_equilibrium.clone();
        r.r_weight = m.input_weight;
        if m.intervals >= 2 {
            r.intervals = m.intervals as usize;
        }
        if let Ok(s) = m.scheme.parse() {
            r.scheme = s;
        }
        r
    }
}

impl Node for PlannerNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<PlanMsg>(self.topics.node("plan_request"), Qos::LATCHED);
        p.output::<PlanMsg>(self.topics.plan(), Qos::LATCHED);
        p.timers = 1;
        p
    }

    fn start(&mut self, ctx: &mut Context<'_>) {
        let req = self.cfg.startup.clone();
        match self.get(&req) {
            Ok((p, _)) => {
                let now = ctx.now();
                self.publish(&p, now, ctx);
            }
            Err(e) => {
                log::error!("start-up plan {} -> {}: {e}", req.from, req.to);
                ctx.finish(1, format!("start-up plan {} -> {}: {e}", req.from, req.to));
                return;
            }
        }
        if let Some(s) = self.cfg.once_linger_s {
            let at = ctx.now().as_nanos() + (s * 1e9).round() as i64;
            ctx.set_timer(TIMER_ONCE, Time::from_nanos(at));
        }
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        let (IN_REQUEST, Message::Plan(m)) = (input, msg) else {
            return;
        };
        // A plan with points is an answer (someone else's, or latched), not a request.
        if !m.times.is_empty() || self.cfg.once_linger_s.is_some() {
            return;
        }
        self.requests += 1;
        let r = self.request_of(m);
        match self.get(&r) {
            Ok((p, _)) => {
                let now = ctx.now();
                self.publish(&p, now, ctx);
            }
            Err(e) => {
                self.rejected += 1;
                log::warn!("request {} -> {} rejected: {e}", r.from, r.to);
            }
        }
    }

    fn on_timer(&mut self, timer: usize, ctx: &mut Context<'_>) {
        if timer == TIMER_ONCE {
            ctx.finish(0, "--once: the plan was published");
        }
    }

    fn diagnostics(&self, r: &mut Report) {
        let (level, message) = match &self.last {
            None => (DiagnosticStatus::WARN, "no plan".to_string()),
            Some((from, to, status, usable)) => (
                if *usable && self.store_errors == 0 {
                    DiagnosticStatus::OK
                } else {
                    DiagnosticStatus::WARN
                },
                format!(
                    "{from} -> {to}: {status}{}",
                    if *usable { "" } else { ", not usable" }
                ),
            ),
        };
        r.status(level, message);
        r.value("plans_published", self.published);
        r.value("requests", self.requests);
        r.value("requests_rejected", self.rejected);
        r.value("cache_hits", self.from_store);
        r.value("solves", self.solved);
        r.value("cache_errors", self.store_errors);
    }

    /// The start-up request and the gains' weights, read-only: a request on the `plan_request`
    /// topic changes from, to, the input weight, intervals and scheme of one plan.
    fn parameters(&self) -> Vec<ParamDecl> {
        let s = &self.cfg.startup;
        let ro = ParamDecl::read_only;
        let text = |v: &str| ParamValue::String(v.to_string());
        let d = ParamValue::Double;
        vec![
            ro("rig", text(&self.cfg.rig.name), "the rig the plans are for"),
            ro(
                "from",
                text(&s.from),
                "start-up transition: from this equilibrium",
            ),
            ro(
                "to",
                text(&s.to),
                "start-up transition: to this equilibrium",
            ),
            ro(
                "r_weight",
                d(s.r_weight),
                "input weight R of the cost ∫(1 + R u²) dt [s⁴/m²]",
            ),
            ro("scheme", text(&s.scheme.to_string()), "collocation scheme"),
            ro(
                "intervals",
                ParamValue::Integer(s.intervals as i64),
                "collocation intervals",
            ),
            ro(
                "max_position_m",
                d(s.limits.position),
                "|y| bound of the plans [m]",
            ),
            ro(
                "duration_guesses",
                text(&format!("{:?}", s.duration_guesses)),
                "initial guesses of T [s]",
            ),
            ro("gain_r", d(self.cfg.weights.r), "TVLQR input weight R"),
            ro(
                "gain_q",
                text(&format!("{:?}", self.cfg.weights.q)),
                "TVLQR state weights (diagonal of Q)",
            ),
        ]
    }

    fn stop(&mut self, _ctx: &mut Context<'_>) {
        log::info!(
            "{} plans published ({} from cache, {} solved), {} requests, {} rejected",
            self.published,
            self.from_store,
            self.solved,
            self.requests,
            self.rejected
        );
    }
}
