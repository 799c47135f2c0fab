//! SAFETY.md agrees with the code: the `unsafe { }` blocks counted per file match its table
//! "Blocks per file", every file holding a block has a row in "Blocks", and every file the
//! rows name exists. A block added, moved or removed without SAFETY.md fails here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

mod common;

/// `unsafe {` on lines that are not comments, per file (relative to the workspace root).
fn blocks_in_code(root: &Path) -> BTreeMap<String, usize> {
    let files: Vec<PathBuf> = ["nerf", "prune", "experiments", "tests"]
        .iter()
        .flat_map(|d| common::rust_files_under(&root.join(d)))
        .collect();
    let mut counts = BTreeMap::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let n: usize = text
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .map(|l| l.matches(concat!("unsafe", " {")).count())
            .sum();
        if n > 0 {
            let rel = f.strip_prefix(root).unwrap().to_string_lossy().replace('\\', "/");
            counts.insert(rel, n);
        }
    }
    counts
}

/// The rows of the markdown table under `heading`, split into cells.
fn table<'a>(doc: &'a str, heading: &str) -> Vec<Vec<&'a str>> {
    let start = doc
        .find(heading)
        .unwrap_or_else(|| panic!("SAFETY.md has no {heading:?}"));
    doc[start..]
        .lines()
        .skip(1)
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|l| l.trim_matches('|').split('|').map(str::trim).collect())
        .collect()
}

#[test]
fn safety_md_counts_every_unsafe_block_of_the_code() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let doc = std::fs::read_to_string(root.join("SAFETY.md")).unwrap();
    let code = blocks_in_code(root);
    let listed: BTreeMap<String, usize> = table(&doc, "## Blocks per file")
        .iter()
        .map(|r| (r[0].trim_matches('`').to_string(), r[1].parse().unwrap()))
        .collect();
    assert_eq!(
        listed, code,
        "SAFETY.md's \"Blocks per file\" (left) differs from the unsafe blocks in the code (right)"
    );
    let rows = table(&doc, "## Blocks\n");
    let named: Vec<&str> = rows.iter().map(|r| r[1]).collect();
    for f in code.keys() {
        assert!(
            named.contains(&f.as_str()),
            "{f} has unsafe blocks but no row in SAFETY.md's Blocks"
        );
    }
    for f in &named {
        assert!(
            root.join(f).is_file(),
            "SAFETY.md's Blocks names {f}, which does not exist"
        );
    }
}
