//! The `.vw` world package, version 2: the contract between `vworld` and `vanspr`
//! (`docs/world-format.md`).
//!
//! One file: a 64-byte header, sections aligned to 16 bytes (so a reader can map the file and
//! use vertex and index arrays in place), and an index of sections at the end. Every section,
//! the index and the header carry a CRC-32, checked on load. Little-endian throughout. The
//! bytes depend only on the inputs, so a rebuild gives the same file.

use std::path::{Path, PathBuf};

/// The first 8 bytes of every package.
pub const MAGIC: &[u8; 8] = b"VANSPRVW";
/// The newest format version this code writes and reads. Version 4 stores a map-index level in
/// chunks, one per imagery tile (`crate::map_index`); a package without such a level is written
/// as version 3, which it is, so that a world that did not change is the same bytes.
pub const FORMAT_VERSION: u32 = 4;
/// The version the header states: its layout and the section index's, unchanged since version
/// 3. What the sections hold is the metadata's `format_version`.
pub const HEADER_VERSION: u32 = 3;

const HEADER_LEN: usize = 64;
const INDEX_ENTRY_LEN: usize = 64;
const NAME_LEN: usize = 40;
const ALIGN: usize = 16;

/// Why a package could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    /// The operating system refused.
    #[error("{path}: the file system refused")]
    Io {
        /// The package.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is damaged or is not a package.
    #[error("{path}: {message}")]
    Corrupt {
        /// The package.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A package from a newer vworld.
    #[error("{path}: package format version {found} is newer than this program reads ({FORMAT_VERSION}); update vanspr")]
    NewerVersion {
        /// The package.
        path: PathBuf,
        /// Its version.
        found: u32,
    },
}

/// A named blob in a package.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Section {
    /// Name, at most 40 bytes of UTF-8 (`metadata`, `terrain/0/vertices`, ...).
    pub name: String,
    /// Contents.
    pub bytes: Vec<u8>,
}

fn pad_to(buffer: &mut Vec<u8>, align: usize) {
    while !buffer.len().is_multiple_of(align) {
        buffer.push(0);
    }
}

/// A section that cannot be written into a package.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("section name {name:?} must be 1 to {NAME_LEN} bytes")]
pub struct SectionNameError {
    /// The name.
    pub name: String,
}

/// Serialize sections into package bytes.
pub fn encode(sections: &[Section]) -> Result<Vec<u8>, SectionNameError> {
    let mut out = vec![0u8; HEADER_LEN];
    let mut entries = Vec::new();
    for s in sections {
        if s.name.len() > NAME_LEN || s.name.is_empty() {
            return Err(SectionNameError {
                name: s.name.clone(),
            });
        }
        pad_to(&mut out, ALIGN);
        entries.push((
            s.name.as_str(),
            out.len() as u64,
            s.bytes.len() as u64,
            crc32fast::hash(&s.bytes),
        ));
        out.extend_from_slice(&s.bytes);
    }
    pad_to(&mut out, ALIGN);
    let index_offset = out.len() as u64;
    let mut index = Vec::with_capacity(entries.len() * INDEX_ENTRY_LEN);
    for (name, offset, len, crc) in &entries {
        let mut entry = [0u8; INDEX_ENTRY_LEN];
        entry[..name.len()].copy_from_slice(name.as_bytes());
        entry[40..48].copy_from_slice(&offset.to_le_bytes());
        entry[48..56].copy_from_slice(&len.to_le_bytes());
        entry[56..60].copy_from_slice(&crc.to_le_bytes());
        index.extend_from_slice(&entry);
    }
    let index_crc = crc32fast::hash(&index);
    out.extend_from_slice(&index);
    let file_len = out.len() as u64;
    let mut header = [0u8; HEADER_LEN];
    header[..8].copy_from_slice(MAGIC);
    header[8..12].copy_from_slice(&HEADER_VERSION.to_le_bytes());
    header[12..16].copy_from_slice(&(entries.len() as u32).to_le_bytes());
    header[16..24].copy_from_slice(&index_offset.to_le_bytes());
    header[24..32].copy_from_slice(&file_len.to_le_bytes());
    header[32..36].copy_from_slice(&index_crc.to_le_bytes());
    let header_crc = crc32fast::hash(&header[..60]);
    header[60..64].copy_from_slice(&header_crc.to_le_bytes());
    out[..HEADER_LEN].copy_from_slice(&header);
    Ok(out)
}

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn le_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// A section of package bytes in memory, borrowed from them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SectionRef<'a> {
    /// Name.
    pub name: &'a str,
    /// Contents.
    pub bytes: &'a [u8],
}

