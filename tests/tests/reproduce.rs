//! `timeless-exp reproduce --quick` writes every file the docs link to under docs/figures.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use timeless_e2e::{bin_dir, scratch};

/// Screenshots of the Rerun viewer: taken by hand, no command writes them.
const SCREENSHOTS: &[&str] = &["viewer.png", "viewer-mujoco-cartpole.png"];

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every file under docs/figures that README.md or a page of docs/ links to, relative to it.
/// A link to a folder names no file; a link to nothing committed fails here.
fn linked_figures() -> BTreeSet<String> {
    let root = workspace();
    let mut pages = vec![root.join("README.md")];
    for entry in std::fs::read_dir(root.join("docs")).expect("docs/") {
        let path = entry.expect("docs entry").path();
        if path.extension().is_some_and(|e| e == "md") {
            pages.push(path);
        }
    }
    let committed = root.join("docs/figures");
    let mut linked = BTreeSet::new();
    for page in pages {
        let text = std::fs::read_to_string(&page).expect("a doc page");
        for (at, _) in text.match_indices("figures/") {
            let rest = &text[at + "figures/".len()..];
            let end = rest.find(|c: char| ")]`,\"'".contains(c) || c.is_whitespace()).unwrap_or(rest.len());
            let target = rest[..end].trim_end_matches(['.', '/']);
            if target.is_empty() || target.starts_with('<') {
                continue;
            }
            let path = committed.join(target);
            assert!(path.exists(), "{} links to figures/{target}, which is not committed", page.display());
            if path.is_file() {
                linked.insert(target.to_string());
            }
        }
    }
    linked
}

#[test]
fn reproduce_quick_writes_every_linked_figure() {
    // The links first: a broken one fails before the reproduction runs.
    let linked = linked_figures();
    assert!(linked.len() >= 20, "the docs link to only {} figures: {linked:?}", linked.len());
    let bins = bin_dir();
    let (dir, _) = scratch("reproduce");
    let out = dir.join("figures");
    let output = Command::new(bins.join("timeless-exp"))
        .args(["reproduce", "--quick", "--out"])
        .arg(&out)
        .current_dir(workspace())
        .output()
        .expect("running timeless-exp reproduce");
    let log = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "reproduce --quick failed:\n{log}");

    let missing: Vec<&String> =
        linked.iter().filter(|f| !SCREENSHOTS.contains(&f.as_str()) && !out.join(f).is_file()).collect();
    assert!(missing.is_empty(), "reproduce --quick did not write {missing:?}\n{log}");
    for screenshot in SCREENSHOTS {
        assert!(workspace().join("docs/figures").join(screenshot).is_file(), "{screenshot} is not committed");
    }

    // Each folder says what wrote it.
    let listed = Command::new(bins.join("timeless-exp")).args(["reproduce", "--list"]).output().expect("--list");
    let list = String::from_utf8_lossy(&listed.stdout);
    for folder in list.lines().filter_map(|l| l.split_whitespace().next()) {
        let provenance = std::fs::read_to_string(out.join(folder).join("reproduced.json"))
            .unwrap_or_else(|e| panic!("{folder}/reproduced.json: {e}"));
        let value: serde_json::Value = serde_json::from_str(&provenance).expect("reproduced.json is JSON");
        assert_eq!(value["quick"], true, "{folder}: {provenance}");
        assert!(value["command"].as_str().is_some_and(|c| c.starts_with("timeless-exp ")), "{provenance}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
