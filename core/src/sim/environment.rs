//! The true environment of Algorithm 1, run exactly as the stack runs it in sim time: the
//! same schedule, initial state and exploration streams, the same simulator stepping, the same
//! transitions. An in-process experiment and a sim-time stack with the same seeds (and no
//! latency or drops) therefore produce the same data, bit for bit.

use crate::error::Result;
use crate::lqr::LqrTask;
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
    /// State x(t).
    pub x: Vec<f64>,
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
    obs_noise: f64,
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
        Self { sim, pipeline: None, obs_noise: 0.0 }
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
        self.obs_noise = sigma;
        self
    }

    /// The task the simulator declares.
    pub fn spec(&self) -> &TaskSpec {
        self.sim.spec()
    }

    /// One episode: perception's schedule of `intervals`, x0 from the plant's stream, at each
    /// delivery the sample (x, the control in effect, ẋ) and then the command
    /// `law(t, x)` + exploration noise, held until the next delivery (zero-order hold, exact).
    pub fn rollout(
        &mut self,
        seeds: EpisodeSeeds,
        episode: u64,
        intervals: &IntervalDistribution,
        law: &ControlLaw,
        exploration_std: f64,
    ) -> Result<Vec<Sample>> {
        if let Some(pipeline) = self.pipeline.clone() {
            return self.rollout_through(&pipeline, seeds, episode, law, exploration_std);
        }
        let sim = &mut self.sim;
        let horizon = sim.horizon();
        let mut rng = seeds::rng(seeds.perception, Stream::Schedule, episode, 0);
        let due = schedule::draw(intervals, horizon, 0.0, 0.0, &mut rng);
        let x0 = seeds::initial_state(seeds.plant, episode, &sim.spec().x0);
        sim.reset(&x0);
        let (mut t, mut scratch) = (0.0, Vec::new());
        let mut samples = Vec::with_capacity(due.len());
        for d in &due {
            sim.advance(d.sample_at - t)?;
            t = d.sample_at;
            let mut x = sim.state().to_vec();
            seeds::add_observation_noise(&mut x, self.obs_noise, seeds.perception, episode, d.index);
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
                u_applied: sim.control().to_vec(),
                xdot: sim.derivative(),
                command: Some(u.clone()),
            });
            sim.set_control(&u);
        }
        sim.advance(horizon - t)?;
        Ok(samples)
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
    ) -> Result<Vec<Sample>> {
        let sim = &mut self.sim;
        let horizon = sim.horizon();
        let mut rng = seeds::rng(seeds.perception, Stream::Schedule, episode, 0);
        let due = draw_captures(&pipeline.capture, &pipeline.latency, pipeline.delivery, horizon, &mut rng).due;
        let x0 = seeds::initial_state(seeds.plant, episode, &sim.spec().x0);
        sim.reset(&x0);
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
            sim.advance(at - t)?;
            t = t.max(at);
            if !delivery {
                let mut x = sim.state().to_vec();
                seeds::add_observation_noise(&mut x, self.obs_noise, seeds.perception, episode, due[k].index);
                samples.push(Sample {
                    index: due[k].index,
                    t,
                    x,
                    u_applied: sim.control().to_vec(),
                    xdot: sim.derivative(),
                    command: None,
                });
                continue;
            }
            let mut u = vec![0.0; sim.m()];
            law.control_into(t, &samples[k].x, &mut u, &mut scratch);
            seeds::add_exploration(&mut u, exploration_std, seeds.controller, episode, due[k].index);
            if !u.iter().all(|v| v.is_finite()) {
                u.fill(0.0);
            }
            sim.set_control(&u);
            samples[k].command = Some(u);
        }
        sim.advance(horizon - t)?;
        Ok(samples)
    }
}
