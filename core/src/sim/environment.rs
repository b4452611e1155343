//! The true environment of Algorithm 1, run exactly as the stack runs it in sim time: the
//! same schedule, initial state and exploration streams, the same simulator stepping, the same
//! transitions. An in-process experiment and a sim-time stack with the same seeds (and no
//! latency or drops) therefore produce the same data, bit for bit.

use crate::error::{CoreError, Result};
use crate::estimate::{Ekf, Estimation, Sensor};
use crate::lqr::LqrTask;
use crate::model::Dynamics;
use crate::policy::ControlLaw;
use crate::sim::intervals::IntervalDistribution;
use crate::sim::latency::{draw_captures, Pipeline};
use crate::sim::schedule;
use crate::sim::seeds::{self, Stream};
use crate::sim::simulator::{LqrSimulator, Simulator};
use crate::sim::task::TaskSpec;

/// The seeds of the streams an episode draws from: the stack's plant (x0), perception
/// (schedule) and controller (exploration) seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeSeeds {
    /// x0.
    pub plant: u64,
    /// The delivery schedule.
    pub perception: u64,
    /// Exploration noise.
    pub controller: u64,
}

impl EpisodeSeeds {
    /// One seed for every stream (what `timeless-exp` and `exp2 --stack` use).
    pub fn all(seed: u64) -> Self {
        Self { plant: seed, perception: seed, controller: seed }
    }

    /// Robot `robot`'s streams in a fleet (robot 0's are `self`'s).
    pub fn robot(self, robot: u64) -> Self {
        use crate::sim::seeds::robot_seed;
        Self {
            plant: robot_seed(self.plant, robot),
            perception: robot_seed(self.perception, robot),
            controller: robot_seed(self.controller, robot),
        }
    }
}

/// One delivered observation and the command that answered it.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Observation index within the episode.
    pub index: u64,
    /// Sample time.
    pub t: f64,
    /// State x(t) as the controller knew it: the measurement, or with an estimator its
    /// estimate (filtered, at t).
    pub x: Vec<f64>,
    /// What the sensor gave (`None` without a sensor: x is then exact).
    pub measured: Option<Vec<f64>>,
    /// The control in effect at t (the previous command: the plant is sampled before it applies
    /// the answer to this observation).
    pub u_applied: Vec<f64>,
    /// ẋ = f(x, u_applied).
    pub xdot: Vec<f64>,
    /// The command computed for this observation (`None` if it never arrived).
    pub command: Option<Vec<f64>>,
}

/// The simulated plant an in-process learner collects from (what judges its policies is an
/// `eval::Evaluate` beside it).
pub struct Environment {
    sim: Box<dyn Simulator>,
    pipeline: Option<Pipeline>,
    sensor: Option<Sensor>,
    estimation: Option<Estimation>,
}

impl std::fmt::Debug for Environment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Environment").field("simulator", &self.sim.name()).finish()
    }
}

impl Environment {
    /// An environment simulating the LQR `task` (exact ZOH steps; dt 0.01 is only declared).
    pub fn new(task: LqrTask) -> Self {
        let sim = LqrSimulator::new(task, 0.01).expect("a validated task has a valid spec");
        Self::from_simulator(Box::new(sim))
    }

    /// An environment around any simulator.
    pub fn from_simulator(sim: Box<dyn Simulator>) -> Self {
        Self { sim, pipeline: None, sensor: None, estimation: None }
    }

    /// Collects through a perception pipeline (frames captured on its schedule, each command
    /// answering a frame and holding from its delivery), as a sim-time stack with that
    /// perception does, instead of on the interval schedule.
    pub fn with_pipeline(mut self, pipeline: Pipeline) -> Self {
        self.pipeline = Some(pipeline);
        self
    }

    /// Adds N(0, σ²) measurement noise to every observed state (the samples and what the
    /// controller acts on; ẋ stays the plant's), as perception's `--obs-noise` does.
    pub fn with_observation_noise(mut self, sigma: f64) -> Self {
        // The full sensor with one σ draws what the scalar noise drew (σ = 0: nothing).
        self.sensor = Sensor::full(self.sim.spec().n(), sigma).ok().filter(|_| sigma > 0.0);
        self
    }