/// A package's sections, borrowed, in the order of its index and found by name.
#[derive(Debug)]
pub struct Sections<'a> {
    ordered: Vec<SectionRef<'a>>,
    /// Built at the first name not found where it was guessed ([`Sections::position_near`]):
    /// a package read in the order it was written never needs it.
    by_name:
        std::cell::OnceCell<std::collections::HashMap<&'a str, usize, foldhash::fast::FixedState>>,
}

impl<'a> Sections<'a> {
    /// The sections `ordered`, or the name of one that appears twice. Names are compared by
    /// sorted hashes, not inserted in a map: two million names sort faster than they hash
    /// into one.
    pub fn new(ordered: Vec<SectionRef<'a>>) -> Result<Self, &'a str> {
        use std::hash::BuildHasher;
        let hasher = foldhash::fast::FixedState::default();
        let mut keyed: Vec<(u64, usize)> = ordered
            .iter()
            .enumerate()
            .map(|(k, s)| (hasher.hash_one(s.name), k))
            .collect();
        keyed.sort_unstable();
        for run in keyed
            .chunk_by(|a, b| a.0 == b.0)
            .filter(|run| run.len() > 1)
        {
            for (k, (_, first)) in run.iter().enumerate() {
                if let Some((_, twice)) = run[k + 1..]
                    .iter()
                    .find(|(_, other)| ordered[*other].name == ordered[*first].name)
                {
                    return Err(ordered[*twice].name);
                }
            }
        }
        Ok(Self {
            ordered,
            by_name: std::cell::OnceCell::new(),
        })
    }

    /// The contents of the section `name`.
    pub fn get(&self, name: &str) -> Option<&'a [u8]> {
        self.position(name).map(|k| self.ordered[k].bytes)
    }

    /// Where the section `name` is in the order, looked at first at `guess`: read in the
    /// order they were written, a million objects' sections are found without a hash lookup
    /// (and its cache misses) each.
    pub fn position_near(&self, name: &str, guess: usize) -> Option<usize> {
        match self.ordered.get(guess) {
            Some(s) if s.name == name => Some(guess),
            _ => self.position(name),
        }
    }

    fn position(&self, name: &str) -> Option<usize> {
        self.by_name
            .get_or_init(|| {
                let mut by_name = std::collections::HashMap::with_capacity_and_hasher(
                    self.ordered.len(),
                    Default::default(),
                );
                for (k, s) in self.ordered.iter().enumerate() {
                    by_name.insert(s.name, k);
                }
                by_name
            })
            .get(name)
            .copied()
    }

    /// The section at `position` in the order.
    pub fn at(&self, position: usize) -> &SectionRef<'a> {
        &self.ordered[position]
    }
}

/// Parse and verify package bytes read from `path` (named in errors), copying each section.
pub fn decode(path: &Path, bytes: &[u8]) -> Result<Vec<Section>, PackageError> {
    Ok(index(path, bytes)?
        .ordered
        .into_iter()
        .map(|s| Section {
            name: s.name.to_string(),
            bytes: s.bytes.to_vec(),
        })
        .collect())
}

