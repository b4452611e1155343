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
    let run = run_record(&dir.join("runs"));
    assert_eq!(run.episodes.len(), 10);
    let (first, last) = (run.episodes[0].eval_cost, run.episodes[9].eval_cost);
    assert!(last < first, "eval_cost did not improve: {first} -> {last}");
    let ratios = run.ratios();
    assert!(ratios[9] <= 1.2, "eval / reference per episode: {ratios:?}");
    // dt = 20 ms is the plant's: perception delivered around it, in U[10, 40] ms.
    let (lo, hi) = interval_range(&run);
    assert!(lo >= 0.01 - 1e-9 && hi <= 0.04 + 1e-9, "{lo} {hi}");
    assert_eq!(run.setup.simulator, "cartpole");
    assert!(run.references.optimum.is_none(), "no closed form for the cart-pole");
    assert!(run.references.reference_cost.is_some_and(|r| r > 0.0));
    let angle = run.episodes[9].max_deviation.as_ref().expect("the plant's rollouts")[1];
    assert!(angle < 0.2, "the pole left ±0.2 rad: {angle}");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

/// The MuJoCo plant, installed into the workspace's .venv by the README's set-up.
fn mujoco_plant() -> std::path::PathBuf {
    venv_bin("timeless-plant-mujoco")
}

#[test]
fn every_plant_keeps_the_contract() {
    let plant = bin_dir().join("timeless-plant");
    let mujoco = mujoco_plant();
    for command in [
        vec![plant.to_str().unwrap()],
        vec![plant.to_str().unwrap(), "--simulator", "cartpole"],
        vec![mujoco.to_str().unwrap()],
    ] {
        let (ok, out) = plant_check(&command);
        assert!(ok, "{command:?}:\n{out}");
        assert_eq!(out.matches("PASS").count(), 16, "{out}");
    }
}

#[test]
fn a_plant_that_leaves_a_helper_behind_fails_the_check_naming_it() {
    let script = format!("sleep 300 & exec {} \"$@\"", bin_dir().join("timeless-plant").display());
    let (ok, out) = plant_check(&["sh", "-c", &script, "sh"]);
    assert!(!ok, "{out}");
    assert!(out.contains("FAIL  nothing it started survives it") && out.contains("sleep"), "{out}");
    assert!(out.contains("PASS  Shutdown: exit 0 within 2 s"), "{out}");
}

#[test]
fn a_process_that_does_not_keep_the_contract_fails_the_check() {
    let out = std::process::Command::new(bin_dir().join("timeless-plant-check"))
        .args(["--spec-timeout", "2", "--", "sh", "-c", "sleep 20", "sh"])
        .output()
        .expect("running timeless-plant-check");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("FAIL  spec answered and well-formed"), "{text}");
}

#[test]
fn the_mujoco_cart_pole_learns_in_sim_time() {
    let (dir, ns) = scratch("mujoco");
    let spec = LaunchSpec::new("mujoco", Clock::Sim)
        .with_viz(false)
        .set("plant", "command", mujoco_plant().to_str().unwrap())
        .set("perception", "err", 2.0)
        .set("learner", "episodes", 5);
    let file = write_launch(&dir, &spec);
    run_to_end(&file, &ns, &dir.join("runs"), &[]);
    let run = run_record(&dir.join("runs"));
    let curve: Vec<f64> = run.episodes.iter().map(|e| e.eval_cost).collect();
    assert_eq!(curve.len(), 5);
    assert!(curve[4] < curve[0], "eval_cost did not improve: {curve:?}");
    assert_eq!(run.setup.simulator, "mujoco-cartpole");
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}

/// The Python plant reads its keys from the table msgs writes (keys.json): every key it would
/// use equals the Rust side's, for the stack's one robot and for a fleet robot.
#[test]
fn the_python_plant_spells_every_key_as_msgs_does() {
    let python = mujoco_plant().with_file_name("python");
    for robot in [None, Some(3u64)] {
        let arg = robot.map_or("None".to_string(), |r| r.to_string());
        let script = format!(
            "import json; from timeless_plant.keys import Keys, TABLE; k = Keys('lab/run1', {arg}); \
             print(json.dumps(dict([(n, getattr(k, n)) for n in TABLE['keys']] + [('heartbeat', k.heartbeat('plant')), ('alive', k.alive('plant'))])))"
        );
        let out = std::process::Command::new(&python).args(["-c", &script]).output().expect("running python");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let python_keys: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        let stack = timeless_msgs::Keys::new("lab/run1").unwrap();
        let keys = robot.map_or(stack.clone(), |r| stack.robot(r));
        assert_eq!(python_keys.as_object().unwrap().len(), timeless_msgs::KEY_TABLE.len() + 2);
        for entry in timeless_msgs::KEY_TABLE {
            assert_eq!(python_keys[entry.name], keys.of(entry), "{} of robot {robot:?}", entry.name);
        }
        assert_eq!(python_keys["heartbeat"], keys.heartbeat("plant").key());
        assert_eq!(python_keys["alive"], keys.alive("plant"));
    }
}

