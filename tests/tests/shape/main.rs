//! The workspace's shape, checked on its sources: no file over 600 lines and no function over
//! 100 lines outside tests (Rust read by its items, `#[cfg(test)]` items skipped whole; Python by
//! its `ast`), and no two modules of a crate that import each other.

mod module_map;
mod rust_items;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use module_map::{ModuleMap, ModulePath};
use rust_items::SourceShape;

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

/// The lines of `path` outside its `#[cfg(test)]` items (those left empty).
fn code_lines(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).expect("a source file");
    SourceShape::of(&text).code(&text)
}

/// What is too long in one Rust file's text: the file, or a function outside its tests.
fn too_long_rust(name: &str, text: &str) -> Vec<String> {
    let shape = SourceShape::of(text);
    let mut long = Vec::new();
    let lines = shape.code_line_count(text);
    if lines > MAX_FILE_LINES {
        long.push(format!("{name}: {lines} lines"));
    }
    for (line, length, head) in &shape.functions {
        if *length > MAX_FN_LINES {
            long.push(format!("{name}:{line}: `{head}` is {length} lines"));
        }
    }
    long
}

/// Python files outside tests and virtual environments.
fn python_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            if !["target", ".git", ".venv", "node_modules", "tests", "__pycache__"].contains(&name.as_str()) {
                python_files(&path, out);
            }
        } else if name.ends_with(".py") && !name.starts_with("test_") {
            out.push(path);
        }
    }
}

