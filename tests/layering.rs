//! The crate's top-level modules form layers that only point down.
//!
//! Every `crate::…` path in `src/` (a `use`, a path in code, a grouped `use crate::{…}`, and `super::`
//! chains that climb out of a top-level module) is an edge from the module of its file to the
//! module it names. The order below, bottom to top, is the one ARCHITECTURE.md writes down; an edge
//! to a module at or above its own layer fails the test, with the file and line, which also rules
//! out every cycle. A new top-level module must be placed in the order (and in ARCHITECTURE.md)
//! before the test passes. Comments are not code: a doc link to a higher layer is allowed.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The layers, bottom to top.
const LAYERS: &[&str] = &[
    "check",
    "clock",
    "runtime",
    "p2os",
    "sonar",
    "vision",
    "fusion",
    "control",
    "pipeline",
    "sim",
    "telemetry",
    "config",
    "daemon",
];

/// One reference from a file to a top-level module.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Edge {
    to: String,
    line: usize,
}

/// The text with `//` comments (line and doc comments) blanked, keeping line breaks; string
/// literals are kept as they are, so a `//` inside one (`"ws://…"`) does not start a comment.
fn strip_comments(src: &str) -> String {
    let mut out = String::with_capacity(src.len());
    let mut in_str = false;
    let mut chars = src.chars().peekable();
    while let Some(c) = chars.next() {
        if in_str {
            out.push(c);
            match c {
                '\\' => {
                    if let Some(n) = chars.next() {
                        out.push(n);
                    }
                }
                '"' => in_str = false,
                _ => {}
            }
            continue;
        }
        match c {
            '"' => {
                in_str = true;
                out.push(c);
            }
            '\'' => {
                // A char literal ('"', '\\', '\u{2f}') is copied whole; a lifetime is left alone.
                out.push(c);
                let mut look = chars.clone();
                match (look.next(), look.next()) {
                    (Some('\\'), Some(_)) => {
                        // The backslash and the escaped character, then through the closing quote.
                        for n in chars.by_ref().take(2) {
                            out.push(n);
                        }
                        for n in chars.by_ref() {
                            out.push(n);
                            if n == '\'' {
                                break;
                            }
                        }
                    }
                    (Some(_), Some('\'')) => {
                        for _ in 0..2 {
                            if let Some(n) = chars.next() {
                                out.push(n);
                            }
                        }
                    }
                    _ => {}
                }
            }
            '/' if chars.peek() == Some(&'/') => {
                for n in chars.by_ref() {
                    if n == '\n' {
                        out.push('\n');
                        break;
                    }
                }
            }
            _ => out.push(c),
        }
    }
    out
}

fn ident_at(s: &str) -> Option<&str> {
    let end = s
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    (end > 0).then(|| &s[..end])
}

