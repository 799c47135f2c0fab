//! The house has no circles: within each crate (`nerf`, `prune`, `experiments`), no source file
//! depends on itself through others, and no room (a top-level module) does. A file depends on
//! another when it names it by a `crate::` or `super::` path, in a `use` tree or in code
//! (comments and `#[cfg(test)]` parts aside); a module using its own parent or child is
//! containment, not an arrow. ARCHITECTURE.md draws the rooms; this keeps them acyclic.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

mod common;

/// Module path of each non-test source file of `src`: `a/b.rs` and `a/b/mod.rs` are `a/b`;
/// the crate roots and test-only files (`tests.rs`, a `tests/` folder) are left out.
fn modules(src: &Path) -> BTreeMap<String, PathBuf> {
    let files = common::rust_files_under(src);
    let mut out = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(src).unwrap().to_string_lossy().replace('\\', "/");
        let rel = rel.strip_suffix(".rs").unwrap().to_string();
        if rel == "lib" || rel == "main" || rel.ends_with("tests") || rel.contains("/tests/") {
            continue;
        }
        let m = rel.strip_suffix("/mod").unwrap_or(&rel).to_string();
        out.insert(m, f);
    }
    out
}

/// The paths a `use` tree names: `a::{b, c::{d, e as f}}` gives `a::b`, `a::c::d`, `a::c::e`.
fn expand(tree: &str) -> Vec<String> {
    let tree = tree.trim();
    let Some(open) = tree.find('{') else {
        return vec![tree.split(" as ").next().unwrap().trim().to_string()];
    };
    let close = tree.rfind('}').expect("a use tree's braces close");
    let (prefix, inner) = (&tree[..open], &tree[open + 1..close]);
    let (mut parts, mut depth, mut start) = (Vec::new(), 0, 0);
    for (i, ch) in inner.char_indices() {
        match ch {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(&inner[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&inner[start..]);
    parts
        .into_iter()
        .filter(|p| !p.trim().is_empty())
        .flat_map(|p| expand(p).into_iter().map(move |q| format!("{prefix}{q}")))
        .collect()
}

/// `crate::...` and `super::...` paths written in `code` outside `use` statements.
fn inline_paths(code: &str) -> Vec<String> {
    let mut out = Vec::new();
    for head in ["crate::", "super::"] {
        let mut from = 0;
        while let Some(i) = code[from..].find(head) {
            let at = from + i;
            let before = code[..at].chars().next_back();
            let len = code[at..]
                .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
                .unwrap_or(code.len() - at);
            if !before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                out.push(code[at..at + len].trim_end_matches(':').to_string());
            }
            from = at + len.max(1);
        }
    }
    out
}

/// The code of a file that the build without tests sees: comment lines and everything from
/// the first `#[cfg(test)]` on left out.
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.split("#[cfg(test)]").next().unwrap();
    text.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Each module's arrows to the other modules of its crate.
fn arrows(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let files = modules(src);
    let mut graph = BTreeMap::new();
    for (m, path) in &files {
        let code = code(path);
        let mut paths = Vec::new();
        let mut rest = String::new();
        let mut tail = code.as_str();
        while let Some(i) = tail.find("use ") {
            let starts_word = tail[..i]
                .chars()
                .next_back()
                .is_none_or(|c| !(c.is_alphanumeric() || c == '_'));
            rest.push_str(&tail[..i]);
            let Some(end) = tail[i..].find(';') else {
                tail = &tail[i..];
                break;
            };
            if starts_word {
                paths.extend(expand(&tail[i + 4..i + end].replace('\n', " ")));
            } else {
                rest.push_str(&tail[i..i + end + 1]);
            }
            tail = &tail[i + end + 1..];
        }
        rest.push_str(tail);
        paths.extend(inline_paths(&rest));
        let base: Vec<&str> = m.split('/').collect();
        let mut deps = BTreeSet::new();
        for p in paths {
            let parts: Vec<&str> = p.split("::").map(str::trim).collect();
            let (mut cur, names): (Vec<&str>, &[&str]) = match parts[0] {
                "crate" => (Vec::new(), &parts[1..]),
                "super" => (base[..base.len() - 1].to_vec(), &parts[1..]),
                _ => continue,
            };
            let mut best = None;
            for n in names {
                cur.push(n);
                let k = cur.join("/");
                if files.contains_key(&k) {
                    best = Some(k);
                }
            }
            if let Some(b) = best {
                let related = b == *m || m.starts_with(&format!("{b}/")) || b.starts_with(&format!("{m}/"));
                if !related {
                    deps.insert(b);
                }
            }
        }
        graph.insert(m.clone(), deps);
    }
    graph
}

/// A circle through `graph`, if it has one: the nodes in order, the first repeated at the end.
fn circle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        v: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(v.to_string(), 1);
        stack.push(v.to_string());
        for w in graph.get(v).into_iter().flatten() {
            match state.get(w.as_str()).copied().unwrap_or(0) {
                0 => {
                    if let Some(c) = visit(w, graph, state, stack) {
                        return Some(c);
                    }
                }
                1 => {
                    let from = stack.iter().position(|s| s == w).unwrap();
                    let mut c = stack[from..].to_vec();
                    c.push(w.clone());
                    return Some(c);
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(v.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for v in graph.keys() {
        if !state.contains_key(v) {
            if let Some(c) = visit(v, graph, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

/// The rooms' arrows: a file's arrow to a file of another room is an arrow between the rooms.
fn rooms(files: &BTreeMap<String, BTreeSet<String>>) -> BTreeMap<String, BTreeSet<String>> {
    let room = |m: &str| m.split('/').next().unwrap().to_string();
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (m, deps) in files {
        let entry = graph.entry(room(m)).or_default();
        entry.extend(deps.iter().map(|d| room(d)).filter(|r| *r != room(m)));
    }
    graph
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

#[test]
fn no_file_and_no_room_depends_on_itself() {
    for krate in ["nerf", "prune", "experiments"] {
        let files = arrows(&root().join(krate).join("src"));
        assert!(files.len() > 10, "{krate}: only {} source files found", files.len());
        if let Some(c) = circle(&files) {
            panic!("{krate}: files in a circle: {}", c.join(" -> "));
        }
        if let Some(c) = circle(&rooms(&files)) {
            panic!("{krate}: rooms in a circle: {}", c.join(" -> "));
        }
    }
}

/// The parser sees the arrows it must: a grouped `use` reaches the files inside the group, a
/// path in code counts, and a circle of two files is found.
#[test]
fn the_arrows_are_read_from_use_trees_and_code() {
    assert_eq!(
        expand("crate::a::{b::{C, d}, e as f}"),
        ["crate::a::b::C", "crate::a::b::d", "crate::a::e"]
    );
    assert_eq!(
        inline_paths("x = crate::a::b(1) + super::c::D;"),
        ["crate::a::b", "super::c::D"]
    );
    let dir = std::env::temp_dir().join(format!("house-test-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("room")).unwrap();
    std::fs::write(dir.join("room/mod.rs"), "pub mod a;\npub mod b;\n").unwrap();
    std::fs::write(dir.join("room/a.rs"), "use super::b::B;\nuse crate::other;\n").unwrap();
    std::fs::write(dir.join("room/b.rs"), "pub struct B;\nfn f() { crate::room::a::g() }\n").unwrap();
    std::fs::write(
        dir.join("other.rs"),
        "// crate::room::a\n#[cfg(test)]\nuse crate::room::a;\n",
    )
    .unwrap();
    let files = arrows(&dir);
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(
        files["room/a"],
        BTreeSet::from(["room/b".to_string(), "other".to_string()])
    );
    assert!(files["other"].is_empty(), "comments and test code are not arrows");
    assert_eq!(circle(&files).unwrap(), ["room/a", "room/b", "room/a"]);
    assert!(
        circle(&rooms(&files)).is_none(),
        "one room's own circle is not a room circle"
    );
}