#[test]
fn the_pendulum_swings_up_over_the_stack_in_sim_time_bit_for_bit_as_in_process_where_its_linearisation_cannot() {
    use timeless_core::eval::rollout::RolloutEvaluator;
    use timeless_core::eval::Evaluate;
    use timeless_core::learner::{Learner, LearnerConfig, Method, ModelKind};
    use timeless_core::policy::{ControlLaw, LinearPolicy, Policy};
    use timeless_core::sim::environment::{Environment, EpisodeSeeds};
    use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
    use timeless_core::sim::plants::{FieldSimulator, Pendulum};
    use timeless_core::sim::simulator::Simulator;
    let (seed, episodes) = (2u64, 8usize);
    let (dir, ns) = scratch("swingup");
    // The launch file's swing-up defaults, with one network for the model (the ensemble's five
    // take longer than a test should).
    let spec = LaunchSpec::new("swingup", Clock::Sim)
        .with_viz(false)
        .set("plant", "simulator", "pendulum-swingup")
        .set("plant", "seed", seed as i64)
        .set("perception", "err", 2.0)
        .set("perception", "seed", seed as i64)
        .set("controller", "seed", seed as i64)
        .set("learner", "model", "mlp:32")
        .set("learner", "seed", seed as i64)
        .set("learner", "episodes", episodes as i64);
    // The same run in process, beside the stack's (each is deterministic on its own).
    let replica = std::thread::spawn(move || {
        let sim = FieldSimulator::pendulum_swingup(Pendulum::default(), seed);
        let judge = RolloutEvaluator::of_simulator(&sim);
        let task = sim.spec().clone();
        let mut env = Environment::from_simulator(Box::new(sim));
        let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.02, 2.0).unwrap();
        let mut config = LearnerConfig::for_task(Method::Ct, intervals, &task);
        config.model = ModelKind::Mlp { hidden: 32 };
        config.seed = seed;
        let mut learner = Learner::new(config, task).unwrap();
        (0..episodes)
            .map(|_| learner.run_episode(&mut env, &judge, EpisodeSeeds::all(seed)).unwrap().eval_cost)
            .collect::<Vec<f64>>()
    });
    let file = write_launch(&dir, &spec);
    run_to_end(&file, &ns, &dir.join("runs"), &[]);
    let run = run_record(&dir.join("runs"));
    assert_eq!((run.setup.simulator.as_str(), run.setup.model.as_str()), ("pendulum-swingup", "mlp:32"));
    let stack: Vec<f64> = run.episodes.iter().map(|e| e.eval_cost).collect();
    let in_process = replica.join().expect("the in-process replica");
    assert_eq!(stack, in_process, "the stack and the in-process learner differ");
    // Swung up: every start of the plant's evaluation set upright over the last 20 % of T.
    let rates: Vec<Option<f64>> = run.episodes.iter().map(|e| e.success_rate).collect();
    assert!(rates.contains(&Some(1.0)), "never swung up in {episodes} episodes: {rates:?}");
    // The LQR gain of the upright linearisation cannot: its cost is near doing nothing, and
    // saturated by the plant it gets no eval start up.
    let (zero, reference) = (run.references.zero_cost.unwrap(), run.references.reference_cost.unwrap());
    assert!(reference > 0.8 * zero, "reference {reference}, zero {zero}");
    let judge = RolloutEvaluator::of_simulator(&FieldSimulator::pendulum_swingup(Pendulum::default(), seed));
    let mut gain = LinearPolicy::zeros(2, 1, false).unwrap();
    gain.params_mut().copy_from_slice(judge.reference_gain().unwrap().as_slice());
    assert_eq!(judge.evaluate(&ControlLaw::Feedback(Box::new(gain))).success_rate, Some(0.0));
    assert!(processes_with(&ns).is_empty(), "orphans: {:?}", processes_with(&ns));
}
