//! The workspace's shape, checked on its sources: no file over 600 lines and no function over
//! 100 lines outside tests, and no two modules of a crate that import each other.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

const MAX_FILE_LINES: usize = 600;
const MAX_FN_LINES: usize = 100;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the workspace").to_path_buf()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            if !["target", ".git", ".venv", "node_modules"].contains(&name.as_str()) {
                rust_files(&path, out);
            }
        } else if name.ends_with(".rs") {
            out.push(path);
        }
    }
}

/// Test code: integration tests, examples, and unit-test modules.
fn is_test(path: &Path) -> bool {
    let text = path.to_string_lossy();
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    text.contains("/tests/") || text.contains("/examples/") || name == "tests.rs" || name.ends_with("_tests.rs")
}

/// The lines of `path` before its `#[cfg(test)]` module.
fn code_lines(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).expect("a source file");
    text.lines().take_while(|l| !l.starts_with("#[cfg(test)]")).map(String::from).collect()
}

/// Every function's length: from its `fn` line to the `}` at the same indentation (rustfmt's).
fn functions(lines: &[String]) -> Vec<(usize, usize, String)> {
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let body = line.trim_start();
        let is_fn = ["fn ", "pub fn ", "pub(crate) fn ", "async fn ", "pub async fn ", "unsafe fn ", "pub unsafe fn "]
            .iter()
            .any(|p| body.starts_with(p));
        if !is_fn || body.ends_with(';') {
            continue;
        }
        let indent = &line[..line.len() - body.len()];
        if let Some(end) = lines[i..].iter().position(|l| l.as_str() == format!("{indent}}}")) {
            out.push((i + 1, end + 1, body.chars().take(60).collect()));
        }
    }
    out
}

#[test]
fn no_file_over_600_lines_and_no_function_over_100_outside_tests() {
    let mut files = Vec::new();
    rust_files(&workspace(), &mut files);
    assert!(files.len() > 50, "found {} files", files.len());
    let mut long = Vec::new();
    for path in files.iter().filter(|p| !is_test(p)) {
        let lines = code_lines(path);
        if lines.len() > MAX_FILE_LINES {
            long.push(format!("{}: {} lines", path.display(), lines.len()));
        }
        for (line, length, head) in functions(&lines) {
            if length > MAX_FN_LINES {
                long.push(format!("{}:{line}: `{head}` is {length} lines", path.display()));
            }
        }
    }
    assert!(long.is_empty(), "too long:\n{}", long.join("\n"));
}

/// Module paths of a crate's `src/` files (`a/b.rs` and `a/b/mod.rs` are `a::b`).
fn modules(src: &Path) -> BTreeMap<Vec<String>, PathBuf> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut out = BTreeMap::new();
    for path in files {
        let rel = path.strip_prefix(src).expect("inside src").with_extension("");
        let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
        if parts.first().is_some_and(|p| p == "bin") {
            continue;
        }
        if parts.last().is_some_and(|p| ["mod", "lib", "main"].contains(&p.as_str())) {
            parts.pop();
        }
        out.insert(parts, path);
    }
    out
}

/// The modules `path` (module `me`) names with `crate::…` or `super::…`.
fn imports(me: &[String], path: &Path, known: &BTreeMap<Vec<String>, PathBuf>) -> BTreeSet<Vec<String>> {
    let text = code_lines(path).join("\n");
    let mut out = BTreeSet::new();
    let parent: Vec<String> = me[..me.len().saturating_sub(1)].to_vec();
    for (prefix, base) in [("crate::", Vec::new()), ("super::", parent)] {
        for (at, _) in text.match_indices(prefix) {
            let rest = &text[at + prefix.len()..];
            let words: Vec<String> = rest
                .split("::")
                .map(|w| w.chars().take_while(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_').collect())
                .take_while(|w: &String| !w.is_empty())
                .collect();
            let mut target = base.clone();
            target.extend(words);
            while !target.is_empty() && !known.contains_key(&target) {
                target.pop();
            }
            if !target.is_empty() && target != me && !me.starts_with(&target) {
                out.insert(target);
            }
        }
    }
    out
}

#[test]
fn no_two_modules_import_each_other() {
    let mut crates = Vec::new();
    let mut manifests = Vec::new();
    rust_files(&workspace(), &mut manifests);
    for dir in manifests.iter().filter_map(|p| p.parent()).filter(|d| d.ends_with("src")) {
        if dir.parent().is_some_and(|c| c.join("Cargo.toml").exists()) && !crates.contains(&dir.to_path_buf()) {
            crates.push(dir.to_path_buf());
        }
    }
    assert!(crates.len() >= 10, "{crates:?}");
    let mut cycles = Vec::new();
    for src in &crates {
        let known = modules(src);
        let edges: BTreeMap<&Vec<String>, BTreeSet<Vec<String>>> =
            known.iter().map(|(m, p)| (m, imports(m, p, &known))).collect();
        // Module pairs, and the crate's top-level modules (its layers).
        let top = |m: &Vec<String>| m.first().cloned().unwrap_or_default();
        let mut layers: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (a, targets) in &edges {
            for b in targets {
                if edges.get(b).is_some_and(|back| back.contains(*a)) && *a < b {
                    cycles.push(format!("{}: {} <-> {}", src.display(), a.join("::"), b.join("::")));
                }
                if top(a) != top(b) {
                    layers.entry(top(a)).or_default().insert(top(b));
                }
            }
        }
        for (a, targets) in &layers {
            for b in targets.iter().filter(|b| *a < **b) {
                if layers.get(b).is_some_and(|back| back.contains(a)) {
                    cycles.push(format!("{}: layers {a} <-> {b}", src.display()));
                }
            }
        }
    }
    assert!(cycles.is_empty(), "modules that import each other:\n{}", cycles.join("\n"));
}