/// The top-level modules `code` (comments already stripped) refers to, with their lines, from a
/// file whose module path is `path` (`["p2os", "link"]` for `src/p2os/link/mod.rs`).
fn references(code: &str, path: &[String]) -> Vec<Edge> {
    let line_of = |at: usize| code[..at].matches('\n').count() + 1;
    let mut edges = Vec::new();
    let bytes = code.as_bytes();
    let mut i = 0;
    while i < code.len() {
        let boundary = i == 0 || !(bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_');
        let rest = &code[i..];
        if boundary && rest.starts_with("crate::") {
            let after = &rest["crate::".len()..];
            if let Some(group) = after.strip_prefix('{') {
                // `crate::{a::X, b}`: the first name of each element at depth one.
                let mut depth = 0usize;
                let mut start = true;
                for (k, c) in group.char_indices() {
                    match c {
                        '{' => depth += 1,
                        '}' if depth == 0 => break,
                        '}' => depth -= 1,
                        ',' if depth == 0 => start = true,
                        c if c.is_whitespace() => {}
                        _ if start && depth == 0 => {
                            if let Some(name) = ident_at(&group[k..]) {
                                edges.push(Edge {
                                    to: name.to_string(),
                                    line: line_of(i),
                                });
                            }
                            start = false;
                        }
                        _ => {}
                    }
                }
            } else if let Some(name) = ident_at(after) {
                edges.push(Edge {
                    to: name.to_string(),
                    line: line_of(i),
                });
            }
            i += "crate::".len();
            continue;
        }
        if boundary && rest.starts_with("super::") {
            let mut climbs = 0;
            let mut tail = rest;
            while let Some(t) = tail.strip_prefix("super::") {
                climbs += 1;
                tail = t;
            }
            // Climbing out of the top-level module reaches the crate root.
            if climbs >= path.len()
                && let Some(name) = ident_at(tail)
            {
                edges.push(Edge {
                    to: name.to_string(),
                    line: line_of(i),
                });
            }
            i += "super::".len() * climbs;
            continue;
        }
        i += rest.chars().next().map_or(1, char::len_utf8);
    }
    edges
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(Result::ok)
        .map(|e| e.path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a file under `src/` (`p2os/link/mod.rs` → `["p2os", "link"]`).
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .iter()
        .map(|c| c.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    parts
}

#[test]
fn the_reference_finder_sees_uses_paths_groups_and_climbs_but_not_comments() {
    let code = strip_comments(
        "use crate::clock::Time;\n\
         // use crate::daemon::run;\n\
         /// See [`crate::sim::World`].\n\
         let url = \"ws://x\"; let t = crate::p2os::robot::SONAR_COUNT;\n\
         use crate::{vision::Frame, fusion};\n\
         use super::super::control::Command;\n\
         let c = '\"'; let q = '\\''; let d = crate::sonar::estimate;\n",
    );
    let path = vec!["pipeline".to_string(), "graph".to_string()];
    let got: Vec<(String, usize)> = references(&code, &path)
        .into_iter()
        .map(|e| (e.to, e.line))
        .collect();
    let want = [
        ("clock", 1),
        ("p2os", 4),
        ("vision", 5),
        ("fusion", 5),
        ("control", 6),
        ("sonar", 7),
    ]
    .map(|(m, l)| (m.to_string(), l));
    assert_eq!(got, want);
    // One `super::` from a nested file stays inside its module.
    assert!(references("use super::msg::Command;", &path).is_empty());
}

#[test]
fn every_top_level_module_only_refers_to_lower_layers() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let rank = |m: &str| LAYERS.iter().position(|l| *l == m);
    let mut modules = BTreeSet::new();
    let mut violations = Vec::new();
    let mut total = 0usize;
    for f in &files {
        let rel = f.strip_prefix(&src).expect("under src");
        let path = module_path(rel);
        let top = path[0].clone();
        // The crate root and the binary on top of everything.
        if top == "lib" || top == "main" {
            continue;
        }
        modules.insert(top.clone());
        let Some(from) = rank(&top) else {
            violations.push(format!(
                "src/{}: module `{top}` has no layer: add it to LAYERS and ARCHITECTURE.md",
                rel.display()
            ));
            continue;
        };
        let text = std::fs::read_to_string(f).expect("source file");
        for e in references(&strip_comments(&text), &path) {
            total += 1;
            if e.to == top {
                continue;
            }
            match rank(&e.to) {
                Some(to) if to < from => {}
                Some(_) => violations.push(format!(
                    "src/{}:{}: `{top}` refers to `{}`, which is not below it",
                    rel.display(),
                    e.line,
                    e.to
                )),
                // Not a module of ours (a macro or an item at the crate root): nothing to order.
                None => {}
            }
        }
    }
    assert!(
        total > 200,
        "only {total} references found: the scan is broken"
    );
    assert!(violations.is_empty(), "{}", violations.join("\n"));
    // Every layer is a real module (no stale entry).
    for l in LAYERS {
        assert!(
            modules.contains(*l),
            "LAYERS names `{l}`, which src/ does not have"
        );
    }
}

#[test]
fn architecture_md_writes_down_the_same_order() {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("ARCHITECTURE.md"))
            .expect("ARCHITECTURE.md");
    let want = LAYERS
        .iter()
        .map(|l| format!("`{l}`"))
        .collect::<Vec<_>>()
        .join(" → ");
    assert!(
        doc.contains(&want),
        "ARCHITECTURE.md must state the layers, bottom to top, as: {want}"
    );
}
