//! The files a world's sections are read from, by random access: one package, or the tile
//! packages of a tiled world's index (`crate::tiled`). Each section is checked against its
//! CRC-32 as it is read; a tile package is also checked, whole, against the CRC-32 its index
//! holds the first time one of its sections is read, so tiles of different builds are never
//! mixed, and a tile nothing reads is never read at all.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::package::{PackageError, PackageFile, SectionBytes};

/// Where a section is: which file, and its place in that file's index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SectionAt {
    file: usize,
    position: usize,
}

#[derive(Debug)]
struct SourceFile {
    package: PackageFile,
    /// The whole file's CRC-32 as the tile index states it, with the index's path.
    stated: Option<(u32, PathBuf)>,
    /// Whether the whole file matched `stated`, once checked.
    matched: OnceLock<Result<(), String>>,
}

/// A world's section files, opened: their indices read, their sections not yet.
#[derive(Debug)]
pub struct SectionFiles {
    files: Vec<SourceFile>,
    /// Where each section is, for tiles (one package's are its own index).
    by_name: Option<HashMap<String, SectionAt, foldhash::fast::FixedState>>,
}

impl SectionFiles {
    /// One package's sections.
    pub fn package(path: &Path) -> Result<Self, PackageError> {
        Ok(Self {
            files: vec![SourceFile {
                package: PackageFile::open(path)?,
                stated: None,
                matched: OnceLock::new(),
            }],
            by_name: None,
        })
    }

    /// The sections of the tile packages `tiles` (each with the CRC-32 of its whole file, and
    /// of its section index where given, as the index at `index_path` states them) but those
    /// `skip` names: every name in one tile only. A tile whose section index is stated is
    /// checked against it now; one whose is not, whole, when first read.
    pub fn tiles(
        index_path: &Path,
        tiles: Vec<(PathBuf, u32, Option<u32>)>,
        skip: &[&str],
    ) -> Result<Self, PackageError> {
        let mut files = Vec::with_capacity(tiles.len());
        let mut by_name: HashMap<String, SectionAt, foldhash::fast::FixedState> =
            HashMap::default();
        for (file, (path, crc32, index_crc32)) in tiles.into_iter().enumerate() {
            // A tile that does not open as a package is most likely one rewritten since the
            // index was: said so where its bytes are not those indexed.
            let package =
                PackageFile::open(&path).map_err(|e| {
                    match vanspr_files::crc32_of_regular(&path) {
                        Ok(crc) if crc != crc32 => not_indexed(&path, index_path),
                        _ => e,
                    }
                })?;
            if index_crc32.is_some_and(|stated| stated != package.index_crc32()) {
                return Err(not_indexed(&path, index_path));
            }
            for (position, entry) in package.entries().iter().enumerate() {
                if skip.contains(&entry.name.as_str()) {
                    continue;
                }
                if by_name
                    .insert(entry.name.clone(), SectionAt { file, position })
                    .is_some()
                {
                    return Err(PackageError::Corrupt {
                        path: index_path.to_path_buf(),
                        message: format!("section {:?} comes from two tiles", entry.name),
                    });
                }
            }
            files.push(SourceFile {
                package,
                stated: index_crc32
                    .is_none()
                    .then(|| (crc32, index_path.to_path_buf())),
                matched: OnceLock::new(),
            });
        }
        Ok(Self {
            files,
            by_name: Some(by_name),
        })
    }

    /// The length of the section at `at`, bytes, from its index (nothing read).
    pub fn len_of(&self, at: SectionAt) -> u64 {
        self.files[at.file].package.entries()[at.position].len
    }

    /// The error that the section at `at` is damaged as `message` says, naming its file.
    pub fn corrupt(&self, at: SectionAt, message: String) -> PackageError {
        PackageError::Corrupt {
            path: self.files[at.file].package.path().to_path_buf(),
            message,
        }
    }

    /// Every section's name and place, in file then index order.
    pub fn names(&self) -> Vec<(&str, SectionAt)> {
        match &self.by_name {
            Some(by_name) => {
                let mut all: Vec<(&str, SectionAt)> =
                    by_name.iter().map(|(n, at)| (n.as_str(), *at)).collect();
                all.sort_by_key(|(_, at)| (at.file, at.position));
                all
            }
            None => self.files[0]
                .package
                .entries()
                .iter()
                .enumerate()
                .map(|(position, e)| (e.name.as_str(), SectionAt { file: 0, position }))
                .collect(),
        }
    }

    /// The sections at `places`, in that order, each checked against its CRC-32 (and each file
    /// they come from against its stated CRC-32, the first time).
    pub fn read(&self, places: &[SectionAt]) -> Result<SectionBytes, PackageError> {
        let mut out = SectionBytes::with_room(places.len());
        let mut by_file: Vec<Vec<usize>> = vec![Vec::new(); self.files.len()];
        for (k, at) in places.iter().enumerate() {
            by_file[at.file].push(k);
        }
        for (file, wanted) in by_file.iter().enumerate().filter(|(_, w)| !w.is_empty()) {
            let source = &self.files[file];
            self.check_whole(source)?;
            let positions: Vec<usize> = wanted.iter().map(|&k| places[k].position).collect();
            out.place(source.package.read_sections(&positions)?, wanted);
        }
        Ok(out)
    }