    /// Measures through `estimation`'s sensor, and the controller acts on its filter's
    /// estimate predicted to the actuation time (the model a rollout is given, or the prior).
    pub fn with_estimation(mut self, estimation: Estimation) -> Result<Self> {
        if estimation.sensor.n() != self.sim.spec().n() {
            return Err(CoreError::InvalidDimension {
                field: "sensor",
                reason: format!("for a state of dimension {}, not {}", estimation.sensor.n(), self.sim.spec().n()),
            });
        }
        self.sensor = Some(estimation.sensor.clone());
        self.estimation = Some(estimation);
        Ok(self)
    }

    /// Measures through `sensor` (its σ the truth) while the estimator keeps the sensor it was
    /// given (its σ the datasheet's): a declared noise level that is off.
    pub fn with_sensor(mut self, sensor: Sensor) -> Result<Self> {
        let declared = self.estimation.as_ref().map(|e| e.sensor.measured());
        if sensor.n() != self.sim.spec().n() || declared.is_some_and(|m| m != sensor.measured()) {
            return Err(CoreError::InvalidDimension {
                field: "sensor",
                reason: "must measure the state's dimension and the estimator's coordinates".into(),
            });
        }
        self.sensor = Some(sensor);
        Ok(self)
    }

    /// The estimator's process noise with a learned model from now on (ignored without
    /// estimation or for another dimension).
    pub fn set_model_noise(&mut self, process_noise: &[f64]) {
        if let Some(estimation) = self.estimation.as_mut().filter(|e| e.sensor.n() == process_noise.len()) {
            estimation.config.process_noise = process_noise.to_vec();
        }
    }

    /// What the sensor gives of the simulator's state, and the state the controller knows: the
    /// measurement itself without an estimator.
    fn observe(&self, seed: u64, episode: u64, index: u64) -> (Vec<f64>, Option<Vec<f64>>) {
        let x = self.sim.state();
        match &self.sensor {
            None => (x.to_vec(), None),
            Some(sensor) => {
                let y = seeds::measure(sensor, x, seed, episode, index);
                let mut known = x.to_vec();
                for (j, i) in sensor.measured().iter().enumerate() {
                    known[*i] = y[j];
                }
                (known, Some(y))
            }
        }
    }

    /// The task the simulator declares.
    pub fn spec(&self) -> &TaskSpec {
        self.sim.spec()
    }

    /// One episode: perception's schedule of `intervals`, x0 from the plant's stream, at each
    /// delivery the sample (x, the control in effect, ẋ) and then the command
    /// `law(t, x)` + exploration noise, held until the next delivery (zero-order hold, exact).
    /// With a sensor's estimation, the estimator predicts with `model` (`None`: its prior).
    pub fn rollout(
        &mut self,
        seeds: EpisodeSeeds,
        episode: u64,
        intervals: &IntervalDistribution,
        law: &ControlLaw,
        exploration_std: f64,
        model: Option<&dyn Dynamics>,
    ) -> Result<Vec<Sample>> {
        let mut filter = self.filter(model.is_some())?;
        let prior = self.estimation.as_ref().map(|e| e.prior(self.sim.m())).transpose()?;
        let model: Option<&dyn Dynamics> = model.or(prior.as_ref().map(|p| p as &dyn Dynamics));
        if let Some(pipeline) = self.pipeline.clone() {
            return self.rollout_through(&pipeline, seeds, episode, law, exploration_std, filter.as_mut().zip(model));
        }
        let horizon = self.sim.horizon();
        let mut rng = seeds::rng(seeds.perception, Stream::Schedule, episode, 0);
        let due = schedule::draw(intervals, horizon, 0.0, 0.0, &mut rng);
        let x0 = seeds::initial_state(seeds.plant, episode, &self.sim.spec().x0);
        self.sim.reset(&x0);
        let (mut t, mut scratch) = (0.0, Vec::new());
        let mut samples = Vec::with_capacity(due.len());
        for d in &due {
            self.sim.advance(d.sample_at - t)?;
            t = d.sample_at;
            let (mut x, measured) = self.observe(seeds.perception, episode, d.index);
            if let (Some(filter), Some(model), Some(y)) = (filter.as_mut(), model, &measured) {
                x = estimate(filter, model, t, y, t)?.unwrap_or(x);
            }
            let sim = &mut self.sim;
            let mut u = vec![0.0; sim.m()];
            law.control_into(t, &x, &mut u, &mut scratch);
            seeds::add_exploration(&mut u, exploration_std, seeds.controller, episode, d.index);
            if !u.iter().all(|v| v.is_finite()) {
                u.fill(0.0); // the controller's safe command
            }
            samples.push(Sample {
                index: d.index,
                t,
                x,
                measured,
                u_applied: sim.control().to_vec(),
                xdot: sim.derivative(),
                command: Some(u.clone()),
            });
            sim.set_control(&u);
            // The estimator runs on what the plant applies (clipped to its bounds).
            if let Some(filter) = filter.as_mut() {
                filter.command(t, sim.control());
            }
        }
        self.sim.advance(horizon - t)?;
        Ok(samples)
    }

