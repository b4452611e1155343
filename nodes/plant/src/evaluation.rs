//! The plant's evaluations of the learner's policies: each version scored once (by a job, off
//! the machine's thread), cached, and published once the task's references are known.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use timeless_core::eval::{Evaluate, Evaluation, LatencyScore, References};
use timeless_core::policy::ControlLaw;
use timeless_core::sim::latency::Pipeline;
use timeless_msgs::{Eval, Header, PerceptionSpec, PolicyMsg};
use timeless_node::wire;

/// How many scored versions are kept to answer a re-sent policy.
const CACHED_VERSIONS: usize = 64;

/// What to do with a policy message.
pub enum Request {
    /// Its version was scored already: publish that again.
    Cached,
    /// Score it with this job (to run off the machine's thread).
    Score(ScoreJob),
    /// Nothing (no evaluator, or its job is already running).
    Nothing,
}

/// A policy's scoring: its version, its evaluation, and its cost through perception's pipeline.
pub type ScoreJob = Box<dyn FnOnce() -> (u64, Evaluation, Option<LatencyScore>) + Send>;

/// The evaluator, the references, and the versions scored, being scored and published.
pub struct EvaluationCache {
    evaluator: Option<Arc<dyn Evaluate>>,
    references: Option<References>,
    /// The seconds the job that found `references` took.
    references_seconds: Option<f64>,
    /// Versions whose evaluation has been published.
    published: BTreeSet<u64>,
    evaluated: BTreeMap<u64, (Evaluation, Option<LatencyScore>)>,
    pipeline: Option<Pipeline>,
    evaluating: BTreeSet<u64>,
}

impl EvaluationCache {
    /// A cache scoring with `evaluator` (`None`: it scores nothing).
    pub fn new(evaluator: Option<Arc<dyn Evaluate>>) -> Self {
        Self {
            evaluator,
            references: None,
            references_seconds: None,
            published: BTreeSet::new(),
            evaluated: BTreeMap::new(),
            pipeline: None,
            evaluating: BTreeSet::new(),
        }
    }

    /// The evaluator, if this plant scores policies.
    pub fn evaluator(&self) -> Option<Arc<dyn Evaluate>> {
        self.evaluator.clone()
    }

    /// Stops scoring (a fleet's robots other than 0).
    pub fn disable(&mut self) {
        self.evaluator = None;
    }

    /// What to do with policy `msg`, whose law is `law`.
    pub fn request(&mut self, msg: &PolicyMsg, law: ControlLaw) -> Request {
        if self.evaluated.contains_key(&msg.version) {
            // A re-sent policy (a retried episode): answer again from the cache.
            return Request::Cached;
        }
        let Some(evaluator) = self.evaluator.clone() else { return Request::Nothing };
        if !self.evaluating.insert(msg.version) {
            return Request::Nothing;
        }
        let version = msg.version;
        let pipeline = self.pipeline.clone();
        let model = msg.model.as_ref().map(wire::model_from_msg);
        Request::Score(Box::new(move || {
            let evaluation = evaluator.evaluate(&law);
            (version, evaluation, pipeline.and_then(|p| evaluator.under_latency(&law, &p, model.as_ref())))
        }))
    }

    /// Perception's spec: policies are also scored through its pipeline, if it runs one.
    pub fn perception(&mut self, spec: &PerceptionSpec) {
        let pipeline = wire::pipeline_from_spec(spec);
        if pipeline != self.pipeline {
            tracing::info!(latency = ?spec.latency_dist, "scoring policies through perception's pipeline too");
        }
        self.pipeline = pipeline;
    }

    /// A job scored `version`.
    pub fn evaluated(&mut self, version: u64, evaluation: Evaluation, latency: Option<LatencyScore>) {
        self.evaluating.remove(&version);
        self.evaluated.insert(version, (evaluation, latency));
        while self.evaluated.len() > CACHED_VERSIONS {
            self.evaluated.pop_first();
        }
    }

    /// Whether `version` can be published (scored, and the references known).
    pub fn ready(&self, version: u64) -> bool {
        self.references.is_some() && self.evaluated.contains_key(&version)
    }

    /// The evaluation message of `version` (which must be [`Self::ready`]), marked published.
    pub fn message(&mut self, header: Header, version: u64) -> Option<Eval> {
        let (Some(refs), Some((evaluation, latency))) = (self.references, self.evaluated.get(&version)) else {
            return None;
        };
        self.published.insert(version);
        let mut msg = wire::eval_msg(header, version, evaluation, &refs, latency.as_ref());
        msg.references_seconds = self.references_seconds;
        Some(msg)
    }

    /// References from a job (the quick ones never replace complete ones that came first);
    /// returns the versions held back for want of them, to publish now.
    pub fn references_known(&mut self, refs: References, seconds: f64) -> Vec<u64> {
        if self.references.is_some_and(|known| known.static_optimum.is_some() && refs.static_optimum.is_none()) {
            return Vec::new();
        }
        tracing::info!(seconds, static_optimum = refs.static_optimum.is_some(), "the task's references are known");
        self.references = Some(refs);
        self.references_seconds = Some(seconds);
        // A version already answered is re-sent only when its policy is (the learner asks
        // again for one it missed).
        self.evaluated.keys().filter(|v| !self.published.contains(v)).copied().collect()
    }
}