    /// Check a tile package against the CRC-32 its index states, once: read through, a
    /// megabyte at a time.
    fn check_whole(&self, source: &SourceFile) -> Result<(), PackageError> {
        let Some((stated, index_path)) = &source.stated else {
            return Ok(());
        };
        let path = source.package.path();
        let matched = source.matched.get_or_init(|| {
            let crc =
                vanspr_files::crc32_of_regular(path).map_err(|e| format!("cannot be read: {e}"))?;
            if crc == *stated {
                Ok(())
            } else {
                Err(not_indexed_message(index_path))
            }
        });
        matched.clone().map_err(|message| PackageError::Corrupt {
            path: path.to_path_buf(),
            message,
        })
    }
}

fn not_indexed_message(index_path: &Path) -> String {
    format!(
        "not the tile {} indexes (CRC-32 differs): rebuild its tiles and index together",
        index_path.display()
    )
}

fn not_indexed(path: &Path, index_path: &Path) -> PackageError {
    PackageError::Corrupt {
        path: path.to_path_buf(),
        message: not_indexed_message(index_path),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::package::{write, Section};

    /// A tile is read, and checked whole against its stated CRC-32, only when one of its
    /// sections is: a tile of another build beside the index is refused then, naming it, and
    /// the intact tile reads on.
    fn find(files: &SectionFiles, name: &str) -> Option<SectionAt> {
        files
            .names()
            .into_iter()
            .find(|(n, _)| *n == name)
            .map(|(_, at)| at)
    }

    #[test]
    fn a_tile_is_checked_against_its_index_when_first_read() {
        let dir = tempfile::tempdir().expect("dir");
        let section = |name: &str, byte: u8| Section {
            name: name.into(),
            bytes: vec![byte; 32],
        };
        let (a, b) = (
            dir.path().join("w.tile-000.vw"),
            dir.path().join("w.tile-001.vw"),
        );
        write(
            &a,
            &[section("metadata", 0), section("terrain/0/vertices", 1)],
        )
        .expect("a");
        write(
            &b,
            &[section("metadata", 0), section("imagery/0/0/0/gray", 2)],
        )
        .expect("b");
        let crc = |p: &Path| crc32fast::hash(&std::fs::read(p).expect("tile"));
        let index = dir.path().join("w.vwi");
        let files = SectionFiles::tiles(
            &index,
            vec![(a.clone(), crc(&a), None), (b.clone(), crc(&b) ^ 1, None)],
            &["metadata"],
        )
        .expect("opens: no tile is read whole yet");
        assert_eq!(
            find(&files, "metadata"),
            None,
            "the tiles' own metadata is skipped"
        );
        let terrain = find(&files, "terrain/0/vertices").expect("in tile 0");
        assert_eq!(files.read(&[terrain]).expect("intact").get(0), [1; 32]);
        let gray = find(&files, "imagery/0/0/0/gray").expect("in tile 1");
        assert_eq!(files.len_of(gray), 32, "its size known unread");
        let err = files.read(&[gray]).expect_err("another build").to_string();
        assert!(
            err.contains("w.tile-001.vw") && err.contains("CRC-32 differs"),
            "{err}"
        );
        assert!(err.contains("w.vwi"), "{err}");
        assert!(files.read(&[terrain]).is_ok(), "tile 0 still reads");

        let twice = SectionFiles::tiles(
            &index,
            vec![(a.clone(), crc(&a), None), (a.clone(), crc(&a), None)],
            &["metadata"],
        )
        .expect_err("one section in two tiles")
        .to_string();
        assert!(twice.contains("comes from two tiles"), "{twice}");

        // With its section index's CRC-32 stated, a tile is checked at open, unread.
        let index_crc = |p: &Path| PackageFile::open(p).expect("tile").index_crc32();
        let stated = |p: &Path, flip: u32| (p.to_path_buf(), 0, Some(index_crc(p) ^ flip));
        let files = SectionFiles::tiles(&index, vec![stated(&a, 0), stated(&b, 0)], &["metadata"])
            .expect("both as indexed");
        let gray = find(&files, "imagery/0/0/0/gray").expect("in tile 1");
        assert_eq!(files.read(&[gray]).expect("intact").get(0), [2; 32]);
        let err = SectionFiles::tiles(&index, vec![stated(&a, 0), stated(&b, 1)], &["metadata"])
            .expect_err("another build")
            .to_string();
        assert!(
            err.contains("w.tile-001.vw") && err.contains("CRC-32 differs"),
            "{err}"
        );
    }
}