    /// The estimator's filter for this episode (none without estimation).
    fn filter(&self, learned: bool) -> Result<Option<Ekf>> {
        self.estimation.as_ref().map(|e| e.filter(self.sim.m(), learned)).transpose()
    }

    /// [`Environment::rollout`] through a pipeline: at each capture the sample (x, the control
    /// in effect, ẋ); at its delivery the command law(t, x_captured) + exploration.
    fn rollout_through(
        &mut self,
        pipeline: &Pipeline,
        seeds: EpisodeSeeds,
        episode: u64,
        law: &ControlLaw,
        exploration_std: f64,
        mut estimator: Option<(&mut Ekf, &dyn Dynamics)>,
    ) -> Result<Vec<Sample>> {
        let horizon = self.sim.horizon();
        let mut rng = seeds::rng(seeds.perception, Stream::Schedule, episode, 0);
        let due = draw_captures(&pipeline.capture, &pipeline.latency, pipeline.delivery, horizon, &mut rng).due;
        let x0 = seeds::initial_state(seeds.plant, episode, &self.sim.spec().x0);
        self.sim.reset(&x0);
        let mut events: Vec<(f64, bool, usize)> = Vec::with_capacity(2 * due.len());
        for (k, d) in due.iter().enumerate() {
            events.push((d.sample_at, false, k));
            events.push((d.deliver_at, true, k));
        }
        // Captures before deliveries at the same instant (a zero latency samples, then acts).
        events.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let (mut t, mut scratch) = (0.0, Vec::new());
        let mut samples: Vec<Sample> = Vec::with_capacity(due.len());
        for (at, delivery, k) in events {
            self.sim.advance(at - t)?;
            t = t.max(at);
            if !delivery {
                let (x, measured) = self.observe(seeds.perception, episode, due[k].index);
                let sim = &self.sim;
                samples.push(Sample {
                    index: due[k].index,
                    t,
                    x,
                    measured,
                    u_applied: sim.control().to_vec(),
                    xdot: sim.derivative(),
                    command: None,
                });
                continue;
            }
            // The controller hears of the capture now: it updates at the capture time and
            // acts on the estimate predicted to now.
            let mut acted_on = samples[k].x.clone();
            if let (Some((filter, model)), Some(y)) = (estimator.as_mut(), samples[k].measured.clone()) {
                let captured = samples[k].t;
                if let Some(x_hat) = estimate(filter, *model, captured, &y, t)? {
                    acted_on = x_hat;
                    samples[k].x = filter.belief().map_or(acted_on.clone(), |b| b.x.as_slice().to_vec());
                }
            }
            let sim = &mut self.sim;
            let mut u = vec![0.0; sim.m()];
            law.control_into(t, &acted_on, &mut u, &mut scratch);
            seeds::add_exploration(&mut u, exploration_std, seeds.controller, episode, due[k].index);
            if !u.iter().all(|v| v.is_finite()) {
                u.fill(0.0);
            }
            sim.set_control(&u);
            if let Some((filter, _)) = estimator.as_mut() {
                filter.command(t, sim.control());
            }
            samples[k].command = Some(u);
        }
        self.sim.advance(horizon - t)?;
        Ok(samples)
    }
}

/// The filter's update on measurement `y` captured at `captured`, and its estimate predicted
/// to `now` (`None` if it has no belief: every measurement so far was skipped).
fn estimate(filter: &mut Ekf, model: &dyn Dynamics, captured: f64, y: &[f64], now: f64) -> Result<Option<Vec<f64>>> {
    filter.measure(model, captured, y)?;
    Ok(filter.predict_to(model, now)?.map(|x| x.as_slice().to_vec()))
}