/// Parse and verify package bytes read from `path` (named in errors): their sections,
/// borrowed.
pub fn index<'a>(path: &Path, bytes: &'a [u8]) -> Result<Sections<'a>, PackageError> {
    let corrupt = |m: String| PackageError::Corrupt {
        path: path.to_path_buf(),
        message: m,
    };
    let (count, index_offset) = check_header(
        path,
        &bytes[..HEADER_LEN.min(bytes.len())],
        bytes.len() as u64,
    )?;
    let (file_len, index_offset) = (bytes.len(), index_offset as usize);
    let index_end = index_offset.saturating_add(count.saturating_mul(INDEX_ENTRY_LEN));
    if index_end != file_len {
        return Err(corrupt("the section index does not end the file".into()));
    }
    let index = &bytes[index_offset..index_end];
    if crc32fast::hash(index) != le_u32(bytes, 32) {
        return Err(corrupt("section index checksum mismatch".into()));
    }
    let mut sections = Vec::with_capacity(count);
    for entry in index.chunks_exact(INDEX_ENTRY_LEN) {
        let name = entry_name(entry).map_err(corrupt)?;
        let (offset, len) = (le_u64(entry, 40) as usize, le_u64(entry, 48) as usize);
        let end = offset
            .checked_add(len)
            .filter(|e| *e <= index_offset)
            .ok_or_else(|| corrupt(format!("section {name:?} lies outside the file")))?;
        let data = &bytes[offset..end];
        if crc32fast::hash(data) != le_u32(entry, 56) {
            return Err(corrupt(format!(
                "section {name:?} checksum mismatch: the file is damaged"
            )));
        }
        sections.push(SectionRef { name, bytes: data });
    }
    Sections::new(sections)
        .map_err(|name| corrupt(format!("section {name:?} appears twice in the index")))
}

/// Read and verify a whole package file: every section, in the order of its index.
pub fn read(path: &Path) -> Result<Vec<Section>, PackageError> {
    let package = PackageFile::open(path)?;
    let all: Vec<usize> = (0..package.entries().len()).collect();
    let bytes = package.read_sections(&all)?;
    Ok(package
        .entries()
        .iter()
        .enumerate()
        .map(|(k, entry)| Section {
            name: entry.name.clone(),
            bytes: bytes.get(k).to_vec(),
        })
        .collect())
}

/// One entry of a package's section index: where a section lies and its checksum.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IndexEntry {
    /// Name.
    pub name: String,
    /// Offset of its first byte in the file.
    pub offset: u64,
    /// Length, bytes.
    pub len: u64,
    /// CRC-32 of its bytes.
    pub crc32: u32,
}

/// A package opened for random access: its header and section index read and verified, its
/// sections read when asked for, each checked against its CRC-32 as it is read. A world larger
/// than memory is read a part at a time.
#[derive(Debug)]
pub struct PackageFile {
    path: PathBuf,
    file: std::fs::File,
    entries: Vec<IndexEntry>,
    index_crc32: u32,
}

/// Sections closer than this in the file are read in one call: the gap costs less to read
/// than another system call and seek.
const COALESCE_GAP_BYTES: u64 = 64 * 1024;

