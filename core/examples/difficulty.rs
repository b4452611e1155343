use timeless_core::lqr::{LqrTask, RiccatiOptimum};
fn main() {
    for &(n, m) in &[(8usize, 8usize), (64, 8)] {
        for &a in &[1.0, 1.5, 2.0, 3.0] {
            for &r in &[0.01, 0.1, 1.0] {
                let mut d = vec![];
                for seed in 0..3 {
                    let t = LqrTask::random_scaled(n, m, seed, a, r).unwrap();
                    let ric = RiccatiOptimum::solve(&t).unwrap();
                    d.push(t.zero_cost() / ric.cost);
                }
                println!("n {n} m {m} a {a} r {r}: difficulty {:?}", d.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>());
            }
        }
    }
}
