//! `timeless-exp` end to end: bad flags exit 2 naming the field; a tiny run writes the schema.

use std::process::Command;

fn exp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_timeless-exp"))
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("timeless-exp-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn bad_values_exit_2_and_name_the_field() {
    for (args, field) in [
        (vec!["exp2", "--methods", "ct,pg"], "method"),
        (vec!["exp2", "--intervals", "gaussian"], "intervals"),
        (vec!["exp1", "--seeds", "0"], "seeds"),
        (vec!["exp1", "--episodes", "0"], "episodes"),
        (vec!["exp1", "--policy-lr=-1"], "policy_lr"),
        (vec!["exp1", "--fit", "sgd"], "fit"),
        (vec!["bench", "--dts", "0.1,-1"], "dts"),
        (vec!["bench", "--sizes", "8x8"], "sizes"),
        (vec!["exp3", "--latencies", "gauss:1"], "latencies"),
        (vec!["exp3", "--seeds", "0"], "seeds"),
        (vec!["plants", "--models", "mlp:0"], "models"),
        (vec!["plants", "--seeds", "0"], "seeds"),
    ] {
        let out = exp().args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(field), "{args:?} should name `{field}`: {stderr}");
    }
}

#[test]
fn a_tiny_exp1_writes_results_in_the_shared_schema_and_figures() {
    let out = scratch("exp1");
    let status = exp()
        .args(["exp1", "--seeds", "1", "--episodes", "2", "--methods", "ct,dt,ce", "--policy-steps", "5", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(json["experiment"], "exp1");
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4 * 3, "4 dt × 3 methods × 1 seed");
    for run in runs {
        for key in
            ["method", "n", "m", "dt", "err", "intervals", "seed", "optimum", "static_optimum", "zero_cost", "episodes"]
        {
            assert!(run.get(key).is_some(), "missing {key}");
        }
        assert!(run["optimum"].as_f64().unwrap() <= run["static_optimum"].as_f64().unwrap());
        assert!(run["static_optimum"].as_f64().unwrap() < run["zero_cost"].as_f64().unwrap());
        let episodes = run["episodes"].as_array().unwrap();
        assert_eq!(episodes.len(), 2);
        for ep in episodes {
            assert!(ep["eval_cost"].as_f64().unwrap() >= run["optimum"].as_f64().unwrap() * (1.0 - 1e-9));
            assert!(ep["train_seconds"].as_f64().unwrap() >= 0.0);
        }
    }
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 12 * 2);
    for fig in ["fig1_exp1_learning.png", "fig2_exp1_train_time.png"] {
        let bytes = std::fs::read(out.join(fig)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{fig}");
    }
    let _ = std::fs::remove_dir_all(&out);
}
