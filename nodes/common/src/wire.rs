//! Wire ↔ core policies: the one mapping, in both directions.

use nalgebra::DMatrix;
use thiserror::Error;
use timeless_core::learner::{Learner, Method, PolicyKind as CorePolicyKind};
use timeless_core::policy::{ControlLaw, LinearPolicy, MlpPolicy, Policy};
use timeless_msgs::{Header, PolicyKind, PolicyMsg};

/// A wire policy that cannot be used here.
#[derive(Debug, Error)]
pub enum PolicyError {
    /// Its dimensions do not match the plant.
    #[error("policy is for (n, m) = ({0}, {1}), the plant is ({2}, {3})")]
    Shape(usize, usize, usize, usize),
    /// The core rejected it.
    #[error(transparent)]
    Core(#[from] timeless_core::CoreError),
}

/// The control law of a wire policy, for a plant of dimensions (n, m).
pub fn law_from_msg(msg: &PolicyMsg, n: usize, m: usize) -> Result<ControlLaw, PolicyError> {
    let check = |pn: usize, pm: usize| if (pn, pm) == (n, m) { Ok(()) } else { Err(PolicyError::Shape(pn, pm, n, m)) };
    Ok(match &msg.kind {
        PolicyKind::Linear { n: pn, m: pm, bias } => {
            check(*pn, *pm)?;
            let mut p = LinearPolicy::zeros(n, m, *bias)?;
            p.params_mut().copy_from_slice(&msg.params);
            ControlLaw::Feedback(Box::new(p))
        }
        PolicyKind::Mlp { n: pn, m: pm, hidden, horizon, u_max, periodic } => {
            check(*pn, *pm)?;
            let periodic = periodic.as_deref().unwrap_or(&[]);
            let mut p = MlpPolicy::with_inputs(n, m, *hidden, *horizon, periodic, 0)?;
            if let Some(u_max) = u_max {
                p = p.bounded(u_max.clone())?;
            }
            p.params_mut().copy_from_slice(&msg.params);
            ControlLaw::Feedback(Box::new(p))
        }
        PolicyKind::TimeVaryingLinear { n: pn, m: pm, knots } => {
            check(*pn, *pm)?;
            let gains = msg.params.chunks(m * n).map(|c| DMatrix::from_column_slice(m, n, c)).collect();
            ControlLaw::TimeVarying { knots: knots.clone(), gains }
        }
    })
}

/// The wire form of a learner's current controller ([`Learner::control_law`]).
pub fn policy_msg(header: Header, version: u64, learner: &Learner) -> PolicyMsg {
    let config = learner.config();
    let (n, m) = (learner.policy().n_inputs(), learner.policy().n_outputs());
    let (kind, params) = match learner.control_law() {
        ControlLaw::TimeVarying { knots, gains } => {
            let params = gains.iter().flat_map(|g| g.as_slice().to_vec()).collect();
            (PolicyKind::TimeVaryingLinear { n, m, knots }, params)
        }
        ControlLaw::Feedback(policy) => {
            let kind = match (config.method, config.policy) {
                (Method::Ce, _) => PolicyKind::Linear { n, m, bias: false },
                (_, CorePolicyKind::Linear { bias }) => PolicyKind::Linear { n, m, bias },
                (
                    _,
                    CorePolicyKind::Mlp { hidden }
                    | CorePolicyKind::MlpTime { hidden }
                    | CorePolicyKind::MlpBounded { hidden },
                ) => {
                    let mlp = policy.as_mlp().expect("an mlp policy kind builds an MlpPolicy");
                    PolicyKind::Mlp {
                        n,
                        m,
                        hidden,
                        horizon: mlp.horizon(),
                        u_max: mlp.u_max().map(<[f64]>::to_vec),
                        periodic: (!mlp.periodic().is_empty()).then(|| mlp.periodic().to_vec()),
                    }
                }
                (_, CorePolicyKind::TvLinear { .. }) => unreachable!("a time-varying gain's law is TimeVarying"),
            };
            (kind, policy.params().to_vec())
        }
    };
    // CT's model is one of ẋ: a controller can integrate it past a stale observation.
    let model = config.method.fits_derivative().then(|| {
        let model = learner.model();
        timeless_msgs::LinearModelMsg {
            n,
            m,
            wx: model.wx().as_slice().to_vec(),
            wu: model.wu().as_slice().to_vec(),
            bias: model.bias().as_slice().to_vec(),
        }
    });
    PolicyMsg { header, version, kind, params, exploration_std: config.exploration_std, model }
}

/// The core model of a wire model.
pub fn model_from_msg(msg: &timeless_msgs::LinearModelMsg) -> timeless_core::model::AffineModel {
    let (n, m) = (msg.n, msg.m);
    timeless_core::model::AffineModel::with_bias(
        DMatrix::from_column_slice(n, n, &msg.wx),
        DMatrix::from_column_slice(n, m, &msg.wu),
        nalgebra::DVector::from_column_slice(&msg.bias),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use timeless_core::learner::LearnerConfig;
    use timeless_core::sim::intervals::IntervalDistribution;

    #[test]
    fn a_learners_policy_survives_the_wire_and_computes_the_same_control() {
        let config = LearnerConfig::new(Method::Ct, IntervalDistribution::consistent(0.01).unwrap());
        let learner =
            Learner::new(config, timeless_core::lqr::LqrTask::random(3, 2, 0).unwrap().task_spec(0.01).unwrap())
                .unwrap();
        let msg = policy_msg(Header::new(0, 0.0), 3, &learner);
        let decoded = timeless_msgs::decode::<PolicyMsg>(&timeless_msgs::encode(&msg)).unwrap();
        let law = law_from_msg(&decoded, 3, 2).unwrap();
        assert_eq!(law.control(0.0, &[1.0, 2.0, 3.0]), vec![0.0, 0.0]);
        assert!(matches!(law_from_msg(&decoded, 4, 2), Err(PolicyError::Shape(3, 2, 4, 2))));
    }

    #[test]
    fn an_mlp_with_time_as_an_input_survives_the_wire_and_still_depends_on_t() {
        let mut config = LearnerConfig::new(Method::Ct, IntervalDistribution::consistent(0.01).unwrap());
        config.policy = CorePolicyKind::MlpTime { hidden: 4 };
        let task = timeless_core::lqr::LqrTask::random(3, 2, 0).unwrap().task_spec(0.01).unwrap();
        let mut learner = Learner::new(config, task).unwrap();
        let mut snapshot = learner.snapshot();
        snapshot.params.iter_mut().enumerate().for_each(|(i, p)| *p = 0.1 * (i as f64).sin());
        learner.resume(snapshot, Vec::new()).unwrap();
        let msg = policy_msg(Header::new(0, 0.0), 1, &learner);
        assert!(matches!(msg.kind, PolicyKind::Mlp { horizon: Some(_), .. }));
        let decoded = timeless_msgs::decode::<PolicyMsg>(&timeless_msgs::encode(&msg)).unwrap();
        let law = law_from_msg(&decoded, 3, 2).unwrap();
        let x = [1.0, -0.5, 0.3];
        for t in [0.0, 0.4] {
            assert_eq!(law.control(t, &x), learner.control_law().control(t, &x));
        }
        assert_ne!(law.control(0.0, &x), law.control(0.4, &x), "time is not an input");
    }

    #[test]
    fn a_bounded_mlp_survives_the_wire_with_its_bounds() {
        let mut config = LearnerConfig::new(Method::Ct, IntervalDistribution::consistent(0.02).unwrap());
        config.policy = CorePolicyKind::MlpBounded { hidden: 4 };
        let sim = timeless_core::sim::plants::FieldSimulator::pendulum_swingup(Default::default(), 0);
        let task = timeless_core::sim::simulator::Simulator::spec(&sim).clone();
        let mut learner = Learner::new(config.clone(), task).unwrap();
        let mut snapshot = learner.snapshot();
        snapshot.params.iter_mut().enumerate().for_each(|(i, p)| *p = 3.0 * (i as f64).sin());
        learner.resume(snapshot, Vec::new()).unwrap();
        let msg = policy_msg(Header::new(0, 0.0), 1, &learner);
        assert!(matches!(&msg.kind, PolicyKind::Mlp { u_max: Some(u), .. } if u == &vec![2.5]), "{:?}", msg.kind);
        let decoded = timeless_msgs::decode::<PolicyMsg>(&timeless_msgs::encode(&msg)).unwrap();
        let law = law_from_msg(&decoded, 2, 1).unwrap();
        for x in [[3.0, 1.0], [-2.0, 8.0], [0.1, -0.1]] {
            let u = law.control(0.0, &x);
            assert_eq!(u, learner.control_law().control(0.0, &x));
            assert!(u[0].abs() < 2.5, "{u:?}");
        }
        let lqr = timeless_core::lqr::LqrTask::random(3, 2, 0).unwrap().task_spec(0.01).unwrap();
        assert!(Learner::new(config, lqr).is_err(), "an unbounded plant has no u_max to squash into");
    }
}

/// The core task of a wire spec (checked: a malformed spec is an error naming the field).
pub fn task_from_spec(spec: &timeless_msgs::PlantSpec) -> Result<timeless_core::sim::task::TaskSpec, PolicyError> {
    use timeless_core::sim::task::{InitialDistribution, QuadraticCost, TaskSpec};
    let (n, m) = (spec.n, spec.m);
    let cost = QuadraticCost {
        q: DMatrix::from_column_slice(n, n, &spec.q),
        r: DMatrix::from_column_slice(m, m, &spec.r),
        x_star: nalgebra::DVector::from_column_slice(&spec.x_star),
        u_star: nalgebra::DVector::from_column_slice(&spec.u_star),
        periodic: spec.periodic.clone().unwrap_or_default(),
    };
    let x0 = match &spec.x0 {
        timeless_msgs::X0Distribution::Normal { mean, std } => {
            InitialDistribution::Normal { mean: mean.clone(), std: std.clone() }
        }
        timeless_msgs::X0Distribution::Uniform { low, high } => {
            InitialDistribution::Uniform { low: low.clone(), high: high.clone() }
        }
    };
    let task = TaskSpec {
        horizon: spec.horizon,
        cost,
        x0,
        dt: spec.dt,
        state_names: spec.state_names.clone(),
        control_names: spec.control_names.clone(),
        u_max: spec.u_max.clone(),
        region: spec.region.clone(),
        // The plant judges success; the agent's task needs no notion of it.
        success: None,
    };
    task.validate()?;
    Ok(task)
}

/// The wire spec of a core task.
pub fn spec_from_task(
    task: &timeless_core::sim::task::TaskSpec,
    simulator: &str,
    mode: timeless_msgs::ClockMode,
) -> timeless_msgs::PlantSpec {
    use timeless_core::sim::task::InitialDistribution;
    let x0 = match &task.x0 {
        InitialDistribution::Normal { mean, std } => {
            timeless_msgs::X0Distribution::Normal { mean: mean.clone(), std: std.clone() }
        }
        InitialDistribution::Uniform { low, high } => {
            timeless_msgs::X0Distribution::Uniform { low: low.clone(), high: high.clone() }
        }
    };
    timeless_msgs::PlantSpec {
        header: Header::new(0, 0.0),
        n: task.n(),
        m: task.m(),
        horizon: task.horizon,
        q: task.cost.q.as_slice().to_vec(),
        r: task.cost.r.as_slice().to_vec(),
        x_star: task.cost.x_star.as_slice().to_vec(),
        u_star: task.cost.u_star.as_slice().to_vec(),
        x0,
        dt: task.dt,
        simulator: simulator.to_string(),
        mode,
        state_names: task.state_names.clone(),
        control_names: task.control_names.clone(),
        u_max: task.u_max.clone(),
        region: task.region.clone(),
        robot: None,
        periodic: task.cost.periodic.iter().any(|p| *p).then(|| task.cost.periodic.clone()),
    }
}

/// `eval` of policy `version`: its evaluation, the task's references and its latency score,
/// as the plant publishes them.
pub fn eval_msg(
    header: Header,
    version: u64,
    evaluation: &timeless_core::eval::Evaluation,
    refs: &timeless_record::References,
    latency: Option<&timeless_record::LatencyScore>,
) -> timeless_msgs::Eval {
    timeless_msgs::Eval {
        header,
        // The policy of version v is the one trained after episode v − 1 (version 0: none yet).
        episode: version.saturating_sub(1),
        policy_version: version,
        eval_cost: evaluation.cost,
        optimum: refs.optimum,
        static_optimum: refs.static_optimum,
        zero_cost: refs.zero_cost,
        reference_cost: refs.reference_cost,
        max_deviation: evaluation.max_deviation.clone(),
        success_rate: evaluation.success_rate,
        eval_latency: latency.map(|l| l.cost),
        eval_latency_se: latency.map(|l| l.std_error),
        eval_latency_compensated: latency.and_then(|l| l.compensated),
        eval_no_latency: latency.and_then(|l| l.no_latency),
        method: String::new(),
        references_seconds: None,
    }
}

/// The references and the latency score an `eval` carries.
pub fn eval_scores(eval: &timeless_msgs::Eval) -> (timeless_record::References, Option<timeless_record::LatencyScore>) {
    let refs = timeless_record::References {
        optimum: eval.optimum,
        static_optimum: eval.static_optimum,
        zero_cost: eval.zero_cost,
        reference_cost: eval.reference_cost,
    };
    let latency = eval.eval_latency.map(|cost| timeless_record::LatencyScore {
        cost,
        std_error: eval.eval_latency_se.unwrap_or(f64::NAN),
        compensated: eval.eval_latency_compensated,
        no_latency: eval.eval_no_latency,
    });
    (refs, latency)
}

/// The pipeline perception's spec describes, if it runs one (an empirical distribution, known
/// only by its sample count, is not reconstructed).
pub fn pipeline_from_spec(spec: &timeless_msgs::PerceptionSpec) -> Option<timeless_core::sim::latency::Pipeline> {
    use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
    use timeless_core::sim::latency::{DeliveryPolicy, LatencyDistribution};
    let latency = LatencyDistribution::parse(spec.latency_dist.as_deref()?).ok()?;
    let capture = match spec.intervals.parse::<IntervalKind>().ok()? {
        IntervalKind::Normal => IntervalDistribution::normal(spec.dt, spec.jitter).ok()?,
        kind => IntervalDistribution::new(kind, spec.dt, spec.err).ok()?,
    };
    let delivery =
        if spec.delivery.as_deref() == Some("freshest") { DeliveryPolicy::Freshest } else { DeliveryPolicy::Fifo };
    Some(timeless_core::sim::latency::Pipeline { capture, latency, delivery })
}
