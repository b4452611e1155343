//! The module map of docs/design.md as data: its crate table (which workspace crate may depend
//! on which) and its module table (which module of a crate may import which), read from the
//! markdown itself so that the document and the check cannot drift apart.

use std::collections::{BTreeMap, BTreeSet};

/// A module path inside a crate (`["sim", "task"]` is `sim::task`; the crate root is empty).
pub type ModulePath = Vec<String>;

/// One row of the module table: a crate's group of modules and what they may import (rows
/// with the same label are one group).
#[derive(Debug, Clone)]
pub struct ModuleRow {
    /// The crate (`core`, `node`, …).
    pub krate: String,
    /// The row's label, the word in parentheses after the crate (`core (math)`), if any.
    pub label: Option<String>,
    /// The modules it lists (each with all of its submodules unless those are listed elsewhere).
    pub modules: Vec<ModulePath>,
    /// What they may import besides each other: module paths, and labels of other rows.
    pub may_import: Vec<Allowed>,
}

/// One entry of a row's "may import" cell.
#[derive(Debug, Clone, PartialEq)]
pub enum Allowed {
    /// A module (and its submodules).
    Module(ModulePath),
    /// Every module of the row with this label.
    Row(String),
}

/// The map: crate edges and module rows.
#[derive(Debug, Default)]
pub struct ModuleMap {
    /// Crate → the workspace crates it may depend on.
    pub crates: BTreeMap<String, BTreeSet<String>>,
    /// The module table's rows.
    pub rows: Vec<ModuleRow>,
}

/// The backticked words of a cell, `a::{b, c}` expanded to `a`, `a::b`, `a::c`.
fn backticked(cell: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, part) in cell.split('`').enumerate() {
        if i % 2 == 0 {
            continue;
        }
        match part.split_once("::{") {
            Some((base, rest)) => {
                out.push(base.to_string());
                for sub in rest.trim_end_matches('}').split(',') {
                    out.push(format!("{base}::{}", sub.trim()));
                }
            }
            None => out.push(part.to_string()),
        }
    }
    out
}

fn path(text: &str) -> ModulePath {
    text.split("::").map(str::to_string).collect()
}

/// The cells of a markdown table row (`| a | b |`), or `None` for another line.
fn cells(line: &str) -> Option<Vec<String>> {
    let line = line.trim();
    let inner = line.strip_prefix('|')?.strip_suffix('|')?;
    Some(inner.split('|').map(|c| c.trim().to_string()).collect())
}

impl ModuleMap {
    /// Reads the two tables of `markdown`: the one headed `| crate | owns | may import |` and
    /// the one headed `| crate | modules | owns | may import |`.
    pub fn parse(markdown: &str) -> Self {
        let mut map = Self::default();
        let mut table = None;
        for line in markdown.lines() {
            let Some(cells) = cells(line) else {
                table = None;
                continue;
            };
            let header: Vec<&str> = cells.iter().map(String::as_str).collect();
            if header == ["crate", "owns", "may import"] || header == ["crate", "modules", "owns", "may import"] {
                table = Some(cells.len());
                continue;
            }
            if cells.iter().all(|c| c.chars().all(|ch| ch == '-' || ch == ':')) {
                continue;
            }
            match table {
                Some(3) => {
                    let krate = backticked(&cells[0]).pop().expect("a crate name in backticks");
                    map.crates.insert(krate, backticked(&cells[2]).into_iter().collect());
                }
                Some(4) => {
                    let (krate, label) = match cells[0].split_once('(') {
                        Some((k, l)) => (k.trim().to_string(), Some(l.trim_end_matches(')').trim().to_string())),
                        None => (cells[0].clone(), None),
                    };
                    let may_import = cells[3]
                        .split(',')
                        .map(str::trim)
                        .filter(|w| !w.is_empty() && *w != "—")
                        .map(|w| match w.strip_prefix('`') {
                            Some(m) => Allowed::Module(path(m.trim_end_matches('`'))),
                            None => Allowed::Row(w.to_string()),
                        })
                        .collect();
                    let modules = backticked(&cells[1]).iter().map(|m| path(m)).collect();
                    map.rows.push(ModuleRow { krate, label, modules, may_import });
                }
                _ => {}
            }
        }
        map
    }

    /// The row of `module` in `krate`: the one listing its longest prefix.
    pub fn row_of(&self, krate: &str, module: &[String]) -> Option<usize> {
        let mut best: Option<(usize, usize)> = None;
        for (i, row) in self.rows.iter().enumerate().filter(|(_, r)| r.krate == krate) {
            for listed in &row.modules {
                if module.starts_with(listed) && best.is_none_or(|(_, len)| listed.len() > len) {
                    best = Some((i, listed.len()));
                }
            }
        }
        best.map(|(i, _)| i)
    }

    /// Whether the map lists `module` itself (not only a parent of it).
    pub fn lists(&self, krate: &str, module: &[String]) -> bool {
        self.rows.iter().any(|r| r.krate == krate && r.modules.iter().any(|m| m == module))
    }

    /// Whether `from` may import `to` (both modules of `krate`).
    pub fn allows(&self, krate: &str, from: &[String], to: &[String]) -> bool {
        let (Some(a), Some(b)) = (self.row_of(krate, from), self.row_of(krate, to)) else {
            return false;
        };
        let same_group = self.rows[a].label.is_some() && self.rows[a].label == self.rows[b].label;
        a == b
            || same_group
            || self.rows[a].may_import.iter().any(|allowed| match allowed {
                Allowed::Module(m) => to.starts_with(m),
                Allowed::Row(label) => self.rows[b].label.as_deref() == Some(label.as_str()),
            })
    }

    /// Every crate edge and module import the map does not allow, and every module it does not
    /// list, one line each naming the pair (or the module).
    pub fn violations(
        &self,
        crate_edges: &BTreeMap<String, BTreeSet<String>>,
        module_edges: &BTreeMap<String, BTreeMap<ModulePath, BTreeSet<ModulePath>>>,
    ) -> Vec<String> {
        let mut out = Vec::new();
        for (krate, deps) in crate_edges {
            let Some(allowed) = self.crates.get(krate) else {
                out.push(format!("crate {krate} is not in the crate table"));
                continue;
            };
            for dep in deps.difference(allowed) {
                out.push(format!("crate {krate} depends on {dep}, which the map does not allow"));
            }
        }
        for (krate, modules) in module_edges {
            for (from, targets) in modules {
                if !from.is_empty() && !self.lists(krate, from) {
                    out.push(format!("{krate}: module {} is not in the module table", from.join("::")));
                }
                // The crate root re-exports what its modules define: it may name any of them.
                for to in targets.iter().filter(|_| !from.is_empty()) {
                    if !self.allows(krate, from, to) {
                        out.push(format!(
                            "{krate}: {} imports {}, which the map does not allow",
                            from.join("::"),
                            to.join("::")
                        ));
                    }
                }
            }
        }
        out
    }
}
