use timeless_core::lqr::{LqrTask, RiccatiOptimum, StaticOptimum};
fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let (n, m, a, r) = (args[0] as usize, args[1] as usize, args[2], args[3]);
    let t = LqrTask::random_scaled(n, m, 0, a, r).unwrap();
    let ric = RiccatiOptimum::solve(&t).unwrap();
    let s = std::time::Instant::now();
    let st = StaticOptimum::solve(&t, &ric).unwrap();
    println!("n {n} a {a} r {r}: difficulty {:.2} static/opt {:.4} [{:.1}s]", t.zero_cost() / ric.cost, st.cost / ric.cost, s.elapsed().as_secs_f64());
}