/// Python's own parser, over every file named: each file's line count and every function's
/// (def to last line, decorators excluded, as Rust's count starts at `fn`).
const PYTHON_SHAPE: &str = r#"
import ast, sys
for path in sys.argv[1:]:
    text = open(path, encoding="utf-8").read()
    print(f"file\t{path}\t{len(text.splitlines())}\t")
    for node in ast.walk(ast.parse(text, path)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            print(f"fn\t{path}:{node.lineno}\t{node.end_lineno - node.lineno + 1}\t{node.name}")
"#;

/// What is too long in these Python files (`python3` must run: the check never passes unseen).
fn too_long_python(paths: &[PathBuf]) -> Vec<String> {
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg(PYTHON_SHAPE)
        .args(paths)
        .output()
        .expect("python3 runs (the Python shape check needs it)");
    assert!(out.status.success(), "python3's parser failed: {}", String::from_utf8_lossy(&out.stderr));
    let mut long = Vec::new();
    for row in String::from_utf8_lossy(&out.stdout).lines() {
        let cols: Vec<&str> = row.split('\t').collect();
        let length: usize = cols[2].parse().expect("a count");
        match cols[0] {
            "file" if length > MAX_FILE_LINES => long.push(format!("{}: {length} lines", cols[1])),
            "fn" if length > MAX_FN_LINES => long.push(format!("{}: `def {}` is {length} lines", cols[1], cols[3])),
            _ => {}
        }
    }
    long
}

#[test]
fn no_file_over_600_lines_and_no_function_over_100_outside_tests() {
    let mut files = Vec::new();
    rust_files(&workspace(), &mut files);
    assert!(files.len() > 50, "found {} files", files.len());
    let mut long = Vec::new();
    for path in files.iter().filter(|p| !is_test(p)) {
        let text = std::fs::read_to_string(path).expect("a source file");
        long.extend(too_long_rust(&path.display().to_string(), &text));
    }
    let mut python = Vec::new();
    python_files(&workspace(), &mut python);
    assert!(python.len() > 10, "found {} Python files", python.len());
    long.extend(too_long_python(&python));
    assert!(long.is_empty(), "too long:\n{}", long.join("\n"));
}

/// A function of `lines` lines in Rust (`indent` before each line).
fn planted_rust(lines: usize, indent: &str) -> String {
    let body: String = (0..lines - 2).map(|i| format!("{indent}    let _x{i} = {i};\n")).collect();
    format!("{indent}pub fn planted() {{\n{body}{indent}}}\n")
}

/// `text` with `planted` inserted after the first line that starts with `after`.
fn plant_after(text: &str, after: &str, planted: &str) -> String {
    let at = text.find(after).unwrap_or_else(|| panic!("no `{after}` to plant after"));
    let end = at + text[at..].find('\n').expect("a line end") + 1;
    format!("{}{planted}{}", &text[..end], &text[end..])
}

#[test]
fn a_planted_101_line_function_is_found_after_a_test_module_declaration() {
    let path = workspace().join("nodes/learner/src/lib.rs");
    let text = std::fs::read_to_string(&path).expect("the learner's lib.rs");
    assert!(text.contains("#[cfg(test)]\nmod tests;"), "the learner's lib.rs declares its tests first");
    assert!(too_long_rust("lib.rs", &text).is_empty(), "{:?}", too_long_rust("lib.rs", &text));
    let planted = plant_after(&text, "mod tests;", &planted_rust(101, ""));
    let found = too_long_rust("lib.rs", &planted);
    assert!(found.iter().any(|l| l.contains("`fn planted` is 101 lines")), "{found:?}");
    // 100 lines are allowed.
    assert!(too_long_rust("lib.rs", &plant_after(&text, "mod tests;", &planted_rust(100, ""))).is_empty());
}

#[test]
fn a_planted_101_line_function_is_found_after_a_test_only_function() {
    let path = workspace().join("core/src/kernels.rs");
    let text = std::fs::read_to_string(&path).expect("core's kernels.rs");
    let test_fn =
        text.find("#[cfg(test)]\nfn ").or_else(|| text.find("#[cfg(test)]\npub fn ")).expect("a test-only fn");
    let after_test_fn = &text[test_fn..];
    // Plant after the test-only function's closing line.
    let close = after_test_fn.find("\n}\n").expect("its end") + 3;
    let at = test_fn + close;
    let planted = format!("{}{}{}", &text[..at], planted_rust(101, ""), &text[at..]);
    let found = too_long_rust("kernels.rs", &planted);
    assert!(found.iter().any(|l| l.contains("`fn planted` is 101 lines")), "{found:?}");
    // A function inside the test-only one's place is not counted: the same inside a test item.
    let skipped = format!("{}#[cfg(test)]\n{}{}", &text[..at], planted_rust(101, ""), &text[at..]);
    assert!(too_long_rust("kernels.rs", &skipped).is_empty());
}

#[test]
fn a_planted_101_line_function_is_found_in_a_python_file_of_the_sdk() {
    let path = workspace().join("nodes/plant-sdk/src/timeless_plant/node.py");
    let text = std::fs::read_to_string(&path).expect("the SDK's node.py");
    let body: String = (0..100).map(|i| format!("    x{i} = {i}\n")).collect();
    let dir = std::env::temp_dir().join(format!("timeless-shape-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    let planted = dir.join("node.py");
    std::fs::write(&planted, format!("{text}\n\ndef planted():\n{body}")).expect("the planted copy");
    let found = too_long_python(std::slice::from_ref(&planted));
    std::fs::remove_dir_all(&dir).ok();
    assert!(found.iter().any(|l| l.contains("`def planted` is 101 lines")), "{found:?}");
    assert!(too_long_python(&[path]).is_empty());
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
    let crates: Vec<PathBuf> = crate_sources().into_iter().map(|(_, src)| src).collect();
    assert!(crates.len() >= 10, "{crates:?}");
    let mut cycles = Vec::new();
    for src in &crates {
        let known = modules(src);
        // Test-only files are test code: a test may import any layer.
        let edges: BTreeMap<&Vec<String>, BTreeSet<Vec<String>>> =
            known.iter().filter(|(_, p)| !is_test(p)).map(|(m, p)| (m, imports(m, p, &known))).collect();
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

/// Every workspace crate with a `src/`: its short name (`timeless-core` is `core`) and `src/`.
fn crate_sources() -> Vec<(String, PathBuf)> {
    let mut files = Vec::new();
    rust_files(&workspace(), &mut files);
    let mut out: Vec<(String, PathBuf)> = Vec::new();
    for dir in files.iter().filter_map(|p| p.parent()).filter(|d| d.ends_with("src")) {
        let manifest = dir.parent().map(|c| c.join("Cargo.toml"));
        let Some(manifest) = manifest.filter(|m| m.exists()) else { continue };
        if out.iter().any(|(_, src)| src == dir) {
            continue;
        }
        out.push((short_name(&manifest_table(&manifest)), dir.to_path_buf()));
    }
    out.sort();
    out
}

fn manifest_table(manifest: &Path) -> toml::Table {
    let text = std::fs::read_to_string(manifest).expect("a Cargo.toml");
    text.parse().unwrap_or_else(|e| panic!("{}: {e}", manifest.display()))
}

/// `timeless-core` → `core`; `workspace-hack` stays itself.
fn short_name(manifest: &toml::Table) -> String {
    let name = manifest["package"]["name"].as_str().expect("a package name");
    name.strip_prefix("timeless-").unwrap_or(name).to_string()
}

/// Each member's workspace dependencies (normal and build, by short name; workspace-hack aside).
fn crate_edges() -> BTreeMap<String, BTreeSet<String>> {
    let mut out = BTreeMap::new();
    for (name, src) in crate_sources() {
        let manifest = manifest_table(&src.parent().expect("a crate").join("Cargo.toml"));
        let mut deps = BTreeSet::new();
        for table in ["dependencies", "build-dependencies"] {
            for dep in manifest.get(table).and_then(|t| t.as_table()).into_iter().flat_map(|t| t.keys()) {
                if let Some(short) = dep.strip_prefix("timeless-") {
                    deps.insert(short.to_string());
                }
            }
        }
        out.insert(name, deps);
    }
    out.remove("workspace-hack");
    out
}

/// Each crate's module imports (`crate::…`, `super::…`), outside `#[cfg(test)]` items.
fn module_edges() -> BTreeMap<String, BTreeMap<ModulePath, BTreeSet<ModulePath>>> {
    let mut out = BTreeMap::new();
    for (name, src) in crate_sources().into_iter().filter(|(n, _)| n != "workspace-hack") {
        let known = modules(&src);
        // Test-only files (`tests.rs`, `*_tests.rs`) are test code, like `#[cfg(test)]` items.
        let edges =
            known.iter().filter(|(_, p)| !is_test(p)).map(|(m, p)| (m.clone(), imports(m, p, &known))).collect();
        out.insert(name, edges);
    }
    out
}

fn design_map() -> ModuleMap {
    let text = std::fs::read_to_string(workspace().join("docs/design.md")).expect("docs/design.md");
    let map = ModuleMap::parse(&text);
    assert!(map.crates.len() >= 12 && map.rows.len() >= 10, "the map's tables were not found: {map:?}");
    map
}

#[test]
fn every_import_is_one_the_module_map_in_design_md_allows_and_every_module_is_listed() {
    let found = design_map().violations(&crate_edges(), &module_edges());
    assert!(found.is_empty(), "docs/design.md's map and the code disagree:\n{}", found.join("\n"));
}

#[test]
fn a_planted_import_the_map_forbids_fails_naming_the_pair() {
    let map = design_map();
    let mut crates = crate_edges();
    let mut modules = module_edges();
    assert!(map.violations(&crates, &modules).is_empty());
    // core, pure math, depending on the wire crate.
    crates.get_mut("core").expect("core").insert("msgs".into());
    // A plant's task description importing the learner (sim sits below the learner).
    let task: ModulePath = vec!["sim".into(), "task".into()];
    modules.get_mut("core").expect("core").get_mut(&task).expect("sim::task").insert(vec!["learner".into()]);
    let found = map.violations(&crates, &modules);
    assert_eq!(
        found,
        [
            "crate core depends on msgs, which the map does not allow",
            "core: sim::task imports learner, which the map does not allow",
        ],
        "{found:?}"
    );
    // A module the table does not list.
    let mut unlisted = module_edges();
    unlisted.get_mut("node").expect("node").insert(vec!["planted".into()], BTreeSet::new());
    assert_eq!(map.violations(&crate_edges(), &unlisted), ["node: module planted is not in the module table"]);
}