impl PackageFile {
    /// Open `path`: refuses, naming the file, what is not a regular file, a damaged header or
    /// index, a truncated file, and a package from a newer vworld.
    pub fn open(path: &Path) -> Result<Self, PackageError> {
        use std::os::unix::fs::FileExt;
        let io = |source| PackageError::Io {
            path: path.to_path_buf(),
            source,
        };
        let corrupt = |message: String| PackageError::Corrupt {
            path: path.to_path_buf(),
            message,
        };
        // Nothing is read on trust: a device given as a world (`/dev/zero`) is refused before
        // a byte is read, and the file's size is checked against its header's before the
        // index is.
        if !std::fs::metadata(path).map_err(io)?.is_file() {
            return Err(corrupt(
                "not a regular file (a folder, a device or a pipe); a package is a file vworld wrote"
                    .into(),
            ));
        }
        let file = std::fs::File::open(path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        let mut header = vec![0u8; HEADER_LEN.min(file_len as usize)];
        file.read_exact_at(&mut header, 0).map_err(io)?;
        let (count, index_offset) = check_header(path, &header, file_len)?;
        let index_len = count as u64 * INDEX_ENTRY_LEN as u64;
        if index_offset.checked_add(index_len) != Some(file_len) {
            return Err(corrupt("the section index does not end the file".into()));
        }
        let mut index = vec![0u8; index_len as usize];
        file.read_exact_at(&mut index, index_offset).map_err(io)?;
        if crc32fast::hash(&index) != le_u32(&header, 32) {
            return Err(corrupt("section index checksum mismatch".into()));
        }
        let mut entries = Vec::with_capacity(count);
        for entry in index.chunks_exact(INDEX_ENTRY_LEN) {
            let name = entry_name(entry).map_err(corrupt)?;
            let (offset, len) = (le_u64(entry, 40), le_u64(entry, 48));
            if offset.checked_add(len).is_none_or(|end| end > index_offset) {
                return Err(corrupt(format!("section {name:?} lies outside the file")));
            }
            entries.push(IndexEntry {
                name: name.to_string(),
                offset,
                len,
                crc32: le_u32(entry, 56),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            entries,
            index_crc32: le_u32(&header, 32),
        })
    }

    /// The CRC-32 of its section index, as its header states it (and as the index was checked
    /// against): it covers every section's name, place, length and CRC-32, so two packages
    /// with the same one hold the same sections (sections being checked as they are read).
    pub fn index_crc32(&self) -> u32 {
        self.index_crc32
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The section index, in its order.
    pub fn entries(&self) -> &[IndexEntry] {
        &self.entries
    }

    /// The bytes of the sections at `positions` (in the index), in that order, each checked
    /// against its CRC-32. Sections that lie near each other in the file are read in one call,
    /// into one buffer they are borrowed from.
    pub fn read_sections(&self, positions: &[usize]) -> Result<SectionBytes, PackageError> {
        use std::os::unix::fs::FileExt;
        let mut order: Vec<usize> = (0..positions.len()).collect();
        order.sort_by_key(|&k| self.entries[positions[k]].offset);
        let mut out = SectionBytes {
            runs: Vec::new(),
            spans: vec![(0, 0, 0); positions.len()],
        };
        let mut k = 0;
        while k < order.len() {
            let first = &self.entries[positions[order[k]]];
            let (start, mut end) = (first.offset, first.offset + first.len);
            let mut last = k + 1;
            while last < order.len() {
                let next = &self.entries[positions[order[last]]];
                if next.offset > end + COALESCE_GAP_BYTES {
                    break;
                }
                end = end.max(next.offset + next.len);
                last += 1;
            }
            let mut run = vec![0u8; (end - start) as usize];
            self.file
                .read_exact_at(&mut run, start)
                .map_err(|source| PackageError::Io {
                    path: self.path.clone(),
                    source,
                })?;
            for &j in &order[k..last] {
                let entry = &self.entries[positions[j]];
                let at = (entry.offset - start) as usize;
                if crc32fast::hash(&run[at..at + entry.len as usize]) != entry.crc32 {
                    return Err(PackageError::Corrupt {
                        path: self.path.clone(),
                        message: format!(
                            "section {:?} checksum mismatch: the file is damaged",
                            entry.name
                        ),
                    });
                }
                out.spans[j] = (out.runs.len(), at, entry.len as usize);
            }
            out.runs.push(run);
            k = last;
        }
        Ok(out)
    }
}

/// Sections read together: the runs of the file read, and where in them each section is.
#[derive(Debug, Default)]
pub struct SectionBytes {
    runs: Vec<Vec<u8>>,
    /// (run, start, length) of each section, in the order asked for.
    spans: Vec<(usize, usize, usize)>,
}

impl SectionBytes {
    /// How many sections.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Section `k`'s bytes.
    pub fn get(&self, k: usize) -> &[u8] {
        let (run, start, len) = self.spans[k];
        &self.runs[run][start..start + len]
    }

    /// `other`'s sections put at the positions `at` of this one's (which must have room).
    pub(crate) fn place(&mut self, other: SectionBytes, at: &[usize]) {
        let base = self.runs.len();
        self.runs.extend(other.runs);
        for (k, (run, start, len)) in at.iter().zip(other.spans) {
            self.spans[*k] = (base + run, start, len);
        }
    }

    /// Room for `n` sections, none read yet.
    pub(crate) fn with_room(n: usize) -> Self {
        Self {
            runs: Vec::new(),
            spans: vec![(0, 0, 0); n],
        }
    }
}

/// A section index entry's name.
fn entry_name(entry: &[u8]) -> Result<&str, String> {
    let name_end = entry[..NAME_LEN]
        .iter()
        .position(|b| *b == 0)
        .unwrap_or(NAME_LEN);
    std::str::from_utf8(&entry[..name_end]).map_err(|_| "a section name is not UTF-8".into())
}

/// Check a package's first bytes `header` as read from `path`, a file of `file_len` bytes:
/// the magic, the header's checksum, its version and the length it states. The section count
/// and the index's offset.
fn check_header(path: &Path, header: &[u8], file_len: u64) -> Result<(usize, u64), PackageError> {
    let corrupt = |m: String| PackageError::Corrupt {
        path: path.to_path_buf(),
        message: m,
    };
    if header.len() < HEADER_LEN || &header[..8] != MAGIC {
        return Err(corrupt("not a vworld package (no VANSPRVW header)".into()));
    }
    let version = le_u32(header, 8);
    let header_intact = crc32fast::hash(&header[..60]) == le_u32(header, 60);
    // A newer package whose header checks out is newer; one whose header does not is most
    // likely damaged (a flipped bit in the version reads as version 258), though a newer
    // vworld that moved the checksum would read so too: the message says both.
    if version > FORMAT_VERSION && header_intact {
        return Err(PackageError::NewerVersion {
            path: path.to_path_buf(),
            found: version,
        });
    }
    if !header_intact {
        return Err(corrupt(if version > FORMAT_VERSION {
            format!("header checksum mismatch: the header is damaged (its version field reads {version}, above the {FORMAT_VERSION} this program reads; if the package comes from a newer vworld, update vanspr)")
        } else {
            "header checksum mismatch: the header is damaged".into()
        }));
    }
    let stated_len = le_u64(header, 24);
    if stated_len != file_len {
        return Err(corrupt(format!(
            "{file_len} bytes but the header says {stated_len}: the file is truncated or has trailing data"
        )));
    }
    Ok((le_u32(header, 12) as usize, le_u64(header, 16)))
}

/// Write a package atomically: a temporary file beside it, then a rename. Replaces only a
/// package: an existing file that is anything else (the manifest, a source raster, a mesh's
/// buffer, a folder, a FIFO) is refused, so a mistyped `-o` never destroys an input.
pub fn write(path: &Path, sections: &[Section]) -> Result<(), PackageError> {
    use std::io::Write;
    refuse_replacing_other_than(path, "a world package", |start| start.starts_with(MAGIC))?;
    let bytes = encode(sections).map_err(|e| PackageError::Corrupt {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|source| PackageError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        path.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default(),
        std::process::id()
    ));
    let io = |source| PackageError::Io {
        path: tmp.clone(),
        source,
    };
    let mut file = std::fs::File::create(&tmp).map_err(io)?;
    file.write_all(&bytes)
        .and_then(|_| file.sync_all())
        .map_err(io)?;
    std::fs::rename(&tmp, path).map_err(|source| PackageError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Refuse to replace `path` where it exists and is not `what` (`is_what` judges the first
/// 64 bytes of a regular file).
pub fn refuse_replacing_other_than(
    path: &Path,
    what: &str,
    is_what: impl Fn(&[u8]) -> bool,
) -> Result<(), PackageError> {
    use std::io::Read;
    let Ok(found) = std::fs::metadata(path) else {
        return Ok(());
    };
    let replaceable = found.is_file()
        && std::fs::File::open(path).is_ok_and(|mut file| {
            let mut start = [0u8; 64];
            let n = file.read(&mut start).unwrap_or(0);
            is_what(&start[..n])
        });
    if replaceable {
        return Ok(());
    }
    Err(PackageError::Corrupt {
        path: path.to_path_buf(),
        message: format!(
            "exists and is not {what}: an output replaces only what it wrote, never an input; choose another output path"
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<Section> {
        vec![
            Section {
                name: "metadata".into(),
                bytes: b"{\"a\":1}".to_vec(),
            },
            Section {
                name: "terrain/0/vertices".into(),
                bytes: (0..=255u8).collect(),
            },
        ]
    }

    #[test]
    fn sections_round_trip_and_are_aligned() {
        let bytes = encode(&sample()).expect("encode");
        let back = decode(Path::new("t.vw"), &bytes).expect("decode");
        assert_eq!(back, sample());
        assert_eq!(bytes, encode(&sample()).expect("encode"), "deterministic");
    }

    #[test]
    fn truncation_bit_flips_and_newer_versions_are_named() {
        let bytes = encode(&sample()).expect("encode");
        let path = Path::new("w.vw");
        let truncated = decode(path, &bytes[..bytes.len() - 10])
            .expect_err("truncated")
            .to_string();
        assert!(truncated.contains("truncated"), "{truncated}");
        for at in [70usize, 100, bytes.len() - 5, 20] {
            let mut flipped = bytes.clone();
            flipped[at] ^= 0x04;
            let err = decode(path, &flipped).expect_err("flipped").to_string();
            assert!(
                err.contains("checksum") || err.contains("truncated") || err.contains("index"),
                "flip at {at}: {err}"
            );
        }
        // A newer package has a whole header; a flipped version bit breaks the checksum.
        let mut newer = bytes.clone();
        newer[8] = FORMAT_VERSION as u8 + 1;
        let crc = crc32fast::hash(&newer[..60]);
        newer[60..64].copy_from_slice(&crc.to_le_bytes());
        assert!(matches!(
            decode(path, &newer),
            Err(PackageError::NewerVersion { found, .. }) if found == FORMAT_VERSION + 1
        ));
        let mut flipped_version = bytes.clone();
        flipped_version[9] ^= 1;
        let err = decode(path, &flipped_version)
            .expect_err("flipped version")
            .to_string();
        assert!(
            err.contains("the header is damaged")
                && err.contains(&format!("reads {}", HEADER_VERSION + 256)),
            "{err}"
        );
        assert!(decode(
            path,
            b"PK\x03\x04 not a package at all, no sir, this is a zip file"
        )
        .expect_err("zip")
        .to_string()
        .contains("not a vworld package"));
    }

    /// `/dev/zero` given as a world grew the reader to 23 GB before the kernel killed it: a
    /// device is refused before a byte is read, and a file's size is checked against its
    /// header's before the rest is read.
    #[test]
    fn devices_and_misstated_sizes_are_refused_before_reading() {
        let err = read(Path::new("/dev/zero"))
            .expect_err("a device")
            .to_string();
        assert!(err.contains("/dev/zero: not a regular file"), "{err}");
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("w.vw");
        let mut bytes = encode(&sample()).expect("encode");
        bytes.extend_from_slice(&[0; 100]);
        std::fs::write(&path, &bytes).expect("write");
        let err = read(&path).expect_err("trailing data").to_string();
        assert!(err.contains("but the header says"), "{err}");
        std::fs::write(&path, &bytes[..30]).expect("write");
        let err = read(&path).expect_err("a stump").to_string();
        assert!(err.contains("not a vworld package"), "{err}");
    }

    #[test]
    fn a_package_replaces_only_a_package() {
        let dir = tempfile::tempdir().expect("dir");
        let package = dir.path().join("w.vw");
        write(&package, &sample()).expect("a new package");
        write(&package, &sample()).expect("a package over a package");
        let manifest = dir.path().join("w.toml");
        std::fs::write(&manifest, "format = \"vworld-manifest/2\"\n").expect("manifest");
        let to_package = dir.path().join("current.vw");
        std::os::unix::fs::symlink(&package, &to_package).expect("link");
        write(&to_package, &sample()).expect("the link replaced, its package kept");
        assert!(package.is_file());
        let to_manifest = dir.path().join("link.vw");
        std::os::unix::fs::symlink(&manifest, &to_manifest).expect("link");
        for input in [manifest.clone(), dir.path().to_path_buf(), to_manifest] {
            let err = write(&input, &sample())
                .expect_err("not a package")
                .to_string();
            assert!(err.contains("exists and is not a world package"), "{err}");
        }
        assert_eq!(
            std::fs::read_to_string(&manifest).expect("kept"),
            "format = \"vworld-manifest/2\"\n"
        );
    }

    #[test]
    fn sections_are_found_by_name_whatever_the_guess() {
        let bytes = encode(&sample()).expect("encode");
        let sections = index(Path::new("w.vw"), &bytes).expect("index");
        for guess in [0, 1, 2, usize::MAX] {
            let k = sections
                .position_near("terrain/0/vertices", guess)
                .expect("found");
            assert_eq!(sections.at(k).bytes.len(), 256);
            assert_eq!(sections.position_near("terrain/1/vertices", guess), None);
        }
        assert_eq!(sections.get("metadata"), Some(&b"{\"a\":1}"[..]));
    }

    #[test]
    fn a_section_named_twice_is_refused() {
        let mut twice = sample();
        twice.push(twice[0].clone());
        let bytes = encode(&twice).expect("encode");
        let err = decode(Path::new("w.vw"), &bytes)
            .expect_err("twice")
            .to_string();
        assert!(err.contains("\"metadata\" appears twice"), "{err}");
    }
}
