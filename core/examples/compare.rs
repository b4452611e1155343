use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use timeless_core::gradient::*;
use timeless_core::lqr::*;
use timeless_core::model::AffineModel;
use timeless_core::ode::SolveOptions;
use timeless_core::policy::*;
fn main() {
    let (n, m) = (64, 8);
    let task = LqrTask::random(n, m, 0).unwrap();
    let ric = RiccatiOptimum::solve(&task).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let x0 = DMatrix::from_fn(n, 8, |_, _| StandardNormal.sample(&mut rng));
    for scale in [0.0, 0.5] {
        let pol = LinearPolicy::from_gain(&(ric.gain(0.5) * scale)).unwrap();
        let model = AffineModel::new(task.a.clone(), task.b.clone());
        let mut g_ct = vec![0.0; pol.params().len()];
        let mut cl = ClosedLoopCost::new(&model, &pol, &task.q, &task.r, 8, 1.0 / 8.0);
        let rep = AdjointGradient::new(SolveOptions::dopri5(1e-6, 1e-8)).gradient(&mut cl, &x0, 1.0, &mut g_ct).unwrap();
        println!("scale {scale}: CT cost {:.4} steps {:?} |g| {:.4}", rep.cost, rep.forward, g_ct.iter().map(|v| v * v).sum::<f64>().sqrt());
        for dt in [0.1, 0.01, 0.001] {
            let z = ZohStep::new(&task, dt).unwrap();
            let one = AffineModel::new(z.phi, z.gamma);
            let mut g = vec![0.0; pol.params().len()];
            let mut cl = ClosedLoopCost::new(&one, &pol, &task.q, &task.r, 8, 1.0 / 8.0);
            let rep = DiscreteBptt::new(dt).unwrap().gradient(&mut cl, &x0, 1.0, &mut g).unwrap();
            let diff: f64 = g.iter().zip(&g_ct).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            let cos: f64 = g.iter().zip(&g_ct).map(|(a, b)| a * b).sum::<f64>() / (g.iter().map(|v| v*v).sum::<f64>().sqrt() * g_ct.iter().map(|v| v*v).sum::<f64>().sqrt());
            println!("  dt {dt}: DT cost {:.4} rel diff {:.4} cos {:.5}", rep.cost, diff / g_ct.iter().map(|v| v * v).sum::<f64>().sqrt(), cos);
        }
    }
}
