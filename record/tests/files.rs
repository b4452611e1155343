//! The record reads every results.json the project has committed, and writes what it reads.

use timeless_record::{files, EpisodeResult, IntervalStats, LatencyScore, References, RunResult, RunSetup};

fn committed() -> Vec<std::path::PathBuf> {
    let figures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/figures");
    let mut found = Vec::new();
    for entry in std::fs::read_dir(figures).unwrap().flatten() {
        let path = entry.path().join("results.json");
        if path.exists() {
            found.push(path);
        }
    }
    found
}

#[test]
fn every_committed_results_file_reads() {
    let paths = committed();
    assert!(paths.len() >= 10, "{paths:?}");
    for path in &paths {
        let results = files::read_results(path).unwrap_or_else(|e| panic!("{e}"));
        assert!(results.runs.iter().all(|r| !r.episodes.is_empty()), "{}", path.display());
        let references =
            results.runs.iter().filter(|r| r.references.reference_cost.is_some() || r.references.optimum.is_some());
        assert_eq!(references.count(), results.runs.len(), "{}: references lost on reading", path.display());
    }
}

#[test]
fn a_row_writes_flat_names_and_reads_back_exactly() {
    let setup = RunSetup {
        method: "ct".into(),
        simulator: "lqr".into(),
        model: "affine".into(),
        n: 2,
        m: 1,
        dt: 0.01,
        err: 2.0,
        intervals: "uniform".into(),
        seed: 3,
    };
    let refs = References {
        optimum: Some(1.0 / 3.0),
        static_optimum: None,
        zero_cost: Some(2.0),
        reference_cost: Some(1.0 / 3.0),
    };
    let mut run = RunResult::new(setup, refs);
    let latency = LatencyScore { cost: 0.1 + 0.2, std_error: f64::NAN, compensated: None, no_latency: Some(0.3) };
    run.episodes.push(EpisodeResult {
        latency: Some(latency),
        intervals: Some(IntervalStats::of(&[0.005, 0.02])),
        samples: Some(80),
        attempts: Some(1),
        eval_cost: 1.0 / 7.0,
        ..EpisodeResult::new(0)
    });
    run.episodes.push(EpisodeResult { eval_cost: 0.25, ..EpisodeResult::new(1) });
    let results = timeless_record::ExperimentResults { experiment: "stack".into(), runs: vec![run.clone()] };
    let text = String::from_utf8(files::results_json(&results).unwrap()).unwrap();
    for name in
        ["\"eval_latency\": 0.30000000000000004", "\"eval_no_latency\": 0.3", "\"interval_max\": 0.02", "\"optimum\""]
    {
        assert!(text.contains(name), "{name} in {text}");
    }
    let dir = std::env::temp_dir().join(format!("timeless-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("results.json"), &text).unwrap();
    let back = files::read_results(&dir.join("results.json")).unwrap();
    let row = &back.runs[0].episodes[0];
    assert_eq!((row.eval_cost, row.samples, row.intervals), (1.0 / 7.0, Some(80), run.episodes[0].intervals));
    let score = row.latency.expect("the score reads back");
    assert!(score.std_error.is_nan() && score.cost == 0.1 + 0.2 && score.no_latency == Some(0.3));
    assert_eq!(back.runs[0].episodes[1].latency, None);
    assert_eq!(back.runs[0].references, refs);
    let csv = String::from_utf8(files::eval_csv(&back.runs[0]).unwrap()).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], files::EVAL_CSV_COLUMNS.join(","));
    assert!(
        lines[1]
            .starts_with("0,0.14285714285714285,0.3333333333333333,0.42857142857142855,0.0,80,0.005,0.0125,0.02,,1,"),
        "{}",
        lines[1]
    );
    assert!(lines[2].starts_with("1,0.25,"), "{}", lines[2]);
    std::fs::remove_dir_all(&dir).unwrap();
}
