//! The library's layering, read from its source: `src/lib.rs` declares the top-level modules
//! in layer order, and a module may use only the ones declared before it. Between the files of
//! one folder, no two may use each other, directly or through others.
//!
//! Read from `crate::` paths (imports and paths in code; comments left out) and, within a
//! folder, from `super::NAME` where `NAME` is a sibling file.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every `.rs` file of the library (the binary's `main.rs` and `cli/` are not in it).
fn library_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).expect("src/ is readable") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            if path != src().join("cli") {
                library_files(&path, out);
            }
        } else if path.extension().is_some_and(|e| e == "rs")
            && path != src().join("main.rs")
            && path != src().join("lib.rs")
        {
            out.push(path);
        }
    }
}

/// The code of a file, one entry per line, with comments blanked out.
fn code_lines(path: &Path) -> Vec<String> {
    let text = fs::read_to_string(path).expect("a source file is readable");
    text.lines()
        .map(|l| match l.find("//") {
            Some(i) => l[..i].to_owned(),
            None => l.to_owned(),
        })
        .collect()
}

/// The identifiers that follow each `prefix` in `line` (`crate::` gives the top-level module).
fn names_after<'a>(line: &'a str, prefix: &str) -> Vec<&'a str> {
    let mut out = Vec::new();
    let mut rest = line;
    while let Some(i) = rest.find(prefix) {
        let before = rest[..i].chars().next_back();
        rest = &rest[i + prefix.len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(rest.len());
        out.push(&rest[..end]);
    }
    out
}

/// The top-level modules in the order `lib.rs` declares them.
fn layers() -> Vec<String> {
    let lib = fs::read_to_string(src().join("lib.rs")).expect("src/lib.rs is readable");
    lib.lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod ")?.strip_suffix(';'))
        .map(str::to_owned)
        .collect()
}

/// The top-level module a file belongs to: `src/sim/world.rs` → `sim`, `src/stats.rs` →
/// `stats`.
fn group_of(path: &Path) -> String {
    let rel = path.strip_prefix(src()).expect("under src/");
    let first = rel.components().next().expect("a path under src/");
    first.as_os_str().to_string_lossy().trim_end_matches(".rs").to_owned()
}

#[test]
fn a_module_uses_only_the_layers_below_it() {
    let layers = layers();
    assert!(layers.len() > 5, "src/lib.rs declares its modules as `pub mod NAME;`");
    let rank = |m: &str| layers.iter().position(|l| l == m);
    let mut files = Vec::new();
    library_files(&src(), &mut files);
    let mut upward = Vec::new();
    for path in &files {
        let group = group_of(path);
        let own = rank(&group).unwrap_or_else(|| panic!("{group} is not declared in lib.rs"));
        for (n, line) in code_lines(path).iter().enumerate() {
            for used in names_after(line, "crate::") {
                match rank(used) {
                    Some(r) if r > own => upward.push(format!(
                        "{}:{}: `{group}` uses `crate::{used}`, a layer above it",
                        path.strip_prefix(src()).unwrap().display(),
                        n + 1
                    )),
                    _ => {}
                }
            }
        }
    }
    assert!(upward.is_empty(), "imports that run back up:\n{}", upward.join("\n"));
}

#[test]
fn no_two_files_of_a_folder_use_each_other() {
    let mut files = Vec::new();
    library_files(&src(), &mut files);
    // Per folder: file module name -> the sibling modules it names through `super::`.
    let mut folders: BTreeMap<PathBuf, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for path in &files {
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        if stem == "mod" || stem == "tests" || stem.ends_with("_tests") {
            continue;
        }
        let dir = path.parent().unwrap().to_owned();
        let uses = code_lines(path)
            .iter()
            .flat_map(|l| {
                names_after(l, "super::").into_iter().map(str::to_owned).collect::<Vec<_>>()
            })
            .collect();
        folders.entry(dir).or_default().insert(stem, uses);
    }
    let mut circles = Vec::new();
    for (dir, modules) in &folders {
        let siblings: BTreeSet<&String> = modules.keys().collect();
        let edges = |m: &String| -> Vec<String> {
            modules[m].iter().filter(|u| *u != m && siblings.contains(u)).cloned().collect()
        };
        // A circle exists where a module reaches itself again.
        for start in modules.keys() {
            let mut seen = BTreeSet::new();
            let mut todo = edges(start);
            while let Some(m) = todo.pop() {
                if &m == start {
                    let rel = dir.strip_prefix(src()).unwrap_or(dir);
                    circles.push(format!(
                        "{}/{start}.rs is reached again from its own imports",
                        rel.display()
                    ));
                    break;
                }
                if seen.insert(m.clone()) {
                    todo.extend(edges(&m));
                }
            }
        }
    }
    assert!(
        circles.is_empty(),
        "import circles between the files of a folder:\n{}",
        circles.join("\n")
    );
}

#[test]
fn the_reader_finds_paths_and_skips_names_that_only_end_alike() {
    assert_eq!(names_after("use crate::sim::{World};", "crate::"), ["sim"]);
    assert_eq!(names_after("x: crate::model::State, y: mycrate::no", "crate::"), ["model"]);
    assert_eq!(names_after("use super::results::X; super::fault", "super::"), ["results", "fault"]);
}
