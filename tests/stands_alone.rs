//! The repository stands alone: no source, test, manifest, script, Makefile or document reads or
//! points at a folder beside the checkout. A user's clone has nothing beside it.
//!
//! Every relative path that climbs (`../tiles`, `../../tiles/nd-naip-5m`) in a text file must
//! land on something the repository has: its first named part, climbed from some directory of
//! the tree, must exist there without leaving the root. The climb's base is not known from text alone (a manifest's
//! paths are relative to itself, a test's to its crate), so any directory may be the base; a
//! path to a sibling of the checkout lands on nothing from every one of them. Build outputs
//! (`build/`, `target/`) count as present, since a clean clone has not made them yet. The
//! project's developers keep their reference data beside the checkout in `shared/`, so naming its
//! folders at all is refused too.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Folders that are outputs or tool state, not the project's text.
const SKIPPED_DIRS: [&str; 5] = [".git", "target", "build", ".gl", ".whl"];
/// Outputs a clean clone has not made yet, at the root.
const OUTPUT_DIRS: [&str; 2] = ["build", "target"];

/// One path into a folder beside the checkout.
#[derive(Debug, PartialEq)]
struct OutsideReference {
    file: PathBuf,
    line: usize,
    text: String,
}

/// A repository's tree: every directory and file below the root, as paths relative to it.
struct Tree {
    dirs: Vec<PathBuf>,
    entries: BTreeSet<PathBuf>,
    text_files: Vec<PathBuf>,
}

impl Tree {
    fn scan(root: &Path) -> Tree {
        let mut tree = Tree {
            dirs: vec![PathBuf::new()],
            entries: BTreeSet::new(),
            text_files: Vec::new(),
        };
        let mut pending = vec![PathBuf::new()];
        while let Some(dir) = pending.pop() {
            let listing = std::fs::read_dir(root.join(&dir))
                .unwrap_or_else(|e| panic!("{}: {e}", root.join(&dir).display()));
            for entry in listing {
                let entry = entry.expect("directory entry");
                let name = entry.file_name();
                let relative = dir.join(&name);
                let kind = entry.file_type().expect("file type");
                if kind.is_dir() {
                    if dir.as_os_str().is_empty() && SKIPPED_DIRS.iter().any(|s| name == *s) {
                        continue;
                    }
                    tree.entries.insert(relative.clone());
                    tree.dirs.push(relative.clone());
                    pending.push(relative);
                } else {
                    tree.entries.insert(relative.clone());
                    if kind.is_file() {
                        tree.text_files.push(relative);
                    }
                }
            }
        }
        tree.text_files.sort();
        tree
    }

    /// Whether `name`, `climbs` levels above some directory of the tree, is in the tree.
    fn lands_inside(&self, climbs: usize, name: &str) -> bool {
        self.dirs.iter().any(|dir| {
            let depth = dir.components().count();
            if depth < climbs {
                return false;
            }
            let base: PathBuf = dir.components().take(depth - climbs).collect();
            (base.as_os_str().is_empty() && OUTPUT_DIRS.contains(&name))
                || self.entries.contains(&base.join(name))
        })
    }
}

/// The relative paths that climb in `text`: how many levels, the first named part, and the
/// whole path as written.
fn climbing_paths(text: &str) -> Vec<(usize, String, String)> {
    let bytes = text.as_bytes();
    let is_path_char = |b: u8| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.' | b'/');
    let mut found = Vec::new();
    let mut start = 0;
    while let Some(offset) = text[start..].find("../") {
        let at = start + offset;
        start = at + 3;
        // A path starts here only if it is not the tail of a longer one (`.../x`, `a/../x`).
        if at > 0 && is_path_char(bytes[at - 1]) {
            continue;
        }
        let end = (at..bytes.len())
            .find(|&k| !is_path_char(bytes[k]))
            .unwrap_or(bytes.len());
        let path = &text[at..end];
        start = end.max(start);
        let parts: Vec<&str> = path.split('/').filter(|p| !p.is_empty()).collect();
        let climbs = parts.iter().take_while(|p| **p == "..").count();
        if let Some(name) = parts.get(climbs) {
            if *name != "." {
                found.push((climbs, name.to_string(), path.to_string()));
            }
        }
    }
    found
}

/// The developers' folder beside the checkout, by the names of its parts.
fn names_the_sibling_folder(line: &str) -> bool {
    let sibling = ["shared", "/"].concat();
    ["data", "seed", "specs", "STYLE.md"]
        .iter()
        .any(|part| line.contains(&format!("{sibling}{part}")))
}

fn outside_references(root: &Path) -> Vec<OutsideReference> {
    let tree = Tree::scan(root);
    let mut outside = Vec::new();
    for file in &tree.text_files {
        let Ok(bytes) = std::fs::read(root.join(file)) else {
            continue;
        };
        let Ok(text) = String::from_utf8(bytes) else {
            continue; // binary: rasters, photos, packages
        };
        for (k, line) in text.lines().enumerate() {
            let climbs_out = climbing_paths(line)
                .into_iter()
                .any(|(climbs, name, _)| !tree.lands_inside(climbs, &name));
            if climbs_out || names_the_sibling_folder(line) {
                outside.push(OutsideReference {
                    file: file.clone(),
                    line: k + 1,
                    text: line.trim().to_string(),
                });
            }
        }
    }
    outside
}

#[test]
fn no_file_of_the_repository_points_beside_the_checkout() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let outside = outside_references(root);
    let listing: Vec<String> = outside
        .iter()
        .map(|r| format!("{}:{}: {}", r.file.display(), r.line, r.text))
        .collect();
    assert!(
        outside.is_empty(),
        "these lines point outside the repository, which a user's clone does not have; copy what \
         they need into the repository with its provenance:\n{}",
        listing.join("\n")
    );
}

#[test]
fn a_planted_reference_beside_the_checkout_is_found_and_in_repo_paths_are_not() {
    let root = tempfile::tempdir().expect("temp dir");
    let write = |path: &str, text: &str| {
        let path = root.path().join(path);
        std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
        std::fs::write(path, text).expect("write");
    };
    write("tiles/dem/heights.tif", "a raster");
    write(
        "worlds/site/site.toml",
        "path = \"../../tiles/dem/heights.tif\"\nout = \"../../build/site.vw\"\n",
    );
    write(
        "crates/a/src/lib.rs",
        "let m = dir.join(\"../../worlds/site/site.toml\");\nlet r = dir.join(\"../..\");\n// see .../heights\n",
    );
    let sibling = ["..", "/", "beside/data.tif"].concat();
    write(
        "crates/a/tests/t.rs",
        &format!("let x = repo.join(\"{sibling}\");\n"),
    );
    let developers = ["..", "/", "shared", "/", "data/x"].concat();
    write("docs/d.md", &format!("ok\nread `{developers}`\n"));

    let found = outside_references(root.path());
    let places: Vec<(PathBuf, usize)> = found.iter().map(|r| (r.file.clone(), r.line)).collect();
    assert_eq!(
        places,
        vec![
            (PathBuf::from("crates/a/tests/t.rs"), 1),
            (PathBuf::from("docs/d.md"), 2)
        ],
        "{found:?}"
    );
}

#[test]
fn climbing_paths_are_read_whole_and_only_where_they_start() {
    assert_eq!(
        climbing_paths("path = \"../../tiles/a.tif\" and a/../b and .../c and ../worlds"),
        vec![
            (2, "tiles".to_string(), "../../tiles/a.tif".to_string()),
            (1, "worlds".to_string(), "../worlds".to_string())
        ]
    );
    assert!(climbing_paths("join(\"../..\")").is_empty());
}
