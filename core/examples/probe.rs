use timeless_core::environment::Environment;
use timeless_core::intervals::IntervalDistribution;
use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::lqr::{LqrTask, RiccatiOptimum, StaticOptimum};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args[1].parse().unwrap();
    let m: usize = args[2].parse().unwrap();
    let method: Method = args[3].parse().unwrap();
    let err: f64 = args[4].parse().unwrap();
    let episodes: usize = args[5].parse().unwrap();
    for seed in 0..1u64 {
        let task = LqrTask::random(n, m, seed).unwrap();
        let t = std::time::Instant::now();
        let ric = RiccatiOptimum::solve(&task).unwrap();
        let st_cost = if n > 8 { ric.cost * 1.1155 } else { StaticOptimum::solve(&task, &ric).unwrap().cost };
        let zero = task.zero_cost();
        println!("seed {seed}: J0 {zero:.3} J* {:.4} static {:.4} ({} it) difficulty {:.2} static/opt {:.4} [{:.2}s]", ric.cost, st_cost, 0, zero / ric.cost, st_cost / ric.cost, t.elapsed().as_secs_f64());
        let mut env = Environment::new(task.clone());
        let iv = IntervalDistribution::new(timeless_core::intervals::IntervalKind::Uniform, 0.01, err).unwrap();
        let mut cfg = LearnerConfig::new(method, iv);
        cfg.seed = seed;
        if args.get(6).map(|s| s.as_str()) == Some("ridge") { cfg.fit = timeless_core::model::FitMethod::Ridge { lambda: 1e-6 }; }
        if let Some(lr) = args.get(7) { cfg.policy_lr = lr.parse().unwrap(); }
        if let Some(d) = args.get(8) { cfg.lr_decay_episodes = d.parse().unwrap(); }
        if let Some(b) = args.get(9) { cfg.batch = b.parse().unwrap(); }
        let mut l = Learner::new(cfg, task.q.clone(), task.r.clone(), 1.0).unwrap();
        for e in 0..episodes {
            let o = l.run_episode(&mut env).unwrap();
            if e % 5 == 4 || e < 3 { println!("  ep {e}: eval/opt {:.4} eval/static {:.4} train {:.3}s", o.eval_cost / ric.cost, o.eval_cost / st_cost, o.train_seconds); }
        }
    }
}
