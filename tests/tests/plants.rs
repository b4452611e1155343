//! Another plant swapped in by the launch file alone: the cart-pole over the real processes.

use timeless_e2e::*;

#[test]
fn the_cart_pole_learns_in_sim_time_against_its_linearisation_reference() {
    let (dir, ns) = scratch("cartpole");
    let spec = LaunchSpec::new("cartpole", Clock::Sim)
        .with_viz(false)
        .set("plant", "simulator", "cartpole")
        .set("plant", "seed", 1)
        .set("perception", "err", 2.0)
        .set("perception", "seed", 1)
        .set("controller", "seed", 1)
        .set("learner", "episodes", 10)
        .set("learner", "seed", 1);
    let file = write_launch(&dir, &spec);
    run_to_end(&file, &ns, &dir.join("runs"), &[]);
    let rows = eval_rows(&dir.join("runs"));
    assert_eq!(rows.len(), 10);
    let (first, last) = (rows[0].0, rows[9].0);
    assert!(last < first, "eval_cost did not improve: {first} -> {last}");
    let ratios: Vec<f64> = rows.iter().map(|r| r.1).collect();
    assert!(ratios[9] <= 1.2, "eval / reference per episode: {ratios:?}");
    // dt = 20 ms is the plant's: perception delivered around it, in U[10, 40] ms.
    assert!(rows.iter().all(|r| r.2 >= 0.01 - 1e-9 && r.3 <= 0.04 + 1e-9));
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("runs/latest/results.json")).unwrap()).unwrap();
    let run = &results["runs"][0];
    assert_eq!(run["simulator"], "cartpole");
    assert!(run["optimum"].is_null(), "no closed form for the cart-pole");
    assert!(run["reference_cost"].as_f64().is_some_and(|r| r > 0.0));
    let angle = run["episodes"][9]["max_deviation"][1].as_f64().unwrap();
    assert!(angle < 0.2, "the pole left ±0.2 rad: {angle}");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}
