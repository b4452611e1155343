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
    for seed in 0..2u64 {
        let task = LqrTask::random(n, m, seed).unwrap();
        let t = std::time::Instant::now();
        let ric = RiccatiOptimum::solve(&task).unwrap();
        let st = StaticOptimum::solve(&task, &ric).unwrap();
        let zero = task.zero_cost();
        println!("seed {seed}: J0 {zero:.3} J* {:.4} static {:.4} ({} it) difficulty {:.2} static/opt {:.4} [{:.2}s]", ric.cost, st.cost, st.iterations, zero / ric.cost, st.cost / ric.cost, t.elapsed().as_secs_f64());
        let mut env = Environment::new(task.clone());
        let iv = IntervalDistribution::new(timeless_core::intervals::IntervalKind::Uniform, 0.01, err).unwrap();
        let mut cfg = LearnerConfig::new(method, iv);
        cfg.seed = seed;
        let mut l = Learner::new(cfg, task.q.clone(), task.r.clone(), 1.0).unwrap();
        for e in 0..episodes {
            let o = l.run_episode(&mut env).unwrap();
            if e % 5 == 4 || e < 3 { println!("  ep {e}: eval/opt {:.4} eval/static {:.4} train {:.3}s", o.eval_cost / ric.cost, o.eval_cost / st.cost, o.train_seconds); }
        }
    }
}
