//! The episode loop of Algorithm 1: collect, fit the model, learn the policy, evaluate.

use std::time::Instant;

use super::{smooth_samples, transitions_with, Learner};
use crate::error::Result;
use crate::estimate::SmootherModel;
use crate::eval::Evaluate;
use crate::sim::environment::{Environment, EpisodeSeeds};
use timeless_record::{EpisodeResult, IntervalStats, TrainPhases};

impl Learner {
    /// One full episode of Algorithm 1 on the simulated `env`, collected exactly as the stack
    /// collects it in sim time (see [`Environment::rollout`]), its policy scored by `judge`.
    pub fn run_episode(
        &mut self,
        env: &mut Environment,
        judge: &dyn Evaluate,
        seeds: EpisodeSeeds,
    ) -> Result<EpisodeResult> {
        self.run_fleet_episode(env, judge, seeds, 1)
    }

    /// One episode of a fleet of `robots` on the same task: every robot runs the current policy
    /// with its own streams (`seeds.robot(i)`), and one update learns from all of their samples,
    /// as the stack's fleet does. A fleet of one is [`Self::run_episode`].
    pub fn run_fleet_episode(
        &mut self,
        env: &mut Environment,
        judge: &dyn Evaluate,
        seeds: EpisodeSeeds,
        robots: u64,
    ) -> Result<EpisodeResult> {
        let law = self.control_law();
        let (mut hs, mut samples, mut transitions) = (Vec::new(), 0, Vec::new());
        if let Some(estimation) = &self.config.estimation {
            env.set_model_noise(&estimation.config.process_noise);
        }
        let model = self.estimation_model();
        for robot in 0..robots {
            let episode = self.episodes as u64;
            let (intervals, exploration) = (&self.config.intervals, self.config.exploration_std);
            let mut collected =
                env.rollout(seeds.robot(robot), episode, intervals, &law, exploration, model.as_deref())?;
            if let Some(estimation) = &self.config.estimation {
                let smoother = match estimation.smoother {
                    SmootherModel::Prior => None,
                    SmootherModel::Learned => model.as_deref(),
                };
                smooth_samples(&mut collected, estimation, smoother, self.task.m())?;
            }
            hs.extend(collected.windows(2).map(|w| w[1].t - w[0].t));
            samples += collected.len();
            transitions.extend(transitions_with(
                &collected,
                self.config.method,
                self.config.derivatives,
                &self.task.cost.periodic,
            ));
        }
        drop(model);
        self.update_filter_noise(&transitions);
        let prepared = Instant::now();
        let model_spread = self.model_spread(&transitions);
        self.observe(transitions)?;
        let prepare = prepared.elapsed().as_secs_f64();
        let train_seconds = self.train()?;
        let phases = TrainPhases { prepare, ..self.phases };
        let eval_cost = self.evaluate(judge);
        let outcome = EpisodeResult {
            eval_cost,
            train_seconds,
            samples: Some(samples as u64),
            intervals: Some(IntervalStats::of(&hs)),
            policy_steps: self.last_tally(),
            phases: Some(phases),
            ridge_lambda: self.regression.chosen_lambda(),
            model_fit: self.flow_fit,
            model_spread,
            ..EpisodeResult::new(self.episodes as u64)
        };
        self.episodes += 1;
        Ok(outcome)
    }
}
